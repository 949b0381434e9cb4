"""Speeds from a prescribed stroke: a simulated period reproduces its own speed, and the
prescribed-stroke problem keeps the Stokes invariances."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import as_dtype, rounding_tolerance

import robosperm_jax as rsj
from robosperm_jax._stroke import time_derivative_matrix

ROBOT = rsj.Robot()
FLUID = rsj.Fluid(viscosity=1.0)
EPS = np.finfo(np.float64).eps


@pytest.mark.parametrize("mode, frequency, tail_model", [
    pytest.param("planar", 1.0, "small_deflection", marks=pytest.mark.nightly),
    ("helical", 2.0, "rod")])  # CI: the rod, the tail model of the paper's amplitudes
def test_a_simulated_period_swims_at_its_own_speed(mode, frequency, tail_model):
    field = (rsj.PlanarField if mode == "planar" else rsj.HelicalField)(frequency=frequency)
    # The default resolution without error control: the stroke is what is compared.
    res = rsj.simulate(ROBOT, FLUID, field, rsj.SimConfig(tail_model=tail_model, accuracy=None))
    assert res.status_name == "ok"
    stroke = rsj.stroke_speed(ROBOT, FLUID, res.time, res.tail_shape, res.orientation)
    # The default 32 samples per period (0.03-0.2 % measured here and at helical 1 Pa s, 1 Hz;
    # the simulator's own 128 steps per period agree with the continuous stroke to that order).
    assert float(stroke.mean_speed) == pytest.approx(float(res.mean_speed), rel=3e-3)
    np.testing.assert_allclose(stroke.heading, res.heading, atol=1e-2)


def travelling_wave(n_samples=49, n_nodes=20, amplitude=0.15, waves=1.2, roll=0.0):
    """A planar-ish travelling wave on a 200 um tail, one period of 1 s, body frame, and a head
    that swings and (optionally) rolls about its axis."""
    t = np.linspace(0.0, 1.0, n_samples)
    q = np.linspace(0.0, 1.0, n_nodes)
    length = 200e-6
    phase = 2 * np.pi * (waves * q[None, :] - t[:, None])
    envelope = q[None, :] ** 2
    y = amplitude * length * envelope * np.sin(phase)
    z = 0.3 * amplitude * length * envelope * np.cos(phase)
    shapes = np.stack([-length * np.broadcast_to(q, y.shape), y, z], axis=-1)
    angle = 0.3 * np.sin(2 * np.pi * t)
    rot = np.array([[[np.cos(a), -np.sin(a), 0], [np.sin(a), np.cos(a), 0], [0, 0, 1]]
                    for a in angle])
    roll_m = np.array([[[1, 0, 0], [0, np.cos(r), -np.sin(r)], [0, np.sin(r), np.cos(r)]]
                       for r in roll * t])
    return t, shapes, rot @ roll_m


def rate_rounding(t, shapes):
    """The rounding of the stroke's rates d @ p (m/s): 16 eps of sum_j |d_ij| |p_j| / dt, the
    sum that each row of `time_derivative_matrix` cancels down to the rate (0.27 m/s against
    rates of 2e-4 m/s for `travelling_wave`). Velocities follow the rates with a gain of order
    one, so a velocity that should vanish by symmetry vanishes to this."""
    return 16 * EPS * (np.max(np.abs(time_derivative_matrix(len(t))).sum(1)) / (t[1] - t[0])
                       * np.max(np.abs(shapes)))


def test_the_difference_stencils_are_sixth_order():
    t = np.linspace(0, 1, 33)
    d = time_derivative_matrix(33) / (t[1] - t[0])
    for k in range(7):  # exact on polynomials of degree 6
        # To rounding: each row sums 7 products, so its error is a few eps of sum |d_ij t_j^k|
        # (up to 1e-13 here; measured 0.63 eps of it, AVX2 the same). A fifth-order stencil
        # misses t^6 by ~h^5 = 3e-8.
        err = np.abs(d @ t**k - k * t ** max(k - 1, 0) * (k > 0))
        assert np.all(err <= 16 * EPS * (np.abs(d) @ np.abs(t**k))), (k, err.max())


def test_no_stroke_no_motion_and_reversed_stroke_reversed_motion():
    t, shapes, rot = travelling_wave()
    still = rsj.stroke_speed(ROBOT, FLUID, t, np.broadcast_to(shapes[:1], shapes.shape),
                             gravity=False)
    # Rounding: the rates of a constant stroke are d @ p, zero to `rate_rounding` (9.5e-16
    # m/s). Measured 2.8e-19 m/s (the centred rows cancel exactly), AVX2 the same; the stroke
    # swims at 3.9e-6 m/s.
    np.testing.assert_allclose(still.mean_velocity, 0.0, rtol=0, atol=rate_rounding(t, shapes))
    forward = rsj.stroke_speed(ROBOT, FLUID, t, shapes)
    backward = rsj.stroke_speed(ROBOT, FLUID, t, shapes[::-1])
    assert abs(float(forward.mean_speed)) > 1e-8
    # Kinematic reversibility: the displacement is undone, seen from the reversed start. The
    # discrete scheme is time-symmetric (antisymmetric stencils, a symmetric Magnus step), so
    # this holds to rounding: per sample interval an exponential and a product (a few eps
    # each) and Omega's solve (~10 eps in the oriented strokes' float32 probe below; this
    # torque-free path has none, its Magnus step promotes float32), 32 eps allowed, over 48
    # intervals: 3.4e-13 (measured 2.4e-15, AVX2 the same; a first-order Magnus step: 8e-3).
    rot_tol = (len(t) - 1) * 32 * EPS
    np.testing.assert_allclose(backward.orientation[-1] @ backward.orientation[0].T,
                               forward.orientation[0] @ forward.orientation[-1].T, rtol=0,
                               atol=rot_tol)
    # The mean velocity: the reversed rates are the negated ones to `rate_rounding`, and the
    # velocities are rotated (rot_tol of the largest, 1.3e-5 m/s): 9.5e-16 m/s (measured
    # 5.6e-19, AVX2 the same).
    np.testing.assert_allclose(
        forward.orientation[-1].T @ forward.mean_velocity,
        -(backward.orientation[0].T @ backward.mean_velocity), rtol=0,
        atol=rate_rounding(t, shapes) + rot_tol * np.max(np.abs(forward.velocity)))


def test_the_speed_is_independent_of_viscosity_and_turns_with_the_lab():
    turn = np.asarray(jax.scipy.linalg.expm(jnp.array([[0, -0.4, 0.2], [0.4, 0, -0.9],
                                                       [-0.2, 0.9, 0]])))

    def defects(dtype):
        """(viscosity, rotation) defects of the mean velocity, of its norm, and the speed's."""
        robot, fluid, thick = (as_dtype(m, dtype)
                               for m in (ROBOT, FLUID, rsj.Fluid(viscosity=7.0)))
        t, shapes, rot = (np.asarray(a, dtype) for a in travelling_wave(roll=0.7))
        ref = rsj.stroke_speed(robot, fluid, t, shapes, rot, gravity=False)
        assert ref.mean_velocity.dtype == dtype
        size = float(np.linalg.norm(ref.mean_velocity))
        v_thick = rsj.stroke_speed(robot, thick, t, shapes, rot, gravity=False).mean_velocity
        turned = rsj.stroke_speed(robot, fluid, t, shapes, np.asarray(turn, dtype) @ rot,
                                  gravity=False)
        return (float(np.max(np.abs(v_thick - ref.mean_velocity))) / size,
                float(np.max(np.abs(turned.mean_velocity - turn @ ref.mean_velocity))) / size,
                abs(float(turned.mean_speed) / float(ref.mean_speed) - 1))

    # Both hold exactly in exact arithmetic (the resistance is linear in the viscosity, and
    # rotates with the lab): rounding through 49 solves of the (3, 3) force block, whose
    # conditioning (mixed units) is measured, not assumed: the same defects in float32
    # (helpers.rounding_tolerance; at least one float32 unit). Measured float64 3.6e-16,
    # 3.4e-15, 3.3e-16 of the velocity; float32 2.5e-7, 1.1e-6, 5.4e-7: tolerances 4.6e-15,
    # 2.1e-14, 1e-14 (AVX2 the same; a head resistance off by 1e-9 log(mu): 7e-10).
    for d64, d32 in zip(defects(jnp.float64), defects(jnp.float32), strict=True):
        assert d64 <= rounding_tolerance(max(d32, np.finfo(np.float32).eps)), (d64, d32)


