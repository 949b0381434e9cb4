"""Calibrate the unknown parameters to the paper's four measured 1-Hz speeds.

Weighted least-squares fits (`rsj.calibrate`, Levenberg-Marquardt, forward-mode Jacobian), the
field at the coils' largest strength (70 mT; only the product m B0 acts, so this is a choice of
units for m, whose physical bound is then 1.5e-9 A m^2):
- A, the defaults: what the paper does not give, the magnetic moment alone; the tail modulus
  stays at its measured 0.58 GPa and the sweep and cone angles at the SPEC's pi/4;
- B: the tail modulus freed as well, with its indentation prior 0.58 +/- 0.05 GPa;
- C, a diagnostic: the sweep and cone angles freed too, to show how far the model must be
  pushed towards the measurements.
Then fit A's predictions that were not fitted, beside the paper: frequency responses 1-8 Hz
at 1 and 5 Pa s, the frequency below which helical beats planar, the helical/planar speed ratio
at 2 Hz, and the wave amplitude and wavelength at 2 Hz.

Writes <out>/calibration.json, calibration.md and calibration.png (atomically);
`--tail-model rod` fits the large-deflection rod instead and writes calibration_rod.*;
`--tail-model rod --hydrodynamics nonlocal` the rod under nonlocal hydrodynamics
(`SimConfig(hydrodynamics="nonlocal")`), calibration_rod_nonlocal.*.
Run: `.venv/bin/python optimize/calibrate.py` (about 10 minutes at the default resolution on
two cores; `--quick` uses a coarse grid for a smoke test).
"""

import argparse
import json
import pathlib
import sys

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import equinox as eqx  # noqa: E402
import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from tqdm import tqdm  # noqa: E402

import robosperm_jax as rsj  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "experiments"))
from _common import (  # noqa: E402
    add_model_arguments,
    atomic_write,
    crossover,
    model_arguments,
    paper_rows,
    paper_value,
)

FITS = {
    "A": ("magnetic_moment",),
    "B": ("magnetic_moment", "youngs_modulus"),
    "C": ("magnetic_moment", "youngs_modulus", "sweep", "cone_angle"),
}
B0 = rsj.COIL_MAX_FIELD  # T
FREQUENCIES = np.arange(1.0, 9.0)  # Hz, the paper's Fig 4 and Fig 8 range
MODES = ("planar", "helical")


def measurements():
    return [rsj.SpeedMeasurement(mode=r["mode"], viscosity=float(r["viscosity_Pa_s"]),
                                 frequency=float(r["frequency_Hz"]), speed=float(r["value"]) * 1e-6,
                                 uncertainty=float(r["uncertainty"]) * 1e-6)
            for r in paper_rows("mean_speed")]


def run_fit(name, meas, config):
    bar = tqdm(desc=f"fit {name}", unit="step")

    def progress(step, chi2, values):
        bar.set_postfix(chi2=f"{chi2:.4g}")
        bar.update(1)

    res = rsj.calibrate(meas, planar=rsj.PlanarField(strength=B0),
                        helical=rsj.HelicalField(strength=B0), config=config, free=FITS[name],
                        callback=progress)
    bar.close()
    return res


def fitted_models(res):
    robot = rsj.Robot(**{k: v for k, v in res.values.items() if k in ("magnetic_moment",
                                                                       "youngs_modulus")})
    planar = rsj.PlanarField(strength=B0, sweep=res.values.get("sweep", np.pi / 4))
    helical = rsj.HelicalField(strength=B0, cone_angle=res.values.get("cone_angle", np.pi / 4))
    return robot, {"planar": planar, "helical": helical}


