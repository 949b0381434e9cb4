"""Design optimisation: reparameterisation, batched evaluation, optimiser (issue 3)."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robosperm_jax as rsj
from robosperm_jax._design import bucket_transient, from_unconstrained, to_unconstrained
from robosperm_jax._simulate import _run

TINY = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1,
                     n_transient=2)
BOUNDS = {"tail_length": (50e-6, 1000e-6), "frequency": (0.1, 50.0)}


def test_reparameterisation_round_trips_and_never_leaves_the_box():
    x = {"tail_length": jnp.asarray(123e-6), "frequency": jnp.asarray(7.0)}
    back = from_unconstrained(to_unconstrained(x, BOUNDS), BOUNDS)
    for n in x:
        np.testing.assert_allclose(float(back[n]), float(x[n]), rtol=1e-12)
    for u in (-40.0, 40.0):
        y = from_unconstrained({n: jnp.asarray(u) for n in BOUNDS}, BOUNDS)
        for n, (lo, hi) in BOUNDS.items():
            assert lo * (1 - 1e-12) <= float(y[n]) <= hi * (1 + 1e-12)


def test_transient_buckets_round_up():
    assert bucket_transient(2) == 4
    assert bucket_transient(5) == 8
    assert bucket_transient(33) == 48
    assert bucket_transient(1000) == 1000


def test_objectives_are_the_speed_rescaled():
    robot, fluid, field = rsj.Robot(), rsj.Fluid(), rsj.PlanarField(frequency=2.0)
    values, _ = rsj.evaluate_designs(robot, fluid, field, TINY, {"frequency": [2.0]})
    per_cycle, _ = rsj.evaluate_designs(robot, fluid, field, TINY, {"frequency": [2.0]},
                                        objective="body_lengths_per_cycle")
    per_b, _ = rsj.evaluate_designs(robot, fluid, field, TINY, {"frequency": [2.0]},
                                    objective="speed_per_strength")
    total = float(robot.tail_length + robot.head_length)
    np.testing.assert_allclose(per_cycle[0], values[0] / (total * 2.0), rtol=1e-12)
    np.testing.assert_allclose(per_b[0], values[0] / float(field.strength), rtol=1e-12)


def test_batched_evaluation_matches_single_runs_across_transient_buckets():
    """Points fall in different transient buckets and are padded to batch shapes: each value
    must equal its own unbatched simulation with the transient reported for it."""
    cfg = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1)
    robot, fluid, field = rsj.Robot(), rsj.Fluid(), rsj.PlanarField()
    freqs = np.array([0.3, 1.0, 2.5, 4.0, 6.0])
    values, n_tr = rsj.evaluate_designs(robot, fluid, field, cfg, {"frequency": freqs}, chunk=2)
    assert len(set(n_tr.tolist())) >= 2
    for f, v, n in zip(freqs, values, n_tr):
        single = _run(robot, fluid, rsj.PlanarField(frequency=f), cfg, int(n), full=False)
        np.testing.assert_allclose(v, float(single), rtol=1e-10)


def test_optimiser_climbs_and_stays_in_bounds():
    robot, fluid, field = rsj.Robot(), rsj.Fluid(), rsj.PlanarField()
    res = rsj.optimize_design(robot, fluid, field, TINY, free=("frequency",),
                              bounds={"frequency": (0.2, 3.0)}, start={"frequency": 0.3},
                              steps=12, learning_rate=0.3)
    objs = [h.objective for h in res.history]
    assert res.objective == max(objs) and res.objective > objs[0]
    assert all(0.2 <= h.values["frequency"] <= 3.0 for h in res.history)
    assert res.history[0].values["frequency"] == pytest.approx(0.3)


def test_gradient_of_the_design_objective_matches_finite_differences():
    """The optimiser's gradient (through the sigmoid-log reparameterisation) is right."""
    fluid, field = rsj.Fluid(), rsj.PlanarField()

    def f(u):
        x = from_unconstrained({"tail_length": u}, BOUNDS)
        r = rsj.Robot(tail_length=x["tail_length"])
        return _run(r, fluid, field, TINY, 2, full=False) * 1e6

    u0, h = jnp.asarray(-0.7), 1e-5
    g = float(jax.grad(f)(u0))
    fd = (float(f(u0 + h)) - float(f(u0 - h))) / (2 * h)
    np.testing.assert_allclose(g, fd, rtol=1e-4)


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
