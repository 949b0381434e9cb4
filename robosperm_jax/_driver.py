"""The one driver of every entry point: resolve the start, run, settle a run the engine did
not converge on, control the error, report (raise or flag), for an `AbstractProblem` (the free
swimmer, `_simulate.FreeSwimmer`; the robot held at its junction, `_tethered.HeldRobot`; an
iterate of `optimize_design`), and its derivative (`entry`: the same call's number under
`jax.grad`). Its batched form (`AbstractBatch`, `resolve_batch`, `run_batch`,
`control_batch`) takes the same steps for the points of a sweep or a list of designs.
"""

import abc
import dataclasses
import functools

import equinox as eqx
import jax
import numpy as np

from . import _accuracy
from ._params import SimConfig
from ._results import integrator_state
from ._status import FOUND, MESSAGES, USABLE, SimulationError, Status
from ._steady.relaxation import transient_for


def resolve_start(field, config, start, transient):
    """(transient or warm-up periods, start state): no warm-up when the orbit is continued
    from `start` (checked by `check_start`); otherwise `transient()` periods and no start (a
    transient run ignores `start`). Shared by `simulate`, `mean_speed` and `tethered`."""
    if start is not None and config.steady_for(field).continuable:
        check_start(start, config)
        return 0, start
    return transient(), None


def check_start(start, config):
    """A continuation's `start` (an `orbit_state`) must be at the run's resolution: the tail's
    unknowns are `config.n_nodes` - 1 nodes (or links) by 2, else a ValueError. An error-
    controlled run may have been refined: its `orbit_state` is at its `n_nodes` and
    `steps_per_cycle`, which the continued run's config must then set."""
    shape, want = tuple(integrator_state(start).phi.shape), (config.n_nodes - 1, 2)
    if shape != want:
        raise ValueError(
            f"start is an orbit_state whose tail unknowns have shape {shape}, the run's are "
            f"{want} (SimConfig.n_nodes = {config.n_nodes}): continue from one unbatched run "
            "at the same resolution (a refined run's n_nodes and steps_per_cycle, with "
            "accuracy=None)")


def usable(status):
    """Whether the runs' numbers hold (`Status.usable`), elementwise."""
    return functools.reduce(lambda a, b: a | b, [status == code for code in USABLE])


def raise_or_flag(speed, status, failure_time):
    """Raise on a failure: a `SimulationError` for concrete values, an equinox runtime error
    naming the status inside jit / vmap / grad."""
    if not isinstance(status, jax.core.Tracer):
        codes = np.asarray(status).ravel()
        if not np.all(usable(codes)):
            bad = int(np.flatnonzero(~usable(codes))[0])
            raise SimulationError(codes[bad], np.asarray(failure_time).ravel()[bad])
        return speed
    return eqx.branched_error_if(speed, ~usable(status), status, MESSAGES)


def concrete_status(status):
    """The status as a `Status`, or None when it is traced (under jit / vmap / grad)."""
    if isinstance(status, jax.core.Tracer) or np.ndim(status):
        return None
    return Status(int(status))


def control(problem, robot, fluid, drive, config, first, level=None):
    """`_accuracy.control` of `problem`'s value on its concrete run `first` at `level`
    (default `config`'s resolution): (the accepted run's (value, status, orbit_state, run),
    its config, its `Estimate`, its status), or None where there is no control (no target,
    a transient or traced run, a run that is not ok)."""
    if (not config.error_controlled(drive)
            or concrete_status(first.status) not in FOUND
            or not _accuracy.concrete((robot, fluid, drive))):
        return None
    full = problem.full_after(first)

    def run(cfg, start, run_full):
        out = problem.run(robot, fluid, drive, cfg, 0, start, full=run_full and full)
        return problem.value(out), out.status, integrator_state(out.orbit_state), out

    return _accuracy.control(run, robot, fluid, drive, config,
                             (problem.value(first), first.status,
                              integrator_state(first.orbit_state), first),
                             level=level, scale=problem.scale(robot, fluid, drive))


