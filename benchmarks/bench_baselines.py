"""Ours against what a researcher would write instead, at equal accuracy.

The problem (the classic clamped-filament benchmark): a filament clamped at one end whose clamp
angle oscillates as theta0 sin(2 pi f t), theta0 = 0.1 rad, f = 1 Hz, L = 300 um, r = 1.5 um,
E = 0.58 GPa, mu = 1 Pa s, no gravity, RFT drag with the SPEC coefficients; the thrust (the
fluid's force on the filament towards the clamp) and the tip amplitude (first harmonic of the
tip's lateral motion) averaged over cycles 3-5 of 5. Every tool solves the same continuum
equations (the small-deflection graph p = (-q, phi) in the clamp's rotating frame, Eq 3, with
dl = |dp/dq| dq), so each is compared with one refined reference:

- ours: `rsj.tethered(robot, fluid, rsj.PrescribedAngle(...))`, its `tail_thrust`;
- (a) SciPy: the semi-discrete ODE (the library's finite-difference matrices, NumPy) integrated
  by `scipy.integrate.solve_ivp` (BDF, banded Jacobian sparsity given), as a researcher would;
- (b) the paper's setting: 250 nodes, dt = 5e-5 s, first-order implicit (backward Euler,
  geometry lagged) steps with a banded direct solve (`scipy.linalg.solve_banded`) in NumPy.

Each tool runs at a ladder of resolutions; the cheapest one within 1 % of the reference in
thrust (and tip amplitude) is the one timed for the speed-up. Times are wall-clock on this
machine in one run; ours excludes compilation (reported apart). The reference is ours at
`--ref-nodes` nodes and `--ref-steps` steps per cycle (its own convergence is printed).

Run: `.venv/bin/python benchmarks/bench_baselines.py [--quick]`; writes
results/benchmarks_baselines.md.
"""

import argparse
import pathlib
import platform
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import numpy as np  # noqa: E402
import scipy  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402
from scipy.linalg import solve_banded  # noqa: E402

import robosperm_jax as rsj  # noqa: E402
from robosperm_jax import _elastic  # noqa: E402  (the finite-difference matrices, NumPy)

THETA0, FREQ, LENGTH, RADIUS, MODULUS, MU = 0.1, 1.0, 300e-6, 1.5e-6, 0.58e9, 1.0
CYCLES, AVERAGED = 5, 3  # cycles 3-5 averaged
TOL = 0.01
ROOT = pathlib.Path(__file__).resolve().parents[1]

ROBOT = rsj.Robot(tail_length=LENGTH, tail_radius=RADIUS, youngs_modulus=MODULUS)
FLUID = rsj.Fluid(viscosity=MU, gravity=0.0)
DRIVE = rsj.PrescribedAngle(frequency=FREQ, amplitude=THETA0)


def ours(n_nodes, steps):
    # The same 5 cycles from rest as the other tools (the transient reference, BDF3), at a
    # fixed resolution (no error control).
    cfg = rsj.SimConfig(n_nodes=n_nodes, steps_per_cycle=steps, shapes_per_cycle=min(steps, 64),
                        n_cycles=AVERAGED, n_transient=CYCLES - AVERAGED,
                        steady_state=rsj.Transient(), accuracy=None)
    run = lambda: rsj.tethered(ROBOT, FLUID, DRIVE, cfg)  # noqa: E731
    t0 = time.perf_counter()
    res = jax.block_until_ready(run())
    compile_s = time.perf_counter() - t0
    best = min(_timed(run) for _ in range(3))
    return float(res.tail_thrust), float(res.tip_amplitude), best, compile_s


def _timed(fn):
    t0 = time.perf_counter()
    jax.block_until_ready(fn())
    return time.perf_counter() - t0


