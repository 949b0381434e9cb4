"""The periodic-orbit engine against the transient, single points and the 512-point grid.

Single points (default robot, SimConfig() at 24 nodes and 128 steps per cycle, float64): the
forward `rsj.mean_speed` and its `jax.value_and_grad` over (tail length, Young's modulus,
frequency), with the engine (`PeriodicOrbit()`, the default) and with the physics-chosen
transient (`Transient()`, `rsj.transient_cycles`), timed in the same run after compilation
(best of `--repeats`, forward and gradient calls interleaved, the engine's medians in
parentheses: on a shared machine the best is the reproducible figure; the transient's calls
take half the repeats). Printed: times, ratios, the engine's periods (warm-up + the
solve's periods at the run's steps; from rest the warm-up and a first solve run at a quarter of the
steps, `PeriodicOrbit.coarse`, whose periods are not counted), and the two speeds' relative
difference.

`--grid` also runs `rsj.sweep` over the benchmark grid of `bench_throughput.py` (2 modes x 4
viscosities x 64 frequencies) with each point's own state: the engine with its error control
(the default: resolution per point for 0.5 %), the engine at the fixed default resolution,
and the transient, compile included (and the part of it spent tracing and compiling, from
JAX's compile events), with the status counts and the resolutions used. The default sweep
is also timed after compilation (again in its process) and in a later process that loads
its programs from JAX's persistent compilation cache (set as the Makefile's model targets set
it: `_compile_cache.py`). The
last column of the single points times the default, controlled `rsj.mean_speed` (concrete:
companions and refinement included, after compilation). The transient grid takes ~6 min on
a 2-core CPU.

Run: `.venv/bin/python benchmarks/bench_orbit.py [--grid | --grid-only] [--repeats 5]`.
"""

import argparse
import dataclasses
import json
import platform
import statistics
import subprocess
import sys
import tempfile
import time

import jax
from _compile_cache import cache_env

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
import numpy as np  # noqa: E402

import robosperm_jax as rsj  # noqa: E402
from robosperm_jax._steady.relaxation import transient_for  # noqa: E402

POINTS = [(1.0, 1.0), (5.0, 4.0), (10.0, 8.0)]  # (Pa s, Hz)
FIELDS = {"planar": rsj.PlanarField, "helical": rsj.HelicalField}
VISCOSITIES = (0.1, 1.0, 5.0, 10.0)
FREQUENCIES = np.linspace(0.5, 8.0, 64)


def _timed(fn, args, repeats):
    """Median wall time of `repeats` calls of `fn(*args)`, after one call (compilation)."""
    jax.block_until_ready(fn(*args))
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        jax.block_until_ready(fn(*args))
        times.append(time.perf_counter() - t0)
    return statistics.median(times)


def best_times(fns, args, repeats):
    """(best, median) of `repeats` wall times of each function, calls interleaved so that load
    from other processes on a shared machine falls on all of them alike."""
    for fn in fns:
        jax.block_until_ready(fn(*args))  # warm
    times = [[] for _ in fns]
    for _ in range(repeats):
        for fn, ts in zip(fns, times, strict=True):
            t0 = time.perf_counter()
            jax.block_until_ready(fn(*args))
            ts.append(time.perf_counter() - t0)
    return [(min(ts), statistics.median(ts)) for ts in times]