class AbstractProblem(eqx.Module):
    """What the one driver (`run_problem`) runs: the free swimmer (`FreeSwimmer`: `simulate`,
    `mean_speed`) or the robot held at its junction (`_tethered.HeldRobot`: `tethered`).
    The driver resolves the start, runs, settles a run the engine did not converge on,
    controls the error of the problem's `value` and reports; the problem says how each is
    done for it."""

    @abc.abstractmethod
    def transient(self, robot, fluid, drive, config) -> int:
        """Periods of warm-up (engine) or transient (`Transient`) before the averaged ones,
        for `config.n_transient=None` (concrete values)."""

    @abc.abstractmethod
    def run(self, robot, fluid, drive, config, n_transient, start, full=None, checked=False):
        """One run at `config`'s resolution without error control (`full`: all its outputs,
        else what the value needs; None: as the problem reports)."""

    def check(self, robot, fluid, drive):
        """Check concrete parameters on the host (a ValueError naming the field): what a
        batched program then need not check at run time (`resolve_batch`)."""

    @abc.abstractmethod
    def settle(self, robot, fluid, drive, config, n_transient, out):
        """`out`, or for a concrete run the engine did not converge on, its settled run."""

    @abc.abstractmethod
    def value(self, out):
        """The quantity the error control acts on (m/s, or N)."""

    def first_level(self, config):
        """The `SimConfig` of the first run (default `config`): a resolution the control
        reached before, for a problem that continues at it (`optimize_design`'s iterates)."""
        return config

    def scale(self, robot, fluid, drive):
        """`_accuracy.control`'s `scale` (None: the speed's, `_accuracy.speed_scale`)."""
        return None

    def full_after(self, out) -> bool:
        """Whether the control's refined runs of `out` are full runs."""
        return True

    @abc.abstractmethod
    def with_estimate(self, refined, first, estimate, status):
        """The accepted run `refined` of `first` with the control's estimate and status."""

    @abc.abstractmethod
    def report(self, out, throw):
        """What the caller returns: `out`, its value raising (or flagging, under jit) a
        failure where `throw`."""


def run_problem(problem, robot, fluid, field, config, throw, start, checked=False):
    """The one driver of `problem` (`AbstractProblem`): resolve the start, run, settle a run
    the engine did not converge on, control the error, report (raise or flag). Returns (the
    report, the `SimConfig` that reproduces it as a plain run: the accepted resolution, the
    transient resolved, no error control; the run's `orbit_state`, a start from which that
    run returns it). `checked`: traced parameters whose values were checked already
    (`plain_run`)."""
    level = problem.first_level(config)
    n_tr, start = resolve_start(field, level, start,
                                lambda: problem.transient(robot, fluid, field, config))
    first = problem.run(robot, fluid, field, level, n_tr, start, checked=checked)
    out = problem.settle(robot, fluid, field, level, n_tr, first)
    used = dataclasses.replace(level, accuracy=None, n_transient=n_tr)
    controlled = control(problem, robot, fluid, field, config, out, level=level)
    if controlled is not None:
        accepted, used, estimate, status = controlled
        used = dataclasses.replace(used, n_transient=n_tr)
        out = problem.with_estimate(accepted[3], out, estimate, status)
    return problem.report(out, throw), used, out.orbit_state


@functools.partial(jax.custom_jvp, nondiff_argnums=(0, 1, 2, 3))
def _differentiable(problem, static, config, throw, dynamic):
    """`run_problem`'s report as a function of the inexact arrays `dynamic` of (robot, fluid,
    field, start) (the rest, `static`, is held): differentiable, so that a derivative is
    the derivative of what the same call returns (`_differentiable_jvp`)."""
    robot, fluid, field, start = eqx.combine(dynamic, static)
    return run_problem(problem, robot, fluid, field, config, throw, start)[0]


