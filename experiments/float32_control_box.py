"""float32 under the default, error-controlled `SimConfig()` at the parameter box's corners
and two slowly aligning interior points (those of `float32_box.py`), against float64's
controlled speed: each row gives both statuses and resolutions, the float32 speed, its error
bound and its distance from float64, over max(|U|, 1e-3 L f). Prints a Markdown table.

    python experiments/float32_control_box.py
"""

import os
import sys
import time

import jax

import robosperm_jax as rsj

sys.path.insert(0, os.path.dirname(__file__))
from _common import BOX_CORNERS  # noqa: E402
from float32_box import INTERIOR, to_float32  # noqa: E402

jax.config.update("jax_enable_x64", True)


def row(point):
    mu, f, modulus, length, mode = point
    field = (rsj.PlanarField if mode == "planar" else rsj.HelicalField)(frequency=f)
    robot, fluid = rsj.Robot(youngs_modulus=modulus, tail_length=length), rsj.Fluid(viscosity=mu)
    t = time.time()
    r64 = rsj.simulate(robot, fluid, field, throw=False)
    r32 = rsj.simulate(to_float32(robot), to_float32(fluid), to_float32(field), throw=False)
    scale = max(abs(float(r64.mean_speed)), 1e-3 * length * f)
    apart = (float(r32.mean_speed) - float(r64.mean_speed)) / scale
    runs = [f"{r.status_name} {r.n_nodes}x{r.steps_per_cycle}" for r in (r64, r32)]
    return (f"| {mu:g} | {f:g} | {modulus:.0e} | {length * 1e6:.0f} | {mode} | {runs[0]} | "
            f"{runs[1]} | {float(r32.mean_speed) * 1e6:.4g} | "
            f"{float(r32.speed_error) / scale:.1e} | {apart:+.1e} | {time.time() - t:.0f} s |")


def main():
    print("| mu Pa s | f Hz | E Pa | L um | mode | float64 | float32 | U32 um/s | "
          "float32 bound / scale | (U32 - U64) / scale | time |")
    print("|---|---|---|---|---|---|---|---|---|---|---|")
    for point in list(BOX_CORNERS) + INTERIOR:
        print(row(point), flush=True)


if __name__ == "__main__":
    main()
