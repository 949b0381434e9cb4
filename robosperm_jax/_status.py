"""Failure status of a simulation, in the manner of diffrax's RESULTS.

Every simulation ends with one `Status` code, an integer array so that it survives jit and
vmap. The checks, in order of precedence (the first that fails is reported):

- `diverged`: a non-finite state, or a tail deflection beyond `RUNAWAY_DEFLECTION` tail
  lengths (a runaway: no elastic tail of length L can be deflected by more than L).
- `large_slope` (outside the model): the body-frame tail slope |dphi/dq| exceeds
  `SLOPE_LIMIT` = 1 (45 degrees) in the averaged cycles. The small-deflection graph
  p = [-q, phi_y, phi_z] (Eq 3, SPEC 1.3-1.4) takes ds/dq = 1 and the curvature as phi_qq;
  at slope 1 the arclength of a segment is sqrt(2) = 1.41 times its q-length and the true
  curvature phi_qq / (1 + phi_q^2)^(3/2) is 2.8 times smaller than the model's, so the drag
  and the bending load are both wrong by tens of percent. The paper's robot at its own
  actuation reaches 0.86-0.91 (1 Hz, 1 Pa s): inside, but near the edge.
- (`step_out`, code 3, is retired and never reported: how closely the head follows the field is
  physics, not a failure. A weakly driven robot whose heavy head hangs below the field, or
  whose head slips behind a rotating field, is in a well-defined (usually periodic) state whose
  speed, sinking and drift are reported with `Result.max_field_angle`, the largest angle
  between the head axis and the field, as the diagnostic of how far the head lags; beyond
  `STEP_OUT_ANGLE` = 90 degrees the field's torque no longer pulls the head forward. The
  code stays so that results stored with it still decode.)
- `not_periodic`: the averaged cycles' speeds differ from their mean by more than
  `SimConfig.periodic_tol` (default 1 %) of max(|U|, 1e-3 L f): the transient was too short,
  or the motion is not periodic. Not checked for a `SwitchingField`, whose two halves differ
  by design, nor when `periodic_tol` is None. Transient runs only (`Transient`).
- `not_converged`: the periodic-orbit engine (`PeriodicOrbit`, the default) did not bring the
  residual of the period map under its tolerance, or the field has a gradient (the forces
  then depend on the position and the motion does not repeat: use `Transient`).
- `unstable`: the periodic-orbit engine found an orbit (its residual under tolerance) that
  does not attract: the period map's slowest multiplier at it (`Result.stats.orbit.multiplier`,
  `PeriodicOrbit.multiplier_steps`) has modulus >= 1, so no run that starts off the orbit
  reaches it, and its numbers are not the robot's state. Where the field no longer steers
  the robot (a weak field and a hanging head, whose turn about the vertical is then nearly a
  symmetry), the multiplier sits at 1 within the estimate's error and the state the robot
  shows depends on where it started.
- `inaccurate`: error control (`SimConfig.accuracy`) could not bring the estimated
  discretisation error under its target, or the periodic orbit was found to its residual
  tolerance but its error bound (`Result.orbit_error`, with `PeriodicOrbit(error_check=True)`)
  is above `PeriodicOrbit.max_error`.
- `slow_relaxation` (its numbers are valid): the orbit attracts, but so slowly that a run
  lasting `PeriodicOrbit.max_relaxation` seconds (default a minute) is still more than 1 / e
  of its start's distance from it: its relaxation time (`Result.stats.orbit.relaxation`
  periods) exceeds that. Its numbers are the eventual state; a robot observed for a shorter
  time shows its transient. Error control acts on it as on an ok orbit.
- `asynchronous` (its numbers are valid): the engine found no period-T orbit, and a long
  transient (`ASYNC_CYCLES` periods after the engine's) shows why: its cycles differ from one
  another (quasi-periodic or asynchronous motion), while the means of its `ASYNC_BLOCKS`
  blocks agree within `ASYNC_TOL`. The numbers are then those long-time means. Decided for
  concrete values by `simulate`, `mean_speed` and `sweep` (inside jit / vmap / grad such a
  point stays `not_converged`).
"""

import enum

import jax.numpy as jnp

RUNAWAY_DEFLECTION = 10.0  # tail lengths
SLOPE_LIMIT = 1.0  # |dphi/dq|, -
STEP_OUT_ANGLE = 0.5 * jnp.pi  # rad
SPEED_FLOOR = 1e-3  # body lengths per cycle: the scale below which speeds count as zero
ASYNC_CYCLES = 48  # periods averaged by the asynchronous fallback
ASYNC_BLOCKS = 4  # blocks whose means must agree
ASYNC_TOL = 0.01  # of max(|U|, SPEED_FLOOR L f)


