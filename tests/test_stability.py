"""The periodic orbit's slowest multiplier (`Result.stats.orbit.multiplier`) and the statuses
it decides: an orbit that does not attract is `unstable`, one that attracts too slowly for an
experiment is `slow_relaxation` (issue: an "ok" orbit the robot never reaches)."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import robosperm_jax as rsj
from robosperm_jax._steady.periodic import anderson

PLAIN = rsj.SimConfig(accuracy=None)


def test_the_probes_find_a_linear_maps_slowest_multiplier_even_where_it_repels():
    """Anderson finds the fixed point of z -> A z + b whatever its stability; the probes after
    convergence estimate A's eigenvalue of largest modulus: 1.5 (repelling), and 0.97 where
    every mode attracts."""
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(12, 12)))
    for slow in (1.5, 0.97):
        eig = np.array([slow] + list(np.linspace(0.05, 0.6, 11)))
        a = jnp.asarray(q @ np.diag(eig) @ q.T)
        b = jnp.asarray(rng.normal(size=12))
        out = anderson(lambda z, a=a, b=b: a @ z + b, jnp.zeros(12), 1e-10, 60, 6, probes=8)
        assert float(out.residual) <= 1e-10
        assert float(out.multiplier) == pytest.approx(slow, rel=1e-6)


def test_the_multiplier_is_the_decay_rate_of_the_transient():
    """At the paper's robot (planar, 1 Pa s, 1 Hz) a transient's per-cycle speeds approach the
    orbit's geometrically: their successive differences shrink by the slowest multiplier per
    period, which the engine's estimate reproduces."""
    robot, fluid, field = rsj.Robot(), rsj.Fluid(viscosity=1.0), rsj.PlanarField(frequency=1.0)
    orbit = rsj.simulate(robot, fluid, field, PLAIN)
    rho = float(orbit.stats.orbit.multiplier)
    transient = rsj.simulate(robot, fluid, field, dataclasses.replace(
        PLAIN, steady_state=rsj.Transient(), n_transient=1, n_cycles=16, periodic_tol=None))
    d = np.abs(np.diff(np.asarray(transient.cycle_speeds)))
    k = np.arange(3, 11)  # past the start-up, above the rounding
    decay = np.exp(np.polyfit(k, np.log(d[k]), 1)[0])
    assert 0.1 < rho < 0.5 and orbit.status_name == "ok"
    assert rho == pytest.approx(decay, rel=1e-3)
    assert float(orbit.stats.orbit.relaxation) == pytest.approx(-1 / np.log(rho))


def test_the_multiplier_is_the_decay_rate_of_a_slower_helical_transient():
    """Helical, 5 Pa s, 4 Hz: the alignment relaxes by about 0.85 per period, and the
    transient's speeds approach the orbit at the engine's multiplier (measured 0.8442 against
    0.8500, `experiments/orbit_stability.py`; the fit spans the cycles between 1e-2 and 1e-9
    of the first difference, where the start-up's nonlinearity still shows, hence 2 %)."""
    robot, fluid, field = rsj.Robot(), rsj.Fluid(viscosity=5.0), rsj.HelicalField(frequency=4.0)
    orbit = rsj.simulate(robot, fluid, field, PLAIN)
    transient = rsj.simulate(robot, fluid, field, dataclasses.replace(
        PLAIN, steady_state=rsj.Transient(), n_transient=1, n_cycles=160, periodic_tol=None))
    d = np.abs(np.diff(np.asarray(transient.cycle_speeds)))
    k = np.flatnonzero((d < 1e-2 * d.max()) & (d > 1e-9 * d.max()))
    decay = np.exp(np.polyfit(k, np.log(d[k]), 1)[0])
    assert len(k) > 20 and orbit.status_name == "ok"
    assert float(orbit.stats.orbit.multiplier) == pytest.approx(decay, rel=2e-2)


