"""The large-deflection tail: the Kirchhoff rod of `_tails.rod` against the elastica, an
independent assembly of its balance, the small-deflection model's limit, and the symmetries."""

import dataclasses
import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import COARSE, Mirrored, TimeShifted, as_dtype, rounding_tolerance, speed
from scipy.integrate import quad

import robosperm_jax as rsj
from robosperm_jax import _model
from robosperm_jax._tails import rod as _rod

GRAVITY_OFF = rsj.Fluid(viscosity=1.0, gravity=0.0)
EPS = np.finfo(np.float64).eps
ROD = rsj.SimConfig(n_nodes=16, steps_per_cycle=128, shapes_per_cycle=32, n_cycles=2,
                    n_transient=3, tail_model="rod")


def _scaled(robot=None, fluid=None, field=None, n_nodes=16):
    robot, fluid = robot or rsj.Robot(), fluid or rsj.Fluid()
    field = field or rsj.HelicalField()
    return _model.scale(robot, fluid, field), _model.Grid.make(n_nodes, jnp.float64)


def _psi_from_nodes(p):
    """Link angles (M, 2) from body-frame nodes (N, 3) in tail lengths (inverse chart)."""
    t = (p[1:] - p[:-1]) * (p.shape[0] - 1)
    lat = t[:, 1:]
    r = jnp.arctan2(jnp.linalg.norm(lat, axis=1), -t[:, 0])
    return lat * (r / jnp.sin(r))[:, None]


# ---- statics: the clamped elastica under a dead tip load -------------------------------------

def _elastica(theta0):
    """Load alpha = P L^2 / (E I) and tip position (axial, lateral) / L of a clamped elastica
    whose tip turns by theta0 under a perpendicular dead load: EI theta' = sqrt(2 P EI
    (sin theta0 - sin theta)), integrated with sin theta = sin theta0 - u^2 (no singularity)."""
    s0 = np.sin(theta0)

    def integral(f):
        def g(u):
            th = np.arcsin(s0 - u * u)
            return 2.0 * f(th) / np.cos(th)
        return quad(g, 0.0, np.sqrt(s0), epsabs=1e-14, epsrel=1e-13)[0]

    alpha = integral(lambda t: 1.0) ** 2 / 2.0  # the length L = 1 fixes the load
    scale = 1.0 / np.sqrt(2.0 * alpha)
    return alpha, scale * integral(np.cos), scale * integral(np.sin)


@functools.lru_cache
def _newton_parts(n_links):
    """Jitted gradient and Hessian of the rod's potential energy under a tip load alpha."""
    s, grid = _scaled(n_nodes=n_links + 1)

    def potential(psi, alpha):
        load = jnp.array([0.0, alpha * s.bending, 0.0])  # P in the model's force unit
        return _rod.bending_energy(s, grid, psi) - load @ _rod.nodes(psi)[-1]

    return jax.jit(jax.grad(potential)), jax.jit(jax.hessian(potential))


def _rod_static_tip(n_links, alpha):
    """The discrete rod's equilibrium under the tip load, by Newton on its potential energy."""
    grad, hess = _newton_parts(n_links)
    psi = np.zeros((n_links, 2))
    for _ in range(50):
        d = np.linalg.solve(np.asarray(hess(psi, alpha)).reshape(2 * n_links, -1),
                            -np.asarray(grad(psi, alpha)).reshape(-1))
        psi = psi + d.reshape(n_links, 2)
        if np.max(np.abs(d)) < 1e-12:
            break
    tip = np.asarray(jax.jit(_rod.nodes)(psi))[-1]
    return -float(tip[0]), float(tip[1])


@pytest.mark.parametrize("degrees", [15, 30, 45, 60])
def test_static_cantilever_matches_the_elastica(degrees):
    alpha, x, y = _elastica(np.radians(degrees))
    errors = []
    for links in (12, 23, 46):
        xr, yr = _rod_static_tip(links, alpha)
        errors.append(np.hypot(xr - x, yr - y) / np.hypot(x, y))
    # Issue 7: within 0.5 % at the default 23 links (measured 1.3e-4 at 15, 2.5e-4 at 60 deg).
    assert errors[1] < 5e-3, errors
    order = np.log2(errors[1] / errors[2]) * np.log(2) / np.log(46 / 23)
    assert order > 1.8, (errors, order)


