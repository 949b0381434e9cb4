"""Cost of the large-deflection rod tail against the small-deflection beam, float64.

The paper's robot, 1 Pa s, 1 Hz, planar and helical fields at the default resolution
(`SimConfig()`, transient from the physics), both models compiled and timed in this one run:
compile time (first call minus a later one), run time (median of --repeats calls) and their
ratio rod / beam. The issue's target: at most 10x per simulation.
"""

import argparse
import platform
import statistics
import time

import jax

jax.config.update("jax_enable_x64", True)

import robosperm_jax as rsj  # noqa: E402

TARGET = 10.0


def timed(fn):
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    return time.perf_counter() - t0


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="runs for the median (default 5)")
    args = ap.parse_args()
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=1.0)
    dev = jax.devices()[0]
    print(f"robosperm_jax {rsj.__version__}, jax {jax.__version__}, {dev.platform} "
          f"({dev.device_kind}), python {platform.python_version()}, float64")
    print("| mode | model | compile (s) | run (ms) | mean speed (um/s) | rod / beam |")
    print("|---|---|---|---|---|---|")
    for mode, field in (("planar", rsj.PlanarField()), ("helical", rsj.HelicalField())):
        runs = {}
        for model in ("small_deflection", "rod"):
            cfg = rsj.SimConfig(tail_model=model)
            call = lambda field=field, cfg=cfg: rsj.mean_speed(robot, fluid, field, cfg)  # noqa: E731
            first = timed(call)
            times = [timed(call) for _ in range(args.repeats)]
            runs[model] = statistics.median(times)
            u = float(call()) * 1e6
            ratio = "" if model != "rod" else f"{runs['rod'] / runs['small_deflection']:.2f}"
            print(f"| {mode} | {model} | {first - runs[model]:.1f} | {runs[model] * 1e3:.1f} | "
                  f"{u:.3f} | {ratio} |")
        ratio = runs["rod"] / runs["small_deflection"]
        print(f"{mode}: rod / beam cost per simulation = {ratio:.2f} (target <= {TARGET:g}: "
              f"{'met' if ratio <= TARGET else 'NOT met'})")


if __name__ == "__main__":
    main()
