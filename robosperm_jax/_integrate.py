"""Time integration: BDF2 with simplified-Newton iterations, scanned with `lax.scan` (SPEC 2).

The semi-discrete system dy/dt = F(y, t) (see `_model.state_rate`) is stiff twice over: the
bending term (C_n h^4 / E I ~ 1e-9 s at 250 nodes) and the magnetic alignment of the head
(rotational drag / (m B0), down to 1e-4 s in the SPEC's parameter box). The tail's short
modes are slaved to the slow motion, so the method must be *stiffly accurate*: a Rosenbrock
method such as ROS2 is only first order in those components (Prothero-Robinson analysis),
which showed up here as a first-order error of the mean speed. BDF2 is L-stable and stiffly
accurate, second order in every component.

Each step solves y - 4/3 y_n + 1/3 y_{n-1} = 2/3 dt F(y, t_{n+1}) by simplified Newton from the
extrapolation 2 y_n - y_{n-1}, with one constant matrix W = I - 2/3 dt J: J is the exact
Jacobian of F at a reference state (straight tail, head along the heading, |B| along the
head), computed and inverted once per run. Both stiff parts are then implicit, through one
(6 + 2n)^2 matrix-vector product per iteration; the geometry, the anisotropic drag and the
head angle are evaluated afresh at each iteration, so nothing lags by a step. The iteration
contracts by |rho - 1| per sweep, rho the ratio of a stiff mode's true rate to its reference
rate: the drag anisotropy C_n/C_t ~ 1.6, the stretch |dp/dq| and the head's angle to the field
keep |rho - 1| < 0.65. The extrapolated start is already second-order accurate, so a fixed
number of sweeps keeps the method second order; `SimConfig.newton_iterations` sets it.

Orientation: R = R_n exp([theta]) with theta in local coordinates at R_n, so theta_n = 0 and
theta_{n-1} = -(the last step's increment), exactly.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from ._fields import AbstractField
from ._model import state_rate
from ._rotation import expm_so3, orthonormalize, rotation_from_x

BDF2_BETA = 2.0 / 3.0  # y_{n+1} - 4/3 y_n + 1/3 y_{n-1} = 2/3 dt F(y_{n+1})


class _ReferenceField(AbstractField):
    """Constant field |B| along the heading: the state about which W is linearised."""

    b: Array
    frequency: Array
    gradient: Array

    def __call__(self, t):
        return self.b


class State(eqx.Module):
    """Integrator state (lab frame; lengths in tail lengths)."""

    x: Array  # (3,) junction position
    rot: Array  # (3, 3) lab <- body rotation
    phi: Array  # (n, 2) tail deflections at nodes 1..N-1
    x_prev: Array  # (3,) junction position one step earlier
    theta_prev: Array  # (3,) previous orientation in local coordinates at rot (-last increment)
    phi_prev: Array  # (n, 2) tail deflections one step earlier
    phi_rate: Array  # (n, 2) last step's mean dphi/dt
    phi_acc: Array  # (n, 2) its change per unit time (Eq 3's inertia terms, timoshenko only)


def initial_state(field, n, dtype):
    """Straight tail, head along the swimming direction, junction at the origin."""
    heading = jnp.asarray(field.heading_vector(), dtype)
    zero = jnp.zeros((n, 2), dtype)
    # At rest before t = 0: the history equals the initial state.
    return State(x=jnp.zeros(3, dtype), rot=rotation_from_x(heading), phi=zero,
                 x_prev=jnp.zeros(3, dtype), theta_prev=jnp.zeros(3, dtype), phi_prev=zero,
                 phi_rate=zero, phi_acc=zero)


def step_matrix(s, field, grid, elastic, dt):
    """(W^-1, J_theta): W = I - 2/3 dt J, J the Jacobian of F at the reference state, and
    J's three orientation columns (the magnetic alignment), refreshed every step."""
    n = grid.bending.shape[0]
    dtype = grid.q.dtype
    heading = jnp.asarray(field.heading_vector(), dtype)
    ref = _ReferenceField(b=jnp.asarray(field.reference_strength(), dtype) * heading,
                          frequency=field.frequency, gradient=field.gradient)
    y0 = jnp.zeros(6 + 2 * n, dtype)
    rot = rotation_from_x(heading)
    jac = jax.jacfwd(lambda y: state_rate(s, ref, grid, elastic, y, 0.0, rot))(y0)
    w = jnp.eye(6 + 2 * n, dtype=dtype) - BDF2_BETA * dt * jac
    return jnp.linalg.inv(w), jac[:, 3:6]


