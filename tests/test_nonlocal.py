"""Nonlocal hydrodynamics (regularized Stokeslets on the head's surface and along the tail):
exact Stokes resistances, slender-body theory, an independent whole-robot solve, positive
dissipation, convergence, and the Stokes invariances of `stroke_speed(hydrodynamics=...)`."""

import functools

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import tail_point_rates
from stokeslet_reference import extrapolated_stroke_mean_velocity, stroke_mean_velocity

import robosperm_jax as rsj
from robosperm_jax._hydrodynamics.stokeslets import (
    Nonlocal,
    head_surface_resistance,
    nonlocal_resistance,
    rigid_modes,
    robot_mobility,
    spheroid_surface,
    stokeslet_matrix,
    surface_mobility,
)
from robosperm_jax._stroke import time_derivative_matrix

ROBOT = rsj.Robot()
FLUID = rsj.Fluid(viscosity=1.0)
COARSE = Nonlocal(head_points=100, tail_points=64)  # for exact properties of any resolution
EPS = np.finfo(np.float64).eps


def travelling_wave(q, t, amplitude=0.15, waves=1.2, length=300e-6, xp=np):
    """A helical-ish travelling wave, body frame: positions and their time derivatives at the
    tail parameter q in [0, 1] and time t (period 1 s), amplitude growing like q^2."""
    phase = 2 * np.pi * (waves * q - t)
    env = amplitude * length * q**2
    x = xp.stack([-length * q, env * xp.sin(phase), 0.3 * env * xp.cos(phase)], axis=-1)
    u = xp.stack([0 * q, -2 * np.pi * env * xp.cos(phase), 0.6 * np.pi * env * xp.sin(phase)],
                 axis=-1)
    return x, u


def head_swing(t):
    """The head swings +/-0.3 rad about the lab z axis: R lab <- body, body angular velocity."""
    angle, rate = 0.3 * np.sin(2 * np.pi * t), 0.6 * np.pi * np.cos(2 * np.pi * t)
    c, s = np.cos(angle), np.sin(angle)
    return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]]), np.array([0.0, 0.0, rate])


def sampled_stroke(n_samples=25, n_nodes=24, amplitude=0.15, xp=np):
    t = np.linspace(0.0, 1.0, n_samples)
    q = np.linspace(0.0, 1.0, n_nodes)
    shapes = xp.stack([travelling_wave(q, ti, amplitude, xp=xp)[0] for ti in t])
    rot = np.stack([head_swing(ti)[0] for ti in t])
    return t, shapes, rot


def exact_head(robot):
    (d_x, d_yz), (n_x, n_yz) = rsj.head_resistance(robot, FLUID, model="exact")
    return np.array([float(d_x), float(d_yz), float(n_x), float(n_yz)])


# Compiled once per resolution (op by op, each of its operations would compile by itself).
_head_surface_resistance = eqx.filter_jit(head_surface_resistance)


def surface_head(robot, n):
    r = np.asarray(_head_surface_resistance(robot, FLUID, n))
    return np.array([r[0, 0], 0.5 * (r[1, 1] + r[2, 2]), r[3, 3], 0.5 * (r[4, 4] + r[5, 5])])


@pytest.mark.parametrize("width", [56e-6, 21e-6])  # a sphere, and the paper's head
def test_the_head_alone_has_the_exact_resistance(width):
    robot = rsj.Robot(head_width=width, tail_radius=1.5e-6)
    exact = exact_head(robot)
    errors = [np.abs(surface_head(robot, n) / exact - 1) for n in (300, 600, 1200)]
    # Measured errors (D_x, D_yz, N_x, N_yz) of the corrected surface Stokeslets: the paper's
    # head 0.35/0.28/0.54/0.58 % at 300 points, 0.09/0.06/0.24/0.13 % at 600, <= 0.12 % at
    # 1200; the sphere 0.03 % (translation) and 0.3/0.14/0.07 % (rotation). They fall like
    # 1/n (h^2): 0.4 % at 600 is 1.7 times the largest measured there, and the error must halve
    # (at least to 0.65) from 600 to 1200 points: a first-order (uncorrected, O(eps)) scheme
    # is 4-10 % off at 600 points and halves only every fourfold refinement.
    assert errors[1].max() < 4e-3
    assert errors[2].max() < 0.65 * errors[1].max()
    assert errors[0].max() < 8e-3


