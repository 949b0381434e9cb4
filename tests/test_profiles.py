"""Designs beyond the paper: a stiffness varying along the tail, any sweep waveform."""

import jax.numpy as jnp
import numpy as np
import pytest
from helpers import as_dtype, rounding_tolerance, speed

import robosperm_jax as rsj
from robosperm_jax._model import Grid, scale, stiffness_along
from robosperm_jax._tails.beam import bending_matrix

COEFFS = jnp.array([0.8, -0.4, 0.2])
EPS = np.finfo(np.float64).eps


def _tip_deflection(n_nodes):
    """Tip deflection of the clamped tail under a unit tip load, per unit E I (in L)."""
    s = scale(rsj.Robot(stiffness_profile=COEFFS), rsj.Fluid(), rsj.PlanarField())
    grid = Grid.make(n_nodes, jnp.float64)
    load = jnp.zeros(n_nodes - 1).at[-1].set(1.0)
    return float(jnp.linalg.solve(bending_matrix(s, grid), load)[-1])


def test_static_cantilever_with_varying_stiffness_converges_at_second_order():
    """w(L) = F int_0^L (L - q)^2 / E I(q) dq for a tip load F on a clamped beam."""
    q = np.linspace(0.0, 1.0, 400001)
    k = np.arange(1, len(COEFFS) + 1)
    g = np.exp(np.cos(np.pi * q[:, None] * k) @ np.asarray(COEFFS))
    g /= np.trapezoid(g, q)
    exact = np.trapezoid((1 - q) ** 2 / g, q)
    errors = [abs(_tip_deflection(n) / exact - 1) for n in (26, 51, 101)]
    orders = np.log2(np.array(errors[:-1]) / np.array(errors[1:]))
    assert errors[-1] < 1e-4
    assert np.all(orders > 1.8), orders


def test_profile_keeps_the_mean_stiffness_and_zero_profile_is_uniform():
    s = scale(rsj.Robot(stiffness_profile=COEFFS), rsj.Fluid(), rsj.PlanarField())
    grid = Grid.make(24, jnp.float64)
    # Two sums of 24 terms (the normaliser's and this one), 23 additions each of partial sums
    # <= 1, and ~3 roundings of each term (summing to 1): <= 2 x 23 eps/2 + 3 eps/2 = 25 eps
    # = 5.5e-15; measured 1 eps.
    assert float(jnp.sum(grid.w * stiffness_along(s, grid))) == pytest.approx(1.0, abs=1e-14)

    def speeds(dtype):  # (uniform, zero profile)
        fluid, field = as_dtype(rsj.Fluid(), dtype), as_dtype(rsj.PlanarField(), dtype)
        return tuple(speed(as_dtype(rsj.Robot(stiffness_profile=p), dtype), fluid, field)
                     for p in (jnp.zeros(0), jnp.zeros(3)))

    uniform, zero = speeds(jnp.float64)
    # The zero profile takes the profile's path (D2^T diag(w g) D2, g = 1 / sum(w)): the same
    # bending matrix to rounding, which the stiff run amplifies (measured 3.7e3 eps, 8.2e-13;
    # 9.5e-13 with XLA at AVX2, against a fixed 1e-12 before). The same comparison in float32
    # measures that amplification (1.1e-3; helpers.rounding_tolerance): a tolerance of 2e-11.
    u32, z32 = speeds(jnp.float32)
    tol = rounding_tolerance(abs(z32 / u32 - 1))
    assert tol < 1e-9  # the float32 runs agree to 5 %: the probe measured rounding
    assert zero == pytest.approx(uniform, rel=tol)
    fluid, field = rsj.Fluid(), rsj.PlanarField()
    assert speed(rsj.Robot(stiffness_profile=COEFFS), fluid, field) != pytest.approx(uniform,
                                                                                    rel=1e-3)


def test_stiffness_profile_must_be_a_vector():
    with pytest.raises(ValueError, match="stiffness_profile"):
        rsj.Robot(stiffness_profile=jnp.zeros((2, 2)))


def test_fourier_field_with_one_cosine_is_the_planar_field():
    fluid = rsj.Fluid()
    planar = rsj.PlanarField(frequency=2.0, sweep=0.6)
    fourier = rsj.FourierPlanarField(frequency=2.0, cosine=jnp.array([0.6]))
    # The same operations on the same numbers (one term's sum, k = 1): at most an ulp of the
    # angle apart where XLA fuses them differently, a few eps of B0. Measured 0.
    for t in (0.0, 0.13, 0.37):
        np.testing.assert_allclose(np.asarray(fourier(t)), np.asarray(planar(t)), rtol=0,
                                   atol=16 * EPS * float(planar.strength))
    # So the runs differ by no more than one rounding of the field, which the stiff run then
    # amplifies as any rounding (measured identical here, float64 and float32, either XLA ISA).
    # That amplification is measured: the float32 run with the sweep one ulp off
    # (helpers.rounding_tolerance; measured 2.9e-4 of the speed, a tolerance of 5e-12).
    f32 = np.float32
    nudged = rsj.FourierPlanarField(frequency=2.0, cosine=jnp.array([np.nextafter(f32(0.6), 1)]))
    low = [speed(*(as_dtype(m, jnp.float32) for m in (rsj.Robot(), fluid, f)))
           for f in (planar, fourier, nudged)]
    tol = rounding_tolerance(max(abs(u / low[0] - 1) for u in low[1:]))
    assert tol < 1e-9  # the float32 runs agree to 5 %: the probe measured rounding
    assert speed(rsj.Robot(), fluid, fourier) == pytest.approx(speed(rsj.Robot(), fluid, planar),
                                                               rel=tol)
