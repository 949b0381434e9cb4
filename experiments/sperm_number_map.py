"""Sperm-number maps and the paper's Fig 7.

1. The dimensionless mean speed, U / (L f) (L the tail) and body lengths per cycle
   U / ((L + head) f), against the standard sperm number Sp = L (C_n 2 pi f / E I)^(1/4), for
   both modes, with Sp varied three ways: frequency, viscosity and tail modulus (one `rsj.sweep`
   over all three). Do the points collapse on one curve per mode, and where is its maximum
   (the paper: Sp = 2.1 is optimal)?
2. Fig 7: Sp against frequency at 0.1, 1, 5 and 10 Pa s, with the Sp = 2.1 line and the
   frequency where each mode reaches it, in both conventions (standard and the paper's printed
   formula, SPEC 1.9), beside the paper's values.

Writes <out>/sperm_number_map.{nc,csv,md,png} and <out>/fig7_sperm_number.png.
Run: `.venv/bin/python experiments/sperm_number_map.py` (`--quick` for a coarse grid).
"""

import argparse
import pathlib

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _common import (  # noqa: E402
    ROOT,
    add_model_arguments,
    atomic_write,
    model_arguments,
    paper_rows,
)
from tqdm import tqdm  # noqa: E402

import robosperm_jax as rsj  # noqa: E402

SP_OPT = 2.1
MODES = ("planar", "helical")
FIG7_VISCOSITIES = (0.1, 1.0, 5.0, 10.0)


def run_map(config, quick, out):
    freqs = np.geomspace(0.03, 12.0, 6 if quick else 16)
    grid = {"viscosity": [1.0, 5.0], "youngs_modulus": [0.2e9, 0.58e9, 2.0e9] if not quick
            else [0.58e9, 2.0e9], "frequency": freqs}
    fields = {"planar": rsj.PlanarField(), "helical": rsj.HelicalField()}
    bar = tqdm(desc="sperm-number sweep", unit="sim")

    def progress(done, total):
        bar.total, bar.n = total, done
        bar.refresh()

    ds = rsj.sweep(rsj.Robot(), rsj.Fluid(), fields, config, grid=grid,
                   diagnostics=("mean_speed", "sperm_number"), path=out / "sperm_number_map.nc",
                   callback=progress)
    bar.close()
    robot = rsj.Robot()
    length, head = float(robot.tail_length), float(robot.head_length)
    f = ds.frequency
    ds["u_over_lf"] = ds.mean_speed / (length * f)
    ds["body_lengths_per_cycle"] = ds.mean_speed / ((length + head) * f)
    return ds


def collapse(ds, mode):
    """How far the (viscosity, modulus) series of U/(L f) are from one curve of Sp, and where
    each has its maximum.

    - spread: the largest |U_i(Sp) - U_ref(Sp)| / U_ref(Sp) over the Sp the series i shares with
      the reference series (1 Pa s, 0.58 GPa), interpolated in log Sp;
    - the Sp of each series' maximum, None where it lies at an end of the frequency range or
      beside a point that was not simulated ok (no maximum resolved inside the model), refined
      by a parabola in log Sp through the best point and its neighbours.
    """
    sub = ds.sel(mode=mode)

    def series(s):
        """log Sp and U/(L f); U/(L f) is NaN where the run was not ok (rsj.Status)."""
        return np.log(s.sperm_number.values), s.u_over_lf.values

    ref_sp, ref_u = series(sub.sel(viscosity=1.0, youngs_modulus=0.58e9))
    ref_ok = np.isfinite(ref_u)
    ref_sp, ref_u = ref_sp[ref_ok], ref_u[ref_ok]
    spread, maxima = 0.0, {}
    for mu in sub.viscosity.values:
        for e in sub.youngs_modulus.values:
            x, u = series(sub.sel(viscosity=mu, youngs_modulus=e))
            ok = np.isfinite(u)
            inside = ok & (x >= ref_sp.min()) & (x <= ref_sp.max())
            if inside.any():
                r = np.interp(x[inside], ref_sp, ref_u)
                spread = max(spread, float(np.max(np.abs(u[inside] - r) / np.abs(r))))
            i = int(np.nanargmax(u)) if ok.any() else 0
            name = f"{mu:g} Pa s, {e / 1e9:g} GPa"
            if 0 < i < len(u) - 1 and ok[i - 1] and ok[i + 1]:
                a, b, _ = np.polyfit(x[i - 1:i + 2], u[i - 1:i + 2], 2)
                maxima[name] = float(np.exp(-b / (2 * a)))
            else:
                maxima[name] = None
    return {"spread": spread, "maxima": maxima}