def stimson_jeffery(distance, terms=80):
    """Drag of each of two equal spheres (radius 1) moving together along their line of centres,
    centre distance `distance`, over Stokes' 6 pi mu a U: Stimson & Jeffery (1926, Proc. R.
    Soc. A 111, 110, their lambda), as in Happel & Brenner (1965, Eq 6-3.42)."""
    alpha = np.arccosh(distance / 2)
    n = np.arange(1, terms + 1)
    num = 4 * np.sinh((n + 0.5) * alpha) ** 2 - (2 * n + 1) ** 2 * np.sinh(alpha) ** 2
    den = 2 * np.sinh((2 * n + 1) * alpha) + (2 * n + 1) * np.sinh(2 * alpha)
    return 4 / 3 * np.sinh(alpha) * np.sum(n * (n + 1) / ((2 * n - 1) * (2 * n + 3))
                                          * (1 - num / den))


def two_sphere_drag(distance, n, axis):
    """The nonlocal drag of each of two unit spheres (n surface points each) moving together,
    along (axis 0) or across (axis 1) their line of centres, over 6 pi mu a U."""
    p, normals, area = spheroid_surface(jnp.asarray(1.0), jnp.asarray(1.0), n)
    shift = jnp.array([0.5 * distance, 0.0, 0.0])
    a = surface_mobility(p, normals, area)
    b = stokeslet_matrix(p + shift, p - shift, jnp.sqrt(area))  # equal blobs: the same kernel
    u = jnp.zeros((2 * n, 3)).at[:, axis].set(1.0).ravel()
    force = jnp.linalg.solve(jnp.block([[a, b], [b.T, a]]), u).reshape(2 * n, 3)
    return float(jnp.sum(force[:n, axis])) / (6 * np.pi)


def test_two_spheres_have_the_exact_two_sphere_resistance():
    # Along the line of centres at d = 3a: the exact series, 0.6983 (30 % below Stokes).
    along = stimson_jeffery(3.0)
    # Across at d = 6a (11 % below Stokes), by reflections (Batchelor 1976, J. Fluid Mech. 74,
    # 1; Jeffrey & Onishi 1984, J. Fluid Mech. 139, 261): the equal spheres' mobilities
    # y11 = 1 - 17/(16 r^6), y12 = 3/(4r) + 1/(2r^3) in units of 1/(6 pi mu a), r = d/a. The
    # same expansion along (x11 = 1 - 15/(4 r^4), x12 = 3/(2r) - 1/r^3 + 75/(4 r^7)) is within
    # 1e-4 of Stimson & Jeffery at r = 6, our estimate of its truncation error across.
    rho = 6.0
    across = 1 / (1 - 17 / (16 * rho**6) + 3 / (4 * rho) + 1 / (2 * rho**3))
    x11_x12 = 1 + 1.5 / rho - 1 / rho**3 - 15 / (4 * rho**4) + 75 / (4 * rho**7)
    assert abs(1 / x11_x12 / stimson_jeffery(rho) - 1) < 2e-4
    # Measured at 300 / 600 points per sphere: along +0.04 / -0.007 %, across +0.08 / +0.04 %
    # (0.22 / 0.26 % at 150). 0.2 % at 600 points is five times the largest measured error,
    # and a tenth of what the other sphere does across (11 %).
    np.testing.assert_allclose(two_sphere_drag(3.0, 600, 0), along, rtol=2e-3)
    np.testing.assert_allclose(two_sphere_drag(rho, 600, 1), across, rtol=2e-3)


SQRT_E = float(np.sqrt(np.e))


