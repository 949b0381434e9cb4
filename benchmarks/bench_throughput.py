"""Throughput of batched sweeps: 2 modes x 4 viscosities x 64 frequencies = 512 simulations.

At the default resolution (24 nodes, 128 steps per cycle, 5 averaged cycles) by the transient
reference (`SimConfig(steady_state=rsj.Transient())`) with a fixed transient (`--transient`,
default 8 cycles: under vmap the scan length is static): the cost of the time steps alone; the
periodic-orbit engine's grid is `bench_orbit.py --grid`'s. In
float64 (`--float32`: in float32). Measured in one run:
- batched: one jitted `jax.vmap` of `rsj.mean_speed` per mode over its 256 points (compiled
  first, then timed), total for the 512;
- single: the same jitted function of one point, called `--singles` times per mode;
- the batched / single cost per simulation.
`--physics` also times `rsj.sweep` over the same grid with each point's transient chosen from
the physics (grouped by transient bucket; compile included), which is what a user's sweep costs.
Run: `.venv/bin/python benchmarks/bench_throughput.py`.
"""

import argparse
import platform
import sys
import time

import jax

FLOAT32 = "--float32" in sys.argv  # decided before any array exists
jax.config.update("jax_enable_x64", not FLOAT32)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import robosperm_jax as rsj  # noqa: E402

TARGET = 30.0  # s for the 512 simulations
VISCOSITIES = (0.1, 1.0, 5.0, 10.0)  # Pa s
FREQUENCIES = np.linspace(0.5, 8.0, 64)  # Hz
FIELDS = {"planar": rsj.PlanarField, "helical": rsj.HelicalField}


def speed_fn(mode, config):
    def speed(mu, f):
        return rsj.mean_speed(rsj.Robot(), rsj.Fluid(viscosity=mu), FIELDS[mode](frequency=f),
                              config, throw=False)
    return speed


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--transient", type=int, default=8, help="fixed transient cycles (default 8)")
    ap.add_argument("--singles", type=int, default=8, help="single calls timed per mode")
    ap.add_argument("--physics", action="store_true",
                    help="also time rsj.sweep with physics-chosen transients")
    ap.add_argument("--float32", action="store_true",
                    help="run in float32 (JAX's default precision) instead of float64")
    ap.add_argument("--solvers", default="dense,banded",
                    help="SimConfig.solver values timed one after the other in this run "
                         "(default dense,banded)")
    args = ap.parse_args()
    for solver in args.solvers.split(","):
        run(args, rsj.SimConfig(n_transient=args.transient, solver=solver,
                                steady_state=rsj.Transient()))


def run(args, config):
    mu, f = (a.ravel() for a in np.meshgrid(VISCOSITIES, FREQUENCIES, indexing="ij"))
    mu, f = jnp.asarray(mu), jnp.asarray(f)
    dev = jax.devices()[0]
    cycles = config.averaged_cycles()
    steps = (args.transient + cycles) * config.steps_per_cycle
    print(f"robosperm_jax {rsj.__version__}, jax {jax.__version__}, {dev.platform} "
          f"({dev.device_kind}), {jax.device_count()} device(s), python "
          f"{platform.python_version()}, {'float32' if FLOAT32 else 'float64'}")
    print(f"grid: 2 modes x {len(VISCOSITIES)} viscosities x {len(FREQUENCIES)} frequencies = "
          f"{2 * mu.size} simulations of {steps} steps (N={config.n_nodes}, "
          f"{config.steps_per_cycle} steps/cycle, {args.transient}+{cycles} cycles), "
          f"solver {config.solver!r}")
    batched_s, single_s, compile_s = 0.0, 0.0, 0.0
    statuses = []
    for mode in FIELDS:
        fn = speed_fn(mode, config)
        t0 = time.perf_counter()
        batched = jax.jit(jax.vmap(fn)).lower(mu, f).compile()
        single = jax.jit(fn).lower(mu[0], f[0]).compile()
        compile_s += time.perf_counter() - t0
        t0 = time.perf_counter()
        out, status = jax.block_until_ready(batched(mu, f))
        batched_s += time.perf_counter() - t0
        statuses.append(np.asarray(status))
        idx = np.linspace(0, mu.size - 1, args.singles).astype(int)
        jax.block_until_ready(single(mu[idx[0]], f[idx[0]]))
        t0 = time.perf_counter()
        for i in idx:
            jax.block_until_ready(single(mu[i], f[i]))
        single_s += (time.perf_counter() - t0) / len(idx) * mu.size
    n = 2 * mu.size
    print("| quantity | value |")
    print("|---|---|")
    print(f"| compile (both modes, batched + single) | {compile_s:.1f} s |")
    print(f"| batched, 512 simulations | {batched_s:.1f} s (target <= {TARGET:.0f} s: "
          f"{'met' if batched_s <= TARGET else 'NOT met'}) |")
    print(f"| batched, per simulation | {batched_s / n * 1e3:.1f} ms |")
    print(f"| single jitted calls, per simulation | {single_s / n * 1e3:.1f} ms |")
    print(f"| batched / single cost per simulation | {batched_s / single_s:.2f} |")
    codes, counts = np.unique(np.concatenate(statuses), return_counts=True)
    print("| statuses | " + ", ".join(f"{rsj.Status(int(c)).name} {k}"
                                      for c, k in zip(codes, counts, strict=True)) + " |")
    if args.physics:
        t0 = time.perf_counter()
        ds = rsj.sweep(rsj.Robot(), rsj.Fluid(), {m: c() for m, c in FIELDS.items()},
                       rsj.SimConfig(), grid={"viscosity": list(VISCOSITIES),
                                              "frequency": FREQUENCIES})
        t = time.perf_counter() - t0
        n_tr = ds.n_transient.values
        print(f"| rsj.sweep with physics transients ({n_tr.min()}-{n_tr.max()} cycles, "
              f"mean {n_tr.mean():.0f}), compile included | {t:.0f} s |")


if __name__ == "__main__":
    main()
