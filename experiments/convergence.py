"""Convergence study of the mean speed (`make convergence`).

The paper's default robot (rsj.Robot(), rsj.Fluid(viscosity=1.0), 1 Hz) in planar and helical
mode:

(a) space: mean speed vs n_nodes at a fine time resolution, against a reference n_nodes;
(b) time: mean speed vs steps_per_cycle for several newton_iterations at n_nodes=32, against a
    reference steps_per_cycle / newton_iterations. If the installed SimConfig has no
    newton_iterations (a linearly implicit integrator), that dimension is dropped ("n/a").

Every run uses the same fixed n_transient and n_cycles, so all runs estimate the same physical
quantity (the transient chosen by `rsj.transient_cycles` would otherwise be the same for all
settings anyway, but n_cycles=2 keeps the study cheap). The absolute speeds are therefore those
of cycles 5-6, not the SimConfig() default average over cycles 6-10.

The cheapest setting (n_nodes, steps_per_cycle, newton_iterations) within the tolerance for
both modes is chosen from an *additive* error estimate |e_space(n_nodes)| + |e_time(steps,
newton)| and then checked directly against a combined reference (finest space and time).

Writes <out>/convergence.md, <out>/convergence.csv and <out>/convergence.png.
"""

import argparse
import csv
import dataclasses
import io
import math
import os
import pathlib
import tempfile
import time

import jax

jax.config.update("jax_enable_x64", True)

import matplotlib  # noqa: E402

matplotlib.use("Agg")
import jax.numpy as jnp  # noqa: E402
import matplotlib.pyplot as plt  # noqa: E402
from tqdm import tqdm  # noqa: E402

import robosperm_jax as rsj  # noqa: E402

ROOT = pathlib.Path(__file__).resolve().parent.parent

N_TRANSIENT = 8  # the default robot relaxes ~4x per cycle at 1 Pa s: cycles 9-10 are periodic
N_CYCLES = 2
TOLERANCE = 0.005  # relative
# The integrator may or may not have a newton_iterations knob (the simplified-Newton BDF2 has;
# the linearly implicit BDF2 solves one linear system per step and has none). Without it the
# newton dimension of the study collapses to a single value, None ("n/a").
HAS_NEWTON = "newton_iterations" in {f.name for f in dataclasses.fields(rsj.SimConfig)}
_D = rsj.SimConfig()
DEFAULTS = (_D.n_nodes, _D.steps_per_cycle, getattr(_D, "newton_iterations", None))
# The defaults this study was first asked about; checked too when SimConfig() has moved on.
LEGACY = (32, 512, 6 if HAS_NEWTON else None)

FULL = dict(
    nodes=[12, 16, 24, 32, 48, 64], node_ref=128, space_time=(1024, 10),
    steps=[64, 128, 256, 512, 1024], newtons=[4, 6, 10], time_nodes=32, time_ref=(2048, 12),
)
QUICK = dict(
    nodes=[16, 24, 32], node_ref=64, space_time=(512, 10),
    steps=[128, 256, 512], newtons=[6], time_nodes=32, time_ref=(1024, 10),
)
if not HAS_NEWTON:
    for _p in (FULL, QUICK):
        _p.update(space_time=(_p["space_time"][0], None), newtons=[None],
                  time_ref=(_p["time_ref"][0], None))
# Put the default n_nodes / steps_per_cycle on the grids, so the defaults get an estimate too.
for _p in (FULL, QUICK):
    for _c in {DEFAULTS, LEGACY}:
        if _c[0] < _p["node_ref"]:
            _p["nodes"] = sorted(set(_p["nodes"]) | {_c[0]})
        if _c[1] < _p["time_ref"][0]:
            _p["steps"] = sorted(set(_p["steps"]) | {_c[1]})
        if _c[2] is not None and _c[2] not in _p["newtons"]:
            _p["newtons"] = sorted(set(_p["newtons"]) | {_c[2]})
MODES = {"planar": rsj.PlanarField, "helical": rsj.HelicalField}


def atomic_write(path, data, mode="w"):
    fd, tmp = tempfile.mkstemp(dir=path.parent, prefix=f".{path.name}.", suffix=".tmp")
    try:
        with os.fdopen(fd, mode) as fh:
            fh.write(data)
        umask = os.umask(0)
        os.umask(umask)
        os.chmod(tmp, 0o666 & ~umask)  # mkstemp creates 0600; give the usual permissions
        os.replace(tmp, path)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise


