"""Sperm number (SPEC 1.9): scaling laws and the paper's Fig 7 ratios."""

import numpy as np

import robosperm_jax as rsj


def test_standard_sperm_number_value_and_scaling():
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=1.0)
    c_t, c_n = rsj.rft_coefficients(robot, fluid)
    expected = 300e-6 * (float(c_n) * 2 * np.pi * 1.0 / float(robot.bending_stiffness)) ** 0.25
    sp = float(rsj.sperm_number(robot, fluid, 1.0))
    # Here and below: a quartic root of a product of a few O(1)-relative factors, so a few
    # eps (measured <= 1 ulp, AVX2 the same); 1e-12 is loose but far below a wrong power law.
    np.testing.assert_allclose(sp, expected, rtol=1e-12)
    # Sp ~ (mu f)^(1/4): 16 x frequency doubles it, and so does 16 x viscosity.
    np.testing.assert_allclose(float(rsj.sperm_number(robot, fluid, 16.0)), 2 * sp, rtol=1e-12)
    np.testing.assert_allclose(float(rsj.sperm_number(robot, rsj.Fluid(viscosity=16.0), 1.0)),
                               2 * sp, rtol=1e-12)


def test_paper_convention_values():
    # The printed planar formula L (8 f C_n / (r^4 E))^(1/4) is the standard one, since
    # 8 / r^4 = 2 pi / I for I = pi r^4 / 4; the helical one replaces E by G = E / (2 (1 + nu)).
    robot = rsj.Robot()
    for mu, f in [(1.0, 19.7), (5.0, 11.1), (10.0, 5.5)]:
        fluid = rsj.Fluid(viscosity=mu)
        std = float(rsj.sperm_number(robot, fluid, f))
        pp = float(rsj.sperm_number(robot, fluid, f, mode="planar", convention="paper"))
        ph = float(rsj.sperm_number(robot, fluid, f, mode="helical", convention="paper"))
        np.testing.assert_allclose(pp, std, rtol=1e-12)
        np.testing.assert_allclose(ph / pp, (2 * (1 + 0.4)) ** 0.25, rtol=1e-12)
    # SPEC 1.9: at the paper's Fig 7 helical crossing (1 Pa s, 19.7 Hz) the printed formula
    # gives ~7.3, not the quoted 2.1.
    ph = float(rsj.sperm_number(robot, rsj.Fluid(viscosity=1.0), 19.7, mode="helical",
                                convention="paper"))
    np.testing.assert_allclose(ph, 7.3, rtol=0.01)
