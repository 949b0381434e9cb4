"""Main job (`make run`): the paper's robot in planar and helical mode at 1 and 5 Pa s, 1 Hz.

Prints the simulated mean speeds beside the measured ones of data/paper_measurements.csv
and saves the tail over one cycle for each mode (like the paper's Fig 3 and Fig 5) to results/.
The magnetic moment and field strength are the calibrated defaults (optimize/calibrate.py:
the fit of m B0 runs to its physical bound, see the printout).
"""

import argparse
import pathlib

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
from _common import ROOT, atomic_write, measured_speeds  # noqa: E402
from tqdm import tqdm  # noqa: E402

import robosperm_jax as rsj  # noqa: E402


def plot_cycle(res, mode, mu, path):
    lab = np.asarray(res.tail_lab()) * 1e6
    head = np.asarray(res.head_position) * 1e6
    k = lab.shape[0] // max(res.cycle_speeds.shape[0], 1)
    frames = range(0, k + 1, max(k // 8, 1))
    fig = plt.figure(figsize=(9, 4))
    ax = fig.add_subplot(1, 2, 1)
    ax3 = fig.add_subplot(1, 2, 2, projection="3d")
    cmap = plt.get_cmap("viridis")
    for i, f in enumerate(frames):
        c = cmap(i / max(len(frames) - 1, 1))
        pts = lab[f] - head[f]
        ax.plot(pts[:, 0], pts[:, 1], color=c)
        ax3.plot(pts[:, 0], pts[:, 1], pts[:, 2], color=c)
    ax.plot([0], [0], "o", color="tab:red", label="head centre")
    ax.set_xlabel("x (um), relative to the head centre")
    ax.set_ylabel("y (um)")
    ax.set_aspect("equal")
    ax.legend(loc="upper right", fontsize=8)
    ax3.set_xlabel("x (um)")
    ax3.set_ylabel("y (um)")
    ax3.set_zlabel("z (um)")
    fig.suptitle(f"{mode} mode, {mu:g} Pa s, 1 Hz: tail over one cycle "
                 f"(amplitude {float(res.wave_amplitude) * 1e6:.0f} um, "
                 f"wavelength {float(res.wavelength) * 1e6:.0f} um)")
    fig.tight_layout()
    fig.savefig(path, dpi=120)
    plt.close(fig)


def main():
    parser = argparse.ArgumentParser(description=__doc__)
    parser.add_argument("--out", default=str(ROOT / "results"))
    args = parser.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    robot = rsj.Robot()
    config = rsj.SimConfig()
    print("robosperm_jax main job: the paper's robot (SPEC 1.1 defaults), 1 Hz")
    print(f"  magnetic moment m = {float(robot.magnetic_moment):.3g} A m^2 and field strength "
          f"B0 = {rsj.DEFAULT_FIELD_STRENGTH * 1e3:.0f} mT: calibrated m B0 = "
          f"{float(robot.magnetic_moment) * rsj.DEFAULT_FIELD_STRENGTH:.3g} N m, at its physical "
          "bound (optimize/calibrate.py)")
    print(f"  numerics: {config.n_nodes} nodes, {config.steps_per_cycle} steps per cycle, "
          f"{config.averaged_cycles()} averaged cycle(s) of the solved periodic orbit")
    measured = measured_speeds()
    rows = []
    cases = [(mode, mu) for mu in (1.0, 5.0) for mode in ("planar", "helical")]
    for mode, mu in tqdm(cases, desc="simulating"):
        field = rsj.PlanarField() if mode == "planar" else rsj.HelicalField()
        res = rsj.simulate(robot, rsj.Fluid(viscosity=mu), field, config)
        speed = float(res.mean_speed) * 1e6
        meas, unc = measured.get((mode, mu), (float("nan"), float("nan")))
        rows.append((mode, mu, speed, meas, unc, float(res.wave_amplitude) * 1e6,
                     float(res.wavelength) * 1e6, res.n_transient))
        if mu == 1.0:
            plot_cycle(res, mode, mu, out / f"tail_cycle_{mode}.png")
    header = ("| mode | viscosity (Pa s) | simulated (um/s) | measured (um/s) | sim / meas "
              "| amplitude (um) | wavelength (um) | transient cycles |\n"
              "|---|---|---|---|---|---|---|---|\n")
    body = "".join(
        f"| {m} | {mu:g} | {s:.2f} | {me:.1f} +/- {u:.1f} | {s / me:.2f} | {a:.0f} | {w:.0f} "
        f"| {n} |\n" for m, mu, s, me, u, a, w, n in rows)
    table = header + body
    print()
    print(table)
    for mu in (1.0, 5.0):
        sp = {m: s for m, v, s, *_ in rows if v == mu}
        print(f"helical / planar at {mu:g} Pa s: simulated {sp['helical'] / sp['planar']:.2f}, "
              f"measured {measured[('helical', mu)][0] / measured[('planar', mu)][0]:.2f}")
    atomic_write(out / "paper_robot.md", table)
    print(f"\nwrote {out / 'paper_robot.md'}, {out / 'tail_cycle_planar.png'}, "
          f"{out / 'tail_cycle_helical.png'}")


if __name__ == "__main__":
    main()
