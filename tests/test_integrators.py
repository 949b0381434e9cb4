"""The lax.scan BDF2 integrator against an independent stiff adaptive solver (diffrax Kvaerno5)
of the same semi-discrete equations, and the model options (Timoshenko terms, switching)."""

import diffrax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import speed

import robosperm_jax as rsj
from robosperm_jax import _integrate, _model, _rotation
from robosperm_jax._tails import beam as _beam

FLUID = rsj.Fluid(viscosity=1.0, gravity=0.0)


@pytest.mark.slow
@pytest.mark.parametrize("field", [
    pytest.param(rsj.PlanarField(frequency=1.0), id="planar"),
    pytest.param(rsj.HelicalField(frequency=2.0), id="helical", marks=pytest.mark.nightly)])
def test_scan_agrees_with_diffrax_kvaerno5(field):
    robot, n_nodes, n_tr, n_cyc = rsj.Robot(), 12, 3, 1
    cfg = rsj.SimConfig(n_nodes=n_nodes, steps_per_cycle=1024, shapes_per_cycle=16,
                        n_cycles=n_cyc, n_transient=n_tr, steady_state=rsj.Transient())
    u_scan = speed(robot, FLUID, field, cfg)

    # The same semi-discrete equations, written independently of the scan's local rotation
    # coordinates: y = [X, q (unit quaternion, lab <- body), phi], dq/dt = q (0, Omega) / 2,
    # integrated by an adaptive L-stable ESDIRK of order 5 with its own Newton solver.
    s = _model.scale(robot, FLUID, field)
    grid = _model.Grid.make(n_nodes, jnp.float64)
    elastic = _beam.elastic_operator(s, grid)
    n = n_nodes - 1
    rot0 = _integrate.initial_state(field, n, jnp.float64).rot

    def rhs(t, y, args):
        x, q, phi = y[:3], y[3:7], y[7:].reshape(n, 2)
        q = q / jnp.linalg.norm(q)
        rot = _quat_to_rot(q)
        vel = _beam.solve_velocities(s, field, grid, elastic, phi, rot, x, t)
        om = vel.angular_velocity
        dq = 0.5 * _quat_mul(q, jnp.concatenate([jnp.zeros(1), om]))
        return jnp.concatenate([rot @ vel.velocity, dq, vel.phi_rate.reshape(-1)])

    y0 = jnp.concatenate([jnp.zeros(3), _rot_to_quat(rot0), jnp.zeros(2 * n)])
    ts = jnp.array([n_tr, n_tr + n_cyc], dtype=float)
    sol = diffrax.diffeqsolve(
        diffrax.ODETerm(rhs), diffrax.Kvaerno5(), t0=0.0, t1=float(n_tr + n_cyc), dt0=1e-4, y0=y0,
        saveat=diffrax.SaveAt(ts=ts),
        # rtol 1e-8: the reference's own error (~1e-7 of the speed) stays far below the 5e-4
        # asserted, at two thirds of the steps that 1e-9 takes.
        stepsize_controller=diffrax.PIDController(rtol=1e-8, atol=1e-10), max_steps=200_000)
    c_h = jnp.array([float(s.head_a), 0.0, 0.0])

    def head(y):
        return y[:3] + _quat_to_rot(y[3:7] / jnp.linalg.norm(y[3:7])) @ c_h

    disp = (head(sol.ys[1]) - head(sol.ys[0])) * float(s.length)
    u_ref = float(disp @ field.heading_vector()) / (n_cyc * float(s.period))
    assert abs(u_ref) > 1e-7
    np.testing.assert_allclose(u_scan, u_ref, rtol=5e-4)  # measured 1.8e-4 and 1.3e-4


def _quat_mul(a, b):
    w1, v1, w2, v2 = a[0], a[1:], b[0], b[1:]
    return jnp.concatenate([jnp.array([w1 * w2 - v1 @ v2]),
                            w1 * v2 + w2 * v1 + jnp.cross(v1, v2)])


