"""What every tail model shares: the robot's coefficients in scaled units (`Scaled`,
`scale`), the tail's grid (`Grid`), the external loads (Eq 8: magnetic and gravitational),
the magnetic torque's linearisation, the head's resistance matrix (Eqs 9-13) and small
linear-algebra helpers.

Everything here is dimensionless (SPEC 2, "nondimensionalise internally"): length unit the
tail length L, time unit the field period tau = 1/f, viscosity unit mu, so forces are in
mu L^2 / tau and torques in mu L^3 / tau. The SI values span 1e-24..1e9; the scaled ones are
O(1) except the physical stiffness ratios, so float32 works. Body frame (SPEC 1.1): x_r along
the head axis, forward; the head centre is c_h = [a, 0, 0] from the junction.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from . import _elastic
from ._hydrodynamics import RFT, AbstractHydrodynamics
from ._hydrodynamics.resistance import head_resistance, rft_coefficients
from ._rotation import hat, right_jacobian

E_X = np.array([1.0, 0.0, 0.0])


class Scaled(eqx.Module):
    """Dimensionless coefficients of one robot in one fluid and field (see module docstring)."""

    c_t: Array  # C_t / mu  (Eq 5)
    c_n: Array  # C_n / mu  (Eq 5)
    bending: Array  # E I tau / (mu L^4)
    head_a: Array  # a / L
    d_x: Array  # D_x / (mu L)   (Eq 12)
    d_yz: Array
    n_x: Array  # N_x / (mu L^3)  (Eq 13)
    n_yz: Array
    moment: Array  # m tau / (mu L^3), per tesla (Eq 8)
    head_weight: Array  # (rho_h - rho_f) V_h g tau / (mu L^2)  (Eq 8)
    tail_weight: Array  # (rho_t - rho_f) A L g tau / (mu L^2), per unit q / L
    shear: Array  # E I / (kappa A G L^2), Eq 3's shear correction (0 unless timoshenko)
    inertia: Array  # rho_t A / (mu tau), Eq 3's translational inertia (0 unless timoshenko)
    rotary: Array  # xi / (mu tau L^2), Eq 3's rotary inertia (0 unless timoshenko)
    length: Array  # L, m
    period: Array  # tau, s
    profile: Array  # (K,) cosine coefficients of the relative bending stiffness (Robot)
    spin: Array  # 4 pi r^2 / L^2: rotational drag about the tangent per unit length (the rod)
    # The hydrodynamics model (`_hydrodynamics`), and what it made once per run (`prepare`:
    # a nonlocal model's head modes; None for a local one).
    hydro: AbstractHydrodynamics = eqx.field(static=True, default=RFT())
    prepared: object = None

    @property
    def head_centre(self):
        """c_h = [a, 0, 0] from the junction, body frame (SPEC 1.5)."""
        return jnp.stack([self.head_a, 0.0 * self.head_a, 0.0 * self.head_a])


def scale(robot, fluid, field, timoshenko=False, head_model="exact", hydro=None) -> Scaled:
    """The model's coefficients in the scaled units (lengths in L, times in the period): the
    tail's local drag from `hydro`'s `tail_coefficients` (`_hydrodynamics`; None: the paper's
    RFT, Eq 5), the head's resistance of `head_model` (Eqs 12-13 or exact)."""
    mu = fluid.viscosity
    length = robot.tail_length
    period = 1.0 / field.frequency
    c_t, c_n = (rft_coefficients(robot, fluid) if hydro is None
                else hydro.tail_coefficients(robot, fluid))
    (d_x, d_yz), (n_x, n_yz) = head_resistance(robot, fluid, head_model)  # Eqs 12-13 or exact
    a, _ = robot.head_semi_axes
    force = mu * length**2 / period
    tail_area = robot.cross_section_area
    head_weight = (robot.head_density - fluid.density) * robot.head_volume * fluid.gravity
    tail_weight = (robot.tail_density - fluid.density) * tail_area * length * fluid.gravity
    zero = jnp.zeros_like(mu)
    if timoshenko:
        nu = robot.poisson_ratio
        kappa = 6 * (1 + nu) / (7 + 6 * nu)  # circular section (SPEC 1.4)
        g_mod = robot.shear_modulus
        ei = robot.bending_stiffness
        shear = ei / (kappa * tail_area * g_mod) / length**2
        inertia = robot.tail_density * tail_area / (mu * period)
        r_gyr2 = robot.second_moment_of_area / tail_area
        xi = robot.tail_density * tail_area * r_gyr2 * (1 + robot.youngs_modulus / (kappa * g_mod))
        rotary = xi / (mu * period * length**2)
    else:
        shear = inertia = rotary = zero
    return Scaled(
        c_t=c_t / mu,
        c_n=c_n / mu,
        bending=robot.bending_stiffness * period / (mu * length**4),
        head_a=a / length,
        d_x=d_x / (mu * length),
        d_yz=d_yz / (mu * length),
        n_x=n_x / (mu * length**3),
        n_yz=n_yz / (mu * length**3),
        moment=robot.magnetic_moment * period / (mu * length**3),
        head_weight=head_weight / force,
        tail_weight=tail_weight / force,
        shear=shear,
        inertia=inertia,
        rotary=rotary,
        length=length,
        period=period,
        profile=robot.stiffness_profile,
        spin=4 * jnp.pi * (robot.tail_radius / length) ** 2,
        hydro=RFT() if hydro is None else hydro,
    )


