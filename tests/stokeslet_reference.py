"""An independent Stokes-flow reference: dense regularized Stokeslets (Cortez, Fauci & Medovikov
2005, Phys. Fluids 17, 031504) on a body's surface, in numpy, sharing no code with the library.

The blob phi_eps = 15 eps^4 / (8 pi (r^2 + eps^2)^(7/2)) gives the velocity kernel
  S_eps(x) = [(r^2 + 2 eps^2) I + x x^T] / (8 pi mu (r^2 + eps^2)^(3/2)).
Rigid motions are prescribed on quasi-uniform surface points (equal-area bands along the axis,
golden-angle azimuths), the point forces solved for densely, and summed to the force and torque.
Its error is O(eps) with eps a fixed fraction of the point spacing h, so two resolutions
extrapolate (Richardson, first order in h) to the continuum resistance.
"""

import numpy as np


def spheroid_points(a, b, n):
    """n quasi-uniform points on the spheroid x^2/a^2 + (y^2 + z^2)/b^2 = 1, and its area."""
    x = np.linspace(-a, a, 20001)
    rho = b * np.sqrt(np.clip(1 - (x / a) ** 2, 0, None))
    slope = np.gradient(rho, x)
    d_area = 2 * np.pi * rho * np.sqrt(1 + slope**2)
    cumulative = np.concatenate([[0], np.cumsum(0.5 * (d_area[1:] + d_area[:-1]) * np.diff(x))])
    area = cumulative[-1]
    xs = np.interp((np.arange(n) + 0.5) / n * area, cumulative, x)
    r = b * np.sqrt(np.clip(1 - (xs / a) ** 2, 0, None))
    azimuth = np.arange(n) * np.pi * (3 - np.sqrt(5))
    return np.stack([xs, r * np.cos(azimuth), r * np.sin(azimuth)], axis=1), area


def stokeslet_matrix(points, eps, mu):
    """(3n, 3n) velocities at `points` per unit point force at `points`."""
    d = points[:, None, :] - points[None, :, :]
    r2 = np.sum(d**2, axis=-1)
    den = (r2 + eps**2) ** 1.5
    m = (np.eye(3) * ((r2 + 2 * eps**2) / den)[..., None, None]
         + d[..., :, None] * d[..., None, :] / den[..., None, None])
    n = len(points)
    return m.transpose(0, 2, 1, 3).reshape(3 * n, 3 * n) / (8 * np.pi * mu)


def rigid_resistance(points, spacing, mu, blob=0.3):
    """(6, 6) resistance of the rigid body through `points` about the origin:
    [F; T] = -R [U; Omega] for the fluid's force and torque on the body."""
    n = len(points)
    m = stokeslet_matrix(points, blob * spacing, mu)
    motions = np.zeros((n, 3, 6))
    for k in range(3):
        motions[:, k, k] = 1.0  # translation
        unit = np.zeros(3)
        unit[k] = 1.0
        motions[:, :, 3 + k] = np.cross(unit, points)  # rotation
    forces = np.linalg.solve(m, motions.reshape(3 * n, 6)).reshape(n, 3, 6)
    force = forces.sum(axis=0)
    torque = np.cross(points[:, :, None], forces, axis=1).sum(axis=0)
    return np.concatenate([force, torque], axis=0)


def spheroid_resistance(a, b, mu, n):
    """The spheroid's (6, 6) resistance at n points, and the point spacing sqrt(area / n)."""
    points, area = spheroid_points(a, b, n)
    spacing = np.sqrt(area / n)
    return rigid_resistance(points, spacing, mu), spacing


def extrapolated_spheroid_resistance(a, b, mu, n):
    """Richardson extrapolation (first order in the spacing) of n and 2n points."""
    coarse, h1 = spheroid_resistance(a, b, mu, n)
    fine, h2 = spheroid_resistance(a, b, mu, 2 * n)
    return (h1 * fine - h2 * coarse) / (h1 - h2)


# --- The whole robot: a prescribed stroke ------------------------------------------------------
# The same flow model as the library's nonlocal hydrodynamics, discretised independently: the
# head as above (blob 0.3 h, no correction, extrapolated in h), the tail as a line of
# regularized Stokeslets with eps = sqrt(e) r (the blob that makes the line Johnson's
# slender-body theory: the straight-segment integrals of the blob give
# [2 t t L_eps + (I - t t)(L_eps + 2)] f / (8 pi mu) against Johnson's
# [(I + t t) L_r + (I - 3 t t)] f / (8 pi mu), equal when L_eps = L_r - 1), at points taken on
# the analytic centreline itself, the head-tail pairs with eps^2 the mean of the two; the
# rigid motion, the force balance and the deformation velocity written out as one dense
# bordered system per instant, with the stroke's rates differentiated analytically.


def pair_matrix(x, y, eps, mu):
    """(3n, 3m) velocities at x per unit point forces at y, blob eps (a scalar, or (m,): each
    source's own)."""
    d = x[:, None, :] - y[None, :, :]
    r2 = np.einsum("ijk,ijk->ij", d, d)
    e2 = np.broadcast_to(np.asarray(eps, float) ** 2, (len(y),))[None, :]
    den = (r2 + e2) ** 1.5
    m = (np.eye(3) * ((r2 + 2 * e2) / den)[..., None, None]
         + d[..., :, None] * d[..., None, :] / den[..., None, None])
    return m.transpose(0, 2, 1, 3).reshape(3 * len(x), 3 * len(y)) / (8 * np.pi * mu)


