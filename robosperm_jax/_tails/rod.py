"""The large-deflection tail: an inextensible, geometrically exact Kirchhoff rod.

The tail is a chain of M = n_nodes - 1 straight, rigid links of length h = L / M (lengths in
tail lengths, so h = 1 / M), joined by bending springs: the "N-link" slender swimmer of
Alouges, DeSimone, Giraldi & Zoppello (2013, Soft Matter 9, 8731) with the discrete bending
energy of the discrete elastic rods of Bergou, Wardetzky, Robinson, Audoly & Grinspun (2008,
ACM Trans. Graph. 27, 63). Inextensibility is exact (every link keeps its length), there is
no shear, and nothing is small: the tail may bend to any angle short of folding onto itself.

Coordinates. Link i (i = 1..M, from node i-1 to node i) has the body-frame unit tangent
    t(psi) = (-cos r, sinc(r) psi_y, sinc(r) psi_z),   r = |psi|,   psi = (psi_y, psi_z),
the rotation of -e_x by the rotation vector (0, -psi_z, psi_y): a chart of the whole sphere
except the head's own direction (r = pi). For small angles psi is the slope dphi/dq of the
small-deflection model, so the state has the same shape (M, 2) as its phi and the same BDF
step (`_integrate`) advances it. Nodes: p_0 = 0 (the junction), p_i = p_{i-1} + h t_i.

Elasticity (Kirchhoff, isotropic section). The bending energy is
    E_b = sum_k E I(s_k) / l_k * 2 (1 - t_k . t_{k+1}) / (1 + t_k . t_{k+1})
        = sum_k E I(s_k) |kappa b_k|^2 / (2 l_k),   |kappa b| = 2 tan(angle / 2)   (Bergou 2008)
over the joints k = 0..M-1 at s_k = k h, with t_0 = -e_x the clamp (the head axis: position
and tangent follow the head), Voronoi lengths l_k = h and l_0 = h / 2 (the clamp joint holds
half a link), no joint at the free tip (zero moment and force there). Twist: for an
isotropic rod the twisting moment m_3 = G J tau obeys m_3' = -l_3, the distributed torque
about the tangent (Kirchhoff's equations, e.g. Audoly & Pomeau 2010, ch. 3), and is zero at
the free tip; the only such torque here is the rotational drag 4 pi mu r^2 omega_3, so twist
stays of relative size 4 pi mu r^2 omega L^2 / (G J) (~1e-9 for the paper's robot) and the
material frame's spin about the tangent is the body's, omega_3 = Omega . t. G J therefore
does not enter the centreline's dynamics; the spin drag does, as a torque on the body.

Drag. On each straight link the RFT drag (Eqs 4-5, SPEC 1.3) is integrated exactly: the
velocity varies linearly along the link, u(sigma) = U_i + sigma (Omega x t_i + dt_i/dt), so
the force is -h K_i U_i at the midpoint and the torque about it -(h^3 / 12) C_n
(Omega x t_i + dt_i/dt), plus the spin drag -4 pi mu r^2 h (Omega . t_i) t_i. Gravity and
buoyancy act at the link midpoints, on the shape as well as on the body. With nonlocal
hydrodynamics (`SimConfig.hydrodynamics`) the links' translational drag and the head's
resistance become the whole robot's nonlocal dissipation matrix
(`_hydrodynamics.stokeslets.rod_resistance`:
a constant force per link, the velocity at its midpoint); each link's rotation about its
midpoint and the spin drag stay these local terms, which the midpoint collocation does not see.

Balance. The unknowns xi = [dpsi/dt (2M), V, Omega] solve the virtual-power balance
R xi = -dE_b/dpsi + G, R the (2M + 6) dissipation matrix of the drag (head included, Eqs
9-13) and G the generalised magnetic, gravitational and buoyant loads (Eq 8): each row is
the balance of the work-conjugate load, so the force and torque rows are Eq 7.
"""

from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .._model import (
    E_X,
    constrain,
    external_loads,
    head_resistance_matrix,
    magnetic_linearisation,
    stiffness_along,
)
from .._rotation import dexp_inv_matrix, expm_so3, hat
from .base import AbstractTail, interpolate

# Below this r^2 the chart's functions use their Taylor series (exact to rounding there, and
# smooth, so that gradients and Hessians at the straight tail are finite).
_SERIES_R2 = 1e-4


