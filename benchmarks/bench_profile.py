"""Where a time step's cost goes, and the floor set by its own linear algebra.

Measured in one run, per time step, at the default resolution (float64, 24 nodes: a
(2n + 6) = 52 unknown system per step):
- `simulation`: one default `rsj.mean_speed` (planar, 1 Pa s, 1 Hz), its wall time divided by
  its steps;
- `floor, dense`: a `lax.scan` whose body is only the dense path's matrix work: the Cholesky
  factorisation of a 52 x 52 SPD matrix (perturbed by the carry, so XLA cannot hoist it), the
  triangular solves for the step's 4 right-hand sides and the 3 x 3 Woodbury correction;
- `floor, block`: the same for the block path (the default from `_tails.banded.BANDED_FROM` nodes):
  the block tridiagonal solve of 12 4x4 blocks for 7 columns, the 6 x 6 Schur solve, 3 x 3;
- `assembly`: the real step (drag tensors, geometry, loads) with its solves replaced by a
  diagonal scaling (what the step costs without its linear algebra).
Prints each, and simulation / the default path's floor (the issue's target: at most 5).
Then one step solved densely (the dense Cholesky, forced) and by the O(n) block tridiagonal
solve that `make_step` uses from `_tails.banded.BANDED_FROM` nodes, at 24, 48, 96 and 250 nodes
(the paper's resolution, dt = 5e-5 s at 1 Hz, with the implied wall time of its preset,
7 + 5 cycles of 20 000 steps) and at 24 nodes vmapped over 512 robots, with their ratios.
Run: `.venv/bin/python benchmarks/bench_profile.py`.
"""

import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

import robosperm_jax as rsj  # noqa: E402
from robosperm_jax import _integrate, _model  # noqa: E402
from robosperm_jax._tails import banded as _banded  # noqa: E402
from robosperm_jax._tails import beam as _beam  # noqa: E402

REPEATS = 5


def best_of(fn, *args):
    jax.block_until_ready(fn(*args))  # compile
    times = []
    for _ in range(REPEATS):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return min(times)


