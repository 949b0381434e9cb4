"""The library's extension points used from outside the package, as a user would: a tail
model, a field and a hydrodynamics of one's own, run through `simulate`, `sweep` and
`jax.grad` without touching the package."""

from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robosperm_jax as rsj


# --8<-- [start:tail]
class DoubledBeam(rsj.Beam):
    """The paper's beam with its bending operator doubled: the beam of a tail twice as stiff."""

    name: ClassVar[str] = "doubled_beam"

    def operator(self, s, grid, timoshenko):
        return 2.0 * super().operator(s, grid, timoshenko)
# --8<-- [end:tail]


# --8<-- [start:field]
class TriangleSweep(rsj.AbstractField):
    """B0 [cos a(t), sin a(t), 0], a(t) a triangle wave of amplitude `sweep` (rad)."""

    frequency: jax.Array = eqx.field(default=1.0, converter=jnp.asarray)
    strength: jax.Array = eqx.field(default=rsj.DEFAULT_FIELD_STRENGTH, converter=jnp.asarray)
    sweep: jax.Array = eqx.field(default=jnp.pi / 4, converter=jnp.asarray)
    gradient: jax.Array = eqx.field(default_factory=lambda: jnp.zeros((3, 3)))

    def __call__(self, t):
        phase = jnp.mod(self.frequency * t, 1.0)
        angle = self.sweep * (4.0 * jnp.abs(phase - 0.5) - 1.0)
        return self.strength * jnp.stack([jnp.cos(angle), jnp.sin(angle), jnp.zeros_like(angle)])

    def heading_vector(self):
        return jnp.array([1.0, 0.0, 0.0])
# --8<-- [end:field]


# Small and fixed: the orbit solved tight, so that what is compared is the model.
CFG = dict(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1, n_transient=4,
           steady_state=rsj.PeriodicOrbit(tol=1e-11, max_iterations=120))
# The two runs differ by a power-of-two scaling (exact) and by how XLA fuses the extra
# product, so each orbit solve may stop at another iterate under its residual 1e-11: the
# speeds then differ by up to 2 tol x the orbit's amplification (<= 36) x the speed's
# sensitivity to it (~6), 4.3e-9 (tests/test_periodic.py's vmap test). Measured 9e-11; a
# modulus 1e-6 off moves the speed by 3e-7.
SOLVES = 5e-9


def test_a_users_tail_model_runs_through_simulate_and_sweep():
    """Twice the beam's operator is the beam of twice the Young's modulus (E enters the beam
    only through E I; the warm-up is fixed): the user's model gives the built-in model's
    numbers, in `simulate` and in a `sweep` over frequency."""
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=2.0)
    stiff = rsj.Robot(youngs_modulus=2 * robot.youngs_modulus)
    field = TriangleSweep(frequency=2.0)
    mine = rsj.simulate(robot, fluid, field, rsj.SimConfig(**CFG, tail_model=DoubledBeam()))
    ref = rsj.simulate(stiff, fluid, field, rsj.SimConfig(**CFG))
    assert mine.status_name == ref.status_name == "ok"
    assert float(mine.mean_speed) == pytest.approx(float(ref.mean_speed), rel=SOLVES)
    scale = float(jnp.max(jnp.abs(ref.tail_shape)))
    np.testing.assert_allclose(mine.tail_shape, ref.tail_shape, rtol=0, atol=SOLVES * scale)
    grid = {"frequency": [1.0, 2.0]}
    ds = rsj.sweep(robot, fluid, field, rsj.SimConfig(**CFG, tail_model=DoubledBeam()),
                   grid=grid)
    ds_ref = rsj.sweep(stiff, fluid, field, rsj.SimConfig(**CFG), grid=grid)
    assert np.all(np.asarray(ds["status"]) == 0)
    np.testing.assert_allclose(ds["mean_speed"].values, ds_ref["mean_speed"].values,
                               rtol=SOLVES)
    np.testing.assert_allclose(ds["mean_speed"].values[1], float(ref.mean_speed), rtol=SOLVES)


def test_a_users_tail_and_field_differentiate():
    """jax.grad of the mean speed with respect to the user field's sweep amplitude, with the
    user's tail model, against central differences (truncation (h/a)^2 = 1e-6, noise: the
    orbit's residual 1e-11 over h/a = 1e-3)."""
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=2.0)
    cfg = rsj.SimConfig(**CFG, tail_model=DoubledBeam())

    def speed(a):
        return rsj.mean_speed(robot, fluid, TriangleSweep(frequency=2.0, sweep=a), cfg)

    a0 = 0.6
    grad = float(jax.grad(speed)(a0))
    h = 1e-3 * a0
    fd = (float(speed(a0 + h)) - float(speed(a0 - h))) / (2 * h)
    assert grad == pytest.approx(fd, rel=1e-5)


