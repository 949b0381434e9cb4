"""Sperm number (SPEC 1.9): scaling laws and the paper's Fig 7 ratios."""

import numpy as np

import robosperm_jax as rsj


def test_standard_sperm_number_value_and_scaling():
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=1.0)
    c_t, c_n = rsj.rft_coefficients(robot, fluid)
    expected = 300e-6 * (float(c_n) * 2 * np.pi * 1.0 / float(robot.bending_stiffness)) ** 0.25
    sp = float(rsj.sperm_number(robot, fluid, 1.0))
    np.testing.assert_allclose(sp, expected, rtol=1e-12)
    # Sp ~ (mu f)^(1/4): 16 x frequency doubles it, and so does 16 x viscosity.
    np.testing.assert_allclose(float(rsj.sperm_number(robot, fluid, 16.0)), 2 * sp, rtol=1e-12)
    np.testing.assert_allclose(float(rsj.sperm_number(robot, rsj.Fluid(viscosity=16.0), 1.0)),
                               2 * sp, rtol=1e-12)


def test_paper_convention_helical_over_planar_frequency_ratio():
    # Fig 7: equal Sp needs f_helical / f_planar = G / E = 1 / (2 (1 + nu)) (SPEC 1.9).
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=5.0)
    target = 2.1
    f = np.logspace(-2, 3, 20001)
    spp = np.asarray(rsj.sperm_number(robot, fluid, f, mode="planar", convention="paper"))
    sph = np.asarray(rsj.sperm_number(robot, fluid, f, mode="helical", convention="paper"))
    fp = np.interp(target, spp, f)
    fh = np.interp(target, sph, f)
    np.testing.assert_allclose(fh / fp, 1 / (2 * (1 + 0.4)), rtol=2e-3)
