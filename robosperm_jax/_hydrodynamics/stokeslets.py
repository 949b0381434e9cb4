"""Nonlocal Stokes hydrodynamics of the whole robot: regularized Stokeslets on the head's surface
and along the tail's centreline, coupled both ways.

The fluid at Re ~ 1e-5 obeys the Stokes equations; the robot's surface moves with the rigid
motion (V, Omega) of the head plus, on the tail, the tail's deformation rate (SPEC 1.2). The
flow is represented by point forces F_k (the force on the fluid) at points x_k with the
regularized Stokeslet of Cortez, Fauci & Medovikov (2005, Phys. Fluids 17, 031504, Eq 10, the
blob phi = 15 eps^4 / (8 pi (r^2 + eps^2)^(7/2))):

    u(x) = sum_k S_eps(x - x_k) F_k,
    S_eps(d) = [(|d|^2 + 2 eps^2) I + d d^T] / (8 pi mu (|d|^2 + eps^2)^(3/2)).

The blob's Fourier transform is positive, so the mobility matrix M (u_j = sum_k M_jk F_k) is
symmetric positive definite for distinct points: the dissipation sum_k F_k . u_k of every
motion is positive.

**The tail.** A line of regularized Stokeslets along the centreline. Along a straight segment
with force density f, S_eps integrates to (8 pi mu) u = [2 t t^T L_eps + (I - t t^T)(L_eps + 2)]
f + (nonlocal), with L_eps = ln(4 s (L - s) / eps^2) (the integrals of 2 / sqrt(s^2 + eps^2) and
(s^2 + 2 eps^2) / (s^2 + eps^2)^(3/2)). Slender-body theory for a filament of radius r (Johnson
1980, J. Fluid Mech. 99, 411, Eq 24; Tornberg & Shelley 2004, J. Comput. Phys. 196, 8, Eq 4)
gives (8 pi mu) u = [(I + t t^T) L_r + (I - 3 t t^T)] f + (nonlocal), L_r = ln(4 s (L - s) / r^2).
Both components agree when L_eps = L_r - 1, that is eps = sqrt(e) r: with it the regularized
line is Johnson's slender-body theory, the local O(1) terms included (and the paper's RFT
coefficients, Eq 5, are that theory's local operator averaged along a straight rod:
<ln(4 x (1 - x))> = 2 ln 2 - 2 gives the constants 0.193 and -0.807). The points are the
midpoints of `tail_points` equal intervals of the node index; their positions and deformation
rates are the not-a-knot cubic spline through the given nodes (a fixed linear map of the nodes,
so the sampling stays a function of the tail nodes). With a spacing h below eps, the
point sum is a trapezoid rule of an integrand analytic within |Im s| < eps: its error falls
like exp(-2 pi eps / h).

That blob, the same all along a tail whose ends are cut square, leaves the regularized line
with end layers that a refined discretisation keeps resolving. The default blob is instead
eps(s) = sqrt(e) r(s) on a slender spheroid's radius profile r(s) = e r sqrt(s (L - s)) / L
(Tornberg & Shelley 2004): the local term ln(4 s (L - s) / eps(s)^2) is then constant along
the tail and equal to the uniform filament's mean (RFT's constants, Eq 5). Its blob vanishes
at the ends, where a point sum no longer resolves it, so the tail is then `tail_points`
straight links through the spline, with a constant force on each and the exact segment
integrals of the Stokeslet (`link_mobility`, the time step's discretisation; `_tail_line`);
a pair of links uses the source's blob, symmetrised.

**The head.** Regularized Stokeslets on quasi-uniform points of the spheroid's surface (equal
areas in bands along the axis, golden-angle azimuths), with eps equal to the point spacing
h = sqrt(area / n), where the point sum resolves the blob. The surface integral of S_eps
differs from the singular single layer by a local term: on a plane, int (S_eps - S_0) dA =
-eps / (4 mu) (I - n n^T) (the same integrals, in the plane), which gives the well-known O(eps)
error of the method. It is added back on the diagonal: u_j += eps / (4 mu A_j) (I - n_j n_j^T)
F_j, A_j the point's area. That leaves an O(h^2) error (0.6 % at 300 points, 0.25 % at 600 on
the paper's head against the exact spheroid; tests/test_nonlocal.py), and the added term is
positive semi-definite, so M stays positive definite. The head is rigid: its points, its
block of M and that block's Cholesky factor are computed once per call, in the body frame.

**Head-tail coupling.** The pairs between a head point and a tail point use the blob
eps_ht = sqrt((eps_h^2 + eps_t^2) / 2), which keeps M symmetric (Lorentz reciprocity) and is
the single-blob kernel where eps_h = eps_t (the default resolution nearly has that).

Per sample, with A the head block, B the coupling and C the tail block, the head is eliminated
through the Schur complement S = C - B^T A^-1 B (the inverse of A's Cholesky factor is
precomputed), and the (6, 6) resistance about the junction P^T M^-1 P and the stroke's load
-P^T M^-1 u_def follow, P the rigid-motion map [I, -[x]x] of every point. They replace RFT's
in `stroke_speed`. The time step's cheaper discretisation of the same flow (the rod's links,
the head's rigid modes) is described before `segment_stokeslet`.

Internally lengths are in tail lengths and the viscosity is 1 (float32-safe); the results are
scaled back to SI.
"""

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._rotation import hat, rigid_modes
from .base import AbstractHydrodynamics
from .kernels import (
    segment_stokeslet,
    spheroid_surface,
    spline_matrix,
    stokeslet_matrix,
    surface_mobility,
)
from .resistance import head_resistance

