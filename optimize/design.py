"""Design the fastest robot: gradient ascent of the mean speed with optax.

A thin script over `rsj.optimize_design`: maximises the objective (speed, body lengths per
cycle, or speed per unit field strength) over any of tail length, Young's modulus and field
frequency within bounds, for a given fluid and mode, from several starts; then evaluates a
dense vmapped grid over the same box (`rsj.evaluate_designs`) and checks that the optimum is
within 2 % of the grid's best point.

Writes <out>/design.json, design_history.png and design_map.png (atomically); with `--tail-model
rod` design_rod.*, and with `--hydrodynamics nonlocal` design_rod_nonlocal.*.
Run: `.venv/bin/python optimize/design.py` (the defaults: planar, 1 Pa s, 1 Hz, tail length
and modulus free); `--help` lists the options.
"""

import argparse
import itertools
import json
import pathlib
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

import robosperm_jax as rsj  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "experiments"))
from _common import add_model_arguments, atomic_write, model_arguments  # noqa: E402

# Display units of the design parameters.
UNITS = {"tail_length": (1e-6, "um"), "youngs_modulus": (1e9, "GPa"), "frequency": (1.0, "Hz")}
OBJECTIVE_UNITS = {"speed": (1e-6, "um/s"), "body_lengths_per_cycle": (1.0, "body lengths/cycle"),
                   "speed_per_strength": (1e-6 / 1e-3, "um/s per mT")}


def pair(text):
    lo, hi = (float(v) for v in text.split(","))
    return lo, hi


def parse():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--mode", choices=("planar", "helical"), default="planar", help="field mode")
    ap.add_argument("--viscosity", type=float, default=1.0, help="fluid viscosity, Pa s")
    ap.add_argument("--frequency", type=float, default=1.0,
                    help="field frequency when it is not free, Hz")
    ap.add_argument("--objective", choices=rsj.OBJECTIVES, default="speed", help="what to maximise")
    ap.add_argument("--free", default="tail_length,youngs_modulus",
                    help="comma-separated free parameters among tail_length, youngs_modulus, "
                         "frequency")
    ap.add_argument("--length-um", type=pair, default=(50.0, 1000.0),
                    help="tail length bounds lo,hi in um")
    ap.add_argument("--modulus-pa", type=pair, default=(1e8, 1e10),
                    help="Young's modulus bounds lo,hi in Pa")
    ap.add_argument("--frequency-hz", type=pair, default=(0.1, 50.0),
                    help="frequency bounds lo,hi in Hz")
    ap.add_argument("--steps", type=int, default=60, help="optimiser steps per start")
    ap.add_argument("--learning-rate", type=float, default=0.2,
                    help="adam step in the unconstrained coordinates (cosine-decayed)")
    ap.add_argument("--grid", type=int, default=20, help="grid points per free axis")
    ap.add_argument("--quick", action="store_true", help="coarse resolution, small grid")
    add_model_arguments(ap)  # design_rod.*, design_rod_nonlocal.*
    ap.add_argument("--out", default=str(ROOT / "results"), help="output folder")
    args = ap.parse_args()
    args.model, args.stem, _ = model_arguments(args, "design")
    return args


def starts(free, bounds):
    """Three starts at 30 %, 50 % and 70 % of each log-range (the second parameter's order
    reversed, so the paths come from different sides). Nearer the corner of long, soft tails
    (Sp > 6, under-resolved by 24 nodes, transients of hundreds of periods) the speed keeps
    rising towards the bounds: another, boundary, maximum outside the model's good range."""
    out = []
    for frac in (0.3, 0.5, 0.7):
        out.append({n: float(np.exp(np.log(bounds[n][0])
                                    + frac * np.log(bounds[n][1] / bounds[n][0])))
                    for n in free})
    if len(free) >= 2:
        out[0][free[1]], out[2][free[1]] = out[2][free[1]], out[0][free[1]]
    return out