def _points(psi, frac):
    """(M, 3) the points a fraction `frac` along every link, body frame."""
    nodes = _rod.nodes(psi)
    return nodes[:-1] + frac * (nodes[1:] - nodes[:-1])


# ---- the assembly against brute-force quadrature ---------------------------------------------

def _random_bent(key, m, size=0.6):
    return size * jax.random.normal(key, (m, 2))


def test_dissipation_matrix_matches_brute_force_quadrature():
    s, _ = _scaled()
    m = 15
    psi = _random_bent(jax.random.PRNGKey(0), m)
    r_tail, _, _ = jax.jit(_rod.resistance)(s, psi)
    gauss, gw = np.polynomial.legendre.leggauss(3)

    def power(xi):  # the tail's dissipation integral of u . K u over every link, by Gauss
        dpsi, v, om = xi[:2 * m].reshape(m, 2), xi[2 * m:2 * m + 3], xi[2 * m + 3:]
        t = _rod.tangents(psi)
        k = s.c_n * jnp.eye(3) + (s.c_t - s.c_n) * t[:, :, None] * t[:, None, :]
        total = s.spin / m * jnp.sum((t @ om) ** 2)
        for g, w in zip(gauss, gw, strict=True):
            x, xdot = jax.jvp(lambda p_, g=g: _points(p_, 0.5 * (g + 1.0)), (psi,), (dpsi,))
            u = v + jnp.cross(om, x) + xdot
            total = total + 0.5 * w / m * jnp.einsum("ia,iab,ib->", u, k, u)
        return total

    brute = 0.5 * jax.jit(jax.hessian(power))(jnp.zeros(2 * m + 6))  # power = xi^T R xi
    # Equal in exact arithmetic (3 Gauss points integrate the quadratic along straight links):
    # each entry sums 3 m = 45 products of a few O(1) factors, on both sides, so they agree to
    # ~2 x 50 eps of the largest entry; 128 eps (2.8e-14) allowed. Measured 0.9 eps.
    np.testing.assert_allclose(r_tail, brute, rtol=0, atol=128 * EPS * float(jnp.max(brute)))


def test_bending_gradient_and_hessian_are_those_of_the_energy():
    robot = rsj.Robot(stiffness_profile=(0.3, -0.2))
    s, grid = _scaled(robot=robot)
    psi = _random_bent(jax.random.PRNGKey(1), 15, 0.8)
    grad, hess = jax.jit(_rod.bending_gradient_hessian)(s, grid, psi)
    energy = jax.jit(lambda p: _rod.bending_energy(s, grid, p))
    # Hand-assembled against autodiff of the energy: each component sums two joints' terms of
    # ~20 roundings each, no larger than the largest component (169 here): 32 eps of it
    # (1.2e-12, the old absolute 1e-12, now scaled). Measured 0.4 eps of it.
    np.testing.assert_allclose(grad, jax.jit(jax.grad(energy))(psi), rtol=0,
                               atol=32 * EPS * float(jnp.max(jnp.abs(grad))))
    # The same for the Hessian's 4x4 joint blocks, ~2 x 50 roundings of the largest entry
    # (495): 128 eps of it, 2.8e-14 (1e-10 before). Measured 0.5 eps.
    np.testing.assert_allclose(hess, jax.jit(jax.hessian(energy))(psi).reshape(30, 30),
                               rtol=0, atol=128 * EPS * float(jnp.max(jnp.abs(hess))))
    # Rigid rotations of the whole tail about the head axis do not strain it: E(R psi) = E(psi)
    # for a rotation of the chart's lateral plane. Rounding: psi turned (an eps each, E ~ psi^2:
    # 2 eps), 15 positive joint energies of ~20 roundings summed: ~40 eps; 64 eps (1.4e-14)
    # allowed (1e-12 before). Measured 1 eps.
    c, sn = np.cos(0.7), np.sin(0.7)
    turned = psi @ jnp.array([[c, sn], [-sn, c]])
    np.testing.assert_allclose(energy(turned), energy(psi), rtol=64 * EPS)


# ---- the balance of every state of a run ------------------------------------------------------

