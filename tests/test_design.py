"""Design optimisation: reparameterisation, batched evaluation, optimiser."""

import dataclasses

import jax.numpy as jnp
import numpy as np
import pytest

import robosperm_jax as rsj
from robosperm_jax._applications import design as _design
from robosperm_jax._applications import evaluate as _evaluate
from robosperm_jax._applications.design import (
    _value_and_grad,
    from_unconstrained,
    to_unconstrained,
)
from robosperm_jax._steady.relaxation import bucket_transient

TINY = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1,
                     n_transient=2)
BOUNDS = {"tail_length": (50e-6, 1000e-6), "frequency": (0.1, 50.0)}
# Batched evaluation on the transient reference with transients from the physics: what is
# checked (the objectives' rescaling, the grouping by bucket, padding and scattering back)
# happens outside the simulation and does not depend on its engine, and the transient
# reference compiles about three times faster than the periodic-orbit engine.
BATCH = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1,
                      steady_state=rsj.Transient())
# The soft-tail box of the tests of the optimiser's gradient and of iterates outside the
# model: with the same box, resolution and objective they run one compiled program
# (`_applications.design._value_and_grad`, shared within a test process).
SOFT_BOX = {"tail_length": (100e-6, 1000e-6)}


def _single_config(config, n_transient):
    """`config` for one design's own run: `n_transient` periods before the averaged ones,
    without error control."""
    return dataclasses.replace(config, n_transient=n_transient, accuracy=None)


@pytest.fixture(scope="module", autouse=True)
def _release_design_programs():
    """The design programs (`_applications.design` keeps them for later runs) are shared by this
    module's tests only: dropped after them, as they were after each run (each program holds about a
    thousand memory mappings, see conftest.py)."""
    yield
    _design._value_and_grad.clear_cache()
    _evaluate._batched_runs.clear_cache()


def test_reparameterisation_round_trips_and_never_leaves_the_box():
    x = {"tail_length": jnp.asarray(123e-6), "frequency": jnp.asarray(7.0)}
    back = from_unconstrained(to_unconstrained(x, BOUNDS), BOUNDS)
    # log, logit, sigmoid, exp: a few roundings of values up to |log x| ~ 10, which the exp
    # turns into relative errors of x: ~40 eps = 1e-14 (1e-12 leaves 100x). Measured 4 eps.
    for n in x:
        np.testing.assert_allclose(float(back[n]), float(x[n]), rtol=1e-12)
    for u in (-40.0, 40.0):
        y = from_unconstrained({n: jnp.asarray(u) for n in BOUNDS}, BOUNDS)
        # At sigmoid(+-40) = 1 - 4e-18 or 4e-18, exp(log(bound)): eps |log bound| ~ 10 eps.
        # Measured <= 3.7 eps.
        for n, (lo, hi) in BOUNDS.items():
            assert lo * (1 - 1e-12) <= float(y[n]) <= hi * (1 + 1e-12)


def test_transient_buckets_round_up():
    assert bucket_transient(2) == 4
    assert bucket_transient(5) == 8
    assert bucket_transient(33) == 48
    assert bucket_transient(1000) == 1000


def test_objectives_are_the_speed_rescaled():
    robot, fluid, field = rsj.Robot(), rsj.Fluid(), rsj.PlanarField(frequency=2.0)
    # (At 2 Hz, BATCH's 'speed' program is one of the batched test's below.)
    values, _, _ = rsj.evaluate_designs(robot, fluid, field, BATCH, {"frequency": [2.0]})
    per_cycle, _, _ = rsj.evaluate_designs(robot, fluid, field, BATCH, {"frequency": [2.0]},
                                        objective="body_lengths_per_cycle")
    per_b, _, _ = rsj.evaluate_designs(robot, fluid, field, BATCH, {"frequency": [2.0]},
                                    objective="speed_per_strength")
    assert np.isfinite(values[0]) and values[0] != 0
    total = float(robot.tail_length + robot.head_length)
    # The same compiled speed times its factor in float64, against a division here: a few
    # roundings, a few eps (1e-12 leaves 1000x). Measured 0.5 eps and 0 (AVX2: 0, 0).
    np.testing.assert_allclose(per_cycle[0], values[0] / (total * 2.0), rtol=1e-12)
    np.testing.assert_allclose(per_b[0], values[0] / float(field.strength), rtol=1e-12)