def fig7(out):
    robot = rsj.Robot()
    freqs = np.geomspace(0.1, 60.0, 400)
    paper = {(r["mode"], float(r["viscosity_Pa_s"])): r["value"]
             for r in paper_rows("sp_2_1_crossing_frequency")}
    fig, axes = plt.subplots(1, len(FIG7_VISCOSITIES), figsize=(15, 3.8), sharey=True)
    rows = []
    for ax, mu in zip(axes, FIG7_VISCOSITIES, strict=True):
        fluid = rsj.Fluid(viscosity=mu)
        for mode, c in zip(MODES, ("tab:blue", "tab:orange"), strict=True):
            for conv, ls in (("standard", "-"), ("paper", "--")):
                sp = np.asarray(rsj.sperm_number(robot, fluid, freqs, mode=mode, convention=conv))
                ax.plot(freqs, sp, ls, color=c, label=f"{mode}, {conv}")
                # Sp grows as f^(1/4): the crossing is f(2.1) = f1 (2.1 / Sp(f1))^4.
                sp1 = float(rsj.sperm_number(robot, fluid, 1.0, mode=mode, convention=conv))
                rows.append((mu, mode, conv, (SP_OPT / sp1) ** 4, paper.get((mode, mu), "")))
        ax.axhline(SP_OPT, color="k", lw=0.8)
        ax.set_xscale("log")
        ax.set_title(f"{mu:g} Pa s")
        ax.set_xlabel("frequency (Hz)")
        ax.grid(alpha=0.3)
    axes[0].set_ylabel("sperm number")
    axes[0].legend(fontsize=7)
    fig.tight_layout()
    save(fig, out / "fig7_sperm_number.png")
    return rows


def save(fig, path):
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)