def _chart(r2):
    """(1 - cos r, sin r / r) as smooth functions of r^2 (the double-where keeps gradients
    finite at r = 0)."""
    small = r2 < _SERIES_R2
    r2s = jnp.where(small, 1.0, r2)
    r = jnp.sqrt(r2s)
    one_minus_cos = jnp.where(small, r2 / 2 - r2**2 / 24 + r2**3 / 720,
                              2.0 * jnp.sin(0.5 * r) ** 2)
    sinc = jnp.where(small, 1.0 - r2 / 6 + r2**2 / 120 - r2**3 / 5040, jnp.sin(r) / r)
    return one_minus_cos, sinc


def tangent_offset(psi):
    """d = t(psi) + e_x, (..., 3): the tangent's departure from the head axis, computed without
    cancellation (t = -e_x + d), so that small bends keep their precision in float32."""
    one_minus_cos, sinc = _chart(jnp.sum(psi**2, axis=-1))
    return jnp.concatenate([one_minus_cos[..., None], sinc[..., None] * psi], axis=-1)


def tangents(psi):
    """(M, 3) unit link tangents, body frame."""
    return tangent_offset(psi) - jnp.asarray(E_X, psi.dtype)


def nodes(psi):
    """(N, 3) node positions in the body frame (tail lengths), junction first:
    p_i = sum_{k <= i} h t_k. Works on (..., M, 2) too."""
    m = psi.shape[-2]
    steps = tangents(psi) / m
    zero = jnp.zeros(psi.shape[:-2] + (1, 3), psi.dtype)
    return jnp.concatenate([zero, jnp.cumsum(steps, axis=-2)], axis=-2)


def joint_weights(s, grid):
    """(M,) E I(s_k) / l_k per unit E I at the joints k = 0..M-1 (dimensionless): the
    stiffness profile at the joint's node over its Voronoi length (h / 2 at the clamp)."""
    m = grid.q.shape[0] - 1
    g = stiffness_along(s, grid)[:-1]
    lengths = np.full(m, 1.0 / m)
    lengths[0] = 0.5 / m
    return g / jnp.asarray(lengths, g.dtype)


def _joint_energy(psi_a, psi_b, weight):
    """Bending energy of one joint, weight * 2 (1 - c) / (1 + c) with c = t_a . t_b, written as
    2 |t_a - t_b|^2 / |t_a + t_b|^2 (exact for unit vectors, free of cancellation)."""
    da, db = tangent_offset(psi_a), tangent_offset(psi_b)
    diff = da - db
    total = da + db - 2.0 * jnp.asarray(E_X, psi_a.dtype)
    return 2.0 * weight * jnp.sum(diff**2) / jnp.sum(total**2)


def bending_energy(s, grid, psi):
    """E_b (units mu L^3 / tau), the discrete rod's bending energy (module docstring)."""
    padded = jnp.concatenate([jnp.zeros((1, 2), psi.dtype), psi], axis=0)
    w = s.bending * joint_weights(s, grid)
    return jnp.sum(jax.vmap(_joint_energy)(padded[:-1], padded[1:], w))


def bending_gradient_hessian(s, grid, psi):
    """dE_b/dpsi (M, 2) and its Hessian (2M, 2M), assembled from the joints' 4x4 Hessians
    (block tridiagonal: joint k couples links k and k + 1)."""
    m = psi.shape[0]
    padded = jnp.concatenate([jnp.zeros((1, 2), psi.dtype), psi], axis=0)
    w = s.bending * joint_weights(s, grid)

    ga, gb = jax.vmap(jax.grad(_joint_energy, argnums=(0, 1)))(padded[:-1], padded[1:], w)
    grad = jnp.zeros((m + 1, 2), psi.dtype).at[:-1].add(ga).at[1:].add(gb)[1:]
    hess_fn = jax.hessian(_joint_energy, argnums=(0, 1))
    (haa, hab), (hba, hbb) = jax.vmap(hess_fn)(padded[:-1], padded[1:], w)
    idx = jnp.arange(m)
    h = jnp.zeros((m + 1, 2, m + 1, 2), psi.dtype)
    h = h.at[idx, :, idx, :].add(haa).at[idx, :, idx + 1, :].add(hab)
    h = h.at[idx + 1, :, idx, :].add(hba).at[idx + 1, :, idx + 1, :].add(hbb)
    return grad, h[1:, :, 1:, :].reshape(2 * m, 2 * m)


def tangent_jacobian(psi):
    """(M, 3, 2) dt_i / dpsi_i (its columns are perpendicular to t_i)."""
    return jax.vmap(jax.jacfwd(tangent_offset))(psi)