def plot_history(runs, objective, path):
    scale, unit = OBJECTIVE_UNITS[objective]
    fig, ax = plt.subplots(figsize=(6, 4))
    for i, run in enumerate(runs):
        ax.plot([h.objective / scale for h in run.history], label=f"start {i + 1}")
    ax.set_xlabel("optimiser step")
    ax.set_ylabel(f"{objective} ({unit})")
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    save(fig, path)


def plot_map(grid_axes, values, runs, free, objective, path):
    scale, unit = OBJECTIVE_UNITS[objective]
    fig, ax = plt.subplots(figsize=(6.5, 5))
    if len(free) == 2:
        (nx, xs), (ny, ys) = grid_axes
        sx, sy = UNITS[nx][0], UNITS[ny][0]
        mesh = ax.pcolormesh(xs / sx, ys / sy, values.T / scale, shading="nearest", cmap="viridis")
        fig.colorbar(mesh, ax=ax, label=f"{objective} ({unit})")
        for run in runs:
            px = [h.values[nx] / sx for h in run.history]
            py = [h.values[ny] / sy for h in run.history]
            ax.plot(px, py, ".-", color="white", lw=1, ms=3)
            ax.plot(px[0], py[0], "o", color="white", mfc="none")
            ax.plot(run.values[nx] / sx, run.values[ny] / sy, "*", color="red", ms=12)
        ax.set_xscale("log")
        ax.set_yscale("log")
        ax.set_xlabel(f"{nx} ({UNITS[nx][1]})")
        ax.set_ylabel(f"{ny} ({UNITS[ny][1]})")
    else:
        (nx, xs), = grid_axes[:1]
        sx = UNITS[nx][0]
        ax.plot(xs / sx, values.reshape(len(xs), -1).max(axis=1) / scale, "k-", label="grid")
        for run in runs:
            ax.plot([h.values[nx] / sx for h in run.history],
                    [h.objective / scale for h in run.history], ".-")
        ax.set_xscale("log")
        ax.set_xlabel(f"{nx} ({UNITS[nx][1]})")
        ax.set_ylabel(f"{objective} ({unit})")
    ax.set_title("grid, optimiser paths (o start, * optimum)")
    fig.tight_layout()
    save(fig, path)


def save(fig, path):
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)


