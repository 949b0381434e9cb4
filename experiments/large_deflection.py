"""Where the paper's small-deflection tail stops being trustworthy.

Mean speed against the field's angle (planar sweep, helical cone angle) from 0.05 to 1.2 rad,
for the small-deflection beam (`tail_model="small_deflection"`, Eqs 1-3) and the inextensible
Kirchhoff rod (`tail_model="rod"`), the paper's robot at 1 Hz in 1 and 5 Pa s, one `rsj.sweep`
per mode and model. The divergence angle is where |U_beam / U_rod - 1| first exceeds 5 %
(linear interpolation between the grid's angles). Runs whose status is not ok are kept
(`mask_failures=False`) and flagged in the table: the beam's `large_slope` marks where its own
validity check already fails.

Writes <out>/large_deflection.{nc,csv,md,png}.
Run: `.venv/bin/python experiments/large_deflection.py` (`--quick`: 7 angles).
"""

import argparse
import pathlib

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import xarray as xr  # noqa: E402
from _common import ROOT, atomic_write  # noqa: E402
from tqdm import tqdm  # noqa: E402

import robosperm_jax as rsj  # noqa: E402

MODELS = ("small_deflection", "rod")
MODES = {"planar": ("sweep", rsj.PlanarField()), "helical": ("cone_angle", rsj.HelicalField())}
VISCOSITIES = (1.0, 5.0)
THRESHOLD = 0.05


def angles(quick):
    if quick:
        return np.array([0.05, 0.2, 0.4, 0.6, 0.785, 1.0, 1.2])
    return np.array([0.05, 0.1, 0.2, 0.3, 0.4, 0.5, 0.6, 0.7, 0.785, 0.9, 1.0, 1.1, 1.2])


def run(config, quick, out):
    """Dataset (model, mode, viscosity, angle) of mean speed, status and max slope."""
    ang = angles(quick)
    parts = []
    bar = tqdm(total=len(MODELS) * len(MODES), desc="speed vs angle", unit="sweep")
    for model in MODELS:
        cfg = rsj.SimConfig(n_nodes=config.n_nodes, steps_per_cycle=config.steps_per_cycle,
                            n_cycles=config.n_cycles, tail_model=model)
        for mode, (name, field) in MODES.items():
            ds = rsj.sweep(rsj.Robot(), rsj.Fluid(), field, cfg,
                           grid={"viscosity": list(VISCOSITIES), name: ang},
                           diagnostics=("mean_speed", "wave_amplitude"), mask_failures=False,
                           path=out / f".large_deflection_{model}_{mode}.nc")
            ds = ds.rename({name: "angle"}).assign_coords(angle=ang)
            parts.append(ds[["mean_speed", "wave_amplitude", "status"]].expand_dims(
                model=[model], mode=[mode]))
            bar.update()
    bar.close()
    return xr.combine_by_coords(parts, combine_attrs="drop_conflicts")


def divergence_angle(ang, u_beam, u_rod, threshold=THRESHOLD):
    """The first angle where |u_beam / u_rod - 1| crosses `threshold` (None if never)."""
    d = np.abs(u_beam / u_rod - 1.0)
    for i in range(len(ang)):
        if d[i] > threshold:
            if i == 0:
                return float(ang[0])
            return float(ang[i - 1] + (ang[i] - ang[i - 1]) * (threshold - d[i - 1])
                         / (d[i] - d[i - 1]))
    return None


