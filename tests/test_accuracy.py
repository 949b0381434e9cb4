"""Error control (`_accuracy`, SimConfig.accuracy): the estimate of a run's discretisation
error, the per-point refinement, the `inaccurate` status, and the batched sweep's agreement
with single runs.

- The companions' start (`regrid`) is exact on what it should carry: a linear shape, rates per
  period, the identity at equal resolution.
- The estimate's two parts match the true time and space errors, measured independently: the
  time part (estimated at second order, conservative) against a run at 8x the steps, the
  space part against the Richardson limit of 2x and 4x the nodes (the truths are cheap at the
  coarse resolution this test starts from).
- A controlled run's speed lies within its target of a run refined twice over in both
  directions, at random points of the SPEC box (hypothesis; `--hypothesis-profile=nightly`
  for many more and the default resolution), and so does a nonlocal one. No run is judged
  below `MIN_STEPS` steps per cycle.
"""

import dataclasses
import functools
import os

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robosperm_jax as rsj
from robosperm_jax import _accuracy
from robosperm_jax._integrate import initial_state

hypothesis = pytest.importorskip("hypothesis")
from hypothesis import given, settings  # noqa: E402
from hypothesis import strategies as st  # noqa: E402

EPS = np.finfo(np.float64).eps

@pytest.mark.parametrize("rod", [False, True])
def test_the_start_carries_a_linear_shape_and_rates_per_period(rod):
    tail = "rod" if rod else "small_deflection"
    a = rsj.SimConfig(n_nodes=13, steps_per_cycle=64, tail_model=tail, accuracy=None)
    b = _accuracy.at_resolution(a, 31, 256)
    q = a.tail.unknown_positions(13)
    qb = a.tail.unknown_positions(31)
    state = initial_state(rsj.PlanarField(), 12, jnp.float64)
    slope = np.array([0.3, -0.1])
    rate = np.array([0.05, 0.02])  # per period
    shape = q[:, None] * slope  # a linear shape, zero at the clamp
    state = dataclasses.replace(
        state, phi=jnp.asarray(shape), phi_prev=jnp.asarray(shape - q[:, None] * rate / 64),
        phi_prev2=jnp.asarray(shape - 2 * q[:, None] * rate / 64),
        dx_prev=jnp.array([1e-3, 0, 0]), theta_prev=jnp.array([0, 2e-3, 0]))
    out = _accuracy.regrid(state, a, b)
    inside = (qb >= q[0]) & (qb <= q[-1]) if rod else np.ones(len(qb), bool)
    # Interpolation is exact on a linear shape but for rounding: two-term sums of entries
    # <= 0.3 and their weights', a few eps x 0.3 (1e-15 is 15 eps x 0.3). Measured 0.25 eps.
    np.testing.assert_allclose(np.asarray(out.phi)[inside], (qb[:, None] * slope)[inside],
                               atol=1e-15)
    step = np.asarray(out.phi - out.phi_prev)[inside] * 256  # per period at the new step
    # A rate per period is a difference of two shapes (entries <= 0.3) over the step 1/256:
    # their ~4 roundings (interpolation, the increment, phi - increment, this difference)
    # times 256, 4 x 256 eps x 0.3 = 7e-14 (1e-14 was below that). Measured 5.7e-15.
    np.testing.assert_allclose(step, (qb[:, None] * rate)[inside], rtol=0,
                               atol=4 * 256 * EPS * np.max(np.abs(shape)))
    # Increments rescaled by 64 / 256 and back by 256, powers of two: exact but for the
    # literals' rounding, 1 ulp of 0.128 = 3e-17. Measured 0.
    np.testing.assert_allclose(np.asarray(out.dx_prev) * 256, [0.064, 0, 0], atol=1e-15)
    np.testing.assert_allclose(np.asarray(out.theta_prev) * 256, [0, 0.128, 0], atol=1e-15)
    same = _accuracy.regrid(state, a, a)
    # At equal resolution the interpolation is the identity and the step ratio 1: only the
    # increments' round trip phi - (phi - phi_prev), 1 ulp of entries <= 1. Measured 0.
    for x, y in zip(jax.tree_util.tree_leaves(same), jax.tree_util.tree_leaves(state),
                    strict=True):
        np.testing.assert_allclose(np.asarray(x), np.asarray(y), atol=1e-15)


