"""Public entry points: `simulate`, `mean_speed`, `transient_cycles` (SPEC 1.9, 3)."""

import dataclasses
import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from . import _accuracy
from ._diagnostics import wave_fit
from ._driver import AbstractProblem, concrete_status, entry, raise_or_flag, usable
from ._integrate import initial_state, make_step
from ._model import Grid, scale
from ._params import SimConfig
from ._results import (
    OrbitState,
    Outcome,
    Result,
    SpeedError,
    Stats,
    across_heading,
    integrator_state,
    lab_points,
    no_estimate,
    orbit_stats,
    relaxation_periods,
)
from ._status import (
    ASYNC_BLOCKS,
    ASYNC_CYCLES,
    ASYNC_TOL,
    FOUND,
    RUNAWAY_DEFLECTION,
    SLOPE_LIMIT,
    SPEED_FLOOR,
    Status,
    first_failure,
)
from ._steady import Transient
from ._steady.relaxation import transient_cycles


def _resolve_transient(robot, fluid, field, config):
    n = config.n_transient
    if n is None:
        n = config.steady_for(field).periods_before(robot, fluid, field)
    try:  # concrete values are checked before compiling
        field.check_duration(n + config.averaged_cycles(field))
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError,
            TypeError):
        pass
    return n


# Checked again inside jit (traced values, e.g. under vmap or grad): (owner, field, unit, lo).
_TRACED_CHECKS = (
    ("Robot", "tail_length", "m", 0.0), ("Robot", "tail_radius", "m", 0.0),
    ("Robot", "youngs_modulus", "Pa", 0.0), ("Robot", "head_length", "m", 0.0),
    ("Robot", "head_width", "m", 0.0), ("Robot", "magnetic_moment", "A m^2", None),
    ("Fluid", "viscosity", "Pa s", 0.0), ("field", "frequency", "Hz", 0.0),
)


def guarded(robot, fluid, field):
    """`robot`, `fluid`, `field` with equinox runtime checks on their main fields: a traced
    NaN, infinite or non-positive value stops the computation with an error naming the field."""
    mods = {"Robot": robot, "Fluid": fluid, "field": field}
    for owner, name, unit, lo in _TRACED_CHECKS:
        v = getattr(mods[owner], name, None)
        if not isinstance(v, jax.Array) or not isinstance(v, jax.core.Tracer):
            continue
        bad = ~jnp.isfinite(v) if lo is None else ~(jnp.isfinite(v) & (v > lo))
        label = type(field).__name__ if owner == "field" else owner
        rng = "finite" if lo is None else f"in ({lo:g}, inf) {unit}"
        checked = eqx.error_if(v, jnp.any(bad), f"{label}.{name} is invalid (traced value): "
                               f"it must be {rng}")
        mods[owner] = eqx.tree_at(lambda m, n=name: getattr(m, n), mods[owner], checked)
    return mods["Robot"], mods["Fluid"], mods["field"]


BANDED = {"auto": None, "dense": False, "banded": True}  # SimConfig.solver -> make_step


def tail_setup(robot, fluid, field, config, dtype, hold=False, drive_angle=None):
    """The scaled coefficients, the tail grid and the time step of one run, as `config` asks
    (tail model, solver, Timoshenko terms). Tethered runs: `hold` pins the junction and
    `drive_angle(t)` (t in s) prescribes the head's angle (see `make_step`)."""
    s = scale(robot, fluid, field, timoshenko=config.timoshenko, head_model=config.head_model,
              hydro=config.hydro)
    # What the hydrodynamics makes once per run (a nonlocal model's head modes; None for RFT).
    s = dataclasses.replace(s, prepared=config.hydro.prepare(robot, dtype))
    grid = Grid.make(config.n_nodes, dtype)
    tail = config.tail
    # A prescribed angle in the integrator's time unit (periods).
    angle = None if drive_angle is None else (lambda t: drive_angle(t * s.period))
    step = make_step(s, field, grid, tail.operator(s, grid, config.timoshenko),
                     1.0 / config.steps_per_cycle, inertia=config.timoshenko, hold=hold,
                     angle=angle, tail=tail, banded=BANDED[config.solver],
                     order=config.time_order)
    return s, grid, step


