"""Ours against PyElastica (Cosserat rods, explicit PositionVerlet) on the clamped filament.

The problem (the classic clamped-filament benchmark, as in bench_baselines.py): a filament of
length L = 300 um, radius r = 1.5 um, Young's modulus E = 0.58 GPa (Poisson ratio 0.5, shear
modulus E / 3), in a fluid of viscosity mu = 1 Pa s, no gravity. Its rest state lies along -x
from a clamp at the origin; the clamp (position AND orientation) rotates about z by
theta(t) = theta0 sin(2 pi f t), theta0 = 0.1 rad, f = 1 Hz. The fluid acts by resistive-force
theory, per unit length f = -[C_t t t^T + C_n (I - t t^T)] u, with C_t, C_n from
`rsj.rft_coefficients` (the library's own, for consistency). 5 cycles are run and over cycles
3-5 we report the thrust (time average of the x-component of the total fluid force on the
filament, positive towards +x, i.e. towards the clamp) and the tip amplitude (2 |mean(y_tip(t)
exp(-i 2 pi f t))|, the first temporal harmonic of the tip's lab y-coordinate).

In one run the script computes:

- the reference: ours (`rsj.tethered` with `rsj.PrescribedAngle`) at 96 nodes, 1024 steps/cycle;
- ours at 24 nodes, 128 steps/cycle: best of 3 timed calls after one compiling call;
- PyElastica at `--elements` elements (default 50), a custom clamp and a custom RFT forcing:
  * the drag is a `NoForces` subclass: each element's velocity is the mean of its two nodes',
    its unit tangent and current length are the rod's `tangents` and `lengths`; the element's
    force (per unit length times length) goes half to each of its two nodes;
  * the clamp is a `ConstraintBase` subclass that at every (half) step puts node 0 at the
    origin with zero velocity, sets element 0's director to the rest director rotated by
    theta(t) about z (directors are rows, d3 the tangent: Q = Q_rest R_z(theta)^T; with the
    rest normal d1 = z, d2 = y, d3 = -x) and its angular velocity, which PyElastica stores in
    the material frame, to Q (0, 0, theta'(t)) = (theta', 0, 0);
  * it is stepped by calling `PositionVerlet().step(collection, time, dt)` directly (the
    deprecated `do_step` / `integrate` helpers are not used); samples every 1/64 period.

Units for PyElastica. In SI its sanity checks (tolerance ~2e-12) reject the bend stiffness
E I = 2.3e-15 N m^2, so it runs in lengths in um, time in s, masses in ug (1e-9 kg). Then
forces are ug um / s^2 = 1e-15 N, stresses (E, G) ug / (um s^2) = 1e-3 Pa (E = 0.58e12),
densities ug / um^3 = 1e9 kg / m^3, drag coefficients and viscosity ug / (um s) = 1e-3 Pa s
(C_SI * 1e3). Results are converted back to SI (force * 1e-15 N, lengths * 1e-6 m).

Density and time step. PyElastica is inertial and explicit, so the density is raised far above
physical to reach a usable time step while keeping the problem near the overdamped limit
measured by eps = rho A omega / C_n (A = pi r^2, omega = 2 pi f): the ratio of inertial to
viscous force. The default eps = 0.02 gives rho ~ 1.03e9 kg/m^3 (~1e6 x water). (The inertial
bias grows ~linearly, about +0.7 % in thrust and tip amplitude per 0.01 of eps, measured at 25
elements; `--eps` changes it.) The step is `--safety` (0.75) times the smallest undamped limit
2 / omega_max of the discrete rod: bending (dl^2 sqrt(rho A / (E I)) / 2), stretching
(dl sqrt(rho / E)), shear (dl sqrt(rho / (alpha G))) and, for this thin filament the binding
one at 50 elements, the cross-section's rotation against shear, 2 / sqrt(4 alpha G / (rho r^2))
(alpha = 27/28, PyElastica's shear factor; it does not depend on dl). The steps per cycle are
then rounded up to a multiple of 64 (the sampling).

Wall times are the time-stepping loops only, on this machine, in the same run (ours excludes
its compilation, PyElastica its numba compilation, done by a short warm-up run). Ours solves the
small-deflection equations in the clamp's rotating frame; PyElastica is geometrically exact, so
part of their difference (probably of order theta0^2 ~ 1 %) is model, not discretisation.

Run: `.venv/bin/python benchmarks/bench_pyelastica.py [--elements 50]` (needs
`pip install pyelastica==1.0.0`); ~1 min of stepping at 50 elements (~28 us a step), more with
more elements (smaller steps too, once bending/stretching bind). Writes
the table to results/benchmarks_pyelastica.md.
"""

