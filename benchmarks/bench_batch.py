"""Where a batched step's time goes: the cost per simulation-step against the batch size.

One period (`--steps` BDF steps) of the default robot in the planar field, at the default 24
nodes, jitted as one `lax.scan`, `jax.vmap`-ed over B frequencies (0.5-8 Hz) at 1 Pa s, for
B in `--batches`; the cost per simulation-step is the median time / (B steps). Tail models and
step solves:
- the beam with its block tridiagonal solve (`solver="banded"`, the default from 20 nodes):
  elementwise and small-matrix work only, no LAPACK call;
- the beam with one dense Cholesky of the (2n + 6) system per step (`solver="dense"`);
- the rod (one dense LU per step, `jnp.linalg.solve`).
Then the dense solve alone, the same size, as the step's scan runs it (`--steps` dependent
solves per point), batched: `jnp.linalg.solve` (LU) and `jax.scipy.linalg.cho_factor` +
`cho_solve` on (B, 2n + 6, 2n + 6): what a LAPACK call costs per matrix under `vmap` (XLA's
CPU backend calls LAPACK once per matrix of the batch).
Printed: a markdown table per part, with the ratio B / 1 of the cost per simulation-step.
Run: `.venv/bin/python benchmarks/bench_batch.py [--batches 1,8,64,512] [--steps 128]`.
"""

import argparse
import platform
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from bench_orbit import _timed as _median_time  # noqa: E402  (compile, then the median)

import robosperm_jax as rsj  # noqa: E402
from robosperm_jax._integrate import initial_state  # noqa: E402
from robosperm_jax._simulate import tail_setup  # noqa: E402

CASES = {
    "beam, banded solve": dict(tail_model="small_deflection", solver="banded"),
    "beam, dense Cholesky": dict(tail_model="small_deflection", solver="dense"),
    "rod, dense LU": dict(tail_model="rod"),
}


def period_program(config, n_steps):
    """f (B,) -> the states after `n_steps` steps from rest (one jitted, vmapped scan)."""
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=1.0)

    def one(f):
        field = rsj.PlanarField(frequency=f)
        _, _, step = tail_setup(robot, fluid, field, config, jnp.float64)
        state = initial_state(field, config.n_nodes - 1, jnp.float64)
        # From step 3 on: every step is full order (the start-up steps are not what a long
        # run costs).
        end, _ = jax.lax.scan(lambda c, k: (step(c, k), None), state, 3 + jnp.arange(n_steps))
        return end.phi

    return jax.jit(jax.vmap(one))


def step_table(batches, n_steps, repeats):
    print(f"Per simulation-step, one scan of {n_steps} steps, vmapped over B points:\n")
    print("| tail, solve | " + " | ".join(f"B = {b}" for b in batches) + " | B = "
          f"{batches[-1]} / B = {batches[0]} |")
    print("|---|" + "---:|" * (len(batches) + 1))
    table = {}
    for name, kw in CASES.items():
        config = rsj.SimConfig(**kw, accuracy=None)
        fn = period_program(config, n_steps)
        per = []
        for b in batches:
            freqs = jnp.asarray(np.linspace(0.5, 8.0, b))
            per.append(_median_time(fn, (freqs,), repeats) / (b * n_steps))
        cells = " | ".join(f"{p * 1e6:.1f} us" for p in per)
        print(f"| {name} | {cells} | {per[-1] / per[0]:.2f} |", flush=True)
        table[name] = per
    return table


def _repeated(solve, n_steps):
    """One point's `n_steps` dependent solves, as the step's scan runs them (each matrix and
    right-hand side takes the last solution, so that no factorisation is hoisted out of the
    loop); vmapped and jitted."""
    def one(a, b):
        eye = jnp.eye(a.shape[0], dtype=a.dtype)

        def body(x, _):
            return solve(a + 1e-6 * jnp.sum(x) * eye, b + 1e-3 * x), None

        x, _ = jax.lax.scan(body, jnp.zeros_like(b), None, length=n_steps)
        return x

    return jax.jit(jax.vmap(one))


