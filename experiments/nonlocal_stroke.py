"""The same stroke under three hydrodynamic models: how much faster the nonlocal Stokes flow
(regularized Stokeslets on the head's surface and along the tail, `rsj.Nonlocal`) swims than
resistive-force theory.

One period of `rsj.simulate` at the paper's robot, 1 Pa s, 1 Hz (planar and helical fields,
both tail models; the rod is the one that matters at the paper's +/-45 degree fields) gives the
body-frame tail shapes and the head's rotation; `rsj.stroke_speed` then swims that stroke under
- RFT: the paper's Eq 5 on the tail, the head's resistance by Eqs 12-13 (`head_model="paper"`)
  or the exact spheroid (`"exact"`, the simulator's default);
- the tail's nonlocal self-interaction beside the exact head, no head-tail interaction
  (`Nonlocal(head_tail_interaction=False)`);
- the full nonlocal model (`hydrodynamics="nonlocal"`), and (not with --quick) at twice the
  resolution, whose difference bounds the default's discretisation error.
Prints and writes a markdown table (default results/nonlocal_stroke.md; `docs/generate.py
--only nonlocal_stroke` writes docs/generated/nonlocal_stroke.md).

    .venv/bin/python experiments/nonlocal_stroke.py [--quick] [--out DIR]
"""

import argparse
import os
import sys
import time
from pathlib import Path

import jax

import robosperm_jax as rsj

sys.path.insert(0, os.path.dirname(__file__))
from _common import atomic_write  # noqa: E402

jax.config.update("jax_enable_x64", True)

REFINED = rsj.Nonlocal(head_points=800, tail_points=384)


def speeds(robot, fluid, res, refined):
    """{model: mean speed, um/s} of the simulated period `res` under each model."""
    args = (robot, fluid, res.time, res.tail_shape, res.orientation)
    out = {
        "simulate": float(res.mean_speed),
        "rft_paper": float(rsj.stroke_speed(*args, head_model="paper").mean_speed),
        "rft_exact": float(rsj.stroke_speed(*args, head_model="exact").mean_speed),
        "nonlocal_tail": float(rsj.stroke_speed(
            *args, hydrodynamics=rsj.Nonlocal(head_tail_interaction=False)).mean_speed),
        "nonlocal": float(rsj.stroke_speed(*args, hydrodynamics="nonlocal").mean_speed),
    }
    if refined:
        out["nonlocal_refined"] = float(rsj.stroke_speed(*args, hydrodynamics=REFINED)
                                        .mean_speed)
    return {k: v * 1e6 for k, v in out.items()}


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="the rod tail only, no refined nonlocal column")
    ap.add_argument("--out", default="results", help="folder of nonlocal_stroke.md")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=1.0)
    tail_models = ("rod",) if args.quick else ("rod", "small_deflection")
    default = rsj.Nonlocal()
    command = f"python experiments/nonlocal_stroke.py{' --quick' if args.quick else ''}"
    lines = [
        "# One stroke, three hydrodynamic models", "",
        f"`{command}`. The paper's robot at 1 Pa s, 1 Hz: one period of `rsj.simulate` "
        "(default `SimConfig`, 33 samples) swum again by `rsj.stroke_speed` with the head's "
        "rotation prescribed. Speeds in um/s. Nonlocal: "
        f"{default.head_points} head points, {default.tail_points} tail "
        f"{'links' if default.tail_profile == 'spheroidal' else 'points'} "
        f"({default.tail_profile} blob)"
        + ("" if args.quick else f"; refined: {REFINED.head_points} and "
           f"{REFINED.tail_points}") + ".", ""]
    head = ("| tail model | mode | simulate | RFT, Eqs 12-13 head | RFT, exact head | "
            "nonlocal tail, exact head | nonlocal | nonlocal / RFT exact | "
            "nonlocal / RFT Eqs 12-13 |")
    lines += [head + (" refined nonlocal |" if not args.quick else ""),
              "|---" * (9 + (not args.quick)) + "|"]
    t0 = time.perf_counter()
    for tail_model in tail_models:
        for mode in ("planar", "helical"):
            field = (rsj.PlanarField if mode == "planar" else rsj.HelicalField)(frequency=1.0)
            res = rsj.simulate(robot, fluid, field, rsj.SimConfig(tail_model=tail_model))
            u = speeds(robot, fluid, res, refined=not args.quick)
            row = (f"| {tail_model} | {mode} | {u['simulate']:.2f} | {u['rft_paper']:.2f} | "
                   f"{u['rft_exact']:.2f} | {u['nonlocal_tail']:.2f} | {u['nonlocal']:.2f} | "
                   f"{u['nonlocal'] / u['rft_exact']:.3f} | "
                   f"{u['nonlocal'] / u['rft_paper']:.3f} |")
            if not args.quick:
                row += (f" {u['nonlocal_refined']:.2f} "
                        f"({u['nonlocal'] / u['nonlocal_refined'] - 1:+.2%}) |")
            lines.append(row)
            print(row, flush=True)
    lines += ["", "The paper measured 18.9 (planar) and 38.1 (helical) um/s at 1 Pa s, 1 Hz "
              "(data/paper_measurements.csv). The nonlocal columns swim the RFT-simulated "
              "stroke, shaped by RFT forces on the tail; the robot's own stroke under "
              "nonlocal forces is `experiments/nonlocal_dynamics.py`'s.", "",
              f"Wall time {time.perf_counter() - t0:.0f} s."]
    text = "\n".join(lines) + "\n"
    atomic_write(out / "nonlocal_stroke.md", text)
    print(f"wrote {out / 'nonlocal_stroke.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
