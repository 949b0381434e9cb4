"""Failure status: every run reports ok / diverged / outside the model, and a
failure never passes as a number unless asked."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from jaxtyping import Array

import robosperm_jax as rsj
from robosperm_jax._simulate import classify_cycles
from robosperm_jax._status import ASYNC_CYCLES

COARSE = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=2)


class FailingField(rsj.AbstractField):
    """The default planar field, turned NaN from `t_fail` (s) on: a stand-in for any blow-up."""

    frequency: Array = eqx.field(default=1.0, converter=jnp.asarray)
    t_fail: Array = eqx.field(default=1e9, converter=jnp.asarray)
    gradient: Array = eqx.field(default_factory=lambda: jnp.zeros((3, 3)))

    def __call__(self, t):
        angle = jnp.pi / 4 * jnp.cos(2 * jnp.pi * self.frequency * t)
        b = rsj.DEFAULT_FIELD_STRENGTH * jnp.stack(
            [jnp.cos(angle), jnp.sin(angle), jnp.zeros_like(angle)])
        return jnp.where(t < self.t_fail, b, jnp.nan)

    def heading_vector(self):
        return jnp.array([1.0, 0.0, 0.0])

    def reference_strength(self):
        return jnp.asarray(rsj.DEFAULT_FIELD_STRENGTH)


def test_the_default_robot_is_ok_with_margins_it_reports():
    r = rsj.simulate(rsj.Robot(), rsj.Fluid(), rsj.PlanarField(), COARSE)
    assert r.status_name == "ok" and np.isnan(float(r.failure_time))
    assert 0.5 < float(r.max_slope) < 1.0  # the paper's robot is near the model's edge
    assert float(r.max_field_angle) < np.pi / 2 and float(r.cycle_spread) < 1e-2
    speed, status = rsj.mean_speed(rsj.Robot(), rsj.Fluid(), rsj.PlanarField(), COARSE,
                                   throw=False)
    assert int(status) == rsj.Status.ok
    # Exactly: `throw` only changes what is done with the one compiled run's outcome.
    assert float(speed) == float(rsj.mean_speed(rsj.Robot(), rsj.Fluid(), rsj.PlanarField(),
                                                COARSE))


def test_a_soft_tail_is_outside_the_small_deflection_model():
    soft = rsj.Robot(youngs_modulus=2e7)
    r = rsj.simulate(soft, rsj.Fluid(), rsj.PlanarField(), COARSE, throw=False)
    assert r.status_name == "large_slope" and rsj.Status.large_slope.category == "outside_model"
    assert float(r.max_slope) > 1.0
    with pytest.raises(rsj.SimulationError, match="slope") as err:
        rsj.mean_speed(soft, rsj.Fluid(), rsj.PlanarField(), COARSE)
    assert err.value.status is rsj.Status.large_slope
    with pytest.raises(rsj.SimulationError, match="slope"):
        rsj.simulate(soft, rsj.Fluid(), rsj.PlanarField(), COARSE)
    speed, status = rsj.mean_speed(soft, rsj.Fluid(), rsj.PlanarField(), COARSE, throw=False)
    assert np.isnan(float(speed)) and int(status) == rsj.Status.large_slope


def test_traced_failures_raise_inside_jit_and_vmap_naming_the_status():
    # How a status travels through jit, vmap and grad does not depend on how the periodic
    # state was reached: the transient reference compiles the four programs fastest (the
    # engine's own status under vmap: test_periodic.py).
    cfg = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=2,
                        n_transient=8, steady_state=rsj.Transient())
    speed = jax.jit(lambda e: rsj.mean_speed(rsj.Robot(youngs_modulus=e), rsj.Fluid(),
                                             rsj.PlanarField(), cfg))
    assert np.isfinite(float(speed(0.58e9)))
    with pytest.raises(Exception, match="tail slope"):
        jax.block_until_ready(speed(2e7))
    # simulate under jit: the check travels with the result.
    result = jax.jit(lambda e: rsj.simulate(rsj.Robot(youngs_modulus=e), rsj.Fluid(),
                                            rsj.PlanarField(), cfg).mean_speed)
    with pytest.raises(Exception, match="tail slope"):
        jax.block_until_ready(result(2e7))
    # throw=False under vmap: one bad point is NaN, the others are computed.
    batched = jax.jit(jax.vmap(lambda e: rsj.mean_speed(
        rsj.Robot(youngs_modulus=e), rsj.Fluid(), rsj.PlanarField(), cfg, throw=False)))
    values, status = map(np.asarray, batched(jnp.array([0.58e9, 2e7, 2e9])))
    assert status.tolist() == [0, int(rsj.Status.large_slope), 0]
    assert np.isfinite(values[[0, 2]]).all() and np.isnan(values[1])
    # ... and its gradient stays finite at the good points.
    grad = jax.vmap(jax.grad(lambda e: rsj.mean_speed(
        rsj.Robot(youngs_modulus=e), rsj.Fluid(), rsj.PlanarField(), cfg, throw=False)[0]))
    g = grad(jnp.array([0.58e9, 2e7]))
    assert np.isfinite(g[0]) and g[0] != 0


def test_a_head_that_loses_the_field_is_physics_not_a_failure():
    # A 3 uT cone at 1 Hz barely turns the heavy head, which hangs below the field: a
    # periodic, well-defined state (the robot sinks), reported with the lag in
    # max_field_angle. Its numbers are usable; the field no longer steers the robot, so the
    # state is approached over minutes (`slow_relaxation`, test_stability.py).
    field = rsj.HelicalField(frequency=1.0, strength=3e-6)
    r = rsj.simulate(rsj.Robot(), rsj.Fluid(), field, COARSE, throw=False)
    assert r.status_name == "slow_relaxation" and float(r.max_field_angle) > np.pi / 2
    assert float(r.stats.orbit.relaxation) / float(field.frequency) > 60.0
    assert float(r.sinking_velocity) > 10 * abs(float(r.mean_speed)) > 0
    assert np.isfinite(float(r.lateral_drift))
    # A strong field is followed.
    strong = rsj.HelicalField(frequency=8.0, cone_angle=0.6)
    r = rsj.simulate(rsj.Robot(), rsj.Fluid(), strong, COARSE, throw=False)
    assert float(r.max_field_angle) < np.pi / 2 and r.status_name == "ok"


@pytest.mark.nightly
def test_an_unconverged_orbit_is_settled_by_the_long_transient():
    # Two engine periods cannot converge; the fallback's long transient and second solve
    # find the orbit that the full engine finds.
    short = dataclasses.replace(COARSE, steady_state=rsj.PeriodicOrbit(max_iterations=2))
    field = rsj.PlanarField(frequency=2.0)
    ref = rsj.simulate(rsj.Robot(), rsj.Fluid(), field, COARSE)
    r = rsj.simulate(rsj.Robot(), rsj.Fluid(), field, short, throw=False)
    assert r.status_name == "ok" and float(r.transient_time) > 64 / 2.0
    assert float(r.mean_speed) == pytest.approx(float(ref.mean_speed), rel=1e-3)
    # Traced, there is no fallback: the status says so.
    traced = dataclasses.replace(short, n_transient=4)
    speed, status = jax.jit(lambda f: rsj.mean_speed(
        rsj.Robot(), rsj.Fluid(), rsj.PlanarField(frequency=f), traced, throw=False))(2.0)
    assert int(status) == rsj.Status.not_converged and np.isnan(float(speed))


def test_cycles_that_differ_but_average_out_are_asynchronous():
    k = np.arange(ASYNC_CYCLES)
    floor = 1e-9
    steady = 5e-6 * (1 + 1e-4 * np.sin(k))
    # A 5 % quasi-periodic beat: the cycles differ by 5 %, the 12-cycle block means by 0.4 %.
    beating = 5e-6 * (1 + 0.05 * np.sin(2 * np.pi * k * (np.sqrt(5) - 1) / 2))
    drifting = 5e-6 * (1 + 0.01 * k)
    # A slow transient whose blocks agree within 1 % but drift (a soft, long tail in the
    # SPEC box did this after 448 periods, and was periodic after 1536): not settled.
    creeping = 5e-6 * (1 + 3e-4 * k) + 5e-8 * np.sin(3 * k)
    assert classify_cycles(steady, floor, 0.01) is rsj.Status.ok
    assert classify_cycles(beating, floor, 0.01) is rsj.Status.asynchronous
    assert classify_cycles(drifting, floor, 0.01) is None
    assert classify_cycles(creeping, floor, 0.01) is None
    assert rsj.Status.asynchronous.usable and not rsj.Status.not_converged.usable


def test_no_transient_is_not_a_periodic_state_unless_the_check_is_off():
    cfg = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=3,
                        n_transient=0, steady_state=rsj.Transient())
    fluid, field = rsj.Fluid(viscosity=5.0), rsj.PlanarField(sweep=0.1)
    r = rsj.simulate(rsj.Robot(), fluid, field, cfg, throw=False)
    assert r.status_name == "not_periodic" and float(r.cycle_spread) > cfg.periodic_tol
    off = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=3,
                        n_transient=0, periodic_tol=None, steady_state=rsj.Transient())
    assert rsj.simulate(rsj.Robot(), fluid, field, off).status_name == "ok"


@pytest.mark.parametrize("t_fail", [0.4, 3.3])  # inside the transient, inside the averaging
def test_divergence_is_reported_with_its_time(t_fail):
    # A field that fails at a time is not periodic: the transient integration (Transient()).
    cfg = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=2,
                        n_transient=2, steady_state=rsj.Transient())
    r = rsj.simulate(rsj.Robot(), rsj.Fluid(), FailingField(t_fail=t_fail), cfg, throw=False)
    assert r.status_name == "diverged"
    # To within one saved interval (1/16 period) after the field's first NaN; the saved times
    # are k T / 16 to a few eps of 4 s (1e-15): 1e-12 is for that rounding alone.
    assert t_fail <= float(r.failure_time) <= t_fail + 1.0 / 16 + 1e-12
    with pytest.raises(rsj.SimulationError, match="diverged"):
        rsj.mean_speed(rsj.Robot(), rsj.Fluid(), FailingField(t_fail=t_fail), cfg)


def test_a_sweep_records_failures_and_finishes_the_grid(tmp_path):
    cfg = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=2,
                        n_transient=8, steady_state=rsj.Transient())
    ds = rsj.sweep(rsj.Robot(), rsj.Fluid(), FailingField(), cfg,
                   grid={"t_fail": [1e9, 3.3, 1e9], "tail_length": [300e-6]},
                   diagnostics=("mean_speed", "wave_amplitude"), path=tmp_path / "s.nc")
    assert ds.status.values[:, 0].tolist() == [0, int(rsj.Status.diverged), 0]
    assert np.isfinite(ds.mean_speed.values[[0, 2], 0]).all()
    assert np.isnan(ds.mean_speed.values[1, 0]) and np.isnan(ds.wave_amplitude.values[1, 0])
    assert 3.3 <= float(ds.failure_time.values[1, 0]) < 3.4


def test_status_codes_have_names_and_categories():
    assert [s.name for s in rsj.Status] == ["ok", "diverged", "large_slope", "step_out",
                                            "not_periodic", "not_converged", "asynchronous",
                                            "inaccurate", "unstable", "slow_relaxation"]
    assert [s.category for s in rsj.Status] == (["ok", "diverged"] + ["outside_model"] * 4
                                                + ["asynchronous", "inaccurate", "unstable",
                                                   "slow_relaxation"])
    assert [s.usable for s in rsj.Status] == [True] + [False] * 5 + [True, False, False, True]
    assert [s.found for s in rsj.Status] == [True] + [False] * 8 + [True]
    with pytest.raises(ValueError, match="periodic_tol"):
        rsj.SimConfig(periodic_tol=-1.0)


def test_the_fallback_judges_a_transient_only_after_one_relaxation_time(monkeypatch):
    """The fallback's guard on its own, on a stand-in for the runs: a long transient whose
    cycles repeat exactly, after which the engine still does not converge. It is taken as
    periodic only where the transient is longer than one relaxation time (`transient_cycles`
    at decay 1); before that both transients are run and no verdict is given. The nightly
    test below is the physical case."""
    from types import SimpleNamespace

    from robosperm_jax import _simulate

    long = SimpleNamespace(status=jnp.asarray(rsj.Status.ok, jnp.int32),
                           cycle_speeds=jnp.full(ASYNC_CYCLES, 2e-6), orbit_state="its end")
    lengths = []

    def run(robot, fluid, field, config, n_transient, full=True, start=None):
        if start is None:  # the long transient
            lengths.append(n_transient)
            return long
        return SimpleNamespace(status=jnp.asarray(rsj.Status.not_converged, jnp.int32))

    monkeypatch.setattr(_simulate, "plain_run", run)
    config = rsj.SimConfig(accuracy=None)
    args = (rsj.Robot(), rsj.Fluid(), rsj.PlanarField())
    for relaxation, expected in ((10**6, None), (100, long)):
        def cycles(*a, decay=10.0, max_cycles=400, relaxation=relaxation):
            return relaxation if decay == 1.0 else 100

        monkeypatch.setattr(_simulate, "transient_cycles", cycles)
        lengths.clear()
        out = _simulate.asynchronous_fallback(*args, config, 400)
        assert out is expected, relaxation
        assert len(lengths) == (2 if expected is None else 1) and min(lengths) >= 400


@pytest.mark.nightly
def test_a_transient_shorter_than_its_relaxation_settles_nothing():
    """The SPEC box's stiff, long tail in 20 Pa s at 100 Hz relaxes over ~1e4 periods
    (`transient_cycles`): the engine does not converge from its warm-up, and the fallback's
    long transients (512 and 2048 periods) still drift although their cycles agree within
    0.1 % of the speed floor. They give no verdict: the point is not_converged, not an ok
    3.0 um/s (the transient is at 0.13 um/s after 24 000 periods, and still falling)."""
    robot = rsj.Robot(youngs_modulus=1e10, tail_length=1000e-6)
    field = rsj.HelicalField(frequency=100.0)
    fluid = rsj.Fluid(viscosity=20.0)
    assert rsj.transient_cycles(robot, fluid, field, decay=1.0, max_cycles=10**9) > 2048
    res = rsj.simulate(robot, fluid, field, rsj.SimConfig(accuracy=None), throw=False)
    assert res.status_name == "not_converged"
