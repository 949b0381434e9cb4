"""Batched parameter sweeps returning an `xarray.Dataset`.

`sweep` evaluates the mean speed and chosen diagnostics over the Cartesian product of any
parameters (Robot fields, Fluid fields, field fields, and a `mode` axis over named fields),
with `jax.vmap` in chunks, grouped by the transient each point needs (so that no point of a
chunk waits for a longer one; the engine's warm-up length is a traced loop count, so one
compiled program serves every group, a `Transient` run's is a scan length), and sharded
over all JAX devices when there are several. With `path`, the Dataset is written to netCDF
(atomically) after every chunk, and a sweep started again with the same arguments resumes
from the points already saved.
"""

import dataclasses
import hashlib
import itertools
import json
import os
from collections.abc import Callable, Mapping, Sequence

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np

from . import _accuracy
from ._batch import chunks
from ._diagnostics import sperm_number
from ._fields import AbstractField, HelicalField
from ._integrate import initial_state
from ._io import atomic_write
from ._params import Fluid, Robot, SimConfig
from ._relaxation import transient_for
from ._simulate import _check_concrete, _run, _settle, transient_arguments
from ._status import Status

CONTROL_BLOCKS = 4  # chunks of ok points per batched error control (`sweep`)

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
_ROBOT = {f.name for f in dataclasses.fields(Robot)}
_FLUID = {f.name for f in dataclasses.fields(Fluid)}


def _set(module, name, value):
    return eqx.tree_at(lambda m: getattr(m, name), module, jnp.asarray(value))


def _build(robot, fluid, field, point):
    """robot, fluid, field with the swept parameters of `point` set. A parameter a field does
    not have (the sweep angle of a helical field) is skipped: it is not that mode's."""
    for name, value in point.items():
        if name in _ROBOT:
            robot = _set(robot, name, value)
        elif name in _FLUID:
            fluid = _set(fluid, name, value)
        elif name in {f.name for f in dataclasses.fields(field)}:
            field = _set(field, name, value)
    return robot, fluid, field


def _check_names(names, fields):
    field_names = set().union(*({f.name for f in dataclasses.fields(v)} for v in fields.values()))
    for n in names:
        if n not in _ROBOT | _FLUID | field_names:
            raise ValueError(f"cannot sweep {n!r}: not a field of Robot, Fluid or the fields")


def _fingerprint(robot, fluid, fields, config, grid, diagnostics):
    """A hash of everything that defines the sweep: a saved file resumes only if it matches."""
    leaves = jax.tree_util.tree_leaves((robot, fluid, list(fields.values())))
    h = hashlib.sha256()
    for leaf in leaves:
        h.update(np.asarray(leaf, dtype=float).tobytes())
    h.update(repr((sorted(fields), [type(f).__name__ for f in fields.values()], config,
                   {k: np.asarray(v).tolist() for k, v in grid.items()},
                   tuple(diagnostics))).encode())
    return h.hexdigest()


def _describe(module):
    return {f.name: np.asarray(getattr(module, f.name)).tolist()
            for f in dataclasses.fields(module) if isinstance(getattr(module, f.name), jax.Array)}