@pytest.mark.parametrize("tail, field", [
    ("small_deflection", rsj.PlanarField(frequency=1.0, strength=1e-6)),
    pytest.param("rod", rsj.HelicalField(frequency=1.0, strength=3e-6),
                 marks=pytest.mark.nightly),
])
def test_weak_fields_are_flagged_where_a_transient_has_not_arrived(tail, field):
    """Planar 1 uT (beam) and helical 3 uT (rod) at 1 Pa s, 1 Hz: no longer steered, the
    robot approaches its orbit over hundreds of periods. The status flags it, and a transient
    of 100 periods is indeed not there yet: its speed more than 5 % from the orbit's (measured
    44 % for the rod, 300 % for the beam's planar point, whose transient still swims
    backwards)."""
    cfg = dataclasses.replace(PLAIN, tail_model=tail)
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=1.0)
    r = rsj.simulate(robot, fluid, field, cfg, throw=False)
    assert r.status_name == "slow_relaxation"
    assert float(r.stats.orbit.relaxation) > 100
    tr = rsj.simulate(robot, fluid, field, dataclasses.replace(
        cfg, steady_state=rsj.Transient(), n_transient=100, n_cycles=1), throw=False)
    assert abs(float(tr.mean_speed) - float(r.mean_speed)) > 0.05 * abs(float(r.mean_speed))


def test_a_held_robots_prescribed_orientation_is_no_neutral_mode():
    """A prescribed clamp angle carries the head's orientation over each period whatever it
    is (a multiplier of exactly 1 that no dynamics has): the probes leave it out, and the held
    filament's own relaxation remains (`AbstractField.prescribes_orientation`)."""
    cfg = rsj.SimConfig(n_nodes=16, steps_per_cycle=64, n_cycles=2, accuracy=None)
    res = rsj.tethered(rsj.Robot(), rsj.Fluid(), rsj.PrescribedAngle(amplitude=0.01), cfg)
    assert int(res.status) == rsj.Status.ok
    assert 0.0 < float(res.orbit.multiplier) < 0.5


def test_float32_reports_no_multiplier():
    """float32's rounding in the period map (~1e-4 in the shape) is above what the probes'
    differences resolve: no estimate, and no verdict from it."""
    from helpers import as_dtype

    args = (rsj.Robot(), rsj.Fluid(), rsj.PlanarField())
    r = rsj.simulate(*(as_dtype(m, jnp.float32) for m in args),
                     rsj.SimConfig(n_nodes=12, steps_per_cycle=64, accuracy=None),
                     throw=False)
    assert r.mean_speed.dtype == jnp.float32 and r.status_name == "ok"
    assert np.isnan(float(r.stats.orbit.multiplier))


def test_an_orbit_the_robot_approaches_too_slowly_is_flagged():
    """A 1 uT helical field at 1 Pa s, 1 Hz no longer steers the robot (its head hangs):
    the orbit's slowest multiplier is within about 1e-3 of 1, a relaxation time of hundreds
    of seconds, beyond `PeriodicOrbit.max_relaxation` (60 s): not ok but `slow_relaxation`,
    whose number is the eventual state. Without the flag's threshold, or the estimate, it
    would be ok."""
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=1.0)
    field = rsj.HelicalField(frequency=1.0, strength=1e-6)
    r = rsj.simulate(robot, fluid, field, PLAIN, throw=False)
    assert r.status_name == "slow_relaxation" and rsj.Status.slow_relaxation.usable
    assert 0.99 < float(r.stats.orbit.multiplier) < 1.0
    assert float(r.stats.orbit.relaxation) / field.frequency > 60.0
    lax = dataclasses.replace(PLAIN, steady_state=rsj.PeriodicOrbit(max_relaxation=np.inf))
    r_lax = rsj.simulate(robot, fluid, field, lax, throw=False)
    assert r_lax.status_name == "ok"
    assert float(r_lax.mean_speed) == float(r.mean_speed)
    off = dataclasses.replace(PLAIN, steady_state=rsj.PeriodicOrbit(multiplier_steps=0))
    r_off = rsj.simulate(robot, fluid, field, off, throw=False)
    assert r_off.status_name == "ok" and np.isnan(float(r_off.stats.orbit.multiplier))
