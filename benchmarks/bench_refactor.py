"""What a restructuring of the library costs: the working tree against a base commit, in one run.

For each tree, in a fresh process (no persistent compilation cache), float64, `SimConfig()`:
1. the first `rsj.simulate` of the paper's robot (planar, 1 Pa s, 1 Hz) after `import`:
   trace, compile and run, then a second call (the run alone);
2. the six points of `bench_orbit.py` (planar and helical at 1 Pa s 1 Hz, 5 Pa s 4 Hz and
   10 Pa s 8 Hz): each point's first call, then the best of `--repeats` calls, and its speed
   (which a restructuring must leave alone to the orbit tolerance).
The base is checked out into a temporary git worktree. The trees run one after the other,
`--rounds` times alternately, and the table reports each figure's best round and the ratio
working tree / base.

    python benchmarks/bench_refactor.py --base 8889913
"""

import argparse
import json
import pathlib
import subprocess
import sys
import tempfile

ROOT = pathlib.Path(__file__).resolve().parent.parent

CHILD = r"""
import json, time
import jax
jax.config.update("jax_enable_x64", True)
import robosperm_jax as rsj
out = {}
robot = rsj.Robot()
t = time.perf_counter()
rsj.simulate(robot, rsj.Fluid(viscosity=1.0), rsj.PlanarField(frequency=1.0))
out["first simulate"] = time.perf_counter() - t
t = time.perf_counter()
rsj.simulate(robot, rsj.Fluid(viscosity=1.0), rsj.PlanarField(frequency=1.0))
out["second simulate"] = time.perf_counter() - t
for mode, field in (("planar", rsj.PlanarField), ("helical", rsj.HelicalField)):
    for mu, f in ((1.0, 1.0), (5.0, 4.0), (10.0, 8.0)):
        args = (robot, rsj.Fluid(viscosity=mu), field(frequency=f))
        t = time.perf_counter()
        r = rsj.simulate(*args, throw=False)
        first = time.perf_counter() - t
        best = float("inf")
        for _ in range(REPEATS):
            t = time.perf_counter()
            rsj.simulate(*args, throw=False)
            best = min(best, time.perf_counter() - t)
        key = f"{mode} {mu:g} Pa s {f:g} Hz"
        out[key + ": first call"] = first
        out[key + ": run"] = best
        out[key + ": speed"] = float(r.mean_speed)
        out[key + ": status"] = r.status_name
print("RESULT " + json.dumps(out))
"""


def measure(tree, repeats):
    code = CHILD.replace("REPEATS", str(repeats))
    proc = subprocess.run([sys.executable, "-c", code], cwd=tree, capture_output=True,
                          text=True, check=True)
    line = [x for x in proc.stdout.splitlines() if x.startswith("RESULT ")][-1]
    return json.loads(line[len("RESULT "):])


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--base", required=True, help="the commit to compare with")
    parser.add_argument("--repeats", type=int, default=3)
    parser.add_argument("--rounds", type=int, default=1)
    args = parser.parse_args()
    with tempfile.TemporaryDirectory() as tmp:
        base = pathlib.Path(tmp) / "base"
        subprocess.run(["git", "-C", str(ROOT), "worktree", "add", "--detach", "-q", str(base),
                        args.base], check=True)
        try:
            runs = {"base": [], "tree": []}
            for _ in range(args.rounds):
                for name, tree in (("base", base), ("tree", ROOT)):
                    print(f"measuring {name} ...", file=sys.stderr, flush=True)
                    runs[name].append(measure(tree, args.repeats))
        finally:
            subprocess.run(["git", "-C", str(ROOT), "worktree", "remove", "--force", str(base)],
                           check=True)
    head = subprocess.run(["git", "-C", str(ROOT), "rev-parse", "--short", "HEAD"],
                          capture_output=True, text=True, check=True).stdout.strip()
    print(f"bench_refactor: working tree (HEAD {head}) against {args.base}, "
          f"{args.rounds} round(s), best of {args.repeats} runs; seconds\n")
    print(f"| figure | {args.base} | working tree | ratio |")
    print("|---|---|---|---|")
    for key in runs["base"][0]:
        values = [[r[key] for r in runs[name]] for name in ("base", "tree")]
        if isinstance(values[0][0], str):
            print(f"| {key} | {values[0][0]} | {values[1][0]} | |")
        elif key.endswith("speed"):
            rel = values[1][0] / values[0][0] - 1
            print(f"| {key} (m/s) | {values[0][0]:.9e} | {values[1][0]:.9e} | {rel:+.1e} |")
        else:
            b, t = min(values[0]), min(values[1])
            print(f"| {key} | {b:.3f} | {t:.3f} | {t / b:.2f} |")


if __name__ == "__main__":
    main()
