"""The objective at many designs in vmapped batches (`evaluate_designs`): independent points,
grouped by their transient, error-controlled by resolution."""


import functools
from collections.abc import Callable

import jax
import jax.numpy as jnp
import numpy as np

from .._driver import (
    AbstractBatch,
    control_batch,
    resolve_batch,
    run_batch,
    store_control,
    store_run,
)
from .._params import SimConfig
from .._simulate import FreeSwimmer, plain_run, transient_arguments
from .._status import Status
from .batch import chunks, padded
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

    The designs go through the batched driver (`_driver.run_batch`): a design the engine
    did not converge on is settled by the asynchronous fallback, as `mean_speed` settles it.
    With an accuracy target (`SimConfig.accuracy`, default "auto") every ok design is
    error-controlled as in `simulate`, batched by resolution (`_driver.control_batch`): a
    design whose error cannot be brought under the target is `Status.inaccurate`.

    **Returns:** (values (M,), n_transient (M,), status (M,)) as NumPy arrays: values in the
    objective's unit (m/s for 'speed', see `DesignStep`), NaN where the `Status` code is not
    ok (0). With `details=True`, a dict with those three ("values", "n_transient", "status")
    and, per design, "speed_error" (the error bound of its mean speed, m/s; NaN without
    control), "n_nodes" and "steps_per_cycle" (the resolution it was evaluated at)."""
    config = SimConfig() if config is None else config
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    cols = {n: np.asarray(v, dtype=float) for n, v in designs.items()}
    m = len(next(iter(cols.values())))
    batch = _Designs(robot, fluid, field, config, cols, chunk)
    n_tr = np.array(resolve_batch(batch, range(m)), dtype=int)
    values = {"mean_speed": np.full(m, np.nan), "speed_error": np.full(m, np.nan),
              "n_nodes": np.full(m, config.n_nodes),
              "steps_per_cycle": np.full(m, config.steps_per_cycle)}
    status = np.zeros(m, dtype=np.int32)
    failure_time = np.full(m, np.nan)
    done = 0
    for n, part in chunks(n_tr.tolist(), chunk):
        out = run_batch(batch, part, int(n))
        for j, i in enumerate(part):
            store_run(values, status, failure_time, i, out, j, ("mean_speed",))
        if config.error_controlled(field):
            row = {i: j for j, i in enumerate(part) if Status(int(out["status"][j])).found}
            decided = control_batch(
                batch, row, {i: float(values["mean_speed"][i]) for i in row},
                {i: jax.tree_util.tree_map(lambda a, j=j: jnp.asarray(a[j]),
                                           out["orbit_state"]) for i, j in row.items()},
                {i: status[i] for i in row})
            for i, rec in decided.items():
                store_control(values, status, failure_time, i, rec, ("mean_speed",))
        done += len(part)
        if callback is not None:
            callback(done)
    factor = np.array([float(objective_factor(*apply_design(robot, field, batch.design(i)),
                                              objective)) for i in range(m)])
    # The objective of a design whose status is not ok (asynchronous included) is NaN: an
    # optimiser's comparison of designs needs a periodic orbit's number.
    objective_values = np.where(status == Status.ok, values["mean_speed"] * factor, np.nan)
    if not details:
        return objective_values, n_tr, status
    return {"values": objective_values, "n_transient": n_tr, "status": status,
            "speed_error": values["speed_error"], "n_nodes": values["n_nodes"],
            "steps_per_cycle": values["steps_per_cycle"]}


class _Designs(AbstractBatch):
    """`evaluate_designs`' points: the designs `cols` ({name: (M,)}) of `robot` and `field`
    in `fluid`, run `chunk` at a time, each batch padded to a power of two (few programs)."""

    def __init__(self, robot, fluid, field, config, cols, chunk):
        self.problem, self.config, self.computed = FreeSwimmer(full=False), config, ()
        self.robot, self.fluid, self.field, self.cols, self.chunk = (
            robot, fluid, field, cols, chunk)

    def design(self, i):
        return {c: v[i] for c, v in self.cols.items()}

    def point(self, i):
        r, f = apply_design(self.robot, self.field, self.design(i))
        return r, self.fluid, f

    def pow2(self, k):
        return min(self.chunk, 1 << (k - 1).bit_length())

    def runs(self, cfg, idx, starts, n, full):
        k = len(idx)
        full_batch, starts = padded(idx, starts, self.pow2(k))
        vals = {c: jnp.asarray(v[full_batch]) for c, v in self.cols.items()}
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
        return {"mean_speed": out.speed, "status": out.status, "failure_time": out.failure_time,
                "orbit_state": out.orbit_state}

    if starts is None:
        return jax.vmap(lambda v: one(v, None))(vals)
    return jax.vmap(one)(vals, starts)