def sweep(
    robot: Robot,
    fluid: Fluid,
    fields: AbstractField | Mapping[str, AbstractField],
    config: SimConfig | None = None,
    *,
    grid: Mapping[str, Sequence[float]],
    diagnostics: Sequence[str] = ("mean_speed",),
    chunk: int = 64,
    path: str | os.PathLike | None = None,
    callback: Callable[[int, int], None] | None = None,
    mask_failures: bool = True,
):
    """Evaluate `diagnostics` over the Cartesian product of `grid`; returns an xarray.Dataset.

    **Arguments:**
    - `robot`, `fluid`: the values of everything not swept.
    - `fields`: one field, or {mode name: field} (e.g. {"planar": PlanarField(),
      "helical": HelicalField()}) for a `mode` dimension.
    - `config`: resolution; `n_transient=None` chooses each point's transient from the
      physics (`transient_cycles`, rounded up to a bucket); the value used is stored. With an
      accuracy target (`SimConfig.accuracy`, default "auto") every ok point is error-
      controlled as in `simulate`, after all runs, batched by resolution: `speed_error`
      (m/s), `n_nodes` and `steps_per_cycle` are stored per point (and `mean_speed` always).
    - `grid`: {parameter name: 1-D values, SI units}: any field of Robot, Fluid or the fields.
      A parameter only some fields have (sweep, cone_angle) leaves the others unchanged.
    - `diagnostics`: names of `DIAGNOSTICS`; `"sperm_number"` adds the standard Sp.
    - `chunk`: simulations per vmapped batch (rounded up to a multiple of the device count).
    - `path`: netCDF file written after every chunk; an existing one made by the same sweep
      is resumed (its finished points are not recomputed).
    - `callback(done, total)` after every chunk (progress bars); with error control a
      point counts twice in `total`, for its run and for its control (which follows all runs).
    - `mask_failures`: diagnostics are NaN where the run's `Status` is not usable (default;
      `Status.usable`: ok, or asynchronous, settled by a long transient); with
      False, outside-model values are kept (diverged ones are NaN regardless). The `status`
      variable says which is which either way.

    **Returns:** an `xarray.Dataset` with dimensions (mode,) + grid names, one variable per
    diagnostic with its unit, `status` (a `Status` code per point, CF flag attributes),
    `failure_time`, `n_transient`, and the configuration in its attributes.
    """

    config = SimConfig() if config is None else config
    if isinstance(fields, AbstractField):
        fields, has_mode = {type(fields).__name__: fields}, False
    else:
        fields, has_mode = dict(fields), True
    names = list(grid)
    _check_names(names, fields)
    want = [d for d in diagnostics if d != "sperm_number"]
    for d in want:
        if d not in DIAGNOSTICS:
            raise ValueError(f"unknown diagnostic {d!r}; choose from {tuple(DIAGNOSTICS)} "
                             "or 'sperm_number'")
    controlled = all(config.error_controlled(f) for f in fields.values())
    if controlled:  # the error control needs the speed and stores its estimate
        want = list(dict.fromkeys(["mean_speed", *want, *CONTROL]))
    else:
        want = [d for d in want if d not in CONTROL]
    computed = [d for d in want if d not in CONTROL]
    axes = {n: np.asarray(grid[n], dtype=float).reshape(-1) for n in names}
    shape = (len(fields),) + tuple(len(a) for a in axes.values())
    total = int(np.prod(shape))
    key_hash = _fingerprint(robot, fluid, fields, config, axes,
                            (tuple(diagnostics), mask_failures))
    values = {d: np.full(shape, np.nan) for d in want}
    n_tr = np.zeros(shape, dtype=np.int64)
    status = np.zeros(shape, dtype=np.int8)
    fail_t = np.full(shape, np.nan)
    done = np.zeros(shape, dtype=bool)
    # Several processes (`jax.distributed`): chunks are dealt round-robin, each process
    # saves its own part file and the results are gathered to all at the end.
    nproc, pid = jax.process_count(), jax.process_index()
    own = None if path is None else (os.fspath(path) if nproc == 1
                                     else f"{os.fspath(path)}.part{pid}")
    orbit_state = np.full(shape + (_state_codec(robot, fluid, next(iter(fields.values())),
                                                config).size,), np.nan)
    arrays = {**{d: values[d] for d in want}, "n_transient": n_tr, "status": status,
              "failure_time": fail_t, "done": done, "orbit_state": orbit_state}
    for saved_path in {p for p in (path, own) if p is not None}:
        _resume(arrays, saved_path, key_hash, shape)
    values = {d: arrays[d] for d in want}
    n_tr, status, fail_t, done, orbit_state = (arrays[k] for k in (
        "n_transient", "status", "failure_time", "done", "orbit_state"))
    points = list(itertools.product(*[range(s) for s in shape]))
    ndev = jax.local_device_count()
    chunk = -(-chunk // ndev) * ndev
    mode_names = list(fields)

    def point_values(p):
        return {n: axes[n][p[i + 1]] for i, n in enumerate(names)}

    # Every point's values checked here (a ValueError naming the field), so that the batched
    # programs carry no runtime check, whose host callback would keep them out of JAX's
    # persistent compilation cache. Transient per point (concrete values), then groups of one
    # (mode, transient), cut into chunks from the whole grid: a resumed sweep evaluates
    # exactly the batches an uninterrupted one would, so its numbers are the same bit for bit.
    keys = []
    for p in points:
        r, f, fl = _build(robot, fluid, fields[mode_names[p[0]]], point_values(p))
        _check_concrete(r, f, fl)
        keys.append((p[0], int(transient_for(r, f, fl, config)), False))
    full = any(d != "mean_speed" for d in computed)
    mine = np.zeros(shape, dtype=bool)  # the points this process runs (all, in one process)

    def to_control():
        """The points whose run ended ok: the error control's, after every run (it leaves
        `n_nodes` set, whatever it decides; only ok runs are controlled)."""
        return done & ((status == Status.ok) | np.isfinite(values["n_nodes"]))

    def report():
        """`callback(steps done, steps)`: a point's run is one step, its control another."""
        if callback is None:
            return
        finished = int(done.sum())
        if controlled:
            finished += int((done & ~to_control()).sum() + np.isfinite(values["n_nodes"]).sum())
        callback(finished, total * (2 if controlled else 1))

    report()
    by_device = lambda k: min(chunk, -(-k // ndev) * ndev)  # noqa: E731
    ravel = _state_codec(robot, fluid, fields[mode_names[0]], config)

    def save():
        if own is not None:
            _write(_dataset(values, n_tr, status, fail_t, done, axes, mode_names, has_mode,
                            robot, fluid, fields, config, key_hash, diagnostics, orbit_state),
                   own)

    def run_chunk(key, part, padded):
        """Evaluate the points `part` (padded to `padded`) of one (mode, transient,
        continued) key; a continued point starts from its predecessor's orbit."""
        m, n, continued = key
        batch = _shard({k: np.array([point_values(p)[k] for p in padded]) for k in names}, ndev)
        starts = jnp.asarray(np.stack([orbit_state[_before(p, cont)] if continued
                                       else orbit_state[p] for p in padded]))
        field = fields[mode_names[m]]
        out = _chunk_program(robot, fluid, field, config, batch, starts,
                             *transient_arguments(field, config, n), continued, full,
                             tuple(computed), mask_failures)
        out = {d: np.asarray(v)[:len(part)] for d, v in out.items()}
        for i, p in enumerate(part):
            for d in computed:
                values[d][p] = out[d][i]
            status[p], fail_t[p] = out["status"][i], out["failure_time"][i]
            orbit_state[p] = out["orbit_state"][i]
            n_tr[p] = n
            done[p] = True
            if status[p] == Status.not_converged:  # a long transient may settle it
                settle(p, m, n)

    def settle(p, m, n):
        """The asynchronous fallback (`Status.asynchronous`) of an unconverged point."""
        r, f, fl = _build(robot, fluid, fields[mode_names[m]], point_values(p))
        warmup = max(n, int(transient_for(r, f, fl, config)))  # a continued point had none
        res = _settle(r, f, fl, config, warmup, status[p])
        if res is None:
            return
        code = Status(int(res.status))
        bad = not code.usable if mask_failures else code is Status.diverged
        for d in computed:
            values[d][p] = np.nan if bad else float(getattr(res, d))
        status[p], fail_t[p] = int(code), float(res.failure_time)

    def batched(cfg, m, full_run, vals, starts):
        """Vmapped runs at `cfg` of the points `vals` from `starts` (a batched State), `chunk`
        at a time, the last batch padded to a power of two of at least `chunk` / 8: few
        programs, since on a CPU each batch size's compile costs more than running a batch
        of `chunk` / 8 at the resolutions the control visits (`benchmarks/bench_orbit.py`'s
        grid, compile column); NumPy outputs."""
        def size(k):
            return min(chunk, max(ndev, chunk // 8, 1 << (k - 1).bit_length()))

        outs = []
        for _, part, padded in chunks([m] * len(vals), chunk, size):
            batch = _shard({n: np.array([vals[i][n] for i in padded]) for n in names}, ndev)
            take, k = jnp.asarray(padded), len(part)
            out = _refined_program(robot, fluid, fields[mode_names[m]], cfg, batch,
                                   jax.tree_util.tree_map(lambda a, t=take: a[t], starts),
                                   full_run, tuple(computed))
            outs.append(jax.tree_util.tree_map(lambda a, k=k: np.asarray(a)[:k], out))
        return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *outs)

    def control(pts, m):
        """Error control of a block of ok points of mode `m` (`_accuracy.control_batch`)."""
        def run_batch(cfg, group, starts, full_run):
            return batched(cfg, m, full_run and full, [point_values(p) for p in group], starts)

        def scale(p, u):
            r, _, fl = _build(robot, fluid, fields[mode_names[m]], point_values(p))
            return _accuracy.speed_scale(r, fl, u)

        decided = _accuracy.control_batch(
            pts, config, {p: float(values["mean_speed"][p]) for p in pts},
            {p: ravel.unravel(jnp.asarray(orbit_state[p])) for p in pts}, run_batch, scale)
        for p, rec in decided.items():
            values["speed_error"][p] = rec.bound
            values["n_nodes"][p], values["steps_per_cycle"][p] = (
                rec.level.n_nodes, rec.level.steps_per_cycle)
            if rec.out is not None:  # a refined run: its numbers replace the first run's
                fail_t[p] = rec.out["failure_time"]
                for d in computed:
                    values[d][p] = rec.out[d]
            status[p] = int(rec.status)
            bad = rec.status is not Status.ok if mask_failures else (
                rec.status is Status.diverged)
            if bad:
                for d in computed:
                    values[d][p] = np.nan

    # Continuation (the periodic-orbit engine, one process): along the longest grid axis the
    # first point of each line starts from rest, every later one from its predecessor's orbit,
    # wave by wave; a predecessor that did not end ok is no start: that point starts from rest.
    cont = _continuation_axis(axes, config, fields, nproc)
    waves = ([list(range(len(points)))] if cont is None else
             [[i for i, p in enumerate(points) if p[cont + 1] == j]
              for j in range(len(axes[names[cont]]))])
    index = 0
    for wave in waves:
        wave_keys = []
        for i in wave:
            p = points[i]
            ok_before = (cont is not None and p[cont + 1] > 0
                         and status[_before(p, cont)] == Status.ok)
            wave_keys.append((p[0], 0, True) if ok_before else keys[i])
        for key, part, padded in chunks(wave_keys, chunk, by_device):
            part, padded = [points[wave[i]] for i in part], [points[wave[i]] for i in padded]
            index += 1
            if (index - 1) % nproc != pid:
                continue
            for p in part:
                mine[p] = True
            if all(done[p] for p in part):
                continue
            run_chunk(key, part, padded)
            save()
            report()
    # The error control after all runs, not chunk by chunk: each mode's ok points in blocks
    # of `CONTROL_BLOCKS` chunks, so that every resolution the control visits is compiled
    # once, for full batches, rather than for each chunk's few points (a wave of a continued
    # sweep holds one point per line). The blocks are cut from the points whose run ended
    # ok, which a resumed sweep finds again; a block is saved once controlled whole.
    if controlled:
        wanted, block = mine & to_control(), CONTROL_BLOCKS * chunk  # the control keeps it
        for m in range(len(fields)):
            pts = [p for p in points if p[0] == m and wanted[p]]
            for s in range(0, len(pts), block):
                part = pts[s:s + block]
                if all(np.isfinite(values["n_nodes"][p]) for p in part):
                    continue
                control(part, m)
                save()
                report()
    if nproc > 1:
        values, n_tr, status, fail_t, done = _gather(values, n_tr, status, fail_t, done)
    ds = _dataset(values, n_tr, status, fail_t, done, axes, mode_names, has_mode, robot, fluid,
                  fields, config, key_hash, diagnostics, orbit_state)
    if "sperm_number" in diagnostics:
        ds["sperm_number"] = _sperm_numbers(ds, robot, fluid, fields, axes, mode_names, has_mode)
    if path is not None and pid == 0:
        _write(ds, path)
    ds = ds.drop_vars("orbit_state")  # kept in the file, for resuming continuation
    if path is not None and nproc > 1:
        from jax.experimental import multihost_utils

        multihost_utils.sync_global_devices("robosperm_jax sweep written")
        os.unlink(own)  # the merged file holds it now
    return ds


# The vmapped point programs, at module level so that a sweep called again with the same
# static arguments (the resolution, a `Transient` run's transient, the modules' Python
# numbers) reuses the compiled program instead of tracing a fresh closure: `eqx.filter_jit`
# keys its cache on everything that is not an array.
@eqx.filter_jit
def _chunk_program(robot, fluid, field, config, batch, starts, n, warmup, continued, full,
                   computed, mask_failures):
    """A chunk's points `batch` ({name: (B,)}) at an `n`-period transient or a `warmup`-period
    warm-up (`transient_arguments`), each from its predecessor's orbit (`starts`, raveled)
    where `continued`."""
    n = n if warmup is None else warmup
    ravel = _state_codec(robot, fluid, field, config)

    def one(vals, start):
        r, f, fl = _build(robot, fluid, field, vals)
        out = _run(r, f, fl, config, n, full=full,
                   start=ravel.unravel(start) if continued else None, checked=True)
        vals = {d: getattr(out, d) for d in computed} if full else {"mean_speed": out.speed}
        bad = out.status != Status.ok if mask_failures else out.status == Status.diverged
        vals = {d: jnp.where(bad, jnp.nan, v) for d, v in vals.items()}
        return {**vals, "status": out.status, "failure_time": out.failure_time,
                "orbit_state": ravel.ravel(out.orbit_state)}

    return jax.vmap(one)(batch, starts)


@eqx.filter_jit
def _refined_program(robot, fluid, field, config, batch, starts, full, computed):
    """The error control's runs of the points `batch` at `config` from the orbits `starts`
    (a batched State)."""

    def one(v, start):
        r, f, fl = _build(robot, fluid, field, v)
        out = _run(r, f, fl, config, 0, full=full, start=start, checked=True)
        res = {d: getattr(out, d) for d in computed} if full else {}
        res["mean_speed"] = out.mean_speed if full else out.speed
        return {**res, "status": out.status, "failure_time": out.failure_time,
                "orbit_state": out.orbit_state}

    return jax.vmap(one)(batch, starts)


class _StateCodec:
    """A run's integrator `State` to a flat vector and back (continuation between points)."""

    def __init__(self, template):
        flat, self.unravel = jax.flatten_util.ravel_pytree(template)
        self.size = flat.shape[0]

    @staticmethod
    def ravel(state):
        return jax.flatten_util.ravel_pytree(state)[0]


def _state_codec(robot, fluid, field, config):
    dtype = jnp.result_type(float)
    return _StateCodec(initial_state(field, config.n_nodes - 1, dtype))


def _continuation_axis(axes, config, fields, nproc):
    """The grid axis continued along (the longest, the last of equals), or None: a transient
    run, a field that does not repeat, several processes, or no axis longer than 1."""
    if nproc > 1 or not all(config.steady_for(f).continuable for f in fields.values()):
        return None
    lengths = [len(a) for a in axes.values()]
    if not lengths or max(lengths) < 2:
        return None
    return len(lengths) - 1 - lengths[::-1].index(max(lengths))


def _before(p, axis):
    """The grid point preceding `p` along `axis` (index 0 is the mode)."""
    return p[:axis + 1] + (p[axis + 1] - 1,) + p[axis + 2:]


def _resume(arrays, path, key, shape):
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


def _gather(values, n_tr, status, fail_t, done):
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


def _shard(batch, ndev):
    """Place the batch on all devices along its leading axis (one device: unchanged)."""
    if ndev == 1:
        return {k: jnp.asarray(v) for k, v in batch.items()}
    mesh = jax.sharding.Mesh(np.array(jax.local_devices()), ("batch",))
    spec = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
    return {k: jax.device_put(jnp.asarray(v), spec) for k, v in batch.items()}


def _dataset(values, n_tr, status, fail_t, done, axes, mode_names, has_mode, robot, fluid,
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
        "robot": json.dumps(_describe(robot)),
        "fluid": json.dumps(_describe(fluid)),
        "fields": json.dumps({k: {"type": type(f).__name__, **_describe(f)}
                              for k, f in fields.items()}),
        "config": json.dumps(dataclasses.asdict(config)),
        "diagnostics": json.dumps(list(diagnostics)),
        "jax_devices": jax.device_count(),
    })
    return ds


def _sperm_numbers(ds, robot, fluid, fields, axes, mode_names, has_mode):
    """Standard Sp at every point (planar waves: E I; helical: G J, SPEC 1.9)."""
    import xarray as xr

    shape = (len(mode_names),) + tuple(len(a) for a in axes.values())
    sp = np.empty(shape)
    for p in itertools.product(*[range(s) for s in shape]):
        field = fields[mode_names[p[0]]]
        vals = {n: axes[n][p[i + 1]] for i, n in enumerate(axes)}
        r, f, fl = _build(robot, fluid, field, vals)
        mode = "helical" if isinstance(fl, HelicalField) else "planar"
        sp[p] = float(sperm_number(r, f, fl.frequency, mode=mode))
    dims = (["mode"] if has_mode else []) + list(axes)
    return xr.DataArray(sp if has_mode else sp[0], dims=dims,
                        attrs={"units": "-", "long_name": "sperm number L (C_n omega / K)^(1/4)"})


def _write(ds, path):
    """netCDF through a temporary file and a rename: a killed sweep leaves the last good file."""
    atomic_write(path, lambda tmp: ds.to_netcdf(tmp, engine="scipy"))
