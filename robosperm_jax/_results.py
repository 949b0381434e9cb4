"""What a free run returns: its `Result` (and the smaller `Outcome` of a speed-only run), and the
lab-frame geometry both are assembled with."""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from ._integrate import State
from ._status import Status


class OrbitState(eqx.Module):
    """Where a run's averaged cycles start: pass it as `start=` to a run at nearby parameters
    and the same resolution (`simulate`, `mean_speed`, `tethered`) and the periodic-orbit
    solve continues from it, without a warm-up. Opaque: what it holds is the integrator's
    state in its scaled units, which may change between versions; `n_nodes` says the
    resolution it belongs to."""

    state: State

    @property
    def n_nodes(self) -> int:
        """The tail nodes of the run it came from."""
        return self.state.phi.shape[-2] + 1


def integrator_state(start):
    """The integrator's `State` of a `start=` (an `OrbitState`, or a `State` itself)."""
    return start.state if isinstance(start, OrbitState) else start


def alias(path, unit=None):
    """A read-only property returning the attribute at the dotted `path` (a statistic's name
    from before it was nested)."""
    names = path.split(".")

    def get(self):
        for name in names:
            self = getattr(self, name)
        return self

    return property(get, doc=f"`{path}`" + (f", {unit}." if unit else "."))


class OrbitStats(eqx.Module):
    """How the periodic state was reached (`Result.stats.orbit`): the periodic-orbit solve's
    statistics; NaN (iterations 0) for a run that solves no orbit (`Transient`)."""

    residual: Array  # max |Phi(z) - z| of the periodic state, scaled units (`_steady.periodic`)
    error: Array  # bound on the periodic state's distance from the orbit, scaled units as
    #   `residual`: max(|Phi(z) - z|_2, tol) |(I - dPhi/dz)^-1| (NaN unless
    #   `PeriodicOrbit(error_check=True)`; above `PeriodicOrbit.max_error`: inaccurate)
    iterations: Array  # int32, periods of the periodic-orbit solve
    roll_rate: Array  # rad/s, the body's turn about its head axis per unit time in the
    #   periodic state (a symmetry: the lab geometry repeats; NaN for a held robot)
    multiplier: Array  # -, modulus of the period map's slowest multiplier at the orbit
    #   (`_steady.periodic.anderson`'s probes; >= 1: the orbit does not attract; NaN: not
    #   estimated, `PeriodicOrbit.multiplier_steps` 0)
    relaxation: Array  # periods, -1 / ln |multiplier|: how many periods a deviation from the
    #   orbit takes to shrink by e (inf where the multiplier is >= 1)


class SpeedError(eqx.Module):
    """The error control's estimate of `mean_speed`'s discretisation error U - U*, m/s
    (`Result.stats.speed_error`, `_accuracy`); NaN where not estimated (`SimConfig.accuracy`
    None, a transient run, or a traced one)."""

    bound: Array  # m/s, |time| + |space|
    time: Array  # m/s, signed estimate of the time-step part
    space: Array  # m/s, signed estimate of the node-spacing part


class Stats(eqx.Module):
    """A run's statistics (`Result.stats`): the orbit's solve and the error estimate."""

    orbit: OrbitStats
    speed_error: SpeedError


def orbit_stats(orbit, dtype, period=None):
    """`OrbitStats` from `steady_run`'s orbit dict (None for a run that solves no orbit);
    the roll rate from the orbit's roll per `period` (s; None: not reported)."""
    nan = jnp.asarray(jnp.nan, dtype)
    if orbit is None:
        return OrbitStats(residual=nan, error=nan, iterations=jnp.asarray(0, jnp.int32),
                          roll_rate=nan, multiplier=nan, relaxation=nan)
    rho = orbit["multiplier"]
    return OrbitStats(residual=orbit["residual"], error=orbit["error"],
                      iterations=orbit["iterations"],
                      roll_rate=nan if period is None else orbit["roll"] / period,
                      multiplier=rho, relaxation=relaxation_periods(rho))


def relaxation_periods(multiplier):
    """-1 / ln |multiplier|, periods (inf where |multiplier| >= 1, NaN where NaN)."""
    rho = jnp.abs(multiplier)
    return jnp.where(rho < 1, -1.0 / jnp.log(jnp.where(rho < 1, rho, 0.5)),
                     jnp.where(jnp.isnan(rho), jnp.nan, jnp.inf))


def no_estimate(dtype):
    nan = jnp.asarray(jnp.nan, dtype)
    return SpeedError(bound=nan, time=nan, space=nan)