def report(ds, out):
    ang = ds.angle.values
    rows, lines, found = [], [], {}
    for mode in MODES:
        for mu in VISCOSITIES:
            sel = ds.sel(mode=mode, viscosity=mu)
            ub = sel.mean_speed.sel(model="small_deflection").values
            ur = sel.mean_speed.sel(model="rod").values
            sb = sel.status.sel(model="small_deflection").values
            sr = sel.status.sel(model="rod").values
            found[(mode, mu)] = divergence_angle(ang, ub, ur)
            for a, b, r, s1, s2 in zip(ang, ub, ur, sb, sr, strict=True):
                rows.append((mode, mu, a, b, r, b / r - 1.0, rsj.Status(int(s1)).name,
                             rsj.Status(int(s2)).name))
    csv = ["mode,viscosity_Pa_s,angle_rad,speed_beam_um_s,speed_rod_um_s,beam_over_rod_minus_1,"
           "status_beam,status_rod"]
    csv += [f"{m},{mu:g},{a:.4f},{b * 1e6:.5f},{r * 1e6:.5f},{d:.5f},{s1},{s2}"
            for m, mu, a, b, r, d, s1, s2 in rows]
    atomic_write(out / "large_deflection.csv", "\n".join(csv) + "\n")
    lines.append("# Small-deflection beam vs Kirchhoff rod: mean speed against field angle\n")
    lines.append("The paper's robot, 1 Hz; `experiments/large_deflection.py`. Divergence angle: "
                 f"where |U_beam / U_rod - 1| first exceeds {THRESHOLD:.0%}.\n")
    lines.append("| mode | viscosity (Pa s) | divergence angle (rad) | (deg) |")
    lines.append("|---|---|---|---|")
    for (mode, mu), a in found.items():
        txt = "none up to 1.2" if a is None else f"{a:.3f}"
        deg = "" if a is None else f"{np.degrees(a):.1f}"
        lines.append(f"| {mode} | {mu:g} | {txt} | {deg} |")
    lines.append("\n| mode | viscosity (Pa s) | angle (rad) | beam (um/s) | rod (um/s) | "
                 "beam / rod - 1 | beam status | rod status |")
    lines.append("|---|---|---|---|---|---|---|---|")
    for m, mu, a, b, r, d, s1, s2 in rows:
        lines.append(f"| {m} | {mu:g} | {a:.3f} | {b * 1e6:.4g} | {r * 1e6:.4g} | {d:+.1%} | "
                     f"{s1} | {s2} |")
    atomic_write(out / "large_deflection.md", "\n".join(lines) + "\n")

    fig, axes = plt.subplots(1, 2, figsize=(11, 4.2))
    for ax, mode in zip(axes, MODES, strict=True):
        for mu, color in zip(VISCOSITIES, ("C0", "C3"), strict=True):
            sel = ds.sel(mode=mode, viscosity=mu)
            for model, style in (("small_deflection", "--"), ("rod", "-")):
                u = sel.mean_speed.sel(model=model).values * 1e6
                ax.plot(ang, u, style, color=color, marker="o", ms=3,
                        label=f"{model.replace('_', '-')}, {mu:g} Pa s")
            a = found[(mode, mu)]
            if a is not None:
                ax.axvline(a, color=color, lw=0.8, ls=":")
        ax.set_xlabel("sweep angle (rad)" if mode == "planar" else "cone angle (rad)")
        ax.set_ylabel("mean speed (um/s)")
        ax.set_title(f"{mode}: dotted = {THRESHOLD:.0%} divergence")
        ax.legend(fontsize=8)
    fig.tight_layout()
    png = out / "large_deflection.png"
    tmp = png.with_name(".large_deflection.tmp.png")
    fig.savefig(tmp, dpi=130)
    plt.close(fig)
    tmp.replace(png)
    return found


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="7 angles instead of 13")
    ap.add_argument("--out", type=pathlib.Path, default=ROOT / "results",
                    help="output folder (default results/)")
    args = ap.parse_args()
    args.out.mkdir(parents=True, exist_ok=True)
    ds = run(rsj.SimConfig(), args.quick, args.out)
    nc = args.out / "large_deflection.nc"
    tmp = nc.with_name(".large_deflection.tmp.nc")
    ds.to_netcdf(tmp)
    tmp.replace(nc)
    found = report(ds, args.out)
    for (mode, mu), a in found.items():
        print(f"{mode}, {mu:g} Pa s: divergence angle "
              + ("none up to 1.2 rad" if a is None else f"{a:.3f} rad ({np.degrees(a):.1f} deg)"))
    print(f"wrote {args.out}/large_deflection.{{nc,csv,md,png}}")


if __name__ == "__main__":
    main()
