"""Design optimisation: maximise the mean speed over robot and field parameters.

A design is a dict {name: value} of scalar fields of `Robot` or of the field (SI units), e.g.
{"tail_length": 300e-6, "youngs_modulus": 0.58e9, "frequency": 1.0}. Each free parameter
lives in a box [lo, hi] and is optimised through the smooth reparameterisation
    x = exp(log lo + (log hi - log lo) sigmoid(u)),  u unconstrained,
so every step of the optimiser is inside the box and the step sizes are relative.

With `SimConfig(n_transient=None)` the transient before averaging (a `Transient` run's, a
static scan length) or the engine's warm-up is chosen at every iterate from the physics
(concrete values), rounded up to one of a few `TRANSIENT_BUCKETS`, and shortened during a run
only when a four times shorter one will do, so the gradient recompiles rarely and the
objective does not flicker between two.
"""

import dataclasses
import functools
import hashlib
import os
import pickle
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from .. import _accuracy
from .._driver import AbstractProblem, run_problem
from .._io import atomic_write
from .._params import Robot, SimConfig
from .._simulate import plain_run
from .._status import Status
from .._steady.relaxation import transient_for

# The physical box (SI units).
DESIGN_BOUNDS = {
    "tail_length": (50e-6, 1000e-6),  # m
    "youngs_modulus": (1e6, 1e10),  # Pa
    "frequency": (0.1, 50.0),  # Hz
}
OBJECTIVES = ("speed", "body_lengths_per_cycle", "speed_per_strength")
_ROBOT_FIELDS = {f.name for f in dataclasses.fields(Robot)}


def _owner(name, field):
    """'robot' or 'field': where the design parameter `name` lives."""
    if name in _ROBOT_FIELDS:
        return "robot"
    if name in {f.name for f in dataclasses.fields(field)}:
        return "field"
    raise ValueError(f"design parameter {name!r} is neither a Robot field nor a field of "
                     f"{type(field).__name__}")


def apply_design(robot, field, values):
    """`robot` and `field` with the named scalar fields replaced by `values` (SI units)."""
    for name, value in values.items():
        get = lambda m, n=name: getattr(m, n)  # noqa: E731
        if _owner(name, field) == "robot":
            robot = eqx.tree_at(get, robot, jnp.asarray(value))
        else:
            field = eqx.tree_at(get, field, jnp.asarray(value))
    return robot, field


def objective_value(robot, fluid, field, config, n_transient, objective="speed"):
    """(objective, status), traceable. The objective is 'speed' (m/s),
    'body_lengths_per_cycle' (U / ((L + head_length) f), -) or 'speed_per_strength'
    (U / B0, m/s/T); NaN where the simulation's `Status` is not ok."""
    u, (status, _) = _objective(robot, fluid, field, config, n_transient, objective)
    return u, status


def _objective(robot, fluid, field, config, n_transient, objective, start=None):
    """(objective, (status, orbit state)): `objective_value`, started from `start` (a
    neighbouring design's `orbit_state`, continuation) when given."""
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    out = plain_run(robot, fluid, field, config, n_transient, full=False, start=start)
    u = jnp.where(out.status == Status.ok, out.speed, jnp.nan)
    return u * objective_factor(robot, field, objective), (out.status, out.orbit_state)


def objective_factor(robot, field, objective):
    """objective / mean speed: 1 for 'speed', 1 / ((L + head length) f) s/m for
    'body_lengths_per_cycle', 1 / B0 1/T for 'speed_per_strength'."""
    if objective == "body_lengths_per_cycle":
        return 1.0 / ((robot.tail_length + robot.head_length) * field.frequency)
    if objective == "speed_per_strength":
        return 1.0 / field.reference_strength()
    return jnp.ones((), jnp.result_type(robot.tail_length, float))


def _check_bounds(free, bounds, start):
    for name in free:
        if name not in bounds:
            raise ValueError(f"no bounds for design parameter {name!r}: pass bounds={{...}}")
        lo, hi = bounds[name]
        if not 0 < lo < hi:
            raise ValueError(f"bounds of {name!r} must satisfy 0 < lo < hi, got {(lo, hi)}")
        if not lo < start[name] < hi:
            raise ValueError(f"start {name}={start[name]:g} is outside its bounds {(lo, hi)}")


def to_unconstrained(values, bounds):
    out = {}
    for name, x in values.items():
        lo, hi = (np.log(b) for b in bounds[name])
        s = (jnp.log(x) - lo) / (hi - lo)
        out[name] = jnp.log(s) - jnp.log1p(-s)  # logit
    return out