def plot_map(ds, stats, path):
    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    markers = {0.2e9: "v", 0.58e9: "o", 2.0e9: "^"}
    for ax, mode in zip(axes, MODES, strict=True):
        sub = ds.sel(mode=mode)
        for mu, c in zip(sub.viscosity.values, ("tab:blue", "tab:red"), strict=True):
            for e in sub.youngs_modulus.values:
                s = sub.sel(viscosity=mu, youngs_modulus=e)
                ax.plot(s.sperm_number, s.u_over_lf, marker=markers.get(float(e), "s"), color=c,
                        ls="-", lw=0.8, ms=4, label=f"{mu:g} Pa s, E {e / 1e9:g} GPa")
        ax.axvline(SP_OPT, color="k", ls="--", lw=0.8, label="Sp = 2.1 (paper)")
        for sp in stats[mode]["maxima"].values():
            if sp is not None:
                ax.axvline(sp, color="tab:green", lw=0.6)
        ax.set_xscale("log")
        ax.set_xlabel("Sp = L (C_n 2 pi f / E I)^(1/4)")
        ax.set_ylabel("U / (L f)")
        ax.set_title(f"{mode}: spread {100 * stats[mode]['spread']:.0f} % at equal Sp")
        ax.grid(alpha=0.3)
        ax.legend(fontsize=6)
    fig.tight_layout()
    save(fig, path)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="coarse resolution and grid")
    ap.add_argument("--out", default=str(ROOT / "results"), help="output folder")
    add_model_arguments(ap)  # the output names stay sperm_number_map.*
    ap.add_argument("--accuracy", type=float, default=None,
                    help="SimConfig.accuracy, the error-control target on each speed (default: "
                         "the config's, 0.5 %% under RFT, none under nonlocal hydrodynamics)")
    args = ap.parse_args()
    model, _, model_suffix = model_arguments(args, "sperm_number_map")
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    res = dict(n_nodes=16, steps_per_cycle=128) if args.quick else {}
    target = {} if args.accuracy is None else dict(accuracy=args.accuracy)
    config = rsj.SimConfig(**model, **res, **target)
    target_arg = "" if args.accuracy is None else f" --accuracy {args.accuracy:g}"
    ds = run_map(config, args.quick, out)
    stats = {m: collapse(ds, m) for m in MODES}
    plot_map(ds, stats, out / "sperm_number_map.png")
    rows = fig7(out)
    df = ds[["mean_speed", "sperm_number", "u_over_lf", "body_lengths_per_cycle",
             "n_transient", "status"]].to_dataframe()
    codes, counts = np.unique(ds.status.values, return_counts=True)
    statuses = ", ".join(f"{rsj.Status(int(c)).name} {n}"
                         for c, n in zip(codes, counts, strict=True))
    atomic_write(out / "sperm_number_map.csv", df.to_csv())
    md = ["# Sperm-number map", "",
          "Command: `.venv/bin/python experiments/sperm_number_map.py"
          f"{' --quick' if args.quick else ''}{model_suffix}{target_arg}`"
          f" (SimConfig(n_nodes={config.n_nodes}, steps_per_cycle={config.steps_per_cycle}"
          f"{''.join(f', {k}={v:g}' for k, v in target.items())}), "
          f"{args.tail_model.replace('_', '-')} tail model, "
          f"{'nonlocal hydrodynamics' if args.hydrodynamics == 'nonlocal' else 'RFT'})", "",
          "Maximum of U/(L f) along each series (frequency varied at one viscosity and "
          "modulus): its Sp, or 'edge' where it lies at an end of the frequency range or "
          "beside a point outside the model. "
          "Spread: the largest relative distance of a series from the reference (1 Pa s, "
          "0.58 GPa) at equal Sp. Points not simulated ok are left out (NaN in the .csv): "
          f"statuses {statuses}.", "",
          "| mode | " + " | ".join(stats[MODES[0]]["maxima"]) + " | spread at equal Sp |",
          "|---" * (len(stats[MODES[0]]["maxima"]) + 2) + "|"]
    for m in MODES:
        s = stats[m]
        cells = ["edge" if v is None else f"{v:.2f}" for v in s["maxima"].values()]
        md.append(f"| {m} | " + " | ".join(cells) + f" | {100 * s['spread']:.0f} % |")
    md += ["", "## Fig 7: frequency where Sp = 2.1", "",
           "| viscosity (Pa s) | mode | convention | f at Sp = 2.1 (Hz) | paper (Hz) |",
           "|---|---|---|---|---|"]
    md += [f"| {mu:g} | {mode} | {conv} | {f:.3g} | {p} |" for mu, mode, conv, f, p in rows]
    ratio = {conv: [f for mu, mode, c, f, _ in rows if c == conv] for conv in ("standard",
                                                                              "paper")}
    md += ["", "helical / planar crossing-frequency ratio: standard "
           f"{ratio['standard'][1] / ratio['standard'][0]:.2f}, paper's formula "
           f"{ratio['paper'][1] / ratio['paper'][0]:.2f}; the paper's Fig 7 "
           "(5 Pa s: 4 / 11.1 = 0.36; 10 Pa s: 2 / 5.5 = 0.36)"]
    atomic_write(out / "sperm_number_map.md", "\n".join(md) + "\n")
    print("\n".join(md))
    print(f"wrote {out / 'sperm_number_map.md'}, .csv, .nc, .png and fig7_sperm_number.png")


if __name__ == "__main__":
    main()
