"""Physics of the model: balances, the scallop theorem, symmetries, the small-angle limit."""

import dataclasses
import functools
import os
import subprocess
import sys

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import COARSE, Mirrored, TimeShifted, as_dtype, rounding_tolerance, speed

import robosperm_jax as rsj
from robosperm_jax import _integrate, _model
from robosperm_jax._tails import beam as _beam

GRAVITY_OFF = rsj.Fluid(viscosity=1.0, gravity=0.0)
EPS = np.finfo(np.float64).eps


def _float32_speeds(robot, fluid, *fields):
    """`speed` of each field with every input cast to float32 (a run's precision follows its
    inputs'): the rounding probe of helpers.rounding_tolerance."""
    return [speed(*(as_dtype(m, jnp.float32) for m in (robot, fluid, f))) for f in fields]


def test_force_torque_and_lateral_balance_at_every_step():
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=1.0)
    field = rsj.HelicalField(frequency=2.0)
    cfg = rsj.SimConfig(n_nodes=16, steps_per_cycle=64, shapes_per_cycle=64, n_cycles=1,
                        n_transient=1)
    # One transient cycle: the start-up bends the tail past slope 1 (status large_slope);
    # the balance must hold at every state all the same.
    res = rsj.simulate(robot, fluid, field, cfg, throw=False)
    s = _model.scale(robot, fluid, field)
    grid = _model.Grid.make(16, jnp.float64)
    elastic = _beam.elastic_operator(s, grid)
    phi = res.tail_shape[:, 1:, 1:] / s.length
    x = res.junction_position / s.length
    t = res.time / s.period

    def residual(phi_i, rot_i, x_i, t_i):
        vel = _beam.solve_velocities(s, field, grid, elastic, phi_i, rot_i, x_i, t_i)
        return jnp.stack(_beam.balance_residuals(s, field, grid, elastic, phi_i, rot_i, x_i,
                                                  t_i, vel))

    r = jax.jit(jax.vmap(residual))(phi, res.orientation, x, t)
    assert r.shape == (65, 3)
    assert float(jnp.max(jnp.abs(phi))) > 1e-2  # the tail is really bent
    # Each balance sums the n = 16 nodes' terms (a few roundings each), the head's and the
    # field's, and the 6x6 solve is backward stable: the residual is rounding of the terms,
    # ~3 n eps of the largest; 16 n eps = 5.7e-14 allowed. Measured 5 eps (6 with XLA at AVX2);
    # the same residuals in float32, 5 eps32: no conditioning amplifies them.
    assert float(jnp.max(r)) < 16 * 16 * EPS, float(jnp.max(r))


def test_scallop_theorem_stiff_tail_does_not_swim():
    fluid, field = GRAVITY_OFF, rsj.PlanarField()
    soft = speed(rsj.Robot(), fluid, field)
    stiff = speed(rsj.Robot(youngs_modulus=0.58e9 * 1e6), fluid, field)
    assert soft > 1e-7
    assert abs(stiff) * 1000 < abs(soft)


def test_reversing_the_sweep_phase_leaves_the_speed_unchanged():
    robot, fluid = rsj.Robot(), GRAVITY_OFF
    field = rsj.PlanarField(frequency=1.0)
    shifted = TimeShifted(field, 0.5)  # cos(2 pi f t) -> -cos(2 pi f t)
    u0, u1 = speed(robot, fluid, field), speed(robot, fluid, shifted)
    # The reversed run is the mirror image (y -> -y) of the original, initial state included:
    # equal in exact arithmetic, but cos(2 pi f (t + 1/2)) rounds otherwise than -cos(2 pi f t)
    # and the stiff run amplifies that rounding, by a factor the same run in float32 measures
    # (helpers.rounding_tolerance). Measured 1.2e-13 (2.8e-13 with XLA at AVX2), float32 8e-5:
    # a tolerance of 1.5e-12.
    low = _float32_speeds(robot, fluid, field, shifted)
    tol = rounding_tolerance(abs(low[1] / low[0] - 1))
    assert tol < 1e-9  # the float32 runs agree to 5 %: the probe measured rounding
    np.testing.assert_allclose(u1, u0, rtol=tol)


def test_mirroring_the_helical_sense_leaves_the_speed_unchanged():
    robot, fluid = rsj.Robot(), GRAVITY_OFF
    field = rsj.HelicalField(frequency=1.0)
    u0, u1 = speed(robot, fluid, field), speed(robot, fluid, Mirrored(field))
    # Negating z is exact and rounding sign-symmetric: the mirrored run is the original's image
    # bit for bit (measured 0, either XLA ISA). A program fused otherwise rounds otherwise, and
    # the run amplifies any rounding: by the factor the same run in float32 shows for a change
    # of its input that only rounding sees, the field a period later (6.4e-5 measured; helpers.
    # rounding_tolerance), a tolerance of 1.2e-12.
    low = _float32_speeds(robot, fluid, field, TimeShifted(field, 1.0))
    tol = rounding_tolerance(abs(low[1] / low[0] - 1))
    assert tol < 1e-9  # the float32 runs agree to 5 %: the probe measured rounding
    np.testing.assert_allclose(u1, u0, rtol=tol)


def test_helical_is_twice_planar_at_small_angles():
    robot, fluid = rsj.Robot(), GRAVITY_OFF
    angle = 0.1
    up = speed(robot, fluid, rsj.PlanarField(sweep=angle))
    uh = speed(robot, fluid, rsj.HelicalField(cone_angle=angle))
    assert up > 0
    # Linear theory: a helix is two planar waves in quadrature, so the speed doubles; the
    # residue (~0.6 % at 0.1 rad) is second order in the angle.
    np.testing.assert_allclose(uh / up, 2.0, rtol=0.01)


