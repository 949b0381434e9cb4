"""Benchmark of `rsj.mean_speed` (`make bench`), float64.

The paper's robot, 1 Pa s, 1 Hz, planar field:
1. compile time at SimConfig() = time of the first call minus the time of a second call;
2. run time at SimConfig() (n_transient=None: the transient is included), median of 3 runs;
3. SimConfig.paper(1.0): compiled ahead of time through the public API (jax.jit(...).lower(...)
   .compile(), with the transient fixed to rsj.transient_cycles, which is what n_transient=None
   resolves to), then run once (skip with --skip-paper);
4. peak resident memory (ru_maxrss, MiB) after each.
"""

import argparse
import platform
import resource
import statistics
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402

import robosperm_jax as rsj  # noqa: E402

TARGETS = {"compile": 15.0, "default": 0.050, "paper": 5.0}  # seconds


def peak_mib():
    rss = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss
    return rss / (1024 * 1024) if sys.platform == "darwin" else rss / 1024  # bytes vs KiB


def describe(cfg, n_tr):
    return (f"N={cfg.n_nodes}, {cfg.steps_per_cycle} steps/cycle, "
            f"{n_tr}+{cfg.averaged_cycles()} cycles")


def timed(fn):
    t0 = time.perf_counter()
    out = fn()
    jax.block_until_ready(out)
    return time.perf_counter() - t0, out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--skip-paper", action="store_true",
                    help="skip SimConfig.paper(1.0) (slow)")
    ap.add_argument("--repeats", type=int, default=3, help="runs for the median (default 3)")
    args = ap.parse_args()
    assert jnp.zeros(()).dtype == jnp.float64, "float64 required"

    robot, fluid, field = rsj.Robot(), rsj.Fluid(viscosity=1.0), rsj.PlanarField(frequency=1.0)
    n_tr = rsj.transient_cycles(robot, fluid, field)
    dev = jax.devices()[0]
    print(f"robosperm_jax {rsj.__version__}, jax {jax.__version__}, {dev.platform} "
          f"({dev.device_kind}), python {platform.python_version()}, float64")
    print(f"paper's robot, 1 Pa s, 1 Hz, planar; n_transient=None -> {n_tr} transient cycles")
    rows = []  # (label, config text, seconds, target, peak MiB, note)

    cfg = rsj.SimConfig()
    desc = describe(cfg, n_tr)
    t_first, v = timed(lambda: rsj.mean_speed(robot, fluid, field, cfg))
    t_second, _ = timed(lambda: rsj.mean_speed(robot, fluid, field, cfg))
    rows.append(("compile, SimConfig()", desc, t_first - t_second, TARGETS["compile"], peak_mib(),
                 f"first call {t_first:.2f} s - second {t_second:.3f} s"))
    runs = [timed(lambda: rsj.mean_speed(robot, fluid, field, cfg))[0]
            for _ in range(args.repeats)]
    rows.append(("run, SimConfig()", desc, statistics.median(runs), TARGETS["default"],
                 peak_mib(), f"median of {args.repeats}; {float(v) * 1e6:.4f} um/s"))

    if not args.skip_paper:
        pcfg = rsj.SimConfig.paper(1.0, n_transient=n_tr)
        pdesc = describe(pcfg, n_tr)
        fn = jax.jit(lambda r, fl, fi: rsj.mean_speed(r, fl, fi, pcfg))
        t_c, compiled = timed(lambda: fn.lower(robot, fluid, field).compile())
        rows.append(("compile, SimConfig.paper(1.0)", pdesc, t_c, TARGETS["compile"], peak_mib(),
                     "ahead of time (lower + compile)"))
        t_p, vp = timed(lambda: compiled(robot, fluid, field))
        rows.append(("run, SimConfig.paper(1.0)", pdesc, t_p, TARGETS["paper"], peak_mib(),
                     f"1 run; {float(vp) * 1e6:.4f} um/s"))

    else:
        # Cheap stand-in: the run time per step at the paper's node count, extrapolated to the
        # paper preset's step count (the per-step cost does not depend on dt).
        pcfg = rsj.SimConfig.paper(1.0)
        steps = 1024
        scfg = rsj.SimConfig(n_nodes=pcfg.n_nodes, steps_per_cycle=steps, n_cycles=1,
                             n_transient=0)
        # throw=False: one cycle from rest may leave the small-deflection range (its cost is
        # what is measured).
        timed(lambda: rsj.mean_speed(robot, fluid, field, scfg, throw=False))
        t_s, _ = timed(lambda: rsj.mean_speed(robot, fluid, field, scfg, throw=False))
        total = pcfg.steps_per_cycle * (n_tr + pcfg.averaged_cycles())
        rows.append(("run, SimConfig.paper(1.0): ESTIMATE", describe(pcfg, n_tr),
                     t_s / steps * total, TARGETS["paper"], peak_mib(),
                     f"--skip-paper: {t_s / steps * 1e3:.2f} ms/step at N={pcfg.n_nodes} "
                     f"(1 cycle of {steps} steps) x {total} steps"))

    def fmt_t(s):
        return f"{s * 1e3:.1f} ms" if s < 1 else f"{s:.2f} s"

    print()
    print("| measurement | setting | time | target | meets target | peak RSS (MiB) | note |")
    print("|---|---|---:|---:|:---:|---:|---|")
    for label, d, s, target, mem, note in rows:
        ok = "yes" if s <= target else "NO"
        print(f"| {label} | {d} | {fmt_t(s)} | <= {fmt_t(target)} | {ok} | {mem:.0f} | {note} |")


if __name__ == "__main__":
    main()