def _quat_to_rot(q):
    w, x, y, z = q
    return jnp.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def _rot_to_quat(r):
    # Valid away from 180-degree rotations (the initial orientations here are within 90 degrees).
    w = jnp.sqrt(1.0 + r[0, 0] + r[1, 1] + r[2, 2]) / 2
    return jnp.array([w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w),
                      (r[1, 0] - r[0, 1]) / (4 * w)])


def test_timoshenko_terms_change_the_speed_very_little():
    robot = rsj.Robot()
    cfg = rsj.SimConfig(n_nodes=16, steps_per_cycle=128, shapes_per_cycle=16, n_cycles=1,
                        n_transient=3)
    field = rsj.PlanarField()
    u_eb = speed(robot, FLUID, field, cfg)
    u_ti = speed(robot, FLUID, field, rsj.SimConfig(n_nodes=16, steps_per_cycle=128,
                                                    shapes_per_cycle=16, n_cycles=1,
                                                    n_transient=3, timoshenko=True))
    s = _model.scale(robot, FLUID, field, timoshenko=True)
    # The option is live (shear and inertia parameters non-zero) ...
    assert float(s.shear) > 0 and float(s.inertia) > 0 and float(s.rotary) > 0
    # ... and, at Re ~ 1e-5 and L/r = 200, changes the mean speed by ~1e-5: shear
    # k^2 E I / (kappa A G) ~ 2e-4 for the tail wave, inertia ~ 1e-8.
    assert u_eb != u_ti
    assert abs(u_ti - u_eb) / abs(u_eb) < 1e-4


def test_switching_field_reaches_the_second_fields_periodic_state():
    robot = rsj.Robot()
    cfg = rsj.SimConfig(n_nodes=16, steps_per_cycle=128, shapes_per_cycle=16, n_cycles=1,
                        n_transient=9)
    planar, helical = rsj.PlanarField(), rsj.HelicalField()
    switch = rsj.SwitchingField(planar, helical, switch_time=2.0)
    u_switch = speed(robot, FLUID, switch, cfg)
    u_helical = speed(robot, FLUID, helical, cfg)
    u_planar = speed(robot, FLUID, planar, cfg)
    assert abs(u_helical - u_planar) > 0.2 * abs(u_planar)  # the two modes differ ...
    np.testing.assert_allclose(u_switch, u_helical, rtol=2e-3)  # ... and the switch took effect


@pytest.mark.parametrize("theta", [[0.3, -0.2, 0.5], [2e-5, 1e-5, -3e-5]])  # both branches
def test_right_jacobian_linearises_exp_and_inverts_dexp(theta):
    """The magnetic linearisation's J_r: exp([theta + d]) = exp([theta]) exp([J_r d]) to first
    order in d, and J_r is the inverse of the integrator's dexp^-1."""
    theta = jnp.asarray(theta)
    j_r = _rotation.right_jacobian(theta)
    # Two O(1) 3x3 matrices of ~10 operations an entry and their product: ~30 eps (1e-12 is
    # 4500 eps). Measured 0.5 eps (and 2e-21 on the series branch).
    np.testing.assert_allclose(j_r @ _rotation.dexp_inv_matrix(theta), np.eye(3), atol=1e-12)
    d = 1e-6 * jnp.array([0.7, -0.4, 0.2])
    lhs = _rotation.expm_so3(theta + d)
    rhs = _rotation.expm_so3(theta) @ _rotation.expm_so3(j_r @ d)
    # The linearisation's remainder, O(|d|^2), plus rounding of O(1) entries (~10 eps):
    # measured 2e-14 = 0.03 |d|^2 (1e-16 on the series branch), so |d|^2 + 64 eps = 7e-13 (in
    # place of 1e-11: 15 |d|^2). J_r = I misses by ~|theta| |d| / 2, 1.6e-7 here.
    np.testing.assert_allclose(lhs, rhs, rtol=0, atol=float(d @ d) + 64 * np.finfo(float).eps)
    if float(jnp.linalg.norm(theta)) > 0.1:  # there, J_r = I would fail the check above
        wrong = _rotation.expm_so3(theta) @ _rotation.expm_so3(d)
        assert float(jnp.max(jnp.abs(wrong - lhs))) > 1e-8
