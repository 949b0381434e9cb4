"""The rod's nonlocal step (`SimConfig(hydrodynamics="nonlocal")`): the exact Stokeslet segment
integrals, a positive dissipation, the instantaneous resistance against the surface-and-line
solve of `stroke_speed` (itself checked against an independent numpy solve in
tests/test_nonlocal.py), and a simulated stroke that `stroke_speed` swims at the same speed."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import tail_point_rates

import robosperm_jax as rsj
from robosperm_jax._hydrodynamics import stokeslets as _nonlocal
from robosperm_jax._simulate import tail_setup
from robosperm_jax._stroke import time_derivative_matrix
from robosperm_jax._tails import beam as _beam
from robosperm_jax._tails import rod as _rod

ROBOT = rsj.Robot()
FLUID = rsj.Fluid(viscosity=1.0)
nonlocal_resistance = jax.jit(_rod.nonlocal_resistance)  # one compile per shape, not per op
link_mobility = jax.jit(_nonlocal.link_mobility, static_argnums=2)
EPS = np.finfo(np.float64).eps


def setup(n_nodes, head_points=200, field=None):
    config = rsj.SimConfig(tail_model="rod", n_nodes=n_nodes,
                           hydrodynamics=rsj.Nonlocal(head_points=head_points))
    s, _, _ = tail_setup(ROBOT, FLUID, field or rsj.PlanarField(), config, jnp.float64)
    return s


def wave(n_nodes, amplitude=0.6):
    q = (np.arange(n_nodes - 1) + 0.5) / (n_nodes - 1)
    return jnp.asarray(np.stack([amplitude * np.sin(2 * np.pi * q) * q,
                                 0.3 * amplitude * q**2], axis=1))


def test_the_segment_integral_is_the_line_integral():
    # Closed form against a 400-point Gauss-Legendre rule of the kernel itself, far, near (at
    # a tenth of the blob from the line), at the segment's own midpoint, and behind its start
    # and beyond its end (the logarithm's two forms, u >= 0 and u < 0, at both ends).
    rng = np.random.default_rng(0)
    nodes_, weights = np.polynomial.legendre.leggauss(400)
    eps = 0.01
    for x in ([0.3, 0.2, -0.1], [0.05, 0.001, 0.0], [0.05, 0.0, 0.0], [-0.04, 0.01, 0.0],
              [0.13, -0.005, 0.002]):
        start, tangent, length = np.zeros(3), np.array([1.0, 0.0, 0.0]), 0.1
        rot = np.linalg.qr(rng.normal(size=(3, 3)))[0]  # any orientation
        x, start, tangent = rot @ np.array(x), rot @ start, rot @ tangent
        sigma = 0.5 * length * (nodes_ + 1)
        points = start + sigma[:, None] * tangent
        kernel = np.asarray(_nonlocal.stokeslet_matrix(jnp.asarray(x[None]),
                                                       jnp.asarray(points), eps))
        quad = (kernel.reshape(3, -1, 3) * (0.5 * length * weights)[None, :, None]).sum(1)
        exact = np.asarray(_nonlocal.segment_stokeslet(jnp.asarray(x), jnp.asarray(start),
                                                       jnp.asarray(tangent), length, eps))
        # Gauss's own error is ~rho^-800 < 1e-60 (the kernel's poles >= eps = 0.2 half-lengths
        # off the segment: rho = 1.22; 200 points agree with 800 to 15 eps), so both sides are
        # rounding: 400 terms summed, <= ~n eps of the largest; 4 n eps = 3.6e-13 of it allowed
        # (1e-9 before). Measured <= 73 eps.
        np.testing.assert_allclose(exact, quad, rtol=0,
                                   atol=4 * len(weights) * EPS * np.abs(quad).max())


def test_the_dissipation_is_positive_and_the_head_reduction_sound():
    s = setup(16, head_points=100)
    rng = np.random.default_rng(1)
    for amplitude in (0.0, 0.6, 1.5):
        full, on_tail, _, _ = nonlocal_resistance(s, wave(16, amplitude))
        full = np.asarray(full)
        # Symmetric in exact arithmetic; its entries sum ~3 M = 45 link terms, in a different
        # order at (i, j) than at (j, i): ~45 eps of the largest entry. 1e-12 (4500 eps) kept;
        # measured 0.2 eps.
        np.testing.assert_allclose(full, full.T, rtol=0, atol=1e-12 * np.abs(full).max())
        assert np.linalg.eigvalsh(full).min() > 0  # measured >= 1.4e-5 of the largest (cond <= 7e4)
        for _ in range(3):
            xi = rng.normal(size=full.shape[0])
            assert xi @ full @ xi > 0
        # The force on the tail of a rigid translation opposes it.
        assert float(on_tail[0, -6]) < 0
    # The head's rigid modes: their resistance is the surface solve's, SPD.
    assert np.linalg.eigvalsh(np.asarray(s.prepared.resistance)).min() > 0


def stroke_model(shape, rates):
    """`stroke_speed`'s surface-and-line resistance (6, 6) and load (6,) of one tail shape
    (N, 3) m with node rates (N, 3) m/s at 1 Hz, in the step's units (unit viscosity and
    period, tail lengths)."""
    resist, load = _nonlocal.nonlocal_resistance(ROBOT, FLUID, jnp.asarray(shape)[None],
                                                 jnp.asarray(rates)[None], rsj.Nonlocal())
    units = np.r_[np.ones(3), np.full(3, ROBOT.tail_length)]
    return (np.asarray(resist[0]) / ROBOT.tail_length / np.outer(units, units),
            np.asarray(load[0]) / ROBOT.tail_length**2 / units)


def test_the_instantaneous_resistance_is_the_surface_and_line_solves():
    # The rod's step (48 links with exact segments, the head in its rigid modes at 200
    # points) against `stroke_speed`'s discretisation (400 surface points with the full head
    # operator, 256 links on the tail's spline): different discretisations of the same flow,
    # the default spheroidal blob. Measured on this bent tail: the translational resistance
    # within 0.07 %, the transverse rotation 0.014 % (at 24 links 0.12 % and 0.017 %; with
    # the uniform blob, whose end layers the 48 links do not resolve, 0.5 % and 1.1 %). The
    # axial rotation is left out: the stroke solve's line has no spin drag, the rod's link
    # spin term has.
    n = 48
    s = setup(n)
    psi = wave(n)
    full, _, _, _ = nonlocal_resistance(s, psi)
    m = n - 1
    ours = np.asarray(full[2 * m:, 2 * m:])
    shape = _rod.nodes(psi) * ROBOT.tail_length
    reference, _ = stroke_model(shape, np.zeros(shape.shape))
    ratio = np.diag(ours) / np.diag(reference) - 1
    assert np.all(np.abs(ratio[:3]) < 2e-3)
    assert np.all(np.abs(ratio[4:]) < 5e-4)
    # ... and the RFT step is not that: 15-30 % apart here.
    s_rft, _, _ = tail_setup(ROBOT, FLUID, rsj.PlanarField(),
                             rsj.SimConfig(tail_model="rod", n_nodes=n), jnp.float64)
    r_rft, _, _ = jax.jit(_rod.resistance)(s_rft, psi)
    rft = np.asarray(r_rft[2 * m:, 2 * m:] + _rod.head_resistance_matrix(s_rft))
    assert np.all(np.abs(np.diag(rft)[:3] / np.diag(reference)[:3] - 1) > 0.1)


def beam_setup(n_nodes, head_points=200):
    config = rsj.SimConfig(n_nodes=n_nodes, hydrodynamics=rsj.Nonlocal(head_points=head_points))
    s, grid, _ = tail_setup(ROBOT, FLUID, rsj.PlanarField(), config, jnp.float64)
    return s, grid


beam_resistance = jax.jit(_beam.nonlocal_resistance)


def test_the_beams_nonlocal_drag_is_the_surface_and_line_solves():
    # The beam's nonlocal step (the chords between its graph's nodes, `_model.
    # nonlocal_resistance`) against `stroke_speed`'s discretisation of the same shape and
    # deformation rate (the head's full surface operator at 400 points, 256 links on the
    # nodes' spline), the default spheroidal blob: the rigid block's diagonal, and the load of
    # the deformation rate. Measured at 24 / 48 / 96 nodes: the diagonal within 1.7 / 0.43 /
    # 0.13 %, the load within 0.087 / 0.023 / 0.009 % of its largest component: second
    # order (with the uniform blob 2.1 / 1.0 % and 2.6 / 1.5 % at 24 / 48, first order).
    errors = []
    for n in (24, 48):
        s, grid = beam_setup(n)
        q = np.asarray(grid.q[1:])
        phi = jnp.asarray(np.stack([0.2 * np.sin(2 * np.pi * q) * q, 0.06 * q**2], 1))
        rate = np.stack([q**3, 0.3 * q**2], 1)  # per period, tail lengths
        full, on_tail = beam_resistance(s, grid, phi)
        full = np.asarray(full)
        # As the rod's above: sums of ~3 M (<= 141) chord terms, ordered otherwise at (j, i):
        # <= ~141 eps of the largest entry; 1e-12 (4500 eps) kept. Measured 0.3 eps.
        np.testing.assert_allclose(full, full.T, rtol=0, atol=1e-12 * np.abs(full).max())
        assert np.linalg.eigvalsh(full).min() > 0  # the dissipation of every motion (cond 5e4)
        m = n - 1
        load = -full[2 * m:, :2 * m] @ rate.T.reshape(-1)
        shape = _beam.geometry(grid, phi).p * ROBOT.tail_length
        rates = np.zeros((n, 3))
        rates[1:, 1:] = rate * ROBOT.tail_length  # m/s at 1 Hz
        reference, ref_load = stroke_model(shape, rates)
        diag = np.abs(np.diag(full[2 * m:, 2 * m:]) / np.diag(reference) - 1).max()
        errors.append((diag, np.abs(load - ref_load).max() / np.abs(ref_load).max()))
        # The fluid's force on the tail of a rigid translation opposes it.
        assert float(on_tail[0, -6]) < 0
    errors = np.array(errors)
    assert np.all(errors[1] < [0.008, 5e-4]), errors
    assert np.all(errors[1] < 0.4 * errors[0]), errors  # second order, nearly


@pytest.mark.nightly  # CI's sibling: the beam's drag and load above
def test_the_nonlocal_beam_is_the_nonlocal_rod_at_small_angles():
    # At a 0.05 rad sweep both tail models are the same filament (O(angle^2) apart, as under
    # RFT, tests/test_rod.py), and under nonlocal forces they are the same flow: the same
    # Stokeslet links, the rod's and the beam's chords. Measured 0.15 % apart at 16 nodes and
    # 0.04 % at 24, where their discretisations converge together (both 14 % faster than
    # under RFT, whose two models are 0.06 % apart; the default spheroidal blob, and the same
    # with the uniform one).
    field = rsj.PlanarField(sweep=0.05)
    beam, rod = (float(rsj.mean_speed(ROBOT, FLUID, field, rsj.SimConfig(
        tail_model=tail_model, n_nodes=16, hydrodynamics="nonlocal")))
        for tail_model in ("small_deflection", "rod"))
    assert beam > 0
    assert abs(beam / rod - 1) < 5e-3


def test_a_nonlocal_config_is_checked():
    with pytest.raises(ValueError, match="banded"):
        rsj.SimConfig(hydrodynamics="nonlocal", solver="banded")
    with pytest.raises(ValueError, match="hydrodynamics"):
        rsj.SimConfig(tail_model="rod", hydrodynamics="stokes")
    config = rsj.SimConfig(tail_model="rod", hydrodynamics="nonlocal")
    # Its error control is asked for: "auto" is none, a number turns it on (`hydrodynamics`).
    assert config.accuracy_target is None and config.hydro == rsj.Nonlocal()
    assert rsj.SimConfig(tail_model="rod", hydrodynamics="nonlocal",
                         accuracy=0.01).accuracy_target == 0.01


@pytest.mark.nightly  # CI's siblings: the instantaneous resistance and dissipation above
@pytest.mark.parametrize("tail_model", ["small_deflection", "rod"])
def test_a_simulated_nonlocal_stroke_swims_at_its_own_speed(tail_model):
    # The periodic state of the nonlocal step, swum again by `stroke_speed`'s surface-and-line
    # solve, the default spheroidal blob: measured 0.50 / 0.48 % apart at 24 nodes (planar /
    # helical) for the rod, 0.58 / 0.58 % for the beam. And the nonlocal robot is faster
    # than the RFT one at 1 Pa s, 1 Hz: the rod 14 / 14 %, the beam 16 / 18 %.
    for field in (rsj.PlanarField(), rsj.HelicalField()):
        config = rsj.SimConfig(tail_model=tail_model, hydrodynamics="nonlocal")
        res = rsj.simulate(ROBOT, FLUID, field, config)
        assert res.status_name == "ok"
        stroke = rsj.stroke_speed(ROBOT, FLUID, res.time, res.tail_shape, res.orientation,
                                  hydrodynamics="nonlocal")
        assert abs(float(res.mean_speed) / float(stroke.mean_speed) - 1) < 0.01
        rft = rsj.simulate(ROBOT, FLUID, field, rsj.SimConfig(tail_model=tail_model))
        assert float(res.mean_speed) / float(rft.mean_speed) > 1.08


def _held_force(result, k):
    """The fluid's mean force along the heading on the held robot of a `TetheredResult`, by
    `stroke_speed`'s surface-and-line solve of its first period (k + 1 samples): with the
    junction pinned (V = 0) the force is the stroke's own load minus the drag of the head's
    rotation about the pin, F = load - R_FOmega Omega (body frame)."""
    times, shapes, rot = (np.asarray(a)[:k + 1] for a in (result.time, result.tail_shape,
                                                            result.orientation))
    deriv = time_derivative_matrix(k + 1) / (times[1] - times[0])
    rates = np.einsum("st,tnk->snk", deriv, shapes)
    resist, load = _nonlocal.nonlocal_resistance(ROBOT, FLUID, jnp.asarray(shapes),
                                                 jnp.asarray(rates), rsj.Nonlocal())
    skew = np.einsum("sji,sjk->sik", rot, np.einsum("st,tij->sij", deriv, rot))  # [Omega]x
    omega = 0.5 * np.stack([skew[:, 2, 1] - skew[:, 1, 2], skew[:, 0, 2] - skew[:, 2, 0],
                            skew[:, 1, 0] - skew[:, 0, 1]], axis=1)
    force = np.asarray(load)[:, :3] - np.einsum("sab,sb->sa", np.asarray(resist)[:, :3, 3:],
                                                omega)
    along = np.einsum("sab,sb->sa", rot, force) @ np.asarray(result.heading)
    weights = np.r_[0.5, np.ones(k - 1), 0.5] / k  # the periodic trapezoid
    return float(weights @ along)


# CI's siblings: the beam's drag and load above, and the RFT held robots (test_tethered.py).
@pytest.mark.nightly
@pytest.mark.parametrize("mode, tail_model", [
    ("planar", "small_deflection"), ("planar", "rod"), ("helical", "rod")])
def test_a_held_nonlocal_robot_pushes_with_the_stroke_models_force(mode, tail_model):
    # `tethered` with the nonlocal step: its mean thrust (the holder's load) against the
    # force `stroke_speed`'s discretisation (the head's full surface operator at 400 points,
    # 256 links on the tail's spline) finds for the same held stroke, the default spheroidal
    # blob. Measured at 16 nodes (the head at 200 points): the rod 0.84 % apart planar, 0.77 %
    # helical, the beam (its chords) 1.0 % planar (with the uniform blob 1.5, 1.4 and 1.7 %).
    field = rsj.PlanarField() if mode == "planar" else rsj.HelicalField()
    config = rsj.SimConfig(tail_model=tail_model, n_nodes=16, hydrodynamics=rsj.Nonlocal(200))
    held = rsj.tethered(ROBOT, FLUID, field, config)
    assert rsj.Status(int(held.status)) is rsj.Status.ok
    thrust = float(held.mean_thrust)
    assert abs(thrust / _held_force(held, config.shapes_per_cycle) - 1) < 0.02
    # The head shields: the tail's flow pulls the held head back, so the whole robot pushes
    # less than its tail (the rod 8.9 % planar, 9.4 % helical; the beam 7.5 %). Under RFT the
    # pinned head, turning about the pin, adds almost nothing (the rod 1e-4, the beam 7e-4),
    # and the RFT robot pushes harder than the nonlocal one (the rod 6.6 % planar, 6.8 %
    # helical, the beam 3.0 %; with the uniform blob 9.5 % and 6.3 %).
    assert 0.05 < 1 - thrust / float(held.tail_thrust) < 0.15
    rft = rsj.tethered(ROBOT, FLUID, field, rsj.SimConfig(tail_model=tail_model, n_nodes=16,
                                                          accuracy=None))
    assert abs(float(rft.mean_thrust) / float(rft.tail_thrust) - 1) < 2e-3
    assert float(rft.mean_thrust) / thrust - 1 > 0.015


@pytest.mark.nightly
@pytest.mark.parametrize("tail_model", ["small_deflection", "rod"])
def test_the_nonlocal_speed_has_the_finite_difference_gradient(tail_model):
    # The implicit (periodic-orbit) gradient through the nonlocal step, in the frequency.
    config = rsj.SimConfig(tail_model=tail_model, n_nodes=16, steps_per_cycle=64, n_transient=10,
                           hydrodynamics=rsj.Nonlocal(head_points=100))

    def speed(f):
        return rsj.mean_speed(ROBOT, FLUID, rsj.PlanarField(frequency=f), config)

    grad = float(jax.grad(speed)(1.0))
    h = 1e-4
    fd = (float(speed(1.0 + h)) - float(speed(1.0 - h))) / (2 * h)
    assert abs(grad / fd - 1) < 1e-4


@pytest.mark.nightly
@pytest.mark.parametrize("tail_model", ["small_deflection", "rod"])
def test_the_nonlocal_step_vmaps_and_runs_in_float32(tail_model):
    config = rsj.SimConfig(tail_model=tail_model, n_nodes=16, steps_per_cycle=64, n_transient=10,
                           hydrodynamics=rsj.Nonlocal(head_points=100))
    fluids = jax.vmap(lambda mu: dataclasses.replace(FLUID, viscosity=mu))(
        jnp.array([1.0, 5.0]))
    batched = jax.vmap(lambda fl: rsj.mean_speed(ROBOT, fl, rsj.PlanarField(), config))(fluids)
    single = [float(rsj.mean_speed(ROBOT, rsj.Fluid(viscosity=mu), rsj.PlanarField(), config))
              for mu in (1.0, 5.0)]
    # Each solve stops at an orbit residual <= tol = 1e-8, its speed then within ~10 tol of the
    # orbit's (measured against tol 1e-11: the beam 1.8e-8 / 3.5e-8 at 1 / 5 Pa s, the rod
    # 6e-10). While batched and single solves take the same iterations they agree to rounding
    # (measured 8e-12 beam, 3e-14 rod), but one stopping test flipped by rounding leaves them
    # the solver's error apart: 1e-7 (1e-8 before).
    np.testing.assert_allclose(np.asarray(batched), single, rtol=1e-7)
    f32 = jnp.float32
    low = rsj.mean_speed(*(jax.tree_util.tree_map(lambda x: jnp.asarray(x, f32), m)
                           for m in (ROBOT, FLUID, rsj.PlanarField())), config)
    assert low.dtype == f32
    # As the RFT step (tests/test_physics.py): float32 rounding moves the speed by ~1e-4 to
    # ~1e-3; the head's surface solve is done once, in the run's precision.
    assert abs(float(low) / single[0] - 1) < 2e-3


def test_the_head_in_its_rigid_modes_is_close_to_the_full_surface_solve():
    # The step's head reduction (the surface forces restricted to the lone head's six rigid-
    # mode distributions T, `_hydrodynamics.stokeslets` module comment) against the full surface
    # operator, on
    # the same points and the same Stokeslet tail: the swimming velocity of one instant of a
    # bent tail's stroke. Measured 0.09 % apart here (0.12 % with the uniform blob, which
    # also gave 0.3 % on the mean speeds of the paper's robot's simulated strokes, planar and
    # helical, and 10 % off with the head-tail coupling dropped, k = 0).
    method = rsj.Nonlocal(head_points=150, tail_points=96)
    q = np.linspace(0, 1, 16)
    shape = np.stack([-q, 0.15 * np.sin(2 * np.pi * q) * q, 0.05 * q**2], 1) * 300e-6
    rate = np.stack([0 * q, 0.15 * np.cos(2 * np.pi * q) * q, 0 * q], 1) * 300e-6 * 2 * np.pi
    full, load = _nonlocal.nonlocal_resistance(ROBOT, FLUID, jnp.asarray(shape[None]),
                                               jnp.asarray(rate[None]), method)
    v_full = np.linalg.solve(np.asarray(full[0]), np.asarray(load[0]))
    # The reduced solve, from the same blocks: A^-1 replaced by T R_h^-1 T^T.
    modes = eqx.filter_jit(_nonlocal.head_modes)(ROBOT, jnp.float64, method.head_points)
    m, points = eqx.filter_jit(_nonlocal.robot_mobility)(ROBOT, FLUID, jnp.asarray(shape), method)
    m = np.asarray(m) * ROBOT.tail_length  # unit viscosity, tail lengths
    nh = method.head_points
    b, c = m[:3 * nh, 3 * nh:], m[3 * nh:, 3 * nh:]
    t = np.asarray(modes.tractions).reshape(-1, 6)
    r_h = np.asarray(modes.resistance)
    k = b.T @ t  # the head's mode flows at the tail's points
    rigid = np.asarray(jax.jit(_nonlocal.rigid_modes)(jnp.asarray(points[nh:]) / ROBOT.tail_length))
    u_def = tail_point_rates(shape, rate, method).ravel() / ROBOT.tail_length  # per second
    schur = c - k @ np.linalg.solve(r_h, k.T)
    w = rigid - k
    resist = w.T @ np.linalg.solve(schur, w) + r_h
    drive = -w.T @ np.linalg.solve(schur, u_def)
    v_reduced = np.linalg.solve(resist, drive)
    v_reduced[:3] *= ROBOT.tail_length  # m/s
    scale = np.abs(v_full[:3]).max()
    np.testing.assert_allclose(v_reduced[:3], v_full[:3], rtol=0, atol=5e-3 * scale)


def straight_rod_drag(n_links, johnson=False, profile="uniform"):
    """(tangential, normal) drag per unit viscosity and length of the straight tail alone,
    with the step's links (`link_mobility`, the blob's `profile`) or, `johnson`, Johnson's
    slender-body theory on the same links (the self term its local operator over a link,
    (I + tt) 2 ln(h / r) + I - 3 tt, the others singular Stokeslet segments)."""
    q = np.linspace(0.0, 1.0, n_links + 1)
    nodes_ = jnp.asarray(np.stack([-q, 0 * q, 0 * q], axis=1))
    eps = float(_nonlocal.tail_blob(ROBOT) / ROBOT.tail_length)
    g, _ = link_mobility(nodes_, 1e-9 if johnson else eps, profile)
    g = np.array(g)  # per unit link force
    h = 1.0 / n_links
    if johnson:
        r = ROBOT.tail_radius / ROBOT.tail_length
        tt = np.diag([1.0, 0.0, 0.0])
        local = ((np.eye(3) + tt) * 2 * np.log(h / r) + np.eye(3) - 3 * tt) / (8 * np.pi)
        for j in range(n_links):
            g[3 * j:3 * j + 3, 3 * j:3 * j + 3] = local / h
    rigid = np.tile(np.eye(3), (n_links, 1))
    resist = rigid.T @ np.linalg.solve(g, rigid)
    return resist[0, 0], resist[1, 1]


def test_the_links_are_johnsons_slender_body_theory_at_the_default_resolution():
    # With links longer than the blob (h = 13 um against sqrt(e) r = 2.5 um at 24 nodes) the
    # exact segments are Johnson's slender-body theory on the same links (measured 0.1 % apart
    # at 23 links, 0.4 % at 47). Refined below the blob they resolve the regularized line's
    # end layers instead, whose drag keeps growing (tangential: measured +0.5 % from 23 to 47
    # links, then +0.4, +0.3, +0.3, +0.3 % per halving of h up to 767 links); Johnson's
    # operator there is no longer positive definite (below h ~ e r). So the links' length is
    # part of the model: the default sits where the two theories agree.
    for links, tol in ((23, 0.003), (47, 0.006)):
        ours, theirs = straight_rod_drag(links), straight_rod_drag(links, johnson=True)
        np.testing.assert_allclose(ours, theirs, rtol=tol)
    series = np.array([straight_rod_drag(n) for n in (47, 95, 191)])
    assert np.all(np.diff(series, axis=0) > 0)  # the line's drag grows with refinement


def test_a_spheroidal_blob_gives_a_drag_that_converges_to_rfts_coefficients():
    # On the spheroidal profile (Nonlocal.tail_profile) the local term of the regularized
    # line is the same all along the tail, so nothing is left to resolve at the ends: the
    # straight tail's drag moves by 2e-5 per halving of the links (measured, 23 to 383
    # links), against 0.3-0.5 % with the uniform blob, and equals the paper's RFT
    # coefficients (Eq 5: the uniform filament's mean local term) within 0.015 %.
    r = ROBOT.tail_radius / ROBOT.tail_length
    rft = np.array([2 * np.pi / (np.log(1 / r) - 0.807), 4 * np.pi / (np.log(1 / r) + 0.193)])
    series = np.array([straight_rod_drag(n, profile="spheroidal") for n in (23, 47, 95)])
    assert np.all(np.abs(np.diff(series, axis=0) / series[:-1]) < 1e-4), series
    np.testing.assert_allclose(series, np.broadcast_to(rft, series.shape), rtol=5e-4)
    uniform = np.array([straight_rod_drag(n) for n in (47, 95)])
    assert np.all(np.diff(uniform, axis=0) / uniform[0] > 2e-3)
    with pytest.raises(ValueError, match="tail_profile"):
        rsj.Nonlocal(tail_profile="ellipsoidal")


@pytest.mark.nightly  # CI's sibling: the straight tail's drag above
def test_a_spheroidal_blob_makes_the_speed_converge():
    # The paper's robot, rod, 1 Pa s, 1 Hz, planar: measured 14.145 / 14.136 / 14.137 um/s at
    # 24 / 48 / 96 nodes on the spheroidal profile (24 nodes 0.06 % from 96), against
    # 14.031 / 13.931 / 13.861 with the uniform blob (1.2 %).
    speeds = {}
    for profile in ("uniform", "spheroidal"):
        for n in (24, 48):
            config = rsj.SimConfig(tail_model="rod", n_nodes=n,
                                   hydrodynamics=rsj.Nonlocal(tail_profile=profile))
            speeds[profile, n] = float(rsj.mean_speed(ROBOT, FLUID, rsj.PlanarField(), config))
    assert abs(speeds["spheroidal", 24] / speeds["spheroidal", 48] - 1) < 1.5e-3, speeds
    assert abs(speeds["uniform", 24] / speeds["uniform", 48] - 1) > 4e-3, speeds


@pytest.mark.nightly  # CI's sibling: the RFT rod's (tests/test_rod.py), same step otherwise
def test_the_nonlocal_step_keeps_the_symmetries_and_the_scallop_theorem():
    # Half a period's time shift of the planar field, and the mirrored helical field, swim at
    # the same speed up to the head's surface discretisation: its golden-angle points are not
    # mirror symmetric. Measured: the planar shift 7.5e-6 relative at 100 head points, 3e-9 at
    # 400; the helical mirror 4e-4 and 2e-5 (the RFT step keeps both to 1e-9). A tail too
    # stiff to bend (1e6 times the paper's modulus) barely swims.
    from helpers import Mirrored, TimeShifted, speed

    fluid = rsj.Fluid(viscosity=1.0, gravity=0.0)
    planar, helical = rsj.PlanarField(), rsj.HelicalField()
    broken = {}
    for head_points in (100, 400):
        config = rsj.SimConfig(n_nodes=16, steps_per_cycle=128, shapes_per_cycle=32,
                               n_cycles=2, n_transient=3, tail_model="rod",
                               hydrodynamics=rsj.Nonlocal(head_points=head_points))
        u0 = speed(ROBOT, fluid, planar, config)
        h0 = speed(ROBOT, fluid, helical, config)
        broken[head_points] = (abs(speed(ROBOT, fluid, TimeShifted(planar, 0.5), config) / u0
                                   - 1),
                               abs(speed(ROBOT, fluid, Mirrored(helical), config) / h0 - 1))
    assert broken[400][0] < 1e-7 and broken[400][1] < 1e-4
    assert broken[400][0] < broken[100][0] / 10 and broken[400][1] < broken[100][1] / 5
    stiff = speed(rsj.Robot(youngs_modulus=0.58e9 * 1e6), fluid, planar, config)
    assert u0 > 1e-7
    assert abs(stiff) * 1000 < abs(u0)