def straight_rod_resistance(slenderness, eps_over_radius=SQRT_E, per_blob=2):
    """Axial and transverse drag per length of a rigid straight rod (length 1, unit viscosity)
    of regularized Stokeslets, spacing eps / per_blob."""
    eps = eps_over_radius / slenderness
    n = int(np.ceil(per_blob / eps))
    x = jnp.zeros((n, 3)).at[:, 0].set((jnp.arange(n) + 0.5) / n)
    modes = rigid_modes(x)[:, :3]
    r = modes.T @ jnp.linalg.solve(stokeslet_matrix(x, x, eps), modes)
    return float(r[0, 0]), float(r[1, 1])


@pytest.mark.nightly
def test_a_slender_rod_has_the_slender_body_drag():
    # eps = sqrt(e) r makes the regularized line Johnson's slender-body theory (_nonlocal), and
    # the paper's RFT coefficients (Eq 5) are that theory's local operator averaged along a
    # straight rod: the two must agree to O(1 / ln^2(L/r)), and to the leading logarithm.
    errors, log_errors = [], []
    for slenderness in (30.0, 100.0, 300.0, 1000.0):
        robot = rsj.Robot(tail_length=slenderness * 1.5e-6, tail_radius=1.5e-6)
        c_t, c_n = (float(c) for c in rsj.rft_coefficients(robot, FLUID))
        drag_t, drag_n = straight_rod_resistance(slenderness)
        log = np.log(slenderness)
        errors.append(np.array([drag_t / c_t - 1, drag_n / c_n - 1]) * log**2)
        log_errors.append(np.array([drag_t * log / (2 * np.pi) - 1,
                                    drag_n * log / (4 * np.pi) - 1]))
    errors, log_errors = np.array(errors), np.array(log_errors)
    # Measured (drag / RFT - 1) ln^2: 0.49-0.66 tangential, 0.34-0.50 normal (the relative
    # differences 4.3 % down to 1.0 %); bounded by 0.8, so O(1/ln^2). A blob eps = r misses
    # the O(1) constants: (drag / RFT - 1) ln^2 ~ ln, 1.9-4 here.
    assert np.all(np.abs(errors) < 0.8)
    wrong_t, _ = straight_rod_resistance(1000.0, eps_over_radius=1.0)
    c_t = 2 * np.pi / (np.log(1000.0) - 0.807)
    assert abs(wrong_t / c_t - 1) * np.log(1000.0) ** 2 > 0.8
    # Against the bare logarithm (C_t ~ 2 pi mu / ln, C_n ~ 4 pi mu / ln): the difference
    # is O(1 / ln) and falls as the rod grows slender.
    assert np.all(np.diff(np.abs(log_errors[:, 0])) < 0)
    assert np.all(np.abs(log_errors) * np.log([30, 100, 300, 1000])[:, None] < 2.5)


def test_the_whole_robot_agrees_with_an_independent_dense_solve():
    # The uniform blob (the spheroidal default's check, the tail's links aside, is the next
    # test). The reference (tests/stokeslet_reference.py, numpy) discretises the same flow model
    # differently: the head with the classic uncorrected blob 0.3 h at 150 and 300 points,
    # extrapolated in h; the tail on the analytic centreline with analytic rates; one dense
    # bordered solve per instant, 12 instants (the periodic trapezoid). Its convergence: the
    # 150/300 extrapolation is within 0.014 % of the 600/1200 one, 6 instants within 0.04 % of
    # 12. The library: 24 nodes, 25 samples (spline in space, sixth-order differences in
    # time: 1e-5 of the speed against 48 nodes / 49 samples), its head at 400 points within
    # 0.05 % of 1600. Both use 160 tail points (their shared tail discretisation, whose own
    # convergence the next test checks). Measured agreement: 0.05 %. 0.2 % is three times the
    # summed error budget (0.014 + 0.04 + 0.05).
    length, radius = ROBOT.tail_length, ROBOT.tail_radius
    a, b = ROBOT.head_semi_axes
    reference, _, _ = extrapolated_stroke_mean_velocity(
        float(a), float(b), float(radius), 1.0, travelling_wave, head_swing, n_head=150,
        n_tail=160, n_times=12)
    assert float(length) == 300e-6
    t, shapes, rot = sampled_stroke()
    ours = rsj.stroke_speed(ROBOT, FLUID, t, shapes, rot, gravity=False,
                            hydrodynamics=Nonlocal(tail_points=160, tail_profile="uniform"))
    speed = np.linalg.norm(reference)
    np.testing.assert_allclose(ours.mean_velocity, reference, rtol=0, atol=2e-3 * speed)
    # ... and the nonlocal speed is not the RFT one (20 % apart here).
    rft = rsj.stroke_speed(ROBOT, FLUID, t, shapes, rot, gravity=False)
    assert abs(float(rft.mean_speed) / float(ours.mean_speed) - 1) > 0.1


