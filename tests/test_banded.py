"""The O(n) block tridiagonal step solve (`_tails.banded`) against the dense one it replaces."""

import functools

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from helpers import as_dtype, rounding_tolerance

import robosperm_jax as rsj
from robosperm_jax import _model
from robosperm_jax._rotation import rotation_from_x
from robosperm_jax._tails import banded as _banded
from robosperm_jax._tails import beam as _beam

EPS = np.finfo(np.float64).eps


def _solve_tolerance(a, x, factor=1.0):
    """The normwise forward error bound of a backward-stable solve with the (n, n) `a`,
    n eps cond(a) max|x| (c(n) ~ n), times `factor`: two stable solves of one system differ by
    at most that (measured 0.1-1.1 eps cond(a) max|x| in this file's checks)."""
    return factor * len(a) * EPS * float(np.linalg.cond(np.asarray(a))) * float(
        np.max(np.abs(np.asarray(x))))


def test_spd_inverse_matches_lapack():
    a = jax.random.normal(jax.random.PRNGKey(0), (5, 6, 6))
    a = a @ jnp.swapaxes(a, -1, -2) + 0.1 * jnp.eye(6)  # condition numbers 44 to 169
    inv = np.asarray(jnp.linalg.inv(a))
    # Gauss-Jordan without pivoting is stable on SPD blocks: each inverse within k eps cond
    # |A^-1| in norm, k more in the max norm (k = 6): k^2 eps cond max|A^-1| per block (1e-11
    # at the worst); measured 0.11 eps cond max|A^-1| (2e-14), default and AVX2 alike.
    tol = [_solve_tolerance(a[i], inv[i], factor=6) for i in range(len(a))]
    for i, (x, ref) in enumerate(zip(_banded.spd_inverse(a), inv, strict=True)):
        np.testing.assert_allclose(x, ref, rtol=0, atol=tol[i])