def from_unconstrained(u, bounds):
    out = {}
    for name, ui in u.items():
        lo, hi = (np.log(b) for b in bounds[name])
        out[name] = jnp.exp(lo + (hi - lo) * jax.nn.sigmoid(ui))
    return out


@dataclasses.dataclass(frozen=True)
class DesignStep:
    """One iterate of `optimize_design`: its design (SI units), objective (in the objective's
    unit: m/s for 'speed', - for 'body_lengths_per_cycle', m/s/T for 'speed_per_strength'),
    the gradient's norm, the warm-up periods and the `Status` name."""

    step: int
    values: dict  # design at this iterate, SI units
    objective: float  # objective at this iterate
    grad_norm: float  # |d objective / d u| (relative to the starting objective)
    n_transient: int
    status: str = "ok"  # `Status` name; a failed iterate is stepped back towards the last ok one
    speed_error: float | None = None  # error bound of the iterate's mean speed, m/s (None:
    #   no error control; NaN: a companion failed)
    n_nodes: int = 0  # the resolution it was simulated at (error control)
    steps_per_cycle: int = 0


@dataclasses.dataclass(frozen=True)
class DesignResult:
    """`values` (SI units) and `objective` (the objective's unit, see `DesignStep`) of the
    best iterate (of those simulated ok); `history` of every iterate (`DesignStep`s);
    `objective_name`; `bounds` (SI); `stopped`: why the run ended before `steps` ('' when it
    did not)."""

    values: dict
    objective: float
    history: list
    objective_name: str
    bounds: dict
    stopped: str = ""


def optimize_design(
    robot,
    fluid,
    field,
    config: SimConfig | None = None,
    *,
    free: Sequence[str] = ("tail_length", "youngs_modulus", "frequency"),
    bounds: dict | None = None,
    objective: str = "speed",
    start: dict | None = None,
    steps: int = 60,
    learning_rate: float = 0.2,
    optimizer: optax.GradientTransformation | None = None,
    callback: Callable[[DesignStep], None] | None = None,
    checkpoint: str | os.PathLike | None = None,
    save_every: int = 5,
) -> DesignResult:
    """Maximise `objective` over the `free` parameters within `bounds` by gradient ascent.

    **Arguments:**
    - `robot`, `fluid`, `field`, `config`: the fixed part of the problem.
    - `free`: names of the parameters to optimise (Robot or field fields); others stay fixed.
    - `bounds`: {name: (lo, hi)} in SI units (default `DESIGN_BOUNDS`).
    - `objective`: one of `OBJECTIVES`.
    - `start`: {name: value} starting design (default: the values in `robot` / `field`).
    - `steps`, `learning_rate`: adam with a cosine-decayed step size in the unconstrained
      coordinates (0.2 moves a parameter by at most 5 % of its log-range), or any `optimizer`.
    - `callback(DesignStep)` after every iterate (progress bars).
    - `checkpoint`: a file the optimiser's state is written to (atomically) every
      `save_every` iterates and at the end; a run started again with the same arguments
      resumes from it and ends exactly where an uninterrupted run ends. (A custom
      `optimizer` is not part of the check: resume with the same one.)

    With the periodic-orbit engine every iterate after the first ok one starts from that
    iterate's orbit (continuation, no warm-up: `DesignStep.n_transient` 0); the checkpoint
    keeps that orbit, so a resumed run continues from the same one. The first iterate's
    warm-up from rest runs forward only, and its gradient starts from the orbit it reaches,
    so every iterate runs one compiled gradient program.

    With an accuracy target (`SimConfig.accuracy`, default "auto") every ok iterate is
    error-controlled as in `simulate`: where its mean speed's error bound exceeds the target,
    its objective and gradient are computed again at the finer resolution the control
    chooses, and later iterates start there (the resolution never coarsens during a run, so
    the objective does not jump back and forth). `DesignStep` records the bound and the
    resolution; an iterate that cannot meet the target is `Status.inaccurate` and is stepped
    back like a failed one.

    An iterate whose simulation is not `Status.ok` (outside the model, diverged) is not used:
    the next iterate is half-way back to the last ok one (the optimiser's state unchanged);
    after `MAX_BACKTRACKS` such halvings in a row the run stops (`DesignResult.stopped`).

    **Returns:** a `DesignResult` (the best ok iterate, and the history).
    """
    config = SimConfig() if config is None else config
    free = tuple(free)
    start, free_bounds = _design_start(robot, field, free, bounds, objective, start,
                                       save_every)
    opt = optimizer or optax.adam(optax.cosine_decay_schedule(learning_rate, steps, alpha=0.05))
    task = _Optimisation(robot, fluid, field, config, free, free_bounds, objective, opt)
    u = to_unconstrained({n: jnp.asarray(v) for n, v in start.items()}, free_bounds)
    run = _Run(k=0, u=u, opt_state=opt.init(u), history=[], last_ok=None, backtracks=0,
               stopped="", orbit_state=None, resolution=(config.n_nodes, config.steps_per_cycle))
    key = fingerprint(robot, fluid, field, config, free, free_bounds, objective, start, steps,
                       learning_rate, optimizer is None)
    if checkpoint is not None:
        run = _load_run(checkpoint, key, run)
    while run.k <= steps and not run.stopped:
        rec = task.iterate(run, steps)
        if callback is not None:
            callback(rec)
        if checkpoint is not None and (run.k % save_every == 0 or run.k > steps
                                       or run.stopped):
            _save_run(checkpoint, key, run)
    good = [h for h in run.history if h.status == "ok"]
    if not good:
        raise ValueError(f"no design was simulated ok: the start {start} is "
                         f"{run.history[0].status}; choose another start or bounds")
    best = max(good, key=lambda h: h.objective)
    return DesignResult(values=best.values, objective=best.objective, history=run.history,
                        objective_name=objective, bounds=free_bounds, stopped=run.stopped)


