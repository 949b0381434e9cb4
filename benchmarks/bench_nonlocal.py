"""Cost of nonlocal hydrodynamics with the periodic-orbit engine: the step, a gradient and a
grid, each tail against its own RFT step, measured in the same run.

The paper's robot at the default resolution (24 nodes, 128 steps per cycle) without error
control (`accuracy=None`, which `"auto"` means under nonlocal hydrodynamics), float64, the
head at `Nonlocal().head_points` points; the rod and the beam, each under RFT and nonlocal:
- **step**: seconds per simulation-step, from jitted `Transient()` runs of 20 and 4 cycles
  (their difference: the set-up, the head's operator and the averaged cycles cancel), one
  point and 16 vmapped points, best of `--repeats`;
- **the beam's floor**: its nonlocal step with `link_mobility`, `head_flow` or both replaced
  by constants (`beam_floor`), which shows what the rest of that step costs;
- **gradient**: planar, 1 Pa s, 1 Hz; the jitted forward `rsj.mean_speed` and its
  `jax.value_and_grad` with respect to (tail_length, youngs_modulus, frequency), best of
  `--repeats` (calls interleaved), their ratio and XLA's memory plan of each;
- **grid**: `rsj.sweep` over 2 modes x 2 viscosities (1, 5 Pa s) x `--frequencies`
  frequencies (1-8 Hz), each point at its own periodic state, compile included (each model
  after `jax.clear_caches()`), with the status counts and the median ratio of the speed to
  the same tail's under RFT at the same point.
Run: `.venv/bin/python benchmarks/bench_nonlocal.py [--repeats 5] [--frequencies 8]`.
"""

import argparse
import contextlib
import time
from unittest import mock

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from bench_gradient import best_times, planned_bytes  # noqa: E402

import robosperm_jax as rsj  # noqa: E402
from robosperm_jax._hydrodynamics import stokeslets as _nonlocal  # noqa: E402
from robosperm_jax._steady.relaxation import orbit_warmup  # noqa: E402