@pytest.mark.nightly  # CI's sibling: the uniform blob's above (the same head and coupling)
def test_the_spheroidal_robot_agrees_with_an_independent_dense_solve():
    # The default (spheroidal) blob: the reference's tail is a point sum with each point's own
    # blob (`spheroidal_blob`, the pairs symmetrised), which resolves the blob only where it is
    # wider than the spacing, so it converges like h^2 (measured 19.49 / 20.34 / 20.56 /
    # 20.62 um/s at 160 / 320 / 640 / 1280 points): Richardson's extrapolation of 640 and
    # 1280 points (correction 0.1 %) with the head's of 150 and 300 points (0.17 %, first
    # order) added; 6 instants (0.014 % from 12). The library's links need no such care
    # (256 links within 0.02 % of converged). Measured agreement: 0.004 %. 0.2 % is 1.5 times
    # the summed budget (a third of each extrapolation, 0.09 %, the time sampling and the
    # library's own 0.02 + 0.05 % at its tail and head).
    a, b = (float(x) for x in ROBOT.head_semi_axes)
    args = (a, b, float(ROBOT.tail_radius), 1.0, travelling_wave, head_swing)
    runs = {(nh, nt): stroke_mean_velocity(*args, nh, nt, 6, spheroidal=True)
            for nh, nt in ((150, 640), (300, 640), (150, 1280))}
    h1, h2 = 1.0, np.sqrt(0.5)  # the head's spacing ~ n^(-1/2), first order
    head = (h1 * runs[300, 640] - h2 * runs[150, 640]) / (h1 - h2) - runs[150, 640]
    tail = (runs[150, 1280] - runs[150, 640]) / 3  # second order in the tail's spacing
    reference = runs[150, 1280] + tail + head
    t, shapes, rot = sampled_stroke()
    ours = rsj.stroke_speed(ROBOT, FLUID, t, shapes, rot, gravity=False, hydrodynamics="nonlocal")
    speed = np.linalg.norm(reference)
    np.testing.assert_allclose(ours.mean_velocity, reference, rtol=0, atol=2e-3 * speed)
    # ... and the uniform blob's robot is not that: 5 % faster here.
    uniform = rsj.stroke_speed(ROBOT, FLUID, t, shapes, rot, gravity=False,
                               hydrodynamics=Nonlocal(tail_profile="uniform"))
    assert float(uniform.mean_speed) / float(ours.mean_speed) - 1 > 0.02