def test_batched_evaluation_matches_single_runs_across_transient_buckets():
    """Points fall in different transient buckets and are padded to batch shapes: each value
    must equal its own unbatched simulation with the transient reported for it (the
    transient reference: the engine's warm-up is 4 periods at all of them)."""
    robot, fluid, field = rsj.Robot(), rsj.Fluid(), rsj.PlanarField()
    # Three buckets (4, 16 and 8 periods), out of order; the three points of the 4-period
    # bucket make one chunk of 4, padded.
    freqs = np.array([0.3, 2.0, 0.5, 1.0, 0.6])
    values, n_tr, status = rsj.evaluate_designs(robot, fluid, field, BATCH,
                                                {"frequency": freqs}, chunk=4)
    assert n_tr.tolist() == [4, 16, 4, 8, 4]
    for f, v, n in zip(freqs, values, n_tr, strict=True):
        single, _ = rsj.mean_speed(robot, fluid, rsj.PlanarField(frequency=f),
                                   _single_config(BATCH, int(n)), throw=False)
        # vmap and a single call fuse differently: rounding through 4-16 periods of stiff
        # steps. The same runs in float32 differ by <= 9.2e-5, for float64 a bound of 1.7e-12
        # (helpers.rounding_tolerance); measured <= 1.9e-13, under AVX2 <= 2.1e-13 (one point
        # 4x up while float32 stayed bit-identical): 1e-10 keeps 50x over the bound for that.
        # Not NaN: a point whose status is not ok would be NaN in both.
        np.testing.assert_allclose(v, float(single), rtol=1e-10, equal_nan=False)


def test_optimiser_climbs_and_stays_in_bounds():
    robot, fluid, field = rsj.Robot(), rsj.Fluid(), rsj.PlanarField()
    res = rsj.optimize_design(robot, fluid, field, TINY, free=("frequency",),
                              bounds={"frequency": (0.2, 3.0)}, start={"frequency": 0.3},
                              steps=12, learning_rate=0.3)
    objs = [h.objective for h in res.history]
    assert res.objective == max(objs) and res.objective > objs[0]
    assert all(0.2 <= h.values["frequency"] <= 3.0 for h in res.history)
    assert res.history[0].values["frequency"] == pytest.approx(0.3)
    # Continuation: every iterate after the first starts from its predecessor's orbit (no
    # warm-up), and lands on the orbit a cold start finds.
    assert [h.n_transient for h in res.history[1:]] == [0] * (len(res.history) - 1)
    # The cold start: the program of the run's first iterate's warm-up (from rest, then the
    # orbit's solve, forward; no further compile), at the last iterate's design.
    last = res.history[-1]
    cold, status = rsj.mean_speed(robot, fluid,
                                  rsj.PlanarField(frequency=last.values["frequency"]),
                                  _single_config(TINY, 2), throw=False)
    assert int(status) == rsj.Status.ok
    assert last.objective == pytest.approx(float(cold), rel=1e-6)


@pytest.mark.parametrize("kwargs, match", [
    (dict(free=("head_colour",)), "head_colour"),
    (dict(free=("frequency",), start={"frequency": 100.0}), "outside its bounds"),
    (dict(free=("frequency",), bounds={"frequency": (2.0, 1.0)}), "0 < lo < hi"),
    (dict(free=("frequency",), objective="fastest"), "objective"),
])
def test_bad_design_requests_raise(kwargs, match):
    with pytest.raises(ValueError, match=match):
        rsj.optimize_design(rsj.Robot(), rsj.Fluid(), rsj.PlanarField(), TINY, steps=1,
                            **kwargs)