def solve_table(batches, size, n_steps, repeats):
    print(f"\nThe step's linear solve alone, ({size} x {size}) matrices, {n_steps} dependent "
          f"solves in one scan, vmapped, per matrix-solve:\n")
    print("| solve | " + " | ".join(f"B = {b}" for b in batches) + " | B = "
          f"{batches[-1]} / B = {batches[0]} |")
    print("|---|" + "---:|" * (len(batches) + 1))
    rng = np.random.default_rng(0)
    cho = lambda a, b: jax.scipy.linalg.cho_solve(jax.scipy.linalg.cho_factor(a), b)  # noqa: E731
    table = {}
    for name, solve in (("LU (jnp.linalg.solve)", jnp.linalg.solve),
                        ("Cholesky (cho_factor + cho_solve)", cho)):
        fn = _repeated(solve, n_steps)
        per = []
        for b in batches:
            g = rng.standard_normal((b, size, size))
            a = jnp.asarray(g @ np.swapaxes(g, 1, 2) + size * np.eye(size))
            rhs = jnp.asarray(rng.standard_normal((b, size)))
            per.append(_median_time(fn, (a, rhs), repeats) / (b * n_steps))
        cells = " | ".join(f"{p * 1e6:.1f} us" for p in per)
        print(f"| {name} | {cells} | {per[-1] / per[0]:.2f} |", flush=True)
        table[name] = per
    return table


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--batches", default="1,8,64,512", help="batch sizes (comma-separated)")
    ap.add_argument("--steps", type=int, default=128, help="steps per timed scan")
    ap.add_argument("--repeats", type=int, default=5)
    args = ap.parse_args()
    batches = [int(b) for b in args.batches.split(",")]
    print(f"`.venv/bin/python benchmarks/bench_batch.py --batches {args.batches} --steps "
          f"{args.steps}` ({time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}, "
          f"{platform.machine()}, {jax.device_count()} {jax.devices()[0].platform} device(s), "
          f"float64, 24 nodes, planar field, 1 Pa s; times after compilation, medians of "
          f"{args.repeats})\n")
    steps = step_table(batches, args.steps, args.repeats)
    n = rsj.SimConfig().n_nodes - 1
    solves = solve_table(batches, 2 * n + 6, args.steps, args.repeats)
    b = batches[-1]
    banded, dense = steps["beam, banded solve"], steps["beam, dense Cholesky"]
    cho = solves["Cholesky (cho_factor + cho_solve)"]
    print(f"\nReading (from the numbers above): at B = {b}, batching changes the cost per "
          f"simulation-step by {100 * (banded[-1] / banded[0] - 1):+.0f} % for the banded "
          f"beam, {100 * (dense[-1] / dense[0] - 1):+.0f} % for the dense one and "
          f"{100 * (steps['rod, dense LU'][-1] / steps['rod, dense LU'][0] - 1):+.0f} % for "
          f"the rod. A dense solve costs {cho[-1] / cho[0]:.2f} x per matrix at B = {b} what "
          f"it costs alone (LAPACK runs once per matrix of the batch"
          f"{': it does not amortise' if cho[-1] / cho[0] > 0.8 else ''}), and at "
          f"B = {b} the Cholesky alone is {100 * cho[-1] / dense[-1]:.0f} % of the dense "
          f"beam's step. The banded beam has no LAPACK call; at B = {b} its step costs "
          f"{banded[-1] * 1e6:.1f} us per simulation against {banded[0] * 1e6:.1f} us alone: "
          f"what stays is its elementwise and small-block work (4 x 4 blocks, the batch on "
          f"the leading axis), which grows with the batch, not a per-kernel overhead that "
          f"batching would spread.")


if __name__ == "__main__":
    main()
