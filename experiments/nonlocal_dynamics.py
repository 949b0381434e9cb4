"""The robot swimming under nonlocal hydrodynamics: its own stroke, shaped by nonlocal forces
(`SimConfig(hydrodynamics="nonlocal")`, the rod tail), against resistive-force theory.

Three tables, written to one markdown file (default results/nonlocal_dynamics.md;
`docs/generate.py --only nonlocal_dynamics` writes docs/generated/nonlocal_dynamics.md):
- speeds: the paper's robot with the rod tail at 1 and 5 Pa s, both modes, at the frequencies
  `--frequencies`, under the paper's RFT (Eqs 12-13 head), RFT with the exact head and the
  nonlocal step, all three at the default resolution (24 nodes, 128 steps per period, no error
  control, which nonlocal runs do not have; the nonlocal head at `Nonlocal().head_points`),
  with the measured speeds where the paper has them (the crossovers: where helical overtakes
  planar);
- convergence: the nonlocal mean speed at 1 Pa s, 1 Hz, planar, against the links (24, 48,
  96 nodes) and the head's points, with `stroke_speed`'s surface-and-line solve of each
  simulated stroke beside it;
- cost: one simulation-step of the nonlocal step against the RFT step, jitted as one
  `lax.scan`, alone (B = 1) and vmapped over 16 frequencies.

    .venv/bin/python experiments/nonlocal_dynamics.py [--quick] [--out DIR]
"""

import argparse
import os
import platform
import sys
import time
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

import robosperm_jax as rsj

sys.path.insert(0, os.path.dirname(__file__))
from _common import atomic_write, measured_speeds  # noqa: E402

jax.config.update("jax_enable_x64", True)

MODELS = {  # column name: SimConfig keywords beside tail_model="rod"
    "RFT, Eqs 12-13 head": dict(head_model="paper"),
    "RFT, exact head": dict(),
    "nonlocal": dict(hydrodynamics="nonlocal"),
}
FIELDS = {"planar": rsj.PlanarField, "helical": rsj.HelicalField}


def speed_table(robot, frequencies, viscosities):
    measured = measured_speeds(1.0)
    lines = ["### Speeds, um/s", "",
             "| viscosity Pa s | f Hz | mode | " + " | ".join(MODELS) +
             " | nonlocal / RFT exact | measured |", "|---" * (5 + len(MODELS)) + "|"]
    for mu in viscosities:
        fluid = rsj.Fluid(viscosity=mu)
        for f in frequencies:
            for mode, field_type in FIELDS.items():
                u = {}
                for name, kw in MODELS.items():
                    res = rsj.simulate(robot, fluid, field_type(frequency=f),
                                       rsj.SimConfig(tail_model="rod", accuracy=None, **kw))
                    u[name] = (float(res.mean_speed) * 1e6 if res.status_name == "ok"
                               else float("nan"))
                m = measured.get((mode, mu)) if f == 1.0 else None
                row = (f"| {mu:g} | {f:g} | {mode} | "
                       + " | ".join(f"{u[n]:.2f}" for n in MODELS)
                       + f" | {u['nonlocal'] / u['RFT, exact head']:.3f} | "
                       + (f"{m[0]:.1f} +/- {m[1]:.1f}" if m else "") + " |")
                lines.append(row)
                print(row, flush=True)
    return lines


def convergence_table(robot, resolutions):
    fluid, field = rsj.Fluid(viscosity=1.0), rsj.PlanarField()
    lines = ["### Convergence, 1 Pa s, 1 Hz, planar", "",
             "| nodes | head points | mean speed um/s | wave amplitude um | "
             "`stroke_speed` nonlocal of the stroke um/s | ratio |", "|---" * 6 + "|"]
    for nodes, head in resolutions:
        config = rsj.SimConfig(tail_model="rod", n_nodes=nodes,
                               hydrodynamics=rsj.Nonlocal(head_points=head))
        res = rsj.simulate(robot, fluid, field, config)
        stroke = rsj.stroke_speed(robot, fluid, res.time, res.tail_shape, res.orientation,
                                  hydrodynamics="nonlocal")
        u, us = float(res.mean_speed) * 1e6, float(stroke.mean_speed) * 1e6
        row = (f"| {nodes} | {head} | {u:.3f} | {float(res.wave_amplitude) * 1e6:.2f} | "
               f"{us:.3f} | {u / us:.4f} |")
        lines.append(row)
        print(row, flush=True)
    return lines


