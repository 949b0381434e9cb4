"""Time integration: linearly implicit BDF2, scanned with `lax.scan` (SPEC 2).

The semi-discrete system (see `_model`) is stiff twice over: the bending term
(C_n h^4 / E I ~ 1e-9 s at 250 nodes) and the magnetic alignment of the head (rotational drag
/ (m B0), down to 1e-5 s in the SPEC's parameter box). The tail's short modes are slaved to the
slow motion, so the method must be *stiffly accurate*: a Rosenbrock method such as ROS2 is only
first order in those components (Prothero-Robinson analysis), which an earlier version showed
as a first-order error of the mean speed. BDF2 is L-stable and stiffly accurate.

Each step solves BDF2, y_{n+1} - 4/3 y_n + 1/3 y_{n-1} = 2/3 dt F(y_{n+1}), linearised once
(`_model.implicit_solve`):
- the geometry (tangents, |dp/dq|, node positions, orientation) is the second-order
  extrapolation 2 y_n - y_{n-1} to t_{n+1}: an O(dt^2) error, where lagging it would be O(dt);
- what is stiff is exactly implicit: the elastic load at phi_{n+1}, the drag of the new
  deformation rate, the rigid-body velocities of the force/torque balance (Eq 7), and the
  magnetic torque, linearised in the head's rotation about the extrapolated orientation (the
  rotation itself follows BDF2 with Omega_{n+1}).
That is one dense (2n + 6) linear system per step, solved directly: no iteration to converge
and no stability limit from either stiff part.

Orientation: R = R_n exp([theta]) with theta in local coordinates at R_n, so theta_n = 0 and
theta_{n-1} = -(the last step's increment), exactly.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from . import _rod
from ._banded import BANDED_FROM, BandedElastic
from ._model import implicit_solve
from ._rotation import expm_so3, orthonormalize, rotation_from_x

BDF2_BETA = 2.0 / 3.0  # y_{n+1} - 4/3 y_n + 1/3 y_{n-1} = 2/3 dt F(y_{n+1})


class State(eqx.Module):
    """Integrator state (lab frame; lengths in tail lengths)."""

    x: Array  # (3,) junction position
    rot: Array  # (3, 3) lab <- body rotation
    phi: Array  # (n, 2) tail deflections at nodes 1..N-1
    dx_prev: Array  # (3,) the last step's displacement x_n - x_{n-1} (increments keep float32
    #   positions accurate: x is only ever updated by one rounding per step)
    theta_prev: Array  # (3,) previous orientation in local coordinates at rot (-last increment)
    phi_prev: Array  # (n, 2) tail deflections one step earlier
    phi_acc: Array  # (n, 2) (phi - 2 phi_prev + phi_prev_prev) / dt^2 (Eq 3's inertia terms)
    velocity: Array  # (3,) V at this time, body frame (from the step's implicit balance)
    angular_velocity: Array  # (3,) Omega at this time, body frame
    holder: Array  # (6,) force and torque a tether supplies, body frame (zero when free)
    tail_force: Array  # (3,) the tail's drag on the robot, body frame (tethered runs only)


def initial_state(field, n, dtype):
    """Straight tail, junction at the origin, at rest, head along the field B(0) (along the
    heading if B(0) = 0): the robot sits aligned with the field before it starts to move."""
    b0 = jnp.asarray(field(0.0), dtype)
    norm = jnp.linalg.norm(b0)
    heading = jnp.where(norm > 0, b0 / jnp.where(norm > 0, norm, 1.0),
                        jnp.asarray(field.heading_vector(), dtype))
    zero = jnp.zeros((n, 2), dtype)
    return State(x=jnp.zeros(3, dtype), rot=rotation_from_x(heading), phi=zero,
                 dx_prev=jnp.zeros(3, dtype), theta_prev=jnp.zeros(3, dtype), phi_prev=zero,
                 phi_acc=zero, velocity=jnp.zeros(3, dtype),
                 angular_velocity=jnp.zeros(3, dtype), holder=jnp.zeros(6, dtype),
                 tail_force=jnp.zeros(3, dtype))


# A rotation extrapolated by more than ~0.3 rad per step (a field that jumps, as at a switch)
# would linearise the magnetic torque far from the head's true angle; the limiter leaves
# smooth motion untouched to O(|theta|^5) and so keeps the method second order.
THETA_LIMIT = 0.3  # rad


def _limited(theta):
    r = jnp.sum(theta**2) / THETA_LIMIT**2
    return theta / (1.0 + r * r) ** 0.25


def make_step(s, field, grid, elastic, dt, inertia=False, hold=False, angle=None, rod=False,
              banded=None):
    """One BDF2 step, `step(state, k) -> state` from t_k = k dt to t_{k+1} (t in periods).

    Tethered runs: `hold` pins the junction (V = 0); `angle(t)` (t in periods) prescribes
    the head's rotation about the lab z axis, applied exactly: Omega is the BDF2 rate that
    lands on angle(t_{n+1}), so the step's deformation rates see the same difference formula.

    The first step is backward Euler (no history yet): a one-off O(dt^2) error, where BDF2 from
    a state "at rest before t = 0" would leave an O(dt) one in the slow modes. With `inertia`,
    Eq 3's inertial terms enter at first order in their tiny size (SPEC 1.4): phi_tt is the
    change of the step-mean rate over the last step.

    With `rod` the tail is the Kirchhoff rod of `_rod` (its link angles psi in place of phi;
    `elastic` is unused): the same BDF2 formulas advance it. `banded` picks the beam's O(n)
    step solve (`_banded`); None: from `BANDED_FROM` nodes unless `inertia` (whose elastic
    operator is dense).
    """
    if rod:
        def solve(beta, t, rot, hist_phi, hist_th, th_ex, x_ex, phi_ex, acc, hold, omega):
            return _rod.implicit_solve(s, field, grid, beta, t, rot, hist_phi, hist_th, th_ex,
                                       x_ex, phi_ex, hold=hold, omega=omega)
    else:
        if banded is None:
            banded = grid.q.shape[0] >= BANDED_FROM and not inertia  # O(n) at high resolution
        if banded:
            elastic2 = BandedElastic.from_dense(elastic)
        else:
            zero = jnp.zeros_like(elastic)
            elastic2 = jnp.block([[elastic, zero], [zero, elastic]])  # phi_y, phi_z: one beam

        def solve(beta, t, rot, hist_phi, hist_th, th_ex, x_ex, phi_ex, acc, hold, omega):
            return implicit_solve(s, field, grid, elastic2, beta, t, rot, hist_phi, hist_th,
                                  th_ex, x_ex, phi_ex, acc, hold=hold, omega=omega)

    def step(state, k):
        first = k == 0
        beta = jnp.where(first, 1.0, BDF2_BETA) * dt
        zero3 = jnp.zeros(3, state.x.dtype)
        hist_th = jnp.where(first, zero3, -state.theta_prev / 3.0)
        hist_phi = jnp.where(first, state.phi, (4.0 * state.phi - state.phi_prev) / 3.0)
        x_ex = state.x + jnp.where(first, 0.0, state.dx_prev)
        th_ex = jnp.where(first, zero3, _limited(-state.theta_prev))
        phi_ex = jnp.where(first, state.phi, 2.0 * state.phi - state.phi_prev)
        acc = state.phi_acc if inertia else None
        omega = None
        if angle is not None:
            # Planar rotation about z (body z = lab z): local increments are exact angles.
            step_angle = angle((k + 1) * dt) - angle(k * dt)
            target = jnp.stack([zero3[0], zero3[0], step_angle])
            th_ex = target
            omega = (target - hist_th) / beta
        phi, v, om, theta, holder, tail_force = solve(
            beta, (k + 1) * dt, state.rot, hist_phi, hist_th, th_ex, x_ex, phi_ex, acc, hold,
            omega)
        rot = orthonormalize(state.rot @ expm_so3(theta))
        # BDF2: x_{n+1} - x_n = (x_n - x_{n-1}) / 3 + beta R V (backward Euler at the first step).
        dx = jnp.where(first, 0.0, state.dx_prev / 3.0) + beta * (rot @ v)
        x = state.x + dx
        rate, rate_prev = (phi - state.phi) / dt, (state.phi - state.phi_prev) / dt
        return State(x=x, rot=rot, phi=phi, dx_prev=dx, theta_prev=-theta,
                     phi_prev=state.phi, phi_acc=(rate - rate_prev) / dt,
                     velocity=v, angular_velocity=om, holder=holder, tail_force=tail_force)

    return step


def _group_size(n_outer, n_inner):
    """Blocks per checkpointed group: the divisor of n_outer that brings the steps per group
    nearest to sqrt(n_outer n_inner) from below."""
    g = max(1, int((n_outer * n_inner) ** 0.5) // n_inner)
    while n_outer % g:
        g -= 1
    return g


def deflection_monitor(state):
    """max |phi| (tail lengths), NaN if any of the state's position or shape is non-finite:
    a cheap per-block record of divergence. Not differentiated."""
    st = jax.lax.stop_gradient(state)
    return jnp.max(jnp.abs(st.phi)) + 0.0 * (jnp.sum(st.x) + jnp.sum(st.rot))


def scan_steps(step, state, first_step, n_outer, n_inner, save):
    """Run n_outer blocks of n_inner steps from global step index `first_step`.

    Reverse mode rematerialises at two levels (`jax.checkpoint`): groups of about
    sqrt(n_outer n_inner) steps, and each step. A gradient then stores ~2 sqrt(steps) states
    and one step's residuals (the Cholesky factor), for two forward recomputations.
    Returns the end state and, if `save`, the states after each block; otherwise each
    block's `deflection_monitor` (for the failure status, without storing states).
    """
    group = _group_size(n_outer, n_inner)
    one_step = jax.checkpoint(step)

    def block(st, i):
        ks = first_step + i * n_inner + jnp.arange(n_inner)
        st, _ = jax.lax.scan(lambda c, k: (one_step(c, k), None), st, ks)
        return st, (st if save else deflection_monitor(st))

    @jax.checkpoint
    def run_group(st, g):
        return jax.lax.scan(block, st, g * group + jnp.arange(group))

    end, saved = jax.lax.scan(run_group, state, jnp.arange(n_outer // group))
    return end, jax.tree_util.tree_map(lambda a: a.reshape((n_outer,) + a.shape[2:]), saved)
