"""Invalid inputs raise ValueError naming the field, its unit and the valid range."""

import jax.numpy as jnp
import pytest

import robosperm_jax as rsj


@pytest.mark.parametrize(
    "make, field, unit",
    [
        (lambda: rsj.Robot(tail_length=-1e-6), "tail_length", "m"),
        (lambda: rsj.Robot(youngs_modulus=0.0), "youngs_modulus", "Pa"),
        (lambda: rsj.Robot(poisson_ratio=0.7), "poisson_ratio", "-"),
        (lambda: rsj.Robot(head_length=10e-6, head_width=21e-6), "head_length / head_width", "-"),
        (lambda: rsj.Robot(magnetic_moment=-1e-10), "magnetic_moment", "A m^2"),
        (lambda: rsj.Fluid(viscosity=0.0), "viscosity", "Pa s"),
        (lambda: rsj.Fluid(viscosity=jnp.nan), "viscosity", "Pa s"),
        (lambda: rsj.PlanarField(frequency=-1.0), "frequency", "Hz"),
        (lambda: rsj.PlanarField(sweep=2.0), "sweep", "rad"),
        (lambda: rsj.HelicalField(cone_angle=-0.1), "cone_angle", "rad"),
        (lambda: rsj.HelicalField(strength=-1e-3), "strength", "T"),
    ],
)
def test_invalid_values_raise(make, field, unit):
    with pytest.raises(ValueError) as err:
        make()
    msg = str(err.value)
    assert field in msg and unit in msg and "valid range" in msg


@pytest.mark.parametrize("kwargs", [dict(n_nodes=3), dict(steps_per_cycle=100, shapes_per_cycle=32),
                                    dict(n_cycles=0), dict(n_transient=-1), dict(n_nodes=32.0),
                                    dict(time_order=1), dict(time_order=4),
                                    dict(time_order=True), dict(time_order=3.0)])
def test_invalid_config_raises(kwargs):
    with pytest.raises(ValueError, match="time_order" if "time_order" in kwargs else None):
        rsj.SimConfig(**kwargs)


def test_defaults_are_the_papers():
    r = rsj.Robot()
    assert float(r.tail_length) == 300e-6 and float(r.tail_radius) == 1.5e-6
    assert float(r.head_length) == 56e-6 and float(r.head_width) == 21e-6
    assert float(r.youngs_modulus) == 0.58e9
    cfg = rsj.SimConfig.paper(1.0)
    assert (cfg.n_nodes, cfg.steps_per_cycle, cfg.n_cycles) == (250, 20000, 5)