import argparse
import importlib.metadata
import os
import pathlib
import platform
import sys
import tempfile
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402

import robosperm_jax as rsj  # noqa: E402

THETA0, FREQ, LENGTH, RADIUS, MODULUS, MU = 0.1, 1.0, 300e-6, 1.5e-6, 0.58e9, 1.0
CYCLES, AVERAGED = 5, 3  # cycles 3-5 of 5 averaged
SAMPLES_PER_CYCLE = 64
ROOT = pathlib.Path(__file__).resolve().parents[1]

ROBOT = rsj.Robot(tail_length=LENGTH, tail_radius=RADIUS, youngs_modulus=MODULUS)
FLUID = rsj.Fluid(viscosity=MU, gravity=0.0)
DRIVE = rsj.PrescribedAngle(frequency=FREQ, amplitude=THETA0)

# PyElastica's units: um, s, ug -> force 1e-15 N, stress 1e-3 Pa, density 1e9 kg/m^3,
# drag coefficient (and viscosity) 1e-3 Pa s.
UM, FORCE_UNIT, STRESS_UNIT, DENSITY_UNIT, DRAG_UNIT = 1e-6, 1e-15, 1e-3, 1e9, 1e-3


def _import_elastica():
    try:
        import elastica
    except ImportError:
        sys.exit("bench_pyelastica.py needs PyElastica: pip install pyelastica==1.0.0")
    return elastica


# ------------------------------------------------------------------------------------- ours


def _timed(fn):
    t0 = time.perf_counter()
    out = jax.block_until_ready(fn())
    return time.perf_counter() - t0, out


def ours(n_nodes, steps, repeats):
    # The same cycles from rest as PyElastica (the transient reference), at a fixed
    # resolution (no error control).
    cfg = rsj.SimConfig(n_nodes=n_nodes, steps_per_cycle=steps,
                        shapes_per_cycle=min(steps, SAMPLES_PER_CYCLE),
                        n_cycles=AVERAGED, n_transient=CYCLES - AVERAGED,
                        steady_state=rsj.Transient(), accuracy=None)
    run = lambda: rsj.tethered(ROBOT, FLUID, DRIVE, cfg)  # noqa: E731
    compile_s, res = _timed(run)
    best = min(_timed(run)[0] for _ in range(repeats))
    return float(res.tail_thrust), float(res.tip_amplitude), best, compile_s


# -------------------------------------------------------------------------------- PyElastica


def pyelastica_setup(elements, eps, safety):
    """Parameters in PyElastica's units (um, s, ug), the density and the time step."""
    c_t, c_n = (float(c) for c in rsj.rft_coefficients(ROBOT, FLUID))  # SI, N s / m^2
    omega = 2 * np.pi * FREQ
    area_si = np.pi * RADIUS**2
    rho_si = eps * c_n / (area_si * omega)  # eps = rho A omega / C_n
    p = dict(c_t=c_t / DRAG_UNIT, c_n=c_n / DRAG_UNIT, rho=rho_si / DENSITY_UNIT,
             E=MODULUS / STRESS_UNIT, length=LENGTH / UM, radius=RADIUS / UM, rho_si=rho_si,
             elements=elements, eps=eps, omega=omega)
    p["G"] = p["E"] / 3.0
    dl, r, rho, E, G = p["length"] / elements, p["radius"], p["rho"], p["E"], p["G"]
    area, inertia, alpha = np.pi * r**2, np.pi * r**4 / 4, 27.0 / 28.0
    limits = {  # 2 / omega_max of each undamped family of the discrete rod
        "bending": dl**2 * np.sqrt(rho * area / (E * inertia)) / 2,
        "stretching": dl * np.sqrt(rho / E),
        "shear": dl * np.sqrt(rho / (alpha * G)),
        "section rotation": 2.0 / np.sqrt(4 * alpha * G / (rho * r**2)),
    }
    binding = min(limits, key=limits.get)
    per_cycle = int(np.ceil(1.0 / (FREQ * safety * limits[binding]) / SAMPLES_PER_CYCLE))
    p["steps_per_cycle"] = per_cycle * SAMPLES_PER_CYCLE
    p["dt"] = 1.0 / (FREQ * p["steps_per_cycle"])
    p["limits"], p["binding"] = limits, binding
    return p


