"""Reverse-mode gradients through the scan agree with central finite differences."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robosperm_jax as rsj

CFG = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1,
                    n_transient=2)

# Three parameter sets: the paper's robot in each fluid, and a fast helical one.
SETS = {
    "planar_1Pas_1Hz": ("planar", dict(viscosity=1.0, frequency=1.0)),
    "planar_5Pas_3Hz": ("planar", dict(viscosity=5.0, frequency=3.0, tail_length=250e-6)),
    "helical_1Pas_8Hz": ("helical", dict(viscosity=1.0, frequency=8.0, youngs_modulus=1.5e9)),
}
BASE = dict(tail_length=300e-6, youngs_modulus=0.58e9, magnetic_moment=rsj.DEFAULT_MAGNETIC_MOMENT,
            strength=rsj.DEFAULT_FIELD_STRENGTH, angle=np.pi / 4)
NAMES = ["tail_length", "youngs_modulus", "frequency", "magnetic_moment", "strength", "angle",
         "viscosity"]


def _speed_um(mode, p, config=CFG):
    robot = rsj.Robot(tail_length=p["tail_length"], youngs_modulus=p["youngs_modulus"],
                      magnetic_moment=p["magnetic_moment"])
    fluid = rsj.Fluid(viscosity=p["viscosity"])
    if mode == "planar":
        field = rsj.PlanarField(frequency=p["frequency"], strength=p["strength"], sweep=p["angle"])
    else:
        field = rsj.HelicalField(frequency=p["frequency"], strength=p["strength"],
                                 cone_angle=p["angle"])
    return rsj.mean_speed(robot, fluid, field, config) * 1e6


TRACES = {"planar": 0, "helical": 0}  # how often each mode's speed has been traced


def _log_speed_fn(mode):
    """Speed (um/s) as a function of the logs of the parameters: every derivative is x dU/dx."""
    def speed(logp):
        TRACES[mode] += 1
        return _speed_um(mode, jax.tree_util.tree_map(jnp.exp, logp))

    return speed


@functools.cache
def _log_speed_programs(mode):
    """The jitted speed and its gradient, one pair per mode: all parameters are arguments, so
    the parameter sets of one mode share their compiles (nearly all of a case's time)."""
    return jax.jit(_log_speed_fn(mode)), jax.jit(jax.grad(_log_speed_fn(mode)))


@pytest.fixture(scope="module", autouse=True)
def _release_programs():
    """`_log_speed_programs` serves this module only: its programs (about a thousand memory
    mappings each, see conftest.py) are dropped after it."""
    yield
    _log_speed_programs.cache_clear()


# CI: the paper's robot; the other two sets in the full run.
@pytest.mark.parametrize("case", [
    c if c == "planar_1Pas_1Hz" else pytest.param(c, marks=pytest.mark.nightly)
    for c in sorted(SETS)])
def test_every_parameter_gradient_matches_central_differences(case):
    """x dU/dx (um/s) by reverse mode against central differences in log x; `pytest -s`
    prints the table."""
    mode, overrides = SETS[case]
    p = {**BASE, **overrides}
    logp = {k: jnp.log(jnp.asarray(p[k], jnp.float64)) for k in NAMES}
    f, grad = _log_speed_programs(mode)
    grads = grad(logp)
    # The central difference's error: truncation h^2 |U'''| / 6 (<= 5e-8 U measured at h =
    # 1e-4) and the speed's own noise delta / h, delta <= 4e-11 U (where each orbit solve
    # stops, measured): <= 4e-7 U at h = 1e-4 (measured <= 1.8e-7 U, AVX2 alike), under the
    # floor below; at h = 1e-5 that noise reached 2e-6 U, above the floor.
    h = 1e-4
    for name in NAMES:
        up = dict(logp, **{name: logp[name] + h})
        down = dict(logp, **{name: logp[name] - h})
        fd = (float(f(up)) - float(f(down))) / (2 * h)
        g = float(grads[name])
        assert np.isfinite(g)
        # An absolute floor of 1e-6 of the speed for parameters that barely matter (the
        # difference's error above is <= 4e-7 U). The 1e-4 relative part: the gradient's own
        # adjoint solve (measured up to 2.8e-5 at planar 5 Pa s, the same at every h).
        scale = abs(float(f(logp)))
        print(f"| {case} | {name} | {g:+.6e} | {fd:+.6e} | {abs(g - fd) / abs(fd):.1e} |")
        assert abs(g - fd) <= 1e-4 * abs(fd) + 1e-6 * scale, (case, name, g, fd)


def test_jitted_gradient_traces_once_across_parameter_values():
    # The gradient program of the test above (compiled once for both, or read from the
    # compilation cache): traced at most once here, and never again for new values.
    g = _log_speed_programs("planar")[1]

    def at(e, f):
        p = {**BASE, "youngs_modulus": e, "frequency": f, "viscosity": 1.0}
        return g({k: jnp.log(jnp.asarray(p[k], jnp.float64)) for k in NAMES})

    before = TRACES["planar"]
    first = at(0.58e9, 1.0)
    traced = TRACES["planar"]
    assert traced - before <= 1
    values = [first, at(1e8, 2.5), at(3e9, 7.0)]
    assert TRACES["planar"] == traced
    assert all(np.isfinite(float(v)) for grads in values for v in grads.values())
    assert float(values[0]["youngs_modulus"]) != float(values[1]["youngs_modulus"])


@pytest.mark.nightly
def test_gradient_across_tail_lengths_keeps_shapes_and_vmaps():
    """Changing tail_length changes no array shape: grad vmaps across lengths. (A property of
    the discretisation, checked on the transient reference, which compiles fastest; the
    engine's per-point convergence under vmap: test_periodic.py.)"""
    cfg = dataclasses.replace(CFG, steady_state=rsj.Transient())

    def speed(length):
        return _speed_um("planar", {**BASE, "tail_length": length, "frequency": 1.0,
                                    "viscosity": 1.0}, cfg)

    lengths = jnp.array([150e-6, 300e-6, 600e-6])
    grad = jax.jit(jax.grad(speed))
    batched = jax.jit(jax.vmap(grad))(lengths)
    single = [float(grad(x)) for x in lengths]
    # vmap and single calls fuse differently: rounding through 3 periods' stiff steps and
    # their adjoint. In float32 they differ by <= 1.4e-3, for float64 a bound of 2.5e-11
    # (helpers.rounding_tolerance); measured 3.3e-12 (AVX2 1.6e-12), one point 26x its own
    # float32 share: 1e-10 (4x the bound) for that spread.
    np.testing.assert_allclose(np.asarray(batched), single, rtol=1e-10)


def test_a_differentiated_call_returns_the_concrete_calls_number_and_its_derivative():
    """Under jax.grad without jit the call runs as it does undifferentiated: its transient
    from the physics (n_transient None) and its resolution from the error control. The
    value is the concrete call's, and the gradient is the derivative of what that call
    returns (at the resolution it chose, which is held over a small step)."""
    fluid, field = rsj.Fluid(viscosity=2.0), rsj.PlanarField(frequency=3.0, sweep=0.6)
    cfg = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, accuracy=0.01)

    def speed(m):
        return rsj.mean_speed(rsj.Robot(magnetic_moment=m), fluid, field, cfg)

    m0 = rsj.DEFAULT_MAGNETIC_MOMENT
    res = rsj.simulate(rsj.Robot(magnetic_moment=m0), fluid, field, cfg)
    # The point is refined (16 x 256 measured): a traced run at 12 x 64 would be another one.
    assert (res.n_nodes, res.steps_per_cycle) != (cfg.n_nodes, cfg.steps_per_cycle)
    value, grad = jax.value_and_grad(speed)(m0)
    # The same computation as the concrete call: equal to its rounding.
    assert float(value) == pytest.approx(float(res.mean_speed), rel=1e-13)
    # Central differences of the concrete call: truncation ~(h/m)^2 = 1e-6, and noise
    # (orbit residual <= 1e-8 relative, measured 1e-10) / (h/m) = 1e-7; the run's own gradient
    # is the implicit one at the orbit (GMRES to 1e-8). Measured 4e-7 at the default 24 x 128.
    h = 1e-3 * m0
    fd = (float(speed(m0 + h)) - float(speed(m0 - h))) / (2 * h)
    assert float(grad) == pytest.approx(fd, rel=1e-5)
    # A Result differentiates the same way, and so does forward mode.
    d_sim = jax.grad(lambda m: rsj.simulate(rsj.Robot(magnetic_moment=m), fluid, field,
                                            cfg).mean_speed)(m0)
    assert float(d_sim) == pytest.approx(float(grad), rel=1e-9)
    assert float(jax.jacfwd(speed)(m0)) == pytest.approx(float(grad), rel=1e-9)


def test_under_jit_a_transient_to_choose_raises_a_clear_error():
    """Under jit nothing is concrete: the transient cannot be chosen from the physics."""
    def f(e):
        return rsj.mean_speed(rsj.Robot(youngs_modulus=e), rsj.Fluid(), rsj.PlanarField(),
                              rsj.SimConfig(n_nodes=12, steps_per_cycle=64))

    with pytest.raises(ValueError, match="n_transient"):
        jax.jit(jax.grad(f))(0.58e9)
