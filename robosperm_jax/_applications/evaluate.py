"""The objective at many designs in vmapped batches (`evaluate_designs`): independent points,
grouped by their transient, error-controlled by resolution."""


import dataclasses
import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .. import _accuracy
from .._params import SimConfig
from .._simulate import check_concrete, plain_run, transient_arguments
from .._status import Status
from .._steady.relaxation import transient_for
from .batch import chunks
from .design import OBJECTIVES, apply_design, objective_factor


def evaluate_designs(
    robot,
    fluid,
    field,
    config: SimConfig | None,
    designs: dict,
    *,
    objective: str = "speed",
    chunk: int = 64,
    callback: Callable[[int], None] | None = None,
    details: bool = False,
):
    """The objective at many designs in vmapped batches: `designs` is {name: 1-D array}, all
    of one length M. Points are grouped by their transient bucket (a static scan length) and
    evaluated `chunk` at a time; `callback(n_done)` after each batch. Designs are evaluated
    independently (no continuation between them: they need not be neighbours).

    With an accuracy target (`SimConfig.accuracy`, default "auto") every ok design is
    error-controlled as in `simulate`, batched by resolution (`_accuracy.control_batch`): a
    design whose error cannot be brought under the target is `Status.inaccurate`.

    **Returns:** (values (M,), n_transient (M,), status (M,)) as NumPy arrays: values in the
    objective's unit (m/s for 'speed', see `DesignStep`), NaN where the `Status` code is not
    ok (0). With `details=True`, a dict with those three ("values", "n_transient", "status")
    and, per design, "speed_error" (the error bound of its mean speed, m/s; NaN without
    control), "n_nodes" and "steps_per_cycle" (the resolution it was evaluated at)."""
    config = SimConfig() if config is None else config
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    names = list(designs)
    cols = {n: np.asarray(designs[n], dtype=float) for n in names}
    m = len(next(iter(cols.values())))

    built = [apply_design(robot, field, {n: cols[n][i] for n in names}) for i in range(m)]
    for r, f in built:  # checked here: the batched program carries no runtime check (`plain_run`)
        check_concrete(r, fluid, f)
    n_tr = np.array([transient_for(r, fluid, f, config) for r, f in built], dtype=int)
    controlled = config.error_controlled(field)
    batches = _DesignBatches(robot, fluid, field, cols, chunk)
    speed = np.full(m, np.nan)
    status = np.zeros(m, dtype=np.int32)
    error = np.full(m, np.nan)
    nodes = np.full(m, config.n_nodes)
    steps = np.full(m, config.steps_per_cycle)
    done = 0
    plain = dataclasses.replace(config, accuracy=None)  # the same program as "auto"'s
    for n, part, _ in chunks(n_tr.tolist(), chunk, batches.pow2):
        out = batches.run(plain, part, None, int(n))
        speed[part], status[part] = out["mean_speed"], out["status"]
        if controlled:
            row = {i: j for j, i in enumerate(part) if out["status"][j] == Status.ok}
            decided = _accuracy.control_batch(
                list(row), config, {i: float(speed[i]) for i in row},
                {i: jax.tree_util.tree_map(lambda a, j=j: jnp.asarray(a[j]),
                                           out["orbit_state"]) for i, j in row.items()},
                lambda cfg, idx, starts, full: batches.run(cfg, idx, starts, 0),
                lambda i, u: _accuracy.speed_scale(*built[i], u))
            for i, rec in decided.items():
                error[i], nodes[i], steps[i] = (rec.bound, rec.level.n_nodes,
                                                rec.level.steps_per_cycle)
                if rec.out is not None:
                    speed[i] = rec.out["mean_speed"]
                status[i] = int(rec.status)
        done += len(part)
        if callback is not None:
            callback(done)
    factor = np.array([float(objective_factor(r, f, objective)) for r, f in built])
    values = np.where(status == Status.ok, speed * factor, np.nan)
    if not details:
        return values, n_tr, status
    return {"values": values, "n_transient": n_tr, "status": status, "speed_error": error,
            "n_nodes": nodes, "steps_per_cycle": steps}


class _DesignBatches:
    """`evaluate_designs`' vmapped runs of the designs `cols` ({name: (M,)}), `chunk` at a
    time, padded to a power of two (few programs)."""

    def __init__(self, robot, fluid, field, cols, chunk):
        self.robot, self.fluid, self.field, self.cols, self.chunk = (
            robot, fluid, field, cols, chunk)

    def pow2(self, k):
        return min(self.chunk, 1 << (k - 1).bit_length())

    def run(self, cfg, idx, starts, n):
        """The runs of designs `idx` at `cfg` after `n` periods of transient or warm-up (from
        `starts`, a batched State, where given), NumPy outputs."""
        k = len(idx)
        padded = list(idx) + [idx[-1]] * (self.pow2(k) - k)
        vals = {c: jnp.asarray(v[padded]) for c, v in self.cols.items()}
        if starts is not None:
            starts = jax.tree_util.tree_map(
                lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], len(padded) - k, 0)]), starts)
        static, warmup = transient_arguments(self.field, cfg, n)
        out = _batched_runs(vals, starts, self.robot, self.fluid, self.field,
                            n_transient=static, config=cfg, warmup=warmup)
        return jax.tree_util.tree_map(lambda a: np.asarray(a)[:k], out)


# Compiled once per static configuration (resolution; the transient of a `Transient` run) and
# batch shape, and reused by every `evaluate_designs` call with it; `starts` None: from rest.
# The engine's warm-up length is the traced `warmup` (`transient_arguments`).
@functools.partial(jax.jit, static_argnames=("n_transient", "config"))
def _batched_runs(vals, starts, robot, fluid, field, n_transient, config, warmup=None):
    n_transient = n_transient if warmup is None else warmup

    def one(v, start):
        r, f = apply_design(robot, field, v)
        out = plain_run(r, fluid, f, config, n_transient, full=False, start=start, checked=True)
        return {"mean_speed": out.speed, "status": out.status, "orbit_state": out.orbit_state}

    if starts is None:
        return jax.vmap(lambda v: one(v, None))(vals)
    return jax.vmap(one)(vals, starts)