def _design_start(robot, field, free, bounds, objective, start, save_every):
    """The checked start design {name: value} and the free parameters' bounds."""
    bounds = {**DESIGN_BOUNDS, **(bounds or {})}
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    if not (isinstance(save_every, int) and save_every >= 1):
        raise ValueError(f"save_every must be an integer >= 1, got {save_every!r}")
    owners = {"robot": robot, "field": field}
    current = {n: float(getattr(owners[_owner(n, field)], n)) for n in free}
    start = {**current, **(start or {})}
    _check_bounds(free, bounds, start)
    return start, {n: bounds[n] for n in free}


class _Optimisation:
    """What `optimize_design` does at each iterate of a run (`_Run`): choose the transient,
    evaluate the objective and its gradient (from the last ok iterate's orbit where the
    steady state continues), control its error, record it and step."""

    def __init__(self, robot, fluid, field, config, free, free_bounds, objective, opt):
        self.robot, self.fluid, self.field, self.config = robot, fluid, field, config
        self.free_bounds, self.objective, self.opt = free_bounds, objective, opt
        self.static = dict(config=config, objective=objective,
                           bounds=tuple((n, tuple(float(b) for b in free_bounds[n]))
                                        for n in free))
        self.continued = config.steady_for(field).continuable
        self.controlled = config.error_controlled(field)
        self.plain = dataclasses.replace(config, accuracy=None)  # the same program as "auto"'s

    def value_and_grad(self, u, n_tr, orbit, level):
        return _value_and_grad(u, orbit, self.robot, self.fluid, self.field, n_tr=n_tr,
                               **{**self.static, "config": level})

    def transient(self, run, design, orbit):
        """The iterate's transient or warm-up: none from an orbit (continuation); else
        `config.n_transient`, or from the physics, shortened only by a factor 4 or more
        (hysteresis): the objective does not flicker between two transients, yet a path out
        of a slow region speeds up."""
        if orbit is not None:
            return 0
        n_tr = self.config.n_transient
        if n_tr is None:
            r, f = apply_design(self.robot, self.field, design)
            n_tr = transient_for(r, self.fluid, f, self.config)
            if run.history and n_tr < run.history[-1].n_transient:
                last = run.history[-1].n_transient
                n_tr = n_tr if 4 * n_tr <= last else last
        return n_tr

    def evaluate(self, run, u, design, n_tr, orbit, level):
        """(objective, status, orbit state, gradient, the level it was accepted at, the
        error `Estimate` or None) of the iterate: the one driver (`_driver.run_problem`) of
        the iterate's problem (`_Iterate`)."""
        r, f = apply_design(self.robot, self.field, design)
        factor = float(objective_factor(r, f, self.objective))
        problem = _Iterate(self, u, level, n_tr)
        out, used, _ = run_problem(problem, r, self.fluid, f,
                                   self.config if self.controlled else self.plain, False,
                                   orbit)
        if self.controlled and Status(int(out.status)) is Status.ok:
            run.resolution = (used.n_nodes, used.steps_per_cycle)  # later iterates start here
        grad = (jax.tree_util.tree_map(jnp.zeros_like, u) if out.grad is None else out.grad)
        return out.speed * factor, out.status, out.orbit_state, grad, used, out.estimate

    def iterate(self, run, steps):
        """Evaluate iterate `run.k`, record it in `run.history`, step `run` to the next.
        Returns its `DesignStep`."""
        k, u = run.k, run.u
        design = {n: float(v) for n, v in from_unconstrained(u, self.free_bounds).items()}
        orbit = run.orbit_state if self.continued else None
        n_tr = self.transient(run, design, orbit)
        level = (_accuracy.at_resolution(self.plain, *run.resolution) if self.controlled
                 else self.plain)
        val, status, orbit_state, grad, level, estimate = self.evaluate(
            run, u, design, n_tr, orbit, level)
        val, status = float(val), Status(int(status))
        ok = status is Status.ok and np.isfinite(val) and all(
            bool(jnp.all(jnp.isfinite(g))) for g in jax.tree_util.tree_leaves(grad))
        if not ok and status is Status.ok:
            status = Status.diverged
        oks = [h.objective for h in run.history if h.status == "ok"] + ([val] if ok else [])
        scale = max(abs(oks[0]), 1e-300) if oks else 1.0
        grad = jax.tree_util.tree_map(lambda g, c=scale: -g / c, grad)  # minimise -objective
        gnorm = float(optax.tree.norm(grad)) if ok else float("nan")
        rec = DesignStep(step=k, values=design, objective=val if ok else float("nan"),
                         grad_norm=gnorm, n_transient=n_tr, status=status.name,
                         speed_error=None if estimate is None else estimate.bound,
                         n_nodes=level.n_nodes, steps_per_cycle=level.steps_per_cycle)
        run.history.append(rec)
        if ok and self.continued:
            run.orbit_state = orbit_state
        if k < steps:
            _advance(run, self.opt, grad, ok, status)
        run.k += 1
        return rec


