"""Design optimisation: maximise the mean speed over robot and field parameters (issue 3).

A design is a dict {name: value} of scalar fields of `Robot` or of the field (SI units), e.g.
{"tail_length": 300e-6, "youngs_modulus": 0.58e9, "frequency": 1.0}. Each free parameter
lives in a box [lo, hi] and is optimised through the smooth reparameterisation
    x = exp(log lo + (log hi - log lo) sigmoid(u)),  u unconstrained,
so every step of the optimiser is inside the box and the step sizes are relative.

The transient before averaging is a static scan length. With `SimConfig(n_transient=None)` it
is chosen at every iterate from `transient_cycles` (concrete values), rounded up to one of a
few `TRANSIENT_BUCKETS`, and shortened during a run only when a four times shorter one will
do, so the gradient recompiles rarely and the objective does not flicker between two.
"""

import dataclasses
from collections.abc import Callable, Sequence

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
import optax

from ._batch import bucket_transient, chunks, transient_for
from ._params import Robot, SimConfig
from ._simulate import _run, transient_cycles

# The physical box (SI units).
DESIGN_BOUNDS = {
    "tail_length": (50e-6, 1000e-6),  # m
    "youngs_modulus": (1e6, 1e10),  # Pa
    "frequency": (0.1, 50.0),  # Hz
}
OBJECTIVES = ("speed", "body_lengths_per_cycle", "speed_per_strength")
_ROBOT_FIELDS = {f.name for f in dataclasses.fields(Robot)}


def _owner(name, field):
    """'robot' or 'field': where the design parameter `name` lives."""
    if name in _ROBOT_FIELDS:
        return "robot"
    if name in {f.name for f in dataclasses.fields(field)}:
        return "field"
    raise ValueError(f"design parameter {name!r} is neither a Robot field nor a field of "
                     f"{type(field).__name__}")


def apply_design(robot, field, values):
    """`robot` and `field` with the named scalar fields replaced by `values` (SI units)."""
    for name, value in values.items():
        get = lambda m, n=name: getattr(m, n)  # noqa: E731
        if _owner(name, field) == "robot":
            robot = eqx.tree_at(get, robot, jnp.asarray(value))
        else:
            field = eqx.tree_at(get, field, jnp.asarray(value))
    return robot, field


def objective_value(robot, fluid, field, config, n_transient, objective="speed"):
    """The design objective (traceable): 'speed' (m/s), 'body_lengths_per_cycle'
    (U / ((L + head_length) f), -) or 'speed_per_strength' (U / B0, m/s/T)."""
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    u = _run(robot, fluid, field, config, n_transient, full=False)
    if objective == "body_lengths_per_cycle":
        return u / ((robot.tail_length + robot.head_length) * field.frequency)
    if objective == "speed_per_strength":
        return u / field.reference_strength()
    return u


def _check_bounds(free, bounds, start):
    for name in free:
        if name not in bounds:
            raise ValueError(f"no bounds for design parameter {name!r}: pass bounds={{...}}")
        lo, hi = bounds[name]
        if not 0 < lo < hi:
            raise ValueError(f"bounds of {name!r} must satisfy 0 < lo < hi, got {(lo, hi)}")
        if not lo < start[name] < hi:
            raise ValueError(f"start {name}={start[name]:g} is outside its bounds {(lo, hi)}")


def to_unconstrained(values, bounds):
    out = {}
    for name, x in values.items():
        lo, hi = (np.log(b) for b in bounds[name])
        s = (jnp.log(x) - lo) / (hi - lo)
        out[name] = jnp.log(s) - jnp.log1p(-s)  # logit
    return out


def from_unconstrained(u, bounds):
    out = {}
    for name, ui in u.items():
        lo, hi = (np.log(b) for b in bounds[name])
        out[name] = jnp.exp(lo + (hi - lo) * jax.nn.sigmoid(ui))
    return out


@dataclasses.dataclass(frozen=True)
class DesignStep:
    step: int
    values: dict  # design at this iterate, SI units
    objective: float  # objective at this iterate
    grad_norm: float  # |d objective / d u| (relative to the starting objective)
    n_transient: int


@dataclasses.dataclass(frozen=True)
class DesignResult:
    """`values` and `objective` of the best iterate; `history` of every iterate."""

    values: dict
    objective: float
    history: list
    objective_name: str
    bounds: dict