def _per_step(config, batch, repeats=5):
    """Seconds per simulation-step: one jitted, vmapped scan, the difference of 640 and 128
    steps (start-up and the head's set-up cancel)."""
    from robosperm_jax._integrate import initial_state
    from robosperm_jax._simulate import tail_setup

    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=1.0)

    def program(n_steps):
        def one(f):
            field = rsj.PlanarField(frequency=f)
            _, _, step = tail_setup(robot, fluid, field, config, jnp.float64)
            state = initial_state(field, config.n_nodes - 1, jnp.float64)
            end, _ = jax.lax.scan(lambda c, k: (step(c, k), None), state,
                                  3 + jnp.arange(n_steps))
            return end.phi
        return jax.jit(jax.vmap(one))

    freqs = jnp.linspace(0.5, 8.0, batch)
    times = []
    for n in (128, 640):
        fn = program(n)
        jax.block_until_ready(fn(freqs))
        runs = []
        for _ in range(repeats):
            t = time.perf_counter()
            jax.block_until_ready(fn(freqs))
            runs.append(time.perf_counter() - t)
        times.append(np.median(runs))
    return (times[1] - times[0]) / (512 * batch)


def cost_table(head_points):
    lines = ["### Cost of one step, 24 nodes, float64", "",
             "| step | B = 1, us | ratio to RFT | B = 16, us per point | ratio to RFT |",
             "|---" * 5 + "|"]
    rft = {b: _per_step(rsj.SimConfig(tail_model="rod"), b) for b in (1, 16)}
    lines.append(f"| RFT (rod) | {rft[1] * 1e6:.0f} | 1 | {rft[16] * 1e6:.0f} | 1 |")
    for head in head_points:
        config = rsj.SimConfig(tail_model="rod", hydrodynamics=rsj.Nonlocal(head_points=head))
        c = {b: _per_step(config, b) for b in (1, 16)}
        row = (f"| nonlocal, {head} head points | {c[1] * 1e6:.0f} | {c[1] / rft[1]:.1f} | "
               f"{c[16] * 1e6:.0f} | {c[16] / rft[16]:.1f} |")
        lines.append(row)
        print(row, flush=True)
    return lines


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true",
                    help="1 Hz at 1 Pa s only; convergence at 24 and 48 nodes; one cost row")
    ap.add_argument("--frequencies", default="1,2,4,6,8", help="Hz, comma-separated")
    ap.add_argument("--out", default="results", help="folder of nonlocal_dynamics.md")
    args = ap.parse_args(argv)
    out = Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robot = rsj.Robot()
    t0 = time.perf_counter()
    command = "python experiments/nonlocal_dynamics.py" + (" --quick" if args.quick else "")
    lines = ["# The robot's own stroke under nonlocal hydrodynamics", "",
             f"`{command}`, {platform.machine()}, {os.cpu_count()} CPUs. The rod tail at the "
             "default resolution (24 nodes, 128 steps per period), no error control; nonlocal: "
             f"`Nonlocal().head_points` = {rsj.Nonlocal().head_points} head points, the tail "
             f"resolved by its links ({rsj.Nonlocal().tail_profile} blob). Measured speeds: "
             "data/paper_measurements.csv (1 Hz).", ""]
    if args.quick:
        lines += speed_table(robot, [1.0], [1.0]) + [""]
        lines += convergence_table(robot, [(24, 200), (48, 200)]) + [""]
        lines += cost_table([rsj.Nonlocal().head_points]) + [""]
    else:
        freqs = [float(f) for f in args.frequencies.split(",")]
        lines += speed_table(robot, freqs, [1.0, 5.0]) + [""]
        lines += convergence_table(robot, [(24, 100), (24, 200), (24, 400), (24, 800),
                                           (48, 400), (96, 400)]) + [""]
        lines += cost_table([100, 200, 400]) + [""]
    lines += [f"Wall time {time.perf_counter() - t0:.0f} s."]
    atomic_write(out / "nonlocal_dynamics.md", "\n".join(lines) + "\n")
    print(f"wrote {out / 'nonlocal_dynamics.md'}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