_SQRT_E = float(np.sqrt(np.e))  # eps / r on the tail: Johnson's slender-body theory (above)
TAIL_PROFILES = ("uniform", "spheroidal")  # Nonlocal.tail_profile


class Nonlocal(AbstractHydrodynamics):
    """Nonlocal hydrodynamics: regularized Stokeslets on the head's surface and along the
    tail's centreline, with the head-tail interaction both ways: `stroke_speed`'s
    `hydrodynamics`, and the time step's (`SimConfig(hydrodynamics=...)`, either tail; there
    the tail is resolved by its links and `tail_points` is not used, and the head's
    surface enters through its rigid-motion modes, module comment before `segment_stokeslet`).

    **Fields:**
    - `head_points`: points on the head's surface, -. Default 400 (the mean speed is within
      0.05 % of that at 1600 points; tests/test_nonlocal.py).
    - `tail_points`: `stroke_speed`'s force points (links, spheroidal) along the tail, -.
      Default 256 (spacing 1.2 um at the paper's 300 um tail, half the blob width
      sqrt(e) r = 2.5 um; the mean speed is within 0.02 % of its converged value there,
      spheroidal, and 0.3 % uniform, whose points converge like h^3 from 1 % at 160;
      tests/test_nonlocal.py).
    - `head_tail_interaction`: False gives the tail's nonlocal self-interaction beside the
      head's exact resistance (`head_resistance(model="exact")`), which do not see each
      other: a diagnostic of how much the interaction does. Default True.
    - `tail_profile`: the tail's blob. `"spheroidal"`: sqrt(e) r(s) on the radius profile
      r(s) = 2 r_s sqrt(s (L - s)) / L of a slender spheroid, Tornberg & Shelley's (2004)
      remedy for the ends: the local term ln(4 s (L - s) / eps(s)^2) is then the same all
      along the tail, and with r_s = (e / 2) r it equals the uniform filament's mean
      (2 ln 2 - 2 + ln(L^2 / r^2), the paper's RFT constants, Eq 5). A straight tail's drag
      is RFT's within 0.02 % at any number of links, and the paper's robot's speed converges
      (24 nodes within 0.06 % of 96; tests/test_nonlocal_step.py). `stroke_speed` puts
      `tail_points` links on the tail (`_tail_line`). `"uniform"`: sqrt(e) r everywhere
      (Johnson's theory for the uniform filament, module docstring), whose regularized line
      has end layers: resolved below the blob, its drag keeps growing (0.3 % per halving of
      the time step's links, `test_the_links_are_johnsons_...`), and the robot's speed with
      it (1.2 % between 24 and 96 nodes); `stroke_speed` puts `tail_points` point forces on
      the tail. Default "spheroidal", the one whose default resolution is converged.
    """

    head_points: int = eqx.field(default=400, static=True)
    tail_points: int = eqx.field(default=256, static=True)
    head_tail_interaction: bool = eqx.field(default=True, static=True)
    tail_profile: str = eqx.field(default="spheroidal", static=True)

    # A dense dissipation couples every node; its space part converges at first order below
    # 24 nodes (`_accuracy`), and its error control is asked for (`SimConfig.hydrodynamics`).
    local: ClassVar[bool] = False
    space_rate: ClassVar[int] = 1

    def prepare(self, robot, dtype):
        """The head's rigid flow modes (`head_modes`), once per run."""
        return head_modes(robot, dtype, self.head_points, self.tail_profile)

    def resistance(self, prepared, nodes, link_map):
        """The robot's dissipation with the head-tail interaction (`rod_resistance`)."""
        return rod_resistance(prepared, nodes, link_map)

    def stroke_resistance(self, robot, fluid, shapes, shape_rates, head_model="exact"):
        # The head's resistance is the surface solve's (or the exact one without the
        # interaction): `head_model` does not enter.
        return nonlocal_resistance(robot, fluid, shapes, shape_rates, self)

    def __check_init__(self):
        if self.tail_profile not in TAIL_PROFILES:
            raise ValueError(f"Nonlocal.tail_profile = {self.tail_profile!r} is invalid: valid "
                             f"values are {', '.join(map(repr, TAIL_PROFILES))}")
        for name, low in (("head_points", 20), ("tail_points", 8)):
            value = getattr(self, name)
            if not isinstance(value, int) or not low <= value <= 20000:
                raise ValueError(f"Nonlocal.{name} = {value!r} is invalid: an integer number of "
                                 f"points in [{low}, 20000]")