def transient_arguments(field, config, n_transient):
    """`n_transient` as the compiled program of a run for `field` takes it
    (`AbstractSteadyState.compiled_transient`)."""
    return config.steady_for(field).compiled_transient(n_transient)


def steady_run(step, state, config, n_transient, field, make_step=None, theta=None,
               start=None):
    """The run's steady state, reached by the strategy for `field` (`SimConfig.steady_for`).
    Arguments and returns: `AbstractSteadyState.reach`."""
    return config.steady_for(field).reach(step, state, config, n_transient, field, make_step,
                                          theta, start)


def plain_run(robot, fluid, field, config, n_transient, full=True, start=None, checked=False):
    """One run at `config`'s resolution (no error control): a `Result` (`full`) or an
    `Outcome`. Compiled once per resolution and options: the accuracy target, which does not
    enter the run, is dropped from the compile key, and so is the engine's warm-up length,
    passed as an array (the transient of a `Transient` run is a scan length, static).
    Concrete parameters are checked here, so that the program carries no runtime check (nor
    its host callback, which would keep it out of JAX's persistent compilation cache); traced
    ones inside it (`guarded`), unless the caller has `checked` their values on the host
    (`check_concrete`: a sweep checks each point's before batching them)."""
    start = integrator_state(start)
    concrete = _accuracy.concrete((robot, fluid, field))
    if concrete:
        check_concrete(robot, fluid, field)
    guard = not (concrete or checked)
    config = dataclasses.replace(config, accuracy=None)
    static, warmup = transient_arguments(field, config, n_transient)
    if warmup is None:
        return _run_program(robot, fluid, field, config, static, full=full, start=start,
                            guard=guard)
    # How the warm-up's length was chosen is not part of the program either.
    config = dataclasses.replace(config, n_transient=None,
                                 steady_state=config.steady_state.for_program())
    out = _run_program(robot, fluid, field, config, None, full=full, start=start,
                       guard=guard, warmup=warmup)
    if full and isinstance(n_transient, (int, np.integer)):
        out = dataclasses.replace(out, n_transient=int(n_transient))
    return out


def check_concrete(robot, fluid, field):
    """`guarded`'s checks on concrete values: a ValueError naming the field."""
    mods = {"Robot": robot, "Fluid": fluid, "field": field}
    for owner, name, unit, lo in _TRACED_CHECKS:
        v = getattr(mods[owner], name, None)
        if v is None:
            continue
        v = np.asarray(v)
        bad = ~np.isfinite(v) if lo is None else ~(np.isfinite(v) & (v > lo))
        if np.any(bad):
            label = type(field).__name__ if owner == "field" else owner
            rng = "finite" if lo is None else f"in ({lo:g}, inf) {unit}"
            raise ValueError(f"{label}.{name} = {v} is invalid: it must be {rng}")


