"""Input checks shared by the parameter Modules.

Checks run only on concrete values: inside `jit`, `vmap` or `grad` the leaves are tracers and
the caller has already passed the concrete check once (or chose to trace through it).
"""

import jax
import numpy as np


def _concrete(value):
    if isinstance(value, jax.core.Tracer):
        return None
    return np.asarray(value)


def check_range(owner, name, value, unit, lo=None, hi=None, lo_open=True, hi_open=False):
    """Raise `ValueError` naming the field, its unit and the valid range if `value` is outside.

    `lo`/`hi` of None mean unbounded; `*_open` say whether the bound itself is excluded.
    """
    v = _concrete(value)
    if v is None:
        return
    bad = ~np.isfinite(v)
    if lo is not None:
        bad |= (v <= lo) if lo_open else (v < lo)
    if hi is not None:
        bad |= (v >= hi) if hi_open else (v > hi)
    if np.any(bad):
        left = "(" if lo_open else "["
        right = ")" if hi_open else "]"
        lo_s = "-inf" if lo is None else f"{lo:g}"
        hi_s = "inf" if hi is None else f"{hi:g}"
        if lo is None:
            left = "("
        if hi is None:
            right = ")"
        raise ValueError(
            f"{owner}.{name} = {np.array2string(v, precision=6)} {unit} is invalid: "
            f"valid range is {left}{lo_s}, {hi_s}{right} {unit}"
        )


def check_int(owner, name, value, lo, hi=None):
    if not isinstance(value, (int, np.integer)) or isinstance(value, bool):
        raise ValueError(f"{owner}.{name} must be an integer, got {value!r}")
    if value < lo or (hi is not None and value > hi):
        hi_s = "inf" if hi is None else str(hi)
        raise ValueError(f"{owner}.{name} = {value} is invalid: valid range is [{lo}, {hi_s}]")