def spheroidal_blob(points, eps):
    """Per-point blobs eps e sqrt(s (1 - s)) of a tail line sampled at the midpoints of equal
    parameter intervals, s the arc-length fraction (from the chords between the points, half a
    spacing beyond each end): the blob of a slender spheroid's radius profile (Tornberg &
    Shelley 2004), whose local slender-body term is the same all along the tail."""
    chords = np.linalg.norm(np.diff(points, axis=0), axis=1)
    ends = np.concatenate([[0.5 * chords[0]], 0.5 * (chords[1:] + chords[:-1]),
                           [0.5 * chords[-1]]])  # each point's share of the length
    s = (np.cumsum(ends) - 0.5 * ends) / ends.sum()
    return eps * np.e * np.sqrt(s * (1 - s))


def robot_velocity(head_points, head_eps, tail_points, tail_rates, tail_eps, omega, mu,
                   profile=None):
    """The junction velocity V (3,) of the robot whose points move with V + omega x x (+ the
    tail's rates) and on which the fluid's force vanishes (its torque is whatever keeps the
    prescribed omega): M F - [I] V = omega x x + u_def, sum F = 0. `profile`: the tail points'
    own blobs (nt,) in the tail's self-interaction (None: tail_eps); the head-tail pairs keep
    tail_eps."""
    cross_eps = np.sqrt(0.5 * (head_eps**2 + tail_eps**2))
    nh, nt = len(head_points), len(tail_points)
    n = nh + nt
    a = np.zeros((3 * n + 3, 3 * n + 3))
    a[:3 * nh, :3 * nh] = pair_matrix(head_points, head_points, head_eps, mu)
    tail = pair_matrix(tail_points, tail_points, tail_eps if profile is None else profile, mu)
    a[3 * nh:3 * n, 3 * nh:3 * n] = 0.5 * (tail + tail.T)  # each pair's two blobs, symmetric
    a[:3 * nh, 3 * nh:3 * n] = pair_matrix(head_points, tail_points, cross_eps, mu)
    a[3 * nh:3 * n, :3 * nh] = a[:3 * nh, 3 * nh:3 * n].T
    translation = np.tile(np.eye(3), (n, 1))
    a[:3 * n, 3 * n:] = -translation
    a[3 * n:, :3 * n] = translation.T
    points = np.concatenate([head_points, tail_points])
    rhs = np.concatenate([np.cross(omega, points)
                          + np.concatenate([np.zeros((nh, 3)), tail_rates]), ]).ravel()
    return np.linalg.solve(a, np.concatenate([rhs, np.zeros(3)]))[3 * n:]


def stroke_mean_velocity(a, b, tail_radius, mu, stroke, rotation, n_head, n_tail, n_times,
                         blob=0.3, spheroidal=False):
    """Lab mean velocity (3,) of the head centre over one period (1 s) of the stroke:
    `stroke(q, t)` -> body-frame tail positions and their time derivatives at the tail's
    parameter q in [0, 1] (the junction at q = 0); `rotation(t)` -> (R lab <- body, body
    angular velocity). Head: n_head points, blob `blob` times the spacing; tail: the midpoints
    of n_tail equal intervals of q; time: the periodic trapezoid on n_times instants.
    `spheroidal`: the tail's blob on the spheroidal profile (`spheroidal_blob`), else uniform."""
    surface, area = spheroid_points(a, b, n_head)
    head = surface + np.array([a, 0.0, 0.0])  # the junction is a behind the head's centre
    spacing = np.sqrt(area / n_head)
    q = (np.arange(n_tail) + 0.5) / n_tail
    total = np.zeros(3)
    for t in np.arange(n_times) / n_times:
        points, rates = stroke(q, t)
        rot, omega = rotation(t)
        eps = np.sqrt(np.e) * tail_radius
        v = robot_velocity(head, blob * spacing, points, rates, eps, omega, mu,
                           spheroidal_blob(points, eps) if spheroidal else None)
        total += rot @ (v + np.cross(omega, [a, 0.0, 0.0]))
    return total / n_times


def extrapolated_stroke_mean_velocity(a, b, tail_radius, mu, stroke, rotation, n_head, n_tail,
                                      n_times, spheroidal=False):
    """Richardson extrapolation (first order in the head's spacing) of n_head and 2 n_head."""
    coarse = stroke_mean_velocity(a, b, tail_radius, mu, stroke, rotation, n_head, n_tail,
                                  n_times, spheroidal=spheroidal)
    fine = stroke_mean_velocity(a, b, tail_radius, mu, stroke, rotation, 2 * n_head, n_tail,
                                n_times, spheroidal=spheroidal)
    h1, h2 = 1.0, np.sqrt(0.5)  # spacing ~ n^(-1/2)
    return (h1 * fine - h2 * coarse) / (h1 - h2), coarse, fine