def test_the_default_resolution_is_within_one_percent_of_converged():
    # The analytic stroke at 9 samples (the time sampling is the same for all resolutions).
    t, shapes, rot = sampled_stroke(n_samples=9)

    def speed(head_points, tail_points):
        return float(rsj.stroke_speed(ROBOT, FLUID, t, shapes, rot, gravity=False,
                                      hydrodynamics=Nonlocal(head_points, tail_points)
                                      ).mean_speed)

    default = Nonlocal()
    # The two resolutions' errors are nearly independent (measured: the tail's changes by
    # 0.02 % between 100 and 400 head points), so each is refined alone, the other coarse.
    tail = [speed(100, n) for n in (128, default.tail_points, 384)]
    head = [speed(n, 64) for n in (default.head_points, 800)]
    tail_error = tail[1] / tail[2] - 1
    head_error = head[0] / head[1] - 1
    # Measured (the default spheroidal blob): the tail's links converge like h^2 (against
    # 384 links: 64 0.15 % low, 128 0.042 %, 256 0.009 %), the head like h^2 (400 points
    # within 0.045 % of 1600). The default's summed error against the refined ones must stay
    # within the 1 % target, and 128 tail points, farther off, show the convergence is
    # monotone. (The uniform blob's points: 160 1.1 % low, 256 0.3 %.)
    assert abs(tail_error) + abs(head_error) < 1e-2
    assert abs(tail[0] / tail[2] - 1) > 2 * abs(tail_error)


@functools.cache
def _jitted(fn):
    """`fn` compiled once for this module's shapes (op by op, the dense solves' small ops
    cost more than the compile)."""
    return jax.jit(fn)


@pytest.mark.parametrize("profile", ["spheroidal", "uniform"])
def test_the_dissipation_is_positive(profile):
    # For random shapes and random rigid + deformation velocities, the power the points put into
    # the fluid, F . u with M F = u, is positive; the eliminated (6, 6) resistance too; and the
    # block elimination of `nonlocal_resistance` is the dense solve.
    rng = np.random.default_rng(3)
    method = Nonlocal(head_points=150, tail_points=80, tail_profile=profile)
    q = np.linspace(0, 1, 16)
    for _ in range(3):
        bend = rng.normal(size=(2, 3)) @ np.stack([q**2, q**3, q**4]) * 0.2
        shape = np.stack([-q, bend[0], bend[1]], axis=1) * 300e-6
        m, points = _jitted(robot_mobility)(ROBOT, FLUID, jnp.asarray(shape), method)
        m = np.asarray(m)
        # Symmetric by construction (the kernel of -d is that of d; the links' block is
        # 0.5 (G + G^T)): only a contraction (FMA) fused otherwise at (i, j) than at (j, i)
        # parts them, by an ulp. 16 eps of the largest entry (1e-12 before); measured 0.2 eps.
        np.testing.assert_allclose(m, m.T, rtol=0, atol=16 * EPS * np.abs(m).max())
        eig = np.linalg.eigvalsh(m)
        assert eig.min() > 0  # measured 1e-3 of the largest, far beyond rounding (n eps)
        cond = eig.max() / eig.min()  # 1.0e3 measured
        n_head = method.head_points
        for _ in range(4):
            xi = rng.normal(size=6) * np.array([1, 1, 1, 1e4, 1e4, 1e4]) * 1e-5
            u = np.asarray(rigid_modes(points)) @ xi
            u[3 * n_head:] += rng.normal(size=3 * method.tail_points) * 1e-5
            force = np.linalg.solve(m, u)
            assert force @ u > 0
        rate = rng.normal(size=shape.shape) * 1e-5
        resist, load = _jitted(nonlocal_resistance)(ROBOT, FLUID, jnp.asarray(shape[None]),
                                                    jnp.asarray(rate[None]), method)
        assert np.linalg.eigvalsh(np.asarray(resist[0])).min() > 0
        modes = np.asarray(rigid_modes(points))
        u_def = np.zeros(len(points) * 3)
        u_def[3 * n_head:] = tail_point_rates(shape, rate, method).ravel()
        dense = modes.T @ np.linalg.solve(m, modes)
        scale = np.sqrt(np.diag(dense))  # N s/m, N s, N m s blocks: compare in their units
        # Two backward-stable solves with M (Cholesky by blocks; dense LU): they agree to
        # ~eps cond(M) of the result. 8 eps cond = 1.8e-12 allowed (1e-9 before); measured
        # <= 2.5 eps for the resistance, <= 8 eps for the load.
        np.testing.assert_allclose(resist[0] / np.outer(scale, scale),
                                   dense / np.outer(scale, scale), rtol=0, atol=8 * EPS * cond)
        dense_load = -modes.T @ np.linalg.solve(m, u_def)
        np.testing.assert_allclose(load[0] / scale, dense_load / scale, rtol=0,
                                   atol=8 * EPS * cond * np.abs(dense_load / scale).max())