@functools.partial(jax.jit, static_argnames=("config", "n_transient", "full", "guard"))
def _run_program(robot, fluid, field, config, n_transient, full=True, start=None, guard=True,
                 warmup=None):
    """`plain_run`'s program: `n_transient` (static) for a transient run; for the engine None, with
    the warm-up's length `warmup` (traced; `Result.n_transient` is then -1, which `plain_run`
    replaces by the concrete value)."""
    recorded = -1 if warmup is not None else n_transient
    n_transient = warmup if warmup is not None else n_transient
    if guard:
        robot, fluid, field = guarded(robot, fluid, field)
    dtype = jnp.result_type(robot.tail_length, fluid.viscosity, field.frequency, float)
    s, grid, step = tail_setup(robot, fluid, field, config, dtype)
    n = config.n_nodes - 1

    def make_step(th, cfg=config):
        return tail_setup(*th, cfg, dtype)[2]

    monitor, saved, orbit = steady_run(
        step, initial_state(field, n, dtype), config, n_transient, field, make_step,
        (robot, fluid, field), start)
    orbit_state = jax.tree_util.tree_map(lambda a: jax.lax.stop_gradient(a[0]), saved)
    n_cycles = config.averaged_cycles(field)
    n_save = n_cycles * config.shapes_per_cycle
    heading = jnp.asarray(field.heading_vector(), dtype)
    length = s.length
    c_h = s.head_centre
    head = (saved.x + jnp.einsum("sab,b->sa", saved.rot, c_h)) * length
    duration = n_cycles * s.period
    mean_vel = (head[-1] - head[0]) / duration
    speed = jnp.dot(mean_vel, heading)
    k = config.shapes_per_cycle
    per_cycle = head[k::k] - head[:-k:k]
    cycle_speeds = per_cycle @ heading / s.period
    # Periods simulated before the averaged ones (warm-up and solve, or the transient).
    before = n_transient + (0 if orbit is None else orbit["iterations"])
    times = before * s.period + jnp.arange(n_save + 1) * s.period / k
    checks = status_checks(s, field, grid, config, saved, monitor, times, speed, cycle_speeds,
                            SPEED_FLOOR * s.length / s.period, orbit)
    status, failure_time = first_failure(checks["checks"], dtype)
    if not full:
        return Outcome(speed=speed, status=status, failure_time=failure_time,
                       orbit_state=orbit_state)
    e1, e2, horizontal = across_heading(heading)
    lateral = jnp.where(horizontal, mean_vel @ e1, 0.0)
    sinking = -mean_vel[2]
    axis = saved.rot[:, :, 0]
    wobble = jnp.max(jnp.arccos(jnp.clip(axis @ heading, -1.0, 1.0)))
    q = grid.q
    shape_body = config.tail.body_shapes(grid, saved.phi)
    junction = saved.x * length
    tail_lab = lab_points(junction, saved.rot, shape_body * length)
    # Lateral displacement observed in the lab about the mean swimming line (SPEC 1.9).
    line = head[0] + (times - times[0])[:, None] * mean_vel
    rel = tail_lab - line[:, None, :]
    lat_lab = jnp.stack([rel @ e1, rel @ e2], axis=-1)[:-1]
    amp, wl = wave_fit(lat_lab, q * length, k)
    return Result(
        time=times, head_position=head, junction_position=junction, orientation=saved.rot,
        tail_shape=shape_body * length, mean_speed=speed, mean_velocity=mean_vel,
        cycle_speeds=cycle_speeds, lateral_drift=lateral, sinking_velocity=sinking,
        head_wobble=wobble, wave_amplitude=amp, wavelength=wl, heading=heading,
        transient_time=before * s.period, status=status, failure_time=failure_time,
        max_slope=checks["max_slope"], max_field_angle=checks["max_field_angle"],
        cycle_spread=checks["cycle_spread"],
        stats=Stats(orbit=orbit_stats(orbit, dtype, s.period), speed_error=no_estimate(dtype)),
        orbit_state=OrbitState(orbit_state),
        n_transient=recorded, n_nodes=config.n_nodes, steps_per_cycle=config.steps_per_cycle,
    )


def status_checks(s, field, grid, config, saved, monitor, times, value, cycle_values, floor,
                   orbit=None):
    """The failure checks of `_status` on a run: the per-block deflection monitor of the
    transient, and the states saved over the averaged cycles (`times`, s). Periodicity is
    judged on `value` (the mean speed, or a tethered run's thrust) against its per-cycle
    values, relative to max(|value|, floor); with the periodic-orbit engine (`orbit`, the
    dict of `steady_run`) by the solve's `converged` flag instead, and a converged orbit
    whose error bound is above `PeriodicOrbit.max_error` is `inaccurate`."""
    stop = jax.lax.stop_gradient
    saved, value, cycle_values = stop(saved), stop(value), stop(cycle_values)
    k = config.shapes_per_cycle
    monitor, blocks = monitor
    t_transient = blocks * s.period / k
    phi_max = jnp.max(jnp.abs(saved.phi), axis=(1, 2)) + 0.0 * jnp.sum(saved.x, axis=1)
    runaway = lambda m: ~(m <= RUNAWAY_DEFLECTION)  # noqa: E731  (NaN counts as runaway)
    max_slope = jnp.max(config.tail.slopes(grid, saved.phi), axis=1)
    # Angle between the head's magnetisation (body x) and the uniform field at each instant.
    b = jax.vmap(field)(times)
    axis = saved.rot[:, :, 0]
    b_norm = jnp.linalg.norm(b, axis=-1)
    has_b = b_norm > 0
    cos = jnp.sum(axis * b, axis=-1) / jnp.where(has_b, b_norm, 1.0)
    angle = jnp.where(has_b, jnp.arccos(jnp.clip(cos, -1.0, 1.0)), 0.0)
    spread = jnp.max(jnp.abs(cycle_values - value)) / jnp.maximum(jnp.abs(value), floor)
    periodic = config.periodic_tol is None or not field.repeats
    not_periodic = jnp.asarray(False) if periodic else ~(spread <= config.periodic_tol)
    checks = [
        (Status.diverged, runaway(monitor), t_transient),
        (Status.diverged, runaway(phi_max), times),
        # A geometrically exact tail: a large slope is no reason to distrust it.
        (Status.large_slope, (max_slope > SLOPE_LIMIT) & (not config.tail.exact_at_any_slope),
         times),
    ]
    if orbit is None:
        checks.append((Status.not_periodic, not_periodic, times[-1]))
    else:
        # An orbit that does not attract, or only within longer than `max_relaxation`
        # (`Result.stats.orbit.relaxation`; a NaN multiplier, not estimated, passes both).
        relaxation = relaxation_periods(orbit["multiplier"]) * s.period  # s
        checks += [(Status.not_converged, ~orbit["converged"], times[-1]),
                   (Status.unstable, orbit["multiplier"] >= 1, times[-1]),
                   (Status.inaccurate, ~orbit["precise"], times[-1]),
                   (Status.slow_relaxation, relaxation > orbit["max_relaxation"],
                    times[-1])]
    return {"checks": checks, "max_slope": jnp.max(max_slope), "max_field_angle": jnp.max(angle),
            "cycle_spread": spread}