def _suffix(a):
    """sum_{j > i} a_j along the first axis."""
    return jnp.cumsum(a[::-1], axis=0)[::-1] - a


def _rotation_terms(s, t, jac):
    """The links' rotation about their midpoints, on xi = [dpsi/dt, V, Omega]: the RFT drag
    -(h^3 / 12) C_n (Omega x t_i + dt_i/dt) and the spin drag -4 pi mu r^2 h (Omega . t_i) t_i
    (module docstring), as its shape-shape (2M, 2M), rotation-shape (3, 2M) and
    rotation-rotation (3, 3) blocks."""
    m = t.shape[0]
    h = 1.0 / m
    dtype = t.dtype
    rot_c = h**3 / 12 * s.c_n
    r_pp = rot_c * (jnp.einsum("kai,kaj->kij", jac, jac)[:, :, None, :]
                    * jnp.eye(m, dtype=dtype)[:, None, :, None]).reshape(2 * m, 2 * m)
    r_op = (rot_c * jnp.einsum("kab,kbj->akj", jax.vmap(hat)(t), jac)).reshape(3, 2 * m)
    tt = t[:, :, None] * t[:, None, :]
    r_oo = rot_c * jnp.sum(jnp.eye(3, dtype=dtype) - tt, axis=0) + s.spin * h * jnp.sum(tt, 0)
    return r_pp, r_op, r_oo


def resistance(s, psi):
    """The tail's (2M + 6) dissipation matrix on xi = [dpsi/dt, V, Omega] (module docstring),
    with the link midpoints and tangent Jacobians it was built from.

    Link i's midpoint moves with U_i = V + Omega x m_i + sum_k c_ik h J_k dpsi_k/dt,
    c_ik = 1 (k < i), 1/2 (k = i), 0 (k > i); the sums over links become suffix sums, so the
    assembly is O(M^2) in 3x3 blocks."""
    m = psi.shape[0]
    h = 1.0 / m
    dtype = psi.dtype
    t = tangents(psi)
    jac = tangent_jacobian(psi)  # (M, 3, 2)
    p = nodes(psi)
    mid = p[:-1] + 0.5 * h * t
    eye3 = jnp.eye(3, dtype=dtype)
    k = s.c_n * eye3 + (s.c_t - s.c_n) * t[:, :, None] * t[:, None, :]  # (M, 3, 3), Eqs 4-5
    mk = jnp.cross(mid[:, None, :], k, axis=-1).transpose(0, 2, 1)  # [m_i]x K_i
    # Shape-shape: h^3 J_k^T (sum_{i > max} K_i + c K_max) J_l, c = 1/2 off the diagonal, 1/4 on.
    sk = _suffix(k)
    idx = jnp.arange(m)
    top = jnp.maximum(idx[:, None], idx[None, :])
    coef = jnp.where(idx[:, None] == idx[None, :], 0.25, 0.5)
    q = sk[top] + coef[:, :, None, None] * k[top]
    rot_pp, rot_op, rot_oo = _rotation_terms(s, t, jac)
    r_pp = (h**3 * jnp.einsum("kai,klab,lbj->kilj", jac, q, jac)).reshape(2 * m, 2 * m) + rot_pp
    # Rigid-shape: h^2 (sum_{i > k} X_i + X_k / 2) J_k with X = K (force) and [m]x K (torque).
    r_vp = h**2 * jnp.einsum("kab,kbj->akj", sk + 0.5 * k, jac).reshape(3, 2 * m)
    r_op = (h**2 * jnp.einsum("kab,kbj->akj", _suffix(mk) + 0.5 * mk, jac)).reshape(3, 2 * m)
    r_op = r_op + rot_op
    mx = jax.vmap(hat)(mid)
    r_vv = h * jnp.sum(k, axis=0)
    r_vo = -h * jnp.einsum("kab,kbc->ac", k, mx)
    r_oo = -h * jnp.einsum("kab,kbc->ac", mk, mx) + rot_oo
    rigid = jnp.concatenate([jnp.concatenate([r_vv, r_vo], axis=1),
                             jnp.concatenate([r_vo.T, r_oo], axis=1)], axis=0)
    r_rp = jnp.concatenate([r_vp, r_op], axis=0)
    full = jnp.concatenate([jnp.concatenate([r_pp, r_rp.T], axis=1),
                            jnp.concatenate([r_rp, rigid], axis=1)], axis=0)
    return full, mid, jac


