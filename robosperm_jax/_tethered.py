"""Tethered robots: the head-tail junction held fixed, the thrust on the holder.

The holder pins the junction, the head's rear pole where the tail is clamped (V = 0 in Eq 7):
its force balance is replaced by that constraint, and the force the holder must supply is
the rows' residual. The head's angle is either
- free about the pin and driven by the field's magnetic torque (any `AbstractField`), the
  torque balance of Eq 7 unchanged, so the holder exerts no torque; or
- prescribed, `PrescribedAngle`: the clamp angle theta(t) = amplitude sin(2 pi f t) about the
  lab z axis, the heading along x. The holder then also supplies the torque. With the pin at
  the clamp this is the classic clamped-filament problem (Wiggins & Goldstein 1998, PRL 80,
  3879), whose thrust is the tail's share `tail_thrust`.

Signs: `mean_thrust` is the net force of fluid, field and gravity on the robot along the
heading (minus the holder's force): positive when the robot pushes head first, as a free
swimmer with positive `mean_speed` does. `mean_torque` is the torque of the same loads about
the junction (lab frame), which the holder balances.
"""

import dataclasses
import functools
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from . import _accuracy
from ._diagnostics import wave_fit
from ._driver import AbstractProblem, entry, raise_or_flag
from ._fields import AbstractField, to_array
from ._hydrodynamics.resistance import rft_coefficients
from ._integrate import initial_state
from ._params import SimConfig
from ._results import (
    OrbitState,
    OrbitStats,
    across_heading,
    alias,
    integrator_state,
    lab_points,
    orbit_stats,
)
from ._simulate import (
    fallback_periods,
    guarded,
    status_checks,
    steady_run,
    tail_setup,
)
from ._status import FOUND, Status, first_failure
from ._steady import Transient
from ._steady.relaxation import MIN_WARMUP, transient_cycles
from ._validate import check_range


class PrescribedAngle(eqx.Module):
    """A clamp angle prescribed in time: theta(t) = amplitude sin(2 pi frequency t), a rotation
    about the lab z axis of the head (heading along x at theta = 0).

    **Arguments:**
    - `frequency`: Hz. Default 1.0.
    - `amplitude`: theta0, rad, in (0, pi/2). Default 0.1.
    """

    frequency: Array = eqx.field(default=1.0, converter=to_array)
    amplitude: Array = eqx.field(default=0.1, converter=to_array)

    repeats: ClassVar[bool] = True  # its motion repeats every period (`AbstractField.repeats`)

    def __check_init__(self):
        check_range("PrescribedAngle", "frequency", self.frequency, "Hz", 0.0)
        check_range("PrescribedAngle", "amplitude", self.amplitude, "rad", 0.0, jnp.pi / 2,
                    hi_open=True)

    def angle(self, t):
        """theta at time t (s), rad."""
        return self.amplitude * jnp.sin(2 * jnp.pi * self.frequency * t)


class _NoField(AbstractField):
    """B = 0 (a prescribed drive has no field; gravity still acts). The run's steady state sees
    this field: the drive sets the head's orientation (`AbstractField.prescribes_orientation`)."""

    prescribes_orientation: ClassVar[bool] = True
    frequency: Array
    gradient: Array = eqx.field(default_factory=lambda: jnp.zeros((3, 3)))

    def __call__(self, t):
        return jnp.zeros(3, jnp.result_type(self.frequency, float))

    def heading_vector(self):
        return jnp.array([1.0, 0.0, 0.0], jnp.result_type(self.frequency, float))

    def reference_strength(self):
        return jnp.zeros((), jnp.result_type(self.frequency, float))


