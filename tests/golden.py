"""A golden set of public calls, one per capability, recorded before the library is
restructured so that the restructuring can be checked to change no number.

`python tests/golden.py` (from the repository root, in the project's environment) runs every
case and writes `tests/data/golden.json`; `tests/test_golden.py` runs them again and compares.
Each case returns {name: number, list of numbers or status name}. The cases use the public API
only, at small resolutions (the suite is compile-bound), with the orbit solved to 1e-11 where
the configuration is the case's own, so that what is compared is the model and its
discretisation, not where an iterative solve happened to stop.
"""

import json
import pathlib
import sys

import jax
import jax.numpy as jnp
import numpy as np

import robosperm_jax as rsj

# float64, as the suite (tests/conftest.py), before any input is made: a Robot made before
# would keep float32 leaves and run in mixed precision.
jax.config.update("jax_enable_x64", True)
PATH = pathlib.Path(__file__).parent / "data" / "golden.json"
TIGHT = rsj.PeriodicOrbit(tol=1e-11, max_iterations=120)
SMALL = dict(n_nodes=12, steps_per_cycle=64, shapes_per_cycle=16, n_cycles=1)
ORBIT = rsj.SimConfig(**SMALL, steady_state=TIGHT)
ROBOT = rsj.Robot()


def _fields(mode, f):
    return rsj.PlanarField(frequency=f) if mode == "planar" else rsj.HelicalField(frequency=f)


def _result(r):
    """What a `Result` is compared on: its status, the speed and velocity, the wave and the
    last tail shape, and (where estimated) the error bound and the resolution reached."""
    out = {"status": r.status_name, "mean_speed": float(r.mean_speed),
           "mean_velocity": np.asarray(r.mean_velocity).tolist(),
           "wave_amplitude": float(r.wave_amplitude),
           "max_slope": float(r.max_slope),
           "tail_shape_end": np.asarray(r.tail_shape[-1]).ravel().tolist(),
           "n_nodes": r.n_nodes, "steps_per_cycle": r.steps_per_cycle}
    if np.isfinite(float(r.speed_error)):
        out["speed_error"] = float(r.speed_error)
    return out


def beam_planar():
    return _result(rsj.simulate(ROBOT, rsj.Fluid(viscosity=1.0), _fields("planar", 1.0), ORBIT))


def rod_helical():
    cfg = rsj.SimConfig(**SMALL, steady_state=TIGHT, tail_model="rod")
    return _result(rsj.simulate(ROBOT, rsj.Fluid(viscosity=1.0), _fields("helical", 2.0), cfg))


def beam_paper_head():
    cfg = rsj.SimConfig(**SMALL, steady_state=TIGHT, head_model="paper")
    return _result(rsj.simulate(ROBOT, rsj.Fluid(viscosity=5.0), _fields("planar", 4.0), cfg))


def beam_timoshenko():
    cfg = rsj.SimConfig(**SMALL, steady_state=TIGHT, timoshenko=True)
    return _result(rsj.simulate(ROBOT, rsj.Fluid(viscosity=1.0), _fields("planar", 2.0), cfg))


def nonlocal_rod():
    cfg = rsj.SimConfig(**SMALL, steady_state=TIGHT, tail_model="rod",
                        hydrodynamics=rsj.Nonlocal(head_points=64))
    return _result(rsj.simulate(ROBOT, rsj.Fluid(viscosity=1.0), _fields("planar", 1.0), cfg))


def nonlocal_beam():
    cfg = rsj.SimConfig(**SMALL, steady_state=TIGHT, hydrodynamics=rsj.Nonlocal(head_points=64))
    return _result(rsj.simulate(ROBOT, rsj.Fluid(viscosity=1.0), _fields("helical", 1.0), cfg))


def transient():
    cfg = rsj.SimConfig(**SMALL, steady_state=rsj.Transient(), n_transient=12)
    return _result(rsj.simulate(ROBOT, rsj.Fluid(viscosity=1.0), _fields("helical", 1.0), cfg))


def default_controlled():
    """The default `SimConfig()`: the error-controlled orbit at the default resolution and
    tolerance, at a point where the control refines (helical, 5 Pa s, 4 Hz)."""
    return _result(rsj.simulate(ROBOT, rsj.Fluid(viscosity=5.0), _fields("helical", 4.0)))