def predictions(res, config):
    robot, fields = fitted_models(res)
    out = {"frequency_response": {}}
    total = 2 * len(MODES) * len(FREQUENCIES)
    with tqdm(total=total, desc="frequency responses", unit="sim") as bar:
        for mu in (1.0, 5.0):
            for mode in MODES:
                done = [0]

                def step(n, done=done):
                    bar.update(n - done[0])
                    done[0] = n

                speeds, _, status = rsj.evaluate_designs(
                    robot, rsj.Fluid(viscosity=mu), fields[mode], config,
                    {"frequency": FREQUENCIES}, callback=step)
                out["frequency_response"][f"{mode}_{mu:g}"] = (speeds * 1e6).tolist()
                out.setdefault("status", {})[f"{mode}_{mu:g}"] = [
                    rsj.Status(int(c)).name for c in status]
    fr = out["frequency_response"]
    out["crossover_Hz"] = {f"{mu:g}": crossover(FREQUENCIES, fr[f"helical_{mu:g}"],
                                                fr[f"planar_{mu:g}"]) for mu in (1.0, 5.0)}
    fluid = rsj.Fluid(viscosity=1.0)
    waves = {}
    for mode in MODES:
        field = eqx.tree_at(lambda f: f.frequency, fields[mode], jnp.asarray(2.0))
        r = rsj.simulate(robot, fluid, field, config, throw=False)
        waves[mode] = {"speed_um_s": float(r.mean_speed) * 1e6,
                       "amplitude_um": float(r.wave_amplitude) * 1e6,
                       "wavelength_um": float(r.wavelength) * 1e6, "status": r.status_name}
    out["two_hz"] = waves
    out["ratio_2Hz"] = waves["helical"]["speed_um_s"] / waves["planar"]["speed_um_s"]
    return out


def fit_table(name, res, meas):
    lines = [f"### Fit {name}: free {', '.join(res.names)}", "",
             "| parameter | value | std | note |", "|---|---|---|---|"]
    for n in res.names:
        note = "at its bound" if n in res.at_bound else ""
        if n in res.prior_residuals:
            note = f"prior residual {res.prior_residuals[n]:+.2f} sigma"
        lines.append(f"| {n} | {res.values[n]:.4g} | {res.std[n]:.2g} | {note} |")
    lines += ["", f"m B0 = {res.values['magnetic_moment'] * B0:.3g} N m at B0 = {B0 * 1e3:g} mT "
              f"(physical bound {rsj.MAGNETIC_MOMENT_BOUND * rsj.COIL_MAX_FIELD:.3g} N m); "
              f"chi2 = {res.chi2:.4g} over {len(meas)} speeds"
              + (f" + {len(res.prior_residuals)} prior" if res.prior_residuals else ""), "",
              "| mode | viscosity (Pa s) | measured (um/s) | model (um/s) | residual (sigma) |",
              "|---|---|---|---|---|"]
    for m, p, r in zip(meas, res.predictions, res.residuals, strict=True):
        lines.append(f"| {m.mode} | {m.viscosity:g} | {m.speed * 1e6:.1f} +/- "
                     f"{m.uncertainty * 1e6:.1f} | {p * 1e6:.2f} | {r:+.1f} |")
    return lines


def prediction_table(pred):
    fr = pred["frequency_response"]
    lines = ["### Predictions of fit A that were not fitted", "",
             "| quantity | model | paper |", "|---|---|---|"]
    for mu in (1.0, 5.0):
        c = pred["crossover_Hz"][f"{mu:g}"]
        paper = paper_value("crossover_frequency_helical_faster_below", "both", mu)
        lines.append(f"| helical faster below, {mu:g} Pa s (Hz) | "
                     f"{'none in 1-8 Hz' if c is None else f'{c:.2f}'} | {paper} |")
    lines.append(f"| speed ratio helical/planar at 2 Hz, 1 Pa s | {pred['ratio_2Hz']:.2f} | "
                 f"{paper_value('speed_ratio_helical_over_planar', 'switch')} |")
    for mode in MODES:
        w = pred["two_hz"][mode]
        lines.append(f"| {mode} wave amplitude at 2 Hz (um) | {w['amplitude_um']:.1f} | "
                     f"{paper_value('wave_amplitude', mode)} |")
        lines.append(f"| {mode} wavelength at 2 Hz (um) | {w['wavelength_um']:.0f} | "
                     f"{paper_value('wavelength', mode)} |")
    lines += ["", "Frequency responses (um/s):", "",
              "| f (Hz) | " + " | ".join(f"{m} {mu:g} Pa s" for mu in (1.0, 5.0) for m in MODES)
              + " |", "|---" * 5 + "|"]
    for i, f in enumerate(FREQUENCIES):
        lines.append(f"| {f:g} | " + " | ".join(f"{fr[f'{m}_{mu:g}'][i]:.2f}" for mu in (1.0, 5.0)
                                                for m in MODES) + " |")
    return lines