def midpoint_map(psi, mid, jac):
    """(3M, 2M + 6) velocities of the link midpoints per unit xi = [dpsi/dt, V, Omega]:
    U_i = V + Omega x m_i + sum_k c_ik h J_k dpsi_k/dt (`resistance`)."""
    m = psi.shape[0]
    h = 1.0 / m
    dtype = psi.dtype
    idx = jnp.arange(m)
    coef = h * jnp.where(idx[:, None] > idx[None, :], 1.0,
                         jnp.where(idx[:, None] == idx[None, :], 0.5, 0.0)).astype(dtype)
    shape = (coef[:, None, :, None, None] * jac[None, None, :, :, :]
             * jnp.eye(3, dtype=dtype)[None, :, None, :, None]).sum(axis=3)  # (M, 3, M, 2)
    rigid = jnp.concatenate([jnp.broadcast_to(jnp.eye(3, dtype=dtype), (m, 3, 3)),
                             -jax.vmap(hat)(mid)], axis=2)
    return jnp.concatenate([shape.reshape(3 * m, 2 * m), rigid.reshape(3 * m, 6)], axis=1)


def nonlocal_resistance(s, psi):
    """The robot's (2M + 6) dissipation matrix under nonlocal hydrodynamics
    (`_hydrodynamics.stokeslets`, the
    rod's nonlocal step: exact Stokeslet segments on the links, the head's rigid modes), the
    links' rotation about their midpoints kept from RFT (a local term that vanishes like h^2,
    which the midpoint collocation does not see); with the (3, 2M + 6) map to the fluid's
    force on the tail, the midpoints and the tangent Jacobians."""
    m = psi.shape[0]
    t = tangents(psi)
    jac = tangent_jacobian(psi)
    p = nodes(psi)
    mid = p[:-1] + 0.5 * t / m
    full, on_tail = s.hydro.resistance(s.prepared, p, midpoint_map(psi, mid, jac))
    rot_pp, rot_op, rot_oo = _rotation_terms(s, t, jac)
    full = full.at[:2 * m, :2 * m].add(rot_pp).at[2 * m + 3:, :2 * m].add(rot_op)
    full = full.at[:2 * m, 2 * m + 3:].add(rot_op.T).at[2 * m + 3:, 2 * m + 3:].add(rot_oo)
    return full, on_tail, mid, jac


def gravity_on_shape(s, jac, g_body):
    """(2M,) generalised load of the tail's buoyant weight on dpsi: sum_i W . dm_i/dpsi_k =
    h (M - k - 1/2) W . J_k dpsi_k (0-based k), W = the link's weight."""
    m = jac.shape[0]
    h = 1.0 / m
    w = s.tail_weight * h * g_body
    lever = h * (m - jnp.arange(m, dtype=jac.dtype) - 0.5)
    return (lever[:, None] * jnp.einsum("kaj,a->kj", jac, w)).reshape(-1)


def _loads(s, field, grid, psi, rot, x, t):
    """The dissipation matrix (head included) at `psi`, and the loads there: -dE/dpsi plus the
    tail's weight on the shape rows, Eq 8's magnetic and gravitational force and torque on the
    rigid rows; with the Hessian, the (3, 2M + 6) map from xi to the fluid's force on the tail
    and the field in the body frame."""
    m = psi.shape[0]
    dtype = psi.dtype
    if s.hydro.local:
        r_tail, mid, jac = resistance(s, psi)
        full = r_tail.at[2 * m:, 2 * m:].add(head_resistance_matrix(s))
        on_tail = -r_tail[2 * m:2 * m + 3]
    else:
        full, on_tail, mid, jac = nonlocal_resistance(s, psi)
    grad_e, hess = bending_gradient_hessian(s, grid, psi)
    ext = external_loads(s, field, mid, jnp.full(m, 1.0 / m, dtype), rot, x, t)
    g_body = rot.T @ jnp.array([0.0, 0.0, -1.0], dtype)
    rhs = jnp.concatenate([-grad_e.reshape(-1) + gravity_on_shape(s, jac, g_body), ext.force,
                           ext.torque])
    return full, rhs, hess, on_tail, ext.b_body


def velocities(s, field, grid, psi, rot, x, t):
    """The instantaneous balance at a given state (the semi-discrete system's right-hand side):
    xi = [dpsi/dt (M, 2), V, Omega] with R xi = loads (module docstring)."""
    m = psi.shape[0]
    full, rhs, _, _, _ = _loads(s, field, grid, psi, rot, x, t)
    xi = jnp.linalg.solve(full, rhs)
    return xi[:2 * m].reshape(m, 2), xi[2 * m:2 * m + 3], xi[2 * m + 3:]