# --8<-- [start:hydrodynamics]
class ConstantDrag(rsj.RFT):
    """Resistive-force theory with drag coefficients of one's own, Pa s."""

    c_t: float = eqx.field(static=True)
    c_n: float = eqx.field(static=True)

    def tail_coefficients(self, robot, fluid):
        return jnp.asarray(self.c_t), jnp.asarray(self.c_n)
# --8<-- [end:hydrodynamics]


def test_a_users_hydrodynamics_runs_through_simulate_sweep_and_grad():
    """RFT with constant coefficients: at the paper's values for this robot and fluid it is
    the built-in RFT (to the two solves' tolerance, as above); with a larger normal drag the
    speed changes; `sweep` over frequency returns `simulate`'s numbers; and jax.grad with
    respect to the frequency matches central differences."""
    robot, fluid, field = rsj.Robot(), rsj.Fluid(viscosity=2.0), rsj.PlanarField(frequency=2.0)
    c_t, c_n = (float(c) for c in rsj.rft_coefficients(robot, fluid))
    paper = rsj.SimConfig(**CFG, hydrodynamics=ConstantDrag(c_t=c_t, c_n=c_n))
    ref = rsj.simulate(robot, fluid, field, rsj.SimConfig(**CFG))
    mine = rsj.simulate(robot, fluid, field, paper)
    assert mine.status_name == "ok"
    assert float(mine.mean_speed) == pytest.approx(float(ref.mean_speed), rel=SOLVES)
    draggy = rsj.SimConfig(**CFG, hydrodynamics=ConstantDrag(c_t=c_t, c_n=1.5 * c_n))
    other = rsj.simulate(robot, fluid, field, draggy)
    assert abs(float(other.mean_speed) / float(ref.mean_speed) - 1) > 1e-3
    ds = rsj.sweep(robot, fluid, field, draggy, grid={"frequency": [1.0, 2.0]})
    np.testing.assert_allclose(ds["mean_speed"].values[1], float(other.mean_speed), rtol=SOLVES)

    def speed(f):
        return rsj.mean_speed(robot, fluid, rsj.PlanarField(frequency=f), draggy)

    grad = float(jax.grad(speed)(2.0))
    h = 2e-3
    fd = (float(speed(2.0 + h)) - float(speed(2.0 - h))) / (2 * h)
    assert grad == pytest.approx(fd, rel=1e-5)


# --8<-- [start:nonlocal]
class DoubledNonlocal(rsj.Nonlocal):
    """The nonlocal model with its whole dissipation doubled: a fluid twice as viscous."""

    def resistance(self, prepared, nodes, link_map):
        full, on_tail = super().resistance(prepared, nodes, link_map)
        return 2.0 * full, 2.0 * on_tail
# --8<-- [end:nonlocal]


def test_a_users_nonlocal_hydrodynamics_supplies_the_steps_dissipation():
    # The beam's step takes a nonlocal model's whole dissipation from `resistance`: doubling
    # it must be doubling the viscosity (the elastic, magnetic and gravitational loads are
    # then half as large against the same drag). The two runs compute that one dynamics in
    # two scalings, their orbits each solved to 1e-11 (scaled units): measured 3.3e-13 apart;
    # 1e-9 allows the orbits' tolerance times an amplification up to 100.
    tight = rsj.PeriodicOrbit(tol=1e-11, max_iterations=120)
    base = dict(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1,
                n_transient=8, steady_state=tight, accuracy=None)
    field = rsj.PlanarField(frequency=1.0)
    doubled = rsj.simulate(rsj.Robot(), rsj.Fluid(viscosity=1.0), field, rsj.SimConfig(
        **base, hydrodynamics=DoubledNonlocal(head_points=100)))
    thicker = rsj.simulate(rsj.Robot(), rsj.Fluid(viscosity=2.0), field, rsj.SimConfig(
        **base, hydrodynamics=rsj.Nonlocal(head_points=100)))
    assert float(doubled.mean_speed) == pytest.approx(float(thicker.mean_speed), rel=1e-9)
    # Not a vacuous equality: the same model at the lower viscosity swims differently.
    plain = rsj.simulate(rsj.Robot(), rsj.Fluid(viscosity=1.0), field, rsj.SimConfig(
        **base, hydrodynamics=rsj.Nonlocal(head_points=100)))
    assert abs(float(plain.mean_speed) / float(thicker.mean_speed) - 1) > 1e-3