@_differentiable.defjvp
def _differentiable_jvp(problem, static, config, throw, primals, tangents):
    """The derivative of `simulate`, `mean_speed` and `tethered`.

    Under `jax.grad`, `jax.jacfwd` and kin without `jit` the primal values are concrete: the
    call runs as it would undifferentiated (its transient chosen from the physics, its
    resolution refined by the error control, a run the engine did not converge on settled),
    and the derivative is that of the plain run which returns the same numbers: at the
    accepted resolution, from the run's own periodic state (one period of the solve,
    then the implicit gradient, `_steady.periodic`). Under `jit` (traced primal values) nothing can
    be chosen: the run is at `config`'s resolution and transient (which must be set), without
    error control, and differentiated as it stands."""
    (dynamic,), (tangent,) = primals, tangents

    def plain(cfg, start_from, checked=True):
        def f(d):
            robot, fluid, field, start = eqx.combine(d, static)
            start = start if start_from is None else start_from
            return run_problem(problem, robot, fluid, field, cfg, throw, start, checked)[0]
        return f

    if not _accuracy.concrete(dynamic):
        return jax.jvp(plain(config, None, checked=False), (dynamic,), (tangent,))
    robot, fluid, field, start = eqx.combine(dynamic, static)
    if not config.steady_for(field).continuable:
        # A transient run is neither settled nor controlled: the same run at its resolved
        # transient, differentiated (its primal is the call's), run once.
        n_tr = (config.n_transient if config.n_transient is not None
                else problem.transient(robot, fluid, field, config))
        used = dataclasses.replace(config, accuracy=None, n_transient=n_tr)
        return jax.jvp(plain(used, None), (dynamic,), (tangent,))
    # Checked here on the host (`plain_run`), the plain runs' values need no runtime checks.
    out, used, orbit_state = run_problem(problem, robot, fluid, field, config, throw, start)
    # The orbit is the accepted run's: started on it, the plain run converges at once.
    _, d_out = jax.jvp(plain(used, orbit_state), (dynamic,), (tangent,))
    if hasattr(out, "n_transient"):  # the plain run's static record of its (zero) warm-up
        d_out = dataclasses.replace(d_out, n_transient=out.n_transient)
    return out, d_out


def entry(problem, robot, fluid, field, config, throw, start):
    """`run_problem`, differentiable (`_differentiable`), on the arguments of an entry point."""
    config = SimConfig() if config is None else config
    dynamic, static = eqx.partition((robot, fluid, field, start), eqx.is_inexact_array)
    return _differentiable(problem, static, config, throw, dynamic)


class AbstractBatch(abc.ABC):
    """What the batched driver runs: concrete points of one `AbstractProblem` (a sweep's grid
    points, `evaluate_designs`' designs), evaluated in vmapped groups. A batch says what a
    point is (`point`) and how a group of points runs at one resolution (`runs`); the driver
    does for the batch what `run_problem` does for one call: resolve each point's start
    (`resolve_batch`), run and settle (`run_batch`), control the error
    (`control_batch`), report (`store_run`, `store_control`, `masked`).

    Attributes: `problem` (its `settle`, `check`, `value`), `config` (the `SimConfig` of the
    points' runs), `computed` (the diagnostics, `Result` field names, stored per point besides
    the mean speed)."""

    problem: AbstractProblem
    config: SimConfig
    computed: tuple

    @abc.abstractmethod
    def point(self, i):
        """(robot, fluid, field) of point `i`."""

    @abc.abstractmethod
    def runs(self, config, idx, starts, n_transient, full):
        """The plain runs (`plain_run`, no error control) of the points `idx` at `config`
        after `n_transient` periods, from the batched orbit `State` `starts` (None: from rest);
        `full`: the `computed` diagnostics too. Returns a dict of NumPy arrays with leading
        axis len(idx): "mean_speed" (m/s), "status", "failure_time" (s), "orbit_state" (a
        batched `State`) and, where `full`, each of `computed`."""

    def scale(self, i, speed):
        """The speed scale of point `i` (m/s) that the accuracy target is a fraction of."""
        robot, _, field = self.point(i)
        return _accuracy.speed_scale(robot, field, speed)