def implicit_solve(s, field, grid, beta, t, rot_n, hist_phi, hist_theta, theta_ex, x_ex, phi_ex,
                   hold=False, omega=None):
    """The rod's linearised BDF step, with the interface of `_tails.beam.implicit_solve` (the
    state's `phi` is psi here).

    psi_{n+1} = hist + beta dpsi/dt; geometry (R, midpoints, Jacobians) at the extrapolated
    state; the elastic load linearised there with the exact Hessian,
    dE/dpsi(psi_{n+1}) ~ dE/dpsi(psi_ex) + H (hist + beta dpsi/dt - psi_ex); the magnetic
    torque linearised in the head's rotation as in `_tails.beam.implicit_solve`. One dense LU
    solve of (R + beta H - beta M_theta) xi = loads (the Hessian may be indefinite when the
    tail is strongly bent, so no Cholesky).
    """
    m = hist_phi.shape[0]
    dtype = hist_phi.dtype
    rot = rot_n @ expm_so3(theta_ex)
    full, rhs, hess, on_tail, b_body = _loads(s, field, grid, phi_ex, rot, x_ex, t)
    m_theta, g_mag = magnetic_linearisation(s, b_body, theta_ex, beta)
    dexp = dexp_inv_matrix(theta_ex)
    hist_c, ex_c = hist_phi.reshape(-1), phi_ex.reshape(-1)
    rhs = rhs.at[:2 * m].add(-hess @ (hist_c - ex_c))
    rhs = rhs.at[2 * m + 3:].add(m_theta @ (hist_theta - theta_ex))
    mat = full.at[:2 * m, :2 * m].add(beta * hess)
    mat = mat.at[2 * m + 3:, 2 * m + 3:].add(g_mag)
    full_mat, full_rhs = mat, rhs
    mat, rhs = constrain(mat, rhs, hold, omega)
    xi = jnp.linalg.solve(mat, rhs)
    psi = (hist_c + beta * xi[:2 * m]).reshape(m, 2)
    v, om = xi[2 * m:2 * m + 3], xi[2 * m + 3:]
    theta = hist_theta + beta * dexp @ om
    if not (hold or omega is not None):
        return psi, v, om, theta, jnp.zeros(6, dtype), jnp.zeros(3, dtype)
    # The rigid rows' residual of the unconstrained balance is the holder's load; the tail's
    # drag force on the robot is on_tail xi.
    holder = full_mat[2 * m:] @ xi - full_rhs[2 * m:]
    tail_force = on_tail @ xi
    return psi, v, om, theta, holder, tail_force


class Rod(AbstractTail):
    """The inextensible, geometrically exact Kirchhoff rod of `_tails.rod`: valid at any
    deflection short of folding (no slope limit)."""

    name: ClassVar[str] = "rod"
    exact_at_any_slope: ClassVar[bool] = True

    def operator(self, s, grid, timoshenko):
        return None  # the rod evaluates its elasticity at every step

    def solver(self, s, field, grid, operator, inertia, banded):
        def solve(beta, t, rot, hist_phi, hist_th, th_ex, x_ex, phi_ex, acc, hold, omega):
            return implicit_solve(s, field, grid, beta, t, rot, hist_phi, hist_th, th_ex,
                                       x_ex, phi_ex, hold=hold, omega=omega)
        return solve

    def body_shapes(self, grid, phi):
        return nodes(phi)

    def slopes(self, grid, phi):
        # The graph slope |t_lateral| / (-t_x) of the links (infinite past 90 degrees).
        t = tangents(phi)
        across = jnp.linalg.norm(t[..., 1:], axis=-1)
        ahead = -t[..., 0] > 0
        return jnp.where(ahead, across / jnp.where(ahead, -t[..., 0], 1.0), jnp.inf)

    def unknown_positions(self, n_nodes):
        m = n_nodes - 1
        return (np.arange(1, m + 1) - 0.5) / m  # the link midpoints

    def interpolation_matrix(self, n_from, n_to):
        # Link angles, held constant beyond the first and last midpoints.
        return interpolate(self.unknown_positions(n_from), self.unknown_positions(n_to))

    def check(self, config):
        if config.solver == "banded":
            raise ValueError("SimConfig.solver = 'banded' needs the small-deflection beam without "
                             "Timoshenko terms, under RFT (the rod's system is dense)")
        if config.timoshenko:
            raise ValueError("SimConfig.timoshenko = True needs tail_model = 'small_deflection' "
                             "(Eq 3's Timoshenko-Rayleigh terms belong to the beam model)")
