"""The free swimmer's mean speed: the periodic-orbit engine against what a researcher would
write instead, SciPy's stiff integrators through the transient, at equal accuracy.

The point: the paper's robot, planar field, 5 Pa s, 4 Hz (a slow alignment: the transient
from rest needs ~130 periods), the small-deflection beam at the default 24 nodes. Every tool
integrates the same semi-discrete equations (the library's RFT / beam balance of one instant,
`_beam.solve_velocities`, Eqs 3-13), so each is compared with one reference: the engine at
the same nodes and 2048 steps per period (its time error is printed against 1024).

- ours: `rsj.mean_speed(robot, fluid, field, SimConfig(accuracy=None))`: the default engine
  and resolution (BDF3 at 128 steps per period) without the error control, which would refine
  the nodes and so solve other semi-discrete equations than SciPy's; timed after compilation
  (compilation reported apart);
- SciPy: `solve_ivp` (BDF and Radau) on the state (phi, junction position, orientation
  quaternion) with a jitted JAX right-hand side and its jitted forward-mode Jacobian, from
  rest through `rsj.transient_cycles` periods, then 5 periods averaged (SPEC 1.9), at a
  ladder of tolerances. The cheapest run whose error is no larger than ours is timed.

Run: `.venv/bin/python benchmarks/bench_scipy_orbit.py [--quick]`; prints the table and writes
results/bench_scipy_orbit.md.
"""

import argparse
import pathlib
import platform
import sys
import time

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402
from scipy.integrate import solve_ivp  # noqa: E402

import robosperm_jax as rsj  # noqa: E402
from robosperm_jax import _model  # noqa: E402
from robosperm_jax._integrate import initial_state  # noqa: E402
from robosperm_jax._tails import beam as _beam  # noqa: E402

ROBOT = rsj.Robot()
FLUID = rsj.Fluid(viscosity=5.0)
FIELD = rsj.PlanarField(frequency=4.0)
NODES = 24
AVERAGED = 5


def quat_to_rot(q):
    w, x, y, z = q / jnp.linalg.norm(q)
    return jnp.array([
        [1 - 2 * (y * y + z * z), 2 * (x * y - w * z), 2 * (x * z + w * y)],
        [2 * (x * y + w * z), 1 - 2 * (x * x + z * z), 2 * (y * z - w * x)],
        [2 * (x * z - w * y), 2 * (y * z + w * x), 1 - 2 * (x * x + y * y)]])


def rot_to_quat(r):
    w = np.sqrt(max(1e-30, 1 + r[0, 0] + r[1, 1] + r[2, 2])) / 2
    return np.array([w, (r[2, 1] - r[1, 2]) / (4 * w), (r[0, 2] - r[2, 0]) / (4 * w),
                     (r[1, 0] - r[0, 1]) / (4 * w)])


def scipy_problem():
    """The right-hand side dy/dt (t in periods, lengths in tail lengths), its Jacobian, y0,
    and the head centre of a state."""
    s = _model.scale(ROBOT, FLUID, FIELD)
    grid = _model.Grid.make(NODES, jnp.float64)
    elastic = _beam.elastic_operator(s, grid)
    n = NODES - 1

    def unpack(y):
        return y[:2 * n].reshape(n, 2), y[2 * n:2 * n + 3], y[2 * n + 3:]

    def rhs(t, y):
        phi, x, q = unpack(y)
        rot = quat_to_rot(q)
        vel = _beam.solve_velocities(s, FIELD, grid, elastic, phi, rot, x, t)
        om = vel.angular_velocity
        # dq/dt = q (0, Omega) / 2 for the body-frame angular velocity.
        w, v = q[0], q[1:]
        dq = 0.5 * jnp.concatenate([-(v @ om)[None], w * om + jnp.cross(v, om)])
        return jnp.concatenate([vel.phi_rate.ravel(), rot @ vel.velocity, dq])

    state = initial_state(FIELD, n, jnp.float64)
    y0 = np.concatenate([np.zeros(2 * n), np.zeros(3), rot_to_quat(np.asarray(state.rot))])
    f = jax.jit(rhs)
    jac = jax.jit(jax.jacfwd(rhs, argnums=1))

    def head(y):
        _, x, q = unpack(jnp.asarray(y))
        return np.asarray(x + quat_to_rot(q) @ s.head_centre)

    return (lambda t, y: np.asarray(f(t, y))), (lambda t, y: np.asarray(jac(t, y))), y0, \
        head, float(s.length)


