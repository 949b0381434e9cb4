"""Whether an "ok" mean speed is within its accuracy target over the whole SPEC parameter box,
not only at chosen points: random draws, each run with the default `SimConfig` (error control
"auto", 0.5 %) and checked against a run refined twice over in both directions.

Draws (seeded, log-uniform): viscosity 0.05-20 Pa s, frequency 0.1-100 Hz, Young's modulus
1e7-1e10 Pa, tail length 100-1000 um; planar or helical field; the small-deflection beam or
the rod (`--tail`); RFT or, with `--hydrodynamics nonlocal`, nonlocal hydrodynamics with its
error control asked for (`SimConfig(hydrodynamics="nonlocal", accuracy=target)`; the same
start, 24 nodes and 128 steps). For each ok draw the reference runs at 2x the links and 2x
the steps per period of the resolution the control accepted (its own error is ~1/4 of the
accepted one's).
The error is |U - U_ref| / max(|U|, 1e-3 L f), the scale the target is a fraction of.

Each draw runs in a child process with a wall-clock budget (`--draw-timeout`, s): a draw that
does not finish in it is recorded with the status "timeout" (this script's, not a library
status) and the run goes on; how many draws that is, and where, is part of the result. The
children share a persistent compilation cache under `--out`.

Writes `accuracy_box.csv` (one row per draw, appended as it goes: an interrupted run resumes)
and `accuracy_box.md` (statuses, worst error, bounds, resolutions) into `--out`.

    .venv/bin/python experiments/accuracy_box.py [--draws 40] [--tail both]
        [--hydrodynamics rft] [--out results]
"""

import argparse
import csv
import dataclasses
import json
import os
import subprocess
import sys
from collections import Counter
from pathlib import Path

import jax
import numpy as np
from tqdm import tqdm

import robosperm_jax as rsj

sys.path.insert(0, os.path.dirname(__file__))
from _common import atomic_write  # noqa: E402

jax.config.update("jax_enable_x64", True)

BOX = {"viscosity": (0.05, 20.0), "frequency": (0.1, 100.0), "youngs_modulus": (1e7, 1e10),
       "tail_length": (100e-6, 1000e-6)}
TAILS = {"beam": "small_deflection", "rod": "rod"}
FIELDS = ("viscosity", "frequency", "youngs_modulus", "tail_length", "mode", "tail", "status",
          "n_nodes", "steps_per_cycle", "speed", "reference", "error", "bound")


def draws(n, tails, seed):
    rng = np.random.default_rng(seed)
    for i in range(n):
        p = {k: float(np.exp(rng.uniform(np.log(lo), np.log(hi)))) for k, (lo, hi) in
             BOX.items()}
        p["mode"] = ("planar", "helical")[int(rng.integers(2))]
        p["tail"] = tails[i % len(tails)]
        yield p


def evaluate(p, target, hydrodynamics):
    robot = rsj.Robot(tail_length=p["tail_length"], youngs_modulus=p["youngs_modulus"])
    fluid = rsj.Fluid(viscosity=p["viscosity"])
    kind = rsj.PlanarField if p["mode"] == "planar" else rsj.HelicalField
    field = kind(frequency=p["frequency"])
    tail = TAILS[p["tail"]]
    config = rsj.SimConfig(tail_model=tail, accuracy=target, hydrodynamics=hydrodynamics)
    res = rsj.simulate(robot, fluid, field, config, throw=False)
    row = {**p, "status": res.status_name, "n_nodes": res.n_nodes,
           "steps_per_cycle": res.steps_per_cycle, "speed": float(res.mean_speed),
           "reference": float("nan"), "error": float("nan"),
           "bound": float(res.speed_error)}
    if res.status_name != "ok":
        return row
    ref_cfg = dataclasses.replace(config, n_nodes=2 * (res.n_nodes - 1) + 1,
                                  steps_per_cycle=2 * res.steps_per_cycle, accuracy=None)
    ref = rsj.simulate(robot, fluid, field, ref_cfg, throw=False)
    scale = max(abs(row["speed"]), 1e-3 * p["tail_length"] * p["frequency"])
    row["reference"] = float(ref.mean_speed) if ref.status_name == "ok" else float("nan")
    row["error"] = abs(row["speed"] - row["reference"]) / scale
    row["bound"] = row["bound"] / scale
    return row


