"""The regularized-Stokeslet kernels of the nonlocal model (`stokeslets`): the blob's
Stokeslet (Cortez et al. 2005), its exact integral along a straight segment, the head's
surface points and mobility, and the spline from the tail's nodes to its force points."""

import functools

import jax.numpy as jnp
import numpy as np
from scipy.interpolate import CubicSpline

_NEWTON_ITERATIONS = 12  # of the equal-area band positions, from a guess within 10 %


def stokeslet_matrix(x, y, eps):
    """(3n, 3m) regularized Stokeslet S_eps(x_i - y_j) of unit viscosity (Cortez, Fauci &
    Medovikov 2005, Eq 10) between points x (n, 3) and y (m, 3); eps a scalar or (n, m)."""
    d = x[:, None, :] - y[None, :, :]
    r2 = jnp.sum(d * d, axis=-1)
    e2 = eps * eps
    root = jnp.sqrt(r2 + e2)
    inv = 1.0 / (root * root * root)  # (r^2 + eps^2)^-3/2: a sqrt, not pow (several x faster)
    eye = jnp.eye(3, dtype=x.dtype)
    m = ((r2 + 2 * e2) * inv)[:, :, None, None] * eye + d[:, :, :, None] * d[:, :, None, :] * inv[
        :, :, None, None]
    return m.transpose(0, 2, 1, 3).reshape(3 * x.shape[0], 3 * y.shape[0]) / (8 * jnp.pi)


def spheroid_surface(a, b, n):
    """n quasi-uniform points on the spheroid x^2/a^2 + (y^2 + z^2)/b^2 = 1 (a along x), their
    unit outward normals (n, 3) and the area per point (each point carries area / n).

    With x = a u the area element is 2 pi a b sqrt(1 - e^2 u^2) du, e^2 = 1 - b^2/a^2, whose
    integral F(u) = (u sqrt(1 - e^2 u^2) + arcsin(e u) / e) / 2 is inverted (Newton) at the
    band centres; azimuths advance by the golden angle. Differentiable in a and b."""
    e2 = jnp.clip(1.0 - (b / a) ** 2, 0.0, 1.0)
    small = e2 < 1e-6
    e_safe = jnp.sqrt(jnp.where(small, 1e-6, e2))  # no infinite d sqrt / d e2 at the sphere

    def area_integral(u):
        asin_term = jnp.where(small, u + e2 * u**3 / 6, jnp.arcsin(e_safe * u) / e_safe)
        return 0.5 * (u * jnp.sqrt(1.0 - e2 * u * u) + asin_term)

    total = 2.0 * area_integral(jnp.ones((), a.dtype))
    target = ((np.arange(n) + 0.5) / n * 2.0 - 1.0).astype(a.dtype) * 0.5 * total
    u = target / (0.5 * total)
    for _ in range(_NEWTON_ITERATIONS):  # F is increasing and convex-concave: Newton converges
        u = jnp.clip(u - (area_integral(u) - target) / jnp.sqrt(1.0 - e2 * u * u), -1.0, 1.0)
    rho = b * jnp.sqrt(jnp.clip(1.0 - u * u, 0.0, None))
    azimuth = jnp.asarray(np.arange(n) * np.pi * (3.0 - np.sqrt(5.0)), a.dtype)
    points = jnp.stack([a * u, rho * jnp.cos(azimuth), rho * jnp.sin(azimuth)], axis=1)
    normals = points / jnp.stack([a * a, b * b, b * b])
    normals = normals / jnp.linalg.norm(normals, axis=1, keepdims=True)
    area = 2.0 * jnp.pi * a * b * total
    return points, normals, area / n


def surface_mobility(points, normals, point_area):
    """(3n, 3n) mobility of point forces on a closed surface, unit viscosity: S_eps with eps the
    spacing sqrt(point_area), plus the local correction eps / (4 A) (I - n n^T) on the diagonal
    (the O(eps) difference of the regularized and singular single layers, module docstring)."""
    eps = jnp.sqrt(point_area)
    m = stokeslet_matrix(points, points, eps)
    tangential = jnp.eye(3, dtype=points.dtype) - normals[:, :, None] * normals[:, None, :]
    idx = 3 * jnp.arange(points.shape[0])[:, None] + jnp.arange(3)[None, :]
    return m.at[idx[:, :, None], idx[:, None, :]].add(eps / (4.0 * point_area) * tangential)


@functools.lru_cache(maxsize=32)
def spline_matrix(n_nodes, n_points, ends=False):
    """(n_points, n_nodes) not-a-knot cubic spline from equally spaced nodes (index s in
    [0, 1]) to the midpoints of n_points equal intervals: positions at the tail's points; with
    `ends`, (n_points + 1, n_nodes) to the intervals' ends (the spheroidal tail's links)."""
    nodes = np.linspace(0.0, 1.0, n_nodes)
    points = np.linspace(0.0, 1.0, n_points + 1) if ends else (np.arange(n_points) + 0.5) / n_points
    kind = "not-a-knot" if n_nodes >= 4 else "natural"
    return CubicSpline(nodes, np.eye(n_nodes), axis=0, bc_type=kind)(points)


def segment_stokeslet(x, start, tangent, length, eps):
    """(3, 3) integral of the unit-viscosity regularized Stokeslet S_eps(x - y) over the
    straight segment y = start + sigma tangent, sigma in [0, length] (unit tangent), in closed
    form: with d = x - start = d_perp + b tangent, u = sigma - b, R^2 = u^2 + Delta and
    Delta = |d_perp|^2 + eps^2,
        8 pi int S = (J + eps^2 I0) I + d_perp d_perp^T I0 - (d_perp t^T + t d_perp^T) I1
                     + t t^T (J - Delta I0),
    J = [asinh(u / sqrt(Delta))], I0 = [u / (Delta R)], I1 = [-1 / R] over the segment.
    J is one logarithm, asinh(u / sqrt(Delta)) = ln((u + R) / sqrt(Delta)): J = ln(A1 / A0),
    A = u + R, written A = Delta / (R - u) where u < 0 (no cancellation; R > |u| as Delta > 0,
    so both forms are positive and finite, their derivatives too)."""
    d = x - start
    b = d @ tangent
    perp = d - b * tangent
    delta = perp @ perp + eps * eps
    u1, u0 = length - b, -b
    r1, r0 = jnp.sqrt(u1 * u1 + delta), jnp.sqrt(u0 * u0 + delta)

    def shifted(u, r):  # u + R without cancellation
        return jnp.where(u >= 0, u + r, delta / (r - u))

    j = jnp.log(shifted(u1, r1) / shifted(u0, r0))
    i0 = (u1 / r1 - u0 / r0) / delta
    i1 = 1.0 / r0 - 1.0 / r1
    eye = jnp.eye(3, dtype=x.dtype)
    pt = perp[:, None] * tangent[None, :]
    return ((j + eps * eps * i0) * eye + i0 * perp[:, None] * perp[None, :] - i1 * (pt + pt.T)
            + (j - delta * i0) * tangent[:, None] * tangent[None, :]) / (8 * jnp.pi)