def scipy_speed(method, rtol, n_transient, problem):
    fun, jac, y0, head, length = problem
    t_end = n_transient + AVERAGED
    start = time.perf_counter()
    sol = solve_ivp(fun, (0.0, t_end), y0, method=method, jac=jac, rtol=rtol,
                    atol=rtol * 1e-3, t_eval=[n_transient, t_end])
    elapsed = time.perf_counter() - start
    if not sol.success:
        return float("nan"), elapsed, sol.nfev
    heading = np.asarray(FIELD.heading_vector())
    disp = head(sol.y[:, 1]) - head(sol.y[:, 0])
    return float(disp @ heading) * length * FIELD.frequency / AVERAGED, elapsed, sol.nfev


def timed(fn, repeats):
    best = float("inf")
    for _ in range(repeats):
        start = time.perf_counter()
        jax.block_until_ready(fn())
        best = min(best, time.perf_counter() - start)
    return best


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--quick", action="store_true", help="two tolerances, BDF only")
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--out", default="results")
    args = ap.parse_args(argv)
    # Every engine run at NODES nodes (accuracy=None: no refinement), as SciPy's.
    ours_cfg = rsj.SimConfig(accuracy=None)
    ref_cfg = rsj.SimConfig(steps_per_cycle=2048, shapes_per_cycle=32, accuracy=None)
    reference = float(rsj.mean_speed(ROBOT, FLUID, FIELD, ref_cfg))
    check = float(rsj.mean_speed(ROBOT, FLUID, FIELD,
                                 rsj.SimConfig(steps_per_cycle=1024, accuracy=None)))
    err = lambda u: abs(u / reference - 1)  # noqa: E731

    start = time.perf_counter()
    ours = float(rsj.mean_speed(ROBOT, FLUID, FIELD, ours_cfg))
    compile_s = time.perf_counter() - start
    ours_s = timed(lambda: rsj.mean_speed(ROBOT, FLUID, FIELD, ours_cfg), args.repeats)
    ours_err = err(ours)

    n_tr = rsj.transient_cycles(ROBOT, FLUID, FIELD)
    problem = scipy_problem()
    problem[0](0.0, problem[2]), problem[1](0.0, problem[2])  # compile the jitted RHS, Jacobian
    rows = []
    methods = ("BDF",) if args.quick else ("BDF", "Radau")
    rtols = (1e-3, 1e-4) if args.quick else (1e-3, 1e-4, 1e-5, 1e-6)
    for method in methods:
        for rtol in rtols:
            u, secs, nfev = scipy_speed(method, rtol, n_tr, problem)
            rows.append((method, rtol, u, err(u), secs, nfev))
            print(f"{method} rtol {rtol:g}: {u * 1e6:.5f} um/s, error {err(u):.2e}, "
                  f"{secs:.2f} s, {nfev} RHS calls", file=sys.stderr, flush=True)
    good = [r for r in rows if r[3] <= ours_err]
    best = min(good, key=lambda r: r[4]) if good else None
    lines = [
        "# The free swimmer at 5 Pa s, 4 Hz: periodic-orbit engine against SciPy",
        "",
        f"`.venv/bin/python benchmarks/bench_scipy_orbit.py{' --quick' if args.quick else ''}`"
        f"; {platform.platform()}, {platform.processor() or platform.machine()}, "
        f"{jax.devices()[0].platform}, float64, best of {args.repeats}; "
        f"{time.strftime('%Y-%m-%d %H:%M UTC', time.gmtime())}.",
        "",
        f"Reference: the engine at {NODES} nodes, 2048 steps per period: "
        f"{reference * 1e6:.6f} um/s (1024 steps: {err(check):.1e} from it). SciPy integrates "
        f"from rest through `transient_cycles` = {n_tr} periods, then averages {AVERAGED}.",
        "",
        "| tool | setting | mean speed (um/s) | error | time (s) | RHS calls |",
        "|---|---|---|---|---|---|",
        f"| ours (engine, default resolution, accuracy=None) | BDF3, 128 steps/period | "
        f"{ours * 1e6:.5f} | "
        f"{ours_err:.2e} | {ours_s:.4f} (compile {compile_s:.1f}) | - |",
    ]
    for method, rtol, u, e, secs, nfev in rows:
        lines.append(f"| SciPy {method} | rtol {rtol:g} | {u * 1e6:.5f} | {e:.2e} | "
                     f"{secs:.2f} | {nfev} |")
    lines.append("")
    if best is None:
        lines.append("No SciPy run reached our error: no ratio at equal accuracy.")
    else:
        lines.append(f"At equal accuracy (error <= ours, {ours_err:.1e}): SciPy {best[0]} at "
                     f"rtol {best[1]:g}, {best[4]:.2f} s, against our {ours_s * 1e3:.1f} ms: "
                     f"**{best[4] / ours_s:.0f}x**.")
    text = "\n".join(lines) + "\n"
    out = pathlib.Path(args.out)
    out.mkdir(parents=True, exist_ok=True)
    (out / "bench_scipy_orbit.md").write_text(text)
    print(text)
    return 0


if __name__ == "__main__":
    sys.exit(main())