# CI's siblings: the property test below (every ok speed against a refined run) and the
# synthetic solver's exact estimate (test_the_control_logic_on_a_solver_with_exactly_...).
@pytest.mark.nightly
def test_the_estimate_equals_the_true_time_and_space_errors():
    """At planar 5 Pa s, 4 Hz from 16 nodes and 64 steps per cycle, where both parts are
    large. The truths: time, U(16, 64) - U(16, 512) (whose own time error is 1/512 of it at
    third order); space, U(16, 64) - the Richardson limit of U(32, 64) and U(64, 64)."""
    robot, fluid, field = rsj.Robot(), rsj.Fluid(viscosity=5.0), rsj.PlanarField(frequency=4.0)
    base = dataclasses.replace(ENTRY, accuracy=1e-3)  # ENTRY's programs (below)

    def speed(n, s):
        cfg = _accuracy.at_resolution(base, n, s)
        return float(rsj.mean_speed(robot, fluid, field, cfg))

    res = rsj.simulate(robot, fluid, field, dataclasses.replace(
        base, accuracy=0.5), throw=False)  # a target it meets at once: only the estimate
    assert (res.n_nodes, res.steps_per_cycle) == (16, 64) and res.status_name == "ok"
    u = float(res.mean_speed)
    true_time = u - speed(16, 512)
    true_space = u - (4 * speed(64, 64) - speed(32, 64)) / 3
    print(f"time {float(res.speed_error_time) / u:+.4%} (true {true_time / u:+.4%}), "
          f"space {float(res.speed_error_space) / u:+.4%} (true {true_space / u:+.4%})")
    assert abs(true_time) > 2e-3 * abs(u) and abs(true_space) > 2e-3 * abs(u)  # not trivial
    # Time: estimated at second order, which the observed order (~2 at these coarse steps,
    # 3 asymptotically) never falls below: at least the truth, at most 7/3 of it.
    e_t = float(res.speed_error_time)
    assert 0.9 <= e_t / true_time <= 7 / 3
    # Space: second order holds to ~10 % of the part at 16 nodes.
    assert float(res.speed_error_space) == pytest.approx(true_space, rel=0.2)
    # The bound is that sum in float64: one addition's rounding, eps / 2 (1e-12 leaves 4500x).
    assert float(res.speed_error) == pytest.approx(
        abs(float(res.speed_error_time)) + abs(float(res.speed_error_space)), rel=1e-12)


def test_a_target_out_of_reach_is_inaccurate_and_the_api_says_so(monkeypatch):
    robot, fluid, field = rsj.Robot(), rsj.Fluid(viscosity=5.0), rsj.PlanarField(frequency=4.0)
    cfg = dataclasses.replace(ENTRY, accuracy=1e-3)
    monkeypatch.setattr(_accuracy, "MAX_LEVELS", 0)  # no refinement allowed
    res = rsj.simulate(robot, fluid, field, cfg, throw=False)
    assert res.status_name == "inaccurate"
    assert float(res.speed_error) > 1e-3 * abs(float(res.mean_speed))
    assert np.isfinite(float(res.mean_speed))  # simulate keeps the numbers, the status warns
    speed, status = rsj.mean_speed(robot, fluid, field, cfg, throw=False)
    assert rsj.Status(int(status)) is rsj.Status.inaccurate and np.isnan(float(speed))
    assert not rsj.Status.inaccurate.usable
    with pytest.raises(rsj.SimulationError, match="inaccurate"):
        rsj.mean_speed(robot, fluid, field, cfg)


def test_auto_accuracy_applies_at_the_default_resolution_only():
    assert rsj.SimConfig().accuracy_target == 0.005
    assert rsj.SimConfig(n_nodes=48).accuracy_target is None
    assert rsj.SimConfig(steps_per_cycle=256, accuracy=0.01).accuracy_target == 0.01
    assert rsj.SimConfig(steady_state=rsj.Transient()).accuracy_target is None
    for bad in (0.0, 1.0, -0.1, "high", True):
        with pytest.raises(ValueError, match="accuracy"):
            rsj.SimConfig(accuracy=bad)


