"""The coupled instantaneous balance (Eqs 3-13): tail shape + field -> (V, Omega, dphi/dt).

Everything here is dimensionless (SPEC 2, "nondimensionalise internally"), in one place:
length unit the tail length L, time unit the field period tau = 1/f, viscosity unit mu, so
forces are in mu L^2 / tau and torques in mu L^3 / tau. The SI values span 1e-24..1e9; the
scaled ones are O(1) except the physical stiffness ratios, so float32 works.

Body frame (SPEC 1.1): x_r along the head axis, forward. The tail is the graph
p(q) = [-q, phi_y(q), phi_z(q)] from the junction (Eq 1); the head centre is c_h = [a, 0, 0].
At each instant the unknowns are the junction velocity V, the angular velocity Omega (body
components) and the tail's deformation rate; they solve one linear problem (Eq 7):
- each tail node: E I phi'''' = f_lat |dp/dq| (Eq 3, SPEC 1.3-1.4), with the RFT drag
  f = -[C_t t t^T + C_n (I - t t^T)] (V + Omega x p + dp/dt) (Eqs 4-5 as read in SPEC 5),
  or, with nonlocal hydrodynamics, the whole robot's Stokes flow (`nonlocal_resistance`);
- the whole robot: head drag (Eqs 9-13) + tail drag + magnetic (Eq 8) + gravity (Eq 8) = 0.
Two forms of the same balance live here:
- `solve_velocities`, the instantaneous problem for a given shape (the semi-discrete ODE's
  right-hand side): the lateral balance gives dphi/dt node by node in closed form (2x2
  Sherman-Morrison) and a 6x6 symmetric positive definite resistance problem gives (V, Omega).
  The tests use it (residuals, the diffrax reference);
- `implicit_solve`, the time step's linearly implicit BDF system (see `_integrate`).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from . import _elastic
from ._banded import BandedElastic, small_spd_solve, spd_block_solve
from ._hydro import head_resistance, rft_coefficients
from ._hydrodynamics import RFT, AbstractHydrodynamics
from ._rotation import dexp_inv_matrix, expm_so3, hat, right_jacobian, rigid_modes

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


def bending_matrix(s: Scaled, grid: Grid):
    """The (n, n) SPD bending matrix, per unit E I: D2^T diag(w E I(q)/E I) D2 from the
    energy (1/2) sum_j w_j E I(q_j) kappa_j^2 (see `_elastic`); the constant one if uniform."""
    if s.profile.shape[0] == 0:
        return grid.bending
    g = stiffness_along(s, grid)
    return grid.curvature.T @ ((grid.w * g)[:, None] * grid.curvature)


def elastic_operator(s: Scaled, grid: Grid, timoshenko=False):
    """(n, n) symmetric map from phi (nodes 1..N-1) to the nodal elastic loads w_j (E I phi^(4))_j.

    With Eq 3's shear term, (1 - E I/(kappa A G) d2/dq2) f = E I phi^(4), the load of a wave of
    wavenumber k is E I k^4 / (1 + shear k^2) phi: short waves are softer, as in a Timoshenko
    beam (SPEC 1.4). It is applied mode by mode to the discrete beam's own modes
    (A v = lambda W v, k^2 = sqrt(lambda / bending)), which keeps the operator symmetric
    positive definite, as the step's Cholesky needs, and exact for shear = 0.
    """
    op = s.bending * bending_matrix(s, grid)
    if not timoshenko:
        return op
    root = jnp.sqrt(grid.w[1:])
    lam, vec = jnp.linalg.eigh(op / root[:, None] / root[None, :])
    soft = lam / (1.0 + s.shear * jnp.sqrt(jnp.maximum(lam, 0.0) / s.bending))
    return (root[:, None] * vec) @ (soft[:, None] * (vec.T * root[None, :]))


class Geometry(eqx.Module):
    """Node positions and RFT data of one tail shape (body frame)."""

    p: Array  # (N, 3)
    stretch: Array  # (N,) |dp/dq|
    tangent: Array  # (N, 3)


def geometry(grid: Grid, phi):
    """Positions p = [-q, phi_y, phi_z] (Eq 1), |dp/dq| and unit tangents (Eq 2)."""
    zero = jnp.zeros((1, 2), phi.dtype)
    lateral = jnp.concatenate([zero, phi], axis=0)
    p = jnp.concatenate([-grid.q[:, None], lateral], axis=1)
    slope = grid.slope @ phi
    stretch = jnp.sqrt(1.0 + jnp.sum(slope**2, axis=1))
    tangent = jnp.concatenate([-jnp.ones_like(stretch)[:, None], slope], axis=1) / stretch[:, None]
    return Geometry(p=p, stretch=stretch, tangent=tangent)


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


class Velocities(eqx.Module):
    velocity: Array  # (3,) junction velocity V, body frame
    angular_velocity: Array  # (3,) Omega, body frame
    phi_rate: Array  # (n, 2) dphi/dt at nodes 1..N-1
    elastic_load: Array  # (n, 2) nodal elastic loads (for residual checks)


def solve_velocities(s: Scaled, field, grid: Grid, elastic, phi, rot, x_junction, t,
                     phi_acc=None) -> Velocities:
    """Solve the coupled balance of one instant (Eqs 3-13). `phi` (n, 2); `rot` lab<-body."""
    geom = geometry(grid, phi)
    c_t, c_n = s.c_t, s.c_n
    delta = c_t - c_n
    tx = geom.tangent[:, 0]
    tl = geom.tangent[:, 1:]
    tl2 = jnp.sum(tl**2, axis=1)

    def kll_inv(v):  # (C_n I + delta t_l t_l^T)^-1 v, node by node (Sherman-Morrison)
        return (v - (delta * jnp.sum(tl * v, axis=1) / (c_n + delta * tl2))[:, None] * tl) / c_n

    # Nodal elastic load w (E I phi'''') (Eq 3); with Eq 3's inertia, + rho A phi_tt - xi phi_qqtt.
    load = elastic @ phi
    if phi_acc is not None:
        w1 = grid.w[1:, None]
        load = load + w1 * (s.inertia * phi_acc - s.rotary * (grid.second @ phi_acc))
    weight = grid.w * geom.stretch  # dl = |dp/dq| dq (SPEC 1.3)
    # Lateral fluid force density at nodes 1..N-1: E I phi'''' = f_lat |dp/dq| (SPEC 1.3).
    g = load / weight[1:, None]
    k_xl = delta * tx[:, None] * tl  # off-diagonal row of C_t t t^T + C_n (I - t t^T)
    a_l = kll_inv(jnp.concatenate([jnp.zeros((1, 2), g.dtype), g], axis=0))
    b_l = kll_inv(k_xl)
    # Axial resistance left once the lateral motion is fixed by elasticity: the Schur
    # complement 1 / (K^-1)_xx, K^-1 = (I - t t^T)/C_n + t t^T / C_t.
    k_s = 1.0 / ((1.0 - tx**2) / c_n + tx**2 / c_t)
    f0x = jnp.sum(k_xl * a_l, axis=1)  # known part of the axial force density
    p = geom.p
    # Generalised direction of U_x at each node: U_x = e_x . (V + Omega x p) = a . [V; Omega].
    zeros = jnp.zeros_like(tx)
    a_vec = jnp.stack([jnp.ones_like(tx), zeros, zeros, zeros, p[:, 2], -p[:, 1]], axis=1)
    wt = weight[1:]
    resist = jnp.einsum("j,ja,jb->ab", wt * k_s[1:], a_vec[1:], a_vec[1:])
    # Node 0 (the junction): the whole drag -K_0 V, K_0 = diag(C_t, C_n, C_n).
    k0 = jnp.stack([c_t, c_n, c_n])
    resist = resist.at[:3, :3].add(jnp.diag(grid.w[0] * k0))
    f0 = jnp.concatenate([f0x[1:, None], g], axis=1)  # (n, 3)
    known_f = jnp.sum(wt[:, None] * f0, axis=0)
    known_t = jnp.sum(wt[:, None] * jnp.cross(p[1:], f0), axis=0)
    head = head_resistance_matrix(s)
    ext = external_loads(s, field, geom.p, grid.w, rot, x_junction, t)
    rhs = jnp.concatenate([known_f + ext.force, known_t + ext.torque])
    xi = jnp.linalg.solve(resist + head, rhs)  # Eq 7
    v, om = xi[:3], xi[3:]
    u_rigid = v[None, :] + jnp.cross(om[None, :], p)  # V + Omega x p
    u_x = u_rigid[:, 0]
    rate = -u_rigid[:, 1:] - a_l - b_l * u_x[:, None]
    return Velocities(velocity=v, angular_velocity=om, phi_rate=rate[1:], elastic_load=load)


def balance_residuals(s: Scaled, field, grid: Grid, elastic, phi, rot, x_junction, t, vel):
    """Residuals of Eq 7 and of the lateral balance, assembled directly from the full 3x3 RFT
    drag (independent of the Schur-complement algebra in `solve_velocities`).

    Returns (force, torque, lateral) residuals relative to the largest term of each balance.
    """
    geom = geometry(grid, phi)
    t_ = geom.tangent
    k = s.c_n * jnp.eye(3) + (s.c_t - s.c_n) * t_[:, :, None] * t_[:, None, :]
    rate = jnp.concatenate([jnp.zeros((1, 2), phi.dtype), vel.phi_rate], axis=0)
    u = (vel.velocity[None, :] + jnp.cross(vel.angular_velocity[None, :], geom.p)
         + jnp.concatenate([jnp.zeros_like(rate[:, :1]), rate], axis=1))
    f = -jnp.einsum("jab,jb->ja", k, u)
    weight = grid.w * geom.stretch
    tail_f = jnp.sum(weight[:, None] * f, axis=0)
    tail_t = jnp.sum(weight[:, None] * jnp.cross(geom.p, f), axis=0)
    c_h = s.head_centre
    u_h = vel.velocity + jnp.cross(vel.angular_velocity, c_h)
    head_f = -jnp.stack([s.d_x, s.d_yz, s.d_yz]) * u_h
    head_t = jnp.cross(c_h, head_f) - jnp.stack([s.n_x, s.n_yz, s.n_yz]) * vel.angular_velocity
    ext = external_loads(s, field, geom.p, grid.w, rot, x_junction, t)
    res_f = tail_f + head_f + ext.force
    res_t = tail_t + head_t + ext.torque
    scale_f = jnp.max(jnp.abs(jnp.stack([tail_f, head_f, ext.force])))
    scale_t = jnp.max(jnp.abs(jnp.stack([tail_t, head_t, ext.torque])))
    lat = weight[1:, None] * f[1:, 1:] - vel.elastic_load
    scale_l = jnp.max(jnp.abs(vel.elastic_load))
    return (jnp.max(jnp.abs(res_f)) / scale_f, jnp.max(jnp.abs(res_t)) / scale_t,
            jnp.max(jnp.abs(lat)) / scale_l)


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


def nonlocal_resistance(s: Scaled, grid: Grid, phi):
    """The beam's (2n + 6) dissipation matrix on xi = [dphi/dt (component-major), V, Omega]
    under nonlocal hydrodynamics, and the (3, 2n + 6) map from xi to the fluid's force on the
    tail (`AbstractHydrodynamics.resistance`).

    The tail is the polyline through the graph's nodes p_j = [-q_j, phi_j] (Eq 1), a constant
    force on each chord, the velocity collocated at the chords' midpoints: there it is the
    mean of the end nodes' V + Omega x p_j + [0, dphi_j/dt] (node 0, the junction, has no
    deformation rate). It is the rod's nonlocal discretisation on the beam's geometry; each
    chord's rotation about its midpoint, which the collocation does not see, is left out (a
    local term of relative size h^2 / 12, the rod's `_rotation_terms`)."""
    geom = geometry(grid, phi)
    p = geom.p
    n = p.shape[0] - 1
    dtype = phi.dtype
    # (N, 3, 2n): node j's velocity per unit dphi_k/dt, component c at column c n + k - 1 (a
    # constant of the grid, built in NumPy).
    lateral = np.zeros((n + 1, 3, 2, n))
    idx = np.arange(n)
    lateral[idx + 1, 1, 0, idx] = lateral[idx + 1, 2, 1, idx] = 1.0
    rigid = rigid_modes(p).reshape(n + 1, 3, 6)  # V + Omega x p_j
    node_map = jnp.concatenate([jnp.asarray(lateral.reshape(n + 1, 3, 2 * n), dtype), rigid],
                               axis=2)
    link_map = (0.5 * (node_map[:-1] + node_map[1:])).reshape(3 * n, 2 * n + 6)
    return s.hydro.resistance(s.prepared, p, link_map)


