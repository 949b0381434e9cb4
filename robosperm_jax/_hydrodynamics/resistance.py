"""Resistive-force theory of the tail and the head's resistance (paper Eqs 5, 9-13, SPEC 1.3, 1.5).

The head's resistance comes in two models:
- `"exact"`: the exact Stokes resistance of a prolate spheroid (Oberbeck 1876; Chwang & Wu
  1975, J. Fluid Mech. 67, 787; the X^A, Y^A, X^C, Y^C functions of Kim & Karrila,
  Microhydrodynamics, 1991, Table 3.4), valid at any aspect ratio, the sphere included.
- `"paper"`: the paper's slender-body formulas (Eqs 12-13), the leading terms of the exact ones
  as the aspect ratio a / b grows. The paper's head is not slender (a / b = 2.7): the axial drag
  of Eq 12 is then 13 % too large and the axial torque of Eq 13 12 % too small.
"""

import jax
import jax.numpy as jnp

from .._rotation import hat

HEAD_MODELS = ("exact", "paper")


def rft_coefficients(robot, fluid):
    """Tangential and normal drag per unit length, Pa s (Eq 5, read as in SPEC 5).

    C_t = 2 pi mu / (ln(L/r) - 0.807),  C_n = C_b = 4 pi mu / (ln(L/r) + 0.193).
    """
    log = jnp.log(robot.tail_length / robot.tail_radius)
    c_t = 2 * jnp.pi * fluid.viscosity / (log - 0.807)
    c_n = 4 * jnp.pi * fluid.viscosity / (log + 0.193)
    return c_t, c_n


_SERIES_BELOW = 0.25  # e^2 under which g is summed as its series
_SERIES_TERMS = 26  # 0.25^26 ~ 2e-16


def _atanh_remainder(e2, ratio):
    """g = (artanh e - e) / e^3 = sum_k e^(2k) / (2k + 3) for e^2 = 1 - ratio^2, ratio = b / a:
    stable from the sphere (e = 0, g = 1/3) to the needle (e -> 1, g -> infinity). The series
    (in e^2, so smooth at the sphere) below e^2 = `_SERIES_BELOW`, where the closed form
    cancels; above it the closed form, with artanh e = ln((1 + e) / ratio), which does not lose
    1 - e to rounding as e -> 1."""
    series = sum(e2**k / (2 * k + 3) for k in range(_SERIES_TERMS))
    safe = jnp.where(e2 < _SERIES_BELOW, _SERIES_BELOW, e2)  # no 0 / 0 in the unused branch
    safe_ratio = jnp.where(e2 < _SERIES_BELOW, jnp.sqrt(1 - _SERIES_BELOW), ratio)
    e = jnp.sqrt(safe)
    closed = (jnp.log1p(e) - jnp.log(safe_ratio) - e) / (safe * e)
    return jnp.where(e2 < _SERIES_BELOW, series, closed)


def head_resistance(robot, fluid, model="exact"):
    """The head's resistances in head axes: (D_x, D_yz) in N s/m and (N_x, N_yz) in N m s.

    The fluid force and torque at the head centre are -diag(D) U_h and -diag(N) Omega
    (SPEC 1.5), x along the head's axis of symmetry.

    **Arguments:**
    - `robot`: the `Robot`; its head is the prolate spheroid of semi-axes a >= b
      (`Robot.head_semi_axes`, m).
    - `fluid`: the `Fluid`; only its viscosity mu (Pa s) enters.
    - `model`: `"exact"` (default), the exact prolate-spheroid resistance, or `"paper"`, the
      slender-body Eqs 12-13.
    """
    if model not in HEAD_MODELS:
        raise ValueError(f"head_resistance model must be one of {HEAD_MODELS}, got {model!r}")
    a, b = robot.head_semi_axes
    mu = fluid.viscosity
    if model == "paper":
        ell = jnp.log(2 * a / b)
        d_x = 4 * jnp.pi * mu * a / (ell - 0.5)  # Eq 12
        d_yz = 8 * jnp.pi * mu * a / (ell + 0.5)  # Eq 12
        n_x = 16.0 / 3.0 * jnp.pi * mu * a * b**2  # Eq 13
        n_yz = 8.0 / 3.0 * jnp.pi * mu * a**3 / (ell - 0.5)  # Eq 13, a^3 restored (SPEC 5)
        return (d_x, d_yz), (n_x, n_yz)
    # Exact: with e = sqrt(1 - b^2/a^2) and L = 2 artanh e, Kim & Karrila's
    #   X^A = 8/3 e^3 / ((1 + e^2) L - 2e),   Y^A = 16/3 e^3 / (2e + (3e^2 - 1) L),
    #   X^C = 4/3 e^3 (1 - e^2) / (2e - (1 - e^2) L),  Y^C = 4/3 e^3 (2 - e^2) / ((1 + e^2) L - 2e)
    # multiply the sphere's 6 pi mu a and 8 pi mu a^3. Written with g = (artanh e - e) / e^3,
    # each denominator is e^3 times a term that tends to a constant at the sphere:
    #   (1 + e^2) L - 2e = 2 e^3 (1 + (1 + e^2) g),   2e + (3e^2 - 1) L = e^3 (6 + (6 e^2 - 2) g),
    #   2e - (1 - e^2) L = 2 e^3 (1 - (1 - e^2) g).
    ratio = b / a
    e2 = jnp.clip(1.0 - ratio**2, 0.0, 1.0)
    g = _atanh_remainder(e2, ratio)
    d_x = 8 * jnp.pi * mu * a / (1 + (1 + e2) * g)
    d_yz = 32 * jnp.pi * mu * a / (6 + (6 * e2 - 2) * g)
    n_x = 16.0 / 3.0 * jnp.pi * mu * a * b**2 / (1 - (1 - e2) * g)  # a^3 (1 - e^2) = a b^2
    n_yz = 16.0 / 3.0 * jnp.pi * mu * a**3 * (2 - e2) / (1 + (1 + e2) * g)
    return (d_x, d_yz), (n_x, n_yz)


