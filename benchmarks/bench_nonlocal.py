"""Cost of nonlocal hydrodynamics with the periodic-orbit engine: a gradient and a real grid,
against the RFT step, measured in the same run.

The paper's robot at the default resolution (24 nodes, 128 steps per cycle) without error
control (nonlocal runs have none), float64, the head at `Nonlocal().head_points` points:
- **gradient**: planar, 1 Pa s, 1 Hz; the jitted forward `rsj.mean_speed` and its
  `jax.value_and_grad` with respect to (tail_length, youngs_modulus, frequency), best of
  `--repeats` (calls interleaved), their ratio and XLA's memory plan of each; for the rod
  under RFT, the rod under nonlocal forces and the beam under nonlocal forces;
- **grid**: `rsj.sweep` over 2 modes x 2 viscosities (1, 5 Pa s) x `--frequencies`
  frequencies (1-8 Hz), each point at its own periodic state, compile included (a sweep
  compiles its programs at every call), with the status counts and the median ratio of the
  speed to the RFT rod's at the same point.
Run: `.venv/bin/python benchmarks/bench_nonlocal.py [--repeats 5] [--frequencies 8]`.
"""

import argparse
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from bench_gradient import best_times, planned_bytes  # noqa: E402

import robosperm_jax as rsj  # noqa: E402
from robosperm_jax._simulate import orbit_warmup  # noqa: E402

MODELS = {  # name: SimConfig keywords
    "rod, RFT": dict(tail_model="rod", hydrodynamics="rft"),
    "rod, nonlocal": dict(tail_model="rod", hydrodynamics="nonlocal"),
    "beam, nonlocal": dict(tail_model="small_deflection", hydrodynamics="nonlocal"),
}
VISCOSITIES = (1.0, 5.0)


def speed(params, fluid, config):
    length, modulus, freq = params
    robot = rsj.Robot(tail_length=length, youngs_modulus=modulus)
    return rsj.mean_speed(robot, fluid, rsj.PlanarField(frequency=freq), config)


def gradient(repeats):
    fluid = rsj.Fluid(viscosity=1.0)
    warmup = orbit_warmup(rsj.Robot(), fluid, rsj.PlanarField(), rsj.PeriodicOrbit())
    params = (jnp.asarray(300e-6), jnp.asarray(0.58e9), jnp.asarray(1.0))
    print(f"Gradient: planar, 1 Pa s, 1 Hz, PeriodicOrbit() ({warmup} periods of warm-up, "
          "implicit gradient), w.r.t. (tail_length, youngs_modulus, frequency).")
    print()
    print(f"| model | forward (best of {repeats}) | value+grad | ratio | forward / RFT rod's | "
          "memory forward (XLA plan) | memory value+grad | ratio |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    base = None
    for name, model in MODELS.items():
        jax.clear_caches()
        config = rsj.SimConfig(n_transient=warmup, accuracy=None, **model)
        fwd = jax.jit(speed, static_argnums=2).lower(params, fluid, config).compile()
        grad = jax.jit(jax.value_and_grad(speed), static_argnums=2).lower(
            params, fluid, config).compile()
        (t_f, _), (t_g, _) = best_times([fwd, grad], (params, fluid), repeats)
        base = base or t_f
        m_f, m_g = planned_bytes(fwd), planned_bytes(grad)
        print(f"| {name} | {t_f * 1e3:.0f} ms | {t_g * 1e3:.0f} ms | {t_g / t_f:.2f} | "
              f"{t_f / base:.1f} | {m_f / 2**10:.0f} KiB | {m_g / 2**10:.0f} KiB | "
              f"{m_g / m_f:.1f} |", flush=True)
    print()


def grid(n_freq):
    fields = {"planar": rsj.PlanarField(), "helical": rsj.HelicalField()}
    frequencies = np.geomspace(1.0, 8.0, n_freq)
    n = len(fields) * len(VISCOSITIES) * n_freq
    print(f"Grid: rsj.sweep, 2 modes x viscosities {VISCOSITIES} Pa s x {n_freq} frequencies "
          f"(1-8 Hz, geometric) = {n} points, each at its own periodic state "
          "(PeriodicOrbit(), the default), accuracy=None.")
    print()
    print("| model | rsj.sweep, compile included | per point | vs RFT rod | statuses | "
          "speed / RFT rod's (median, range) |")
    print("|---|---:|---:|---:|---|---|")
    base_time, base_speed = None, None
    for name, model in MODELS.items():
        jax.clear_caches()
        config = rsj.SimConfig(accuracy=None, **model)
        t0 = time.perf_counter()
        ds = rsj.sweep(rsj.Robot(), rsj.Fluid(), fields, config,
                       grid={"viscosity": list(VISCOSITIES), "frequency": frequencies})
        elapsed = time.perf_counter() - t0
        u = ds.mean_speed.values
        base_time = base_time or elapsed
        base_speed = u if base_speed is None else base_speed
        codes, counts = np.unique(ds.status.values, return_counts=True)
        st = ", ".join(f"{rsj.Status(int(c)).name} {k}" for c, k in zip(codes, counts,
                                                                          strict=True))
        ratio = (u / base_speed)[np.isfinite(u / base_speed)]
        spread = (f"{np.median(ratio):.3f} ({ratio.min():.3f}-{ratio.max():.3f})"
                  if ratio.size else "-")
        print(f"| {name} | {elapsed:.0f} s | {elapsed / n:.1f} s | {elapsed / base_time:.1f} | "
              f"{st} | {spread} |", flush=True)
    print()
    print("The nonlocal step solves the links' Stokeslet system and the head-tail coupling at "
          "every step (robosperm_jax/_nonlocal.py); the beam's step is then dense, the rod's "
          "was. Per-step cost against the RFT step, alone and vmapped: nonlocal_dynamics in "
          "the docs' Findings.")


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5, help="timed runs of each (default 5)")
    ap.add_argument("--frequencies", type=int, default=8,
                    help="frequencies of the grid (default 8)")
    args = ap.parse_args()
    dev = jax.devices()[0]
    print(f"robosperm_jax {rsj.__version__}, jax {jax.__version__}, {dev.platform}, float64; "
          f"the paper's robot, SimConfig(n_nodes=24, steps_per_cycle=128), "
          f"Nonlocal(head_points={rsj.Nonlocal().head_points}, "
          f"tail_profile={rsj.Nonlocal().tail_profile!r}).")
    print()
    gradient(args.repeats)
    grid(args.frequencies)


if __name__ == "__main__":
    main()