def fallback_periods(n_transient, config, transient):
    """The fallback's long transient, periods: the warm-up `n_transient` plus the engine's
    budget (`PeriodicOrbit.max_iterations`) or `transient` (the physics' transient),
    whichever is longer, rounded up to a multiple of 64 so that few programs are compiled."""
    budget = max(n_transient + config.steady_state.max_iterations, transient)
    return 64 * -(-budget // 64)


def asynchronous_fallback(robot, fluid, field, config, n_transient):
    """Settle a concrete run that the periodic-orbit engine did not converge on.

    A very slow alignment (a weak torque: relaxation times of hundreds of periods) can leave
    the warm-up far from the orbit, where the engine fails; a motion that is not period-T has
    no orbit at all. So: integrate a long transient (`Transient`: the warm-up plus the engine's
    budget of periods or `transient_cycles`, whichever is longer, rounded up to a multiple of
    64 so that few programs are compiled), then solve for the orbit again from its end. If
    that converges, its `Result` is returned (status ok, or `inaccurate` where the orbit's
    error bound is too large; `transient_time` counting the long transient). If not, the
    transient's `ASYNC_CYCLES` averaged periods decide: cycles that repeat within
    `periodic_tol` give `ok` (the transient's own numbers), cycles that do not but whose
    `ASYNC_BLOCKS` block means agree within `ASYNC_TOL` give `asynchronous` (the long-time
    means), a failure of the transient (diverged, large slope) is returned as it is;
    otherwise None (the point stays `not_converged`). A transient shorter than one
    relaxation time (`transient_cycles` with decay 1, uncapped) gets no verdict: a slow
    drift passes both tests while the state is still far from where it goes (the SPEC box's
    stiff, long tail in 20 Pa s at 100 Hz: relaxation ~1e4 periods, its cycles agree within
    0.1 % of the speed floor after 512 periods at 3.0 um/s, and the transient is at 0.13 um/s
    after 24 000)."""
    first = fallback_periods(n_transient, config, transient_cycles(robot, fluid, field))
    long_config = dataclasses.replace(config, steady_state=Transient(), n_cycles=ASYNC_CYCLES,
                                      periodic_tol=None)
    floor = SPEED_FLOOR * float(np.asarray(robot.tail_length)) * float(
        np.asarray(field.frequency))
    tol = 0.01 if config.periodic_tol is None else config.periodic_tol
    period = 1.0 / field.frequency
    relaxation = transient_cycles(robot, fluid, field, decay=1.0, max_cycles=np.iinfo(
        np.int32).max)
    # A transient still drifting after the first long run gets one four times as long.
    for n_long in (first, 4 * first):
        long = plain_run(robot, fluid, field, long_config, n_long, full=True)
        if Status(int(long.status)) is not Status.ok:
            return long
        again = plain_run(robot, fluid, field, config, 0, full=True, start=long.orbit_state)
        if Status(int(again.status)) in (*FOUND, Status.inaccurate):
            # Found; an inaccurate orbit (its error bound too large, `PeriodicOrbit.max_error`)
            # is not made better by the transient, which is no nearer to it.
            return eqx.tree_at(lambda r: r.transient_time, again,
                               again.transient_time + n_long * period)
        if n_long < relaxation:
            continue
        verdict = classify_cycles(np.asarray(long.cycle_speeds), floor, tol)
        if verdict is Status.ok:
            return long  # periodic: the transient found what the engine did not
        if verdict is Status.asynchronous:
            return eqx.tree_at(lambda r: r.status, long,
                               jnp.asarray(Status.asynchronous, jnp.int32))
    return None


def classify_cycles(speeds, floor, periodic_tol):
    """The verdict on a long transient's per-cycle speeds (m/s): `Status.ok` if they all
    agree with their mean within `periodic_tol` of max(|mean|, `floor`), `Status.asynchronous`
    if they do not but the means of `ASYNC_BLOCKS` equal blocks do within `ASYNC_TOL` and do
    not drift (block means in monotone order over more than a tenth of that: a slow transient
    still relaxing, measured at a soft 0.8 mm tail in the SPEC box), else None (not settled)."""
    speeds = np.asarray(speeds, float)
    mean = float(np.mean(speeds))
    scale = max(abs(mean), floor)
    if np.max(np.abs(speeds - mean)) <= periodic_tol * scale:
        return Status.ok
    blocks = speeds.reshape(ASYNC_BLOCKS, -1).mean(axis=1)
    steps = np.diff(blocks)
    drifting = ((np.all(steps > 0) or np.all(steps < 0))
                and abs(blocks[-1] - blocks[0]) > 0.1 * ASYNC_TOL * scale)
    if np.max(np.abs(blocks - mean)) <= ASYNC_TOL * scale and not drifting:
        return Status.asynchronous
    return None


def settle_unconverged(robot, fluid, field, config, n_transient, status):
    """The asynchronous fallback's `Result` for a concrete, unconverged engine run, or None."""
    if (concrete_status(status) is not Status.not_converged
            or not config.steady_for(field).fallback):
        return None
    try:
        return asynchronous_fallback(robot, fluid, field, config, n_transient)
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError,
            TypeError):  # parameters traced although the status is not: leave it
        return None


