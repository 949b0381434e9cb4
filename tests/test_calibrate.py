"""Calibration recovers known parameters from synthetic measurements."""

import dataclasses

import numpy as np
import pytest

import robosperm_jax as rsj
from robosperm_jax._applications import calibrate as _calibrate

TINY = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1,
                     n_transient=3)
# The fitting logic (Levenberg-Marquardt, covariance, resume) on the transient reference, which
# compiles and runs its forward-mode Jacobian faster; the bound test runs the default engine.
TINY_TRANSIENT = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16,
                               n_cycles=1, n_transient=8, steady_state=rsj.Transient())
# Two speeds for two parameters (the moment drives both modes, the cone angle the helical
# one): the fit is exact, and its programs compile half the simulations of four.
CONDITIONS = [("planar", 1.0, 1.0), ("helical", 5.0, 2.0)]


def synthetic(robot, planar, helical, rel_sigma=0.02, conditions=CONDITIONS, config=TINY):
    out = []
    for mode, mu, f in conditions:
        m = rsj.SpeedMeasurement(mode=mode, viscosity=mu, frequency=f, speed=0.0, uncertainty=1.0)
        # The model's speed at the measurement's conditions: one run at `config`'s resolution
        # and transient, without error control.
        field = dataclasses.replace(planar if mode == "planar" else helical, frequency=f)
        u, status = rsj.mean_speed(robot, rsj.Fluid(viscosity=mu), field,
                                   dataclasses.replace(config, accuracy=None), throw=False)
        assert int(status) == rsj.Status.ok, (mode, mu, f, rsj.Status(int(status)))
        u = float(u)
        out.append(dataclasses.replace(m, speed=u, uncertainty=rel_sigma * abs(u)))
    return out


@pytest.fixture(scope="module", autouse=True)
def _release_fit_programs():
    """The fits' compiled programs (`_applications.calibrate` keeps them for later fits) are shared
    by this module's tests only: dropped after them, as they were after each fit (each program holds
    about a thousand memory mappings, see conftest.py)."""
    yield
    _calibrate._residual_and_status.clear_cache()
    _calibrate._residual_jacobian.clear_cache()


# The fit of the moment and the cone angle to speeds simulated at (0.7e-9 A m^2, 0.9 rad):
# computed once per test process, checked by the recovery test and the reference of the
# resume test (both run its compiled programs: `_applications.calibrate` shares them between fits).
FIT_A = dict(config=TINY_TRANSIENT, free=("magnetic_moment", "cone_angle"))
TRUTH_A = (0.7e-9, 0.9)


@pytest.fixture(scope="module")
def fit_a():
    meas = synthetic(rsj.Robot(magnetic_moment=TRUTH_A[0]), rsj.PlanarField(),
                     rsj.HelicalField(cone_angle=TRUTH_A[1]), config=TINY_TRANSIENT)
    return meas, rsj.calibrate(meas, **FIT_A)


def test_fit_recovers_the_moment_and_cone_angle_and_scales_its_uncertainty(fit_a):
    truth_m, truth_cone = TRUTH_A
    meas, res = fit_a
    assert res.values["magnetic_moment"] == pytest.approx(truth_m, rel=1e-5)
    assert res.values["cone_angle"] == pytest.approx(truth_cone, rel=1e-5)
    assert res.chi2 < 1e-8 and res.at_bound == ()
    np.testing.assert_allclose(res.predictions, [m.speed for m in meas], rtol=1e-6)
    # Gauss-Newton: doubling every uncertainty doubles the parameters' standard deviations.
    wide = [dataclasses.replace(m, uncertainty=2 * m.uncertainty) for m in meas]
    # Started at the solution (the standard deviations come from the Jacobian there).
    res2 = rsj.calibrate(wide, rsj.Robot(magnetic_moment=res.values["magnetic_moment"]),
                         helical=rsj.HelicalField(cone_angle=res.values["cone_angle"]),
                         **FIT_A)
    for n in res.names:
        assert res2.std[n] == pytest.approx(2 * res.std[n], rel=1e-3)


# The same fit with the default periodic-orbit engine, whose evaluations continue from the
# current iterate's orbits (so they depend on them, to the orbit's tolerance).
FIT_B = dict(FIT_A, config=TINY)


@pytest.fixture(scope="module")
def fit_b():
    meas = synthetic(rsj.Robot(magnetic_moment=TRUTH_A[0]), rsj.PlanarField(),
                     rsj.HelicalField(cone_angle=TRUTH_A[1]), config=TINY)
    return meas, rsj.calibrate(meas, **FIT_B)


@pytest.mark.nightly
@pytest.mark.parametrize("engine", ["transient", "orbit"])
def test_an_interrupted_calibration_resumes_to_the_same_fit(engine, request, tmp_path):
    meas, reference = request.getfixturevalue("fit_a" if engine == "transient" else "fit_b")
    kwargs = FIT_A if engine == "transient" else FIT_B
    assert len(reference.history) >= 3
    if engine == "orbit":
        assert reference.values["magnetic_moment"] == pytest.approx(TRUTH_A[0], rel=1e-5)
        assert reference.values["cone_angle"] == pytest.approx(TRUTH_A[1], rel=1e-5)
    path = tmp_path / "fit.ckpt"

    def interrupt(step, chi2, values):
        if step == 2:
            raise KeyboardInterrupt

    with pytest.raises(KeyboardInterrupt):
        rsj.calibrate(meas, **kwargs, checkpoint=path, callback=interrupt)
    seen = []
    resumed = rsj.calibrate(meas, **kwargs, checkpoint=path,
                            callback=lambda step, chi2, values: seen.append(step))
    assert seen[0] == 3  # continued after the two saved steps
    assert resumed.history == reference.history
    assert resumed.values == reference.values and resumed.chi2 == reference.chi2


@pytest.mark.nightly
def test_a_moment_beyond_its_bound_is_reported_at_the_bound():
    # The default engine's forward-mode Jacobian; one mode (one program to compile) and two
    # viscosities suffice for one parameter.
    meas = synthetic(rsj.Robot(magnetic_moment=1.4e-9), rsj.PlanarField(), rsj.HelicalField(),
                     conditions=[("planar", 1.0, 1.0), ("planar", 5.0, 1.0)])
    res = rsj.calibrate(meas, config=TINY, free=("magnetic_moment",),
                        bounds={"magnetic_moment": (1e-12, 0.7e-9)})
    assert res.at_bound == ("magnetic_moment",)
    assert res.values["magnetic_moment"] == pytest.approx(0.7e-9, rel=1e-2)
    assert np.isnan(res.std["magnetic_moment"])


def test_unknown_calibration_parameter_raises():
    with pytest.raises(ValueError, match="cannot calibrate"):
        rsj.calibrate([], config=TINY, free=("head_colour",))