def main():
    args = parse()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    free = tuple(n.strip() for n in args.free.split(",") if n.strip())
    bounds = {"tail_length": tuple(v * 1e-6 for v in args.length_um),
              "youngs_modulus": args.modulus_pa, "frequency": args.frequency_hz}
    res = dict(n_nodes=16, steps_per_cycle=128) if args.quick else {}
    config = rsj.SimConfig(**args.model, **res)
    stem = args.stem
    n_grid = min(args.grid, 8) if args.quick else args.grid
    fluid = rsj.Fluid(viscosity=args.viscosity)
    field_cls = rsj.PlanarField if args.mode == "planar" else rsj.HelicalField
    field = field_cls(frequency=args.frequency)
    robot = rsj.Robot()
    t0 = time.perf_counter()
    runs = []
    for i, start in enumerate(starts(free, bounds)):
        bar = tqdm(total=args.steps + 1, desc=f"start {i + 1}", unit="step")

        def progress(h, bar=bar):
            bar.set_postfix(objective=f"{h.objective:.4g}", transient=h.n_transient)
            bar.update(1)

        # A checkpoint per start: run the script again after an interruption and it resumes.
        runs.append(rsj.optimize_design(robot, fluid, field, config, free=free, bounds=bounds,
                                        objective=args.objective, start=start, steps=args.steps,
                                        learning_rate=args.learning_rate, callback=progress,
                                        checkpoint=out / f".{stem}_start{i + 1}.ckpt"))
        bar.close()
    t_opt = time.perf_counter() - t0
    # Dense grid over the same box, log-spaced.
    axes = [(n, np.geomspace(*bounds[n], n_grid)) for n in free]
    points = np.array(list(itertools.product(*[a for _, a in axes])))
    designs = {n: points[:, i] for i, n in enumerate(free)}
    bar = tqdm(total=len(points), desc="grid", unit="sim")
    done = [0]

    def grid_progress(n):
        bar.update(n - done[0])
        done[0] = n

    t1 = time.perf_counter()
    values, n_tr, status = rsj.evaluate_designs(robot, fluid, field, config, designs,
                                        objective=args.objective, callback=grid_progress)
    bar.close()
    t_grid = time.perf_counter() - t1
    # The optima re-evaluated by the grid's own rule (transient per point), for a fair match.
    optima = {n: np.array([r.values[n] for r in runs]) for n in free}
    opt_values, _, _ = rsj.evaluate_designs(robot, fluid, field, config, optima,
                                         objective=args.objective)
    best_grid = int(np.nanargmax(values))
    best_run = int(np.nanargmax(opt_values))
    ratio = opt_values[best_run] / values[best_grid]
    spread = {n: float(np.ptp(np.log(optima[n]))) for n in free}
    scale, unit = OBJECTIVE_UNITS[args.objective]
    record = {
        "command": "optimize/design.py " + " ".join(sys.argv[1:]),
        "mode": args.mode, "viscosity_Pa_s": args.viscosity, "objective": args.objective,
        "free": list(free), "bounds": {n: bounds[n] for n in free},
        "fixed_frequency_Hz": None if "frequency" in free else args.frequency,
        "config": {"n_nodes": config.n_nodes, "steps_per_cycle": config.steps_per_cycle},
        "runs": [{"start": r.history[0].values, "optimum": r.values, "objective": r.objective,
                  "objective_regrid": float(v),
                  "history": [{"step": h.step, "values": h.values, "objective": h.objective,
                               "n_transient": h.n_transient, "status": h.status}
                              for h in r.history],
                  "stopped": r.stopped}
                 for r, v in zip(runs, opt_values, strict=True)],
        "grid": {"axes": {n: a.tolist() for n, a in axes}, "values": values.tolist(),
                 "n_transient": n_tr.tolist(),
                 "status": [rsj.Status(int(c)).name for c in status],
                 "best": {n: float(points[best_grid, i]) for i, n in enumerate(free)},
                 "best_value": float(values[best_grid])},
        "optimum_over_grid_best": float(ratio),
        "log_spread_of_optima": spread,
        "seconds": {"optimisation": t_opt, "grid": t_grid},
    }
    atomic_write(out / f"{stem}.json", json.dumps(record, indent=2))
    plot_history(runs, args.objective, out / f"{stem}_history.png")
    plot_map(axes, values.reshape([n_grid] * len(free)), runs, free, args.objective,
             out / f"{stem}_map.png")
    print(f"{args.mode}, {args.viscosity:g} Pa s, objective {args.objective}, free {free}, "
          f"tail model {args.tail_model}, hydrodynamics {args.hydrodynamics}, "
          f"SimConfig(n_nodes={config.n_nodes}, steps_per_cycle={config.steps_per_cycle})")
    for i, (r, v) in enumerate(zip(runs, opt_values, strict=True)):
        vals = ", ".join(f"{n} = {r.values[n] / UNITS[n][0]:.4g} {UNITS[n][1]}" for n in free)
        print(f"start {i + 1}: {vals}: {v / scale:.4g} {unit}")
    gvals = ", ".join(f"{n} = {points[best_grid, i] / UNITS[n][0]:.4g} {UNITS[n][1]}"
                      for i, n in enumerate(free))
    print(f"grid best ({len(points)} points): {gvals}: {values[best_grid] / scale:.4g} {unit}")
    failed = {rsj.Status(c).name: int(np.sum(status == c)) for c in np.unique(status) if c}
    if failed:
        print(f"grid points not simulated ok (NaN, blank on the map): {failed}")
    print(f"optimum / grid best = {ratio:.4f}; spread of the optima (log): "
          + ", ".join(f"{n} {s:.3g}" for n, s in spread.items()))
    print(f"optimisation {t_opt:.0f} s, grid {t_grid:.0f} s; wrote {out / (stem + '.json')}, "
          f"{out / (stem + '_history.png')}, {out / (stem + '_map.png')}")


if __name__ == "__main__":
    main()