BOX_CONFIG = rsj.SimConfig(n_nodes=16, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1,
                           n_transient=1)


def _box_speeds(mu, f, m, b):
    from robosperm_jax._simulate import plain_run

    def run(mu, f, m, b):
        robot = rsj.Robot(magnetic_moment=m)
        fluid = rsj.Fluid(viscosity=mu)
        planar = plain_run(robot, fluid, rsj.PlanarField(frequency=f, strength=b), BOX_CONFIG, 1,
                      full=False).speed
        hel = plain_run(robot, fluid, rsj.HelicalField(frequency=f, strength=b), BOX_CONFIG, 1,
                   full=False).speed
        return jnp.stack([planar, hel])

    return jax.vmap(run)(*map(jnp.asarray, (mu, f, m, b)))


def test_no_nan_over_the_parameter_box():
    # SPEC 2: mu in [0.05, 20] Pa s, f in [0.1, 100] Hz, m in [1e-13, 1e-9] A m^2, B0 <= 70 mT;
    # the stiffest magnetic alignment (m B0 / (mu N_yz) * dt ~ 1e4) is at mu = 0.05, f = 0.1.
    grid = np.array(np.meshgrid([0.05, 1.0, 20.0], [0.1, 3.0, 100.0], [1e-13, 1e-9],
                                [1e-3, 0.07], indexing="ij")).reshape(4, -1)
    out = _box_speeds(*grid)
    assert out.shape == (36, 2)
    assert bool(jnp.all(jnp.isfinite(out)))
    # No blow-up: no swimmer faster than one tail length per cycle.
    assert float(jnp.max(jnp.abs(out) / (300e-6 * grid[1][:, None]))) < 1.0


@pytest.mark.nightly  # CI's sibling: test_periodic.py::test_float32_orbit_matches_float64
def test_float32_agrees_with_float64():
    f32 = jnp.float32
    robot = jax.tree_util.tree_map(lambda x: jnp.asarray(x, f32), rsj.Robot())
    fluid = jax.tree_util.tree_map(lambda x: jnp.asarray(x, f32), GRAVITY_OFF)
    field = jax.tree_util.tree_map(lambda x: jnp.asarray(x, f32), rsj.PlanarField())
    u32 = speed(robot, fluid, field)
    u64 = speed(rsj.Robot(), GRAVITY_OFF, rsj.PlanarField())
    config = dataclasses.replace(COARSE, n_transient=1, accuracy=None)
    assert rsj.mean_speed(robot, fluid, field, config, throw=False)[0].dtype == f32
    # SPEC 2 asks for 1 %. Float32 rounding, amplified by the stiff step's conditioning, moves
    # the mean speed by ~1e-4 to ~1e-3 (measured -4e-4 to +5e-4 for this 16-node, dense-solve
    # config as the compiled program varies; up to 3e-3 with the block solve at 24 nodes).
    np.testing.assert_allclose(u32, u64, rtol=2e-3)


def test_implicit_step_satisfies_the_balance_at_the_new_state_to_second_order():
    # The step solves the balance on extrapolated geometry; at the new state the exact
    # instantaneous balance (`solve_velocities`) must give the same (V, Omega) up to O(dt^2).
    robot, field = rsj.Robot(), rsj.HelicalField(frequency=1.0)
    s = _model.scale(robot, GRAVITY_OFF, field)
    grid = _model.Grid.make(16, jnp.float64)
    elastic = _beam.elastic_operator(s, grid)

    @functools.partial(jax.jit, static_argnums=0)
    def velocity_error(steps):
        dt = 1.0 / steps
        step = _integrate.make_step(s, field, grid, elastic, dt)
        state = _integrate.initial_state(field, 15, jnp.float64)
        state, _ = _integrate.scan_steps(step, state, 0, 3, steps // 2, save=False)  # 1.5 periods
        exact = _beam.solve_velocities(s, field, grid, elastic, state.phi, state.rot, state.x,
                                        3 * (steps // 2) * dt)
        xi = jnp.concatenate([state.velocity, state.angular_velocity])
        ref = jnp.concatenate([exact.velocity, exact.angular_velocity])
        return jnp.max(jnp.abs(xi - ref)) / jnp.max(jnp.abs(ref))

    errors = np.array([float(velocity_error(steps)) for steps in (128, 256, 512)])
    assert errors[0] < 0.05  # measured 1.7e-2, 3.7e-3, 8.5e-4
    assert np.all(np.log2(errors[:-1] / errors[1:]) > 1.8), errors


@pytest.mark.nightly
def test_float32_session_at_the_default_resolution():
    # A user who never enables x64 gets float32 throughout (SPEC 2: "float32 must also work").
    code = ("import robosperm_jax as rsj\n"
            "r = rsj.simulate(rsj.Robot(), rsj.Fluid(), rsj.PlanarField())\n"
            "print(r.mean_speed.dtype, float(r.mean_speed))\n")
    out = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, check=True,
                         env={**os.environ, "JAX_ENABLE_X64": "0"})
    dtype, u32 = out.stdout.split()
    assert dtype == "float32"
    u64 = float(rsj.simulate(rsj.Robot(), rsj.Fluid(), rsj.PlanarField()).mean_speed)
    np.testing.assert_allclose(float(u32), u64, rtol=1e-2)  # measured 3.6e-3