class FreeSwimmer(AbstractProblem):
    """The free swimmer: `simulate` (`full`, a `Result`) and `mean_speed` (its speed; with
    `throw=False`, (speed, status))."""

    full: bool = eqx.field(static=True)

    def transient(self, robot, fluid, field, config):
        return _resolve_transient(robot, fluid, field, config)

    def run(self, robot, fluid, field, config, n_transient, start, full=None, checked=False):
        return plain_run(robot, fluid, field, config, n_transient,
                    full=self.full if full is None else full, start=start, checked=checked)

    def check(self, robot, fluid, field):
        check_concrete(robot, fluid, field)

    def settle(self, robot, fluid, field, config, n_transient, out):
        settled = settle_unconverged(robot, fluid, field, config, n_transient, out.status)
        return out if settled is None else settled

    def value(self, out):
        return out.mean_speed if isinstance(out, Result) else out.speed

    def full_after(self, out):
        # A settled run is a `Result`: so are its refined runs.
        return self.full or isinstance(out, Result)

    def with_estimate(self, refined, first, estimate, status):
        if self.full:
            return _with_estimate(refined, first, estimate, status)
        value = self.value(refined)
        return Outcome(speed=value, status=jnp.asarray(status, jnp.int32),
                       failure_time=jnp.asarray(jnp.nan, jnp.result_type(value)),
                       orbit_state=integrator_state(refined.orbit_state))

    def report(self, out, throw):
        if self.full:
            if throw:  # attached to the speed, so that under jit the check is in the output
                out = eqx.tree_at(lambda r: r.mean_speed, out,
                                  raise_or_flag(out.mean_speed, out.status, out.failure_time))
            return out
        speed, status = self.value(out), out.status
        if throw:
            return raise_or_flag(speed, status, out.failure_time)
        return jnp.where(usable(status), speed, jnp.nan), status