def tail_blob(robot):
    """The tail's regularisation eps = sqrt(e) r, m (Johnson's slender-body theory)."""
    return _SQRT_E * robot.tail_radius


def _tail_line(shapes, shape_rates, eps, method: Nonlocal, scale):
    """`stroke_speed`'s tail for the samples' node positions (S, N, 3) m and rates (S, N, 3)
    m/s: the (S, P, 3) line in tail lengths that a sample's `self_mobility` takes, the (S, K, 3)
    velocities (m/s) at its K force points, and `self_mobility(line) -> (points (K, 3), their
    (3K, 3K) unit-viscosity mobility)`.

    Uniform blob: K = `tail_points` point forces at the midpoints of equal intervals of the
    node index, on the cubic spline through the nodes (module docstring). Spheroidal blob: K
    links between the spline's points at the intervals' ends, a constant force on each, the
    velocity at its midpoint (`link_mobility`, the time step's discretisation of the tail at a
    finer resolution): exact segment integrals, which the blob's vanishing at the tail's ends
    needs (a point sum resolves a blob only wider than its spacing)."""
    links = method.tail_profile != "uniform"
    interp = jnp.asarray(spline_matrix(shapes.shape[1], method.tail_points, ends=links),
                         shapes.dtype)
    line = jnp.einsum("kn,snj->skj", interp, shapes) / scale
    rates = jnp.einsum("kn,snj->skj", interp, shape_rates)
    if not links:
        return line, rates, lambda x: (x, stokeslet_matrix(x, x, eps))
    rates = 0.5 * (rates[:, 1:] + rates[:, :-1])  # a link midpoint's: the mean of its ends
    return line, rates, lambda x: link_mobility(x, eps, method.tail_profile)[::-1]


class _Head(eqx.Module):
    points: jax.Array  # (nh, 3) body frame about the junction, in tail lengths
    eps: jax.Array  # blob, tail lengths
    inverse_factor: jax.Array  # L^-1, L the Cholesky factor of the head block A = L L^T
    solved_modes: jax.Array  # (3nh, 6) A^-1 P_h
    resistance: jax.Array  # (6, 6) P_h^T A^-1 P_h


