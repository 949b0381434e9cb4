"""The periodic orbit's slowest multiplier against the decay of a transient of the same scheme.

At each point: the engine's run (`PeriodicOrbit()`, float64, `accuracy=None`): its status, mean
speed, slowest multiplier (`Result.stats.orbit.multiplier`) and relaxation time; and a
`Transient` run from rest of 200 periods (100 with `--quick`) whose per-cycle speeds u_k
approach the orbit as rho^k: rho measured by a log-linear fit of |u_{k+1} - u_k| over the
cycles where it lies between 1e-2 and 1e-9 of the largest (past the start-up, above the
rounding). Where the transient decays too slowly to measure (fewer than 4 such cycles), "-".
Writes
`orbit_stability.md` into `--out` (atomically); `python docs/generate.py --only
orbit_stability` makes the docs' fragment of it. `--quick`: the small-deflection tail only,
100 periods.

    python experiments/orbit_stability.py [--quick] [--out DIR]
"""

import argparse
import dataclasses
from pathlib import Path

import jax
import numpy as np
from _common import atomic_write
from tqdm import tqdm

import robosperm_jax as rsj

jax.config.update("jax_enable_x64", True)

# (label, tail, viscosity Pa s, field)
POINTS = [
    ("paper robot, planar", "small_deflection", 1.0, rsj.PlanarField(frequency=1.0)),
    ("planar 5 Pa s 4 Hz", "small_deflection", 5.0, rsj.PlanarField(frequency=4.0)),
    ("helical 5 Pa s 4 Hz", "small_deflection", 5.0, rsj.HelicalField(frequency=4.0)),
    ("helical 1 uT, 1 Pa s 1 Hz", "small_deflection", 1.0,
     rsj.HelicalField(frequency=1.0, strength=1e-6)),
    ("planar 1 uT, 1 Pa s 1 Hz", "small_deflection", 1.0,
     rsj.PlanarField(frequency=1.0, strength=1e-6)),
    ("rod, helical 3 uT, 1 Pa s 1 Hz", "rod", 1.0,
     rsj.HelicalField(frequency=1.0, strength=3e-6)),
]


def decay_rate(speeds):
    d = np.abs(np.diff(np.asarray(speeds)))
    keep = (d < 1e-2 * d.max()) & (d > 1e-9 * d.max())
    k = np.flatnonzero(keep)
    if len(k) < 4:
        return float("nan")
    return float(np.exp(np.polyfit(k, np.log(d[k]), 1)[0]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the small-deflection tail only")
    ap.add_argument("--out", default="results", help="folder of orbit_stability.md")
    args = ap.parse_args()
    cycles = 100 if args.quick else 200
    points = [p for p in POINTS if not (args.quick and p[1] == "rod")]
    rows = []
    for label, tail, mu, field in tqdm(points):
        cfg = rsj.SimConfig(accuracy=None, tail_model=tail)
        fluid = rsj.Fluid(viscosity=mu)
        r = rsj.simulate(rsj.Robot(), fluid, field, cfg, throw=False)
        tr = rsj.simulate(rsj.Robot(), fluid, field, dataclasses.replace(
            cfg, steady_state=rsj.Transient(), n_transient=1, n_cycles=cycles,
            periodic_tol=None), throw=False)
        rho = float(r.stats.orbit.multiplier)
        seconds = float(r.stats.orbit.relaxation) / float(field.frequency)
        measured = decay_rate(tr.cycle_speeds)
        rows.append(f"| {label} | {r.status_name} | {float(r.mean_speed) * 1e6:.5g} | "
                    f"{rho:.6f} | {seconds:.4g} | "
                    f"{'-' if np.isnan(measured) else f'{measured:.6f}'} | "
                    f"{float(tr.cycle_speeds[-1]) * 1e6:.5g} |")
    command = f"python experiments/orbit_stability.py{' --quick' if args.quick else ''}"
    text = "\n".join([
        f"Written by `{command}`: float64, `accuracy=None`, the default resolution.", "",
        f"| point | status | engine speed (um/s) | multiplier | relaxation (s) | "
        f"transient decay per period | transient's last cycle after {cycles} "
        "periods (um/s) |",
        "|---|---|---|---|---|---|---|", *rows, ""])
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    atomic_write(out / "orbit_stability.md", text)
    print(text)


if __name__ == "__main__":
    main()
