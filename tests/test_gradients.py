"""Reverse-mode gradients through the scan agree with central finite differences."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robosperm_jax as rsj

CFG = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1,
                    n_transient=2)


def test_grad_of_mean_speed_matches_finite_differences():
    fluid = rsj.Fluid(viscosity=1.0)

    def speed_um(log_e, freq):
        robot = rsj.Robot(youngs_modulus=jnp.exp(log_e))
        return rsj.mean_speed(robot, fluid, rsj.PlanarField(frequency=freq), CFG) * 1e6

    x, f = jnp.log(0.58e9), jnp.asarray(1.0)
    g_e, g_f = jax.grad(speed_um, argnums=(0, 1))(x, f)
    h = 1e-5
    fd_e = (speed_um(x + h, f) - speed_um(x - h, f)) / (2 * h)
    fd_f = (speed_um(x, f + h) - speed_um(x, f - h)) / (2 * h)
    assert abs(float(fd_e)) > 1e-3 and abs(float(fd_f)) > 1e-3
    np.testing.assert_allclose(float(g_e), float(fd_e), rtol=1e-5)
    np.testing.assert_allclose(float(g_f), float(fd_f), rtol=1e-5)


def test_n_transient_none_under_tracing_raises_a_clear_error():
    def f(e):
        return rsj.mean_speed(rsj.Robot(youngs_modulus=e), rsj.Fluid(), rsj.PlanarField(),
                              rsj.SimConfig(n_nodes=12, steps_per_cycle=64))

    with pytest.raises(ValueError, match="n_transient"):
        jax.grad(f)(0.58e9)
