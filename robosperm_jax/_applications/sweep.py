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

import itertools
import os
from collections.abc import Callable, Mapping, Sequence

import equinox as eqx
import jax
import jax.flatten_util
import jax.numpy as jnp
import numpy as np

from .._driver import (
    AbstractBatch,
    control_batch,
    masked,
    resolve_batch,
    run_batch,
    store_control,
    store_run,
)
from .._fields import AbstractField
from .._integrate import initial_state
from .._params import Fluid, Robot, SimConfig
from .._results import integrator_state
from .._simulate import FreeSwimmer, plain_run, transient_arguments
from .._status import FOUND, Status
from .batch import chunks, padded
from .sweep_data import (
    CONTROL,
    DIAGNOSTICS,
    build,
    check_names,
    dataset,
    fingerprint,
    gather,
    resume,
    sperm_numbers,
    write,
)

CONTROL_BLOCKS = 4  # chunks of ok points per batched error control (`sweep`)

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

    task = _Sweep(robot, fluid, fields, SimConfig() if config is None else config, grid,
                  diagnostics, chunk, path, callback, mask_failures)
    task.report()
    task.run_points()
    if task.controlled:
        task.control_points()
    return task.finish()


class _Sweep(AbstractBatch):
    """One sweep: its grid, the arrays its points fill (resumed from `path`), and the steps
    that fill them, through the batched driver (`_driver.run_batch`, `_driver.control_batch`):
    the runs chunk by chunk, each unconverged point settled (`run_points`), the batched error
    control after all runs (`control_points`), the Dataset (`finish`). A point is a grid index
    (mode, i, j, ...)."""

    def __init__(self, robot, fluid, fields, config, grid, diagnostics, chunk, path, callback,
                 mask_failures):
        if isinstance(fields, AbstractField):
            fields, self.has_mode = {type(fields).__name__: fields}, False
        else:
            fields, self.has_mode = dict(fields), True
        self.robot, self.fluid, self.fields, self.config = robot, fluid, fields, config
        self.diagnostics, self.callback, self.mask = diagnostics, callback, mask_failures
        self.names = list(grid)
        check_names(self.names, fields)
        want = [d for d in diagnostics if d != "sperm_number"]
        for d in want:
            if d not in DIAGNOSTICS:
                raise ValueError(f"unknown diagnostic {d!r}; choose from {tuple(DIAGNOSTICS)} "
                                 "or 'sperm_number'")
        self.controlled = all(config.error_controlled(f) for f in fields.values())
        if self.controlled:  # the error control needs the speed and stores its estimate
            want = list(dict.fromkeys(["mean_speed", *want, *CONTROL]))
        else:
            want = [d for d in want if d not in CONTROL]
        self.want = want
        self.stored = [d for d in want if d not in CONTROL]  # what the runs fill
        self.problem = FreeSwimmer(full=False)
        self.computed = tuple(d for d in self.stored if d != "mean_speed")  # `AbstractBatch`
        self.axes = {n: np.asarray(grid[n], dtype=float).reshape(-1) for n in self.names}
        self.shape = (len(fields),) + tuple(len(a) for a in self.axes.values())
        self.mode_names = list(fields)
        self.key = fingerprint(robot, fluid, fields, config, self.axes,
                               (tuple(diagnostics), mask_failures))
        self.ravel = _state_codec(robot, fluid, fields[self.mode_names[0]], config)
        # Several processes (`jax.distributed`): chunks are dealt round-robin, each process
        # saves its own part file and the results are gathered to all at the end.
        self.nproc, self.pid = jax.process_count(), jax.process_index()
        self.path = path
        self.own = None if path is None else (os.fspath(path) if self.nproc == 1
                                              else f"{os.fspath(path)}.part{self.pid}")
        self.ndev = jax.local_device_count()
        self.chunk = -(-chunk // self.ndev) * self.ndev
        self._allocate()
        self.points = list(itertools.product(*[range(s) for s in self.shape]))
        self.mine = np.zeros(self.shape, dtype=bool)  # the points this process runs
        self.keys = self._point_keys()

    def _allocate(self):
        """The arrays the points fill, NaN (not done), then what saved files of the same
        sweep (fingerprint) have done."""
        shape = self.shape
        self.values = {d: np.full(shape, np.nan) for d in self.want}
        self.n_tr = np.zeros(shape, dtype=np.int64)
        self.status = np.zeros(shape, dtype=np.int8)
        self.fail_t = np.full(shape, np.nan)
        self.done = np.zeros(shape, dtype=bool)
        self.orbit_state = np.full(shape + (self.ravel.size,), np.nan)
        arrays = {**self.values, "n_transient": self.n_tr, "status": self.status,
                  "failure_time": self.fail_t, "done": self.done,
                  "orbit_state": self.orbit_state}
        for saved_path in {p for p in (self.path, self.own) if p is not None}:
            resume(arrays, saved_path, self.key, shape)

    def point_values(self, p):
        return {n: self.axes[n][p[i + 1]] for i, n in enumerate(self.names)}

    def point(self, p, m=None):
        """The robot, fluid and field of grid point `p` (of mode `m`, default `p`'s)."""
        field = self.fields[self.mode_names[p[0] if m is None else m]]
        return build(self.robot, self.fluid, field, self.point_values(p))

    def _point_keys(self):
        """Every point's (mode, transient, continued) key, its values checked here (a
        ValueError naming the field), so that the batched programs carry no runtime check,
        whose host callback would keep them out of JAX's persistent compilation cache. The
        transient per point (concrete values), then groups of one (mode, transient), cut into
        chunks from the whole grid: a resumed sweep evaluates exactly the batches an
        uninterrupted one would, so its numbers are the same bit for bit."""
        return [(p[0], n, False)
                for p, n in zip(self.points, resolve_batch(self, self.points), strict=True)]

    def to_control(self):
        """The points whose run ended ok: the error control's, after every run (it leaves
        `n_nodes` set, whatever it decides; only ok runs are controlled)."""
        return self.done & (np.isin(self.status, FOUND) | np.isfinite(self.values["n_nodes"]))

    def report(self):
        """`callback(steps done, steps)`: a point's run is one step, its control another."""
        if self.callback is None:
            return
        finished = int(self.done.sum())
        if self.controlled:
            finished += int((self.done & ~self.to_control()).sum()
                            + np.isfinite(self.values["n_nodes"]).sum())
        self.callback(finished, int(np.prod(self.shape)) * (2 if self.controlled else 1))

    def _dataset(self):
        values = {**self.values, **masked(self.values, self.status, self.stored, self.mask)}
        return dataset(values, self.n_tr, self.status, self.fail_t, self.done, self.axes,
                       self.mode_names, self.has_mode, self.robot, self.fluid, self.fields,
                       self.config, self.key, self.diagnostics, self.orbit_state)

    def save(self):
        if self.own is not None:
            write(self._dataset(), self.own)

    def run_points(self):
        """Every point's run, chunk by chunk. Continuation (the periodic-orbit engine, one
        process): along the longest grid axis the first point of each line starts from rest,
        every later one from its predecessor's orbit, wave by wave; a predecessor that did
        not end ok is no start: that point starts from rest."""
        points, status = self.points, self.status
        cont = _continuation_axis(self.axes, self.config, self.fields, self.nproc)
        waves = ([list(range(len(points)))] if cont is None else
                 [[i for i, p in enumerate(points) if p[cont + 1] == j]
                  for j in range(len(self.axes[self.names[cont]]))])
        index = 0
        for wave in waves:
            wave_keys = []
            for i in wave:
                p = points[i]
                ok_before = (cont is not None and p[cont + 1] > 0
                             and Status(int(status[_before(p, cont)])).found)
                wave_keys.append((p[0], 0, True) if ok_before else self.keys[i])
            for key, part in chunks(wave_keys, self.chunk):
                part = [points[wave[i]] for i in part]
                index += 1
                if (index - 1) % self.nproc != self.pid:
                    continue
                for p in part:
                    self.mine[p] = True
                if all(self.done[p] for p in part):
                    continue
                self.run_chunk(key, part, cont)
                self.save()
                self.report()

    def run_chunk(self, key, part, cont):
        """Run and settle the points `part` of one (mode, transient, continued) key
        (`_driver.run_batch`); a continued point starts from its predecessor's orbit (along
        `cont`)."""
        _, n, continued = key
        starts = None
        if continued:
            starts = jax.vmap(self.ravel.unravel)(jnp.asarray(
                np.stack([self.orbit_state[_before(p, cont)] for p in part])))
        out = run_batch(self, part, n, starts)
        raveled = np.asarray(jax.vmap(_StateCodec.ravel)(out["orbit_state"]))
        for j, p in enumerate(part):
            store_run(self.values, self.status, self.fail_t, p, out, j, self.stored)
            self.orbit_state[p] = raveled[j]
            self.n_tr[p] = n
            self.done[p] = True

    def pad(self, k):
        """A batch of `k` points padded to a power of two of at least `chunk` / 8, a multiple
        of the device count: few programs, since on a CPU each batch size's compile costs more
        than running a batch of `chunk` / 8 at the resolutions the control visits
        (`benchmarks/bench_orbit.py`'s grid, compile column)."""
        size = min(self.chunk, max(self.chunk // 8, 1 << (k - 1).bit_length()))
        return -(-size // self.ndev) * self.ndev

    def runs(self, cfg, idx, starts, n, full):
        """`AbstractBatch.runs` of the grid points `idx` (of one mode), `chunk` at a time."""
        field = self.fields[self.mode_names[idx[0][0]]]
        static, warmup = transient_arguments(field, cfg, n)
        outs = []
        for s in range(0, len(idx), self.chunk):
            part = idx[s:s + self.chunk]
            k = len(part)
            st = None if starts is None else jax.tree_util.tree_map(
                lambda a, s=s, k=k: a[s:s + k], starts)
            full_batch, st = padded(part, st, self.pad(k))
            batch = _shard({name: np.array([self.point_values(p)[name] for p in full_batch])
                            for name in self.names}, self.ndev)
            out = _batched_program(self.robot, self.fluid, field, cfg, batch, st, static,
                                   warmup, full, self.computed)
            outs.append(jax.tree_util.tree_map(lambda a, k=k: np.asarray(a)[:k], out))
        return jax.tree_util.tree_map(lambda *a: np.concatenate(a), *outs)

    def control_points(self):
        """The error control after all runs, not chunk by chunk: each mode's ok points in
        blocks of `CONTROL_BLOCKS` chunks, so that every resolution the control visits is
        compiled once, for full batches, rather than for each chunk's few points (a wave of a
        continued sweep holds one point per line). The blocks are cut from the points whose
        run ended ok, which a resumed sweep finds again; a block is saved once controlled
        whole."""
        wanted, block = self.mine & self.to_control(), CONTROL_BLOCKS * self.chunk
        for m in range(len(self.fields)):
            pts = [p for p in self.points if p[0] == m and wanted[p]]
            for s in range(0, len(pts), block):
                part = pts[s:s + block]
                if all(np.isfinite(self.values["n_nodes"][p]) for p in part):
                    continue
                self.control(part)
                self.save()
                self.report()

    def control(self, pts):
        """Error control of a block of ok points of one mode (`_driver.control_batch`)."""
        decided = control_batch(
            self, pts, {p: float(self.values["mean_speed"][p]) for p in pts},
            {p: self.ravel.unravel(jnp.asarray(self.orbit_state[p])) for p in pts},
            {p: self.status[p] for p in pts})
        for p, rec in decided.items():
            store_control(self.values, self.status, self.fail_t, p, rec, self.stored)

    def finish(self):
        """The Dataset of every process's points (written to `path` by the first process)."""
        if self.nproc > 1:
            self.values, self.n_tr, self.status, self.fail_t, self.done = gather(
                self.values, self.n_tr, self.status, self.fail_t, self.done)
        ds = self._dataset()
        if "sperm_number" in self.diagnostics:
            ds["sperm_number"] = sperm_numbers(ds, self.robot, self.fluid, self.fields,
                                               self.axes, self.mode_names, self.has_mode)
        if self.path is not None and self.pid == 0:
            write(ds, self.path)
        ds = ds.drop_vars("orbit_state")  # kept in the file, for resuming continuation
        if self.path is not None and self.nproc > 1:
            from jax.experimental import multihost_utils

            multihost_utils.sync_global_devices("robosperm_jax sweep written")
            os.unlink(self.own)  # the merged file holds it now
        return ds


# The vmapped point program, at module level so that a sweep called again with the same
# static arguments (the resolution, a `Transient` run's transient, the modules' Python
# numbers) reuses the compiled program instead of tracing a fresh closure: `eqx.filter_jit`
# keys its cache on everything that is not an array.
@eqx.filter_jit
def _batched_program(robot, fluid, field, config, batch, starts, n, warmup, full, computed):
    """The points `batch` ({name: (B,)}) at `config` after an `n`-period transient or a
    `warmup`-period warm-up (`transient_arguments`), from the orbits `starts` (a batched
    `State`; None: from rest)."""
    n = n if warmup is None else warmup

    def one(v, start):
        r, f, fl = build(robot, fluid, field, v)
        out = plain_run(r, f, fl, config, n, full=full, start=start, checked=True)
        res = {d: getattr(out, d) for d in computed} if full else {}
        res["mean_speed"] = out.mean_speed if full else out.speed
        return {**res, "status": out.status, "failure_time": out.failure_time,
                "orbit_state": integrator_state(out.orbit_state)}

    if starts is None:
        return jax.vmap(lambda v: one(v, None))(batch)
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


def _shard(batch, ndev):
    """Place the batch on all devices along its leading axis (one device: unchanged)."""
    if ndev == 1:
        return {k: jnp.asarray(v) for k, v in batch.items()}
    mesh = jax.sharding.Mesh(np.array(jax.local_devices()), ("batch",))
    spec = jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("batch"))
    return {k: jax.device_put(jnp.asarray(v), spec) for k, v in batch.items()}