def _kernels():
    from numba import njit

    @njit(cache=False)
    def rft_drag(velocity, tangents, lengths, c_t, c_n, forces):
        """Adds each element's RFT drag, half to each node; returns the total x-force."""
        total_x = 0.0
        for i in range(lengths.shape[0]):
            ux = 0.5 * (velocity[0, i] + velocity[0, i + 1])
            uy = 0.5 * (velocity[1, i] + velocity[1, i + 1])
            uz = 0.5 * (velocity[2, i] + velocity[2, i + 1])
            tx, ty, tz = tangents[0, i], tangents[1, i], tangents[2, i]
            ut = (c_t - c_n) * (tx * ux + ty * uy + tz * uz)
            fx = -(c_n * ux + ut * tx) * lengths[i]
            fy = -(c_n * uy + ut * ty) * lengths[i]
            fz = -(c_n * uz + ut * tz) * lengths[i]
            forces[0, i] += 0.5 * fx
            forces[0, i + 1] += 0.5 * fx
            forces[1, i] += 0.5 * fy
            forces[1, i + 1] += 0.5 * fy
            forces[2, i] += 0.5 * fz
            forces[2, i + 1] += 0.5 * fz
            total_x += fx
        return total_x

    @njit(cache=False)
    def clamp_values(position, directors, position0, directors0, theta):
        c, s = np.cos(theta), np.sin(theta)
        for i in range(3):
            position[i, 0] = position0[i]
            # rows d_i -> R_z(theta) d_i:  Q = Q0 R_z^T
            directors[i, 0, 0] = directors0[i, 0] * c - directors0[i, 1] * s
            directors[i, 1, 0] = directors0[i, 0] * s + directors0[i, 1] * c
            directors[i, 2, 0] = directors0[i, 2]

    @njit(cache=False)
    def clamp_rates(velocity, omega, directors, theta_dot):
        for i in range(3):
            velocity[i, 0] = 0.0
            # material-frame angular velocity Q (0, 0, theta')
            omega[i, 0] = directors[i, 2, 0] * theta_dot

    return rft_drag, clamp_values, clamp_rates


def _build(ea, kernels, p):
    rft_drag, clamp_values, clamp_rates = kernels

    class RFTDrag(ea.NoForces):
        """Resistive-force theory on each element, half of it to each of its nodes."""

        def __init__(self, c_t, c_n):
            super().__init__()
            self.c_t, self.c_n = float(c_t), float(c_n)

        def apply_forces(self, system, time=0.0):
            rft_drag(system.velocity_collection, system.tangents, system.lengths,
                     self.c_t, self.c_n, system.external_forces)

    class OscillatingClamp(ea.ConstraintBase):
        """Node 0 fixed, element 0's directors rotated by theta0 sin(omega t) about z."""

        def __init__(self, fixed_position, fixed_directors, theta0, omega, **kwargs):
            super().__init__(**kwargs)
            self.position0 = np.array(fixed_position, dtype=np.float64).reshape(3)
            self.directors0 = np.array(fixed_directors, dtype=np.float64).reshape(3, 3)
            self.theta0, self.omega = float(theta0), float(omega)

        def constrain_values(self, system, time):
            clamp_values(system.position_collection, system.director_collection,
                         self.position0, self.directors0,
                         self.theta0 * np.sin(self.omega * time))

        def constrain_rates(self, system, time):
            clamp_rates(system.velocity_collection, system.omega_collection,
                        system.director_collection,
                        self.theta0 * self.omega * np.cos(self.omega * time))

    class Simulator(ea.BaseSystemCollection, ea.Constraints, ea.Forcing):
        pass

    sim = Simulator()
    rod = ea.CosseratRod.straight_rod(
        p["elements"], np.zeros(3), np.array([-1.0, 0.0, 0.0]), np.array([0.0, 0.0, 1.0]),
        p["length"], p["radius"], p["rho"], youngs_modulus=p["E"], shear_modulus=p["G"])
    sim.append(rod)
    sim.constrain(rod).using(OscillatingClamp, constrained_position_idx=(0,),
                             constrained_director_idx=(0,), theta0=THETA0, omega=p["omega"])
    sim.add_forcing_to(rod).using(RFTDrag, p["c_t"], p["c_n"])
    sim.finalize()
    return sim, rod