class Outcome(eqx.Module):
    """What `plain_run(..., full=False)` returns: the speed, the failure status, and the state the
    averaged cycles start from (for continuation)."""

    speed: Array  # m/s
    status: Array  # int32 Status code
    failure_time: Array  # s (NaN when ok)
    orbit_state: State  # integrator state at the start of the averaged cycles


class Result(eqx.Module):
    """Output of `simulate`. Positions in m, times in s, lab frame unless said otherwise.

    Saved samples cover the averaged cycles: S = n_cycles * shapes_per_cycle + 1 instants.
    The core is the motion, its mean speed and diagnostics, and the status; `stats` nests
    how the periodic state was found and the speed's error estimate (`Stats`; read also by
    their former names, `orbit_residual`, `speed_error`, ...); `orbit_state` is the opaque
    start of a continued run.
    """

    time: Array  # (S,) s
    head_position: Array  # (S, 3) head centre, m (the trajectory)
    junction_position: Array  # (S, 3) head-tail junction, m
    orientation: Array  # (S, 3, 3) lab <- body rotation
    tail_shape: Array  # (S, N, 3) tail nodes in the body frame, m ([-q, phi_y, phi_z] for the
    #   small-deflection beam; the link chain's nodes for the rod)
    mean_speed: Array  # m/s, along the heading (positive: head first)
    mean_velocity: Array  # (3,) m/s, head centre, lab
    cycle_speeds: Array  # (n_cycles,) m/s, speed of each averaged cycle
    lateral_drift: Array  # m/s, horizontal velocity perpendicular to the heading
    sinking_velocity: Array  # m/s, downward (-z) velocity
    head_wobble: Array  # rad, largest angle between the head axis and the heading
    wave_amplitude: Array  # m, lab-observed tail wave at the tip (first harmonic)
    wavelength: Array  # m, of the lab-observed tail wave
    heading: Array  # (3,) unit swimming direction
    transient_time: Array  # s, simulated before averaging (n_transient periods)
    status: Array  # int32 `Status` code (0 = ok); see `robosperm_jax.Status`
    failure_time: Array  # s, first instant a check failed (NaN when ok)
    max_slope: Array  # largest body-frame tail slope |dphi/dq| in the averaged cycles, - (the
    #   rod: |t_lateral| / (-t_x) of its links)
    max_field_angle: Array  # rad, largest angle between the head axis and the field: how far
    #   the head lags it (beyond 90 degrees the field's torque no longer pulls it forward)
    cycle_spread: Array  # max |cycle speed - mean| / max(|U|, 1e-3 L f), -
    stats: Stats  # the orbit's solve and the error estimate (`Stats`)
    orbit_state: OrbitState  # where the averaged cycles start: a `start=` for a nearby run
    n_transient: int = eqx.field(static=True)  # cycles simulated before averaging
    n_nodes: int = eqx.field(static=True)  # the resolution this result was computed at
    steps_per_cycle: int = eqx.field(static=True)

    @property
    def status_name(self) -> str:
        """'ok', or the failure (a single, unbatched result)."""
        return Status(int(self.status)).name

    # The statistics by the names they had before `stats` (scripts written then keep working).
    speed_error = alias("stats.speed_error.bound", "m/s")
    speed_error_time = alias("stats.speed_error.time", "m/s")
    speed_error_space = alias("stats.speed_error.space", "m/s")
    orbit_residual = alias("stats.orbit.residual")
    orbit_error = alias("stats.orbit.error")
    orbit_iterations = alias("stats.orbit.iterations")
    roll_rate = alias("stats.orbit.roll_rate", "rad/s")

    def tail_lab(self):
        """(S, N, 3) tail node positions in the lab, m."""
        return lab_points(self.junction_position, self.orientation, self.tail_shape)


def across_heading(heading):
    """(e1, e2, horizontal): unit vectors across `heading`, e1 horizontal (y for heading x) and
    e2 = heading x e1; for a vertical heading (horizontal False) e1 is the lab y axis."""
    side = jnp.cross(jnp.array([0.0, 0.0, 1.0], heading.dtype), heading)
    side_norm = jnp.linalg.norm(side)
    horizontal = side_norm > 1e-12
    e1 = jnp.where(horizontal, side / jnp.where(horizontal, side_norm, 1.0),
                   jnp.array([0.0, 1.0, 0.0], heading.dtype))
    return e1, jnp.cross(heading, e1), horizontal


def lab_points(junction, rot, body_points):
    """Body-frame points (S, N, 3) of a robot at `junction` (S, 3) turned by `rot` (S, 3, 3)."""
    return junction[:, None, :] + jnp.einsum("sab,snb->sna", rot, body_points)
