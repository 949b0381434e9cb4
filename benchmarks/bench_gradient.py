"""Cost of one reverse-mode gradient of `rsj.mean_speed` against the forward pass.

The paper's robot, 1 Pa s, 1 Hz, planar field, the default resolution without error control,
float64, by the periodic-orbit engine (the default) and by the transient reference
(`rsj.transient_cycles` periods, then 5 averaged). Prints, measured in this run, for each:
- time: best-of-N (and median) wall time, calls interleaved, of the jitted forward pass and
  of the jitted value-and-gradient with respect to tail_length, youngs_modulus and frequency,
  and their ratio;
- memory: XLA's compiled memory plan of each (arguments + outputs + temporaries, bytes; this is
  the peak the executable allocates), and their ratio.
Then the same ratios for the engine at `bench_orbit.py`'s single points, (1 Pa s, 1 Hz),
(5, 4) and (10, 8) in both modes.
Run: `make bench-grad` or `.venv/bin/python benchmarks/bench_gradient.py`.
"""

import argparse

import jax

jax.config.update("jax_enable_x64", True)

import jax.numpy as jnp  # noqa: E402
from bench_orbit import FIELDS, POINTS, best_times  # noqa: E402

import robosperm_jax as rsj  # noqa: E402
from robosperm_jax._integrate import initial_state  # noqa: E402
from robosperm_jax._simulate import tail_setup  # noqa: E402
from robosperm_jax._steady import periodic as _periodic  # noqa: E402
from robosperm_jax._steady.orbit import warm_up  # noqa: E402
from robosperm_jax._steady.relaxation import orbit_warmup  # noqa: E402


def speed(params, fluid, config):
    length, modulus, freq = params
    robot = rsj.Robot(tail_length=length, youngs_modulus=modulus)
    return rsj.mean_speed(robot, fluid, rsj.PlanarField(frequency=freq), config)


def planned_bytes(compiled):
    m = compiled.memory_analysis()
    return m.argument_size_in_bytes + m.output_size_in_bytes + m.temp_size_in_bytes


