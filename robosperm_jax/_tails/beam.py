"""The paper's small-deflection beam (`Beam`): the coupled instantaneous balance
(Eqs 3-13), tail shape + field -> (V, Omega, dphi/dt), in the scaled units of `_model`.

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

from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array

from .._model import (
    Grid,
    Scaled,
    constrain,
    external_loads,
    head_resistance_matrix,
    magnetic_linearisation,
    solve3,
    spd_solve,
    stiffness_along,
)
from .._rotation import dexp_inv_matrix, expm_so3, rigid_modes
from .banded import BANDED_FROM, BandedElastic, small_spd_solve, spd_block_solve
from .base import AbstractTail, interpolate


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
    beta, node-major 4x4 blocks, `_tails.banded`) eliminated by a block tridiagonal solve for the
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
    `elastic_operator`), solved densely, or the same in `_tails.banded.BandedElastic` form, solved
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


class Beam(AbstractTail):
    """The paper's small-deflection Euler-Bernoulli beam (Eqs 1-3): the graph
    p = [-q, phi_y, phi_z] clamped at the head, with the Timoshenko-Rayleigh terms of Eq 3
    where `SimConfig.timoshenko`. Valid while the slope stays small (`Status.large_slope`
    past 1)."""

    name: ClassVar[str] = "small_deflection"

    def operator(self, s, grid, timoshenko):
        return elastic_operator(s, grid, timoshenko=timoshenko)

    def solver(self, s, field, grid, operator, inertia, banded):
        if banded is None:
            # O(n) at high resolution; the nonlocal drag couples every node (dense).
            banded = grid.q.shape[0] >= BANDED_FROM and not inertia and s.hydro.local
        if banded:
            elastic2 = BandedElastic.from_dense(operator)
        else:
            zero = jnp.zeros_like(operator)
            elastic2 = jnp.block([[operator, zero], [zero, operator]])  # phi_y, phi_z

        def solve(beta, t, rot, hist_phi, hist_th, th_ex, x_ex, phi_ex, acc, hold, omega):
            return implicit_solve(s, field, grid, elastic2, beta, t, rot, hist_phi, hist_th,
                                  th_ex, x_ex, phi_ex, acc, hold=hold, omega=omega)
        return solve

    def body_shapes(self, grid, phi):
        lateral = jnp.concatenate([jnp.zeros((phi.shape[0], 1, 2), phi.dtype), phi], axis=1)
        axial = jnp.broadcast_to(-grid.q[None, :, None], lateral.shape[:2] + (1,))
        return jnp.concatenate([axial, lateral], axis=2)

    def slopes(self, grid, phi):
        # The model's own dphi/dq at the nodes (Grid.slope; 0 at the clamp).
        return jnp.linalg.norm(jnp.einsum("jn,snc->sjc", grid.slope, phi), axis=-1)

    def unknown_positions(self, n_nodes):
        return np.arange(1, n_nodes) / (n_nodes - 1)

    def interpolation_matrix(self, n_from, n_to):
        # Deflections, zero at the clamp (q = 0): interpolated with that zero.
        qa = np.concatenate([[0.0], self.unknown_positions(n_from)])
        return interpolate(qa, self.unknown_positions(n_to))[:, 1:]

    def check(self, config):
        if config.solver == "banded" and (config.timoshenko or not config.hydro.local):
            raise ValueError("SimConfig.solver = 'banded' needs the small-deflection beam without "
                             "Timoshenko terms, under RFT (their elastic operator is dense; the "
                             "nonlocal drag is dense)")