def _nonlocal_system(s, grid, elastic2, beta, phi_ex, hist_c, rhs_l, loads):
    """The step's symmetric system of `implicit_solve` with nonlocal hydrodynamics: the drag
    rows from the dense dissipation R of [dphi/dt, V, Omega] (`nonlocal_resistance`) in place
    of RFT's node-local K, with dphi/dt = (phi - hist) / beta:
        [(E + R_pp / beta) / beta, R_pr / beta; R_rp / beta, R_rr] [phi; V, Omega]
            = [(R_pp hist / beta - inertia) / beta; R_rp hist / beta + loads],
    the RFT system's form (its K_ll is R_pp's diagonal there). `rhs_l` holds the inertia's
    explicit load (negated) or zeros. Returns the matrix, the right-hand side, the coupling
    R_rp / beta, the rigid block R_rr and the map to the fluid's force on the tail."""
    n2 = hist_c.shape[0]
    full, on_tail = nonlocal_resistance(s, grid, phi_ex)
    r_pp, r_rp, r_rr = full[:n2, :n2], full[n2:, :n2], full[n2:, n2:]
    r_xp = r_rp / beta
    sym = jnp.concatenate([jnp.concatenate([(elastic2 + r_pp / beta) / beta, r_xp.T], axis=1),
                           jnp.concatenate([r_xp, r_rr], axis=1)], axis=0)
    rhs = jnp.concatenate([(r_pp @ hist_c / beta + rhs_l) / beta, r_xp @ hist_c + loads])
    return sym, rhs, r_xp, r_rr, on_tail