def _with_estimate(result, first, estimate, status):
    """`result` (a refined or the first `Result`) with the estimate and the status, its
    `transient_time` counting the periods that led to it."""
    nan = float("nan")
    e = (nan, nan, nan) if estimate is None else (estimate.bound, estimate.time,
                                                  estimate.space)
    dtype = result.mean_speed.dtype
    extra = 0.0 if result is first else first.transient_time
    error = SpeedError(*(jnp.asarray(v, dtype) for v in e))
    return eqx.tree_at(lambda r: (r.stats.speed_error, r.status, r.transient_time), result,
                       (error, jnp.asarray(status, jnp.int32), result.transient_time + extra))


def choose_resolution(robot, fluid, field, config=None):
    """The `SimConfig` at the resolution that meets `config.accuracy` (default "auto": 0.5 %)
    for this point, with error control off (`accuracy=None`): pass it to runs of this point
    inside jit / vmap, where the resolution cannot adapt. Concrete parameters.

    **Returns:** `(config, result)`: the chosen config and the controlled `Result` (check its
    `status`: `inaccurate` where the target was not met; `speed_error`, m/s)."""
    config = SimConfig() if config is None else config
    result = simulate(robot, fluid, field, config, throw=False)
    chosen = _accuracy.at_resolution(config, result.n_nodes, result.steps_per_cycle)
    return chosen, result


def simulate(robot, fluid, field, config=None, *, throw=True, start=None) -> Result:
    """Simulate the robot swimming in `fluid` under `field` (SPEC 1, 3).

    **Arguments:**
    - `robot`: `Robot`; `fluid`: `Fluid`; `field`: any `AbstractField` (planar, helical,
      switching or your own); `config`: `SimConfig` (default `SimConfig()`).
    - `throw`: raise `SimulationError` if the run did not end `ok` (see `Status`). With
      `throw=False` the `Result` is returned as computed: check `Result.status` before using
      its numbers.
    - `start`: `Result.orbit_state` of a run at nearby parameters: the periodic-orbit solve
      starts from it instead of from a warm-up at rest (continuation; `PeriodicOrbit` only;
      `n_transient` and `PeriodicOrbit.warmup` are then not used). It must have the run's
      `n_nodes` (a ValueError otherwise); at other steps per cycle it is a poorer first guess.

    **Returns:** a `Result` with the trajectory, orientation, tail shapes of the averaged
    cycles, the diagnostics of SPEC 1.9 and the failure status. `Result.n_transient` records
    the transient used.

    Error control (`SimConfig.accuracy`, default "auto": 0.5 % at the default resolution): a
    concrete periodic-orbit run estimates its discretisation error and is refined until the
    estimate is under the target (`_accuracy`); the `Result` is the refined run's
    (`Result.n_nodes`, `Result.steps_per_cycle`) with its `speed_error`, or `inaccurate`.

    Derivatives: under `jax.grad`, `jax.value_and_grad` or `jax.jacfwd` (without `jit`) the
    call runs as it does undifferentiated, and its derivative is that of the run it returns
    (at the resolution the control accepted). Under `jit` and `vmap` nothing is concrete:
    the run is at `config`'s resolution without error control, and `n_transient` must be set;
    `choose_resolution` gives a point's controlled resolution to use there.
    """
    return entry(FreeSwimmer(full=True), robot, fluid, field, config, throw, start)


def mean_speed(robot, fluid, field, config=None, *, throw=True, start=None):
    """Mean swimming speed along the heading, m/s: a differentiable, vmappable JAX scalar.

    Net displacement of the head centre along `field.heading_vector()` over `config.n_cycles`
    periods after the transient, divided by their duration (SPEC 1.9).

    With `throw=True` (default) a run that does not end `ok` raises (`SimulationError`, or
    an equinox runtime error under jit / vmap / grad, naming the status). With `throw=False`
    returns `(speed, status)`: speed NaN where the status is not usable (`Status.usable`:
    `ok`, or `asynchronous`, whose speed is a long-time mean), so one bad point does not stop
    a batch. A concrete run that the engine does not converge on is settled by a long transient
    (`asynchronous_fallback`), and one with an accuracy target is error-controlled as in
    `simulate` (the speed is the refined run's). `start`: as for `simulate`. Derivatives
    and traced calls: as for `simulate` (`jax.grad` of this function is the derivative of
    what it returns; under `jit` / `vmap`, `config`'s resolution).
    """
    return entry(FreeSwimmer(full=False), robot, fluid, field, config, throw, start)
