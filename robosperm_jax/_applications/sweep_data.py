"""A sweep's data: the grid points' modules (`build`), the diagnostics a sweep stores and
their units, the `xarray.Dataset` it returns, and its file (fingerprint, resume, atomic
write, the gather of several processes' parts)."""

import dataclasses
import hashlib
import itertools
import json
import os

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

from .._diagnostics import sperm_number
from .._fields import HelicalField
from .._io import atomic_write
from .._params import Fluid, Robot
from .._status import Status

_ROBOT = {f.name for f in dataclasses.fields(Robot)}
_FLUID = {f.name for f in dataclasses.fields(Fluid)}


def set_value(module, name, value):
    return eqx.tree_at(lambda m: getattr(m, name), module, jnp.asarray(value))


def build(robot, fluid, field, point):
    """robot, fluid, field with the swept parameters of `point` set. A parameter a field does
    not have (the sweep angle of a helical field) is skipped: it is not that mode's."""
    for name, value in point.items():
        if name in _ROBOT:
            robot = set_value(robot, name, value)
        elif name in _FLUID:
            fluid = set_value(fluid, name, value)
        elif name in {f.name for f in dataclasses.fields(field)}:
            field = set_value(field, name, value)
    return robot, fluid, field


def check_names(names, fields):
    field_names = set().union(*({f.name for f in dataclasses.fields(v)} for v in fields.values()))
    for n in names:
        if n not in _ROBOT | _FLUID | field_names:
            raise ValueError(f"cannot sweep {n!r}: not a field of Robot, Fluid or the fields")



# Diagnostics of `Result` a sweep can store: name -> (unit, description).
DIAGNOSTICS = {
    "mean_speed": ("m/s", "mean swimming speed along the heading"),
    "wave_amplitude": ("m", "lab-observed tail wave amplitude at the tip (first harmonic)"),
    "wavelength": ("m", "lab-observed tail wavelength"),
    "head_wobble": ("rad", "largest angle between the head axis and the heading"),
    "lateral_drift": ("m/s", "horizontal velocity across the heading"),
    "sinking_velocity": ("m/s", "downward velocity"),
    "max_field_angle": ("rad", "largest angle between the head axis and the field (its lag)"),
    # With error control (SimConfig.accuracy), stored for every point:
    "speed_error": ("m/s", "bound on mean_speed's estimated discretisation error"),
    "n_nodes": ("-", "tail nodes the point was computed at"),
    "steps_per_cycle": ("-", "time steps per period the point was computed at"),
}
CONTROL = ("speed_error", "n_nodes", "steps_per_cycle")  # filled by the error control
UNITS = {
    "viscosity": "Pa s", "density": "kg/m^3", "gravity": "m/s^2", "frequency": "Hz",
    "strength": "T", "sweep": "rad", "cone_angle": "rad", "heading": "rad",
    "tail_length": "m", "tail_radius": "m", "youngs_modulus": "Pa", "poisson_ratio": "-",
    "head_length": "m", "head_width": "m", "magnetic_moment": "A m^2",
    "head_density": "kg/m^3", "tail_density": "kg/m^3",
}


def fingerprint(robot, fluid, fields, config, grid, diagnostics):
    """A hash of everything that defines the sweep: a saved file resumes only if it matches."""
    leaves = jax.tree_util.tree_leaves((robot, fluid, list(fields.values())))
    h = hashlib.sha256()
    for leaf in leaves:
        h.update(np.asarray(leaf, dtype=float).tobytes())
    h.update(repr((sorted(fields), [type(f).__name__ for f in fields.values()], config,
                   {k: np.asarray(v).tolist() for k, v in grid.items()},
                   tuple(diagnostics))).encode())
    return h.hexdigest()


def describe(module):
    return {f.name: np.asarray(getattr(module, f.name)).tolist()
            for f in dataclasses.fields(module) if isinstance(getattr(module, f.name), jax.Array)}



def resume(arrays, path, key, shape):
    """Fill `arrays` from the points a saved file of the same sweep (fingerprint) has done."""
    import xarray as xr

    if not os.path.exists(path):
        return
    with xr.open_dataset(path, engine="scipy") as old:
        if old.attrs.get("fingerprint") != key:
            return
        got = old["done"].values.reshape(shape).astype(bool) & ~arrays["done"]
        for name, arr in arrays.items():
            if name not in old:
                continue
            arr[got] = old[name].values.reshape(arr.shape)[got].astype(arr.dtype)