@pytest.mark.nightly
def test_gradient_of_the_design_objective_matches_finite_differences():
    """The optimiser's gradient (through the sigmoid-log reparameterisation) is right: the
    program `optimize_design` runs (from the orbit of its warm-up at u0), its gradient at u0
    against central differences of its value (one compile; the program of the next tests'
    iterates)."""
    fluid, field = rsj.Fluid(), rsj.PlanarField()
    box = tuple((n, b) for n, b in SOFT_BOX.items())
    u0, h = -1.9, 1e-5  # a 135 um tail
    length = from_unconstrained({"tail_length": jnp.asarray(u0)}, SOFT_BOX)["tail_length"]
    warm = rsj.simulate(rsj.Robot(tail_length=length), fluid, field, _single_config(TINY, 2),
                        throw=False)

    def f(u):
        (value, _), grad = _value_and_grad({"tail_length": jnp.asarray(u, jnp.float64)},
                                           warm.orbit_state, rsj.Robot(), fluid, field, n_tr=0,
                                           config=TINY, objective="speed", bounds=box)
        return float(value) * 1e6, float(grad["tail_length"]) * 1e6

    g = f(u0)[1]
    fd = (f(u0 + h)[0] - f(u0 - h)[0]) / (2 * h)
    assert g != 0
    np.testing.assert_allclose(g, fd, rtol=1e-4)


def _u(h):
    return float(to_unconstrained({"tail_length": jnp.asarray(h.values["tail_length"])},
                                  SOFT_BOX)["tail_length"])


@pytest.mark.nightly
def test_an_iterate_outside_the_model_is_stepped_back_half_way():
    # A soft tail: lengths beyond ~150 um bend past the small-deflection range (slope > 1).
    res = rsj.optimize_design(rsj.Robot(youngs_modulus=1e8), rsj.Fluid(), rsj.PlanarField(),
                              TINY, free=("tail_length",), start={"tail_length": 130e-6},
                              bounds=SOFT_BOX, steps=8,
                              learning_rate=1.0)
    status = [h.status for h in res.history]
    assert "large_slope" in status and status[0] == "ok"
    last_ok = None
    for h, nxt in zip(res.history[:-1], res.history[1:], strict=True):
        if h.status == "ok":
            last_ok = h
            continue
        assert np.isnan(h.objective)
        # Half-way in u, up to the three iterates' round trips u -> value -> u, each within
        # 17 eps / (s (1 - s)) (s = sigmoid(u); measured over u in [-4, 1]): 3 x 32 eps / (s (1 -
        # s)), 1.4e-13 here, in place of 1e-9 relative. Measured 3-7 eps (AVX2 alike).
        s = 1.0 / (1.0 + np.exp(-_u(nxt)))
        np.testing.assert_allclose(_u(nxt), 0.5 * (_u(last_ok) + _u(h)), rtol=0,
                                   atol=3 * 32 * np.finfo(float).eps / (s * (1 - s)))
    assert res.objective == max(h.objective for h in res.history if h.status == "ok")
    assert res.stopped == ""


def test_a_start_outside_the_model_is_refused():
    # A soft, long tail: its periodic state bends past slope 1 (1.2 at 600 um, 0.1 GPa).
    with pytest.raises(ValueError, match="large_slope"):
        rsj.optimize_design(rsj.Robot(youngs_modulus=1e8), rsj.Fluid(), rsj.PlanarField(),
                            TINY, free=("tail_length",), start={"tail_length": 600e-6},
                            bounds=SOFT_BOX, steps=2)


def test_an_interrupted_design_run_resumes_to_the_same_history(tmp_path):
    kwargs = dict(free=("frequency",), bounds={"frequency": (0.2, 3.0)},
                  start={"frequency": 0.3}, steps=7, learning_rate=0.3)
    # The checkpoint logic on the transient reference (cheaper to compile and run).
    args = (rsj.Robot(), rsj.Fluid(), rsj.PlanarField(),
            dataclasses.replace(TINY, steady_state=rsj.Transient()))
    reference = rsj.optimize_design(*args, **kwargs)
    path = tmp_path / "design.ckpt"

    def interrupt(h):
        if h.step == 5:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        rsj.optimize_design(*args, **kwargs, checkpoint=path, save_every=2, callback=interrupt)
    assert path.exists()
    seen = []
    resumed = rsj.optimize_design(*args, **kwargs, checkpoint=path, save_every=2,
                                  callback=lambda h: seen.append(h.step))
    assert seen[0] == 4  # from the state saved after step 3, not from the start
    assert resumed.history == reference.history  # every value and objective, exactly
    # Finished: a further call only reads the checkpoint.
    again = []
    rsj.optimize_design(*args, **kwargs, checkpoint=path, callback=again.append)
    assert again == []
