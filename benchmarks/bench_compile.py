"""Benchmark of the first call's compile time under XLA's CPU flags, float64.

`rsj.simulate` of the paper's robot at 1 Pa s, 1 Hz, planar, at `SimConfig()` (the error
control's companion runs included) and with each tail model, in a fresh process per setting
(XLA reads its flags once, when JAX starts its backend):
1. compile time = the first call's time minus a second call's;
2. run time = the second call's;
3. the mean speed, which the flags must leave alone to rounding.

The settings: XLA's defaults; the older loop emitters instead of the fusion emitters
(`--xla_cpu_use_fusion_emitters=false`); the test suite's (tests/conftest.py), which also
turns the backend's optimisation off; and XLA's defaults with JAX's persistent compilation
cache, set as the Makefile's model targets set it (`_compile_cache.py`), in a new folder: a
first process, which compiles and writes the programs, then a second, which loads them (its
"compile" is tracing, lowering and loading). Each row's ratios are against the defaults' row
of the same tail, measured in the same run.
"""

import argparse
import json
import os
import platform
import subprocess
import sys
import tempfile
import time

from _compile_cache import cache_env

SETTINGS = {
    "XLA defaults": "",
    "fusion emitters off": "--xla_cpu_use_fusion_emitters=false",
    "the test suite's (also optimisation off)":
        "--xla_backend_optimization_level=0 --xla_cpu_use_fusion_emitters=false",
}
CACHED = ("XLA defaults, compilation cache: the first process (writes it)",
          "XLA defaults, compilation cache: a second process (loads it)")
TAILS = ("small_deflection", "rod")


def child(tail):
    """One tail's first and second call, in this process: a JSON line."""
    import jax

    jax.config.update("jax_enable_x64", True)
    import robosperm_jax as rsj

    robot, fluid, field = rsj.Robot(), rsj.Fluid(viscosity=1.0), rsj.PlanarField(frequency=1.0)
    config = rsj.SimConfig(tail_model=tail)
    times = []
    for _ in range(2):
        t0 = time.perf_counter()
        res = rsj.simulate(robot, fluid, field, config)
        jax.block_until_ready(res.mean_speed)
        times.append(time.perf_counter() - t0)
    print(json.dumps({"first": times[0], "second": times[1], "speed": float(res.mean_speed),
                      "status": res.status_name, "jax": jax.__version__}))


def measure(flags, tail, cache=None):
    env = dict(cache_env(cache), XLA_FLAGS=flags)
    out = subprocess.run([sys.executable, __file__, "--child", tail], env=env, check=True,
                         capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--child", choices=TAILS, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.child:
        child(args.child)
        return
    from tqdm import tqdm

    runs = {}
    with (tqdm(total=(len(SETTINGS) + len(CACHED)) * len(TAILS), desc="settings x tails") as bar,
          tempfile.TemporaryDirectory(prefix="rsj-bench-cache-") as folder):
        for name, flags in SETTINGS.items():
            for tail in TAILS:
                runs[name, tail] = measure(flags, tail)
                bar.update()
        for tail in TAILS:
            for name in CACHED:  # the same new folder: written, then read
                runs[name, tail] = measure(SETTINGS["XLA defaults"], tail, f"{folder}/{tail}")
                bar.update()
    first = next(iter(runs.values()))
    print(f"jax {first['jax']}, cpu, python {platform.python_version()}, float64, "
          f"{os.cpu_count()} cores; rsj.simulate at SimConfig(), the paper's robot, 1 Pa s, "
          "1 Hz, planar\n")
    print("| tail | XLA_FLAGS | compile s | run s | compile / defaults' | run / defaults' | "
          "mean speed um/s | speed / defaults' - 1 |")
    print("|---|---|---:|---:|---:|---:|---:|---:|")
    for tail in TAILS:
        base = runs["XLA defaults", tail]
        base_compile = base["first"] - base["second"]
        for name, flags in [*SETTINGS.items(), *((c, "") for c in CACHED)]:
            r = runs[name, tail]
            compile_s = r["first"] - r["second"]
            print(f"| {tail} | {name}: `{flags or '(none)'}` | {compile_s:.1f} | "
                  f"{r['second']:.3f} | {compile_s / base_compile:.2f} | "
                  f"{r['second'] / base['second']:.2f} | {r['speed'] * 1e6:.6f} | "
                  f"{r['speed'] / base['speed'] - 1:+.1e} |")


if __name__ == "__main__":
    main()
