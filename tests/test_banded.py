"""The O(n) block tridiagonal step solve (`_banded`) against the dense one it replaces."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

import robosperm_jax as rsj
from robosperm_jax import _banded, _model
from robosperm_jax._rotation import rotation_from_x


def test_small_cholesky_and_inverse_match_lapack():
    a = jax.random.normal(jax.random.PRNGKey(0), (5, 6, 6))
    a = a @ jnp.swapaxes(a, -1, -2) + 6 * jnp.eye(6)
    low = _banded.small_cholesky(a)
    np.testing.assert_allclose(low, jnp.linalg.cholesky(a), rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(_banded.small_lower_inverse(low) @ low,
                               jnp.broadcast_to(jnp.eye(6), a.shape), atol=1e-12)


def test_block_tridiagonal_solve_matches_a_dense_solve():
    nb, b = 7, 4
    m = jax.random.normal(jax.random.PRNGKey(1), (nb * b, nb * b))
    near = jnp.abs(jnp.arange(nb * b)[:, None] // b - jnp.arange(nb * b)[None, :] // b) <= 1
    a = (m @ m.T) * near + nb * b * jnp.eye(nb * b)  # SPD, block tridiagonal
    blocks = a.reshape(nb, b, nb, b)
    idx = jnp.arange(nb)
    sub = jnp.concatenate([jnp.zeros((1, b, b)), blocks[idx[1:], :, idx[1:] - 1, :]])
    rhs = jax.random.normal(jax.random.PRNGKey(2), (nb, b, 3))
    x = _banded.block_tridiagonal_solve(blocks[idx, :, idx, :], sub, rhs)
    np.testing.assert_allclose(x.reshape(-1, 3), jnp.linalg.solve(a, rhs.reshape(-1, 3)),
                               rtol=1e-11, atol=1e-12)


def _step_inputs(n_nodes):
    robot, fluid, field = rsj.Robot(), rsj.Fluid(), rsj.HelicalField()
    s = _model.scale(robot, fluid, field)
    grid = _model.Grid.make(n_nodes, jnp.float64)
    elastic = _model.elastic_operator(s, grid)
    n = n_nodes - 1
    q = grid.q[1:, None]
    phi = 0.2 * jnp.concatenate([q**2 * jnp.sin(3 * q), q**2 * jnp.cos(2 * q)], axis=1)
    zero = jnp.zeros_like(elastic)
    dense = jnp.block([[elastic, zero], [zero, elastic]])
    band = _banded.BandedElastic.from_dense(elastic)
    rot = rotation_from_x(jnp.array([0.8, 0.6, 0.0]))
    args = (1e-3, 0.3, rot, 0.99 * phi, jnp.array([0.0, 0.01, -0.02]),
            jnp.array([0.001, 0.002, 0.003]), jnp.array([0.1, 0.0, 0.0]), phi)
    return s, field, grid, dense, band, args


@pytest.mark.parametrize("n_nodes", [64, 65])  # an odd and an even count of lateral nodes
@pytest.mark.parametrize("constraint", ["free", "hold", "hold+omega"])
def test_banded_step_equals_the_dense_step(n_nodes, constraint):
    s, field, grid, dense, band, args = _step_inputs(n_nodes)
    kw = {"hold": constraint != "free"}
    if constraint == "hold+omega":
        kw["omega"] = jnp.array([0.0, 0.0, 0.7])
    out_d = _model.implicit_solve(s, field, grid, dense, *args, **kw)
    out_b = _model.implicit_solve(s, field, grid, band, *args, **kw)
    # Two direct solves of one stiff system (its elastic rows ~ E I h^-4 / beta^2 dwarf the
    # rigid ones) agree to rounding: measured <= 1e-10 of each output's largest entry (the
    # tail's drag force, a difference of large terms, is the worst).
    for d, b in zip(out_d, out_b):
        scale = float(jnp.max(jnp.abs(d))) or 1.0
        np.testing.assert_allclose(b, d, rtol=0, atol=1e-9 * scale)


def test_banded_step_gradient_equals_the_dense_one():
    s, field, grid, dense, band, args = _step_inputs(64)

    def loss(op, phi_ex):
        phi, v, om, *_ = _model.implicit_solve(s, field, grid, op, *args[:-1], phi_ex)
        return jnp.sum(phi**2) + jnp.sum(v) + jnp.sum(om)

    g_d = jax.grad(loss, argnums=1)(dense, args[-1])
    g_b = jax.grad(loss, argnums=1)(band, args[-1])
    np.testing.assert_allclose(g_b, g_d, rtol=1e-9, atol=1e-9 * float(jnp.max(jnp.abs(g_d))))


@pytest.mark.parametrize("n_nodes", [24, _banded.BANDED_FROM])
def test_simulations_agree_across_solvers(n_nodes):
    robot, fluid, field = rsj.Robot(), rsj.Fluid(), rsj.PlanarField()
    cfg = dict(n_nodes=n_nodes, steps_per_cycle=64, shapes_per_cycle=8, n_cycles=1,
               n_transient=1, periodic_tol=None)
    dense = rsj.simulate(robot, fluid, field, rsj.SimConfig(solver="dense", **cfg), throw=False)
    for solver in ("banded", "auto"):
        other = rsj.simulate(robot, fluid, field, rsj.SimConfig(solver=solver, **cfg),
                             throw=False)
        np.testing.assert_allclose(other.mean_speed, dense.mean_speed, rtol=1e-9)
        np.testing.assert_allclose(other.tail_shape, dense.tail_shape, rtol=0,
                                   atol=1e-9 * float(jnp.max(jnp.abs(dense.tail_shape))))


def test_solver_validation():
    with pytest.raises(ValueError, match="solver"):
        rsj.SimConfig(solver="sparse")
    with pytest.raises(ValueError, match="banded"):
        rsj.SimConfig(solver="banded", tail_model="rod")
    with pytest.raises(ValueError, match="banded"):
        rsj.SimConfig(solver="banded", timoshenko=True)
