"""What a free run returns: its `Result` (and the smaller `Outcome` of a speed-only run), and the
lab-frame geometry both are assembled with."""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from ._integrate import State
from ._status import Status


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
    orbit_residual: Array  # max |Phi(z) - z| of the periodic state (scaled units; NaN for a
    #   transient run), `_steady.periodic`
    orbit_error: Array  # bound on the periodic state's distance from the orbit, scaled units
    #   as orbit_residual: max(|Phi(z) - z|_2, tol) |(I - dPhi/dz)^-1| (NaN unless
    #   `PeriodicOrbit(error_check=True)`; above `PeriodicOrbit.max_error`: inaccurate)
    orbit_iterations: Array  # int32, periods of the periodic-orbit solve (0 for a transient)
    roll_rate: Array  # rad/s, the body's turn about its head axis per unit time in the
    #   periodic state (a symmetry: the lab geometry repeats; NaN for a transient run)
    orbit_state: State  # integrator state (scaled units) at the start of the averaged cycles:
    #   pass it as `start=` to a run at nearby parameters to continue from this orbit
    speed_error: Array  # m/s, the bound |time part| + |space part| on mean_speed's
    #   discretisation error (`_accuracy`; NaN where not estimated: SimConfig.accuracy None,
    #   a transient run, or a traced one)
    speed_error_time: Array  # m/s, signed estimate of the time-step part of U - U*
    speed_error_space: Array  # m/s, signed estimate of the node-spacing part of U - U*
    n_transient: int = eqx.field(static=True)  # cycles simulated before averaging
    n_nodes: int = eqx.field(static=True)  # the resolution this result was computed at
    steps_per_cycle: int = eqx.field(static=True)

    @property
    def status_name(self) -> str:
        """'ok', or the failure (a single, unbatched result)."""
        return Status(int(self.status)).name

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
