"""float32 across the SPEC parameter box: does the periodic-orbit engine converge, and how far
is its speed from float64's?

At the box's corners and the paper's robot (`_common.BOX_CORNERS`), and at two slowly
aligning points of the paper's robot (5 Pa s, 4 Hz planar; 10 Pa s, 8 Hz helical), each tail
model runs at the default resolution without error control (`SimConfig(accuracy=None)`)
twice in a float64 session: with float64 parameters and with the same parameters cast to
float32 (which makes the whole run float32). The float32 solve stops at its rounding floor
(residual 3e-4) and the reported period is accepted up to 1e-3 (`PeriodicOrbit.acceptance`).
Both runs also bound their orbit's error (`PeriodicOrbit(error_check=True, max_error=inf)`:
`Result.orbit_error`, the residual, at least the tolerance, times the period map's
amplification; reported, not judged, and nothing else changes). The table gives both
statuses, the float32 run's reported residual and Anderson iterations, both bounds, and the
float32 speed's difference from float64's as a fraction of max(|U|, 1e-3 L f), the scale
every tolerance of the library is a fraction of.
Writes a markdown table (default results/float32_box.md; `docs/generate.py --only
float32_box` writes docs/generated/float32_box.md).

    .venv/bin/python experiments/float32_box.py [--quick] [--out DIR]
"""

import argparse
import os
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
from tqdm import tqdm

import robosperm_jax as rsj

sys.path.insert(0, os.path.dirname(__file__))
from _common import BOX_CORNERS, atomic_write  # noqa: E402

jax.config.update("jax_enable_x64", True)


def to_float32(module):
    """`module` with every floating-point leaf cast to float32."""
    return jax.tree_util.tree_map(
        lambda x: jnp.asarray(x, jnp.float32) if jnp.issubdtype(jnp.asarray(x).dtype,
                                                                jnp.floating) else x, module)


# Slowly aligning points of the paper's robot, where float32's bound approaches its limit.
INTERIOR = [(5.0, 4.0, 0.58e9, 300e-6, "planar"), (10.0, 8.0, 0.58e9, 300e-6, "helical")]


def row(point, tail_model):
    mu, f, modulus, length, mode = point
    field = (rsj.PlanarField if mode == "planar" else rsj.HelicalField)(frequency=f)
    robot, fluid = rsj.Robot(youngs_modulus=modulus, tail_length=length), rsj.Fluid(viscosity=mu)
    config = rsj.SimConfig(tail_model=tail_model, accuracy=None, steady_state=rsj.PeriodicOrbit(
        error_check=True, max_error=float("inf")))
    r64 = rsj.simulate(robot, fluid, field, config, throw=False)
    r32 = rsj.simulate(to_float32(robot), to_float32(fluid), to_float32(field), config,
                       throw=False)
    rel = "-"
    if r64.status_name == r32.status_name == "ok":
        u64, u32 = float(r64.mean_speed), float(r32.mean_speed)
        value = (u32 - u64) / max(abs(u64), 1e-3 * length * f)
        flag = "**" if abs(value) > 0.01 else ""
        rel = f"{flag}{value:+.1e}{flag}"
    return (f"| {mu:g} | {f:g} | {modulus:.0e} | {length * 1e6:.0f} | {mode} | {tail_model} | "
            f"{r64.status_name} | {r32.status_name} | {float(r32.orbit_residual):.1e} | "
            f"{int(r32.orbit_iterations)} | {float(r32.orbit_error):.1e} | "
            f"{float(r64.orbit_error):.1e} | {float(r64.mean_speed) * 1e6:.4g} | {rel} |")


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="the small-deflection tail only")
    ap.add_argument("--out", default="results", help="folder of float32_box.md")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    tails = ("small_deflection",) if args.quick else ("small_deflection", "rod")
    command = f"python experiments/float32_box.py{' --quick' if args.quick else ''}"
    lines = ["# float32 across the parameter box", "",
             f"`{command}`. `SimConfig(accuracy=None)` (24 nodes, 128 steps per period); the "
             "float32 run's status, the residual of its reported period (accepted up to 1e-3), "
             "its Anderson iterations, the orbit error bounds of both runs "
             "(`Result.orbit_error`, reported, not judged); U in um/s (float64); the float32 "
             "speed minus float64's over max(|U|, 1e-3 L f) (bold: more than 1 %).", "",
             "| viscosity Pa s | f Hz | E Pa | L um | mode | tail | float64 status | "
             "float32 status | float32 residual | iterations | float32 bound | float64 bound "
             "| U | (float32 - float64) / max(U, 1e-3 L f) |",
             "|---" * 14 + "|"]
    t0 = time.perf_counter()
    cases = [(p, t) for p in BOX_CORNERS + INTERIOR for t in tails]
    for point, tail_model in tqdm(cases, desc="box points"):
        lines.append(row(point, tail_model))
        print(lines[-1], flush=True)
    lines += ["", f"Wall time {time.perf_counter() - t0:.0f} s."]
    atomic_write(out / "float32_box.md", "\n".join(lines) + "\n")
    print(f"wrote {out / 'float32_box.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