def _head(robot, dtype, n_points):
    scale = robot.tail_length
    a, b = (jnp.asarray(s / scale, dtype) for s in robot.head_semi_axes)
    points, normals, point_area = spheroid_surface(a, b, n_points)
    points = points + jnp.stack([a, 0.0 * a, 0.0 * a])  # head centre a ahead of the junction
    block = surface_mobility(points, normals, point_area)
    factor = jnp.linalg.cholesky(block)
    # L^-1 once, so that each sample's L^-1 B is a matrix product (faster than a triangular
    # solve with many right-hand sides on the CPU).
    inverse_factor = jax.scipy.linalg.solve_triangular(
        factor, jnp.eye(factor.shape[0], dtype=dtype), lower=True)
    modes = rigid_modes(points)
    solved = inverse_factor.T @ (inverse_factor @ modes)
    return _Head(points, jnp.sqrt(point_area), inverse_factor, solved, modes.T @ solved)


def _scale_back(resist, load, mu, length):
    """SI from the unit-viscosity, tail-length-unit problem: R = mu l S R~ S, S = diag(1, l)."""
    s = jnp.concatenate([jnp.ones(3, resist.dtype), jnp.full(3, length, resist.dtype)])
    return mu * length * s[:, None] * resist * s[None, :], mu * length * s * load


@eqx.filter_jit  # one compile per (resolution, sizes); the per-sample map is vmapped inside
def nonlocal_resistance(robot, fluid, shapes, shape_rates, method: Nonlocal):
    """The (S, 6, 6) resistances about the junction on [V; Omega] (N s/m, N s, N m s blocks) and
    the (S, 6) loads of the stroke's own deformation (N, N m), body frame, at S samples of
    tail shapes (S, N, 3) m and their time derivatives (S, N, 3) m/s; the analogue of RFT's
    `_hydrodynamics.resistance.rft_stroke_resistance` for `Nonlocal` hydrodynamics."""
    dtype = shapes.dtype
    scale = jnp.asarray(robot.tail_length, dtype)
    eps_t = jnp.asarray(tail_blob(robot), dtype) / scale
    # Tail lengths; the rates stay in m/s: F = mu l M~^-1 u.
    tail_line, tail_u, self_mobility = _tail_line(shapes, shape_rates, eps_t, method, scale)
    mu = jnp.asarray(fluid.viscosity, dtype)

    if not method.head_tail_interaction:
        def one(line, u):
            x, c = self_mobility(line)
            modes = rigid_modes(x)
            factor = jnp.linalg.cholesky(c)
            solved = jax.scipy.linalg.cho_solve((factor, True),
                                                jnp.concatenate([modes, u.reshape(-1, 1)], 1))
            out = modes.T @ solved
            return out[:, :6], -out[:, 6]

        resist, load = jax.vmap(one)(tail_line, tail_u)
        resist, load = _scale_back(resist, load, mu, scale)
        (d_x, d_yz), (n_x, n_yz) = head_resistance(robot, fluid, "exact")
        d_head = jnp.stack([d_x, d_yz, d_yz]).astype(dtype)
        n_head = jnp.stack([n_x, n_yz, n_yz]).astype(dtype)
        a = jnp.asarray(robot.head_semi_axes[0], dtype)
        proj_h = jnp.concatenate([jnp.eye(3, dtype=dtype),
                                  -hat(jnp.stack([a, 0.0 * a, 0.0 * a]))], axis=1)
        r_head = (proj_h.T @ jnp.diag(d_head) @ proj_h).at[3:, 3:].add(jnp.diag(n_head))
        return resist + r_head, load

    head = _head(robot, dtype, method.head_points)
    eps_ht = jnp.sqrt(0.5 * (head.eps**2 + eps_t**2))

    def one(line, u):
        x, c = self_mobility(line)
        b = stokeslet_matrix(head.points, x, eps_ht)  # (3nh, 3nt)
        w = head.inverse_factor @ b  # L^-1 B
        schur = c - w.T @ w  # C - B^T A^-1 B
        modes_t = rigid_modes(x)
        # Tail rows of M x = y after eliminating the head: S x_t = y_t - B^T A^-1 y_h, for the
        # six rigid modes (y_h = P_h, y_t = P_t) and the deformation (y_h = 0, y_t = u).
        rhs = jnp.concatenate([modes_t - b.T @ head.solved_modes, u.reshape(-1, 1)], axis=1)
        x_t = jax.scipy.linalg.cho_solve((jnp.linalg.cholesky(schur), True), rhs)
        # P^T x = P_h^T x_h + P_t^T x_t, x_h = A^-1 (y_h - B x_t).
        out = modes_t.T @ x_t - head.solved_modes.T @ (b @ x_t)
        out = out.at[:, :6].add(head.resistance)
        return out[:, :6], -out[:, 6]

    # One sample at a time, recomputed in the backward pass: memory stays that of one sample's
    # matrices (about 25 MB at the default resolution), not S of them.
    resist, load = jax.lax.map(jax.checkpoint(lambda xu: one(*xu)), (tail_line, tail_u))
    return _scale_back(resist, load, mu, scale)


