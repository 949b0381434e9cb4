"""Where a time step's cost goes, and the floor set by its own linear algebra (issue 5).

Measured in one run, per time step, at the default resolution (float64, 24 nodes: a dense
(2n + 6) = 52 unknown system per step):
- `simulation`: one default `rsj.mean_speed` (planar, 1 Pa s, 1 Hz), its wall time divided by
  its steps;
- `floor`: a `lax.scan` whose body is only the step's matrix work: the Cholesky factorisation
  of a 52 x 52 SPD matrix (perturbed by the carry, so XLA cannot hoist it), the triangular
  solves for the step's 4 right-hand sides and the 3 x 3 Woodbury correction;
- `assembly`: the same scan with the step's assembly (drag tensors, geometry, loads) but the
  solve replaced by a diagonal scaling (what the step costs without its linear algebra).
Prints each, and simulation / floor (the issue's target: at most 5).
Run: `.venv/bin/python benchmarks/bench_profile.py`.
"""

import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

import robosperm_jax as rsj  # noqa: E402
from robosperm_jax import _integrate, _model  # noqa: E402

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
    cfg = rsj.SimConfig()
    n_tr = rsj.transient_cycles(robot, fluid, field)
    steps = (n_tr + cfg.n_cycles) * cfg.steps_per_cycle
    run = jax.jit(lambda r: rsj.mean_speed(r, fluid, field, rsj.SimConfig(n_transient=n_tr)))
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

    # The real step with `spd_solve` swapped for a diagonal scaling: assembly alone.
    s = _model.scale(robot, fluid, field)
    grid = _model.Grid.make(cfg.n_nodes, jnp.float64)
    elastic = _model.elastic_operator(s, grid)
    original = _model.spd_solve
    _model.spd_solve = lambda m, b: b / jnp.diag(m)[:, None]
    try:
        step = _integrate.make_step(s, field, grid, elastic, 1.0 / cfg.steps_per_cycle)
        state = _integrate.initial_state(field, n, jnp.float64)

        @jax.jit
        def assembly(state):
            return jax.lax.scan(lambda c, k: (step(c, k), None), state,
                                jnp.arange(steps))[0].phi

        t_asm = best_of(assembly, state) / steps
    finally:
        _model.spd_solve = original
    print(f"per step at {cfg.n_nodes} nodes ({size} unknowns), {steps} steps, float64, "
          f"{jax.devices()[0].platform}:")
    print(f"  simulation (rsj.mean_speed) {t_sim * 1e6:7.2f} us")
    print(f"  floor: Cholesky + 4 solves + 3x3 {t_floor * 1e6:7.2f} us")
    print(f"  assembly without the solve {t_asm * 1e6:7.2f} us")
    print(f"simulation / floor = {t_sim / t_floor:.2f} (target <= 5)")


if __name__ == "__main__":
    main()