def make_step(s, field, grid, elastic, dt, matrices, iterations, inertia=False):
    """One BDF2 step, `step(state, k) -> state` from t_k = k dt to t_{k+1} (t in periods).

    The magnetic alignment is the stiff mode whose rate departs most from the reference
    (the head's angle to the field and the tail's shape change it by factors of several), so
    the orientation columns of the Jacobian are recomputed at the predicted state each step
    (three JVPs) and folded into W^-1 by a rank-3 Woodbury update.

    With `inertia`, Eq 3's inertial terms enter at first order in their tiny size (SPEC 1.4):
    phi_tt is the change of the step-mean rate over the last step, frozen during the step.
    """
    n = grid.bending.shape[0]

    def step(state, k):
        t1 = (k + 1) * dt
        y_n = jnp.concatenate([state.x, jnp.zeros(3, state.x.dtype), state.phi.reshape(-1)])
        y_p = jnp.concatenate([state.x_prev, state.theta_prev, state.phi_prev.reshape(-1)])
        # The first step is backward Euler (no history yet): a one-off O(dt^2) error, where
        # BDF2 from a state "at rest before t = 0" would leave an O(dt) one in the slow modes.
        first = k == 0
        beta = jnp.where(first, 1.0, BDF2_BETA)
        history = jnp.where(first, y_n, (4.0 * y_n - y_p) / 3.0)
        acc = state.phi_acc if inertia else None
        winv, jac_theta0 = matrices

        def rate(y):
            return state_rate(s, field, grid, elastic, y, t1, state.rot, acc)

        guess = jnp.where(first, y_n, 2.0 * y_n - y_p)
        jac_theta = jax.jacfwd(lambda th: rate(guess.at[3:6].set(th)))(guess[3:6])
        z = winv @ (beta * dt * jac_theta - BDF2_BETA * dt * jac_theta0)
        cap = jnp.eye(3, dtype=z.dtype) - z[3:6]

        def solve(g):  # W^-1 g with W's orientation columns exact (Woodbury)
            u = winv @ g
            return u + z @ jnp.linalg.solve(cap, u[3:6])

        def sweep(y, _):
            g = y - history - beta * dt * rate(y)
            return y - solve(g), None

        y1, _ = jax.lax.scan(sweep, guess, None, length=iterations)
        theta = y1[3:6]
        rot = orthonormalize(state.rot @ expm_so3(theta))
        phi = y1[6:].reshape(n, 2)
        rate = (phi - state.phi) / dt
        return State(x=y1[:3], rot=rot, phi=phi, x_prev=state.x, theta_prev=-theta,
                     phi_prev=state.phi, phi_rate=rate, phi_acc=(rate - state.phi_rate) / dt)

    return step


def scan_steps(step, state, first_step, n_outer, n_inner, save):
    """Run n_outer x n_inner steps from global step index `first_step`.

    The inner block is rematerialised in reverse mode (`jax.checkpoint`), so memory grows with
    n_outer, not with the number of steps. If `save`, returns the states after each block.
    """

    @jax.checkpoint
    def block(st, i):
        ks = first_step + i * n_inner + jnp.arange(n_inner)
        st, _ = jax.lax.scan(lambda c, k: (step(c, k), None), st, ks)
        return st

    def outer(st, i):
        st = block(st, i)
        return st, (st if save else None)

    return jax.lax.scan(outer, state, jnp.arange(n_outer))