def robot_mobility(robot, fluid, shape, method: Nonlocal):
    """The dense (3n, 3n) mobility (m/(N s)) of all the robot's points (head's surface first,
    then the tail's) and the points (n, 3) m, body frame, for one tail shape (N, 3) m: the
    operator `nonlocal_resistance` eliminates block by block (a check of it, and of the
    dissipation)."""
    dtype = shape.dtype
    scale = jnp.asarray(robot.tail_length, dtype)
    head = _head(robot, dtype, method.head_points)
    eps_t = jnp.asarray(tail_blob(robot), dtype) / scale
    line, _, self_mobility = _tail_line(shape[None], shape[None], eps_t, method, scale)
    tail_x, c = self_mobility(line[0])
    eps_ht = jnp.sqrt(0.5 * (head.eps**2 + eps_t**2))
    a_head, b_head = (jnp.asarray(s / scale, dtype) for s in robot.head_semi_axes)
    a = surface_mobility(*spheroid_surface(a_head, b_head, method.head_points))
    b = stokeslet_matrix(head.points, tail_x, eps_ht)
    m = jnp.block([[a, b], [b.T, c]]) / (jnp.asarray(fluid.viscosity, dtype) * scale)
    return m, jnp.concatenate([head.points, tail_x]) * scale


def head_surface_resistance(robot, fluid, head_points):
    """(6, 6) resistance of the head alone about its centre, on [U; Omega] in head axes (N s/m,
    N s, N m s blocks), by the surface Stokeslets of `Nonlocal` (a check against
    `head_resistance(model="exact")`)."""
    scale = robot.tail_length
    dtype = jnp.result_type(float)
    a, b = (jnp.asarray(s / scale, dtype) for s in robot.head_semi_axes)
    points, normals, point_area = spheroid_surface(a, b, head_points)
    modes = rigid_modes(points)
    resist = modes.T @ jnp.linalg.solve(surface_mobility(points, normals, point_area), modes)
    return _scale_back(resist, jnp.zeros(6, dtype), jnp.asarray(fluid.viscosity, dtype),
                       jnp.asarray(scale, dtype))[0]


# --- The nonlocal step (`SimConfig(hydrodynamics="nonlocal")`) ------------------------------
#
# The dynamics solve the Stokes problem at every step, so their discretisation is the tail's own:
# - the tail: a constant force density on each straight link (the rod's links; the chords
#   between the beam's nodes, `_tails.beam.nonlocal_resistance`), whose regularized
#   Stokeslet (eps on `Nonlocal.tail_profile`, as above) is integrated exactly along the link
#   (`segment_stokeslet`), the velocity collocated at the link midpoints. On a straight tail the
#   sum over the links is the line integral of the slender-body theory above at any number of
#   links; the links' number only sets how well a constant force per link resolves the force;
# - the head: its flow restricted to its six rigid-motion modes. The surface forces of the
#   head moving alone with unit velocity in each mode, T = A^-1 P_h, and its resistance
#   R_h = P_h^T A^-1 P_h are computed once per run (`head_modes`); the head's force
#   distribution is then T c, c its six mode amplitudes, and the head's rigid-motion
#   condition is imposed on them in the Galerkin sense (T^T (A T c + B f) = T^T P_h xi). This
#   is the exact system with A^-1 replaced by its projection T R_h^-1 T^T: the flow the head
#   makes is that of the lone head in rigid motion, and by the same matrices the force the
#   tail's flow exerts on the head is exact (the reciprocal theorem's Faxen law) for the lone
#   head. On the paper's robot's stroke the mean speed is within 0.3 % of the full surface
#   solve (`tests/test_nonlocal.py`). The mobility of [f; c] is a principal compression of the
#   full, positive definite one, so it is positive definite too.