def test_the_stokes_invariances_hold():
    t, shapes, rot = sampled_stroke()
    still = rsj.stroke_speed(ROBOT, FLUID, t, np.broadcast_to(shapes[:1], shapes.shape),
                             gravity=False, hydrodynamics=COARSE)
    forward = rsj.stroke_speed(ROBOT, FLUID, t, shapes, hydrodynamics=COARSE)
    backward = rsj.stroke_speed(ROBOT, FLUID, t, shapes[::-1], hydrodynamics=COARSE)
    assert abs(float(forward.mean_speed)) > 1e-6
    peak = np.abs(np.asarray(forward.velocity)).max()  # m/s, the moving stroke's scale
    # A still tail: its rates are the time stencils' row sums (zero but for rounding, 7 eps of
    # the rows' absolute sums) times the shape; its velocity is at most that fraction of the
    # moving stroke's rates times the moving stroke's velocity: 3e-17 m/s (a bare 1e-16
    # before, for speeds ~1e-5). Measured 2.5e-19.
    deriv = time_derivative_matrix(len(t)) / (t[1] - t[0])
    rate_rounding = 7 * EPS * np.abs(deriv).sum(1).max() * np.abs(shapes).max()
    rate = np.abs(np.einsum("st,tnk->snk", deriv, shapes)).max()
    np.testing.assert_allclose(still.mean_velocity, 0.0, atol=rate_rounding / rate * peak)
    # Time reversal: the same solves with the rates negated (mirrored stencils), in exact
    # arithmetic; the orientations are products of the 24 Magnus steps in either order, ~16
    # roundings each: ~2 x 24 x 16 eps of the velocities. 32 n eps of the peak allowed (n = 25
    # samples: 5e-18 m/s; rtol 1e-6 before). Measured 80 eps of the peak.
    np.testing.assert_allclose(
        forward.orientation[-1].T @ forward.mean_velocity,
        -(backward.orientation[0].T @ backward.mean_velocity), rtol=0,
        atol=32 * len(t) * EPS * peak)
    ref = rsj.stroke_speed(ROBOT, FLUID, t, shapes, rot, gravity=False, hydrodynamics=COARSE)
    thick = rsj.stroke_speed(ROBOT, rsj.Fluid(viscosity=7.0), t, shapes, rot, gravity=False,
                             hydrodynamics=COARSE)
    # Stokes: the resistance and the load are computed at unit viscosity and scaled by mu (a
    # rounding each), which the 3x3 force solve amplifies by its condition (~3): a few eps of
    # each sample's velocity. 32 eps of the peak allowed (rtol 1e-9 and a bare 1e-18 m/s
    # before); measured 1.3 eps a sample, 0 on the mean.
    np.testing.assert_allclose(thick.mean_velocity, ref.mean_velocity, rtol=0,
                               atol=32 * EPS * np.abs(np.asarray(ref.velocity)).max())


