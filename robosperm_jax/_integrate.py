"""Time integration: linearly implicit BDF3 (or BDF2), scanned with `lax.scan` (SPEC 2).

The semi-discrete system (see `_model`) is stiff twice over: the bending term
(C_n h^4 / E I ~ 1e-9 s at 250 nodes) and the magnetic alignment of the head (rotational drag
/ (m B0), down to 1e-5 s in the SPEC's parameter box). The tail's short modes are slaved to the
slow motion, so the method must be *stiffly accurate*: a Rosenbrock method such as ROS2 is only
first order in those components (Prothero-Robinson analysis), which an earlier version showed
as a first-order error of the mean speed. BDF methods are: BDF2 is L-stable, BDF3 A(86 deg)-
stable with R(inf) = 0, which suffices here, the stiff eigenvalues (bending, alignment) lying
near the negative real axis.

Each step solves BDF of order p, written in increments (`BDF`):
y_{n+1} = y_n + h1 (y_n - y_{n-1}) + h2 (y_{n-1} - y_{n-2}) + beta dt F(y_{n+1}), linearised
once (`_tails.beam.implicit_solve`):
- the geometry (tangents, |dp/dq|, node positions, orientation) is the extrapolation of the
  same order p to t_{n+1} (3 y_n - 3 y_{n-1} + y_{n-2} for BDF3): an O(dt^p) error, where
  lagging it would be O(dt);
- what is stiff is exactly implicit: the elastic load at phi_{n+1}, the drag of the new
  deformation rate, the rigid-body velocities of the force/torque balance (Eq 7), and the
  magnetic torque, linearised in the head's rotation about the extrapolated orientation (the
  rotation itself follows the BDF formula with Omega_{n+1}).
That is one (2n + 6) linear system per step, solved directly: no iteration to converge and no
stability limit from either stiff part. BDF3 (the default, `SimConfig.time_order`) at 128
steps per cycle is as accurate as BDF2 at ~300 (`experiments/convergence.py`).

Orientation: R = R_n exp([theta]) with theta in local coordinates at R_n, so theta_n = 0,
theta_{n-1} = -(the last step's increment) exactly, and theta_{n-2} carried from the last
step's coordinates by Baker-Campbell-Hausdorff to second order (O(dt^5) on smooth motion).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

from ._rotation import expm_so3, orthonormalize, rotation_from_x
from ._tails import Beam
from ._tails.banded import FACTOR_NAME

BEAM = Beam()  # make_step's default tail model


class State(eqx.Module):
    """Integrator state (lab frame; lengths in tail lengths)."""

    x: Array  # (3,) junction position
    rot: Array  # (3, 3) lab <- body rotation
    phi: Array  # (n, 2) tail deflections at nodes 1..N-1
    dx_prev: Array  # (3,) the last step's displacement x_n - x_{n-1} (increments keep float32
    #   positions accurate: x is only ever updated by one rounding per step)
    dx_prev2: Array  # (3,) the step before: x_{n-1} - x_{n-2}
    theta_prev: Array  # (3,) previous orientation in local coordinates at rot (-last increment)
    theta_prev2: Array  # (3,) the orientation two steps back, local coordinates at rot
    phi_prev: Array  # (n, 2) tail deflections one step earlier
    phi_prev2: Array  # (n, 2) tail deflections two steps earlier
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
    zero, zero3 = jnp.zeros((n, 2), dtype), jnp.zeros(3, dtype)
    return State(x=zero3, rot=rotation_from_x(heading), phi=zero, dx_prev=zero3,
                 dx_prev2=zero3, theta_prev=zero3, theta_prev2=zero3, phi_prev=zero,
                 phi_prev2=zero, phi_acc=zero, velocity=zero3, angular_velocity=zero3,
                 holder=jnp.zeros(6, dtype), tail_force=zero3)


# BDF of order p in increments d1 = y_n - y_{n-1}, d2 = y_{n-1} - y_{n-2}:
#   y_{n+1} = y_n + h1 d1 + h2 d2 + beta dt F(y_{n+1}),
# with the extrapolation to t_{n+1} of the same order, y_ex = y_n + x1 d1 + x2 d2 (increments
# keep constants exact in float32, where the textbook weights 18/11, -9/11, 2/11 round to a sum
# != 1). The first step is backward Euler, the second BDF2, then BDF`order`.
BDF = {  # order: ((h1, h2), beta, (x1, x2))
    1: ((0.0, 0.0), 1.0, (0.0, 0.0)),
    2: ((1.0 / 3.0, 0.0), 2.0 / 3.0, (1.0, 0.0)),
    3: ((7.0 / 11.0, -2.0 / 11.0), 6.0 / 11.0, (2.0, -1.0)),
}


def _coefficients(k, order, dtype):
    """(h, beta, x) of the step from t_k: BDF min(k + 1, order)."""
    rows = [BDF[min(j, order)] for j in (1, 2, 3)]
    table = jnp.asarray([list(h) + [b] + list(x) for h, b, x in rows], dtype)
    row = table[jnp.minimum(k, 2)]
    return row[:2], row[2], row[3:]


# A rotation extrapolated by more than ~0.3 rad per step (a field that jumps, as at a switch)
# would linearise the magnetic torque far from the head's true angle; the limiter leaves
# smooth motion untouched to O(|theta|^5) and so keeps the method second order.
THETA_LIMIT = 0.3  # rad


def _limited(theta):
    r = jnp.sum(theta**2) / THETA_LIMIT**2
    return theta / (1.0 + r * r) ** 0.25


def make_step(s, field, grid, elastic, dt, inertia=False, hold=False, angle=None, tail=BEAM,
              banded=None, order=3):
    """One BDF step of `order` (2 or 3), `step(state, k) -> state` from t_k = k dt to t_{k+1}
    (t in periods).

    Tethered runs: `hold` pins the junction (V = 0); `angle(t)` (t in periods) prescribes
    the head's rotation about the lab z axis, applied exactly: Omega is the BDF rate that
    lands on angle(t_{n+1}), so the step's deformation rates see the same difference formula.

    The first step is backward Euler and the second BDF2 (no history yet): one-off errors of
    the start, which the transient's relaxation forgets (`transient_cycles`). With `inertia`,
    Eq 3's inertial terms enter at first order in their tiny size (SPEC 1.4): phi_tt is the
    change of the step-mean rate over the last step.

    `tail` (`_tails`) is the tail model whose implicit solve the step makes: the beam's
    deflections phi or the rod's link angles psi, advanced by the same BDF formulas;
    `elastic` is its `operator`. `banded` picks the beam's O(n) step solve (`_tails.banded`);
    None: from `BANDED_FROM` nodes unless `inertia` (whose elastic operator is dense) or
    nonlocal hydrodynamics (whose drag is).
    """
    solve = tail.solver(s, field, grid, elastic, inertia, banded)

    def step(state, k):
        (h1, h2), b, (x1, x2) = _coefficients(k, order, state.x.dtype)
        beta = b * dt
        # History and extrapolation from the increments (orientation in local coordinates at
        # R_n: theta_n = 0, theta_{n-1} = theta_prev, theta_{n-2} = theta_prev2).
        d1, d2 = state.phi - state.phi_prev, state.phi_prev - state.phi_prev2
        hist_phi = state.phi + h1 * d1 + h2 * d2
        phi_ex = state.phi + x1 * d1 + x2 * d2
        t1, t2 = -state.theta_prev, state.theta_prev - state.theta_prev2
        hist_th = h1 * t1 + h2 * t2
        th_ex = _limited(x1 * t1 + x2 * t2)
        x_ex = state.x + x1 * state.dx_prev + x2 * state.dx_prev2
        acc = state.phi_acc if inertia else None
        omega = None
        if angle is not None:
            # Planar rotation about z (body z = lab z): local increments are exact angles.
            step_angle = angle((k + 1) * dt) - angle(k * dt)
            target = jnp.stack([0.0 * step_angle, 0.0 * step_angle, step_angle])
            th_ex = target
            omega = (target - hist_th) / beta
        phi, v, om, theta, holder, tail_force = solve(
            beta, (k + 1) * dt, state.rot, hist_phi, hist_th, th_ex, x_ex, phi_ex, acc, hold,
            omega)
        rot = orthonormalize(state.rot @ expm_so3(theta))
        dx = h1 * state.dx_prev + h2 * state.dx_prev2 + beta * (rot @ v)
        x = state.x + dx
        # The history moved to local coordinates at R_{n+1} = R_n exp(theta): exactly -theta
        # for R_n, and log(exp(-theta) exp(theta_{n-1})) by Baker-Campbell-Hausdorff to
        # second order for R_{n-1} (the next term is O(dt^5) on smooth motion).
        theta_prev2 = state.theta_prev - theta - 0.5 * jnp.cross(theta, state.theta_prev)
        rate, rate_prev = (phi - state.phi) / dt, (state.phi - state.phi_prev) / dt
        return State(x=x, rot=rot, phi=phi, dx_prev=dx, dx_prev2=state.dx_prev,
                     theta_prev=-theta, theta_prev2=theta_prev2, phi_prev=state.phi,
                     phi_prev2=state.phi_prev, phi_acc=(rate - rate_prev) / dt,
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


# What a stored period keeps of each step for its linearisation (`scan_steps(remat=False)`):
# the outputs of the matrix products and the beam's step factorisation (`_tails.banded.FACTOR_NAME`:
# the block inverses of its cyclic reduction and of its 6 x 6 Schur complement), not the
# elementwise intermediates, which the tangent and cotangent passes recompute: a tenth of the
# memory of keeping every residual at the same speed, and no refactorisation in the tangent
# and cotangent passes. benchmarks/bench_gradient.py times and sizes it.
STORED_STEP_POLICY = jax.checkpoint_policies.save_from_both_policies(
    jax.checkpoint_policies.dots_saveable,
    jax.checkpoint_policies.save_only_these_names(FACTOR_NAME))


def scan_steps(step, state, first_step, n_outer, n_inner, save, remat=True):
    """Run n_outer blocks of n_inner steps from global step index `first_step`.

    Reverse mode rematerialises at two levels (`jax.checkpoint`): groups of about
    sqrt(n_outer n_inner) steps, and each step. A gradient then stores ~2 sqrt(steps) states
    and one step's residuals (the Cholesky factor), for two forward recomputations.
    Returns the end state and, if `save`, the states after each block; otherwise each
    block's `deflection_monitor` (for the failure status, without storing states).
    `remat=False` stores each step's residuals instead (those `STORED_STEP_POLICY` keeps, the
    rest recomputed within the step): for one period of the periodic-orbit engine, whose
    linearisation is applied many times (one Krylov step each) and would otherwise recompute
    the period at every application.
    """
    if not remat:
        step = jax.checkpoint(step, policy=STORED_STEP_POLICY)

        def plain_block(st, i):
            ks = first_step + i * n_inner + jnp.arange(n_inner)
            st, _ = jax.lax.scan(lambda c, k: (step(c, k), None), st, ks)
            return st, (st if save else deflection_monitor(st))

        return jax.lax.scan(plain_block, state, jnp.arange(n_outer))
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
