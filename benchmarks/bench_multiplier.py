"""What the slowest multiplier's estimate costs (`PeriodicOrbit.multiplier_steps`).

After the orbit's solve, the engine makes `multiplier_steps` more evaluations of the period map
in the same loop (Arnoldi steps by differences). This script times, at a few points, the first
`simulate` (compile and run) and the best of `--repeats` warm runs, with the estimate off
(`multiplier_steps=0`) and on (the default), each in a fresh process so that neither reuses
the other's programs, and prints both and their ratio. Error control off (`accuracy=None`),
float64.

    python benchmarks/bench_multiplier.py [--repeats 5]
"""

import argparse
import json
import subprocess
import sys

POINTS = (("planar", 1.0, 1.0), ("planar", 5.0, 4.0), ("helical", 5.0, 4.0))

CHILD = """
import json, sys, time
import jax
jax.config.update("jax_enable_x64", True)
import robosperm_jax as rsj
steps, repeats = int(sys.argv[1]), int(sys.argv[2])
out = []
for mode, mu, f in json.loads(sys.argv[3]):
    field = rsj.PlanarField(frequency=f) if mode == "planar" else rsj.HelicalField(frequency=f)
    orbit = rsj.PeriodicOrbit() if steps < 0 else rsj.PeriodicOrbit(multiplier_steps=steps)
    cfg = rsj.SimConfig(accuracy=None, steady_state=orbit)
    args = (rsj.Robot(), rsj.Fluid(viscosity=mu), field, cfg)
    t = time.perf_counter()
    r = rsj.simulate(*args, throw=False)
    first = time.perf_counter() - t
    warm = []
    for _ in range(repeats):
        t = time.perf_counter()
        rsj.simulate(*args, throw=False).mean_speed.block_until_ready()
        warm.append(time.perf_counter() - t)
    out.append([first, min(warm), float(r.stats.orbit.multiplier)])
print(json.dumps(out))
"""


def measure(steps, repeats):
    run = subprocess.run([sys.executable, "-c", CHILD, str(steps), str(repeats),
                          json.dumps(POINTS)], capture_output=True, text=True, check=True)
    return json.loads(run.stdout.strip().splitlines()[-1])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=5)
    args = parser.parse_args()
    off, on = measure(0, args.repeats), measure(-1, args.repeats)
    print(f"{'point':<22} {'first off':>9} {'first on':>9} {'ratio':>6} "
          f"{'warm off':>9} {'warm on':>9} {'ratio':>6} {'multiplier':>11}")
    for (mode, mu, f), a, b in zip(POINTS, off, on, strict=True):
        print(f"{mode} {mu:g} Pa s {f:g} Hz".ljust(22)
              + f" {a[0]:8.2f}s {b[0]:8.2f}s {b[0] / a[0]:6.2f} {a[1]:8.3f}s {b[1]:8.3f}s "
                f"{b[1] / a[1]:6.2f} {b[2]:11.6f}")


if __name__ == "__main__":
    main()