class Status(enum.IntEnum):
    """Outcome of a simulation. `Status(int(result.status))` names a concrete code."""

    ok = 0
    diverged = 1
    large_slope = 2
    step_out = 3
    not_periodic = 4
    not_converged = 5
    asynchronous = 6
    inaccurate = 7
    unstable = 8
    slow_relaxation = 9

    @property
    def usable(self) -> bool:
        """Whether the run's numbers hold: `ok`, `asynchronous` (long-time means) or
        `slow_relaxation` (the eventual state)."""
        return self in USABLE

    @property
    def found(self) -> bool:
        """Whether the run is a periodic orbit that the robot approaches, found to its
        tolerance: `ok` or `slow_relaxation` (what the error control acts on)."""
        return self in FOUND

    @property
    def category(self) -> str:
        """'ok', 'asynchronous', 'inaccurate', 'slow_relaxation', 'unstable', 'diverged' or
        'outside_model'."""
        if self in (Status.ok, Status.asynchronous, Status.inaccurate, Status.unstable,
                    Status.slow_relaxation):
            return self.name
        return "diverged" if self is Status.diverged else "outside_model"

    @property
    def message(self) -> str:
        return _MESSAGES[self]


_MESSAGES = {
    Status.ok: "ok",
    Status.diverged: "diverged: the state became non-finite or the tail deflection ran away "
                     f"(> {RUNAWAY_DEFLECTION:g} tail lengths)",
    Status.large_slope: f"outside_model: tail slope |dphi/dq| > {SLOPE_LIMIT:g} (45 degrees), "
                        "beyond the small-deflection model (Eq 3)",
    Status.step_out: "retired (never reported): the head more than 90 degrees behind the field, "
                     "now an ok state with Result.max_field_angle > 90 degrees",
    Status.not_periodic: "outside_model: no periodic state, the averaged cycles' speeds differ "
                         "by more than SimConfig.periodic_tol",
    Status.not_converged: "not_converged: the periodic-orbit solve did not reach its tolerance "
                          "(PeriodicOrbit.tol) within PeriodicOrbit.max_iterations periods",
    Status.asynchronous: "asynchronous: no period-T orbit; the numbers are long-time means over "
                         f"{ASYNC_CYCLES} periods, whose {ASYNC_BLOCKS} blocks agree within "
                         f"{ASYNC_TOL:.0%}",
    Status.inaccurate: "inaccurate: the estimated discretisation error of the mean speed is "
                       "above SimConfig.accuracy at the finest resolution tried (or could not "
                       "be estimated; Result.speed_error holds the estimate), or the periodic "
                       "orbit's error bound Result.orbit_error is above "
                       "PeriodicOrbit.max_error (PeriodicOrbit(error_check=True))",
    Status.unstable: "unstable: the periodic orbit found does not attract (the period map's "
                     "slowest multiplier, Result.stats.orbit.multiplier, is >= 1): no run "
                     "reaches it, and where the field no longer steers the robot its state "
                     "depends on where it started",
    Status.slow_relaxation: "slow_relaxation: the orbit attracts, but its relaxation time "
                            "(Result.stats.orbit.relaxation periods) exceeds "
                            "PeriodicOrbit.max_relaxation; the numbers are the eventual state",
}
MESSAGES = tuple(_MESSAGES[s] for s in Status)
USABLE = (Status.ok, Status.asynchronous, Status.slow_relaxation)
FOUND = (Status.ok, Status.slow_relaxation)


class SimulationError(RuntimeError):
    """A simulation did not end `ok` and `throw=True`: `.status` holds the `Status`."""

    def __init__(self, status, failure_time=None):
        self.status = Status(int(status))
        self.failure_time = failure_time
        when = ("" if failure_time is None or not jnp.isfinite(failure_time)
                else f" (at t = {float(failure_time):.4g} s)")
        super().__init__(f"simulation {self.status.message}{when}; pass throw=False to get "
                         "NaN and the status instead")


def first_failure(checks, dtype):
    """(status code, time of the first offending instant) from `checks`, a sequence of
    (Status, bad, times) in order of precedence, `bad` a bool array over the instants `times`
    (s); (ok, NaN) when none fails."""
    status = jnp.asarray(Status.ok, jnp.int32)
    when = jnp.asarray(jnp.nan, dtype)
    for code, bad, times in reversed(checks):  # the first in precedence is applied last
        bad, times = jnp.ravel(bad), jnp.ravel(jnp.asarray(times, dtype))
        if bad.size == 0:  # no instants (no transient): nothing to check
            continue
        hit = jnp.any(bad)
        status = jnp.where(hit, jnp.int32(code), status)
        when = jnp.where(hit, times[jnp.argmax(bad)], when)
    return status, when