def test_balance_of_every_subchain_and_of_the_whole_robot():
    """Newton-Euler, assembled independently of the virtual-power rows: the moment about node
    k of all loads on links k+1..M balances joint k's spring, and the whole robot is free of
    force and torque, at every saved state of a strongly bent helical run."""
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=1.0)
    field = rsj.HelicalField(frequency=2.0)
    cfg = rsj.SimConfig(n_nodes=16, steps_per_cycle=64, shapes_per_cycle=8, n_cycles=1,
                        n_transient=1, tail_model="rod")
    res = rsj.simulate(robot, fluid, field, cfg, throw=False)
    s, grid = _scaled(robot, fluid, field)
    m = 15
    gauss, gw = np.polynomial.legendre.leggauss(3)
    weights = s.bending * _rod.joint_weights(s, grid)

    def joint_energy_t(ta, tb, w):
        return 2.0 * w * jnp.sum((ta - tb) ** 2) / jnp.sum((ta + tb) ** 2)

    def residuals(p_nodes, rot, x, t):
        psi = _psi_from_nodes(p_nodes)
        dpsi, v, om = _rod.velocities(s, field, grid, psi, rot, x, t)
        nodes, tang = _rod.nodes(psi), _rod.tangents(psi)
        g_body = rot.T @ jnp.array([0.0, 0.0, -1.0])
        weight = s.tail_weight / m * g_body
        k = s.c_n * jnp.eye(3) + (s.c_t - s.c_n) * tang[:, :, None] * tang[:, None, :]
        forces, moments = jnp.zeros((m, 3)), jnp.zeros((m, 3))  # per link, about the junction
        for g, w in zip(gauss, gw, strict=True):
            xq, xdot = jax.jvp(lambda p_, g=g: _points(p_, 0.5 * (g + 1.0)), (psi,), (dpsi,))
            f = -0.5 * w / m * jnp.einsum("iab,ib->ia", k, v + jnp.cross(om, xq) + xdot)
            forces, moments = forces + f, moments + jnp.cross(xq, f)
        mid = 0.5 * (nodes[1:] + nodes[:-1])
        moments = moments + jnp.cross(mid, jnp.broadcast_to(weight, mid.shape))
        forces = forces + weight
        # The spin drag about each tangent is carried to the head by the twisting moment (the
        # module docstring): it enters the whole robot's balance, not a cut's bending balance.
        spin = -s.spin / m * (tang @ om)[:, None] * tang
        t_all = jnp.concatenate([-jnp.eye(3)[:1], tang])
        cuts = []
        for k_ in range(m):  # joint k_ between t_all[k_] and link k_ + 1
            tb = t_all[k_ + 1]
            spring = -jnp.cross(tb, jax.grad(joint_energy_t, argnums=1)(t_all[k_], tb,
                                                                          weights[k_]))
            loads = jnp.sum(moments[k_:] - jnp.cross(nodes[k_], forces[k_:]), axis=0)
            scale = jnp.max(jnp.abs(jnp.stack([loads, spring])))
            cuts.append(jnp.max(jnp.abs(loads + spring)) / scale)
        # The whole robot (Eq 7): head drag, tail, magnetic and gravity, about the junction.
        ext = _model.external_loads(s, field, 0.5 * (nodes[1:] + nodes[:-1]), jnp.zeros(m),
                                    rot, x, t)
        c_h = s.head_centre
        head_f = -jnp.stack([s.d_x, s.d_yz, s.d_yz]) * (v + jnp.cross(om, c_h))
        head_t = jnp.cross(c_h, head_f) - jnp.stack([s.n_x, s.n_yz, s.n_yz]) * om
        res_f = jnp.sum(forces, axis=0) + head_f + ext.force
        tail_t = jnp.sum(moments + spin, axis=0)
        res_t = tail_t + head_t + ext.torque
        scale_f = jnp.max(jnp.abs(jnp.stack([jnp.sum(forces, axis=0), head_f, ext.force])))
        scale_t = jnp.max(jnp.abs(jnp.stack([tail_t, head_t, ext.torque])))
        return jnp.stack([jnp.max(jnp.stack(cuts)), jnp.max(jnp.abs(res_f)) / scale_f,
                          jnp.max(jnp.abs(res_t)) / scale_t])

    shapes = res.tail_shape / s.length
    r = jax.jit(jax.vmap(residuals))(shapes, res.orientation, res.junction_position / s.length,
                                     res.time / s.period)
    assert r.shape == (9, 3)
    assert float(res.max_slope) > 0.5  # the tail is strongly bent
    # Rounding only: the solve is backward stable against the base's loads, and a cut near the
    # tip carries one link's (~h of them) about a node, taken as moments about the junction
    # (arms ~1, not ~h): ~M^2 eps of the cut. 64 M^2 eps = 3.2e-12 allowed (1e-9 before).
    # Measured 430 eps (330 with XLA at AVX2); in float32 370 eps32, the same factor.
    assert float(jnp.max(r)) < 64 * m**2 * EPS, r