def gather(values, n_tr, status, fail_t, done):
    """Every process's points, on every process. Floats travel as their bytes (uint32 pairs),
    so the merge is exact whatever the JAX precision setting."""
    from jax.experimental import multihost_utils

    floats = {d: np.ascontiguousarray(v[..., None]).view(np.uint32)  # (..., 2)
              for d, v in {**values, "failure_time": fail_t}.items()}
    got = multihost_utils.process_allgather({
        "floats": floats, "n_transient": n_tr.astype(np.int32), "status": status.astype(np.int32),
        "done": done.astype(np.int32)})
    got = jax.tree_util.tree_map(np.asarray, got)
    owner = np.argmax(got["done"], axis=0)  # the process that computed each point
    pick = lambda a: np.take_along_axis(a, owner[None], axis=0)[0]  # noqa: E731
    merged = {d: np.ascontiguousarray(np.take_along_axis(v, owner[None, ..., None], axis=0)[0])
              .view(np.float64)[..., 0] for d, v in got["floats"].items()}
    fail_t = merged.pop("failure_time")
    return (merged, pick(got["n_transient"]).astype(np.int64),
            pick(got["status"]).astype(np.int8), fail_t, pick(got["done"]).astype(bool))



def dataset(values, n_tr, status, fail_t, done, axes, mode_names, has_mode, robot, fluid,
             fields, config, key, diagnostics, orbit_state=None):
    import xarray as xr

    dims = ["mode"] + list(axes)
    coords = {"mode": mode_names, **axes}
    sl = (slice(None),) if has_mode else (0,)
    if not has_mode:
        dims, coords = dims[1:], {k: v for k, v in coords.items() if k != "mode"}
    data = {}
    for d, v in values.items():
        unit, desc = DIAGNOSTICS[d]
        data[d] = (dims, v[sl], {"units": unit, "long_name": desc})
    data["n_transient"] = (dims, n_tr[sl], {"units": "cycles",
                                            "long_name": "transient periods before averaging"})
    data["status"] = (dims, status[sl], {
        "long_name": "simulation status (robosperm_jax.Status)",
        "flag_values": np.arange(len(Status), dtype=np.int8),
        "flag_meanings": " ".join(st.name for st in Status)})
    data["failure_time"] = (dims, fail_t[sl], {
        "units": "s", "long_name": "first instant a status check failed (NaN when ok)"})
    data["done"] = (dims, done[sl].astype(np.int8), {"long_name": "point computed (1) or not"})
    if orbit_state is not None:
        data["orbit_state"] = (dims + ["state"], orbit_state[sl], {
            "long_name": "integrator state at the start of the averaged cycles (scaled)"})
    ds = xr.Dataset(data, coords=coords)
    for n in axes:
        ds[n].attrs["units"] = UNITS.get(n, "SI")
    ds.attrs.update({
        "title": "robosperm_jax sweep",
        "fingerprint": key,
        "robot": json.dumps(describe(robot)),
        "fluid": json.dumps(describe(fluid)),
        "fields": json.dumps({k: {"type": type(f).__name__, **describe(f)}
                              for k, f in fields.items()}),
        "config": json.dumps(dataclasses.asdict(config)),
        "diagnostics": json.dumps(list(diagnostics)),
        "jax_devices": jax.device_count(),
    })
    return ds


def sperm_numbers(ds, robot, fluid, fields, axes, mode_names, has_mode):
    """Standard Sp at every point (planar waves: E I; helical: G J, SPEC 1.9)."""
    import xarray as xr

    shape = (len(mode_names),) + tuple(len(a) for a in axes.values())
    sp = np.empty(shape)
    for p in itertools.product(*[range(s) for s in shape]):
        field = fields[mode_names[p[0]]]
        vals = {n: axes[n][p[i + 1]] for i, n in enumerate(axes)}
        r, f, fl = build(robot, fluid, field, vals)
        mode = "helical" if isinstance(fl, HelicalField) else "planar"
        sp[p] = float(sperm_number(r, f, fl.frequency, mode=mode))
    dims = (["mode"] if has_mode else []) + list(axes)
    return xr.DataArray(sp if has_mode else sp[0], dims=dims,
                        attrs={"units": "-", "long_name": "sperm number L (C_n omega / K)^(1/4)"})


def write(ds, path):
    """netCDF through a temporary file and a rename: a killed sweep leaves the last good file."""
    atomic_write(path, lambda tmp: ds.to_netcdf(tmp, engine="scipy"))