def plot(pred, meas, path):
    fig, axes = plt.subplots(1, 2, figsize=(10, 4), sharey=False)
    for ax, mu in zip(axes, (1.0, 5.0), strict=True):
        for mode, c in zip(MODES, ("tab:blue", "tab:orange"), strict=True):
            ax.plot(FREQUENCIES, pred["frequency_response"][f"{mode}_{mu:g}"], "o-", color=c,
                    label=f"model (fit A), {mode}")
            for m in meas:
                if m.mode == mode and m.viscosity == mu:
                    ax.errorbar([m.frequency], [m.speed * 1e6], yerr=[m.uncertainty * 1e6],
                                fmt="s", color=c, mfc="white", capsize=3,
                                label=f"measured, {mode}")
        ax.set_title(f"{mu:g} Pa s")
        ax.set_xlabel("frequency (Hz)")
        ax.set_ylabel("mean speed (um/s)")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path.with_suffix(".tmp.png"), dpi=120)
    plt.close(fig)
    path.with_suffix(".tmp.png").replace(path)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--out", default=str(ROOT / "results"), help="output folder")
    ap.add_argument("--quick", action="store_true", help="coarse grid (16 nodes, 128 steps)")
    add_model_arguments(ap)  # calibration_rod.*, calibration_rod_nonlocal.*
    args = ap.parse_args()
    model, stem, model_suffix = model_arguments(args, "calibration")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res = dict(n_nodes=16, steps_per_cycle=128) if args.quick else {}
    config = rsj.SimConfig(**model, **res)
    meas = measurements()
    fits = {name: run_fit(name, meas, config) for name in FITS}
    pred = predictions(fits["A"], config)
    md = ["# Calibration to the paper's 1-Hz speeds", "",
          f"Command: `.venv/bin/python optimize/calibrate.py{' --quick' if args.quick else ''}"
          f"{model_suffix}`; "
          f"SimConfig(n_nodes={config.n_nodes}, steps_per_cycle={config.steps_per_cycle}), "
          f"{args.tail_model.replace('_', '-')} tail model, {args.hydrodynamics} "
          "hydrodynamics, float64.", ""]
    for name, res in fits.items():
        md += fit_table(name, res, meas) + [""]
    md += prediction_table(pred)
    record = {
        "config": {"n_nodes": config.n_nodes, "steps_per_cycle": config.steps_per_cycle,
                   "tail_model": config.tail_model, "hydrodynamics": args.hydrodynamics},
        "fits": {name: {"free": list(r.names), "values": r.values, "std": r.std,
                        "at_bound": list(r.at_bound), "chi2": r.chi2,
                        "residuals": r.residuals.tolist(), "prior_residuals": r.prior_residuals,
                        "predictions_um_s": (r.predictions * 1e6).tolist(),
                        "n_transient": list(r.n_transient)} for name, r in fits.items()},
        "predictions_fit_A": pred,
        "frequencies_Hz": FREQUENCIES.tolist(),
    }
    atomic_write(out / f"{stem}.json", json.dumps(record, indent=2))
    atomic_write(out / f"{stem}.md", "\n".join(md) + "\n")
    plot(pred, meas, out / f"{stem}.png")
    print("\n".join(md))
    print(f"wrote {out / stem}.json, .md, .png")


if __name__ == "__main__":
    main()