class TetheredResult(eqx.Module):
    """Output of `tethered` (SI units, lab frame unless said otherwise). Samples cover the
    averaged cycles: S = n_cycles * shapes_per_cycle + 1 instants."""

    time: Array  # (S,) s
    orientation: Array  # (S, 3, 3) lab <- body rotation of the head
    tail_shape: Array  # (S, N, 3) body frame, m
    tail_position: Array  # (S, N, 3) lab, m (junction at the origin)
    thrust: Array  # (S,) N, net load on the robot along the heading
    tail_thrust_series: Array  # (S,) N, the tail's drag alone along the heading
    torque: Array  # (S, 3) N m about the junction
    mean_thrust: Array  # N, averaged over the cycles (trapezoid in time)
    tail_thrust: Array  # N, the tail's share of mean_thrust
    mean_torque: Array  # (3,) N m
    tip_amplitude: Array  # m, first harmonic of the tip's motion across the heading
    heading: Array  # (3,) unit
    status: Array  # int32 `Status` code
    failure_time: Array  # s (NaN when ok)
    max_slope: Array  # largest body-frame tail slope, -
    orbit_state: OrbitState  # where the averaged cycles start: a `start=` for a nearby run
    thrust_error: Array  # N, error bound of mean_thrust (error control; NaN without)
    orbit: OrbitStats  # the periodic-orbit solve's statistics, as `Result.stats.orbit`
    n_transient: int = eqx.field(static=True)
    n_nodes: int = eqx.field(static=True, default=0)  # the resolution it was run at
    steps_per_cycle: int = eqx.field(static=True, default=0)

    @property
    def status_name(self) -> str:
        """'ok', or the failure (a single, unbatched result)."""
        return Status(int(self.status)).name

    # The orbit's statistics by the names they had before `orbit` (scripts keep working).
    orbit_residual = alias("orbit.residual")
    orbit_error = alias("orbit.error")
    orbit_iterations = alias("orbit.iterations")


# The periodic-orbit engine's warm-up of a tethered run, relaxation times (`tethered_transient`):
# one, not a free run's `PeriodicOrbit.warmup_decay` (0.5). The pinned robot's start-up is
# more nonlinear: at planar 5 Pa s, 4 Hz (16 x 64) a plain iteration of the period map from
# the end of a half-time warm-up (7 periods) grows its residual for 8 more periods. Warm-up +
# solve periods at 16 x 64 (XLA's default flags), from 0.5 / 1 / 2 relaxation times: planar
# 5 Pa s, 4 Hz 27 / 46 / 42; helical 5 Pa s, 4 Hz 31 / 32 / 39; helical 10 Pa s, 8 Hz not
# converged within 150 / 72 / 119; planar 10 Pa s, 8 Hz 71 / 78 / 131 (a solve that does not
# converge costs the fallback's long transient, `_settled`). A prescribed angle's solve (3
# iterations) does not depend on it. From rest the warm-up and a first solve run at a quarter of
# the steps (`PeriodicOrbit.coarse`, as a free run's): at the default 24 x 128 the solve periods
# at 128 steps over six field-driven points (planar and helical; 1 Pa s 1 Hz, 5 Pa s 4 Hz,
# 10 Pa s 8 Hz) fell from 120 to 43 in all, the second call's time by 1.3-3.8x (planar 10 Pa s,
# 8 Hz: 727 -> 190 ms), the mean thrusts within 5e-7 of each other (the 1e-8 tolerance); a
# prescribed angle's solve at 5 Pa s, 4 Hz took 5 periods instead of 3, in 86 ms instead of 151.
WARMUP_DECAY = 1.0


def tethered_transient(robot, fluid, drive, decay=10.0, max_cycles=400):
    """Transient periods for a tethered run: `transient_cycles` for a field drive (the pinned
    head's magnetic alignment and the tail's relaxation); for a prescribed angle only the
    first clamped-free mode's relaxation, tau_e = C_n L^4 / (1.875^4 E I). `decay`:
    relaxation times, -; `max_cycles`: the cap, periods; returns an int, periods of the
    drive."""
    if isinstance(drive, AbstractField):
        return transient_cycles(robot, fluid, drive, decay, max_cycles)
    _, c_n = rft_coefficients(robot, fluid)
    tau_e = float(c_n) * float(robot.tail_length) ** 4 / (1.875**4 * float(
        robot.bending_stiffness))
    n = int(np.ceil(decay * tau_e * float(drive.frequency)))
    return int(min(max(n, 2), max_cycles))