class _Evaluated(eqx.Module):
    """An iterate's run: its mean speed (m/s), status, orbit state, the objective's gradient
    in u (None for a companion or a failed warm-up) and its error `Estimate` (None without
    control)."""

    speed: object
    status: object
    orbit_state: object
    grad: object = None
    estimate: object = None


class _Iterate(AbstractProblem):
    """One iterate of `optimize_design` as the one driver runs it: its transient chosen
    beforehand (`_Optimisation.transient`), its run the objective and its gradient at `u`
    (after a forward-only warm-up from rest where the steady state continues), its first
    level the resolution the run reached, its companions plain runs. An iterate the engine
    does not converge on is not settled: the fallback's long transient has no gradient, and
    the optimiser steps back from it as from any failed iterate."""

    task: object
    u: object
    level: object
    n_transient: int

    def transient(self, robot, fluid, field, config):
        return self.n_transient

    def first_level(self, config):
        return self.level

    def run(self, robot, fluid, field, config, n_transient, start, full=None, checked=False):
        if full is False:  # a companion of the error control: its speed only
            out = plain_run(robot, fluid, field, config, 0, full=False, start=start)
            return _Evaluated(out.speed, out.status, out.orbit_state)
        task = self.task
        if task.continued and start is None:
            # The warm-up from rest runs forward only; the gradient program, shared by every
            # iterate, starts from its orbit (one gradient compile per run, not two).
            warm = plain_run(robot, fluid, field, config, n_transient, full=False)
            if Status(int(warm.status)) is not Status.ok:  # its status is the iterate's
                return _Evaluated(jnp.nan, warm.status, None)
            start, n_transient = warm.orbit_state, 0
        (val, (status, orbit_state)), grad = task.value_and_grad(self.u, n_transient, start,
                                                                 config)
        speed = float(val) / float(objective_factor(robot, field, task.objective))
        if Status(int(status)) is Status.ok and not np.isfinite(speed):
            status = Status.diverged
        return _Evaluated(speed, status, orbit_state, grad)

    def settle(self, robot, fluid, field, config, n_transient, out):
        return out

    def value(self, out):
        return out.speed

    def with_estimate(self, refined, first, estimate, status):
        return dataclasses.replace(refined, estimate=estimate, status=status)

    def report(self, out, throw):
        return out