# The entry points' tests (below) start here: at planar 5 Pa s, 4 Hz the bound is 6 % at
# 16 x 64 and 3.3 % at 16 x 128, so the control refines once, in time.
ENTRY = rsj.SimConfig(n_nodes=16, steps_per_cycle=64, shapes_per_cycle=16, accuracy=0.05)

# CI: a coarse start and a 2 % target, so that the refinement ladder is exercised at most
# points (2 draws: each new resolution compiles its programs, the suite's largest single
# cost; the box's larger study: docs/generate.py --only accuracy_box); nightly
# (`--hypothesis-profile=nightly`): the default config, 100 draws (ACCURACY_DRAWS=K for K).
NIGHTLY = settings.default.max_examples > 1000
DRAWS = int(os.environ.get("ACCURACY_DRAWS", 100)) if NIGHTLY else 2
COARSE = rsj.SimConfig(n_nodes=12, steps_per_cycle=32, shapes_per_cycle=16, accuracy=0.02)
PROPERTY_CFG = rsj.SimConfig(accuracy=0.005) if NIGHTLY else COARSE
POINTS = st.fixed_dictionaries({
    "viscosity": st.floats(np.log(0.05), np.log(20.0)).map(np.exp),
    "frequency": st.floats(np.log(0.1), np.log(100.0)).map(np.exp),
    "youngs_modulus": st.floats(np.log(1e7), np.log(1e10)).map(np.exp),
    "tail_length": st.floats(np.log(100e-6), np.log(1000e-6)).map(np.exp),
    "mode": st.sampled_from(["planar", "helical"]),
    # The rod first: valid at any slope, so that a soft draw is judged, not `large_slope`.
    "tail_model": st.sampled_from(["rod", "small_deflection"]),
})


