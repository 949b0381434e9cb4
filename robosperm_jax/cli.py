"""robosperm: simulate, sweep, design and calibrate the soft robotic sperm from the shell.

    robosperm simulate --mode helical --viscosity 1 --frequency 2 --out results/run
    robosperm sweep --modes planar,helical --viscosity 1,5 --frequency 1:8:8 --out grid.nc
    robosperm map | optimize | calibrate | reproduce | animate [script options]

`simulate` and `sweep` use the library directly. `map`, `optimize`, `calibrate`,
`reproduce` and `animate` run the scripts of a source checkout (experiments/, optimize/),
passing the remaining options on. Flags take the user's units (um, GPa, Hz, Pa s, mT,
degrees). Bad arguments print one line and exit with status 2; a failed simulation exits
with status 1. With JAX_COMPILATION_CACHE_DIR set (the make targets set it), compiled
programs are kept between runs in JAX's persistent compilation cache.
"""

import argparse
import json
import pathlib
import runpy
import sys

import numpy as np

SCRIPTS = {
    "map": "experiments/sperm_number_map.py",
    "optimize": "optimize/design.py",
    "calibrate": "optimize/calibrate.py",
    "reproduce": "experiments/reproduce.py",
    "animate": "experiments/animate.py",
}


class _Parser(argparse.ArgumentParser):
    def error(self, message):  # one line, exit status 2 (argparse prints usage too)
        self.exit(2, f"{self.prog}: error: {message}\n")