def _fluid_force_x(rft_drag, rod, p):
    """The x-component of the total fluid force on the rod in its current state."""
    edges = np.diff(rod.position_collection, axis=1)
    lengths = np.linalg.norm(edges, axis=0)
    scratch = np.zeros_like(rod.position_collection)
    return rft_drag(rod.velocity_collection, edges / lengths, lengths, p["c_t"], p["c_n"],
                    scratch)


def pyelastica(elements, eps, safety):
    ea = _import_elastica()
    from tqdm import tqdm

    kernels = _kernels()
    p = pyelastica_setup(elements, eps, safety)
    stepper = ea.PositionVerlet()

    # warm-up: compiles our numba kernels and PyElastica's (not timed)
    t0 = time.perf_counter()
    sim, rod = _build(ea, kernels, pyelastica_setup(4, eps, safety))
    t = np.float64(0.0)
    for _ in range(3):
        t = stepper.step(sim, t, p["dt"])
    _fluid_force_x(kernels[0], rod, p)
    warmup_s = time.perf_counter() - t0

    sim, rod = _build(ea, kernels, p)
    chunk = p["steps_per_cycle"] // SAMPLES_PER_CYCLE
    n_chunks = CYCLES * SAMPLES_PER_CYCLE
    dt, t = np.float64(p["dt"]), np.float64(0.0)
    times, force_x, tip_y = [], [], []
    bar = tqdm(total=n_chunks * chunk, unit="step", unit_scale=True, mininterval=1.0,
               desc=f"PyElastica {elements} el", file=sys.stderr)
    t0 = time.perf_counter()
    for k in range(1, n_chunks + 1):
        for _ in range(chunk):
            t = stepper.step(sim, t, dt)
        bar.update(chunk)
        tip = rod.position_collection[:, -1]
        if not np.all(np.isfinite(tip)) or np.abs(tip).max() > 2 * p["length"]:
            bar.close()
            sys.exit(f"PyElastica went unstable at t = {t:.4g} s (dt = {dt:.3g} s); "
                     f"try a smaller --safety")
        times.append(k / (SAMPLES_PER_CYCLE * FREQ))  # = t, without round-off
        force_x.append(_fluid_force_x(kernels[0], rod, p))
        tip_y.append(tip[1])
    wall = time.perf_counter() - t0
    bar.close()
    times, force_x, tip_y = np.array(times), np.array(force_x), np.array(tip_y)
    avg = times > (CYCLES - AVERAGED) / FREQ + 1e-12  # cycles 3-5: t in (2, 5] s, 192 samples
    thrust = force_x[avg].mean() * FORCE_UNIT
    tip_amp = 2 * abs(np.mean(tip_y[avg] * np.exp(-2j * np.pi * FREQ * times[avg]))) * UM
    p["steps"] = CYCLES * p["steps_per_cycle"]
    p["warmup_s"] = warmup_s
    return thrust, tip_amp, wall, p


# ------------------------------------------------------------------------------------- main