@functools.partial(jax.jit, static_argnames=("config", "n_transient"))
def _run_tethered(robot, fluid, drive, config, n_transient, start=None):
    start = integrator_state(start)
    prescribed = isinstance(drive, PrescribedAngle)
    field = _NoField(frequency=drive.frequency) if prescribed else drive
    robot, fluid, field = guarded(robot, fluid, field)
    dtype = jnp.result_type(robot.tail_length, fluid.viscosity, field.frequency, float)
    s, grid, step = tail_setup(robot, fluid, field, config, dtype, hold=True,
                               drive_angle=drive.angle if prescribed else None)

    def make_step(theta, cfg=config):
        r, fl, fd, dr = theta
        return tail_setup(r, fl, fd, cfg, dtype, hold=True,
                          drive_angle=dr.angle if prescribed else None)[2]

    monitor, saved, orbit = steady_run(step, initial_state(field, config.n_nodes - 1, dtype),
                                       config, n_transient, field, make_step,
                                       (robot, fluid, field, drive), start)
    n_cycles = config.averaged_cycles(field)
    n_save = n_cycles * config.shapes_per_cycle
    k = config.shapes_per_cycle
    times = n_transient * s.period + jnp.arange(n_save + 1) * s.period / k
    heading = jnp.asarray(field.heading_vector(), dtype)
    force_unit = fluid.viscosity * s.length**2 / s.period
    torque_unit = force_unit * s.length
    # Loads on the robot (minus the holder's), body frame -> lab.
    net_f = jnp.einsum("sab,sb->sa", saved.rot, -saved.holder[:, :3]) * force_unit
    net_t = jnp.einsum("sab,sb->sa", saved.rot, -saved.holder[:, 3:]) * torque_unit
    tail_f = jnp.einsum("sab,sb->sa", saved.rot, saved.tail_force) * force_unit
    if orbit is not None:
        # The solved start state carries no loads of its own (`_steady.periodic.unpack` keeps the
        # warm-up's): the start of a periodic orbit is its end, in the lab frame.
        net_f, net_t, tail_f = (a.at[0].set(a[-1]) for a in (net_f, net_t, tail_f))
    thrust, tail_series = net_f @ heading, tail_f @ heading
    # Trapezoid mean over the averaged cycles (the samples span them end to end).
    def mean(a):
        return (jnp.sum(a[1:-1], axis=0) + 0.5 * (a[0] + a[-1])) / (a.shape[0] - 1)

    shape_body = config.tail.body_shapes(grid, saved.phi)
    origin = jnp.zeros((n_save + 1, 3), dtype)
    tail_lab = lab_points(origin, saved.rot, shape_body * s.length)
    e1, e2, _ = across_heading(heading)
    across = jnp.stack([tail_lab @ e1, tail_lab @ e2], axis=-1)[:-1]
    amp, _ = wave_fit(across, grid.q * s.length, k)
    mean_thrust = mean(thrust)
    cycle = jax.vmap(mean)(thrust.reshape(-1)[jnp.arange(n_cycles)[:, None] * k
                                              + jnp.arange(k + 1)[None, :]])
    floor = 1e-3 * s.c_n * force_unit  # C_n L (1e-3 L f): the drag of a slow tail
    checks = status_checks(s, field, grid, config, saved, monitor, times, mean_thrust, cycle,
                            floor, orbit)
    status, failure_time = first_failure(checks["checks"], dtype)
    return TetheredResult(
        time=times, orientation=saved.rot, tail_shape=shape_body * s.length,
        tail_position=tail_lab, thrust=thrust, tail_thrust_series=tail_series, torque=net_t,
        mean_thrust=mean_thrust, tail_thrust=mean(tail_series), mean_torque=mean(net_t),
        tip_amplitude=amp, heading=heading, status=status, failure_time=failure_time,
        max_slope=checks["max_slope"],
        orbit_state=OrbitState(jax.tree_util.tree_map(lambda a: jax.lax.stop_gradient(a[0]),
                                                      saved)),
        thrust_error=jnp.asarray(jnp.nan, dtype),
        orbit=orbit_stats(orbit, dtype),
        n_transient=n_transient,
        n_nodes=config.n_nodes, steps_per_cycle=config.steps_per_cycle)


def tethered(robot, fluid, drive, config=None, *, throw=True, start=None) -> TetheredResult:
    """Simulate the robot held at its head-tail junction (see the module docstring).

    **Arguments:**
    - `robot`, `fluid`: as for `simulate`.
    - `drive`: a field (`PlanarField`, `HelicalField`, any `AbstractField`: the magnetic torque
      turns the head about the pin) or a `PrescribedAngle`.
    - `config`: `SimConfig`; `n_transient=None` uses `tethered_transient`: its transient,
      or for the periodic-orbit engine (the default) a warm-up of one relaxation time
      (`PeriodicOrbit.warmup` overrides it). A solve that does not converge is settled by
      a long transient and a second solve (`PeriodicOrbit.fallback`; `_settled`).
    - `throw`: raise `SimulationError` unless the run is `Status.ok`.
    - `start`: `TetheredResult.orbit_state` of a tethered run at nearby parameters (the same
      drive kind and resolution): the periodic-orbit solve starts from it instead of from a
      warm-up at rest (continuation along a frequency or viscosity line; `PeriodicOrbit`
      only, a transient run ignores it; `n_transient` and `PeriodicOrbit.warmup` are then
      not used). It must have the run's `n_nodes`, as for `simulate`.

    **Returns:** a `TetheredResult` with `mean_thrust`, `tail_thrust` (N), `mean_torque`
    (N m) and `tip_amplitude` (m), their time series and the tail's shapes.

    Error control (`SimConfig.accuracy`, default "auto") acts on `mean_thrust` as `simulate`'s
    on the mean speed: its error bound, from the two companion orbits, is brought under the
    target, a fraction of max(|F|, 1e-3 C_n L^2 f) (the drag of a slow tail), by refining the
    resolution; `thrust_error` (N) and `n_nodes` / `steps_per_cycle` report it, and a run
    that cannot meet it is `Status.inaccurate`.
    """
    if not isinstance(drive, (AbstractField, PrescribedAngle)):
        raise ValueError(f"drive must be a field or a PrescribedAngle, got {type(drive).__name__}")
    return entry(HeldRobot(), robot, fluid, drive, config, throw, start)