def main():
    robot, fluid, field = rsj.Robot(), rsj.Fluid(), rsj.PlanarField()
    # The transient reference at the default resolution: a known number of steps.
    n_tr = rsj.transient_cycles(robot, fluid, field)
    cfg = rsj.SimConfig(n_transient=n_tr, steady_state=rsj.Transient())
    steps = (n_tr + cfg.averaged_cycles()) * cfg.steps_per_cycle
    run = jax.jit(lambda r: rsj.mean_speed(r, fluid, field, cfg))
    t_sim = best_of(run, robot) / steps

    n = cfg.n_nodes - 1
    size = 2 * n + 6
    key = jax.random.PRNGKey(0)
    a = jax.random.normal(key, (size, size))
    spd = a @ a.T + size * jnp.eye(size)
    rhs = jax.random.normal(key, (size, 4))

    @jax.jit
    def floor(spd, rhs):
        def body(c, _):
            m = spd + c[0, 0] * 1e-12 * jnp.eye(size)
            factor = jax.scipy.linalg.cho_factor(m)
            z = jax.scipy.linalg.cho_solve(factor, rhs + c * 1e-12)
            corr = _model.solve3(jnp.eye(3) + z[-3:, 1:], z[-3:, 1:] @ z[-3:, :1])
            return z + 0.0 * corr[0, 0], None
        return jax.lax.scan(body, rhs, None, length=steps)[0]

    t_floor = best_of(floor, spd, rhs) / steps

    # The block path's own linear algebra: the block tridiagonal solve of the lateral rows for
    # the right-hand side and six coupling columns, the 6 x 6 Schur solve (4 columns), 3 x 3.
    nb = -(-n // _banded.NODES_PER_BLOCK)
    blk = _banded.BLOCK
    band = jax.random.normal(key, (nb, blk, blk))
    diag = band @ jnp.swapaxes(band, 1, 2) + 3 * blk * jnp.eye(blk)
    sub = 0.3 * jax.random.normal(key, (nb, blk, blk))
    cols = jax.random.normal(key, (nb, blk, 7))
    schur = spd[:6, :6]

    @jax.jit
    def floor_banded(diag, cols):
        def body(c, _):
            x = _banded.block_tridiagonal_solve(diag + c[0, 0, 0] * 1e-12, sub, cols + c * 1e-12)
            z = _banded.small_spd_solve(schur + x[0, 0, 0] * 1e-12, x.reshape(-1, 7)[:6, :4])
            corr = _model.solve3(jnp.eye(3) + z[-3:, 1:], z[-3:, 1:] @ z[-3:, :1])
            return x + 0.0 * corr[0, 0], None
        return jax.lax.scan(body, cols, None, length=steps)[0]

    t_floor_b = best_of(floor_banded, diag, cols) / steps

    # The real step with its solves swapped for a diagonal scaling: assembly alone.
    s = _model.scale(robot, fluid, field)
    grid = _model.Grid.make(cfg.n_nodes, jnp.float64)
    elastic = _beam.elastic_operator(s, grid)
    original = _model.spd_solve, _model.spd_block_solve, _model.small_spd_solve
    _model.spd_solve = _model.small_spd_solve = lambda m, b: b / jnp.diag(m)[:, None]
    _model.spd_block_solve = lambda d, s, r: r / d[..., :1, :1]
    try:
        step = _integrate.make_step(s, field, grid, elastic, 1.0 / cfg.steps_per_cycle)
        state = _integrate.initial_state(field, n, jnp.float64)

        @jax.jit
        def assembly(state):
            return jax.lax.scan(lambda c, k: (step(c, k), None), state,
                                jnp.arange(steps))[0].phi

        t_asm = best_of(assembly, state) / steps
    finally:
        _model.spd_solve, _model.spd_block_solve, _model.small_spd_solve = original
    solver = "block tridiagonal" if cfg.n_nodes >= _banded.BANDED_FROM else "dense Cholesky"
    print(f"per step at {cfg.n_nodes} nodes ({size} unknowns), {steps} steps, float64, "
          f"{jax.devices()[0].platform}; the default solve there: {solver}")
    print(f"  simulation (rsj.mean_speed) {t_sim * 1e6:7.2f} us")
    print(f"  floor, dense: Cholesky + 4 solves + 3x3 {t_floor * 1e6:7.2f} us")
    print(f"  floor, block: {nb} blocks x 7 columns + 6x6 + 3x3 {t_floor_b * 1e6:7.2f} us")
    print(f"  assembly without the solve {t_asm * 1e6:7.2f} us")
    own = t_floor_b if solver == "block tridiagonal" else t_floor
    print(f"simulation / its own solve's floor = {t_sim / own:.2f} (target <= 5)")
    paper_resolution(robot, fluid, field)


def paper_resolution(robot, fluid, field, sizes=(24, 48, 96, 250), steps=400, batch=512):
    """One step solved densely (the dense Cholesky, forced) and by the block tridiagonal solve
    (forced), per step, at each of `sizes` nodes; at the first size also vmapped over
    `batch` robots (100 steps)."""
    print("per step, dense Cholesky vs block tridiagonal (`_tails.banded`), same run:")
    print("| nodes | unknowns | dense (us) | banded (us) | dense / banded |")
    print("|---|---|---|---|---|")
    for n_nodes in sizes:
        s = _model.scale(robot, fluid, field)
        grid = _model.Grid.make(n_nodes, jnp.float64)
        elastic = _beam.elastic_operator(s, grid)
        state = _integrate.initial_state(field, n_nodes - 1, jnp.float64)
        dt = 1.0 / 20000 if n_nodes == 250 else 1.0 / 256
        per_step, per_batch = {}, {}
        for name in ("dense", "banded"):
            step = _integrate.make_step(s, field, grid, elastic, dt, banded=name == "banded")

            def run(state, step=step, length=steps):
                return jax.lax.scan(lambda c, k: (step(c, k), None), state,
                                    jnp.arange(length))[0].phi

            per_step[name] = best_of(jax.jit(run), state) / steps
            if n_nodes == sizes[0]:
                many = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (batch,) + a.shape),
                                              state)
                vmapped = jax.jit(jax.vmap(lambda st, run=run: run(st, length=100)))
                per_batch[name] = best_of(vmapped, many) / 100
        d, b = per_step["dense"], per_step["banded"]
        print(f"| {n_nodes} | {2 * n_nodes + 4} | {d * 1e6:.1f} | {b * 1e6:.1f} | {d / b:.2f} |")
        if per_batch:
            d, b = per_batch["dense"], per_batch["banded"]
            print(f"| {n_nodes}, {batch} vmapped (ms per batched step) | {2 * n_nodes + 4} | "
                  f"{d * 1e3:.2f} ms | {b * 1e3:.2f} ms | {d / b:.2f} |")
        if n_nodes == 250:
            total = 12 * 20000
            print(f"  paper preset, {total} steps: dense {per_step['dense'] * total:.0f} s, "
                  f"banded {per_step['banded'] * total:.0f} s")
    print(f"make_step uses the block tridiagonal solve from {_banded.BANDED_FROM} nodes")

if __name__ == "__main__":
    main()
