"""Tethered mode: the junction held, thrust on the holder, the clamped filament."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robosperm_jax as rsj

NO_GRAVITY = rsj.Fluid(viscosity=1.0, gravity=0.0)
FINE = rsj.SimConfig(n_nodes=48, steps_per_cycle=256, n_cycles=2)


def linear_filament(robot, fluid, frequency, amplitude):
    """Small-amplitude theory of the filament clamped at an angle theta0 sin(w t) (Wiggins &
    Goldstein 1998): C_n h_t = -E I h_qqqq, h(0) = 0, h_q(0) = theta, h_qq(L) = h_qqq(L) = 0.
    h = Re(H(q) e^{i w t}) with H = sum_j a_j exp(k_j q), k^4 = -i w C_n / (E I). Returns the
    tip amplitude |H(L)| and the mean force of the fluid on the filament towards the clamp:
    with the tail along -x, p = (-q, h), the RFT drag's x-component at second order is
    (C_t - C_n) h_q h_t per unit length."""
    c_t, c_n = (float(c) for c in rsj.rft_coefficients(robot, fluid))
    ei, length = float(robot.bending_stiffness), float(robot.tail_length)
    w = 2 * np.pi * frequency
    k = (-1j * w * c_n / ei) ** 0.25 * np.exp(0.5j * np.pi * np.arange(4))
    e = np.exp(k * length)
    a = np.linalg.solve(np.array([np.ones(4), k, k**2 * e, k**3 * e]),
                        np.array([0.0, -1j * amplitude, 0.0, 0.0]))
    q = np.linspace(0.0, length, 4001)
    h = np.exp(np.outer(q, k)) @ a
    h_q = np.exp(np.outer(q, k)) @ (k * a)
    mean_hq_ht = 0.5 * np.real(h_q * np.conj(1j * w * h))
    # Trapezoid on a fine grid: exact to ~1e-7 here.
    force = (c_t - c_n) * np.sum(0.5 * (mean_hq_ht[1:] + mean_hq_ht[:-1]) * np.diff(q))
    return abs(h[-1]), force


def test_clamped_filament_matches_small_amplitude_theory():
    robot, drive = rsj.Robot(), rsj.PrescribedAngle(frequency=1.0, amplitude=0.01)
    res = rsj.tethered(robot, NO_GRAVITY, drive, FINE)
    tip, force = linear_filament(robot, NO_GRAVITY, 1.0, 0.01)
    assert res.status == rsj.Status.ok and force > 0
    print(f"thrust {float(res.tail_thrust):.6e} N (theory {force:.6e}), tip amplitude "
          f"{float(res.tip_amplitude):.6e} m (theory {tip:.6e})")
    np.testing.assert_allclose(float(res.tip_amplitude), tip, rtol=5e-3)
    np.testing.assert_allclose(float(res.tail_thrust), force, rtol=1e-2)


def test_thrust_is_quadratic_in_the_amplitude_and_even_in_its_sign():
    robot, cfg = rsj.Robot(), rsj.SimConfig(n_nodes=16, steps_per_cycle=64, n_cycles=2)
    t1, t2 = (float(rsj.tethered(robot, NO_GRAVITY, rsj.PrescribedAngle(amplitude=a),
                                 cfg).tail_thrust) for a in (0.01, 0.02))
    np.testing.assert_allclose(t2 / t1, 4.0, rtol=2e-3)


def test_a_field_driven_tethered_robot_pushes_the_way_it_swims():
    cfg = rsj.SimConfig(n_nodes=16, steps_per_cycle=128)
    for field in (rsj.PlanarField(), rsj.HelicalField()):
        res = rsj.tethered(rsj.Robot(), NO_GRAVITY, field, cfg)
        speed = rsj.mean_speed(rsj.Robot(), NO_GRAVITY, field, cfg)
        assert float(res.mean_thrust) > 0 and float(speed) > 0
        # The head is free to turn about the pin: the holder supplies a force, no torque. Its
        # torque is the residual of the kept torque rows of the step's direct solve, ~n eps of
        # the rows' terms (36 unknowns; the drag torques of tail and head, which cancel to the
        # net): measured 6e-14 and 1.2e-12 of the scale (AVX2 9e-14, 8e-13), 1e-9 kept.
        scale = float(jnp.max(jnp.abs(res.thrust))) * float(rsj.Robot().tail_length)
        assert float(jnp.max(jnp.abs(res.torque))) < 1e-9 * scale
        # Held at the junction: the tail's shape in the lab turns with the head only. The
        # junction is the body shape's first node, rotated: a few eps of the tail length
        # (measured exactly 0).
        length = float(rsj.Robot().tail_length)
        np.testing.assert_allclose(np.asarray(res.tail_position[:, 0]), 0.0, rtol=0,
                                   atol=16 * np.finfo(np.float64).eps * length)


def test_a_tethered_orbit_reports_its_error_bound_and_is_judged_on_it():
    def run(**orbit):
        cfg = rsj.SimConfig(n_nodes=16, steps_per_cycle=128,
                            steady_state=rsj.PeriodicOrbit(**orbit))
        return rsj.tethered(rsj.Robot(), NO_GRAVITY, rsj.PlanarField(), cfg, throw=False)

    plain, checked = run(), run(error_check=True)
    assert plain.status_name == checked.status_name == "ok"
    assert float(plain.orbit_residual) <= rsj.PeriodicOrbit().tol
    assert np.isnan(float(plain.orbit_error))
    bound = float(checked.orbit_error)
    assert float(checked.orbit_residual) <= bound <= rsj.PeriodicOrbit().error_limit(jnp.float64)
    flagged = run(error_check=True, max_error=0.5 * bound)
    assert flagged.status_name == "inaccurate"


def test_a_tethered_orbit_thrust_is_the_long_transients():
    """The periodic orbit's mean thrust equals that of a long transient at the same
    resolution (planar 5 Pa s, 4 Hz, where the thrust is a small mean of large swings: the
    orbit's first sample once held the warm-up's loads, and the mean was 7.6x off)."""
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=5.0, gravity=0.0)
    field = rsj.PlanarField(frequency=4.0)
    base = dict(n_nodes=16, steps_per_cycle=64, shapes_per_cycle=16, accuracy=None)
    # Without the fallback: the solve itself converges here (from a warm-up of one relaxation
    # time, `_tethered.WARMUP_DECAY`; from half of one it did not within 60 periods under the
    # suite's XLA flags). Solved to 1e-10, not the default 1e-8 (one period more, 36): the
    # orbit is then within tol A = 6.9e-9 (A <= 69 here, error_check) in scaled units, where
    # the thrust series moves by S ~ 12 of its largest value per unit and the mean by up to
    # ~110 of itself (measured between orbits solved to 1e-8 and 1e-11, here and at 16 x
    # 128): 8e-8 and 8e-7. At 1e-8 those were 8e-6 and 8e-5, above the tolerances (measured
    # 4.6e-7 of the largest and 4.4e-8).
    orbit = rsj.tethered(robot, fluid, field, rsj.SimConfig(
        **base, steady_state=rsj.PeriodicOrbit(tol=1e-10, fallback=False)))
    assert orbit.status_name == "ok" and 0 < int(orbit.orbit_iterations) <= 60
    # The transient is 400 periods from rest: ~1e-10 from the orbit (measured against one
    # solved to 1e-11).
    long = rsj.tethered(robot, fluid, field, rsj.SimConfig(
        **base, steady_state=rsj.Transient(), n_transient=400))
    assert int(long.orbit_iterations) == 0
    # Measured 1.1e-10 of the mean, 1.5e-10 of the largest thrust.
    assert float(orbit.mean_thrust) == pytest.approx(float(long.mean_thrust), rel=1e-6)
    np.testing.assert_allclose(np.asarray(orbit.thrust[-17:]), np.asarray(long.thrust[-17:]),
                               rtol=1e-6, atol=1e-6 * float(jnp.max(jnp.abs(long.thrust))))


def test_a_tethered_run_continued_from_a_nearby_orbit_has_the_thrust_of_one_from_rest():
    """Continuation (`start=`): at helical 5 Pa s, 4.4 Hz, started from the orbit at 4 Hz,
    the solve needs no warm-up and 10 periods where from rest it needs 15 of warm-up and 23
    (16 x 64, XLA's default flags), and finds the same orbit: the thrusts agree to 1e-5 (the
    solve's 1e-8 residual, amplified by the slow alignment; 1.2e-7 measured). A start at
    another resolution is refused."""
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=5.0, gravity=0.0)
    cfg = rsj.SimConfig(n_nodes=16, steps_per_cycle=64, shapes_per_cycle=16, accuracy=None,
                        steady_state=rsj.PeriodicOrbit(fallback=False))
    near = rsj.tethered(robot, fluid, rsj.HelicalField(frequency=4.0), cfg)
    field = rsj.HelicalField(frequency=4.4)
    rest = rsj.tethered(robot, fluid, field, cfg)
    continued = rsj.tethered(robot, fluid, field, cfg, start=near.orbit_state)
    print(f"from rest {rest.n_transient} + {int(rest.orbit_iterations)} periods, continued "
          f"{continued.n_transient} + {int(continued.orbit_iterations)}")
    assert continued.status_name == "ok" and continued.n_transient == 0
    assert int(continued.orbit_iterations) <= 15
    assert int(continued.orbit_iterations) < rest.n_transient + int(rest.orbit_iterations)
    # Both within 1e-8 A of the orbit (A <= 18 here, error_check), the mean thrust (here its
    # largest value too) S ~ 12 per unit: 2 x 1e-8 x 18 x 12 = 4.3e-6. Measured 1.8e-8 (AVX2
    # the same).
    assert float(continued.mean_thrust) == pytest.approx(float(rest.mean_thrust), rel=1e-5)
    with pytest.raises(ValueError, match=r"shape \(15, 2\), the run's are \(23, 2\)"):
        rsj.tethered(robot, fluid, field, rsj.SimConfig(accuracy=None), start=near.orbit_state)
    with pytest.raises(ValueError, match=r"shape \(15, 2\), the run's are \(23, 2\)"):
        rsj.simulate(robot, fluid, field, start=near.orbit_state)


def test_a_tethered_coarse_start_reaches_the_same_orbit_in_fewer_periods():
    """`PeriodicOrbit.coarse` in a tethered run (planar 5 Pa s, 4 Hz, 16 x 128, where the solve
    after the full-resolution warm-up takes 36 periods, 7 after the coarse stage): it only
    chooses the start, so the mean thrust and the thrust over the period are the configured
    scheme's to the solve's tolerance (7e-10 relative and 6e-11 of the largest thrust
    measured), found in fewer periods at the configured steps."""
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=5.0, gravity=0.0)
    field = rsj.PlanarField(frequency=4.0)
    runs = [rsj.tethered(robot, fluid, field, rsj.SimConfig(
        n_nodes=16, steps_per_cycle=128, accuracy=None,
        steady_state=rsj.PeriodicOrbit(tol=1e-11, coarse=c, fallback=False))) for c in (1, 4)]
    assert [r.status_name for r in runs] == ["ok", "ok"]
    assert float(runs[1].orbit_residual) <= 1e-11
    # Each orbit within tol A of the scheme's (A <= 67 here, error_check): 2 x 1e-11 x 67 =
    # 1.35e-9 apart in scaled units, which moves the mean thrust (a small mean of swings 290
    # times larger) by up to ~110 of itself per unit and the series by ~12 of its largest
    # value (measured between orbits solved to 1e-8 and 1e-11): 1.5e-7 and 1.6e-8, which
    # 1e-8 and 1e-9 did not allow. Measured 7.5e-10, 5.1e-11 (AVX2 2.8e-10, 3.2e-11).
    assert float(runs[1].mean_thrust) == pytest.approx(float(runs[0].mean_thrust), rel=2e-7)
    scale = float(jnp.max(jnp.abs(runs[0].thrust)))
    np.testing.assert_allclose(np.asarray(runs[1].thrust), np.asarray(runs[0].thrust),
                               rtol=0, atol=2e-8 * scale)
    assert int(runs[1].orbit_iterations) < int(runs[0].orbit_iterations)


def test_a_tethered_solve_cut_short_is_settled_by_the_fallback():
    """At planar 5 Pa s, 4 Hz the solve needs ~50 periods: given 10, it ends not_converged
    without the fallback, and with it (the default) the long transient and a second solve
    from its end (192 periods) give the periodic thrust, that of a 400-period transient."""
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=5.0, gravity=0.0)
    field = rsj.PlanarField(frequency=4.0)
    base = dict(n_nodes=16, steps_per_cycle=64, shapes_per_cycle=16, accuracy=None)
    # Solved to 1e-10, as in test_a_tethered_orbit_thrust_is_the_long_transients (whose
    # derivation this shares: the mean within 8e-7 of the orbit's, where 1e-8 allowed 8e-5).
    orbit = dict(max_iterations=10, tol=1e-10)
    cut = rsj.tethered(robot, fluid, field, rsj.SimConfig(
        **base, steady_state=rsj.PeriodicOrbit(**orbit, fallback=False)), throw=False)
    assert cut.status_name == "not_converged" and int(cut.orbit_iterations) == 10
    settled = rsj.tethered(robot, fluid, field, rsj.SimConfig(
        **base, steady_state=rsj.PeriodicOrbit(**orbit)))
    assert settled.status_name == "ok" and 0 < int(settled.orbit_iterations) < 10
    long = rsj.tethered(robot, fluid, field, rsj.SimConfig(
        **base, steady_state=rsj.Transient(), n_transient=400))
    # Measured 2.5e-10 (at tol 1e-8 too: the second solve starts on the orbit).
    assert float(settled.mean_thrust) == pytest.approx(float(long.mean_thrust), rel=1e-6)


def test_tethered_inputs_and_status():
    with pytest.raises(ValueError, match="PrescribedAngle.amplitude"):
        rsj.PrescribedAngle(amplitude=2.0)
    with pytest.raises(ValueError, match="drive"):
        rsj.tethered(rsj.Robot(), NO_GRAVITY, "sine")
    # A very soft tail swung by 1 rad leaves the small-deflection range.
    cfg = rsj.SimConfig(n_nodes=16, steps_per_cycle=64, n_cycles=2)
    soft = rsj.Robot(youngs_modulus=1e7)
    res = rsj.tethered(soft, NO_GRAVITY, rsj.PrescribedAngle(amplitude=1.0), cfg, throw=False)
    assert int(res.status) == rsj.Status.large_slope
    with pytest.raises(rsj.SimulationError):
        rsj.tethered(soft, NO_GRAVITY, rsj.PrescribedAngle(amplitude=1.0), cfg)


def test_a_held_robots_thrust_differentiates_as_its_concrete_call():
    """jax.grad of the mean thrust (the same differentiable driver as the free swimmer's)
    against central differences of the concrete call: truncation (h/m)^2 = 1e-6, noise the
    orbit's residual 1e-11 over h/m = 1e-3 (measured 9e-7 at the default tolerance)."""
    fluid, field = rsj.Fluid(viscosity=1.0), rsj.PlanarField(frequency=2.0)
    cfg = rsj.SimConfig(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_transient=4,
                        steady_state=rsj.PeriodicOrbit(tol=1e-11, max_iterations=120))

    def thrust(m):
        return rsj.tethered(rsj.Robot(magnetic_moment=m), fluid, field, cfg).mean_thrust

    m0 = rsj.DEFAULT_MAGNETIC_MOMENT
    value, grad = jax.value_and_grad(thrust)(m0)
    assert float(value) == pytest.approx(float(thrust(m0)), rel=1e-13)  # the same run
    h = 1e-3 * m0
    fd = (float(thrust(m0 + h)) - float(thrust(m0 - h))) / (2 * h)
    assert float(grad) == pytest.approx(fd, rel=1e-5)