class Runner:
    """Evaluates and caches mean speeds (m/s); records the wall time of each first call."""

    def __init__(self, total):
        self.robot = rsj.Robot()
        self.fluid = rsj.Fluid(viscosity=1.0)
        self.cache = {}
        self.bar = tqdm(total=total, desc="convergence", unit="run")

    def config(self, n, steps, newton, n_transient=N_TRANSIENT):
        extra = {} if newton is None else {"newton_iterations": newton}
        return rsj.SimConfig(n_nodes=n, steps_per_cycle=steps, n_cycles=N_CYCLES,
                             n_transient=n_transient, shapes_per_cycle=math.gcd(steps, 32),
                             **extra)

    def speed(self, mode, n, steps, newton, n_transient=N_TRANSIENT):
        key = (mode, n, steps, newton) + (() if n_transient == N_TRANSIENT else (n_transient,))
        if key not in self.cache:
            if len(self.cache) >= self.bar.total:
                self.bar.total += 1
            self.bar.set_postfix_str(f"{mode} N={n} steps={steps} newton={nt(newton)}")
            field = MODES[mode](frequency=1.0)
            t0 = time.perf_counter()
            cfg = self.config(n, steps, newton, n_transient)
            v = float(rsj.mean_speed(self.robot, self.fluid, field, cfg))
            self.cache[key] = (v, time.perf_counter() - t0)
            self.bar.update(1)
        return self.cache[key][0]

    def run_time(self, mode, n, steps, newton, repeats=1):
        """Run time after compilation (the setting must have been evaluated already), s."""
        field = MODES[mode](frequency=1.0)
        cfg = self.config(n, steps, newton)
        best = math.inf
        for _ in range(repeats):
            t0 = time.perf_counter()
            rsj.mean_speed(self.robot, self.fluid, field, cfg).block_until_ready()
            best = min(best, time.perf_counter() - t0)
        return best


def nt(newton):
    return "n/a" if newton is None else str(newton)


def setting(t):
    return "(" + ", ".join(nt(x) if x is None else str(x) for x in t) + ")"


def rel(v, ref):
    return (v - ref) / abs(ref) if ref != 0 else math.nan


def orders(hs, errs):
    """Observed order between successive refinements, from errors against the reference."""
    out = [math.nan]
    for k in range(1, len(errs)):
        e0, e1 = abs(errs[k - 1]), abs(errs[k])
        if e0 > 0 and e1 > 0 and math.isfinite(e0) and math.isfinite(e1):
            out.append(math.log(e0 / e1) / math.log(hs[k - 1] / hs[k]))
        else:
            out.append(math.nan)
    return out


def monotone_issues(label, xs, errs):
    """Messages for non-monotone convergence (|error| growing or the error changing sign)."""
    msgs = []
    for k in range(1, len(errs)):
        a, b = errs[k - 1], errs[k]
        if abs(b) > abs(a):
            msgs.append(f"{label}: |error| grows from {xs[k - 1]} to {xs[k]} "
                        f"({abs(a):.2e} -> {abs(b):.2e})")
        if a * b < 0:
            msgs.append(f"{label}: error changes sign between {xs[k - 1]} and {xs[k]} "
                        f"({a:+.2e} -> {b:+.2e})")
    return msgs


