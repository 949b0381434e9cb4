"""Property tests over the SPEC parameter box, with hypothesis.

Every drawn robot / fluid / field is simulated at a coarse, fixed resolution; the properties:
- a run whose status is ok has only finite outputs and swims slower than one tail length per
  cycle;
- the status agrees with the diagnostics it was decided from (slope, head-field angle, the
  periodic orbit's residual), check by check in their order of precedence, and an ok orbit's
  two averaged cycles agree;
- the instantaneous force / torque / lateral balance (Eq 7) solved at the final state of any
  run that did not diverge has residuals below 1e-8 of its largest term.

The default profile `ci` draws 200 examples (derandomised: the same ones every run); run
`pytest tests/test_properties.py --hypothesis-profile=nightly` for 5000 random ones.
"""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

import robosperm_jax as rsj  # noqa: E402
from robosperm_jax import _model  # noqa: E402
from robosperm_jax._status import RUNAWAY_DEFLECTION, SLOPE_LIMIT  # noqa: E402
from robosperm_jax._tails import beam as _beam  # noqa: E402

# The periodic-orbit engine (default) with a short budget: the properties are about the status
# logic, which must hold whether or not a draw's orbit converges. Without the long-transient
# fallback (tested in test_status.py), which would turn the unconverged draws into long runs.
ORBIT = rsj.PeriodicOrbit(max_iterations=30, fallback=False)
CFG = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=2,
                    n_transient=4, steady_state=ORBIT)
BALANCE_BOUND = 1e-8


def log_uniform(lo, hi):
    return st.floats(np.log(lo), np.log(hi)).map(lambda v: float(np.exp(v)))


# SPEC 2's box (viscosity, frequency, moment, B0) plus the design box's tail and modulus.
POINTS = st.fixed_dictionaries({
    "viscosity": log_uniform(0.05, 20.0),
    "frequency": log_uniform(0.1, 100.0),
    "magnetic_moment": log_uniform(1e-13, 1e-9),
    "strength": st.floats(1e-3, 70e-3),
    "youngs_modulus": log_uniform(1e7, 1e10),
    "tail_length": log_uniform(100e-6, 1000e-6),
    "angle": st.floats(0.1, 1.4),
    "mode": st.sampled_from(["planar", "helical"]),
})


def build(p):
    robot = rsj.Robot(tail_length=p["tail_length"], youngs_modulus=p["youngs_modulus"],
                      magnetic_moment=p["magnetic_moment"])
    fluid = rsj.Fluid(viscosity=p["viscosity"])
    if p["mode"] == "planar":
        field = rsj.PlanarField(frequency=p["frequency"], strength=p["strength"],
                                sweep=p["angle"])
    else:
        field = rsj.HelicalField(frequency=p["frequency"], strength=p["strength"],
                                 cone_angle=p["angle"])
    return robot, fluid, field


@jax.jit
def final_balance(robot, fluid, field, result):
    """Eq 7 residuals of the exact instantaneous balance at the run's last saved state."""
    s = _model.scale(robot, fluid, field)
    grid = _model.Grid.make(CFG.n_nodes, jnp.float64)
    elastic = _beam.elastic_operator(s, grid)
    length = robot.tail_length
    phi = result.tail_shape[-1, 1:, 1:] / length
    rot = result.orientation[-1]
    x = result.junction_position[-1] / length
    t = result.time[-1] * field.frequency
    vel = _beam.solve_velocities(s, field, grid, elastic, phi, rot, x, t)
    return jnp.stack(_beam.balance_residuals(s, field, grid, elastic, phi, rot, x, t, vel))


@given(POINTS)
def test_status_finiteness_and_balance_over_the_parameter_box(p):
    robot, fluid, field = build(p)
    r = rsj.simulate(robot, fluid, field, CFG, throw=False)
    status = rsj.Status(int(r.status))
    hypothesis.event(f"status {status.name}")  # counts: pytest --hypothesis-show-statistics
    outputs = [r.mean_speed, r.cycle_speeds, r.head_position, r.orientation, r.tail_shape,
               r.wave_amplitude, r.wavelength, r.head_wobble, r.max_slope, r.max_field_angle,
               r.cycle_spread]
    finite = all(bool(jnp.all(jnp.isfinite(o))) for o in outputs)
    deflection = float(jnp.max(jnp.abs(r.tail_shape[..., 1:]))) / p["tail_length"]
    if status is rsj.Status.ok:
        assert finite, p
        assert np.isnan(float(r.failure_time))
        assert abs(float(r.mean_speed)) < p["tail_length"] * p["frequency"], p
    else:
        assert np.isfinite(float(r.failure_time)), p
    # The status is the first failing check, in order: runaway, slope, convergence. (A head
    # that loses the field is physics: no check, `max_field_angle` reports it.)
    if not finite or deflection > RUNAWAY_DEFLECTION:
        assert status is rsj.Status.diverged, p
        return
    if status is rsj.Status.diverged:  # the runaway was in the (unsaved) transient
        return
    assert (float(r.max_slope) > SLOPE_LIMIT) == (status is rsj.Status.large_slope), p
    assert status is not rsj.Status.step_out, p  # retired
    if status is not rsj.Status.large_slope:
        unconverged = not float(r.orbit_residual) <= ORBIT.tolerance(jnp.float64)
        assert unconverged == (status is rsj.Status.not_converged), p
        if status is rsj.Status.ok:  # a converged orbit repeats: its cycles agree
            assert float(r.cycle_spread) < 1e-5, p
    residuals = np.asarray(final_balance(robot, fluid, field, r))
    assert np.all(residuals < BALANCE_BOUND), (p, residuals)