class HeadModes(eqx.Module):
    """The lone head's rigid-motion modes (unit viscosity, tail lengths, body frame about the
    junction): what the rod's nonlocal step needs of it."""

    points: jax.Array  # (nh, 3) surface points
    tractions: jax.Array  # (nh, 3, 6) point forces on the fluid per unit [V; Omega]
    moments: jax.Array  # (nh, 96) their moments (`_moments`)
    resistance: jax.Array  # (6, 6) P_h^T A^-1 P_h
    mobility: jax.Array  # (6, 6) its inverse
    eps_head: jax.Array  # the head's blob
    eps_tail: jax.Array  # the tail's blob sqrt(e) r / L
    tail_profile: str = eqx.field(default="spheroidal", static=True)  # Nonlocal.tail_profile


def head_modes(robot, dtype, head_points, tail_profile="spheroidal") -> HeadModes:
    """`HeadModes` of `robot`'s head at `head_points` surface points (one Cholesky of the
    surface mobility; constant over a run), with the tail links' blob profile."""
    head = _head(robot, dtype, head_points)
    tractions = head.solved_modes.reshape(head_points, 3, 6)
    eps_t = jnp.asarray(tail_blob(robot), dtype) / jnp.asarray(robot.tail_length, dtype)
    return HeadModes(points=head.points, tractions=tractions,
                     moments=_moments(head.points, tractions), resistance=head.resistance,
                     mobility=jnp.linalg.inv(head.resistance),
                     eps_head=head.eps, eps_tail=eps_t, tail_profile=tail_profile)


def link_mobility(nodes_, eps, profile):
    """(3M, 3M) velocities at the M link midpoints per unit total force on each link (a
    constant force density over the link, the exact segment integrals divided by the link's
    length), symmetrised: collocation makes it symmetric only to O(h^2), and the dissipation
    needs the symmetric part. The links may differ in length (the beam's graph stretches).
    `eps` is the uniform blob; with `profile` "spheroidal" a link's blob is eps (e / 2) 2
    sqrt(s (1 - s)) at its midpoint's arc length s (in tail lengths; `Nonlocal.tail_profile`)."""
    starts, ends = nodes_[:-1], nodes_[1:]
    seg = ends - starts
    length = jnp.linalg.norm(seg, axis=1)
    tangent = seg / length[:, None]
    mid = 0.5 * (starts + ends)
    if profile == "spheroidal":
        s = (jnp.cumsum(length) - 0.5 * length) / jnp.sum(length)
        eps = eps * np.e * jnp.sqrt(s * (1.0 - s))
    else:
        eps = jnp.broadcast_to(eps, length.shape)
    per = jax.vmap(jax.vmap(segment_stokeslet, in_axes=(None, 0, 0, 0, 0)),
                   in_axes=(0, None, None, None, None))(mid, starts, tangent, length, eps)
    m = mid.shape[0]
    g = per.transpose(0, 2, 1, 3).reshape(3 * m, 3 * m) / jnp.repeat(length, 3)[None, :]
    return 0.5 * (g + g.T), mid