def tethered():
    r = rsj.tethered(ROBOT, rsj.Fluid(viscosity=1.0), _fields("planar", 1.0), ORBIT)
    return {"status": rsj.Status(int(r.status)).name, "mean_thrust": float(r.mean_thrust),
            "tail_thrust": float(r.tail_thrust), "mean_torque": np.asarray(r.mean_torque).tolist(),
            "tip_amplitude": float(r.tip_amplitude),
            "max_torque": float(np.max(np.abs(np.asarray(r.torque))))}


def gradient():
    cfg = rsj.SimConfig(**SMALL, steady_state=TIGHT, n_transient=4)
    fluid, field = rsj.Fluid(viscosity=1.0), _fields("planar", 2.0)

    def speed(log_e, length):
        robot = rsj.Robot(youngs_modulus=jnp.exp(log_e), tail_length=length)
        return rsj.mean_speed(robot, fluid, field, cfg)

    value, grads = jax.value_and_grad(speed, argnums=(0, 1))(jnp.log(ROBOT.youngs_modulus),
                                                             ROBOT.tail_length)
    return {"mean_speed": float(value), "d_log_modulus": float(grads[0]),
            "d_tail_length": float(grads[1])}


def small_sweep():
    cfg = rsj.SimConfig(**SMALL, steady_state=TIGHT)
    ds = rsj.sweep(ROBOT, rsj.Fluid(), {"planar": _fields("planar", 1.0),
                                        "helical": _fields("helical", 1.0)}, cfg,
                   grid={"viscosity": [1.0, 5.0], "frequency": [1.0, 3.0]})
    return {"mean_speed": np.asarray(ds["mean_speed"].values).ravel().tolist(),
            "status": [rsj.Status(int(s)).name for s in np.asarray(ds["status"]).ravel()]}


def calibration_step():
    cfg = rsj.SimConfig(**SMALL, steady_state=TIGHT, n_transient=4)
    meas = [rsj.SpeedMeasurement("planar", 1.0, 1.0, 18.9e-6, 0.5e-6),
            rsj.SpeedMeasurement("helical", 1.0, 1.0, 13.7e-6, 0.5e-6)]
    fit = rsj.calibrate(meas, config=cfg, free=("magnetic_moment",), max_steps=1)
    return {"magnetic_moment": float(fit.values["magnetic_moment"]), "chi2": float(fit.chi2),
            "predictions": np.asarray(fit.predictions).tolist()}


def design_step():
    cfg = rsj.SimConfig(**SMALL, steady_state=TIGHT, n_transient=4)
    res = rsj.optimize_design(ROBOT, rsj.Fluid(viscosity=1.0), _fields("planar", 2.0), cfg,
                              free=("tail_length", "frequency"), steps=1)
    return {"tail_length": float(res.values["tail_length"]),
            "frequency": float(res.values["frequency"]), "objective": float(res.objective)}


def stroke():
    t = np.linspace(0.0, 1.0, 33)
    q = np.linspace(0.0, 1.0, 16)
    length = float(ROBOT.tail_length)
    phase = 2 * np.pi * (1.2 * q[None, :] - t[:, None])
    y = 0.15 * length * q[None, :] ** 2 * np.sin(phase)
    shapes = np.stack([-length * np.broadcast_to(q, y.shape), y, 0.3 * y], axis=-1)
    out = {}
    for hydro in ("rft", rsj.Nonlocal(head_points=64)):
        r = rsj.stroke_speed(ROBOT, rsj.Fluid(viscosity=1.0), t, shapes, hydrodynamics=hydro)
        name = "rft" if hydro == "rft" else "nonlocal"
        out[f"{name}_mean_speed"] = float(r.mean_speed)
        out[f"{name}_mean_velocity"] = np.asarray(r.mean_velocity).tolist()
    return out


CASES = {f.__name__: f for f in (
    beam_planar, rod_helical, beam_paper_head, beam_timoshenko, nonlocal_rod, nonlocal_beam,
    transient, default_controlled, tethered, gradient, small_sweep, calibration_step,
    design_step, stroke)}


def main(names):
    record = json.loads(PATH.read_text()) if PATH.exists() else {}
    for name in names or CASES:
        record[name] = CASES[name]()
        print(name, record[name].get("status", ""), flush=True)
    PATH.parent.mkdir(exist_ok=True)
    tmp = PATH.with_suffix(".tmp")
    tmp.write_text(json.dumps(record, indent=1, sort_keys=True) + "\n")
    tmp.replace(PATH)


if __name__ == "__main__":
    main(sys.argv[1:])
