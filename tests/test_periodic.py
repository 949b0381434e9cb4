"""The periodic-orbit engine (`_steady.periodic`): its fixed point is the long transient's limit,
the roll symmetry it quotients by is exact, its implicit gradients match finite differences, and
it batches, fails honestly and works in float32."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import as_dtype, rounding_tolerance

import robosperm_jax as rsj
from robosperm_jax._integrate import initial_state, scan_steps
from robosperm_jax._simulate import _run_program, plain_run, tail_setup
from robosperm_jax._steady import adjoint as _adjoint
from robosperm_jax._steady import periodic as _periodic
from robosperm_jax._steady.orbit import coarse_start, warm_up
from robosperm_jax._steady.relaxation import orbit_warmup

# Coarse, so that the long reference transients stay cheap; the engine is tight.
TIGHT = rsj.PeriodicOrbit(tol=1e-11, max_iterations=120)
BASE = dict(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1)
ORBIT = rsj.SimConfig(**BASE, steady_state=TIGHT)
FIELDS = {"planar": rsj.PlanarField, "helical": rsj.HelicalField}


def _case(mode, mu, f):
    return rsj.Robot(), rsj.Fluid(viscosity=mu), FIELDS[mode](frequency=f)


@pytest.mark.slow
@pytest.mark.parametrize("mode,mu,f,tail_model,n_transient", [
    # CI: slow alignment, both tail models; nightly: the paper's fast-aligning points.
    pytest.param("planar", 1.0, 1.0, "small_deflection", 60, marks=pytest.mark.nightly),
    ("helical", 5.0, 4.0, "small_deflection", 500),  # slow alignment: multiplier ~0.95
    ("planar", 5.0, 4.0, "rod", 500),
    pytest.param("helical", 1.0, 2.0, "rod", 100, marks=pytest.mark.nightly),
])
def test_fixed_point_is_the_long_transients_limit(mode, mu, f, tail_model, n_transient):
    """The same discrete scheme integrated for hundreds of periods ends on the orbit the
    engine solves for: equal mean speed to 1e-8 relative (the transient's own residual decay
    sets the periods: multiplier^n < 1e-10)."""
    robot, fluid, field = _case(mode, mu, f)
    orbit = rsj.simulate(robot, fluid, field, rsj.SimConfig(**BASE, tail_model=tail_model,
                                                            steady_state=TIGHT))
    long = rsj.simulate(robot, fluid, field, rsj.SimConfig(
        **BASE, tail_model=tail_model, steady_state=rsj.Transient(), n_transient=n_transient))
    assert orbit.status_name == "ok" and long.status_name == "ok"
    assert float(orbit.orbit_residual) < 1e-10  # the solve's own residual, <= its tol 1e-11
    # The orbit is off by <= tol A (A = |(I - dPhi/dz)^-1| <= 28 at these points, error_check)
    # in scaled units, the speed by S_U ~ 6 times that (measured, planar 5 Pa s 4 Hz): 2e-9;
    # the transient by multiplier^n ~ 1e-11. Measured 2.8e-12, 9.6e-12 (AVX2 2.7e-12, 9.6e-12).
    rel = abs(float(orbit.mean_speed) / float(long.mean_speed) - 1)
    assert rel < 1e-8, rel
    # The engine costs a small fraction of the transient.
    assert int(orbit.orbit_iterations) + orbit.n_transient < n_transient / 3


def _warm_state(mode, mu, f, periods=3, dtype=jnp.float64):
    robot, fluid, field = (as_dtype(m, dtype) for m in _case(mode, mu, f))
    cfg = rsj.SimConfig(**BASE)
    _, _, step = tail_setup(robot, fluid, field, cfg, dtype)
    st = initial_state(field, cfg.n_nodes - 1, dtype)
    st, _ = scan_steps(step, st, 0, periods * 16, 4, save=False)
    return step, st


ROLL = 0.7  # rad


def _roll_defect(dtype, a=ROLL):
    """(the unknowns after one period from a state and from its roll by `a` about the head
    axis, both made canonical against the first state's orientation; the rolled state)."""
    step, st = _warm_state("helical", 1.0, 1.0, dtype=dtype)
    q = jnp.array([[1, 0, 0], [0, np.cos(a), -np.sin(a)], [0, np.sin(a), np.cos(a)]], dtype)
    rolled, _ = _periodic.canonical(st, st.rot @ q)  # rot_ref = R Q: twist -a removed
    end, _ = scan_steps(step, st, 64, 16, 4, save=False)
    end_r, _ = scan_steps(step, rolled, 64, 16, 4, save=False)
    z1 = _periodic.pack(_periodic.canonical(end, st.rot)[0], st.rot, 64)
    z2 = _periodic.pack(_periodic.canonical(end_r, st.rot)[0], st.rot, 64)
    return (st, q, rolled, end, end_r), float(jnp.max(jnp.abs(z1 - z2))), \
        float(jnp.max(jnp.abs(z1)))


def test_roll_about_the_head_axis_is_an_exact_symmetry():
    """Rolling a state about the head axis (R -> R Q, body vectors -> Q^T v) commutes with a
    period of the scheme, and `canonical` maps both to the same unknowns."""
    (st, q, rolled, end, end_r), defect, size = _roll_defect(jnp.float64)
    # `rolled` is st expressed with orientation R Q: check it is the symmetry image. One
    # rotation's rounding: a few eps of entries of size 1.
    eps = np.finfo(np.float64).eps
    assert np.allclose(rolled.rot, st.rot @ q, rtol=0, atol=16 * eps)
    assert np.allclose(rolled.phi, _periodic._roll(st.phi, np.cos(-ROLL), np.sin(-ROLL)),
                       rtol=0, atol=16 * eps * float(jnp.max(jnp.abs(st.phi))))
    # After a period, the same symmetry: rounding amplified by the period's 64 stiff solves.
    # That amplification is measured, not assumed: the same period in float32 shows the
    # defect this computation makes at a rounding unit 2^29 times larger (helpers.
    # rounding_tolerance). Measured on one AMD EPYC (AVX-512): float64 defect 1.2e-10 of
    # unknowns of size 6.7 (8e4 eps), float32 0.049 (6e4 eps); the tolerance is then 9e-10.
    _, defect32, _ = _roll_defect(jnp.float32)
    tol = rounding_tolerance(defect32)
    assert tol < 1e-6 * size  # the float32 run itself kept the symmetry to 1e-6 x 2^29
    lab = lambda s: s.rot @ jnp.concatenate([jnp.zeros((11, 1)), s.phi], 1).T  # noqa: E731
    # Same lab geometry: head axis and lab tail shape.
    assert np.allclose(end.rot[:, 0], end_r.rot[:, 0], rtol=0, atol=tol)
    assert np.allclose(lab(end), lab(end_r), rtol=0, atol=tol)
    # And the same unknowns: the symmetry the engine quotients by.
    assert defect < tol, (defect, tol)


def test_helical_orbit_repeats_in_the_lab_and_rolls():
    """In helical mode the head axis repeats every period while the body turns about it:
    the roll rate is reported, and pack(unpack(z)) is the identity."""
    robot, fluid, field = _case("helical", 1.0, 1.0)
    r = rsj.simulate(robot, fluid, field, ORBIT)
    k = ORBIT.shapes_per_cycle
    eps = np.finfo(np.float64).eps
    # The head axis after a period is the start's swung by the swing unknowns' change, which
    # the reported period's residual bounds (radians, weight 1; 2 for its two components):
    # measured 3.5e-13 against a residual of 6.4e-13 (AVX2 3.1e-13, 6.0e-13).
    swing = 2 * float(r.orbit_residual) + 16 * eps
    assert np.allclose(r.orientation[0][:, 0], r.orientation[k][:, 0], rtol=0, atol=swing)
    y_turn = np.arccos(np.clip(np.dot(r.orientation[0][:, 1], r.orientation[k][:, 1]), -1, 1))
    assert abs(float(r.roll_rate)) / field.frequency > 0.1  # rad per period
    # The twist (atan2) against the y axis's turn (arccos at 0.9 rad): equal but for that
    # swing and a few eps of rounding (measured 0, AVX2 2.2e-16).
    assert abs(y_turn - abs(float(r.roll_rate)) / float(field.frequency)) <= swing + 64 * eps
    _, st = _warm_state("helical", 1.0, 1.0)
    z = _periodic.pack(st, st.rot, 64)
    # A rotation and its inverse on unknowns of size 6.7: a few eps of that (measured 0).
    assert np.max(np.abs(_periodic.pack(_periodic.unpack(z, st.rot, 64, st), st.rot, 64) - z)) \
        <= 16 * eps * float(jnp.max(jnp.abs(z)))


def test_anderson_solves_a_linear_map_with_slow_modes():
    """On an affine contraction with multipliers up to 0.99 (plain iteration: ~2000 steps to
    1e-9), Anderson with memory 6 converges in a few dozen evaluations."""
    rng = np.random.default_rng(0)
    q, _ = np.linalg.qr(rng.normal(size=(30, 30)))
    mult = np.concatenate([[0.99, 0.95, 0.9], 0.05 * rng.random(27)])
    a = jnp.asarray(q @ np.diag(mult) @ q.T)
    b = jnp.asarray(rng.normal(size=30))
    out = _periodic.anderson(lambda z: a @ z + b, jnp.zeros(30), 1e-10, 60, 6)
    exact = np.linalg.solve(np.eye(30) - np.asarray(a), np.asarray(b))
    assert float(out.residual) <= 1e-10 and int(out.iterations) < 40
    # z - z* = (I - A)^-1 (g(z) - z): |(I - A)^-1|_inf = 235 times the residual, 2.4e-8
    # (measured 2.3e-9, AVX2 the same).
    assert np.max(np.abs(np.asarray(out.z) - exact)) < 1e-7


def test_anderson_carries_the_components_its_least_squares_leaves_out():
    """With `fit` 0 on a part of the unknowns (as the engine leaves out the BDF increments,
    `_steady.periodic.fitted_components`), that part is combined with the same coefficients but not
    fitted: it still converges to the fixed point, as the fitted part does."""
    rng = np.random.default_rng(1)
    n = 20
    q, _ = np.linalg.qr(rng.normal(size=(n, n)))
    a = jnp.asarray(q @ np.diag(np.concatenate([[0.99, 0.95, 0.9], 0.3 * rng.random(n - 3)]))
                    @ q.T)
    b = jnp.asarray(rng.normal(size=n))
    c = jnp.asarray(128.0 * rng.normal(size=(2 * n, n)))  # a large-scale part slaved to u

    def g(z):
        u = a @ z[:n] + b
        return jnp.concatenate([u, c @ (u - z[:n]) + jnp.tile(jnp.tanh(u), 2)])

    fit = jnp.concatenate([jnp.ones(n), jnp.zeros(2 * n)])
    weights = jnp.concatenate([jnp.ones(n), jnp.full(2 * n, 1 / 128)])
    out = _periodic.anderson(g, jnp.zeros(3 * n), 1e-10, 80, 6, weights, fit)
    u = np.linalg.solve(np.eye(n) - np.asarray(a), np.asarray(b))
    exact = np.concatenate([u, np.tile(np.tanh(u), 2)])
    assert float(out.residual) <= 1e-10
    err = np.abs(np.asarray(out.z) - exact)
    # u as in the test above: |(I - A)^-1|_inf = 178 times the residual, 1.8e-8 (measured
    # 2.1e-9). v through its slaving: its own residual (128 x 1e-10) + |c|_inf (3000) x u's
    # residual + u's error: 3.5e-7 (measured 4.9e-8; AVX2 the same for both).
    assert np.max(err[:n]) < 1e-7 and np.max(err[n:]) < 128 * 1e-7


def test_gmres_meets_its_tolerance_across_restarts_at_one_product_per_step():
    """`gmres` on a nonsymmetric 40 x 40 system I - A (multipliers of A up to 0.99, the
    period map's at a slow alignment): with a Krylov size of 5 it needs several restarts,
    carries each restart's residual by the Arnoldi relation, and still meets the tolerance
    on the true residual; it calls the operator once per Krylov step (counted in Python, so
    unjitted), none to restart."""
    rng = np.random.default_rng(2)
    d = 40
    a = (np.diag(np.concatenate([[0.99, 0.95, -0.7], 0.5 * rng.random(d - 3)]))
         + 0.02 * np.triu(rng.normal(size=(d, d)), 1))
    m = jnp.asarray(np.eye(d) - a)
    b = jnp.asarray(rng.normal(size=d))
    calls = []

    def linear(v):
        calls.append(1)
        return m @ v

    with jax.disable_jit():
        x = _adjoint.gmres(linear, b, 1e-10, 5, 40)
    true = np.linalg.norm(np.asarray(m @ x - b)) / np.linalg.norm(np.asarray(b))
    # The Arnoldi residual meets 1e-10; the true one differs by rounding, ~ steps x eps x
    # cond (108 x 2.2e-16 x 191 = 5e-12): measured 9.3e-11 (AVX2 the same).
    assert true <= 2e-10, true
    exact = np.linalg.solve(np.asarray(m), np.asarray(b))
    # |x - x*| <= |M^-1|_2 |r| = 112 x 2e-10 x |b| (5.4) = 1.2e-7, below 1e-8 x 100 (measured
    # 3.5e-8).
    assert np.max(np.abs(np.asarray(x) - exact)) < 1e-8 * np.max(np.abs(exact))
    assert len(calls) > 10, len(calls)  # several restarts
    for cycles in (1, 2, 3):  # short of the tolerance: every cycle takes all its 5 steps
        calls.clear()
        with jax.disable_jit():
            _adjoint.gmres(linear, b, 1e-10, 5, cycles)
        assert len(calls) == 5 * cycles, (cycles, len(calls))


def test_amplification_estimates_the_slow_mode_from_below():
    """`amplification` on a linear map with one slow multiplier (0.998) among faster ones:
    within 5 % of the exact |(I - A)^-1| = 500, never above it (a Krylov estimate converges
    from below), and measured in the weighted coordinates W z the engine uses (A = W^-1 B W
    with B symmetric: 500 there)."""
    rng = np.random.default_rng(1)
    d = 86  # the unknowns of a 24-node tail
    q, _ = np.linalg.qr(rng.normal(size=(d, d)))
    # Beside the slow mode, moderately slow ones (12 Arnoldi steps gave 103 here, not 500).
    mult = np.concatenate([[0.998, 0.95, 0.9, 0.8, -0.6], 0.5 * rng.random(d - 5)])
    b = q @ np.diag(mult) @ q.T
    # From below in exact arithmetic; rounding may put it above by eps x cond(I - B) (800):
    # 64 of those, 1.1e-11 (measured 3.6e-14 above, AVX2 the same).
    rounding = 64 * np.finfo(np.float64).eps * np.linalg.cond(np.eye(d) - b)
    for weights in (np.ones(d), np.concatenate([np.ones(30), np.full(d - 30, 1 / 128)])):
        a = jnp.asarray(b / weights[:, None] * weights[None, :])
        est = float(jax.jit(lambda w, a=a: _periodic.amplification(lambda v: a @ v, w))(
            jnp.asarray(weights)))
        assert 0.95 * 500 <= est <= 500 * (1 + rounding), est


def test_a_loose_tolerance_is_bounded_and_flagged_where_the_alignment_is_slow():
    """At a slowly aligning point (helical 5 Pa s, 4 Hz: multiplier ~0.95) the error bound
    `orbit_error` of a loosely solved orbit (tol 1e-4) bounds its distance from the tight
    orbit; with a `max_error` below it the run is `inaccurate` and its speed NaN. The tight
    orbit's bound is far below."""
    robot, fluid, field = _case("helical", 5.0, 4.0)

    def run(**orbit):
        cfg = rsj.SimConfig(**BASE, steady_state=rsj.PeriodicOrbit(error_check=True, **orbit))
        return rsj.simulate(robot, fluid, field, cfg, throw=False)

    tight = run(tol=1e-11, max_iterations=120)
    loose = run(tol=1e-4)
    assert tight.status_name == loose.status_name == "ok"
    # max(residual, tol 1e-11) x A (~10 here): measured 9.9e-11 (AVX2 1.0e-10).
    assert float(tight.orbit_error) < 1e-8
    a, b = loose.orbit_state.state, tight.orbit_state.state
    distance = max(float(jnp.max(jnp.abs(a.phi - b.phi))),
                   float(jnp.max(jnp.abs(a.rot - b.rot))))
    bound = float(loose.orbit_error)
    # A bound, and not a vacuous one: the amplification found the slow mode (at least 5 at
    # a multiplier ~0.95, where the tolerance alone would say 1e-4), and the bound is within
    # 20x of the distance (measured: 1.0e-3 against 1.8e-4).
    assert distance <= bound <= 20 * distance, (distance, bound)
    assert bound >= 5e-4, bound
    flagged = rsj.PeriodicOrbit(tol=1e-4, error_check=True, max_error=0.5 * bound)
    u, status = rsj.mean_speed(robot, fluid, field, rsj.SimConfig(**BASE, steady_state=flagged),
                               throw=False)
    assert int(status) == rsj.Status.inaccurate and np.isnan(float(u))


# Nightly: CI's sibling is the implicit gradient of every parameter at 1 Pa s
# (test_gradients.py), the same machinery at a faster alignment.
@pytest.mark.nightly
@pytest.mark.parametrize("mode,mu,f", [("planar", 5.0, 4.0), ("helical", 10.0, 2.0)])
def test_implicit_gradient_matches_finite_differences_at_slow_alignment(mode, mu, f):
    """d U / d(log L, log E, log f) by the implicit function theorem against central
    differences of the converged orbit's speed (1e-4). The warm-up is fixed from the
    concrete parameters (it is a static scan length)."""
    robot, fluid, field = _case(mode, mu, f)
    cfg = rsj.SimConfig(**BASE, steady_state=TIGHT,
                        n_transient=orbit_warmup(robot, fluid, field, TIGHT))

    def speed(logp):
        p = jnp.exp(logp)
        robot = rsj.Robot(tail_length=p[0], youngs_modulus=p[1])
        return rsj.mean_speed(robot, fluid, FIELDS[mode](frequency=p[2]), cfg) * 1e6

    logp = jnp.log(jnp.array([300e-6, 0.58e9, f]))
    grad = np.asarray(jax.jit(jax.grad(speed))(logp))
    f_jit = jax.jit(speed)
    h = 1e-4
    for i in range(3):
        e = jnp.zeros(3).at[i].set(h)
        fd = (float(f_jit(logp + e)) - float(f_jit(logp - e))) / (2 * h)
        assert abs(grad[i] - fd) <= 1e-4 * max(abs(fd), 1e-3 * abs(float(f_jit(logp)))), (
            i, grad[i], fd)


@pytest.mark.nightly  # the checkpointed scan itself is CI's (the transient's gradients)
def test_a_rematerialised_period_gives_the_same_gradient_in_less_memory():
    """PeriodicOrbit(store_period=False): the implicit gradient through a checkpointed period
    equals the stored one's (measured 2e-12 apart) with a smaller memory plan (measured
    111 KiB against 263 KiB here, the forward pass's 48 KiB; 244 KiB against 888 KiB at the
    default resolution, the forward's 116 KiB; benchmarks/bench_gradient.py)."""
    fluid = rsj.Fluid(viscosity=1.0)
    logp = jnp.log(jnp.array([300e-6, 0.58e9, 1.0]))
    grads, plans = [], []
    for store in (True, False):
        cfg = rsj.SimConfig(**BASE, n_transient=4,
                            steady_state=rsj.PeriodicOrbit(store_period=store))

        def speed(logp, cfg=cfg):
            p = jnp.exp(logp)
            robot = rsj.Robot(tail_length=p[0], youngs_modulus=p[1])
            return rsj.mean_speed(robot, fluid, rsj.PlanarField(frequency=p[2]), cfg) * 1e6

        program = jax.jit(jax.grad(speed)).lower(logp).compile()
        grads.append(np.asarray(program(logp)))
        plan = program.memory_analysis()
        plans.append(plan.argument_size_in_bytes + plan.output_size_in_bytes
                     + plan.temp_size_in_bytes)
    # Not measured here (nightly). The same GMRES iterations on the same linearisation, the
    # products rounded apart (2e-12, the docstring); if a Krylov stop fell the other way (a
    # residual within rounding of gmres_tol), up to gmres_tol 1e-8 x cond(I - dPhi/dz) (~3 at
    # 1 Pa s, 1 Hz: A <= 1.4) per solve: 1e-7.
    np.testing.assert_allclose(grads[1], grads[0], rtol=1e-7)
    assert plans[1] < plans[0] / 2


def test_vmap_converges_per_point():
    """A batch over frequencies equals the points run one by one (each stops on its own; the
    batched arithmetic takes other Anderson paths, so they agree to the tolerance's effect)."""
    freqs = jnp.array([0.5, 2.0, 6.0])
    cfg = rsj.SimConfig(**BASE, n_transient=4, steady_state=TIGHT)

    def one(f):
        return rsj.mean_speed(rsj.Robot(), rsj.Fluid(viscosity=5.0), rsj.PlanarField(frequency=f),
                              cfg, throw=False)

    batched, status = jax.jit(jax.vmap(one))(freqs)
    assert np.all(np.asarray(status) == 0)
    for i, f in enumerate(freqs):
        single = rsj.mean_speed(rsj.Robot(), rsj.Fluid(viscosity=5.0),
                                rsj.PlanarField(frequency=f), cfg)
        # Each solve ends within tol A of the orbit (A <= 36 at these points, error_check),
        # on whichever iterate its rounding leads to; the speed moves by S_U ~ 6 per unit of
        # that (measured at 4 Hz): 2 x 1e-11 x 36 x 6 = 4.3e-9. Measured <= 3.1e-13 (AVX2
        # 3.6e-13): here both took the same iterates.
        assert abs(float(batched[i]) / float(single) - 1) < 5e-9


def test_a_forward_run_reports_the_period_its_solve_ended_on():
    """Without a derivative the reported period is the solve's last evaluation of the period
    map (`anderson`'s aux), not integrated again; with one it comes from the implicit
    gradient's linearisation at the same state. The two give the same speed (to rounding:
    an aux of the iterate before would differ by the last step's size, ~1e-8 here) and the
    aux is Phi's at the returned iterate (`orbit_residual`, from the reported period, is the
    solve's own residual)."""
    fluid = rsj.Fluid(viscosity=5.0)
    cfg = rsj.SimConfig(**BASE, n_transient=4)

    def speed(f):
        return rsj.mean_speed(rsj.Robot(), fluid, rsj.PlanarField(frequency=f), cfg)

    forward = float(jax.jit(speed)(4.0))
    value, _ = jax.jit(jax.value_and_grad(speed))(4.0)
    # Three programs, the same iterations: the residuals about the stop (1.7e-6, then 1.1e-9,
    # against tol 1e-8) are far from tol, so rounding cannot move the stop, and they differ by
    # rounding through the periods alone: measured 9.5e-14 and 1.3e-13 (AVX2 3.1e-13, 8.5e-14,
    # which 1e-12 left a factor 3 from failing). A mismatch of one iterate: 3.5e-8.
    assert abs(float(value) / forward - 1) < 1e-10
    res = rsj.simulate(rsj.Robot(), fluid, rsj.PlanarField(frequency=4.0), cfg)
    assert float(res.mean_speed) == pytest.approx(forward, rel=1e-10)
    assert 0 < float(res.orbit_residual) <= cfg.steady_state.tol


@pytest.mark.parametrize("mode,tail_model", [("planar", "small_deflection"),
                                             ("helical", "rod")])
def test_a_coarse_start_reaches_the_same_orbit_in_fewer_periods(mode, tail_model):
    """`PeriodicOrbit.coarse`: the warm-up and a first solve at a quarter of the steps only
    choose the start; the orbit is the configured scheme's, the same as without the coarse
    stage to the solve's tolerance, and at slow alignment (5 Pa s, 4 Hz) its solve at the
    configured steps takes fewer periods than after the full-resolution warm-up."""
    robot, fluid, field = _case(mode, 5.0, 4.0)
    base = dict(BASE, steps_per_cycle=128, shapes_per_cycle=32, tail_model=tail_model,
                n_transient=8)
    runs = [rsj.simulate(robot, fluid, field, rsj.SimConfig(
        **base, steady_state=rsj.PeriodicOrbit(tol=1e-11, coarse=c))) for c in (1, 4)]
    assert [r.status_name for r in runs] == ["ok", "ok"]
    assert float(runs[1].orbit_residual) <= 1e-11
    # Each orbit within tol A of the scheme's (A <= 23 planar, 27 helical here, error_check):
    # 2 x 1e-11 x 27 = 5.4e-10 apart, scaled units; the speed S_U ~ 6 (planar), 2.4 (helical)
    # times that: 2.8e-9. Measured 9.4e-12, 1.8e-14 (AVX2 9.8e-12, 1.1e-14).
    np.testing.assert_allclose(float(runs[1].mean_speed), float(runs[0].mean_speed),
                               rtol=5e-9)
    # The lab-frame geometry (the body frame may come back rolled about the head axis, the
    # symmetry the orbit is taken modulo): ~1.5 x 5.4e-10 tail lengths (measured 9e-12 and
    # 1e-13 L, AVX2 the same).
    np.testing.assert_allclose(np.asarray(runs[1].tail_lab()), np.asarray(runs[0].tail_lab()),
                               rtol=0, atol=1e-9 * float(robot.tail_length))
    assert int(runs[1].orbit_iterations) < int(runs[0].orbit_iterations)


def test_a_coarse_stage_that_fails_falls_back_to_the_full_warm_up():
    """Where the coarse stage ends non-finite (here a coarse step that returns NaN), the solve
    at the configured steps starts from rest with the whole warm-up as plain iterations, and
    reaches the orbit the run has without a coarse stage."""
    robot, fluid, field = _case("planar", 1.0, 1.0)
    cfg = rsj.SimConfig(**dict(BASE, steps_per_cycle=128, shapes_per_cycle=32),
                        accuracy=None)
    theta = (robot, fluid, field)

    def broken(th, c):
        good = tail_setup(*th, c, jnp.float64)[2]
        return lambda st, k: jax.tree_util.tree_map(lambda a: a * jnp.nan, good(st, k))

    rest = initial_state(field, cfg.n_nodes - 1, jnp.float64)
    start, plain = jax.jit(lambda: coarse_start(broken, theta, rest, cfg, 32, 3))()
    assert int(plain) == 3
    np.testing.assert_array_equal(np.asarray(start.phi), np.asarray(rest.phi))
    np.testing.assert_array_equal(np.asarray(start.rot), np.asarray(rest.rot))
    # The warm-up inside the solve: the same orbit as after the warm-up's own loop.
    make = lambda th: tail_setup(*th, cfg, jnp.float64)[2]  # noqa: E731
    orbit = rsj.PeriodicOrbit(tol=1e-11)
    inside = _periodic.solve_orbit(make, theta, rest, 128, 32, orbit, plain=3)
    assert 0 < int(inside[2].iterations) < 60 and float(inside[2].residual) <= 1e-11
    warm, _ = warm_up(make(theta), rest, 3, 32, 4)
    outside = _periodic.solve_orbit(make, theta, warm, 128, 32, orbit)
    # (modulo the roll about the head axis: the body-frame shape's size per link, rad) Both
    # within tol A of the orbit (A <= 1.4 here): 3e-11 apart; measured 6.3e-12 (AVX2 7.8e-14).
    np.testing.assert_allclose(np.linalg.norm(inside[0].phi, axis=-1),
                               np.linalg.norm(outside[0].phi, axis=-1), rtol=0, atol=1e-9)


def test_one_compiled_program_serves_every_warmup_length():
    # The warm-up is a loop whose length is an argument, not a compile key: runs that differ
    # only in it share one program, and each reports its own warm-up and its own time.
    robot, fluid, field = _case("planar", 1.0, 1.0)
    before = _run_program._cache_size()
    r4 = rsj.simulate(robot, fluid, field, rsj.SimConfig(**BASE, n_transient=4))
    r8 = rsj.simulate(robot, fluid, field, rsj.SimConfig(**BASE, n_transient=8))
    assert _run_program._cache_size() - before <= 1
    assert (r4.n_transient, r8.n_transient) == (4, 8)
    period = 1.0 / float(field.frequency)
    for r, n in ((r4, 4), (r8, 8)):  # (periods x the period: exact to an ulp; measured 0)
        assert float(r.transient_time) == pytest.approx((n + int(r.orbit_iterations)) * period)
    # The same orbit from either warm-up: each solve stops below 1e-8 of residual, within
    # 1e-8 A of the orbit (A <= 1.4 here), the speed S_U ~ 6 times that: 2 x 1e-8 x 1.4 x 6 =
    # 1.7e-7, which 1e-7 did not allow. Measured 5.2e-8 (AVX2 the same).
    np.testing.assert_allclose(float(r8.mean_speed), float(r4.mean_speed), rtol=2e-7)


def test_unconverged_orbit_is_a_status_not_a_number():
    robot, fluid, field = _case("planar", 5.0, 4.0)
    # Without the long-transient fallback (which settles it: test_status.py).
    cfg = rsj.SimConfig(**BASE, steady_state=rsj.PeriodicOrbit(max_iterations=2, fallback=False))
    u, status = rsj.mean_speed(robot, fluid, field, cfg, throw=False)
    assert int(status) == rsj.Status.not_converged and np.isnan(float(u))
    with pytest.raises(rsj.SimulationError, match="not_converged"):
        rsj.mean_speed(robot, fluid, field, cfg)


def test_a_field_gradient_is_not_periodic():
    """With a field gradient the forces depend on the position: the engine says so."""
    robot, fluid, _ = _case("planar", 1.0, 1.0)
    field = rsj.PlanarField(gradient=jnp.eye(3) * 1e-3)
    out = plain_run(robot, fluid, field, rsj.SimConfig(**BASE), 4, full=False)
    assert int(out.status) == rsj.Status.not_converged


def test_float32_orbit_matches_float64():
    robot, fluid, field = _case("helical", 1.0, 1.0)
    cfg = rsj.SimConfig(**BASE, n_transient=4)
    u64 = float(rsj.mean_speed(robot, fluid, field, cfg))
    to32 = functools.partial(as_dtype, dtype=jnp.float32)
    u32 = rsj.mean_speed(to32(robot), to32(fluid), to32(field), cfg)
    assert u32.dtype == jnp.float32
    # float32 stops at its floor 3e-4 (FLOAT32_FLOOR), within A (<= 1.5 here) of it, the
    # speed S_U (~2.4, helical) times that: 1.1e-3. Measured 3.6e-4, amplitude 1.9e-4 (AVX2
    # the same).
    assert abs(float(u32) / u64 - 1) < 2e-3
    # The whole Result too (its wave fit kept float32 inputs' precision), in this float64
    # session.
    r64 = rsj.simulate(robot, fluid, field, cfg)
    r32 = rsj.simulate(to32(robot), to32(fluid), to32(field), cfg)
    assert r32.mean_speed.dtype == r32.wave_amplitude.dtype == jnp.float32
    assert abs(float(r32.wave_amplitude) / float(r64.wave_amplitude) - 1) < 2e-3
    # No error check by default (`PeriodicOrbit.error_check`); checked, float32 is judged
    # on its own limit (`error_limit`), above its rounding floor's bound.
    assert np.isnan(float(r32.orbit_error)) and np.isnan(float(r64.orbit_error))
    checked = rsj.SimConfig(**BASE, n_transient=4,
                            steady_state=rsj.PeriodicOrbit(error_check=True))
    c32 = rsj.simulate(to32(robot), to32(fluid), to32(field), checked)
    bound = float(c32.orbit_error)
    limit = rsj.PeriodicOrbit().error_limit(jnp.float32)
    assert c32.status_name == "ok" and _periodic.FLOAT32_FLOOR <= bound <= limit, (bound, limit)
    assert rsj.PeriodicOrbit().error_limit(jnp.float64) < limit


@pytest.mark.nightly  # CI's sibling: test_float32_orbit_matches_float64 (a checked run)
def test_float32_error_check_flags_the_stiff_fast_corner_and_passes_a_slow_point():
    """float32 stops at its rounding floor. At the SPEC box's stiff, long tail in 20 Pa s at
    100 Hz (relaxation ~1e4 periods) that leaves its ok far from the periodic state, and
    the checked run says `inaccurate`; at a slowly aligning point of the paper's robot
    (helical 10 Pa s, 8 Hz) it stays ok, within 1 % of float64: the floor's rounding,
    amplified by the slow mode (its bound ~3e-2 against the floor 3e-4), differs between
    compiled programs (measured 0.27 % in experiments/float32_box.py, 0.79 % here)."""
    cfg = rsj.SimConfig(accuracy=None, steady_state=rsj.PeriodicOrbit(error_check=True))
    to32 = functools.partial(as_dtype, dtype=jnp.float32)
    corner = (rsj.Robot(youngs_modulus=1e10, tail_length=1000e-6), rsj.Fluid(viscosity=20.0),
              rsj.HelicalField(frequency=100.0))
    r = rsj.simulate(*map(to32, corner), cfg, throw=False)
    assert r.status_name == "inaccurate", (r.status_name, float(r.orbit_error))
    slow = (rsj.Robot(), rsj.Fluid(viscosity=10.0), rsj.HelicalField(frequency=8.0))
    r32 = rsj.simulate(*map(to32, slow), cfg)
    r64 = rsj.simulate(*slow, rsj.SimConfig(accuracy=None))
    assert r32.status_name == "ok"
    assert abs(float(r32.mean_speed) / float(r64.mean_speed) - 1) < 1e-2