def _moments(points, tractions):
    """(nh, 96) per-point moments of the modes' forces T (nh, 3, 6) at y (nh, 3) that
    `head_flow` contracts: T, y . T, y_c T_ak and y (y . T)."""
    nh = points.shape[0]
    y_t = jnp.einsum("ia,iak->ik", points, tractions)
    return jnp.concatenate([
        tractions.reshape(nh, 18), y_t,
        (points[:, :, None, None] * tractions[:, None, :, :]).reshape(nh, 54),
        (points[:, :, None] * y_t[:, None, :]).reshape(nh, 18)], axis=1)


def head_flow(modes: HeadModes, points):
    """(3K, 6) the flow at `points` (K, 3) of the lone head moving with unit velocity in each
    rigid mode (the head-tail coupling, both ways): sum_i S_eps(x - y_i) T_i.

    With d = x - y_i, d (d . T) = x (x . T) - x (y . T) - y (x . T) + y (y . T), and
    |d|^2 = |x|^2 + |y|^2 - 2 x . y, so the sum is three dense matrix products with the
    per-point moments of T (`_moments`, once per run): about 3x faster on a CPU than the
    pairwise contraction (the rounding of |d|^2 is far below the blob's eps^2, float32
    included)."""
    eps2 = 0.5 * (modes.eps_head**2 + modes.eps_tail**2)
    y, x = modes.points, points
    r2 = jnp.maximum(jnp.sum(x * x, 1)[:, None] + jnp.sum(y * y, 1)[None, :] - 2 * x @ y.T, 0)
    root = jnp.sqrt(r2 + eps2)  # sqrt and a division: rsqrt and pow are slower on a CPU
    b = 1.0 / (8 * jnp.pi * root * root * root)  # (K, nh)
    bm = b @ modes.moments
    bt = bm[:, :18].reshape(-1, 3, 6)
    b_yt = bm[:, 18:24]
    b_y_t = bm[:, 24:78].reshape(-1, 3, 3, 6)
    b_yyt = bm[:, 78:].reshape(-1, 3, 6)
    flow = (((r2 + 2 * eps2) * b) @ modes.moments[:, :18]).reshape(-1, 3, 6)
    flow = (flow + x[:, :, None] * (jnp.einsum("ja,jak->jk", x, bt) - b_yt)[:, None, :]
            - jnp.einsum("ja,jcak->jck", x, b_y_t) + b_yyt)
    return flow.reshape(-1, 6)


def rod_resistance(modes: HeadModes, nodes_, link_map):
    """The robot's (D, D) dissipation matrix for nonlocal hydrodynamics, D = link_map's columns,
    and the (3, D) map from the unknowns to the force of the fluid on the tail.

    `nodes_` (M + 1, 3): the tail's polyline, junction first (the rod's nodes, or the beam's);
    `link_map` (3M, D): the link midpoints' velocities per unit unknown, whose last six
    unknowns are the body's [V; Omega] (the rod's and the beam's order). With G the links'
    mobility per unit link force (`link_mobility`), K the head's flow at the midpoints
    (`head_flow`) and W = link_map - K E^T, E^T = [0, I] the map to [V; Omega], eliminating
    the head's mode amplitudes leaves the links' Schur complement S = G - K R_h^-1 K^T, the
    link forces F = S^-1 W xi and
        R = W^T S^-1 W + E R_h E^T
    (the tail's forces move the head by R_h^-1 K^T F: Faxen, module comment above)."""
    g, mid = link_mobility(nodes_, modes.eps_tail, modes.tail_profile)
    m = mid.shape[0]
    k = head_flow(modes, mid)  # (3M, 6)
    schur = g - k @ modes.mobility @ k.T
    w = link_map.at[:, -6:].add(-k)
    factor = jnp.linalg.cholesky(schur)
    half = jax.scipy.linalg.solve_triangular(factor, w, lower=True)  # L^-1 W
    resist = (half.T @ half).at[-6:, -6:].add(modes.resistance)
    # The fluid's force on the tail, -sum_k F_k with F = S^-1 W xi = L^-T (L^-1 W) xi.
    total = jnp.sum(jnp.eye(3 * m, dtype=w.dtype).reshape(m, 3, 3 * m), axis=0)  # (3, 3M)
    on_tail = -jax.scipy.linalg.solve_triangular(factor, total.T, lower=True).T @ half
    return resist, on_tail