class Grid(eqx.Module):
    """Constant discretisation matrices of the tail (depend on n_nodes only)."""

    q: Array  # (N,)
    w: Array  # (N,) trapezoid weights
    bending: Array  # (n, n), n = N - 1
    curvature: Array  # (N, n) kappa at the nodes from phi (clamp ghost node, free tip)
    slope: Array  # (N, n)
    second: Array  # (n, n) d2/dq2 of nodal loads (Eq 3 shear term)

    @staticmethod
    def make(n_nodes, dtype):
        q, w = _elastic.tail_grid(n_nodes)
        return Grid(
            q=jnp.asarray(q, dtype),
            w=jnp.asarray(w, dtype),
            bending=jnp.asarray(_elastic.bending_matrix(n_nodes), dtype),
            curvature=jnp.asarray(_elastic.curvature_matrix(n_nodes), dtype),
            slope=jnp.asarray(_elastic.slope_matrix(n_nodes), dtype),
            second=jnp.asarray(_elastic.second_difference_matrix(n_nodes), dtype),
        )


def stiffness_along(s: Scaled, grid: Grid):
    """(N,) E I(q) / E I at the nodes: g / mean(g), g = exp(sum_k c_k cos(k pi q)) (Robot)."""
    k = jnp.arange(1, s.profile.shape[0] + 1, dtype=grid.q.dtype)
    g = jnp.exp(jnp.cos(jnp.pi * grid.q[:, None] * k[None, :]) @ s.profile)
    return g / jnp.sum(grid.w * g)


class Loads(eqx.Module):
    """External loads of one instant, body frame, dimensionless."""

    force: Array  # (3,) magnetic + gravity, at the junction's generalised coordinates
    torque: Array  # (3,) about the junction
    b_body: Array  # (3,) the field at the head centre, body frame, T


def external_loads(s: Scaled, field, points, weights, rot, x_junction, t):
    """Magnetic torque m x B and force (m . grad) B at the head, gravity and buoyancy (Eq 8).

    The tail's weight acts at `points` (K, 3) (body frame) with quadrature `weights` (K,) in
    units of the tail length (its nodes, or a rod's link midpoints)."""
    c_h = s.head_centre
    x_head_si = (x_junction + rot @ c_h) * s.length
    b_lab = field.field_at(t * s.period, x_head_si)
    b_body = rot.T @ b_lab
    ex = jnp.asarray(E_X, b_body.dtype)
    torque_m = s.moment * jnp.cross(ex, b_body)
    # (m . grad) B in the lab, m = |m| R e_x; scaled by L because grad B is per metre.
    force_m = s.moment * s.length * (rot.T @ (field.gradient_at(t * s.period) @ (rot @ ex)))
    g_body = rot.T @ jnp.array([0.0, 0.0, -1.0], b_body.dtype)
    # Buoyant weight of the head at its centre (centre of mass = centre of volume there) and of
    # each tail element at its node: their offsets give the gravitational torque (Eq 8's S F_g).
    tail_w = s.tail_weight * weights
    force_g = (s.head_weight + jnp.sum(tail_w)) * g_body
    torque_g = s.head_weight * jnp.cross(c_h, g_body) + jnp.cross(
        jnp.sum(tail_w[:, None] * points, axis=0), g_body)
    force = force_m + force_g
    torque = torque_m + jnp.cross(c_h, force_m) + torque_g
    return Loads(force=force, torque=torque, b_body=b_body)