def _design_value(u, orbit, robot, fluid, field, n_tr, config, objective, bounds):
    """(objective, (status, orbit state)) at the unconstrained design `u`; `bounds` as a
    tuple of (name, (lo, hi))."""
    r, f = apply_design(robot, field, from_unconstrained(u, dict(bounds)))
    return _objective(r, fluid, f, config, n_tr, objective, start=orbit)


# The objective and its gradient in u, compiled once per static configuration (transient,
# resolution, objective, box) and reused by every `optimize_design` call with it (a resumed
# run, another start or robot).
@functools.partial(jax.jit, static_argnames=("n_tr", "config", "objective", "bounds"))
def _value_and_grad(u, orbit, robot, fluid, field, n_tr, config, objective, bounds):
    return jax.value_and_grad(_design_value, has_aux=True)(
        u, orbit, robot, fluid, field, n_tr, config, objective, bounds)


MAX_BACKTRACKS = 8  # halvings towards the last ok iterate before a design run stops


@dataclasses.dataclass
class _Run:
    """The resumable state of a design run: the next iterate `k` at `u`."""

    k: int
    u: dict
    opt_state: object
    history: list
    last_ok: dict | None
    backtracks: int
    stopped: str
    orbit_state: object = None  # the last ok iterate's orbit state (continuation), or None
    resolution: tuple = ()  # (n_nodes, steps_per_cycle) the error control has reached


def _advance(run, opt, grad, ok, status):
    """The next iterate: an optimiser step from an ok one; from a failed one, half-way back
    to the last ok iterate."""
    if ok:
        run.last_ok, run.backtracks = run.u, 0
        updates, run.opt_state = opt.update(grad, run.opt_state, run.u)
        run.u = optax.apply_updates(run.u, updates)
        return
    if run.last_ok is None:
        run.stopped = f"the start is not simulated ok ({status.name})"
        return
    run.backtracks += 1
    if run.backtracks > MAX_BACKTRACKS:
        run.stopped = (f"{MAX_BACKTRACKS} halvings towards the last ok design still "
                       f"{status.name}")
        return
    run.u = jax.tree_util.tree_map(lambda a, b: a + 0.5 * (b - a), run.last_ok, run.u)


def fingerprint(*parts):
    """A hash of what defines a design run; a checkpoint resumes only the same run."""
    robot, fluid, field, config, *rest = parts
    h = hashlib.sha256()
    for leaf in jax.tree_util.tree_leaves((robot, fluid, field)):
        h.update(np.asarray(leaf, dtype=float).tobytes())
    h.update(repr((type(field).__name__, config, rest)).encode())
    return h.hexdigest()


def _save_run(path, key, run):
    as_numpy = lambda tree: jax.tree_util.tree_map(np.asarray, tree)  # noqa: E731
    state = dataclasses.replace(run, u=as_numpy(run.u), opt_state=as_numpy(run.opt_state),
                                last_ok=None if run.last_ok is None else as_numpy(run.last_ok),
                                orbit_state=None if run.orbit_state is None
                                else as_numpy(run.orbit_state))
    payload = pickle.dumps({"fingerprint": key, "run": state})

    def write(tmp):
        with open(tmp, "wb") as fh:
            fh.write(payload)

    atomic_write(path, write)


def _load_run(path, key, fresh):
    """The saved run at `path` if it belongs to this run (same fingerprint), else `fresh`."""
    if not os.path.exists(path):
        return fresh
    try:
        with open(path, "rb") as fh:
            saved = pickle.load(fh)
    except (AttributeError, ImportError, pickle.UnpicklingError, EOFError):
        return fresh  # written by another version of the package: the run starts afresh
    if saved.get("fingerprint") != key:
        return fresh
    run = saved["run"]
    as_jax = lambda tree: jax.tree_util.tree_map(jnp.asarray, tree)  # noqa: E731
    # The optimiser state's structure comes from a fresh init; its leaves from the file.
    treedef = jax.tree_util.tree_structure(fresh.opt_state)
    run.opt_state = jax.tree_util.tree_unflatten(
        treedef, [jnp.asarray(x) for x in jax.tree_util.tree_leaves(run.opt_state)])
    run.u = as_jax(run.u)
    run.last_ok = None if run.last_ok is None else as_jax(run.last_ok)
    orbit = getattr(run, "orbit_state", None)
    run.orbit_state = None if orbit is None else as_jax(orbit)
    run.resolution = getattr(run, "resolution", fresh.resolution) or fresh.resolution
    return run