# Draws that end ok are the ones tested (a failure status has no error bound to check): at
# least one in CI, half of them nightly, or the test has not tested enough to mean anything.
MIN_OK = max(1, DRAWS // 2) if NIGHTLY else 1


def test_a_controlled_speed_is_within_its_target_of_a_refined_run():
    tested, statuses = [], []

    @settings(max_examples=DRAWS, deadline=None, derandomize=not NIGHTLY)
    @given(POINTS)
    def draw(p):
        robot = rsj.Robot(tail_length=float(p["tail_length"]),
                          youngs_modulus=float(p["youngs_modulus"]))
        fluid = rsj.Fluid(viscosity=float(p["viscosity"]))
        kind = rsj.PlanarField if p["mode"] == "planar" else rsj.HelicalField
        field = kind(frequency=float(p["frequency"]))
        cfg = dataclasses.replace(PROPERTY_CFG, tail_model=p["tail_model"])
        res = rsj.simulate(robot, fluid, field, cfg, throw=False)
        statuses.append(res.status_name)
        if res.status_name != "ok":
            print(f"draw {p}: {res.status_name}")
            return
        _assert_within_target_of_a_refined_run(res, robot, fluid, field, cfg, p)
        tested.append(p)

    draw()
    print(f"{len(tested)} of {len(statuses)} draws ok and within their target: {statuses}")
    assert len(tested) >= MIN_OK, statuses


def _assert_within_target_of_a_refined_run(res, robot, fluid, field, config, label):
    """The accepted run `res` against one at twice its links and steps, started from its
    orbit."""
    links = 2 * (res.n_nodes - 1)
    ref_cfg = _accuracy.at_resolution(config, links + 1, 2 * res.steps_per_cycle)
    ref = rsj.simulate(robot, fluid, field, ref_cfg, throw=False, start=_accuracy.regrid(
        res.orbit_state, _accuracy.at_resolution(config, res.n_nodes, res.steps_per_cycle),
        ref_cfg))
    assert ref.status_name == "ok"
    u, u_ref = float(res.mean_speed), float(ref.mean_speed)
    scale = float(_accuracy.speed_scale(robot, field, u))
    print(f"{label}: {res.status_name} at {res.n_nodes} x {res.steps_per_cycle}, "
          f"|U - U_ref| / scale {abs(u - u_ref) / scale:.3%}, bound "
          f"{float(res.speed_error) / scale:.3%}")
    # The refined run's own error is ~1/4 of the accepted one's: their difference is within
    # the target when the accepted error is within ~1.15 x it.
    assert abs(u - u_ref) <= config.accuracy * scale, (label, res.n_nodes,
                                                        res.steps_per_cycle)
    assert float(res.speed_error) <= config.accuracy * scale
    assert res.steps_per_cycle >= _accuracy.MIN_STEPS  # judged only where the estimate is


def test_a_controlled_nonlocal_speed_is_within_its_target_of_a_refined_run():
    # Nonlocal hydrodynamics, its error control asked for (`_accuracy`: the space part at
    # first order). From 12 nodes the paper's robot is refined once, to 24: measured bound
    # 0.40 %, 0.15 % from the run at 47 x 128 (and from 12 x 64 at 0.5 %, planar 5 Pa s
    # 4 Hz: 64 x 128, bound 0.20 %, 0.09 % from 127 x 256; helical 1 Pa s 1 Hz: 32 x 128,
    # 0.13 %, 0.05 %).
    config = rsj.SimConfig(tail_model="rod", hydrodynamics="nonlocal", n_nodes=12,
                           steps_per_cycle=64, accuracy=0.02)
    robot, fluid, field = rsj.Robot(), rsj.Fluid(), rsj.PlanarField()
    res = rsj.simulate(robot, fluid, field, config)
    assert res.n_nodes > 12  # the control refined it
    _assert_within_target_of_a_refined_run(res, robot, fluid, field, config, "nonlocal")


# The batched entry points against `simulate` at one point, from ENTRY (each resolution the
# control visits compiles a batched program and a single one: the compiles are these tests'
# cost). The single run is shared by the tests of this process.
POINT = (rsj.Robot(), rsj.Fluid(viscosity=5.0), 4.0)


@functools.cache
def _single(frequency):
    robot, fluid, _ = POINT
    return rsj.simulate(robot, fluid, rsj.PlanarField(frequency=frequency), ENTRY)


def _agrees(speed, error, n_nodes, steps, res):
    """Batched and single orbit solves each stop at their own residual below 1e-8 (scaled
    units): their speeds agree to ~1e-8 (2e-9 measured), the error estimates, differences of
    such speeds ~1e-3 of U, to ~1e-5."""
    assert (int(n_nodes), int(steps)) == (res.n_nodes, res.steps_per_cycle)
    np.testing.assert_allclose(float(speed), float(res.mean_speed), rtol=5e-8)
    np.testing.assert_allclose(float(error), float(res.speed_error), rtol=1e-4)
    assert (res.n_nodes, res.steps_per_cycle) != (16, 64)  # the control refined it


@pytest.mark.nightly
def test_a_sweep_controls_each_point_as_simulate_does():
    robot, fluid, f = POINT
    ds = rsj.sweep(robot, fluid, rsj.PlanarField(), ENTRY, grid={"frequency": [f]},
                   diagnostics=("mean_speed", "wave_amplitude"))
    res = _single(f)
    _agrees(ds["mean_speed"][0], ds["speed_error"][0], ds["n_nodes"][0],
            ds["steps_per_cycle"][0], res)
    np.testing.assert_allclose(float(ds["wave_amplitude"][0]), float(res.wave_amplitude),
                               rtol=5e-8)


# A synthetic solver whose speed has exactly the asymptotic error model the control assumes,
# U(n, s) = U* + a / (n - 1)^2 + b / s^2 (second order in the links and in the steps): the
# estimate must equal the true error, and the single and the batched control must take the
# same decisions. No simulation runs: CI's check of the control's logic, the nightly tests'
# sibling (their real runs check its wiring into each entry point).
U_STAR = 10e-6  # m/s
SYNTHETIC = {  # point -> (a, b): an error in space, in time, in both, none, and one too large
    "space": (4.5e-5, 0.0), "time": (0.0, 4.1e-4), "both": (-3e-5, 2e-4),
    "within": (2e-6, 1e-5), "hopeless": (3.0, 0.0)}
CONTROL_CFG = rsj.SimConfig(n_nodes=16, steps_per_cycle=64, shapes_per_cycle=16,
                            accuracy=0.005)


def _synthetic_speed(p, cfg):
    a, b = SYNTHETIC[p]
    return U_STAR + a / (cfg.n_nodes - 1) ** 2 + b / cfg.steps_per_cycle**2


def _synthetic_state(cfg):
    return initial_state(rsj.PlanarField(), cfg.n_nodes - 1, jnp.float64)


def test_the_control_logic_on_a_solver_with_exactly_the_assumed_errors():
    def batch(cfg, group, starts, full):
        assert starts.phi.shape[0] == len(group)
        n = len(group)
        return {"mean_speed": np.array([_synthetic_speed(p, cfg) for p in group]),
                "status": np.zeros(n, np.int32),
                "orbit_state": jax.tree_util.tree_map(
                    lambda a: np.repeat(np.asarray(a)[None], n, 0), _synthetic_state(cfg))}

    points = list(SYNTHETIC)
    first = _accuracy.at_resolution(CONTROL_CFG, 16, 64)
    batched = _accuracy.control_batch(
        points, CONTROL_CFG, {p: _synthetic_speed(p, first) for p in points},
        {p: _synthetic_state(first) for p in points}, batch, lambda p, u: abs(u))
    for p in points:
        def run(cfg, start, full, p=p):
            return _synthetic_speed(p, cfg), jnp.asarray(0), _synthetic_state(cfg), None

        out, level, est, code = _accuracy.control(
            run, rsj.Robot(), rsj.Fluid(), rsj.PlanarField(), CONTROL_CFG,
            run(first, None, True), level=first, scale=abs)
        rec = batched[p]
        assert (rec.level.n_nodes, rec.level.steps_per_cycle) == (level.n_nodes,
                                                                  level.steps_per_cycle), p
        # The same float64 formulas on the same speeds: equal but for a differently ordered
        # sum, a few eps (1e-12 leaves 1000x). Measured: equal to the bit.
        assert rec.status is code and rec.bound == pytest.approx(est.bound, rel=1e-12), p
        # The companions' Richardson estimate is exact for this model, up to rounding: the
        # speeds (size u) each round at ~1.5 eps u, their difference over r^2 - 1 >= 1.25
        # (space) or 3 (time): <= 4 eps u; 16 eps u (in place of 1e-6 relative, 1e7 times
        # that). Measured <= 0.35 eps u.
        a, b = SYNTHETIC[p]
        u_tol = 16 * EPS * _synthetic_speed(p, level)
        assert est.space == pytest.approx(a / (level.n_nodes - 1) ** 2, rel=0, abs=u_tol)
        assert est.time == pytest.approx(b / level.steps_per_cycle**2, rel=0, abs=u_tol)
        tol = 0.005 * abs(float(out[0]))
        if p == "hopeless":  # beyond the ladder's reach: said so, not passed off as ok
            assert code is rsj.Status.inaccurate
            continue
        assert code is rsj.Status.ok, p
        assert abs(float(out[0]) - U_STAR) <= tol, p
        if p == "within":
            assert (level.n_nodes, level.steps_per_cycle) == (16, 64)  # not refined
        else:
            assert (level.n_nodes, level.steps_per_cycle) != (16, 64), p
    # Each part refined only in its own direction.
    assert batched["space"].level.steps_per_cycle == 64
    assert batched["time"].level.n_nodes == 16


def test_a_run_below_min_steps_is_refined_before_it_is_judged():
    # Its time companion is not asymptotic (`_accuracy`): a zero estimate does not pass it.
    coarse = _accuracy.at_resolution(CONTROL_CFG, 16, _accuracy.MIN_STEPS // 2)
    assert not _accuracy.Estimate(0.0, 0.0, 1.0, coarse.steps_per_cycle).ok
    assert _accuracy.Estimate(0.0, 0.0, 1.0, _accuracy.MIN_STEPS).ok
    assert _accuracy.next_resolution(coarse, 0.0, 0.0, 1.0) == (16, _accuracy.MIN_STEPS)


def test_companions_are_not_error_checked_and_refined_runs_are():
    # A checked orbit whose slow mode puts every checked run above `max_error`: the run that
    # passed its check is estimated by its companions, not sent up the resolution ladder by
    # their flags (the grid cannot lower a bound the alignment sets).
    checked = dataclasses.replace(CONTROL_CFG,
                                  steady_state=rsj.PeriodicOrbit(error_check=True))
    seen = []

    def run(cfg, start, full, p):
        seen.append((cfg.steady_state.error_check, full))
        code = rsj.Status.inaccurate if cfg.steady_state.error_check else rsj.Status.ok
        return _synthetic_speed(p, cfg), jnp.asarray(int(code)), _synthetic_state(cfg), None

    first = _accuracy.at_resolution(checked, 16, 64)
    for p, expected in (("within", rsj.Status.ok), ("space", rsj.Status.inaccurate)):
        seen.clear()
        start = (_synthetic_speed(p, first), jnp.asarray(0), _synthetic_state(first), None)
        _, level, _, code = _accuracy.control(
            functools.partial(run, p=p), rsj.Robot(), rsj.Fluid(),
            rsj.PlanarField(), checked, start, level=first, scale=abs)
        assert code is expected, p
        assert all(check == full for check, full in seen), (p, seen)
        # "space" is refined (a checked run, flagged here), "within" is not
        assert len(seen) == (2 if p == "within" else 3), (p, seen)
        assert level.steady_state.error_check


@pytest.mark.nightly  # CI's sibling: the synthetic solver above
def test_designs_are_controlled_as_simulate_does():
    robot, fluid, f = POINT
    out = rsj.evaluate_designs(robot, fluid, rsj.PlanarField(), ENTRY, {"frequency": [f]},
                               details=True)
    assert out["status"][0] == rsj.Status.ok
    _agrees(out["values"][0], out["speed_error"][0], out["n_nodes"][0],
            out["steps_per_cycle"][0], _single(f))
    plain, _, _ = rsj.evaluate_designs(robot, fluid, rsj.PlanarField(), ENTRY,
                                       {"frequency": [f]})
    assert plain[0] == out["values"][0]


@pytest.mark.nightly
def test_an_optimiser_iterate_is_controlled_as_simulate_does():
    """The first iterate is the point itself; the next starts at the resolution the first
    reached and is controlled in turn."""
    robot, fluid, f = POINT
    res = rsj.optimize_design(robot, fluid, rsj.PlanarField(frequency=f), ENTRY,
                              free=("frequency",), bounds={"frequency": (1.0, 10.0)}, steps=1,
                              learning_rate=0.05)
    first, second = res.history
    assert first.status == second.status == "ok"
    _agrees(first.objective, first.speed_error, first.n_nodes, first.steps_per_cycle,
            _single(f))
    assert (second.n_nodes, second.steps_per_cycle) >= (first.n_nodes, first.steps_per_cycle)
    scale = float(_accuracy.speed_scale(robot, rsj.PlanarField(frequency=second.values[
        "frequency"]), second.objective))
    assert second.speed_error <= ENTRY.accuracy * scale


@pytest.mark.nightly
def test_a_tethered_thrust_is_within_its_target_of_a_refined_run():
    robot, fluid, field = rsj.Robot(), rsj.Fluid(viscosity=5.0, gravity=0.0), rsj.PlanarField(
        frequency=4.0)
    res = rsj.tethered(robot, fluid, field, ENTRY)
    # The reference continues from the run's orbit carried to the refined resolution (as the
    # free swimmer's property test does): from rest at 95 x 1024 its solve needed more than
    # its default 60 periods.
    ref_cfg = _accuracy.at_resolution(ENTRY, 2 * (res.n_nodes - 1) + 1, 2 * res.steps_per_cycle)
    ref = rsj.tethered(robot, fluid, field, ref_cfg, start=_accuracy.regrid(
        res.orbit_state, _accuracy.at_resolution(ENTRY, res.n_nodes, res.steps_per_cycle),
        ref_cfg))
    assert int(ref.orbit_iterations) > 0  # an orbit solve, not the fallback's long transient
    f, f_ref = float(res.mean_thrust), float(ref.mean_thrust)
    print(f"thrust {f:.6e} N at {res.n_nodes} x {res.steps_per_cycle}, refined {f_ref:.6e} N, "
          f"bound {float(res.thrust_error) / abs(f):.3%}")
    assert float(res.thrust_error) <= ENTRY.accuracy * abs(f)
    assert abs(f - f_ref) <= ENTRY.accuracy * abs(f)


@pytest.mark.nightly
def test_a_calibration_fits_at_the_resolution_its_predictions_need():
    robot, fluid, f = POINT
    truth = 0.6e-9
    speed = float(rsj.mean_speed(dataclasses.replace(robot, magnetic_moment=truth), fluid,
                                 rsj.PlanarField(frequency=f), _accuracy.at_resolution(
                                     ENTRY, 33, 256)))
    meas = [rsj.SpeedMeasurement("planar", 5.0, f, speed, 0.01 * abs(speed))]
    fit = rsj.calibrate(meas, robot, config=ENTRY, free=("magnetic_moment",))
    assert fit.status == ("ok",) and fit.resolution != (16, 64)
    assert fit.speed_error[0] <= ENTRY.accuracy * abs(fit.predictions[0])
    # The fit at its resolution recovers the moment behind a finer run's speed to about the
    # resolution's error (within 5 %) over the speed's sensitivity to the moment.
    assert fit.values["magnetic_moment"] == pytest.approx(truth, rel=0.05)


def test_float32_control_stops_at_its_rounding_floor_with_a_finite_honest_answer():
    # Helical 5 Pa s, 4 Hz, the default SimConfig() in float32: from 24 x 128 the estimate
    # grew with refinement (48 x 256: 3.7e-7 m/s against 1.5e-7), rounding that grows with the
    # node count, and the control went on to 192 x 256, where the step diverged (a NaN speed,
    # `diverged`). It stops at that floor now (`_accuracy.at_rounding_floor`): a finite speed,
    # ok or inaccurate, whose bound covers its distance from the float64 controlled speed up
    # to float32's own rounding (1e-3 of the speed, `_steady.periodic.FLOAT32_FLOOR`'s
    # measurement). Measured: inaccurate at 24 x 128, 3.9e-8 m/s from float64's 11.893 um/s,
    # bound 1.5e-7.
    from helpers import as_dtype

    args = (rsj.Robot(), rsj.Fluid(viscosity=5.0), rsj.HelicalField(frequency=4.0))
    low = rsj.simulate(*(as_dtype(m, jnp.float32) for m in args), throw=False)
    assert low.status_name in ("ok", "inaccurate")
    assert np.isfinite(float(low.mean_speed)) and np.isfinite(float(low.speed_error))
    ref = rsj.simulate(*args)
    allowed = float(low.speed_error) + 1e-3 * abs(float(ref.mean_speed))
    assert abs(float(low.mean_speed) - float(ref.mean_speed)) <= allowed


def test_float32_batched_control_stops_at_its_rounding_floor(tmp_path):
    # The same point through a sweep's batched control (`control_batch`), in a process
    # running JAX's default float32 (this suite runs float64): it too climbed to 192 x 256 and
    # diverged; it stops at the floor now. Measured: inaccurate at 24 x 128, bound 1.5e-7.
    import json
    import subprocess
    import sys

    script = tmp_path / "f32_sweep.py"
    script.write_text(
        "import json\n"
        "import robosperm_jax as rsj\n"
        "ds = rsj.sweep(rsj.Robot(), rsj.Fluid(), rsj.HelicalField(), mask_failures=False,\n"
        "               grid={'viscosity': [5.0], 'frequency': [4.0]}, chunk=1)\n"
        "print(json.dumps({k: float(ds[k].values.ravel()[0]) for k in\n"
        "                  ('mean_speed', 'status', 'speed_error', 'n_nodes')}))\n")
    env = {k: v for k, v in os.environ.items() if k != "JAX_ENABLE_X64"}
    done = subprocess.run([sys.executable, str(script)], capture_output=True, text=True,
                          env=env, timeout=600)
    assert done.returncode == 0, done.stderr[-2000:]
    low = json.loads(done.stdout.strip().splitlines()[-1])
    assert rsj.Status(int(low["status"])).name in ("ok", "inaccurate")
    assert np.isfinite(low["mean_speed"]) and np.isfinite(low["speed_error"])
    ref = rsj.simulate(rsj.Robot(), rsj.Fluid(viscosity=5.0), rsj.HelicalField(frequency=4.0))
    allowed = low["speed_error"] + 1e-3 * abs(float(ref.mean_speed))
    assert abs(low["mean_speed"] - float(ref.mean_speed)) <= allowed