class Filament:
    """The semi-discrete clamped filament in NumPy, SI units, rotating clamp frame (planar)."""

    def __init__(self, n_nodes):
        self.n = n_nodes - 1
        c_t, c_n = (float(c) for c in rsj.rft_coefficients(ROBOT, FLUID))
        self.c_t, self.c_n = c_t, c_n
        self.ei = float(ROBOT.bending_stiffness)
        q, w = _elastic.tail_grid(n_nodes)
        self.q, self.w = q * LENGTH, w * LENGTH
        self.bend = _elastic.bending_matrix(n_nodes) * self.ei / LENGTH**3  # nodal force / m
        self.slope = _elastic.slope_matrix(n_nodes)  # phi in m -> slope (L cancels)
        self.slope = self.slope / LENGTH
        self.omega = 2 * np.pi * FREQ

    def clamp(self, t):
        """theta(t) and its rate."""
        return THETA0 * np.sin(self.omega * t), THETA0 * self.omega * np.cos(self.omega * t)

    def drag(self, phi, t):
        """Per node 0..N-1: weights W = w |dp/dq|, K_yx, K_yy, and the rigid velocity Omega x p."""
        s = self.slope @ phi
        g = np.sqrt(1.0 + s**2)
        tx, ty = -1.0 / g, s / g
        k_yx = (self.c_t - self.c_n) * ty * tx
        k_yy = self.c_n + (self.c_t - self.c_n) * ty * ty
        _, rate = self.clamp(t)
        py = np.concatenate([[0.0], phi])
        ux, uy = -rate * py, -rate * self.q  # Omega e_z x (-q, phi)
        return self.w * g, k_yx, k_yy, ux, uy

    def rhs(self, t, phi):
        """dphi/dt from E I (A phi)_j = W_j f_y,j, f = -K (Omega x p + [0, phi_t])."""
        weight, k_yx, k_yy, ux, uy = self.drag(phi, t)
        load = self.bend @ phi
        return (-(load / weight[1:]) - k_yx[1:] * ux[1:]) / k_yy[1:] - uy[1:]

    def thrust_and_tip(self, ts, phis):
        """Trapezoid mean of the lab x-force of the fluid on the filament over `ts`, and the
        tip amplitude (first harmonic of the lab lateral tip motion)."""
        fx = []
        tip = []
        for t, phi in zip(ts, phis, strict=True):
            weight, k_yx, k_yy, ux, uy = self.drag(phi, t)
            rate = self.rhs(t, phi)
            uy = uy + np.concatenate([[0.0], rate])
            s = self.slope @ phi
            g = np.sqrt(1.0 + s**2)
            tx = -1.0 / g
            k_xx = self.c_n + (self.c_t - self.c_n) * tx * tx
            f_x = -(k_xx * ux + k_yx * uy)
            f_y = -(k_yx * ux + k_yy * uy)
            theta, _ = self.clamp(t)
            body = np.array([np.sum(weight * f_x), np.sum(weight * f_y)])
            fx.append(np.cos(theta) * body[0] - np.sin(theta) * body[1])
            # Lab lateral position of the tip: R(theta) (-L, phi_tip), y component.
            tip.append(-np.sin(theta) * LENGTH + np.cos(theta) * phi[-1])
        fx, tip = np.array(fx), np.array(tip)
        dt = np.diff(ts)
        mean = np.sum(0.5 * (fx[1:] + fx[:-1]) * dt) / (ts[-1] - ts[0])
        phase = np.exp(-1j * self.omega * ts)
        harmonic = np.sum(0.5 * ((tip * phase)[1:] + (tip * phase)[:-1]) * dt) / (ts[-1] - ts[0])
        return mean, 2 * abs(harmonic)


def scipy_bdf(n_nodes, rtol):
    fil = Filament(n_nodes)
    n = fil.n
    sparsity = np.abs(np.arange(n)[:, None] - np.arange(n)[None, :]) <= 3
    ts = np.linspace(CYCLES - AVERAGED, CYCLES, 64 * AVERAGED + 1) / FREQ
    t0 = time.perf_counter()
    sol = solve_ivp(fil.rhs, (0.0, CYCLES / FREQ), np.zeros(n), method="BDF", t_eval=ts,
                    rtol=rtol, atol=rtol * 1e-6, jac_sparsity=sparsity)
    wall = time.perf_counter() - t0
    thrust, tip = fil.thrust_and_tip(sol.t, sol.y.T)
    return thrust, tip, wall