def _woodbury_solve(sym, rhs, g, solve=spd_solve):
    """z with (sym + E G E^T) z = rhs: `sym` symmetric positive definite, G (3, 3) acting on
    the last three unknowns (Omega), by Cholesky (`solve`) and a rank-3 Woodbury correction."""
    size = rhs.shape[0]
    e_om = jnp.zeros((size, 3), rhs.dtype).at[size - 3:].set(jnp.eye(3, dtype=rhs.dtype))
    sol = solve(sym, jnp.concatenate([rhs[:, None], e_om], axis=1))
    zb, ze = sol[:, 0], sol[:, 1:]
    corr = solve3(jnp.eye(3, dtype=rhs.dtype) + g @ ze[size - 3:], g @ zb[size - 3:])
    return zb - ze @ corr


def _banded_solve(band, k_ll, beta, rhs_l, r_xp, r_xx, rhs_r, g, hold, omega):
    """The step's system of `implicit_solve` in O(n): the lateral rows ((E + W K_ll / beta) /
    beta, node-major 4x4 blocks, `_banded`) eliminated by a block tridiagonal solve for the
    right-hand side and the six coupling columns, then the 6x6 Schur complement on [V, Omega]
    (constraints and the magnetic Woodbury correction as in the dense path). Returns z in the
    dense path's order (lateral component-major, then V, Omega)."""
    n = band.n
    t_diag = (band.diag + band.drag_blocks(k_ll)) / beta
    coupling = r_xp.reshape(6, 2, n).transpose(2, 1, 0)  # (n, 2, 6): B^T, node-major
    cols = jnp.concatenate([(rhs_l / beta).reshape(2, n).T[:, :, None], coupling], axis=2)
    x = band.from_blocks(spd_block_solve(t_diag, band.sub / beta, band.to_blocks(cols)))
    x_r, x_b = x[..., 0].reshape(-1), x[..., 1:].reshape(2 * n, 6)
    b_rows = coupling.reshape(2 * n, 6)
    schur, rhs_s = constrain(r_xx - b_rows.T @ x_b, rhs_r - b_rows.T @ x_r, hold, omega)
    z_r = _woodbury_solve(schur, rhs_s, g, solve=small_spd_solve)
    phi = (x_r - x_b @ z_r).reshape(n, 2)
    return jnp.concatenate([phi.T.reshape(-1), z_r])