def resolve_batch(batch, idx):
    """Each point's transient (the bucketed `transient_for`, so that points share programs),
    its values checked on the host first (`AbstractProblem.check`): the batched programs then
    carry no runtime check, whose host callback would keep them out of JAX's persistent
    compilation cache. Returns a list of ints."""
    out = []
    for i in idx:
        robot, fluid, field = batch.point(i)
        batch.problem.check(robot, fluid, field)
        out.append(int(transient_for(robot, fluid, field, batch.config)))
    return out


def run_batch(batch, idx, n_transient, starts=None):
    """Run the points `idx` (`AbstractBatch.runs` at the batch's config, no error control,
    after `n_transient` periods, from `starts` where given) and settle each one the engine did
    not converge on (`AbstractProblem.settle`, the asynchronous fallback, after the point's own
    transient: a continued point had none). Returns the `runs` dict, settled rows replaced."""
    plain = dataclasses.replace(batch.config, accuracy=None)
    full = bool(batch.computed)
    out = jax.tree_util.tree_map(np.array, batch.runs(plain, idx, starts, n_transient, full))
    for j, i in enumerate(idx):
        if out["status"][j] != Status.not_converged:
            continue
        robot, fluid, field = batch.point(i)
        warmup = max(n_transient, int(transient_for(robot, fluid, field, batch.config)))
        first = _Row(status=out["status"][j])
        settled = batch.problem.settle(robot, fluid, field, plain, warmup, first)
        if settled is first:
            continue
        out["mean_speed"][j] = float(batch.problem.value(settled))
        out["status"][j], out["failure_time"][j] = (int(settled.status),
                                                   float(settled.failure_time))
        for d in batch.computed:
            out[d][j] = float(getattr(settled, d))
        for leaf, new in zip(jax.tree_util.tree_leaves(out["orbit_state"]),
                             jax.tree_util.tree_leaves(integrator_state(settled.orbit_state)),
                             strict=True):
            leaf[j] = np.asarray(new)
    return out


class _Row(eqx.Module):
    """One point's status, as `AbstractProblem.settle` reads a run."""

    status: object


def control_batch(batch, idx, speed, state, status):
    """The error control of the points `idx`, whose runs at the batch's config found their
    orbit (`Status.found`: `status[i]`), with speeds `speed[i]` (m/s) and orbits `state[i]`
    (unbatched `State`s), batched by resolution (`_accuracy.control_batch`). Returns
    {i: `_accuracy.Controlled`}."""
    def runs(cfg, group, starts, full):
        return batch.runs(cfg, group, starts, 0, full and bool(batch.computed))

    return _accuracy.control_batch(list(idx), batch.config, speed, state, runs, batch.scale,
                                   status)


def store_run(values, status, failure_time, p, row, j, names):
    """Point `p`'s run, row `j` of a `run_batch` dict, into the arrays `values` ({name:
    array} for each of `names`, the numbers the caller keeps), `status` and `failure_time`."""
    for d in names:
        values[d][p] = row[d][j]
    status[p], failure_time[p] = row["status"][j], row["failure_time"][j]


def store_control(values, status, failure_time, p, rec, names):
    """Point `p`'s error control (`_accuracy.Controlled`) into the arrays: its bound (m/s)
    and resolution in `values` ("speed_error", "n_nodes", "steps_per_cycle"), a refined run's
    numbers in place of the first run's, the status it ends with."""
    values["speed_error"][p] = rec.bound
    values["n_nodes"][p], values["steps_per_cycle"][p] = (rec.level.n_nodes,
                                                          rec.level.steps_per_cycle)
    if rec.out is not None:
        store_run(values, status, failure_time, p,
                  {k: np.asarray(v)[None] for k, v in rec.out.items() if k != "orbit_state"},
                  0, names)
    status[p] = int(rec.status)


def masked(values, status, names, strict=True):
    """`values[d]` for d in `names`, NaN where the status says the number does not hold: not
    usable (`strict`, `Status.usable`), else only where it diverged."""
    bad = ~usable(status) if strict else status == Status.diverged
    return {d: np.where(bad, np.nan, values[d]) for d in names}