@functools.partial(jax.jit, static_argnums=(0, 1))
def _random_block_tridiagonal(nb, b, key):
    m = jax.random.normal(key, (nb * b, nb * b))
    near = jnp.abs(jnp.arange(nb * b)[:, None] // b - jnp.arange(nb * b)[None, :] // b) <= 1
    a = (m @ m.T) * near + nb * b * jnp.eye(nb * b)  # SPD, block tridiagonal
    blocks = a.reshape(nb, b, nb, b)
    idx = jnp.arange(nb)
    sub = jnp.concatenate([jnp.zeros((1, b, b)), blocks[idx[1:], :, idx[1:] - 1, :]])
    return a, blocks[idx, :, idx, :], sub


# Cyclic reduction pads even counts and recurses: the base cases (1, 2), odd and even counts,
# and counts whose halvings are odd and even in turn.
@pytest.mark.parametrize("nb", [1, 2, 3, 4, 7, 12, 33])
def test_block_tridiagonal_solve_matches_a_dense_solve(nb):
    b = 4
    a, diag, sub = _random_block_tridiagonal(nb, b, jax.random.PRNGKey(nb))
    rhs = jax.random.normal(jax.random.PRNGKey(2), (nb, b, 3))
    x = jax.jit(_banded.block_tridiagonal_solve)(diag, sub, rhs)
    dense = jnp.linalg.solve(a, rhs.reshape(-1, 3))
    # Two stable solves of a well-conditioned system (cond 1.9-5.1): n eps cond max|x|
    # (5e-16 to 2e-15); measured 0.2-0.7 eps cond max|x| (<= 6e-17), default and AVX2 alike.
    np.testing.assert_allclose(x.reshape(-1, 3), dense, rtol=0,
                               atol=_solve_tolerance(a, dense))


def _blocks_to_dense(diag, sub):
    nb, b, _ = diag.shape
    a = jnp.zeros((nb * b, nb * b))
    for i in range(nb):
        a = a.at[i * b:(i + 1) * b, i * b:(i + 1) * b].set(diag[i])
        if i:
            a = a.at[i * b:(i + 1) * b, (i - 1) * b:i * b].set(sub[i])
            a = a.at[(i - 1) * b:i * b, i * b:(i + 1) * b].set(sub[i].T)
    return a


def _solvers():
    """(name, solve(inputs), the same through jnp.linalg.solve, inputs): each implicitly
    differentiated solve of a step beside the plain one it must differentiate like."""
    key = jax.random.split(jax.random.PRNGKey(5), 4)
    m = jax.random.normal(key[0], (6, 6))
    spd = m @ m.T + 6 * jnp.eye(6)
    _, diag, sub = _random_block_tridiagonal(7, 4, key[2])

    def banded_plain(d, s, r):
        return jnp.linalg.solve(_blocks_to_dense(d, s), r.reshape(28, -1)).reshape(r.shape)

    return [
        ("small_spd_solve", _banded.small_spd_solve, jnp.linalg.solve,
         (spd, jax.random.normal(key[3], (6, 4)))),
        ("spd_solve", _model.spd_solve, jnp.linalg.solve, (spd, jnp.arange(6.0))),
        ("spd_block_solve", _banded.spd_block_solve, banded_plain,
         (diag, sub, jax.random.normal(key[3], (7, 4, 2)))),
    ]


@pytest.mark.parametrize("name, solve, plain, inputs", _solvers(),
                         ids=[row[0] for row in _solvers()])
def test_an_implicitly_differentiated_solve_has_the_plain_solves_derivatives(name, solve,
                                                                              plain, inputs):
    """The step's solves differentiate as linear systems (their factorisations held fixed,
    the banded ones named for a stored period's policy): a tangent and a cotangent, in the
    matrix and the right-hand side together, equal those of the dense solve (a matrix
    cotangent lost to the factorisation's stop_gradient would not)."""
    direction = jax.tree_util.tree_map(lambda x: jnp.cos(3.0 * x + 1.0), inputs)
    if name == "spd_block_solve":  # a symmetric perturbation of the block matrix
        direction = (direction[0] + jnp.swapaxes(direction[0], -1, -2),) + direction[1:]
    else:
        direction = (direction[0] + direction[0].T,) + direction[1:]
    out, tangent = jax.jvp(solve, inputs, direction)
    out_p, tangent_p = jax.jvp(plain, inputs, direction)
    # Solves with one matrix (cond 2.9-3.4): the outputs within n eps cond max|x|; a tangent
    # or cotangent is one more solve of a right-hand side carrying the primal's error, so
    # 2 cond times that. Measured <= 1.1 eps cond max|x| (2e-16), default and AVX2 alike.
    matrix = _blocks_to_dense(*inputs[:2]) if name == "spd_block_solve" else inputs[0]
    cond = float(np.linalg.cond(np.asarray(matrix)))
    np.testing.assert_allclose(out, out_p, rtol=0, atol=_solve_tolerance(matrix, out_p))
    np.testing.assert_allclose(tangent, tangent_p, rtol=0,
                               atol=_solve_tolerance(matrix, tangent_p, 2 * cond))
    weights = jnp.sin(jnp.arange(out.size, dtype=out.dtype)).reshape(out.shape)
    cot = jax.vjp(solve, *inputs)[1](weights)
    cot_p = jax.vjp(plain, *inputs)[1](weights)
    for c, c_p in zip(cot, cot_p, strict=True):
        np.testing.assert_allclose(c, c_p, rtol=0, atol=_solve_tolerance(matrix, c_p, 2 * cond))


@pytest.mark.nightly
def test_block_tridiagonal_solve_is_accurate_for_the_stiff_beam():
    """The lateral rows of a step at the paper's 250 nodes and dt = 5e-5 s: the bending blocks
    dominate the drag (condition number ~3e9); cyclic reduction's Schur complements stay SPD
    and its residual stays at rounding."""
    s, field, grid, dense, band, args = _step_inputs(250)
    beta = 2.0 / 3.0 / 20000
    k_ll = jnp.broadcast_to(s.c_n * grid.w[1:, None, None] * jnp.eye(2), (249, 2, 2))
    rhs = band.to_blocks(jax.random.normal(jax.random.PRNGKey(3), (249, 2, 1)))
    x = _banded.block_tridiagonal_solve((band.diag + band.drag_blocks(k_ll)) / beta,
                                        band.sub / beta, rhs)
    node_major = (np.kron(np.asarray(_beam.elastic_operator(s, grid)), np.eye(2))
                  + np.asarray(jax.scipy.linalg.block_diag(*k_ll))) / beta
    assert np.linalg.cond(node_major) > 1e8  # the test is of a stiff system
    b = np.asarray(band.from_blocks(rhs)).reshape(-1)
    x = np.asarray(band.from_blocks(x)).reshape(-1)
    resid = node_major @ x - b
    # Backward stability, whatever the condition: |r| <= c n eps |A| |x|, n eps = 1.1e-13 at
    # n = 498; 1e-12 is 9 n eps. Measured 1.2 eps |A| |x| (default and AVX2).
    assert np.linalg.norm(resid) < 1e-12 * np.linalg.norm(node_major, 2) * np.linalg.norm(x)


def _step_inputs(n_nodes):
    robot, fluid, field = rsj.Robot(), rsj.Fluid(), rsj.HelicalField()
    s = _model.scale(robot, fluid, field)
    grid = _model.Grid.make(n_nodes, jnp.float64)
    elastic = _beam.elastic_operator(s, grid)
    q = grid.q[1:, None]
    phi = 0.2 * jnp.concatenate([q**2 * jnp.sin(3 * q), q**2 * jnp.cos(2 * q)], axis=1)
    zero = jnp.zeros_like(elastic)
    dense = jnp.block([[elastic, zero], [zero, elastic]])
    band = _banded.BandedElastic.from_dense(elastic)
    rot = rotation_from_x(jnp.array([0.8, 0.6, 0.0]))
    args = (1e-3, 0.3, rot, 0.99 * phi, jnp.array([0.0, 0.01, -0.02]),
            jnp.array([0.001, 0.002, 0.003]), jnp.array([0.1, 0.0, 0.0]), phi)
    return s, field, grid, dense, band, args


def _step_inputs_in(n_nodes, dtype):
    """`_step_inputs` with every array in `dtype` (the float32 probe of `rounding_tolerance`)."""
    s, field, grid, dense, band, args = _step_inputs(n_nodes)
    if dtype == jnp.float64:
        return s, field, grid, dense, band, args
    band = _banded.BandedElastic.from_dense(as_dtype(_beam.elastic_operator(s, grid), dtype))
    s, field, dense, args = (as_dtype(x, dtype) for x in (s, field, dense, args))
    return s, field, _model.Grid.make(n_nodes, dtype), dense, band, args


def _step_defects(n_nodes, constraint, dtype):
    """max|banded - dense| / max|dense| of each output of one step's solve in `dtype`."""
    s, field, grid, dense, band, args = _step_inputs_in(n_nodes, dtype)
    kw = {"hold": constraint != "free"}
    if constraint == "hold+omega":
        kw["omega"] = jnp.array([0.0, 0.0, 0.7], dtype)
    solve = jax.jit(lambda op, *a: _beam.implicit_solve(s, field, grid, op, *a, **kw))
    out_d, out_b = solve(dense, *args), solve(band, *args)
    assert all(d.dtype == dtype for d in out_d)
    return [float(jnp.max(jnp.abs(b - d))) / (float(jnp.max(jnp.abs(d))) or 1.0)
            for d, b in zip(out_d, out_b, strict=True)]


@pytest.mark.parametrize("n_nodes", [64, 65])  # an odd and an even count of lateral nodes
@pytest.mark.parametrize("constraint", ["free", "hold", "hold+omega"])
def test_banded_step_equals_the_dense_step(n_nodes, constraint):
    # Two direct solves of one stiff system (cond 5e11; 1e6 with its rows scaled: the elastic
    # rows ~ E I h^-4 / beta^2 dwarf the rigid ones) agree to rounding times that system's
    # amplification, which differs by case (10x from 64 to 65 nodes): measured by the same
    # solves in float32 (helpers.rounding_tolerance; 1.1e-10 to 8e-10 of each output's largest
    # entry). Measured, default and AVX2 alike: float64 <= 5e-11, float32 <= 0.044.
    defects = _step_defects(n_nodes, constraint, jnp.float64)
    defects32 = _step_defects(n_nodes, constraint, jnp.float32)
    assert max(defects32) < 0.1  # the float32 solves still agree: the probe is in its linear range
    tol = rounding_tolerance(max(defects32))
    assert max(defects) < tol, (defects, tol)


def _gradient_defect(dtype):
    s, field, grid, dense, band, args = _step_inputs_in(33, dtype)

    def loss(op, phi_ex):
        phi, v, om, *_ = _beam.implicit_solve(s, field, grid, op, *args[:-1], phi_ex)
        return jnp.sum(phi**2) + jnp.sum(v) + jnp.sum(om)

    grad = jax.jit(jax.grad(loss, argnums=1))  # eager op-by-op dispatch would take a minute
    g_d, g_b = grad(dense, args[-1]), grad(band, args[-1])
    assert g_d.dtype == dtype
    return float(jnp.max(jnp.abs(g_b - g_d)) / jnp.max(jnp.abs(g_d)))


def test_banded_step_gradient_equals_the_dense_one():
    # The step's stiff solve and its transpose: rounding amplified as in the test above,
    # measured by the same gradients in float32. Measured (default and AVX2): float64 1.1e-12
    # of the largest entry, float32 4.2e-4; the tolerance is then 7.9e-12.
    defect32 = _gradient_defect(jnp.float32)
    assert defect32 < 0.1
    defect, tol = _gradient_defect(jnp.float64), rounding_tolerance(defect32)
    assert defect < tol, (defect, tol)


@pytest.mark.nightly
def test_simulations_agree_across_solvers(n_nodes=24):  # the default: "auto" is the block solve
    robot, fluid, field = rsj.Robot(), rsj.Fluid(), rsj.PlanarField()
    # On the transient reference, whose three programs compile about three times faster than
    # the periodic-orbit engine's: the engine's period map is the same `tail_setup` step for
    # the same `solver`, scanned over a period, so its runs agree where the steps agree.
    cfg = dict(n_nodes=n_nodes, steps_per_cycle=64, shapes_per_cycle=8, n_cycles=1,
               n_transient=1, periodic_tol=None, steady_state=rsj.Transient())

    def defects(dtype):  # (speed, tail shape) of each other solver against the dense one
        args = [as_dtype(m, dtype) for m in (robot, fluid, field)]
        dense = rsj.simulate(*args, rsj.SimConfig(solver="dense", **cfg), throw=False)
        out = []
        for solver in ("banded", "auto"):
            other = rsj.simulate(*args, rsj.SimConfig(solver=solver, **cfg), throw=False)
            assert other.tail_shape.dtype == dtype
            out += [abs(float(other.mean_speed) / float(dense.mean_speed) - 1),
                    float(jnp.max(jnp.abs(other.tail_shape - dense.tail_shape))
                          / jnp.max(jnp.abs(dense.tail_shape)))]
        return out

    # 128 stiff steps whose rounding differs by solver: amplified as the steps' solves are,
    # measured by the same runs in float32 (helpers.rounding_tolerance). Measured (default
    # and AVX2): float64 <= 1.1e-12, float32 <= 8.8e-4; the tolerance is then 1.6e-11.
    defects32 = defects(jnp.float32)
    assert max(defects32) < 0.1
    tol = rounding_tolerance(max(defects32))
    assert max(defects(jnp.float64)) < tol


def test_solver_validation():
    with pytest.raises(ValueError, match="solver"):
        rsj.SimConfig(solver="sparse")
    with pytest.raises(ValueError, match="banded"):
        rsj.SimConfig(solver="banded", tail_model="rod")
    with pytest.raises(ValueError, match="banded"):
        rsj.SimConfig(solver="banded", timoshenko=True)