def _local_system(s, grid, geom, beta, hist_phi, hist_c, rhs_l, loads):
    """The step's rows under RFT's node-local drag K_j (Eqs 4-5, SPEC 1.3): the lateral rows'
    drag blocks W K_ll / beta (n, 2, 2) and right side `rhs_l` with the history's drag added,
    the rigid rows' resistance `r_xx` (tail and head) and the tail's share `r_tail` (6, 6),
    their coupling `r_xp` (6, 2n) to the deformation rate, and their right side `rhs_r`."""
    dtype = hist_phi.dtype
    n = hist_phi.shape[0]
    tt, p = geom.tangent, geom.p
    eye3 = jnp.eye(3, dtype=dtype)
    # RFT drag per unit length, C_t t t^T + C_n (I - t t^T) (Eqs 4-5, SPEC 1.3).
    k = s.c_n * eye3 + (s.c_t - s.c_n) * tt[:, :, None] * tt[:, None, :]  # (N, 3, 3)
    weight = grid.w * geom.stretch  # dl = |dp/dq| dq (SPEC 1.3)
    # K_j P_j = [K_j, -K_j [p_j]x]; row a of K [p]x is k_a x p.
    kp = jnp.concatenate([k, -jnp.cross(k, p[:, None, :])], axis=2)  # (N, 3, 6)
    # P_j^T K_j P_j = [K P; [p]x K P].
    pkp = jnp.concatenate(
        [kp, jnp.cross(p[:, None, :], kp.transpose(0, 2, 1)).transpose(0, 2, 1)],
        axis=1)  # (N, 6, 6)
    wb = weight[1:] / beta
    # Lateral rows (nodes 1..N-1), component-major: elastic diag(E, E) + W K_ll / beta.
    k_ll = k[1:, 1:, 1:] * wb[:, None, None]  # (n, 2, 2): the drag's four diagonals
    rhs_l = rhs_l + jnp.einsum("jab,jb->aj", k_ll, hist_phi).reshape(-1)  # hist's drag
    # Rigid rows: sum_j W_j P_j^T K_j P_j + head, and the coupling to the deformation rate.
    r_tail = jnp.einsum("j,jab->ab", weight, pkp)
    r_xx = r_tail + head_resistance_matrix(s)
    # Columns 1, 2 (y, z) of P^T K P are P^T K_{., l}: the drag of the deformation rate.
    r_xp = (wb[:, None, None] * pkp[1:, :, 1:3]).transpose(1, 2, 0).reshape(6, 2 * n)
    rhs_r = r_xp @ hist_c + loads
    return k_ll, rhs_l, r_xp, r_xx, r_tail, rhs_r