def _write_atomic(path, text):
    path.parent.mkdir(exist_ok=True)
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, "w") as f:
            f.write(text)
        os.chmod(tmp, 0o644)
        os.replace(tmp, path)
    except BaseException:
        os.unlink(tmp)
        raise


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--elements", type=int, default=50, help="PyElastica elements (50)")
    ap.add_argument("--eps", type=float, default=0.02,
                    help="inertia parameter rho A omega / C_n that sets PyElastica's density")
    ap.add_argument("--safety", type=float, default=0.75,
                    help="PyElastica dt as a fraction of the estimated stability limit")
    args = ap.parse_args()
    _import_elastica()  # fail fast, before the JAX runs
    versions = (f"jax {jax.__version__}, numpy {np.__version__}, pyelastica "
                f"{importlib.metadata.version('pyelastica')}, numba "
                f"{importlib.metadata.version('numba')}, python {sys.version.split()[0]}")
    machine = (f"{platform.processor() or platform.machine()}, {os.cpu_count()} CPU(s), JAX on "
               f"{jax.devices()[0].platform}")
    print(f"{machine}; {versions}", flush=True)

    ref_nodes, ref_steps = 96, 1024
    ref_t, ref_a, ref_wall, ref_compile = ours(ref_nodes, ref_steps, repeats=2)
    print(f"reference (ours, {ref_nodes} nodes, {ref_steps} steps/cycle): thrust {ref_t:.5e} N, "
          f"tip amplitude {ref_a * 1e6:.4f} um, {ref_wall:.2f} s (best of 2; compile "
          f"{ref_compile:.1f} s)", flush=True)
    our_t, our_a, our_wall, our_compile = ours(24, 128, repeats=3)
    print(f"ours (24 nodes, 128 steps/cycle): thrust {our_t:.5e} N, tip amplitude "
          f"{our_a * 1e6:.4f} um, {our_wall * 1e3:.1f} ms (compile {our_compile:.1f} s)",
          flush=True)
    p = pyelastica_setup(args.elements, args.eps, args.safety)
    print(f"PyElastica: {args.elements} elements, eps = {p['eps']:.3g}, rho = {p['rho_si']:.4g} "
          f"kg/m^3, dt = {p['dt']:.4g} s ({p['binding']}-limited: "
          + ", ".join(f"{k} {v:.3g} s" for k, v in p["limits"].items())
          + f"), {CYCLES * p['steps_per_cycle']} steps", flush=True)
    pe_t, pe_a, pe_wall, p = pyelastica(args.elements, args.eps, args.safety)
    print(f"PyElastica: thrust {pe_t:.5e} N, tip amplitude {pe_a * 1e6:.4f} um, {pe_wall:.1f} s "
          f"(numba warm-up {p['warmup_s']:.1f} s apart)", flush=True)

    def err(t, a):
        return max(abs(t / ref_t - 1), abs(a / ref_a - 1))

    rows = [
        ("ours, reference (rsj.tethered)", f"{ref_nodes} nodes, dt = T/{ref_steps}", ref_t, ref_a,
         ref_wall),
        ("ours (rsj.tethered)", "24 nodes, dt = T/128", our_t, our_a, our_wall),
        ("PyElastica (PositionVerlet)", f"{args.elements} elements, dt = {p['dt']:.3g} s",
         pe_t, pe_a, pe_wall),
    ]
    lines = [
        "| tool | resolution | thrust (N) | tip amplitude (um) | error vs reference | "
        "wall time (s) | wall time per cycle (s) |",
        "|---|---|---|---|---|---|---|",
    ]
    for tool, res, t, a, wall in rows:
        lines.append(f"| {tool} | {res} | {t:.4e} | {a * 1e6:.4f} | {err(t, a):.2e} | "
                     f"{wall:.4g} | {wall / CYCLES:.3g} |")
    speedup = (pe_wall / CYCLES) / (our_wall / CYCLES)
    lines += [
        "",
        f"Clamped filament (L = 300 um, r = 1.5 um, E = 0.58 GPa, mu = 1 Pa s, theta0 = 0.1 rad, "
        f"f = 1 Hz), {CYCLES} cycles simulated, thrust and tip amplitude over cycles "
        f"{CYCLES - AVERAGED + 1}-{CYCLES}; error = max of the two relative errors against the "
        f"reference.",
        f"Speed-up of ours (24 nodes) over PyElastica ({args.elements} elements) per simulated "
        f"cycle: {speedup:.0f}x (ours {our_wall / CYCLES * 1e3:.2f} ms/cycle, best of 3 after a "
        f"{our_compile:.1f} s compile; PyElastica {pe_wall / CYCLES:.2f} s/cycle).",
        f"PyElastica: eps = rho A omega / C_n = {p['eps']:.3g}, density {p['rho_si']:.4g} kg/m^3 "
        f"(run in um, s, ug), dt = {p['dt']:.4g} s ({p['steps_per_cycle']} steps/cycle, "
        f"{p['steps']} steps; {p['binding']}-limited, safety {args.safety}), shear modulus E/3.",
        f"{machine}; {versions}.",
    ]
    text = "\n".join(lines)
    print()
    print(text)
    _write_atomic(ROOT / "results" / "benchmarks_pyelastica.md", text + "\n")


if __name__ == "__main__":
    main()