def summary(rows, target, hydrodynamics):
    statuses = Counter(r["status"] for r in rows)
    ok = [r for r in rows if r["status"] == "ok" and np.isfinite(float(r["error"]))]
    lines = [f"{len(rows)} draws over the SPEC box, {hydrodynamics} hydrodynamics, target "
             f"{target:.2%} of max(|U|, 1e-3 L f); statuses: "
             + ", ".join(f"{k} {v}" for k, v in sorted(statuses.items())) + ".", ""]
    if ok:
        err = np.array([float(r["error"]) for r in ok])
        bound = np.array([float(r["bound"]) for r in ok])
        res = Counter(f"{r['n_nodes']} x {r['steps_per_cycle']}" for r in ok)
        worst = ok[int(np.argmax(err))]
        lines += [
            "| ok draws | within target | worst error | median error | largest bound "
            "| bound >= error |",
            "|---|---|---|---|---|---|",
            f"| {len(ok)} | {int(np.sum(err <= target))} | {err.max():.3%} | "
            f"{np.median(err):.3%} | {bound.max():.3%} | {int(np.sum(bound >= err))} |",
            "",
            f"Worst draw: {worst['mode']}, {worst['tail']}, {float(worst['viscosity']):.3g} Pa s, "
            f"{float(worst['frequency']):.3g} Hz, E {float(worst['youngs_modulus']):.3g} Pa, "
            f"L {float(worst['tail_length']) * 1e6:.0f} um, at {worst['n_nodes']} x "
            f"{worst['steps_per_cycle']}.",
            "",
            "Resolutions accepted (nodes x steps per period): "
            + ", ".join(f"{k}: {v}" for k, v in sorted(res.items())) + ".",
        ]
    for r in rows:
        if r["status"] == "timeout":
            lines.append(f"- not finished within the draw's budget: {r['mode']} {r['tail']} "
                         f"{float(r['viscosity']):.3g} Pa s {float(r['frequency']):.3g} Hz E "
                         f"{float(r['youngs_modulus']):.3g} L "
                         f"{float(r['tail_length']) * 1e6:.0f} um")
    off = [r for r in ok if float(r["error"]) > target]
    for r in off:
        lines.append(f"- beyond the target: {r['mode']} {r['tail']} {float(r['viscosity']):.3g} "
                     f"Pa s {float(r['frequency']):.3g} Hz E {float(r['youngs_modulus']):.3g} "
                     f"L {float(r['tail_length']) * 1e6:.0f} um: error {float(r['error']):.3%}")
    return "\n".join(lines) + "\n"


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--draws", type=int, default=40)
    ap.add_argument("--tail", choices=("beam", "rod", "both"), default="both")
    ap.add_argument("--target", type=float, default=0.005)
    ap.add_argument("--seed", type=int, default=2026)
    ap.add_argument("--hydrodynamics", choices=("rft", "nonlocal"), default="rft")
    ap.add_argument("--out", default="results")
    ap.add_argument("--draw-timeout", type=float, default=900.0,
                    help="wall-clock budget of one draw, s (default 900)")
    ap.add_argument("--one", default=None, help=argparse.SUPPRESS)  # a child: one draw (JSON)
    args = ap.parse_args(argv)
    if args.one is not None:
        print(json.dumps(evaluate(json.loads(args.one), args.target, args.hydrodynamics)))
        return
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tails = ("beam", "rod") if args.tail == "both" else (args.tail,)
    path = out / "accuracy_box.csv"
    rows = []
    if path.exists():
        with open(path) as fh:
            rows = list(csv.DictReader(fh))
    todo = list(draws(args.draws, tails, args.seed))[len(rows):]
    env = dict(os.environ, JAX_COMPILATION_CACHE_DIR=str((out / "jax-cache").resolve()),
               JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="1")
    for p in tqdm(todo, desc="draws"):
        cmd = [sys.executable, __file__, "--target", str(args.target), "--hydrodynamics",
               args.hydrodynamics, "--one", json.dumps(p)]
        try:
            child = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True,
                                   timeout=args.draw_timeout)
            rows.append(json.loads(child.stdout.strip().splitlines()[-1]))
        except subprocess.TimeoutExpired:
            rows.append({**p, "status": "timeout", "n_nodes": "", "steps_per_cycle": "",
                         "speed": float("nan"), "reference": float("nan"),
                         "error": float("nan"), "bound": float("nan")})
        text = ",".join(FIELDS) + "\n" + "".join(
            ",".join(str(r[k]) for k in FIELDS) + "\n" for r in rows)
        atomic_write(path, text)
    text = summary(rows, args.target, args.hydrodynamics)
    print(text)
    atomic_write(out / "accuracy_box.md", text)


if __name__ == "__main__":
    main()
