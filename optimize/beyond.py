"""Designs beyond the paper, by gradient ascent of the mean speed with optax.

(a) A bending stiffness that varies along the tail at the same mean: E I(q) = E I g / mean(g),
    g = exp(sum_k c_k cos(k pi q / L)), k = 1..K (`Robot.stiffness_profile`).
(b) The sweep waveform of the planar field at the same field strength and the same RMS sweep
    angle as the paper's sinusoid beta0 cos(2 pi f t), beta0 = pi/4: angle(t) =
    sum_k a_k cos(2 pi k f t) + b_k sin(2 pi k f t) (`rsj.FourierPlanarField`), rescaled so its
    RMS over a period equals beta0 / sqrt(2). (Without that constraint the optimum is simply a
    larger sweep.)
Both for the paper's robot in planar mode at 1 Hz in 1 Pa s, at the default resolution,
within the small-deflection model: designs whose tail slope exceeds 1 (rsj.Status) are
stepped back from, so the optimum is one the model can vouch for.

Writes <out>/beyond.json and beyond.png (atomically).
Run: `.venv/bin/python optimize/beyond.py` (a few minutes; `--quick` for a coarse smoke test).
"""

import argparse
import json
import pathlib
import sys

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import matplotlib  # noqa: E402

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
import numpy as np  # noqa: E402
import optax  # noqa: E402
from tqdm import tqdm  # noqa: E402

import robosperm_jax as rsj  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent
sys.path.insert(0, str(ROOT / "experiments"))
from _common import atomic_write  # noqa: E402

BETA0 = np.pi / 4
N_PROFILE = 4  # cosine coefficients of the stiffness profile
N_HARMONICS = 3  # harmonics of the sweep waveform


def waveform_field(coeffs, strength):
    """FourierPlanarField from raw coefficients [a_1..a_K, b_1..b_K], rescaled to the RMS angle
    of the sinusoid (RMS of a Fourier series: sqrt(sum (a_k^2 + b_k^2) / 2))."""
    rms = jnp.sqrt(jnp.sum(coeffs**2) / 2)
    c = coeffs * (BETA0 / jnp.sqrt(2.0)) / rms
    return rsj.FourierPlanarField(strength=strength, cosine=c[:N_HARMONICS], sine=c[N_HARMONICS:])


def profile_speed_at(c, fluid, field, config):
    """(speed, status): NaN speed where the run leaves the model (rsj.Status)."""
    return rsj.mean_speed(rsj.Robot(stiffness_profile=c), fluid, field, config, throw=False)