def tail_geometry(shape):
    """Unit tangents (N, 3) and arc-length weights (N,) of node positions (N, 3): second-order
    differences in the node index (one-sided at the ends), trapezoid in the index."""
    n = shape.shape[0]
    inner = 0.5 * (shape[2:] - shape[:-2])
    first = -1.5 * shape[0] + 2.0 * shape[1] - 0.5 * shape[2]
    last = 1.5 * shape[-1] - 2.0 * shape[-2] + 0.5 * shape[-3]
    dp = jnp.concatenate([first[None], inner, last[None]], axis=0)
    stretch = jnp.linalg.norm(dp, axis=1)
    trapezoid = jnp.ones(n, shape.dtype).at[0].set(0.5).at[-1].set(0.5)
    return dp / stretch[:, None], trapezoid * stretch


def rigid_resistance(shape, c_t, c_n, d_head, n_head, c_h):
    """(6, 6) resistance of the rigid robot about the junction on [V; Omega], body frame, and
    the (N, 3, 3) tail tensors times arc length, for the stroke's own velocity."""
    tangent, dl = tail_geometry(shape)
    eye = jnp.eye(3, dtype=shape.dtype)
    k = dl[:, None, None] * (c_n * eye + (c_t - c_n) * tangent[:, :, None] * tangent[:, None, :])
    # Rigid velocity at a point p: V + Omega x p = [I, -[p]x] [V; Omega].
    proj = jnp.concatenate([jnp.broadcast_to(eye, k.shape), -jax.vmap(hat)(shape)], axis=2)
    r_tail = jnp.einsum("kia,kij,kjb->ab", proj, k, proj)
    proj_h = jnp.concatenate([eye, -hat(c_h)], axis=1)
    r_head = proj_h.T @ jnp.diag(d_head) @ proj_h
    r_head = r_head.at[3:, 3:].add(jnp.diag(n_head))
    return r_tail + r_head, k, proj


def rft_stroke_resistance(robot, fluid, shapes, shape_rates, head_model="exact",
                          coefficients=None):
    """The (S, 6, 6) resistances about the junction on [V; Omega] (N s/m, N s, N m s blocks)
    and the (S, 6) loads of the stroke's own deformation (N, N m), body frame, at S tail
    shapes (S, N, 3) m with their time derivatives (S, N, 3) m/s: resistive-force theory on
    the tail (Eq 5; `coefficients` (C_t, C_n) Pa s, default `rft_coefficients`) beside the
    head's resistance (`head_model`, Eqs 9-13 or exact)."""
    dtype = shapes.dtype
    c_t, c_n = rft_coefficients(robot, fluid) if coefficients is None else coefficients
    (d_x, d_yz), (n_x, n_yz) = head_resistance(robot, fluid, head_model)
    d_head = jnp.stack([d_x, d_yz, d_yz]).astype(dtype)
    n_head = jnp.stack([n_x, n_yz, n_yz]).astype(dtype)
    a = robot.head_semi_axes[0]
    c_h = jnp.stack([a, 0.0 * a, 0.0 * a]).astype(dtype)
    resist, k, proj = jax.vmap(rigid_resistance, in_axes=(0, None, None, None, None, None))(
        shapes, c_t, c_n, d_head, n_head, c_h)
    # The stroke's own drag, as a load on [V; Omega]: -sum_k P_k^T K_k dp_k/dt.
    return resist, -jnp.einsum("skia,skij,skj->sa", proj, k, shape_rates)