class HeldRobot(AbstractProblem):
    """The robot held at its junction (`tethered`), for the one driver
    (`_driver.run_problem`): its value is the mean thrust."""

    def transient(self, robot, fluid, drive, config):
        if config.n_transient is not None:
            return config.n_transient
        if config.steady_for(drive).continuable:
            return (config.steady_state.warmup if config.steady_state.warmup is not None
                    else max(MIN_WARMUP, tethered_transient(robot, fluid, drive, WARMUP_DECAY)))
        return tethered_transient(robot, fluid, drive)

    def run(self, robot, fluid, drive, config, n_transient, start, full=None, checked=False):
        # One program for any accuracy target.
        return _run_tethered(robot, fluid, drive, dataclasses.replace(config, accuracy=None),
                             n_transient, start)

    def settle(self, robot, fluid, drive, config, n_transient, out):
        return _settled(robot, fluid, drive, dataclasses.replace(config, accuracy=None),
                        n_transient, out)

    def value(self, out):
        return out.mean_thrust

    def scale(self, robot, fluid, drive):
        _, c_n = rft_coefficients(robot, fluid)
        # The drag of a slow tail, C_n L^2 (1e-3 f L).
        floor = 1e-3 * float(c_n) * float(robot.tail_length) ** 2 * float(drive.frequency)
        return lambda f: max(abs(float(f)), floor)

    def with_estimate(self, refined, first, estimate, status):
        bound = float("nan") if estimate is None else estimate.bound
        dtype = refined.mean_thrust.dtype
        return eqx.tree_at(lambda r: (r.thrust_error, r.status), refined,
                           (jnp.asarray(bound, dtype), jnp.asarray(int(status), jnp.int32)))

    def report(self, out, throw):
        if throw:  # attached to the thrust, so that under jit the check is part of the output
            out = eqx.tree_at(lambda r: r.mean_thrust, out,
                              raise_or_flag(out.mean_thrust, out.status, out.failure_time))
        return out


def _settled(robot, fluid, drive, config, n_transient, res):
    """A concrete tethered run `res` that the periodic-orbit engine did not converge on,
    settled as `simulate`'s are (`_simulate.asynchronous_fallback`) but without its verdict
    on asynchronous motion: a long transient (the warm-up plus the engine's budget of
    periods or `tethered_transient`, whichever is longer, rounded up to a multiple of 64),
    then a second solve from its end. Returns that solve's run where it converges (ok, or
    `inaccurate` where its error bound is too large); else the transient where it failed
    (diverged, large slope), or where its cycles repeat within `SimConfig.periodic_tol` and
    it lasted at least one relaxation time; else `res` (`not_converged`). Without
    `PeriodicOrbit.fallback`, or for a run that converged, `res` as it is."""
    if (not config.steady_for(drive).fallback
            or not _accuracy.concrete((robot, fluid, drive))
            or Status(int(res.status)) is not Status.not_converged):
        return res
    n_long = fallback_periods(n_transient, config, tethered_transient(robot, fluid, drive))
    long = _run_tethered(robot, fluid, drive, dataclasses.replace(
        config, steady_state=Transient(),
        periodic_tol=config.periodic_tol or SimConfig.periodic_tol), n_long)
    if Status(int(long.status)) in (Status.diverged, Status.large_slope):
        return long
    again = _run_tethered(robot, fluid, drive, config, 0, start=long.orbit_state)
    if Status(int(again.status)) in (*FOUND, Status.inaccurate):
        return again
    relaxation = tethered_transient(robot, fluid, drive, decay=1.0,
                                    max_cycles=np.iinfo(np.int32).max)
    if Status(int(long.status)) is Status.ok and n_long >= relaxation:
        return long
    return res