def ascend(name, speed_fn, x0, steps, lr):
    """Adam on -speed (in um/s) within the model: an iterate that is not simulated ok
    (speed_fn gives NaN) is replaced by the point half-way back to the last ok one, without an
    optimiser update. Returns the best x, its speed, the history of speeds (NaN where not ok)
    and the number of such step-backs."""
    value_and_grad = jax.jit(jax.value_and_grad(lambda x: -speed_fn(x)[0] * 1e6))
    opt = optax.adam(optax.cosine_decay_schedule(lr, steps, alpha=0.05))
    x, state, last_ok = x0, opt.init(x0), None
    history, best, backtracks = [], (None, -np.inf), 0
    for _ in tqdm(range(steps + 1), desc=name, unit="step"):
        val, g = value_and_grad(x)
        history.append(-float(val))
        if not (np.isfinite(float(val)) and bool(jnp.all(jnp.isfinite(g)))):
            if last_ok is None:
                raise RuntimeError(f"{name}: the starting design is outside the model")
            backtracks += 1
            x = last_ok + 0.5 * (x - last_ok)
            continue
        if -float(val) > best[1]:
            best = (x, -float(val))
        last_ok = x
        updates, state = opt.update(g, state, x)
        x = optax.apply_updates(x, updates)
    return best[0], best[1] * 1e-6, history, backtracks


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=40, help="optimiser steps per design")
    ap.add_argument("--quick", action="store_true", help="coarse resolution, few steps")
    ap.add_argument("--out", default=str(ROOT / "results"), help="output folder")
    args = ap.parse_args()
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    steps = 5 if args.quick else args.steps
    robot, fluid = rsj.Robot(), rsj.Fluid(viscosity=1.0)
    planar = rsj.PlanarField(frequency=1.0)
    # A fixed transient (a static scan length under grad): twice the uniform robot's, since a
    # soft end relaxes more slowly than the mean stiffness says.
    n_tr = 2 * rsj.transient_cycles(robot, fluid, planar)
    base = dict(n_nodes=16, steps_per_cycle=128) if args.quick else {}
    config = rsj.SimConfig(n_transient=n_tr, **base)
    uniform = float(rsj.mean_speed(robot, fluid, planar, config))

    def profile_speed(c):
        return profile_speed_at(c, fluid, planar, config)

    c_best, u_profile, h_profile, back_profile = ascend("stiffness profile", profile_speed,
                                          jnp.zeros(N_PROFILE), steps, 0.15)

    def wave_speed(c):
        return rsj.mean_speed(robot, fluid, waveform_field(c, planar.strength), config,
                              throw=False)

    w0 = jnp.zeros(2 * N_HARMONICS).at[0].set(BETA0).at[1].set(0.05).at[N_HARMONICS].set(0.05)
    w_best, u_wave, h_wave, back_wave = ascend("sweep waveform", wave_speed, w0, steps, 0.05)
    field = waveform_field(w_best, planar.strength)
    # The gains checked at twice the resolution in space and time and twice the transient.
    fine = rsj.SimConfig(n_nodes=2 * config.n_nodes - 1, steps_per_cycle=2 * config.steps_per_cycle,
                         n_transient=2 * n_tr)
    check = {
        "uniform": float(rsj.mean_speed(robot, fluid, planar, fine)),
        "profile": float(profile_speed_at(c_best, fluid, planar, fine)[0]),
        "waveform": float(rsj.mean_speed(robot, fluid, field, fine)),
    }
    record = {
        "command": "optimize/beyond.py " + " ".join(sys.argv[1:]),
        "config": {"n_nodes": config.n_nodes, "steps_per_cycle": config.steps_per_cycle,
                   "n_transient": n_tr},
        "uniform_sinusoid_speed_um_s": uniform * 1e6,
        "profile": {"coefficients": np.asarray(c_best).tolist(), "speed_um_s": u_profile * 1e6,
                    "gain": u_profile / uniform - 1, "history_um_s": h_profile,
                    "steps_back_from_outside_the_model": back_profile},
        "refined_check": {"config": {"n_nodes": fine.n_nodes,
                                     "steps_per_cycle": fine.steps_per_cycle,
                                     "n_transient": fine.n_transient},
                          "speeds_um_s": {k: v * 1e6 for k, v in check.items()},
                          "profile_gain": check["profile"] / check["uniform"] - 1,
                          "waveform_gain": check["waveform"] / check["uniform"] - 1},
        "waveform": {"cosine": np.asarray(field.cosine).tolist(),
                     "sine": np.asarray(field.sine).tolist(), "speed_um_s": u_wave * 1e6,
                     "gain": u_wave / uniform - 1, "history_um_s": h_wave,
                     "steps_back_from_outside_the_model": back_wave},
    }
    atomic_write(out / "beyond.json", json.dumps(record, indent=2))
    plot(c_best, field, record, out / "beyond.png")
    print(f"uniform tail, sinusoidal sweep: {uniform * 1e6:.3f} um/s")
    print(f"(a) stiffness profile c = {np.round(np.asarray(c_best), 3).tolist()}: "
          f"{u_profile * 1e6:.3f} um/s, gain {100 * (u_profile / uniform - 1):+.1f} % "
          f"({back_profile} steps back from outside the model)")
    print(f"(b) waveform a = {np.round(np.asarray(field.cosine), 3).tolist()}, "
          f"b = {np.round(np.asarray(field.sine), 3).tolist()} rad: {u_wave * 1e6:.3f} um/s, "
          f"gain {100 * (u_wave / uniform - 1):+.1f} % ({back_wave} steps back)")
    print(f"refined check ({fine.n_nodes} nodes, {fine.steps_per_cycle} steps, "
          f"{fine.n_transient} transient cycles): gains "
          f"{100 * record['refined_check']['profile_gain']:+.1f} % (profile), "
          f"{100 * record['refined_check']['waveform_gain']:+.1f} % (waveform)")
    print(f"wrote {out / 'beyond.json'}, {out / 'beyond.png'}")


def plot(c_best, field, record, path):
    q = np.linspace(0, 1, 200)
    k = np.arange(1, len(c_best) + 1)
    g = np.exp(np.cos(np.pi * q[:, None] * k) @ np.asarray(c_best))
    g /= np.trapezoid(g, q)
    t = np.linspace(0, 1, 200)
    angle = np.array([float(field.sweep_angle(ti)) for ti in t])
    fig, axes = plt.subplots(1, 3, figsize=(13, 3.8))
    axes[0].plot(q, g, label=f"optimal ({100 * record['profile']['gain']:+.1f} %)")
    axes[0].axhline(1.0, color="k", ls="--", label="uniform")
    axes[0].set_xlabel("q / L (0: head)")
    axes[0].set_ylabel("E I(q) / mean E I")
    axes[1].plot(t, np.degrees(angle), label=f"optimal ({100 * record['waveform']['gain']:+.1f} %)")
    axes[1].plot(t, np.degrees(BETA0 * np.cos(2 * np.pi * t)), "k--", label="sinusoid")
    axes[1].set_xlabel("t f")
    axes[1].set_ylabel("sweep angle (deg), same RMS")
    axes[2].plot(record["profile"]["history_um_s"], label="stiffness profile")
    axes[2].plot(record["waveform"]["history_um_s"], label="waveform")
    axes[2].set_xlabel("optimiser step")
    axes[2].set_ylabel("mean speed (um/s)")
    for ax in axes:
        ax.grid(alpha=0.3)
        ax.legend(fontsize=8)
    fig.tight_layout()
    tmp = path.with_suffix(".tmp.png")
    fig.savefig(tmp, dpi=120)
    plt.close(fig)
    tmp.replace(path)


if __name__ == "__main__":
    main()
