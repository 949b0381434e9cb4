"""The head's resistance: the exact prolate spheroid against its limits and an independent
regularized-Stokeslet solve, and the paper's slender-body Eqs 12-13 as its slender limit."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from stokeslet_reference import extrapolated_spheroid_resistance

import robosperm_jax as rsj

MU = 1.3


def resistances(length, width, model="exact"):
    # A tail thinner than the head (the robot's own check); the head's resistance ignores it.
    robot = rsj.Robot(head_length=length, head_width=width, tail_radius=width / 4)
    (d_x, d_yz), (n_x, n_yz) = rsj.head_resistance(robot, rsj.Fluid(viscosity=MU), model)
    return np.array([float(d_x), float(d_yz), float(n_x), float(n_yz)])


@pytest.mark.parametrize("width", [20e-6, 20e-6 * (1 - 1e-9), 20e-6 * (1 - 1e-3)])
def test_a_spherical_head_has_stokes_drag(width):
    a = 10e-6  # head_length 20 um: radius 10 um
    sphere = [6 * np.pi * MU * a, 6 * np.pi * MU * a, 8 * np.pi * MU * a**3, 8 * np.pi * MU * a**3]
    # Exactly at the sphere, and continuous into the slightly prolate heads around it: O(e^2)
    # away, e^2 = 2e-9 and 2e-3 (the coefficients' slopes in e^2 are below 1.5: measured -0.4,
    # -0.3, -1.2, -0.9; rounding, ~1e-15, is far below either). At the sphere the series'
    # first term times the prefactors, a few roundings: 1e-13 is 450 eps; measured 1 eps.
    e2 = 1 - (width / 20e-6) ** 2
    rtol = 1e-13 if e2 == 0 else 1.5 * e2
    np.testing.assert_allclose(resistances(20e-6, width), sphere, rtol=rtol)


def test_the_exact_resistance_is_smooth_where_its_evaluation_switches():
    # The series is summed below e^2 = 0.25 and the closed form above: the two agree there.
    a = 28e-6
    below, above = (a * np.sqrt(1 - e2) for e2 in (0.25 - 1e-9, 0.25 + 1e-9))
    # The coefficients' own change over the 2e-9 in e^2 (slopes |d ln R / d e^2| <= 1.6,
    # measured 1.57: 3.2e-9) plus any jump: the series' truncation (1e-17) and the closed
    # form's cancellation at e = 0.5 (~10 eps). Measured 3.15e-9, the slopes' to 1e-13.
    np.testing.assert_allclose(resistances(2 * a, 2 * below), resistances(2 * a, 2 * above),
                               rtol=1e-8)
    grad = jax.grad(lambda w: rsj.head_resistance(rsj.Robot(head_width=w, tail_radius=w / 4),
                                                  rsj.Fluid(viscosity=MU))[0][0])
    assert np.isfinite(float(grad(jnp.asarray(56e-6))))  # at the sphere


def test_the_paper_formulas_are_the_slender_limit():
    errors = []
    for aspect in (2.67, 30.0, 1e3, 1e6):
        exact = resistances(56e-6, 56e-6 / aspect)
        paper = resistances(56e-6, 56e-6 / aspect, "paper")
        errors.append(np.abs(paper / exact - 1))
    errors = np.array(errors)
    assert np.all(np.diff(errors, axis=0) < 0)  # every coefficient converges ...
    assert errors[-1].max() < 1e-3  # ... to the exact one


def test_the_exact_resistance_matches_an_independent_stokeslet_solve():
    # The paper's head, 56 x 21 um. Regularized Stokeslets at 300 and 600 points are 1-3 % low
    # (their O(h) error; 0.4-1.1 % at 2400); extrapolated in h they land within 0.11 % of the
    # exact formulas (within 0.06 % from 1200 and 2400 points). 0.5 % is that margin five-fold,
    # and separates the exact formulas from the paper's, which are 12-13 % off on the axial
    # drag and torque.
    a, b = 28e-6, 10.5e-6
    ref = extrapolated_spheroid_resistance(a, b, MU, 300)
    np.testing.assert_allclose(ref, ref.T, atol=1e-3 * np.abs(ref).max())  # reciprocal
    reference = np.array([ref[0, 0], 0.5 * (ref[1, 1] + ref[2, 2]), ref[3, 3],
                          0.5 * (ref[4, 4] + ref[5, 5])])
    np.testing.assert_allclose(resistances(2 * a, 2 * b), reference, rtol=5e-3)
    paper_error = np.abs(resistances(2 * a, 2 * b, "paper") / reference - 1)
    assert paper_error[0] > 0.1 and paper_error[2] > 0.1


def test_how_far_the_paper_head_coefficients_are_off():
    # The figures docs/model.md states: Eqs 12-13 against the exact spheroid, 56 x 21 um.
    off = resistances(56e-6, 21e-6, "paper") / resistances(56e-6, 21e-6) - 1
    # The figures are stated to 3 decimals (relative errors, so absolute is well-scaled):
    # rounding leaves <= 5e-4. Measured 4.5e-4, 3.6e-4, 2.9e-4, 4e-5.
    np.testing.assert_allclose(off, [0.131, 0.013, -0.125, -0.008], atol=1e-3)


def test_an_unknown_head_model_is_refused():
    with pytest.raises(ValueError, match="head_resistance model"):
        resistances(56e-6, 21e-6, "slender")
    with pytest.raises(ValueError, match="head_model"):
        rsj.SimConfig(head_model="slender")