def _dense_local_solve(elastic2, k_ll, beta, rhs_l, r_xp, r_xx, rhs_r, g, hold, omega):
    """`_local_system`'s step solved densely (Cholesky and the magnetic stiffness's Woodbury
    update), with the dense (2n, 2n) `elastic2`: the interface of `_banded_solve`."""
    drag = jnp.concatenate([
        jnp.concatenate([jnp.diag(k_ll[:, 0, 0]), jnp.diag(k_ll[:, 0, 1])], axis=1),
        jnp.concatenate([jnp.diag(k_ll[:, 1, 0]), jnp.diag(k_ll[:, 1, 1])], axis=1)],
        axis=0)
    l_pp = elastic2 + drag
    sym = jnp.concatenate([jnp.concatenate([l_pp / beta, r_xp.T], axis=1),
                           jnp.concatenate([r_xp, r_xx], axis=1)], axis=0)
    rhs = jnp.concatenate([rhs_l / beta, rhs_r])
    sym, rhs = constrain(sym, rhs, hold, omega)
    return _woodbury_solve(sym, rhs, g)


def implicit_solve(s: Scaled, field, grid: Grid, elastic2, beta, t, rot_n, hist_phi, hist_theta,
                   theta_ex, x_ex, phi_ex, phi_acc=None, hold=False, omega=None):
    """The linearised BDF system of one step (see `_integrate`).

    BDF reads phi_{n+1} = hist_phi + beta dphi/dt and theta_{n+1} = hist_theta +
    beta dexp^-1(theta) Omega (beta = 6/11 dt for BDF3, 2/3 dt for BDF2). The unknowns
    z = [phi_y (n), phi_z (n), V, Omega] solve, with all geometry (K, p, W, orientation) at
    the extrapolated state:
    - node balance (Eq 3, SPEC 1.3): (A phi)_j + W_j [K_j (V + Omega x p_j)]_l
      + W_j K_ll,j (phi_j - hist_j) / beta = 0;
    - force and torque (Eq 7): sum_j W_j P_j^T f_j - H [V; Omega] + loads + magnetic = 0,
      f_j = -K_j (P_j [V; Omega] + [0, dphi_j/dt]), P_j = [I, -[p_j]x], W_j = w_j |dp/dq|_j,
      the magnetic torque linearised in the rotation about the extrapolated orientation.
    `elastic2` is the (2n, 2n) block-diagonal elastic operator diag(E, E) (see
    `elastic_operator`), solved densely, or the same in `_banded.BandedElastic` form, solved
    in O(n) (`_banded_solve`). With nonlocal hydrodynamics (not `s.hydro.local`) the drag
    rows come from the dense dissipation of `nonlocal_resistance` instead of the node-local
    K_j (`_nonlocal_system`), and the system is solved densely.

    Tethered: with `hold` the junction is pinned, V = 0 replaces the force balance;
    with `omega` (3,) the angular velocity is prescribed and replaces the torque balance. A
    replaced balance's residual is the load the holder supplies.

    Returns phi_{n+1} (n, 2), V_{n+1} and Omega_{n+1} (body), theta_{n+1} (local at `rot_n`),
    and the holder's load (6,) with the tail's drag force (3,), both body frame: zeros when
    free and not `hold`.
    """
    n = grid.bending.shape[0]
    dtype = hist_phi.dtype
    geom = geometry(grid, phi_ex)
    rot = rot_n @ expm_so3(theta_ex)
    hist_c = hist_phi.T.reshape(-1)  # component-major
    rhs_l = jnp.zeros_like(hist_c)
    if phi_acc is not None:  # Eq 3's inertia at first order (SPEC 1.4): an explicit load
        load = grid.w[1:, None] * (s.inertia * phi_acc - s.rotary * (grid.second @ phi_acc))
        rhs_l = rhs_l - load.T.reshape(-1)
    ext = external_loads(s, field, geom.p, grid.w, rot, x_ex, t)
    # Magnetic torque m e_x x B_body at theta_{n+1}, linearised about theta_ex (`magnetic_
    # linearisation`): the torque's stiffness (the head's alignment) is thereby implicit.
    m_theta, g_full = magnetic_linearisation(s, ext.b_body, theta_ex, beta)
    dexp = dexp_inv_matrix(theta_ex)
    loads = jnp.concatenate([ext.force, ext.torque + m_theta @ (hist_theta - theta_ex)])
    # With the lateral rows divided by beta the matrix is the symmetric positive definite
    # dissipation form of [dphi/dt, V, Omega] (drag + elastic / beta + head), except for the
    # magnetic stiffness G in the Omega block (non-symmetric when the head is off the field).
    # Cholesky of the symmetric part and a rank-3 Woodbury update for G.
    g = jnp.zeros_like(g_full) if omega is not None else g_full  # no torque balance, no G
    if not s.hydro.local:  # nonlocal hydrodynamics: a dense dissipation, dense solve
        sym, rhs, r_xp, r_xx, on_tail = _nonlocal_system(s, grid, elastic2, beta, phi_ex,
                                                         hist_c, rhs_l, loads)
        rhs_r = rhs[2 * n:]
        sym, rhs = constrain(sym, rhs, hold, omega)
        z = _woodbury_solve(sym, rhs, g)
    else:
        k_ll, rhs_l, r_xp, r_xx, r_tail, rhs_r = _local_system(s, grid, geom, beta, hist_phi,
                                                             hist_c, rhs_l, loads)
        solve = _banded_solve if isinstance(elastic2, BandedElastic) else _dense_local_solve
        z = solve(elastic2, k_ll, beta, rhs_l, r_xp, r_xx, rhs_r, g, hold, omega)
    phi = z[:2 * n].reshape(2, n).T
    v, om = z[2 * n:2 * n + 3], z[2 * n + 3:]
    theta = hist_theta + beta * dexp @ om
    if not (hold or omega is not None):
        return phi, v, om, theta, jnp.zeros(6, dtype), jnp.zeros(3, dtype)
    # Residual of the rigid rows of the unconstrained system, magnetic stiffness included:
    # the holder's load (zero where a balance was kept).
    holder = r_xp @ z[:2 * n] + r_xx @ z[2 * n:] - rhs_r
    holder = holder.at[3:].add(g_full @ om)
    # The tail's drag force on the robot: -(deformation-rate drag + rigid-motion drag).
    if not s.hydro.local:
        tail_force = on_tail @ jnp.concatenate([(z[:2 * n] - hist_c) / beta, z[2 * n:]])
    else:
        tail_force = -(r_xp[:3] @ (z[:2 * n] - hist_c) + r_tail[:3] @ z[2 * n:])
    return phi, v, om, theta, holder, tail_force
