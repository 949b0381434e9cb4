"""Speeds from a prescribed stroke: a simulated period reproduces its own speed, and the
prescribed-stroke problem keeps the Stokes invariances."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robosperm_jax as rsj
from robosperm_jax._stroke import time_derivative_matrix

ROBOT = rsj.Robot()
FLUID = rsj.Fluid(viscosity=1.0)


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


def test_the_difference_stencils_are_sixth_order():
    t = np.linspace(0, 1, 33)
    d = time_derivative_matrix(33) / (t[1] - t[0])
    for k in range(7):  # exact on polynomials of degree 6
        np.testing.assert_allclose(d @ t**k, k * t ** max(k - 1, 0) * (k > 0), atol=1e-9)


def test_no_stroke_no_motion_and_reversed_stroke_reversed_motion():
    t, shapes, rot = travelling_wave()
    still = rsj.stroke_speed(ROBOT, FLUID, t, np.broadcast_to(shapes[:1], shapes.shape),
                             gravity=False)
    np.testing.assert_allclose(still.mean_velocity, 0.0, atol=1e-16)  # rounding; speeds ~1e-6
    forward = rsj.stroke_speed(ROBOT, FLUID, t, shapes)
    backward = rsj.stroke_speed(ROBOT, FLUID, t, shapes[::-1])
    assert abs(float(forward.mean_speed)) > 1e-8
    # Kinematic reversibility: the displacement is undone, seen from the reversed start.
    np.testing.assert_allclose(backward.orientation[-1] @ backward.orientation[0].T,
                               forward.orientation[0] @ forward.orientation[-1].T, atol=1e-10)
    np.testing.assert_allclose(
        forward.orientation[-1].T @ forward.mean_velocity,
        -(backward.orientation[0].T @ backward.mean_velocity), rtol=1e-6, atol=1e-15)


def test_the_speed_is_independent_of_viscosity_and_turns_with_the_lab():
    t, shapes, rot = travelling_wave(roll=0.7)
    ref = rsj.stroke_speed(ROBOT, FLUID, t, shapes, rot, gravity=False)
    thick = rsj.stroke_speed(ROBOT, rsj.Fluid(viscosity=7.0), t, shapes, rot, gravity=False)
    np.testing.assert_allclose(thick.mean_velocity, ref.mean_velocity, rtol=1e-10)
    turn = np.asarray(jax.scipy.linalg.expm(jnp.array([[0, -0.4, 0.2], [0.4, 0, -0.9],
                                                       [-0.2, 0.9, 0]])))
    turned = rsj.stroke_speed(ROBOT, FLUID, t, shapes, turn @ rot, gravity=False)
    np.testing.assert_allclose(turned.mean_velocity, turn @ ref.mean_velocity, rtol=1e-9,
                               atol=1e-18)
    assert float(turned.mean_speed) == pytest.approx(float(ref.mean_speed), rel=1e-9)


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