def single_points(repeats):
    print("| mode | mu (Pa s) | f (Hz) | engine periods (warm-up + solve) | forward engine "
          "(median) | forward transient (cycles) | speedup | grad engine (median) | "
          "grad / forward (of medians) | grad transient | speed difference | "
          "forward with error control (resolution, bound) |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|---:|")
    for mode, (mu, f) in [(m, p) for p in POINTS for m in FIELDS]:
        # Each row compiles about ten programs: drop them first, or the process runs out of
        # memory mappings (robosperm_jax._memory).
        jax.clear_caches()
        fluid = rsj.Fluid(viscosity=mu)
        out = {}
        for name, steady in (("orbit", rsj.PeriodicOrbit()), ("transient", rsj.Transient())):
            base = rsj.SimConfig(steady_state=steady)
            n_tr = transient_for(rsj.Robot(), fluid, FIELDS[mode](frequency=f), base)
            cfg = rsj.SimConfig(steady_state=steady, n_transient=n_tr)

            def speed(logp, cfg=cfg, fluid=fluid, mode=mode):
                p = jnp.exp(logp)
                robot = rsj.Robot(tail_length=p[0], youngs_modulus=p[1])
                return rsj.mean_speed(robot, fluid, FIELDS[mode](frequency=p[2]), cfg,
                                      throw=False)[0]

            logp = jnp.log(jnp.array([300e-6, 0.58e9, f]))
            fwd = jax.jit(speed)
            grad = jax.jit(jax.value_and_grad(speed))
            # the transient's gradients take seconds each: fewer of them
            n = repeats if name == "orbit" else max(1, repeats // 2)
            (t_f, med_f), (t_g, med_g) = best_times([fwd, grad], (logp,), n)
            out[name] = dict(fwd=t_f, grad=t_g, med_f=med_f, med_g=med_g,
                             u=float(fwd(logp)), n_tr=n_tr)
            if name == "orbit":
                # the run the timings are of: no error control (the traced parameters have
                # none), so the concrete run is told so
                r = rsj.simulate(rsj.Robot(), fluid, FIELDS[mode](frequency=f),
                                 dataclasses.replace(cfg, accuracy=None), throw=False)
                # the solve's last period is the first reported one: any further ones follow
                more = cfg.averaged_cycles() - 1
                out[name]["periods"] = (f"{n_tr} + {int(r.orbit_iterations)}"
                                        + (f" + {more}" if more else ""))
                out[name]["status"] = r.status_name
        field = FIELDS[mode](frequency=f)
        controlled = rsj.simulate(rsj.Robot(), fluid, field, throw=False)  # compiles
        (t_ctl, _), = best_times([lambda fl=fluid, fd=field: rsj.mean_speed(
            rsj.Robot(), fl, fd, throw=False)[0]], (), repeats)
        ctl = (f"{t_ctl * 1e3:.0f} ms ({controlled.n_nodes} x {controlled.steps_per_cycle}, "
               f"{float(controlled.speed_error) / abs(float(controlled.mean_speed)):.2%})")
        o, t = out["orbit"], out["transient"]
        print(f"| {mode} | {mu:g} | {f:g} | {o['periods']} ({o['status']}) | "
              f"{o['fwd'] * 1e3:.1f} ms ({o['med_f'] * 1e3:.1f}) | "
              f"{t['fwd'] * 1e3:.1f} ms ({t['n_tr']}) | "
              f"{t['fwd'] / o['fwd']:.1f} | {o['grad'] * 1e3:.0f} ms ({o['med_g'] * 1e3:.0f}) | "
              f"{o['grad'] / o['fwd']:.1f} ({o['med_g'] / o['med_f']:.1f}) | "
              f"{t['grad'] * 1e3:.0f} ms | "
              f"{o['u'] / t['u'] - 1:+.1e} | {ctl} |", flush=True)


COMPILE_EVENTS = ("/jax/core/compile/jaxpr_trace_duration",
                  "/jax/core/compile/jaxpr_to_mlir_module_duration",
                  "/jax/core/compile/backend_compile_duration")
_compile_seconds = [0.0]


def _count_compile(event, duration, **_):
    if event in COMPILE_EVENTS:
        _compile_seconds[0] += duration


GRID = {"viscosity": list(VISCOSITIES), "frequency": list(FREQUENCIES)}
CACHED_WAYS = ("PeriodicOrbit(), error control (the default)",
               "the same sweep again in that process (after compilation)",
               "the same sweep in a later process, compilation cache warm")


def _sweep_row(config):
    """`rsj.sweep` over the grid at `config` in this process: its table cells."""
    fields = {m: c() for m, c in FIELDS.items()}
    t0, c0 = time.perf_counter(), _compile_seconds[0]
    ds = rsj.sweep(rsj.Robot(), rsj.Fluid(), fields, config, grid=GRID)
    dt, compiling = time.perf_counter() - t0, _compile_seconds[0] - c0
    codes, counts = np.unique(ds.status.values, return_counts=True)
    st = ", ".join(f"{rsj.Status(int(c)).name} {k}" for c, k in zip(codes, counts, strict=True))
    res, worst = "-", "-"
    if "n_nodes" in ds:
        pairs = np.stack([ds.n_nodes.values.ravel(), ds.steps_per_cycle.values.ravel()], 1)
        pairs = pairs[np.isfinite(pairs).all(axis=1)].astype(int)
        kinds, k = np.unique(pairs, axis=0, return_counts=True)
        res = ", ".join(f"{a} x {b}: {c}" for (a, b), c in zip(kinds, k, strict=True))
        rel = np.abs(ds.speed_error.values / ds.mean_speed.values)
        worst = f"{np.nanmax(rel):.2%}"
    return [f"{dt:.0f} s", f"{compiling:.0f} s ({compiling / dt:.0%})", st, res, worst]


def grid_child(repeat):
    """The default sweep in this process (its compilation cache set by the parent),
    `repeat` times in a row: one JSON line of table rows."""
    jax.monitoring.register_event_duration_secs_listener(_count_compile)
    print(json.dumps([_sweep_row(rsj.SimConfig()) for _ in range(repeat)]))


def _in_child(folder, repeat):
    out = subprocess.run([sys.executable, __file__, "--grid-child", "--repeat", str(repeat)],
                         env=cache_env(folder), check=True, capture_output=True, text=True)
    return json.loads(out.stdout.strip().splitlines()[-1])


def grid(with_transient=True):
    """The grid's table. The default (error-controlled) sweep runs in a new process with
    the compilation cache on in a new folder (its programs compiled and written), then again
    in that process, then in a second new process that loads them; the other ways in this
    process, without the cache, each after dropping the programs before it."""
    jax.monitoring.register_event_duration_secs_listener(_count_compile)
    print("| steady state | rsj.sweep, 512 points, compile included | of which tracing and "
          "compiling | statuses | resolutions (nodes x steps: points) | largest error bound |")
    print("|---|---:|---:|---|---|---:|")
    with tempfile.TemporaryDirectory(prefix="rsj-bench-cache-") as folder:
        first, again = _in_child(folder, 2)
        later, = _in_child(folder, 1)
    for name, row in zip(CACHED_WAYS, (first, again, later), strict=True):
        print(f"| {name} | {' | '.join(row)} |", flush=True)
    ways = (("PeriodicOrbit(), fixed 24 x 128 (accuracy=None)", rsj.SimConfig(accuracy=None)),
            ("Transient()", rsj.SimConfig(steady_state=rsj.Transient())))
    for name, config in ways[:2 if with_transient else 1]:
        jax.clear_caches()  # each way compiles its own programs (see single_points)
        print(f"| {name} | {' | '.join(_sweep_row(config))} |", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--grid", action="store_true", help="also the 512-point sweep, both ways")
    ap.add_argument("--grid-only", action="store_true",
                    help="only the 512-point sweep, with the engine only (the transient's "
                         "takes ~6 min)")
    ap.add_argument("--grid-child", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--repeat", type=int, default=1, help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.grid_child:
        grid_child(args.repeat)
        return
    if args.grid_only:
        grid(with_transient=False)
        return
    dev = jax.devices()[0]
    print(f"robosperm_jax {rsj.__version__}, jax {jax.__version__}, {dev.platform}, python "
          f"{platform.python_version()}, float64, SimConfig() resolution")
    single_points(args.repeats)
    if args.grid:
        grid()


if __name__ == "__main__":
    main()