# ---- dynamics: limits, invariants, symmetries ------------------------------------------------

@pytest.mark.parametrize("mode", ["planar", pytest.param("helical", marks=pytest.mark.nightly)])
def test_agrees_with_the_small_deflection_model_at_small_angles(mode):
    robot, fluid = rsj.Robot(), rsj.Fluid()
    field = (rsj.PlanarField(sweep=0.05) if mode == "planar"
             else rsj.HelicalField(cone_angle=0.05))
    u_beam, u_rod = speed(robot, fluid, field, COARSE), speed(robot, fluid, field, ROD)
    assert u_beam > 0
    # Issue 7: within 1 % at a 0.05 rad sweep (measured +0.06 % planar, +0.07 % helical at the
    # default resolution; the models' residue is O(angle^2)).
    np.testing.assert_allclose(u_rod, u_beam, rtol=0.01)


def test_tail_length_is_conserved_and_the_graph_stretches():
    robot, fluid, field = rsj.Robot(), rsj.Fluid(), rsj.PlanarField()
    rod = rsj.simulate(robot, fluid, field, ROD, throw=False)
    beam = rsj.simulate(robot, fluid, field, COARSE, throw=False)

    def lengths(res):
        seg = jnp.linalg.norm(res.tail_shape[:, 1:] - res.tail_shape[:, :-1], axis=-1)
        return jnp.sum(seg, axis=1) / robot.tail_length

    assert float(rod.max_slope) > 0.8  # a 45-degree sweep bends the tail strongly
    # Exact in exact arithmetic (M links of length 1/M along unit tangents); rounding: node k
    # sums k steps (k eps), each link a difference of two, summed over M = 15 links:
    # <= M^2 eps; 4 M^2 eps = 2e-13 allowed (1e-6 before). Measured 2 eps.
    m = ROD.n_nodes - 1
    assert float(jnp.max(jnp.abs(lengths(rod) - 1.0))) < 4 * m**2 * EPS
    assert float(jnp.max(lengths(beam) - 1.0)) > 1e-2  # the graph model's chord stretch


@pytest.mark.nightly
def test_rod_symmetries_and_scallop_theorem():
    robot, fluid = rsj.Robot(), GRAVITY_OFF
    planar, helical = rsj.PlanarField(), rsj.HelicalField()

    def float32_defect(field, image):  # the rounding probe of helpers.rounding_tolerance
        low = [speed(*(as_dtype(m, jnp.float32) for m in (robot, fluid, f)), ROD)
               for f in (field, image)]
        return abs(low[1] / low[0] - 1)

    # Equal in exact arithmetic (tests/test_physics.py): the shifted field rounds otherwise,
    # the mirror is bitwise (measured 0) unless fused otherwise; the run amplifies rounding by
    # the factor its float32 twin shows, for the mirror on a change only rounding sees (the
    # field a period later). Measured 1 eps and 0, float32 4.4e-7 and 3e-7: tolerances 8e-15
    # and 6e-15 (1e-9 before). The rod's step amplifies rounding far less than the beam's.
    u0 = speed(robot, fluid, planar, ROD)
    tol = rounding_tolerance(float32_defect(planar, TimeShifted(planar, 0.5)))
    assert tol < 1e-9  # the float32 runs agree to 5 %: the probe measured rounding
    np.testing.assert_allclose(speed(robot, fluid, TimeShifted(planar, 0.5), ROD), u0, rtol=tol)
    h0 = speed(robot, fluid, helical, ROD)
    tol = rounding_tolerance(float32_defect(helical, TimeShifted(helical, 1.0)))
    assert tol < 1e-9
    np.testing.assert_allclose(speed(robot, fluid, Mirrored(helical), ROD), h0, rtol=tol)
    stiff = speed(rsj.Robot(youngs_modulus=0.58e9 * 1e6), fluid, planar, ROD)
    assert u0 > 1e-7
    assert abs(stiff) * 1000 < abs(u0)


