"""SO(3) helpers: the orientation stays a rotation matrix (SPEC 1.7)."""

import jax
import jax.numpy as jnp


def hat(v):
    """[v]_x, the matrix of v x . (Eqs 6 and 10 are such matrices.)"""
    z = jnp.zeros_like(v[0])
    return jnp.stack([
        jnp.stack([z, -v[2], v[1]]),
        jnp.stack([v[2], z, -v[0]]),
        jnp.stack([-v[1], v[0], z]),
    ])


def expm_so3(theta):
    """Rodrigues' formula exp([theta]_x), smooth (and differentiable) at theta = 0."""
    t2 = jnp.sum(theta**2)
    small = t2 < 1e-12
    t2s = jnp.where(small, 1.0, t2)
    t = jnp.sqrt(t2s)
    a = jnp.where(small, 1.0 - t2 / 6.0, jnp.sin(t) / t)
    b = jnp.where(small, 0.5 - t2 / 24.0, (1.0 - jnp.cos(t)) / t2s)
    k = hat(theta)
    return jnp.eye(3, dtype=theta.dtype) + a * k + b * (k @ k)


def dexp_inv_matrix(theta):
    """The 3x3 map Omega -> d theta/dt for R = R_n exp([theta]) with Omega in the body frame.

    d/dt exp([theta]) = exp([theta]) [J_r(theta) theta_dot]x, so theta_dot = J_r^-1 Omega with
    the inverse right Jacobian J_r^-1 = I + [theta]/2 + c [theta]^2,
    c = (1 - (t/2) cot(t/2)) / t^2 -> 1/12.
    """
    t2 = jnp.sum(theta**2)
    small = t2 < 1e-8
    t2s = jnp.where(small, 1.0, t2)
    t = jnp.sqrt(t2s)
    c = jnp.where(small, 1.0 / 12.0 + t2 / 720.0, (1.0 - 0.5 * t / jnp.tan(0.5 * t)) / t2s)
    k = hat(theta)
    return jnp.eye(3, dtype=theta.dtype) + 0.5 * k + c * (k @ k)


def right_jacobian(theta):
    """J_r(theta) = I - (1 - cos t) / t^2 [theta] + (t - sin t) / t^3 [theta]^2, the inverse of
    `dexp_inv_matrix`: exp([theta + d]) = exp([theta]) exp([J_r d]) to first order in d."""
    t2 = jnp.sum(theta**2)
    small = t2 < 1e-8
    t2s = jnp.where(small, 1.0, t2)
    t = jnp.sqrt(t2s)
    a = jnp.where(small, 0.5 - t2 / 24.0, (1.0 - jnp.cos(t)) / t2s)
    b = jnp.where(small, 1.0 / 6.0 - t2 / 120.0, (t - jnp.sin(t)) / (t2s * t))
    k = hat(theta)
    return jnp.eye(3, dtype=theta.dtype) - a * k + b * (k @ k)


def orthonormalize(r):
    """Gram-Schmidt on the columns: removes the rounding drift of repeated products."""
    x = r[:, 0] / jnp.linalg.norm(r[:, 0])
    y = r[:, 1] - jnp.dot(x, r[:, 1]) * x
    y = y / jnp.linalg.norm(y)
    z = jnp.cross(x, y)
    return jnp.stack([x, y, z], axis=1)


def rotation_from_x(h):
    """A rotation taking e_x to the unit vector h (rotation about e_x x h)."""
    ex = jnp.array([1.0, 0.0, 0.0], dtype=h.dtype)
    axis = jnp.cross(ex, h)
    s2 = jnp.sum(axis**2)
    c = h[0]
    k = hat(axis)
    opposite = (s2 < 1e-24) & (c < 0)
    s2s = jnp.where(s2 < 1e-24, 1.0, s2)
    r = jnp.eye(3, dtype=h.dtype) + k + (k @ k) * jnp.where(s2 < 1e-24, 0.0, (1 - c) / s2s)
    flip = jnp.diag(jnp.array([-1.0, -1.0, 1.0], dtype=h.dtype))
    return jnp.where(opposite, flip, r)


def rigid_modes(points):
    """(3n, 6) velocities of the points per unit [V; Omega] about the origin: [I, -[x]x]."""
    eye = jnp.broadcast_to(jnp.eye(3, dtype=points.dtype), (points.shape[0], 3, 3))
    return jnp.concatenate([eye, -jax.vmap(hat)(points)], axis=2).reshape(-1, 6)