def test_the_prescribed_rotation_is_recovered_when_it_is_torque_free():
    # Integrate the torque-free motion, then prescribe its rotation: the same velocities.
    t, shapes, _ = travelling_wave(n_samples=97)
    free = rsj.stroke_speed(ROBOT, FLUID, t, shapes)
    prescribed = rsj.stroke_speed(ROBOT, FLUID, t, shapes, free.orientation, gravity=False)
    # Both differentiate or integrate the rotation at sixth / fourth order: 2e-5 of the speed
    # measured at 97 samples.
    np.testing.assert_allclose(prescribed.mean_velocity, free.mean_velocity, rtol=0,
                               atol=1e-4 * float(np.linalg.norm(free.mean_velocity)))


def test_stroke_speed_is_differentiable_and_checks_its_input():
    t, shapes, rot = travelling_wave()
    grad = jax.grad(lambda s: rsj.stroke_speed(ROBOT, FLUID, t, s, rot).mean_speed)(
        jnp.asarray(shapes))
    assert np.all(np.isfinite(np.asarray(grad)))
    with pytest.raises(ValueError, match="tail_shapes"):
        rsj.stroke_speed(ROBOT, FLUID, t, shapes[:, :, :2])
    with pytest.raises(ValueError, match="hydrodynamics"):
        rsj.stroke_speed(ROBOT, FLUID, t, shapes, hydrodynamics="boundary_integral")


def test_a_float32_stroke_is_computed_in_float32():
    """The torque-free stroke (its orientation integrated by the Magnus steps) keeps float32
    inputs' precision in a float64 session, and agrees with float64 to float32's rounding
    amplified by the resistance solve (measured 2e-6; 1e-4 allows 50x)."""
    t, shapes, _ = travelling_wave()
    ref = rsj.stroke_speed(ROBOT, FLUID, t, shapes)
    f32 = rsj.stroke_speed(ROBOT, FLUID, t.astype(np.float32), shapes.astype(np.float32))
    assert f32.mean_speed.dtype == jnp.float32 and f32.orientation.dtype == jnp.float32
    assert float(f32.mean_speed) == pytest.approx(float(ref.mean_speed), rel=1e-4)