def fmt(x, spec):
    return "-" if x is None or (isinstance(x, float) and not math.isfinite(x)) else format(x, spec)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--quick", action="store_true", help="fewer points, coarser references")
    ap.add_argument("--out", default="results", help="output folder (default: results)")
    args = ap.parse_args()
    assert jnp.zeros(()).dtype == jnp.float64, "float64 required"
    p = QUICK if args.quick else FULL
    out = pathlib.Path(args.out)
    if not out.is_absolute():
        out = pathlib.Path.cwd() / out
    out.mkdir(parents=True, exist_ok=True)

    s_fine, it_fine = p["space_time"]
    s_ref, it_ref = p["time_ref"]
    n0 = p["time_nodes"]
    combined_ref = (p["node_ref"], s_ref, it_ref)
    planned = set()
    for m in MODES:
        planned |= {(m, n, s_fine, it_fine) for n in p["nodes"] + [p["node_ref"]]}
        planned |= {(m, n0, s, i) for s in p["steps"] for i in p["newtons"]}
        planned |= {(m, n0, s_ref, it_ref), (m, *combined_ref), (m, *DEFAULTS), (m, *LEGACY),
                    (m, *DEFAULTS, N_TRANSIENT + 6)}
    checked = [("defaults", DEFAULTS)] + ([("brief's defaults", LEGACY)]
                                          if LEGACY != DEFAULTS else [])
    runner = Runner(len(planned))
    t_start = time.perf_counter()

    rows = []  # dicts for the CSV
    space_err, time_err = {}, {}
    for mode in MODES:
        ref = runner.speed(mode, p["node_ref"], s_fine, it_fine)
        vals = [runner.speed(mode, n, s_fine, it_fine) for n in p["nodes"]]
        errs = [rel(v, ref) for v in vals]
        hs = [1.0 / (n - 1) for n in p["nodes"]]
        for n, v, e, o in zip(p["nodes"], vals, errs, orders(hs, errs)):
            space_err[(mode, n)] = e
            rows.append(dict(study="space", mode=mode, n_nodes=n, steps_per_cycle=s_fine,
                             newton_iterations=it_fine, reference=False, speed_um_s=v * 1e6,
                             rel_error=e, observed_order=o))
        rows.append(dict(study="space", mode=mode, n_nodes=p["node_ref"], steps_per_cycle=s_fine,
                         newton_iterations=it_fine, reference=True, speed_um_s=ref * 1e6,
                         rel_error=0.0, observed_order=math.nan))

        ref = runner.speed(mode, n0, s_ref, it_ref)
        for newton in p["newtons"]:
            vals = [runner.speed(mode, n0, s, newton) for s in p["steps"]]
            errs = [rel(v, ref) for v in vals]
            hs = [1.0 / s for s in p["steps"]]
            for s, v, e, o in zip(p["steps"], vals, errs, orders(hs, errs)):
                time_err[(mode, s, newton)] = e
                rows.append(dict(study="time", mode=mode, n_nodes=n0, steps_per_cycle=s,
                                 newton_iterations=newton, reference=False, speed_um_s=v * 1e6,
                                 rel_error=e, observed_order=o))
        rows.append(dict(study="time", mode=mode, n_nodes=n0, steps_per_cycle=s_ref,
                         newton_iterations=it_ref, reference=True, speed_um_s=ref * 1e6,
                         rel_error=0.0, observed_order=math.nan))

    # Cheapest setting from the additive estimate; cost proxy (n_nodes - 1) * steps * newton.
    cands = []
    for n in p["nodes"]:
        for s in p["steps"]:
            for newton in p["newtons"]:
                est = max(abs(space_err[(m, n)]) + abs(time_err[(m, s, newton)]) for m in MODES)
                cands.append(((n - 1) * s * (newton or 1), est, (n, s, newton)))
    ok = sorted((c for c in cands if c[1] <= TOLERANCE), key=lambda c: (c[0], c[1]))
    chosen = ok[0][2] if ok else None
    estimates = {}
    for label, (d_n, d_s, d_it) in checked:
        estimates[label] = None
        if (d_n in p["nodes"] or d_n == p["node_ref"]) and (d_s, d_it) in (
                [(s, i) for s in p["steps"] for i in p["newtons"]] + [(s_ref, it_ref)]):
            estimates[label] = max(abs(space_err.get((m, d_n), 0.0))
                                   + abs(time_err.get((m, d_s, d_it), 0.0)) for m in MODES)

    # Direct check against the combined reference (finest space and time).
    checks = {}
    for label, cfg_t in [("combined reference", combined_ref)] + checked + (
            [("cheapest", chosen)] if chosen else []):
        for mode in MODES:
            checks[(label, mode)] = runner.speed(mode, *cfg_t)
    timing = {}
    for label, cfg_t in checked + ([("cheapest", chosen)] if chosen else []):
        timing[label] = runner.run_time("planar", *cfg_t, repeats=3)
    # How far the study's quantity (cycles after a 4-period transient) is from the periodic
    # speed: the same average after 6 more transient periods, at the defaults.
    late = {m: runner.speed(m, *DEFAULTS, n_transient=N_TRANSIENT + 6) for m in MODES}
    runner.bar.close()
    elapsed = time.perf_counter() - t_start

    # ---- report ----
    md = io.StringIO()
    w = md.write
    w(f"# Convergence of the mean speed{' (--quick)' if args.quick else ''}\n\n")
    w("Paper's default robot, silicone oil 1 Pa s, 1 Hz, planar and helical field, float64. "
      f"All runs use a fixed n_transient = {N_TRANSIENT} and n_cycles = {N_CYCLES} (speed "
      f"averaged over cycles {N_TRANSIENT + 1}-{N_TRANSIENT + N_CYCLES}), so every run "
      "estimates the same physical quantity. Relative error = (v - v_ref) / |v_ref|. Observed "
      "order p = ln(|e_(k-1)| / |e_k|) / ln(h_(k-1) / h_k), with h = 1/(n_nodes - 1) in space "
      "and h = 1/steps_per_cycle in time; it uses errors against the reference, so it is "
      "inflated where the error approaches the reference's own error.\n\n")
    if not HAS_NEWTON:
        w("This library version has no SimConfig.newton_iterations (its integrator solves one "
          "linear system per step), so newton_iterations is n/a throughout.\n\n")
    w(f"## (a) Space: n_nodes at steps_per_cycle = {s_fine}, newton_iterations = {nt(it_fine)} "
      f"(reference n_nodes = {p['node_ref']})\n\n")
    w("| mode | n_nodes | mean speed (um/s) | rel. error | observed order |\n")
    w("|---|---:|---:|---:|---:|\n")
    for r in rows:
        if r["study"] == "space":
            ref_tag = " (ref)" if r["reference"] else ""
            w(f"| {r['mode']} | {r['n_nodes']}{ref_tag} | {r['speed_um_s']:.6f} | "
              f"{'-' if r['reference'] else fmt(r['rel_error'], '+.3e')} | "
              f"{fmt(r['observed_order'], '.2f')} |\n")
    w(f"\n## (b) Time: steps_per_cycle and newton_iterations at n_nodes = {n0} "
      f"(reference steps_per_cycle = {s_ref}, newton_iterations = {nt(it_ref)})\n\n")
    w("| mode | newton_iterations | steps_per_cycle | mean speed (um/s) | rel. error | "
      "observed order |\n")
    w("|---|---:|---:|---:|---:|---:|\n")
    for r in rows:
        if r["study"] == "time":
            ref_tag = " (ref)" if r["reference"] else ""
            w(f"| {r['mode']} | {nt(r['newton_iterations'])}{ref_tag} | {r['steps_per_cycle']} | "
              f"{r['speed_um_s']:.6f} | "
              f"{'-' if r['reference'] else fmt(r['rel_error'], '+.3e')} | "
              f"{fmt(r['observed_order'], '.2f')} |\n")

    issues = []
    for mode in MODES:
        issues += monotone_issues(f"space, {mode}", p["nodes"],
                                  [space_err[(mode, n)] for n in p["nodes"]])
        for newton in p["newtons"]:
            issues += monotone_issues(f"time, {mode}, newton={nt(newton)}", p["steps"],
                                      [time_err[(mode, s, newton)] for s in p["steps"]])
    w("\n## Monotonicity\n\n")
    w("".join(f"- {m}\n" for m in issues) if issues else "- convergence is monotone in every "
      "sequence\n")

    w(f"\n## Setting within {TOLERANCE:.1%} of the reference for both modes\n\n")
    w("Estimate: max over modes of |e_space(n_nodes)| + |e_time(steps_per_cycle, "
      "newton_iterations)|; cost proxy (n_nodes - 1) x steps_per_cycle x newton_iterations "
      "(newton n/a counts as 1). Direct check: against the combined reference (n_nodes, "
      f"steps_per_cycle, newton_iterations) = {setting(combined_ref)}.\n\n")
    w("| setting (n_nodes, steps, newton) | estimated max error | planar direct error | "
      "helical direct error | planar run time (s) |\n|---|---:|---:|---:|---:|\n")
    direct = {}
    for label, cfg_t, est in [(lb, c, estimates[lb]) for lb, c in checked] + (
            [("cheapest", chosen, ok[0][1])] if chosen else []):
        direct[label] = {m: rel(checks[(label, m)], checks[("combined reference", m)])
                         for m in MODES}
        w(f"| {label} {setting(cfg_t)} | {fmt(est, '.3e')} | {direct[label]['planar']:+.3e} | "
          f"{direct[label]['helical']:+.3e} | {timing[label]:.3f} |\n")
    w(f"| combined reference {setting(combined_ref)} | - | "
      + " | ".join(f"{checks[('combined reference', m)] * 1e6:.6f} um/s" for m in MODES)
      + " | - |\n\n")
    if chosen:
        dmax = max(abs(x) for x in direct["cheapest"].values())
        w(f"Cheapest setting within {TOLERANCE:.1%} for both modes: (n_nodes, steps_per_cycle, "
          f"newton_iterations) = {setting(chosen)} (estimated {ok[0][1]:.2%}, direct {dmax:.2%}"
          f"{'' if dmax <= TOLERANCE else ': the direct check FAILS the tolerance'}).\n")
    else:
        w(f"No studied setting is within {TOLERANCE:.1%} for both modes.\n")
    for label, cfg_t in checked:
        dmax = max(abs(x) for x in direct[label].values())
        verdict = "within" if dmax <= TOLERANCE else "NOT within"
        name = "Current SimConfig() defaults" if label == "defaults" else "The brief's defaults"
        est = estimates[label]
        w(f"{name} {setting(cfg_t)}: {verdict} {TOLERANCE:.1%} (direct max error {dmax:.2%}"
          + (f", estimated {est:.2%}" if est is not None else "") + ").\n")
    w(f"\nTransient check at the defaults {setting(DEFAULTS)}: the speed averaged over cycles "
      f"{N_TRANSIENT + 1}-{N_TRANSIENT + N_CYCLES} differs from that over cycles "
      f"{N_TRANSIENT + 7}-{N_TRANSIENT + 6 + N_CYCLES} by "
      + ", ".join(f"{rel(checks[('defaults', m)], late[m]):+.2%} ({m})" for m in MODES)
      + "; rsj.transient_cycles chooses "
      + ", ".join(f"{rsj.transient_cycles(runner.robot, runner.fluid, MODES[m](frequency=1.0))}"
                  f" ({m})" for m in MODES)
      + f". The study's n_transient = {N_TRANSIENT} is for comparability only; its absolute "
      "speeds include that residual transient.\n")
    w(f"\nWall time of the study: {elapsed:.0f} s "
      f"({len(runner.cache)} distinct settings, each compiled once).\n")

    text = md.getvalue()
    print(text)
    atomic_write(out / "convergence.md", text)

    fields = ["study", "mode", "n_nodes", "steps_per_cycle", "newton_iterations", "reference",
              "n_transient", "n_cycles", "speed_um_s", "rel_error", "observed_order",
              "first_call_s"]
    buf = io.StringIO()
    cw = csv.DictWriter(buf, fieldnames=fields, lineterminator="\n")
    cw.writeheader()
    for r in rows:
        key = (r["mode"], r["n_nodes"], r["steps_per_cycle"], r["newton_iterations"])
        cw.writerow({**r, "n_transient": N_TRANSIENT, "n_cycles": N_CYCLES,
                     "speed_um_s": f"{r['speed_um_s']:.9f}",
                     "rel_error": f"{r['rel_error']:.6e}",
                     "observed_order": (f"{r['observed_order']:.4f}"
                                        if math.isfinite(r["observed_order"]) else ""),
                     "first_call_s": f"{runner.cache[key][1]:.3f}"})
    atomic_write(out / "convergence.csv", buf.getvalue())

    fig, (ax1, ax2) = plt.subplots(1, 2, figsize=(11, 4.5))
    colors = {"planar": "tab:blue", "helical": "tab:orange"}
    for mode in MODES:
        xs = [n for n in p["nodes"] if abs(space_err[(mode, n)]) > 0]
        ax1.loglog(xs, [abs(space_err[(mode, n)]) for n in xs], "o-", color=colors[mode],
                   label=mode)
        for newton, ls in zip(p["newtons"], ["-", "--", ":", "-."]):
            xs = [s for s in p["steps"] if abs(time_err[(mode, s, newton)]) > 0]
            ax2.loglog(xs, [abs(time_err[(mode, s, newton)]) for s in xs], "o" + ls,
                       color=colors[mode], label=f"{mode}, newton={nt(newton)}")
    for ax, xs in ((ax1, p["nodes"]), (ax2, p["steps"])):
        ax.axhline(TOLERANCE, color="gray", lw=0.8, ls="--", label=f"{TOLERANCE:.1%}")
        ax.set_xticks(xs)
        ax.set_xticklabels([str(x) for x in xs])
        ax.minorticks_off()
        ax.set_ylabel("|relative error| of the mean speed")
        ax.grid(True, which="both", alpha=0.3)
        ax.legend(fontsize=7)
    ax1.set_xlabel(f"n_nodes (steps_per_cycle={s_fine}, newton={nt(it_fine)}; "
                   f"ref {p['node_ref']})")
    ax2.set_xlabel(f"steps_per_cycle (n_nodes={n0}; ref {s_ref}, newton={nt(it_ref)})")
    fig.suptitle(f"Mean-speed convergence, n_transient={N_TRANSIENT}, n_cycles={N_CYCLES}")
    fig.tight_layout()
    png = io.BytesIO()
    fig.savefig(png, format="png", dpi=120)
    plt.close(fig)
    atomic_write(out / "convergence.png", png.getvalue(), mode="wb")
    print(f"wrote {out / 'convergence.md'}, {out / 'convergence.csv'}, {out / 'convergence.png'}")


if __name__ == "__main__":
    main()
