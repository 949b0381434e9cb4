"""How accurate an "ok" mean speed is: the error control (`SimConfig.accuracy`, default 0.5 %)
against refined references, at the SPEC-box points where the default resolution (24 nodes,
128 steps per period) misses 0.5 %.

For each point: the run at the default resolution without control (`accuracy=None`), the
controlled run (`accuracy="auto"`: its resolution, its estimated bound, its signed estimate),
and the reference, the Richardson extrapolation in space of 64 and 128 nodes at 1024 steps per
period (second order in space; 1024 steps leave < 1e-4 in time at third order). Writes
`accuracy.md` (a table: true errors of both runs and the estimate) into `--out`.

    .venv/bin/python experiments/accuracy.py [--quick] [--out results]

`--quick`: the first two points, references from 48 and 96 nodes at 512 steps.
"""

import argparse
import os
import sys
import time
from pathlib import Path

import jax
from tqdm import tqdm

import robosperm_jax as rsj

sys.path.insert(0, os.path.dirname(__file__))
from _common import atomic_write  # noqa: E402

jax.config.update("jax_enable_x64", True)

# (label, robot kwargs, viscosity, field): the three points beyond the paper's robot,
# the paper's robot itself, and the rod tail at the paper's +/-45 degree sweep.
POINTS = [
    ("paper robot, planar 1 Pa s, 1 Hz", {}, 1.0, rsj.PlanarField(frequency=1.0), "beam"),
    ("helical 5 Pa s, 4 Hz", {}, 5.0, rsj.HelicalField(frequency=4.0), "beam"),
    ("planar 10 Pa s, 8 Hz", {}, 10.0, rsj.PlanarField(frequency=8.0), "beam"),
    ("soft tail E = 1e8 Pa, m B0 = 3e-11 N m, planar 1 Pa s, 2 Hz",
     {"youngs_modulus": 1e8, "magnetic_moment": 3e-11 / rsj.DEFAULT_FIELD_STRENGTH}, 1.0,
     rsj.PlanarField(frequency=2.0), "beam"),
    ("rod tail, planar 1 Pa s, 4 Hz", {}, 1.0, rsj.PlanarField(frequency=4.0), "rod"),
]
TAILS = {"beam": "small_deflection", "rod": "rod"}


def reference(robot, fluid, field, tail, quick):
    """Richardson in space (second order) at a time resolution whose error is negligible."""
    n1, n2, steps = (48, 96, 512) if quick else (64, 128, 1024)
    u = []
    for n in (n1, n2):
        cfg = rsj.SimConfig(n_nodes=n, steps_per_cycle=steps, tail_model=tail, accuracy=None)
        u.append(float(rsj.mean_speed(robot, fluid, field, cfg)))
    r = (n2 - 1) / (n1 - 1)
    return u[1] + (u[1] - u[0]) / (r**2 - 1)


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two points, cheaper references")
    ap.add_argument("--out", default="results")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    points = POINTS[:2] if args.quick else POINTS
    rows = []
    for label, kw, mu, field, tail in tqdm(points, desc="points"):
        robot, fluid = rsj.Robot(**kw), rsj.Fluid(viscosity=mu)
        t = TAILS[tail]
        plain = float(rsj.mean_speed(robot, fluid, field, rsj.SimConfig(
            tail_model=t, accuracy=None)))
        start = time.perf_counter()
        res = rsj.simulate(robot, fluid, field, rsj.SimConfig(tail_model=t), throw=False)
        float(res.mean_speed)
        seconds = time.perf_counter() - start
        ref = reference(robot, fluid, field, t, args.quick)
        u = float(res.mean_speed)
        signed = float(res.speed_error_time) + float(res.speed_error_space)
        rows.append((label, tail, ref, plain / ref - 1, res.status_name, res.n_nodes,
                     res.steps_per_cycle, u / ref - 1, float(res.speed_error) / abs(u),
                     signed / abs(u), seconds))
    lines = [
        "| point | tail | reference U (um/s) | default-resolution error | controlled status "
        "| resolution (nodes x steps) | controlled error | estimated bound | estimated "
        "(signed) | controlled run (s, compiles included) |",
        "|---|---|---|---|---|---|---|---|---|---|",
    ]
    for (label, tail, ref, e0, status, n, s, e1, bound, signed, sec) in rows:
        lines.append(f"| {label} | {tail} | {ref * 1e6:.4f} | {e0:+.2%} | {status} | {n} x {s} "
                     f"| {e1:+.3%} | {bound:.2%} | {signed:+.3%} | {sec:.1f} |")
    text = "\n".join(lines) + "\n"
    print(text)
    atomic_write(out / "accuracy.md", text)


if __name__ == "__main__":
    main()