def test_a_reciprocal_stroke_does_not_swim():
    # The scallop theorem: a straight tail flapping through a one-parameter family of shapes,
    # angle 0.5 cos(2 pi t), retraces its path; torque-free, it ends where it started.
    t = np.linspace(0.0, 1.0, 25)
    angle = 0.5 * np.cos(2 * np.pi * t)
    q = np.linspace(0.0, 1.0, 16)[None, :] * 300e-6
    shapes = np.stack([-q * np.cos(angle)[:, None], q * np.sin(angle)[:, None],
                       0 * q * angle[:, None]], axis=-1)
    res = rsj.stroke_speed(ROBOT, FLUID, t, shapes, hydrodynamics=COARSE)
    peak = float(np.abs(np.asarray(res.velocity)).max())
    assert peak > 1e-6  # it moves back and forth ...
    # ... and comes back: the velocities at t and 1 - t are opposite in exact arithmetic (the
    # same shape, the rates reversed); rounding parts them, chiefly the orientations there,
    # products of different numbers of the 24 Magnus steps (~16 roundings each). 32 n eps of
    # the peak allowed (n = 25 samples: 1.8e-13; 1e-9 before), against 0.29 of the peak for
    # the travelling wave of `sampled_stroke`. Measured 70 eps of the peak.
    assert float(np.linalg.norm(res.mean_velocity)) < 32 * len(t) * EPS * peak


def test_the_speed_has_a_finite_gradient_in_the_stroke_amplitude():
    def speed(amplitude):
        t, shapes, rot = sampled_stroke(n_samples=13, amplitude=amplitude, xp=jnp)
        return rsj.stroke_speed(ROBOT, FLUID, t, shapes, rot, gravity=False,
                                hydrodynamics=COARSE).mean_speed

    amp = 0.15
    grad = float(jax.grad(speed)(jnp.asarray(amp)))
    step = 1e-4
    fd = (float(speed(jnp.asarray(amp + step))) - float(speed(jnp.asarray(amp - step)))) / (
        2 * step)
    # Central differences: O(step^2) ~ 1e-8 of the derivative here; rounding ~1e-12 / step.
    assert np.isfinite(grad) and abs(grad) > 0
    assert grad == pytest.approx(fd, rel=1e-6)


def test_the_speed_vmaps_over_strokes_and_fluids():
    def speed(amplitude, viscosity):
        t, shapes, rot = sampled_stroke(n_samples=13, amplitude=amplitude, xp=jnp)
        return rsj.stroke_speed(ROBOT, rsj.Fluid(viscosity=viscosity), t, shapes, rot,
                                hydrodynamics=COARSE).mean_speed

    amps, mus = jnp.array([0.1, 0.15]), jnp.array([1.0, 5.0])
    batched = jax.vmap(speed)(amps, mus)
    one_by_one = [float(speed(a, m)) for a, m in zip(amps, mus, strict=True)]
    # With gravity on (the default), the viscosity changes the sinking and so the speed.
    # The same solves batched or not, fused otherwise: rounding apart, amplified by the
    # solves' conditions (cond M ~ 1e3, as in test_the_dissipation_is_positive, times the
    # 3x3 force solve's ~3): ~1e-12. 1e-10 kept; measured 1 eps (float32: 1.5 eps32).
    np.testing.assert_allclose(batched, one_by_one, rtol=1e-10)
    assert abs(one_by_one[1] / one_by_one[0] - 1) > 0.1


def test_float32_gives_the_float64_speed():
    t, shapes, rot = sampled_stroke(n_samples=13)
    f64 = rsj.stroke_speed(ROBOT, FLUID, t, shapes, rot, gravity=False, hydrodynamics=COARSE)
    f32 = rsj.stroke_speed(ROBOT, FLUID, t.astype(np.float32), shapes.astype(np.float32),
                           rot.astype(np.float32), gravity=False, hydrodynamics=COARSE)
    assert f32.mean_speed.dtype == jnp.float32
    # The float32 resistances are within 2e-4 of the float64 ones (measured); the speed within
    # 1e-7 here. 1e-3 leaves room for less benign strokes and still catches a lost scaling.
    assert float(f32.mean_speed) == pytest.approx(float(f64.mean_speed), rel=1e-3)


def test_the_nonlocal_choice_is_checked():
    with pytest.raises(ValueError, match="head_points"):
        Nonlocal(head_points=5)
    with pytest.raises(ValueError, match="hydrodynamics"):
        rsj.stroke_speed(ROBOT, FLUID, *sampled_stroke()[:2], hydrodynamics="slender")
