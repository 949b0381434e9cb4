"""The nonlocal default across the SPEC parameter box: is 24 nodes within 1 % of converged
away from the paper's robot, and is the status the RFT one's?

At the box's corners (viscosity 0.05 / 20 Pa s, frequency 0.1 / 100 Hz, Young's modulus 1e7 /
1e10 Pa, tail length 100 / 1000 um; the soft-slow and stiff-fast diagonals, both modes) and at
the paper's robot, each tail model swims under `SimConfig(hydrodynamics="nonlocal")` at the
default 24 nodes and at 48 (the default spheroidal blob, 128 steps per period), beside the RFT
runs of the same point at the same two resolutions (the default configuration without error
control). The 24-to-48 change bounds the default's space error; the step's time error is the
RFT step's (same scheme).
Writes a markdown table (default results/nonlocal_box.md; `docs/generate.py --only
nonlocal_box` writes docs/generated/nonlocal_box.md), rewritten after every row, so that an
interrupted run keeps the rows it finished. The stiff-fast corner is the slow part: its
engine does not converge and the fallback's two long transients (about 2600 periods) run
before it is `not_converged`; a full run, beside other jobs on 2 cores, was stopped at 90 min.

    .venv/bin/python experiments/nonlocal_box.py [--quick] [--out DIR]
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
from _common import BOX_CORNERS as POINTS  # noqa: E402
from _common import atomic_write  # noqa: E402

jax.config.update("jax_enable_x64", True)


def speeds(runs):
    """The mean speeds (m/s) of `runs` (resolution: Result) if every one is ok, else None."""
    ok = all(r.status_name == "ok" for r in runs.values())
    return {n: float(r.mean_speed) for n, r in runs.items()} if ok else None


def change(u):
    return f"{u[24] / u[48] - 1:+.2%}" if u else "-"


def row(point, tail_model):
    mu, f, modulus, length, mode = point
    field = (rsj.PlanarField if mode == "planar" else rsj.HelicalField)(frequency=f)
    robot, fluid = rsj.Robot(youngs_modulus=modulus, tail_length=length), rsj.Fluid(viscosity=mu)
    runs = {n: rsj.simulate(robot, fluid, field, rsj.SimConfig(
        tail_model=tail_model, n_nodes=n, hydrodynamics="nonlocal"), throw=False)
        for n in (24, 48)}
    rft = {n: rsj.simulate(robot, fluid, field, rsj.SimConfig(
        tail_model=tail_model, n_nodes=n, accuracy=None), throw=False) for n in (24, 48)}
    u, u_rft = speeds(runs), speeds(rft)
    ratio = f"{u[24] / u_rft[24]:.3f}" if u and u_rft else "-"
    shown = f"{u[24] * 1e6:.4g} | {u[48] * 1e6:.4g}" if u else "- | -"
    sp = float(rsj.sperm_number(robot, fluid, f, mode))
    return (f"| {mu:g} | {f:g} | {modulus:.0e} | {length * 1e6:.0f} | {mode} | {sp:.1f} | "
            f"{tail_model} | {runs[24].status_name}, {runs[48].status_name} | {shown} | "
            f"{change(u)} | {rft[24].status_name}, {rft[48].status_name} | {change(u_rft)} | "
            f"{ratio} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the rod tail only")
    ap.add_argument("--out", default="results", help="folder of nonlocal_box.md")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tails = ("rod",) if args.quick else ("rod", "small_deflection")
    command = f"python experiments/nonlocal_box.py{' --quick' if args.quick else ''}"
    lines = ["# The nonlocal default across the parameter box", "",
             f"`{command}`. Nonlocal: `Nonlocal()` ({rsj.Nonlocal().tail_profile} blob, "
             f"{rsj.Nonlocal().head_points} head points), 128 steps per period; speeds in um/s; "
             "the change is U(24 nodes) / U(48 nodes) - 1, the same for RFT (the default "
             "configuration without error control, `accuracy=None`) beside it; Sp is the standard "
             "sperm number `rsj.sperm_number`; nonlocal / RFT at 24 nodes.", "",
             "| viscosity Pa s | f Hz | E Pa | L um | mode | Sp | tail | "
             "nonlocal status (24, 48) | U 24 nodes | U 48 nodes | change | "
             "RFT status (24, 48) | RFT change | nonlocal / RFT |",
             "|---" * 14 + "|"]
    t0 = time.perf_counter()
    cases = [(p, t) for p in POINTS for t in tails]
    for k, (point, tail_model) in enumerate(tqdm(cases, desc="box points")):
        lines.append(row(point, tail_model))
        print(lines[-1], flush=True)
        if k + 1 < len(cases):  # the rows so far, kept if the run is interrupted
            atomic_write(out / "nonlocal_box.md", "\n".join(
                lines + ["", f"Partial: {k + 1} of {len(cases)} rows, "
                         f"{time.perf_counter() - t0:.0f} s."]) + "\n")
    lines += ["", f"Wall time {time.perf_counter() - t0:.0f} s."]
    atomic_write(out / "nonlocal_box.md", "\n".join(lines) + "\n")
    print(f"wrote {out / 'nonlocal_box.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