MODELS = {  # name: (SimConfig keywords, the name of the same tail under RFT)
    "rod, RFT": (dict(tail_model="rod", hydrodynamics="rft"), "rod, RFT"),
    "rod, nonlocal": (dict(tail_model="rod", hydrodynamics="nonlocal"), "rod, RFT"),
    "beam, RFT": (dict(tail_model="small_deflection", hydrodynamics="rft"), "beam, RFT"),
    "beam, nonlocal": (dict(tail_model="small_deflection", hydrodynamics="nonlocal"),
                       "beam, RFT"),
}
VISCOSITIES = (1.0, 5.0)
STEP_CYCLES = (20, 4)  # the Transient() runs whose difference times a step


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
    print(f"| model | forward (best of {repeats}) | value+grad | ratio | forward / the same "
          "tail's under RFT | memory forward (XLA plan) | memory value+grad | ratio |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    forwards = {}
    for name, (model, rft) in MODELS.items():
        jax.clear_caches()
        config = rsj.SimConfig(n_transient=warmup, accuracy=None, **model)
        fwd = jax.jit(speed, static_argnums=2).lower(params, fluid, config).compile()
        grad = jax.jit(jax.value_and_grad(speed), static_argnums=2).lower(
            params, fluid, config).compile()
        (t_f, _), (t_g, _) = best_times([fwd, grad], (params, fluid), repeats)
        forwards[name] = t_f
        m_f, m_g = planned_bytes(fwd), planned_bytes(grad)
        print(f"| {name} | {t_f * 1e3:.0f} ms | {t_g * 1e3:.0f} ms | {t_g / t_f:.2f} | "
              f"{t_f / forwards[rft]:.1f} | {m_f / 2**10:.0f} KiB | {m_g / 2**10:.0f} KiB | "
              f"{m_g / m_f:.1f} |", flush=True)
    print()


def _transient_program(config, cycles, batch):
    """A jitted `Transient()` run of `cycles` cycles of `batch` points (planar, 1 Pa s, about
    1 Hz), and its argument."""
    config = rsj.SimConfig(**config, accuracy=None, steady_state=rsj.Transient(),
                           n_transient=cycles)

    def one(freq):
        return rsj.mean_speed(rsj.Robot(), rsj.Fluid(), rsj.PlanarField(frequency=freq), config,
                              throw=False)[0]

    freqs = jnp.linspace(0.9, 1.1, batch)
    return jax.jit(jax.vmap(one)).lower(freqs).compile(), freqs


def _per_step(model, batch, repeats):
    """Seconds per simulation-step of `model` (SimConfig keywords) at `batch` vmapped points:
    the difference of the `STEP_CYCLES` runs, best of `repeats`, compiled afresh."""
    jax.clear_caches()
    (long, freqs), (short, _) = (_transient_program(model, n, batch) for n in STEP_CYCLES)
    (t_long, _), (t_short, _) = best_times([long, short], (freqs,), repeats)
    steps = rsj.SimConfig().steps_per_cycle
    return (t_long - t_short) / ((STEP_CYCLES[0] - STEP_CYCLES[1]) * steps * batch)


def beam_floor(repeats):
    """The beam's nonlocal step with its two flow evaluations made free: `link_mobility` and
    `head_flow` replaced by constants of the right shape (the straight tail's, the default
    robot's head), computed once before tracing. What is left is the rest of the step: the
    Schur complement's and the step's dense factorisations and products."""
    model, rft = MODELS["beam, nonlocal"][0], MODELS["beam, RFT"][0]
    n = rsj.SimConfig().n_nodes
    head = _nonlocal.head_modes(rsj.Robot(), jnp.float64, rsj.Nonlocal().head_points)
    straight = np.stack([-np.linspace(0.0, 1.0, n), np.zeros(n), np.zeros(n)], axis=1)
    links = [np.asarray(a) for a in _nonlocal.link_mobility(jnp.asarray(straight),
                                                            head.eps_tail, "spheroidal")]
    flow = np.asarray(_nonlocal.head_flow(head, jnp.asarray(links[1])))

    def free_links(nodes_, eps, profile):  # constants, tied to the input so that shapes check
        return links[0] + 0 * nodes_[0, 0], links[1] + 0 * nodes_[1:]

    def free_head_flow(modes, points):
        return flow + 0 * points[0, 0]

    print(f"Where the beam's nonlocal step goes: the step (one point, as above) with its flow "
          f"evaluations replaced by constants, best of {repeats}.")
    print()
    print("| beam step | per step | / the beam's RFT step |")
    print("|---|---:|---:|")
    base = _per_step(rft, 1, repeats)
    print(f"| RFT | {base * 1e6:.0f} us | 1.0 |", flush=True)
    variants = {"nonlocal": {},
                "nonlocal, link_mobility free": {"link_mobility": free_links},
                "nonlocal, head_flow free": {"head_flow": free_head_flow},
                "nonlocal, both free": {"link_mobility": free_links,
                                        "head_flow": free_head_flow}}
    for name, patches in variants.items():
        with contextlib.ExitStack() as stack:
            for attr, fn in patches.items():
                stack.enter_context(mock.patch.object(_nonlocal, attr, fn))
            cost = _per_step(model, 1, repeats)
        print(f"| {name} | {cost * 1e6:.0f} us | {cost / base:.1f} |", flush=True)
    print()


def step_cost(repeats):
    steps = rsj.SimConfig().steps_per_cycle
    print(f"Step: seconds per simulation-step, the difference of Transient() runs of "
          f"{STEP_CYCLES[0]} and {STEP_CYCLES[1]} cycles ({steps} steps each), best of "
          f"{repeats}.")
    print()
    print("| model | one point | per step / the same tail's under RFT | 16 vmapped points, per "
          "point | per step / the same tail's under RFT |")
    print("|---|---:|---:|---:|---:|")
    costs = {}
    for name, (model, rft) in MODELS.items():
        for batch in (1, 16):
            costs[name, batch] = _per_step(model, batch, repeats)
        print(f"| {name} | {costs[name, 1] * 1e6:.0f} us | "
              f"{costs[name, 1] / costs[rft, 1]:.1f} | {costs[name, 16] * 1e6:.0f} us | "
              f"{costs[name, 16] / costs[rft, 16]:.1f} |", flush=True)
    print()


def grid(n_freq):
    fields = {"planar": rsj.PlanarField(), "helical": rsj.HelicalField()}
    frequencies = np.geomspace(1.0, 8.0, n_freq)
    n = len(fields) * len(VISCOSITIES) * n_freq
    print(f"Grid: rsj.sweep, 2 modes x viscosities {VISCOSITIES} Pa s x {n_freq} frequencies "
          f"(1-8 Hz, geometric) = {n} points, each at its own periodic state "
          "(PeriodicOrbit(), the default), accuracy=None.")
    print()
    print("| model | rsj.sweep, compile included | per point | vs the same tail under RFT | "
          "statuses | speed / the same tail's under RFT (median, range) |")
    print("|---|---:|---:|---:|---|---|")
    times, speeds = {}, {}
    for name, (model, rft) in MODELS.items():
        jax.clear_caches()
        config = rsj.SimConfig(accuracy=None, **model)
        t0 = time.perf_counter()
        ds = rsj.sweep(rsj.Robot(), rsj.Fluid(), fields, config,
                       grid={"viscosity": list(VISCOSITIES), "frequency": frequencies})
        elapsed = time.perf_counter() - t0
        u = ds.mean_speed.values
        times[name], speeds[name] = elapsed, u
        codes, counts = np.unique(ds.status.values, return_counts=True)
        st = ", ".join(f"{rsj.Status(int(c)).name} {k}" for c, k in zip(codes, counts,
                                                                          strict=True))
        rel = u / speeds[rft]
        ratio = rel[np.isfinite(rel)]
        spread = (f"{np.median(ratio):.3f} ({ratio.min():.3f}-{ratio.max():.3f})"
                  if ratio.size else "-")
        print(f"| {name} | {elapsed:.0f} s | {elapsed / n:.1f} s | {elapsed / times[rft]:.1f} | "
              f"{st} | {spread} |", flush=True)
    print()
    print("The nonlocal step solves the links' Stokeslet system and the head-tail coupling at "
          "every step (robosperm_jax/_nonlocal.py); the beam's step is then dense (its RFT "
          "step is block-tridiagonal), the rod's was dense already.")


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
    step_cost(args.repeats)
    beam_floor(args.repeats)
    gradient(args.repeats)
    grid(args.frequencies)


if __name__ == "__main__":
    main()