_CONVERGENCE_RUNS = """
import json
import jax
jax.config.update("jax_enable_x64", True)
import robosperm_jax as rsj
fluid = rsj.Fluid(viscosity=1.0, gravity=0.0)
def u(n_nodes, steps):
    # The scheme's order on a fixed short transient (the same run at every resolution).
    cfg = rsj.SimConfig(n_nodes=n_nodes, steps_per_cycle=steps, shapes_per_cycle=8,
                        n_cycles=1, n_transient=3, tail_model="rod",
                        steady_state=rsj.Transient(), accuracy=None)
    return float(rsj.mean_speed(rsj.Robot(), fluid, rsj.PlanarField(), cfg, throw=False)[0])
# Links 8, 16, 32 (nodes 9, 17, 33) at 256 steps; steps 64, 128, 256 at 17 nodes.
print(json.dumps({"space": [u(n, 256) for n in (9, 17, 33)],
                  "time": [u(17, n) for n in (64, 128, 256)]}))
"""


@pytest.mark.nightly
def test_rod_converges_at_second_order_in_space_and_time():
    # In a fresh process: inside a pytest-xdist worker that has compiled the engine's
    # gradient programs, XLA's CPU compile of the 33-node rod aborted (3 full runs of 3;
    # never standalone).
    import json
    import subprocess
    import sys

    out = subprocess.run([sys.executable, "-c", _CONVERGENCE_RUNS], capture_output=True,
                         text=True, check=True, timeout=600)
    runs = json.loads(out.stdout.strip().splitlines()[-1])
    space, time = runs["space"], runs["time"]
    order_space = np.log2(abs(space[0] - space[1]) / abs(space[1] - space[2]))
    order_time = np.log2(abs(time[0] - time[1]) / abs(time[1] - time[2]))
    assert order_space > 1.7, space
    assert order_time > 1.8, time


def test_rod_tethered_filament_agrees_with_the_beam_at_small_amplitude():
    robot, fluid = rsj.Robot(), GRAVITY_OFF
    drive = rsj.PrescribedAngle(1.0, 0.02)
    cfg = rsj.SimConfig(n_nodes=16, steps_per_cycle=128, shapes_per_cycle=32, n_cycles=2,
                        n_transient=3)
    beam = rsj.tethered(robot, fluid, drive, cfg)
    rod = rsj.tethered(robot, fluid, drive, dataclasses.replace(cfg, tail_model="rod"))
    assert float(beam.tail_thrust) > 0
    np.testing.assert_allclose(rod.tail_thrust, beam.tail_thrust, rtol=0.01)
    np.testing.assert_allclose(rod.tip_amplitude, beam.tip_amplitude, rtol=0.01)


@pytest.mark.nightly
def test_rod_gradient_matches_finite_differences():
    robot, fluid = rsj.Robot(), GRAVITY_OFF
    # A tight orbit: central differences of h = 1e-4 see the solve's tolerance / h.
    cfg = rsj.SimConfig(n_nodes=10, steps_per_cycle=64, shapes_per_cycle=8, n_cycles=1,
                        n_transient=2, tail_model="rod",
                        steady_state=rsj.PeriodicOrbit(tol=1e-11))

    @jax.jit
    def u(f):
        return rsj.mean_speed(robot, fluid, rsj.PlanarField(frequency=f), cfg)

    f0, h = 1.0, 1e-4
    grad = float(jax.jit(jax.grad(u))(f0))
    fd = (float(u(f0 + h)) - float(u(f0 - h))) / (2 * h)
    np.testing.assert_allclose(grad, fd, rtol=1e-5)
    # (The engine under vmap, with per-point convergence: test_periodic.py, on the beam; the
    # rod's vmapped compile cost this test 40 s of the suite's budget.)


def test_rod_config_validation():
    with pytest.raises(ValueError, match="tail_model"):
        rsj.SimConfig(tail_model="beam")
    with pytest.raises(ValueError, match="timoshenko"):
        rsj.SimConfig(tail_model="rod", timoshenko=True)