def optimize_design(
    robot,
    fluid,
    field,
    config: SimConfig | None = None,
    *,
    free: Sequence[str] = ("tail_length", "youngs_modulus", "frequency"),
    bounds: dict | None = None,
    objective: str = "speed",
    start: dict | None = None,
    steps: int = 60,
    learning_rate: float = 0.2,
    optimizer: optax.GradientTransformation | None = None,
    callback: Callable[[DesignStep], None] | None = None,
) -> DesignResult:
    """Maximise `objective` over the `free` parameters within `bounds` by gradient ascent.

    **Arguments:**
    - `robot`, `fluid`, `field`, `config`: the fixed part of the problem.
    - `free`: names of the parameters to optimise (Robot or field fields); others stay fixed.
    - `bounds`: {name: (lo, hi)} in SI units (default `DESIGN_BOUNDS`).
    - `objective`: one of `OBJECTIVES`.
    - `start`: {name: value} starting design (default: the values in `robot` / `field`).
    - `steps`, `learning_rate`: adam with a cosine-decayed step size, in the unconstrained
      coordinates (a step of 0.2 there moves a parameter by at most 5 % of its log-range);
      or pass any `optimizer`.
    - `callback(DesignStep)` after every iterate (progress bars, checkpoints).

    **Returns:** a `DesignResult` (the best iterate, and the history).
    """
    config = SimConfig() if config is None else config
    bounds = {**DESIGN_BOUNDS, **(bounds or {})}
    free = tuple(free)
    if objective not in OBJECTIVES:
        raise ValueError(f"objective must be one of {OBJECTIVES}, got {objective!r}")
    owners = {"robot": robot, "field": field}
    current = {n: float(getattr(owners[_owner(n, field)], n)) for n in free}
    start = {**current, **(start or {})}
    _check_bounds(free, bounds, start)
    free_bounds = {n: bounds[n] for n in free}

    def value(u, n_tr):
        r, f = apply_design(robot, field, from_unconstrained(u, free_bounds))
        return objective_value(r, fluid, f, config, n_tr, objective)

    value_and_grad = jax.jit(jax.value_and_grad(value), static_argnums=1)
    u = to_unconstrained({n: jnp.asarray(v) for n, v in start.items()}, free_bounds)
    opt = optimizer or optax.adam(optax.cosine_decay_schedule(learning_rate, steps, alpha=0.05))
    opt_state = opt.init(u)
    history, scale = [], None
    for k in range(steps + 1):
        design = {n: float(v) for n, v in from_unconstrained(u, free_bounds).items()}
        n_tr = config.n_transient
        if n_tr is None:
            r, f = apply_design(robot, field, design)
            n_tr = bucket_transient(transient_cycles(r, fluid, f))
            if history and n_tr < history[-1].n_transient:
                # Shortened only by a factor 4 or more (hysteresis): the objective does not
                # flicker between two transients, yet a path out of a slow region speeds up.
                last = history[-1].n_transient
                n_tr = n_tr if 4 * n_tr <= last else last
        val, grad = value_and_grad(u, n_tr)
        val = float(val)
        scale = scale or max(abs(val), 1e-300)
        grad = jax.tree_util.tree_map(lambda g: -g / scale, grad)  # minimise -objective
        gnorm = float(optax.tree.norm(grad))
        rec = DesignStep(step=k, values=design, objective=val, grad_norm=gnorm, n_transient=n_tr)
        history.append(rec)
        if callback is not None:
            callback(rec)
        if k == steps:
            break
        updates, opt_state = opt.update(grad, opt_state, u)
        u = optax.apply_updates(u, updates)
    best = max(history, key=lambda h: h.objective)
    return DesignResult(values=best.values, objective=best.objective, history=history,
                        objective_name=objective, bounds=free_bounds)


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
):
    """The objective at many designs in vmapped batches: `designs` is {name: 1-D array}, all
    of one length M. Points are grouped by their transient bucket (a static scan length) and
    evaluated `chunk` at a time; `callback(n_done)` after each batch. Returns (values (M,),
    n_transient (M,)) as NumPy arrays."""
    config = SimConfig() if config is None else config
    names = list(designs)
    cols = {n: np.asarray(designs[n], dtype=float) for n in names}
    m = len(next(iter(cols.values())))

    def transient(i):
        r, f = apply_design(robot, field, {n: cols[n][i] for n in names})
        return transient_for(r, fluid, f, config)

    n_tr = np.array([transient(i) for i in range(m)], dtype=int)

    def one(vals, n):
        r, f = apply_design(robot, field, vals)
        return objective_value(r, fluid, f, config, n, objective)

    batched = jax.jit(jax.vmap(one, in_axes=(0, None)), static_argnums=1)
    out = np.full(m, np.nan)
    done = 0
    pow2 = lambda k: min(chunk, 1 << (k - 1).bit_length())  # noqa: E731
    for n, part, padded in chunks(n_tr.tolist(), chunk, pow2):
        vals = {k: jnp.asarray(cols[k][padded]) for k in names}
        out[part] = np.asarray(batched(vals, int(n)))[:len(part)]
        done += len(part)
        if callback is not None:
            callback(done)
    return out, n_tr