def period_passes(fluid, field, config, warmup, repeats):
    """Best-of-`repeats` wall times (s) of the passes through one period that a gradient of
    the engine is made of, at `config`'s resolution from the state after `warmup` periods:
    the period map's forward pass, a tangent (JVP), a linearisation that keeps every step's
    residuals with one cotangent (`jax.vjp` and its first application), and each further
    cotangent (from four applications against one). Returns a dict."""
    th = (rsj.Robot(), fluid, field)
    steps, shapes = config.steps_per_cycle, config.shapes_per_cycle
    dtype = jnp.float64

    def make_step(t):
        return tail_setup(*t, config, dtype)[2]

    state, _ = jax.jit(lambda s: warm_up(make_step(th), s, warmup, shapes, steps // shapes))(
        initial_state(field, config.n_nodes - 1, dtype))
    z = _periodic.pack(state, state.rot, steps)

    def phi(u, t):
        return _periodic.period_map(make_step(t), steps, shapes, state.rot, state)(u)[0]

    def cotangents(u, t, k):
        pull = jax.vjp(phi, u, t)[1]
        v = u
        for _ in range(k):
            v = pull(v)[0]
        return v

    fns = [jax.jit(phi),
           jax.jit(lambda u, t: jax.jvp(lambda w: phi(w, t), (u,), (u,))[1]),
           jax.jit(lambda u, t: cotangents(u, t, 1)),
           jax.jit(lambda u, t: cotangents(u, t, 4))]
    (t_f, _), (t_jvp, _), (t_v1, _), (t_v4, _) = best_times(fns, (z, th), repeats)
    more = (t_v4 - t_v1) / 3
    return {"forward": t_f, "tangent": t_jvp, "linearise": t_v1 - more, "cotangent": more}


def benchmark_points(repeats, solver):
    """The engine's gradient against its forward pass at `bench_orbit.py`'s single points
    (both modes; the default resolution, no error control, each point's own warm-up): time
    (best of `repeats`, calls interleaved) and memory plan."""
    print("| mode | mu (Pa s) | f (Hz) | forward | value+grad | ratio | ratio of medians | "
          "memory value+grad / forward |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for (mu, f), (mode, field_type) in [(p, m) for p in POINTS for m in FIELDS.items()]:
        jax.clear_caches()  # two programs a row; keep the process's memory mappings low
        fluid, field = rsj.Fluid(viscosity=mu), field_type(frequency=f)
        warmup = orbit_warmup(rsj.Robot(), fluid, field, rsj.PeriodicOrbit())
        config = rsj.SimConfig(n_transient=warmup, solver=solver, accuracy=None)

        def value(p, fluid=fluid, field_type=field_type, config=config):
            robot = rsj.Robot(tail_length=p[0], youngs_modulus=p[1])
            return rsj.mean_speed(robot, fluid, field_type(frequency=p[2]), config)

        params = (jnp.asarray(300e-6), jnp.asarray(0.58e9), jnp.asarray(f))
        fwd_c = jax.jit(value).lower(params).compile()
        grad_c = jax.jit(jax.value_and_grad(value)).lower(params).compile()
        (t_f, med_f), (t_g, med_g) = best_times([fwd_c, grad_c], (params,), repeats)
        print(f"| {mode} | {mu:g} | {f:g} | {t_f * 1e3:.1f} ms | {t_g * 1e3:.1f} ms | "
              f"{t_g / t_f:.2f} | {med_g / med_f:.2f} | "
              f"{planned_bytes(grad_c) / planned_bytes(fwd_c):.1f} |", flush=True)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--repeats", type=int, default=11, help="timed runs of each (default 11)")
    ap.add_argument("--solver", default="auto", help="SimConfig.solver (default auto)")
    args = ap.parse_args()
    fluid = rsj.Fluid(viscosity=1.0)
    n_tr = rsj.transient_cycles(rsj.Robot(), fluid, rsj.PlanarField(frequency=1.0))
    # Under jit the warm-up must be given: the one the engine picks at this point.
    warmup = orbit_warmup(rsj.Robot(), fluid, rsj.PlanarField(frequency=1.0), rsj.PeriodicOrbit())
    configs = {  # what each steady state costs at the default resolution
        f"PeriodicOrbit() (the default; {warmup} periods of warm-up; implicit gradient)":
            rsj.SimConfig(n_transient=warmup, solver=args.solver, accuracy=None),
        "PeriodicOrbit(store_period=False) (the period rematerialised)":
            rsj.SimConfig(n_transient=warmup, solver=args.solver, accuracy=None,
                          steady_state=rsj.PeriodicOrbit(store_period=False)),
        f"Transient(), {n_tr} + 5 cycles (reverse mode through the scan)":
            rsj.SimConfig(n_transient=n_tr, solver=args.solver, steady_state=rsj.Transient()),
    }
    params = (jnp.asarray(300e-6), jnp.asarray(0.58e9), jnp.asarray(1.0))
    dev = jax.devices()[0]
    print(f"robosperm_jax {rsj.__version__}, jax {jax.__version__}, {dev.platform}, float64; "
          f"SimConfig(n_nodes=24, steps_per_cycle=128), solver {args.solver!r}, no error "
          "control; planar, 1 Pa s, 1 Hz; gradient w.r.t. (tail_length, youngs_modulus, "
          "frequency)")
    print()
    print(f"| steady state | forward (best of {args.repeats}) | value+grad | ratio | "
          "ratio of medians | memory forward (XLA plan) | memory value+grad | ratio |")
    print("|---|---:|---:|---:|---:|---:|---:|---:|")
    for name, config in configs.items():
        fwd = jax.jit(speed, static_argnums=2)
        grad = jax.jit(jax.value_and_grad(speed), static_argnums=2)
        fwd_c = fwd.lower(params, fluid, config).compile()
        grad_c = grad.lower(params, fluid, config).compile()
        (t_f, med_f), (t_g, med_g) = best_times([fwd_c, grad_c], (params, fluid), args.repeats)
        m_f, m_g = planned_bytes(fwd_c), planned_bytes(grad_c)
        print(f"| {name} | {t_f * 1e3:.1f} ms | {t_g * 1e3:.1f} ms | {t_g / t_f:.2f} | "
              f"{med_g / med_f:.2f} | {m_f / 2**10:.1f} KiB | {m_g / 2**10:.1f} KiB | "
              f"{m_g / m_f:.1f} |")
    # Where the engine's gradient spends its time: passes through one period.
    engine = next(iter(configs.values()))
    field = rsj.PlanarField(frequency=1.0)
    res = rsj.simulate(rsj.Robot(), fluid, field, engine)
    periods = res.n_transient + int(res.orbit_iterations)
    passes = period_passes(fluid, field, engine, warmup, args.repeats)
    print()
    print(f"Passes through one period at this point (best of {args.repeats}); the engine's "
          f"forward pass runs {periods} periods ({res.n_transient} of warm-up, "
          f"{int(res.orbit_iterations)} of the solve, whose last is the reported one).")
    print()
    print("| pass through one period | time | / forward period |")
    print("|---|---:|---:|")
    labels = {"forward": "forward (the period map)", "tangent": "tangent (JVP)",
              "linearise": "linearisation keeping each step's residuals",
              "cotangent": "each cotangent (VJP) from it"}
    for key, label in labels.items():
        print(f"| {label} | {passes[key] * 1e3:.1f} ms | "
              f"{passes[key] / passes['forward']:.1f} |")
    print()
    print("The implicit gradient linearises the period map once at the orbit (in the state "
          "and the parameters together), then applies one cotangent of that linearisation per "
          "Krylov step of the adjoint solve and one for the parameters. The reported period, "
          "from which the mean speed is taken, is an output of that same linearisation: one "
          "more cotangent, no recomputation. With the forward pass's periods, these set the "
          "ratio above.")
    print()
    print("The engine's gradient solves the adjoint of one period with VJPs through it; by "
          "default it keeps that period's linearisation (each step's matrix products and solve "
          "factorisation: its memory does not grow with the transient, but with the steps of "
          "a period), and with store_period=False it recomputes the period at each Krylov "
          "step from checkpoints; the transient's gradient keeps the scan's checkpoints. "
          "Gradients at slow-alignment points: below.")
    print()
    print(f"The engine's gradient at bench_orbit.py's single points (best of {args.repeats}, "
          "calls interleaved; the default resolution without error control, each point's "
          "warm-up):")
    print()
    benchmark_points(args.repeats, args.solver)


if __name__ == "__main__":
    main()