def magnetic_linearisation(s: Scaled, b_body, theta_ex, beta):
    """The magnetic torque m e_x x B_body of a step, linearised in the rotation about the
    extrapolated orientation theta_ex (local coordinates at R_n, see `_integrate`).

    A body-frame rotation delta turns B_body into B_body + B_body x delta to first order, so
    d torque / d delta = m [e_x]x [B_body]x; and theta_ex + d is the body rotation
    delta = J_r(theta_ex) d. Hence d torque / d theta = m [e_x]x [B_body]x J_r (returned as
    `m_theta`), and with theta_{n+1} = hist + beta J_r^-1 Omega the Omega block gains
    G = -beta m [e_x]x [B_body]x (returned). The right Jacobian is not optional: without it
    the torque's null direction (the roll about the field) is off by O(|theta_ex|), and at a
    stiff alignment (m B0 dt / rotational drag ~ 1e4 in the SPEC box) the stiff torque then
    drives the roll explicitly: BDF3 diverged at 64-96 steps per cycle at the box's stiffest
    corner (helical, 0.05 Pa s, 0.1 Hz, 1e-9 A m^2, 70 mT) and is stable with it."""
    stiff = s.moment * hat(jnp.asarray(E_X, b_body.dtype)) @ hat(b_body)
    return stiff @ right_jacobian(theta_ex), -beta * stiff


def head_resistance_matrix(s: Scaled):
    """(6, 6) resistance of the head about the junction, acting on [V; Omega] (Eqs 9-13):
    U_h = V + Omega x c_h = P [V; Omega], force -D U_h, torque c_h x F - N Omega."""
    d = jnp.diag(jnp.stack([s.d_x, s.d_yz, s.d_yz]))
    proj = jnp.concatenate([jnp.eye(3, dtype=d.dtype), -hat(s.head_centre)], axis=1)
    head = proj.T @ d @ proj
    return head.at[3:, 3:].add(jnp.diag(jnp.stack([s.n_x, s.n_yz, s.n_yz])))


def solve3(a, b):
    """a^-1 b for a 3x3 `a` by its adjugate: elementwise arithmetic that fuses, where a LAPACK
    call per step (and per step of the gradient) costs more than the arithmetic."""
    c0, c1, c2 = jnp.cross(a[1], a[2]), jnp.cross(a[2], a[0]), jnp.cross(a[0], a[1])
    det = jnp.dot(a[0], c0)
    return jnp.stack([c0, c1, c2], axis=1) @ b / det


def spd_solve(a, b):
    """a^-1 b for a symmetric positive definite `a` by Cholesky, differentiated implicitly.

    The derivative is that of the linear system (a cotangent costs one more solve with the same
    factor), not of the factorisation, which reverse mode would otherwise store and transpose.
    """
    factor = jax.scipy.linalg.cho_factor(jax.lax.stop_gradient(a))
    return jax.lax.custom_linear_solve(
        lambda x: a @ x, b, solve=lambda _, r: jax.scipy.linalg.cho_solve(factor, r),
        symmetric=True)


def constrain(mat, rhs, hold=False, omega=None):
    """Tethered constraints on a step's system over [shape (k), V, Omega]: with `hold` V = 0,
    with `omega` (3,) Omega = omega. A constrained unknown's row and column become the
    identity (a symmetric positive definite matrix stays so) and its known value's column moves
    to the right-hand side."""
    if not hold and omega is None:
        return mat, rhs
    size = rhs.shape[0]
    known = jnp.zeros(size, rhs.dtype)
    mask = np.zeros(size, bool)
    if hold:
        mask[size - 6:size - 3] = True
    if omega is not None:
        mask[size - 3:] = True
        known = known.at[size - 3:].set(omega)
    keep = jnp.asarray(~mask, rhs.dtype)
    rhs = (rhs - mat @ known) * keep + known
    return mat * keep[:, None] * keep[None, :] + jnp.diag(1.0 - keep), rhs


