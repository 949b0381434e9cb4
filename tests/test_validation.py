"""Bad input is rejected before compiling, with a ValueError naming the field, its unit and the
valid range; traced bad values (under jit, vmap) stop with an error naming the field."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robosperm_jax as rsj

CFG = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1,
                    n_transient=2)
NAN, INF = float("nan"), float("inf")

# (what, constructor, keyword arguments, text the message must contain)
BAD = [
    ("Robot", rsj.Robot, dict(tail_length=0.0), "tail_length"),
    ("Robot", rsj.Robot, dict(tail_length=-1e-6), "tail_length"),
    ("Robot", rsj.Robot, dict(tail_length=NAN), "tail_length"),
    ("Robot", rsj.Robot, dict(tail_length=INF), "tail_length"),
    ("Robot", rsj.Robot, dict(tail_radius=0.0), "tail_radius"),
    ("Robot", rsj.Robot, dict(tail_radius=20e-6), "tail_length / tail_radius"),
    ("Robot", rsj.Robot, dict(youngs_modulus=0.0), "youngs_modulus"),
    ("Robot", rsj.Robot, dict(youngs_modulus=-1e9), "youngs_modulus"),
    ("Robot", rsj.Robot, dict(youngs_modulus=NAN), "youngs_modulus"),
    ("Robot", rsj.Robot, dict(poisson_ratio=-1.0), "poisson_ratio"),
    ("Robot", rsj.Robot, dict(poisson_ratio=0.5), "poisson_ratio"),
    ("Robot", rsj.Robot, dict(poisson_ratio=0.7), "poisson_ratio"),
    ("Robot", rsj.Robot, dict(head_length=0.0), "head_length"),
    ("Robot", rsj.Robot, dict(head_width=0.0), "head_width"),
    ("Robot", rsj.Robot, dict(head_width=2e-6, head_length=5e-6), "head_width / (2 tail_radius)"),
    ("Robot", rsj.Robot, dict(head_length=10e-6), "head_length / head_width"),
    ("Robot", rsj.Robot, dict(magnetic_moment=-1e-9), "magnetic_moment"),
    ("Robot", rsj.Robot, dict(magnetic_moment=NAN), "magnetic_moment"),
    ("Robot", rsj.Robot, dict(head_density=0.0), "head_density"),
    ("Robot", rsj.Robot, dict(tail_density=-5.0), "tail_density"),
    ("Robot", rsj.Robot, dict(stiffness_profile=np.zeros((2, 2))), "stiffness_profile"),
    ("Fluid", rsj.Fluid, dict(viscosity=0.0), "viscosity"),
    ("Fluid", rsj.Fluid, dict(viscosity=-1.0), "viscosity"),
    ("Fluid", rsj.Fluid, dict(viscosity=NAN), "viscosity"),
    ("Fluid", rsj.Fluid, dict(viscosity=INF), "viscosity"),
    ("Fluid", rsj.Fluid, dict(density=-1.0), "density"),
    ("Fluid", rsj.Fluid, dict(gravity=-9.81), "gravity"),
    ("PlanarField", rsj.PlanarField, dict(frequency=0.0), "frequency"),
    ("PlanarField", rsj.PlanarField, dict(frequency=-1.0), "frequency"),
    ("PlanarField", rsj.PlanarField, dict(frequency=NAN), "frequency"),
    ("PlanarField", rsj.PlanarField, dict(strength=-0.01), "strength"),
    ("PlanarField", rsj.PlanarField, dict(sweep=0.0), "sweep"),
    ("PlanarField", rsj.PlanarField, dict(sweep=np.pi / 2), "sweep"),
    ("PlanarField", rsj.PlanarField, dict(sweep=2.0), "sweep"),
    ("PlanarField", rsj.PlanarField, dict(sweep=-0.1), "sweep"),
    ("PlanarField", rsj.PlanarField, dict(heading=INF), "heading"),
    ("HelicalField", rsj.HelicalField, dict(cone_angle=0.0), "cone_angle"),
    ("HelicalField", rsj.HelicalField, dict(cone_angle=np.pi / 2), "cone_angle"),
    ("HelicalField", rsj.HelicalField, dict(frequency=INF), "frequency"),
    ("FourierPlanarField", rsj.FourierPlanarField, dict(cosine=np.zeros((2, 2))), "cosine"),
    ("SwitchingField", lambda **k: rsj.SwitchingField(rsj.PlanarField(), rsj.HelicalField(), **k),
     dict(switch_time=-1.0), "switch_time"),
    ("SimConfig", rsj.SimConfig, dict(n_nodes=4), "n_nodes"),
    ("SimConfig", rsj.SimConfig, dict(n_nodes=24.5), "n_nodes"),
    ("SimConfig", rsj.SimConfig, dict(steps_per_cycle=0), "steps_per_cycle"),
    ("SimConfig", rsj.SimConfig, dict(n_cycles=0), "n_cycles"),
    ("SimConfig", rsj.SimConfig, dict(n_transient=-1), "n_transient"),
    ("SimConfig", rsj.SimConfig, dict(shapes_per_cycle=0), "shapes_per_cycle"),
]


@pytest.mark.parametrize("what, make, kwargs, text", BAD,
                         ids=[f"{w}-{next(iter(k))}={next(iter(k.values()))!r}"
                              for w, _, k, _ in BAD])
def test_bad_input_raises_a_value_error_naming_the_field(what, make, kwargs, text):
    with pytest.raises(ValueError) as err:
        make(**kwargs)
    msg = str(err.value)
    assert text in msg, msg
    assert what in msg or "must" in msg, msg


def test_there_are_at_least_thirty_bad_inputs_and_range_messages_carry_units():
    assert len(BAD) >= 30
    with pytest.raises(ValueError, match=r"Fluid\.viscosity = .* Pa s is invalid: valid range "
                                         r"is \(0, inf\) Pa s"):
        rsj.Fluid(viscosity=-2.0)


def test_switch_outside_the_run_is_rejected_before_compiling():
    field = rsj.SwitchingField(rsj.PlanarField(), rsj.HelicalField(), switch_time=100.0)
    with pytest.raises(ValueError, match="SwitchingField.switch_time"):
        rsj.mean_speed(rsj.Robot(), rsj.Fluid(), field, CFG)


def test_traced_bad_values_stop_with_an_error_naming_the_field():
    speed = jax.jit(lambda mu: rsj.mean_speed(rsj.Robot(), rsj.Fluid(viscosity=mu),
                                              rsj.PlanarField(), CFG))
    assert np.isfinite(float(speed(1.0)))
    with pytest.raises(Exception, match="Fluid.viscosity is invalid"):
        jax.block_until_ready(speed(-1.0))
    batched = jax.jit(jax.vmap(lambda f: rsj.mean_speed(rsj.Robot(), rsj.Fluid(),
                                                        rsj.PlanarField(frequency=f), CFG)))
    with pytest.raises(Exception, match="PlanarField.frequency is invalid"):
        jax.block_until_ready(batched(jnp.array([1.0, jnp.nan])))