def _floats(text):
    """'1,2,5' or 'lo:hi:n' (n evenly spaced values) -> list of floats."""
    try:
        if ":" in text:
            lo, hi, n = text.split(":")
            return list(np.linspace(float(lo), float(hi), int(n)))
        return [float(v) for v in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected 'a,b,c' or 'lo:hi:n', got {text!r}") from None


def _add_model_flags(p, many=False):
    kind = _floats if many else float
    suffix = " (a list 'a,b' or 'lo:hi:n')" if many else ""
    p.add_argument("--viscosity", type=kind, default=[1.0] if many else 1.0,
                   help=f"fluid viscosity, Pa s{suffix} (default 1)")
    p.add_argument("--frequency", type=kind, default=[1.0] if many else 1.0,
                   help=f"field frequency, Hz{suffix} (default 1)")
    p.add_argument("--strength", type=float, default=None,
                   help="field strength B0, mT (default: the calibrated 70)")
    p.add_argument("--sweep", type=float, default=45.0,
                   help="planar sweep amplitude beta0, degrees (default 45)")
    p.add_argument("--cone", type=float, default=45.0,
                   help="helical cone half-angle, degrees (default 45)")
    p.add_argument("--tail-length", type=float, default=300.0, help="tail length, um (default 300)")
    p.add_argument("--tail-radius", type=float, default=1.5, help="tail radius, um (default 1.5)")
    p.add_argument("--modulus", type=float, default=0.58,
                   help="tail Young's modulus, GPa (default 0.58)")
    p.add_argument("--moment", type=float, default=None,
                   help="head magnetic moment, A m^2 (default: the calibrated 1.5e-9)")
    p.add_argument("--nodes", type=int, default=24, help="tail nodes (default 24)")
    p.add_argument("--steps-per-cycle", type=int, default=128,
                   help="time steps per field period (default 128)")
    p.add_argument("--accuracy", default="auto",
                   help="target on the mean speed's discretisation error, a fraction: the "
                        "resolution is refined per run until the estimate is under it; 'none' "
                        "keeps --nodes and --steps-per-cycle exactly (default 'auto': 0.005 at "
                        "the default resolution under RFT, none at one you set and under "
                        "--hydrodynamics nonlocal, where a number turns it on)")
    p.add_argument("--cycles", type=int, default=None,
                   help="averaged periods (default 1 on the solved periodic orbit, 5 after a "
                        "transient)")
    p.add_argument("--transient", type=int, default=None,
                   help="periods simulated before averaging (--steady-state transient) or "
                        "before the orbit solve (default: from the physics)")
    p.add_argument("--steady-state", choices=("orbit", "transient"), default="orbit",
                   help="reach the periodic state by solving for it (orbit, default) or by "
                        "integrating a transient")
    p.add_argument("--tail-model", choices=("small_deflection", "rod"),
                   default="small_deflection",
                   help="tail model: the paper's small-deflection beam, or the geometrically "
                        "exact rod (default small_deflection)")
    p.add_argument("--head-model", choices=("exact", "paper"), default="exact",
                   help="head resistance: the exact prolate spheroid, or the paper's "
                        "slender-body Eqs 12-13 (default exact)")
    p.add_argument("--hydrodynamics", choices=("rft", "nonlocal"), default="rft",
                   help="the fluid's forces: the paper's resistive-force theory, or the nonlocal "
                        "Stokes flow of the whole robot (default rft)")
    p.add_argument("--float32", action="store_true", help="single precision (default float64)")


def build_parser():
    parser = _Parser(prog="robosperm", description=__doc__.split("\n\n")[0])
    sub = parser.add_subparsers(dest="command", required=True, parser_class=_Parser)
    p = sub.add_parser("simulate", help="one run: speed and diagnostics; saves shapes and "
                                        "trajectory", description="Simulate one robot.")
    p.add_argument("--mode", choices=("planar", "helical"), default="planar",
                   help="field mode (default planar)")
    _add_model_flags(p)
    p.add_argument("--out", default=None,
                   help="folder for result.json and trajectory.npz (default: print only)")
    p = sub.add_parser("sweep", help="a grid of simulations to netCDF, with progress",
                       description="Sweep modes x viscosities x frequencies to netCDF.")
    p.add_argument("--modes", default="planar,helical", help="comma-separated modes")
    _add_model_flags(p, many=True)
    p.add_argument("--diagnostics", default="mean_speed,wave_amplitude,wavelength",
                   help="comma-separated diagnostics (see rsj.DIAGNOSTICS, and sperm_number)")
    p.add_argument("--chunk", type=int, default=64, help="simulations per batch (default 64)")
    p.add_argument("--out", required=True,
                   help="netCDF file; an interrupted sweep resumes from it")
    for name, script in SCRIPTS.items():
        sub.add_parser(name, help=f"run {script} (options after the command go to it; "
                                  "--help lists them)", add_help=False)
    return parser


def atomic_write(path, write):
    from robosperm_jax._io import atomic_write as write_atomically

    write_atomically(path, write)


def _model(args, mode, viscosity, frequency):
    import robosperm_jax as rsj

    robot_kw = dict(tail_length=args.tail_length * 1e-6, tail_radius=args.tail_radius * 1e-6,
                    youngs_modulus=args.modulus * 1e9)
    if args.moment is not None:
        robot_kw["magnetic_moment"] = args.moment
    field_kw = {} if args.strength is None else {"strength": args.strength * 1e-3}
    if mode == "planar":
        field = rsj.PlanarField(frequency=frequency, sweep=np.radians(args.sweep), **field_kw)
    elif mode == "helical":
        field = rsj.HelicalField(frequency=frequency, cone_angle=np.radians(args.cone), **field_kw)
    else:
        raise ValueError(f"mode must be planar or helical, got {mode!r}")
    steady = rsj.PeriodicOrbit() if args.steady_state == "orbit" else rsj.Transient()
    config = rsj.SimConfig(n_nodes=args.nodes, steps_per_cycle=args.steps_per_cycle,
                           n_cycles=args.cycles, n_transient=args.transient,
                           tail_model=args.tail_model, steady_state=steady,
                           head_model=args.head_model, hydrodynamics=args.hydrodynamics,
                           accuracy=_accuracy(args.accuracy))
    return rsj.Robot(**robot_kw), rsj.Fluid(viscosity=viscosity), field, config


def _accuracy(text):
    if text in ("auto", "none"):
        return None if text == "none" else "auto"
    try:
        return float(text)
    except ValueError:
        raise ValueError(f"--accuracy must be a fraction, 'auto' or 'none', got {text!r}") \
            from None


def cmd_simulate(args):
    import robosperm_jax as rsj

    robot, fluid, field, config = _model(args, args.mode, args.viscosity, args.frequency)
    res = rsj.simulate(robot, fluid, field, config, throw=False)
    speed = float(res.mean_speed)
    status = rsj.Status(int(res.status))
    summary = {
        "mode": args.mode, "viscosity_Pa_s": args.viscosity, "frequency_Hz": args.frequency,
        "mean_speed_um_s": speed * 1e6,
        "body_lengths_per_cycle": speed / (float(robot.tail_length + robot.head_length)
                                           * args.frequency),
        "wave_amplitude_um": float(res.wave_amplitude) * 1e6,
        "wavelength_um": float(res.wavelength) * 1e6,
        "head_wobble_deg": float(np.degrees(res.head_wobble)),
        "lateral_drift_um_s": float(res.lateral_drift) * 1e6,
        "sinking_velocity_um_s": float(res.sinking_velocity) * 1e6,
        "sperm_number": float(rsj.sperm_number(robot, fluid, args.frequency, mode=args.mode)),
        "speed_error_um_s": float(res.speed_error) * 1e6,
        "n_nodes": res.n_nodes,
        "steps_per_cycle": res.steps_per_cycle,
        "n_transient": res.n_transient,
        "orbit_iterations": int(res.orbit_iterations),
        "orbit_residual": float(res.orbit_residual),
        "orbit_error": float(res.orbit_error),
        "roll_rate_deg_per_period": float(np.degrees(res.roll_rate) / args.frequency),
        "status": status.name,
        "max_tail_slope": float(res.max_slope),
        "max_head_field_angle_deg": float(np.degrees(res.max_field_angle)),
    }
    width = max(len(k) for k in summary)
    for k, v in summary.items():
        print(f"{k:<{width}}  {v:.6g}" if isinstance(v, float) else f"{k:<{width}}  {v}")
    if args.out:
        out = pathlib.Path(args.out)
        out.mkdir(parents=True, exist_ok=True)
        atomic_write(out / "result.json", lambda p: pathlib.Path(p).write_text(
            json.dumps(summary, indent=2)))
        arrays = {k: np.asarray(getattr(res, k)) for k in (
            "time", "head_position", "junction_position", "orientation", "tail_shape")}
        arrays["tail_lab"] = np.asarray(res.tail_lab())

        def save(p):
            with open(p, "wb") as fh:
                np.savez(fh, **arrays)

        atomic_write(out / "trajectory.npz", save)
        print(f"wrote {out / 'result.json'}, {out / 'trajectory.npz'} (SI units)")
    if not status.usable:  # ok, or asynchronous (long-time means)
        when = float(res.failure_time)
        print(f"robosperm: error: simulation {status.message} (at t = {when:.4g} s)",
              file=sys.stderr)
        return 1
    return 0


def cmd_sweep(args):
    from tqdm import tqdm

    import robosperm_jax as rsj

    modes = [m.strip() for m in args.modes.split(",") if m.strip()]
    fields = {}
    for m in modes:
        robot, fluid, fields[m], config = _model(args, m, args.viscosity[0], args.frequency[0])
    bar = tqdm(desc="sweep", unit="sim")

    def progress(done, total):
        bar.total = total
        bar.n = done
        bar.refresh()

    out = pathlib.Path(args.out)
    out.parent.mkdir(parents=True, exist_ok=True)
    ds = rsj.sweep(robot, fluid, fields, config,
                   grid={"viscosity": args.viscosity, "frequency": args.frequency},
                   diagnostics=[d.strip() for d in args.diagnostics.split(",")],
                   chunk=args.chunk, path=out, callback=progress)
    bar.close()
    print(ds)
    print(f"wrote {out}")
    return 0 if bool(np.isfinite(ds.mean_speed.values).all()) else 1


def _run_script(name, argv):
    root = pathlib.Path(__file__).resolve().parent.parent
    script = root / SCRIPTS[name]
    if not script.exists():
        print(f"robosperm: error: '{name}' needs the source checkout's {SCRIPTS[name]} "
              f"(not found under {root})", file=sys.stderr)
        return 2
    sys.argv = [str(script)] + argv
    sys.path.insert(0, str(script.parent))
    try:
        runpy.run_path(str(script), run_name="__main__")
    except SystemExit as e:
        return e.code if isinstance(e.code, int) else (0 if e.code is None else 1)
    return 0


def main(argv=None):
    argv = sys.argv[1:] if argv is None else list(argv)
    if argv and argv[0] in SCRIPTS:
        return _run_script(argv[0], argv[1:])
    args = build_parser().parse_args(argv)
    import jax

    # float64 unless --float32, scoped to this command (the library never sets it globally).
    with jax.enable_x64(not args.float32):
        try:
            return {"simulate": cmd_simulate, "sweep": cmd_sweep}[args.command](args)
        except ValueError as err:  # invalid physical input, named by the library
            print(f"robosperm: error: {err}", file=sys.stderr)
            return 2


if __name__ == "__main__":
    sys.exit(main())