def paper_scheme(n_nodes=250, dt=5e-5):
    """Backward Euler with the geometry (and so the drag) lagged one step; banded solve."""
    fil = Filament(n_nodes)
    n = fil.n
    steps = int(round(CYCLES / FREQ / dt))
    save_every = max(1, int(round(1.0 / (FREQ * 64 * dt))))
    bend = fil.bend
    bands = np.zeros((5, n))  # the bending matrix is pentadiagonal
    for d in range(-2, 3):
        diag = np.diagonal(bend, d)
        if d >= 0:
            bands[2 - d, d:] = diag
        else:
            bands[2 - d, :n + d] = diag
    phi = np.zeros(n)
    ts, phis = [], []
    first_saved = int(round((CYCLES - AVERAGED) / FREQ / dt))
    t0 = time.perf_counter()
    for k in range(steps):
        t_new = (k + 1) * dt
        weight, k_yx, k_yy, ux, uy = fil.drag(phi, t_new)
        c = weight[1:] * k_yy[1:] / dt
        ab = bands.copy()
        ab[2] += c
        rhs = c * phi - weight[1:] * (k_yx[1:] * ux[1:] + k_yy[1:] * uy[1:])
        phi = solve_banded((2, 2), ab, rhs)
        if k + 1 >= first_saved and (k + 1 - first_saved) % save_every == 0:
            ts.append(t_new)
            phis.append(phi.copy())
    wall = time.perf_counter() - t0
    thrust, tip = fil.thrust_and_tip(np.array(ts), phis)
    return thrust, tip, wall


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer rungs, a coarser reference")
    ap.add_argument("--ref-nodes", type=int, default=192)
    ap.add_argument("--ref-steps", type=int, default=2048)
    args = ap.parse_args()
    ref_nodes, ref_steps = (96, 1024) if args.quick else (args.ref_nodes, args.ref_steps)
    print(f"{platform.processor() or platform.machine()}, {jax.device_count()} JAX device(s) "
          f"({jax.devices()[0].platform}); jax {jax.__version__}, numpy {np.__version__}, "
          f"scipy {scipy.__version__}, python {sys.version.split()[0]}", flush=True)
    ref_t, ref_a, ref_wall, _ = ours(ref_nodes, ref_steps)
    half_t, half_a, _, _ = ours(ref_nodes // 2, ref_steps // 2)
    print(f"reference (ours, {ref_nodes} nodes, {ref_steps} steps/cycle): thrust {ref_t:.6e} N, "
          f"tip amplitude {ref_a * 1e6:.5f} um; at half resolution it differs by "
          f"{abs(half_t / ref_t - 1):.1e} / {abs(half_a / ref_a - 1):.1e}", flush=True)

    def err(t, a):
        return max(abs(t / ref_t - 1), abs(a / ref_a - 1))

    rows = []
    ladders = {
        "ours": [(12, 64), (16, 64), (16, 128), (24, 128), (24, 256), (48, 256)],
        "scipy": [(16, 1e-4), (24, 1e-5), (48, 1e-6), (96, 1e-7)],
    }
    if args.quick:
        ladders = {"ours": ladders["ours"][:4], "scipy": ladders["scipy"][:3]}
    chosen = {}
    for nodes, steps in ladders["ours"]:
        t, a, wall, comp = ours(nodes, steps)
        rows.append(("ours (rsj.tethered, BDF3, jit)", f"{nodes} nodes, {steps} steps/cycle",
                     err(t, a), wall, comp))
        print(f"ours {nodes:4d} nodes {steps:5d} steps: error {err(t, a):.2e}, {wall * 1e3:.1f} ms "
              f"(compile {comp:.1f} s)", flush=True)
        if "ours" not in chosen and err(t, a) <= TOL:
            chosen["ours"] = rows[-1]
    for nodes, rtol in ladders["scipy"]:
        t, a, wall = scipy_bdf(nodes, rtol)
        rows.append(("(a) SciPy solve_ivp BDF", f"{nodes} nodes, rtol {rtol:g}", err(t, a),
                     wall, 0.0))
        print(f"scipy {nodes:4d} nodes rtol {rtol:g}: error {err(t, a):.2e}, {wall:.2f} s",
              flush=True)
        if "scipy" not in chosen and err(t, a) <= TOL:
            chosen["scipy"] = rows[-1]
    t, a, wall = paper_scheme(*((120, 2e-4) if args.quick else (250, 5e-5)))
    label = "120 nodes, dt = 2e-4 s" if args.quick else "250 nodes, dt = 5e-5 s"
    rows.append(("(b) paper's scheme (backward Euler, banded, NumPy)", label, err(t, a), wall, 0.0))
    print(f"paper scheme {label}: error {err(t, a):.2e}, {wall:.2f} s", flush=True)
    if err(t, a) <= TOL:
        chosen["paper"] = rows[-1]
    base = chosen.get("ours")
    lines = ["| problem | tool | resolution | error vs reference | wall time | our speed-up |",
             "|---|---|---|---|---|---|"]
    for tool, res, e, wall, _ in rows:
        speed = (f"{wall / base[3]:.0f}x" if base and e <= TOL and not tool.startswith("ours")
                 else "")
        lines.append(f"| clamped filament, 5 cycles | {tool} | {res} | {e:.2e} | "
                     f"{wall:.4g} s | {speed} |")
    summary = ["", f"Cheapest within {TOL:.0%} of the reference: "
               + ", ".join(f"{k}: {v[1]} ({v[3]:.4g} s)" for k, v in chosen.items())]
    if base:
        for k in ("scipy", "paper"):
            if k in chosen:
                summary.append(f"speed-up of ours over {k} at equal accuracy: "
                               f"{chosen[k][3] / base[3]:.0f}x (ours {base[3] * 1e3:.1f} ms, "
                               f"compile {base[4]:.1f} s apart)")
    text = "\n".join(lines + summary)
    print(text)
    out = ROOT / "results"
    out.mkdir(exist_ok=True)
    tmp = out / ".benchmarks_baselines.md.tmp"
    tmp.write_text(text + "\n")
    tmp.replace(out / "benchmarks_baselines.md")


if __name__ == "__main__":
    main()
