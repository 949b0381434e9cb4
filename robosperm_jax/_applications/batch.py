"""Batching shared by sweeps and design grids: points grouped by the transient they need
(`_steady.relaxation.transient_for`: a `Transient` run's scan length; for the engine a warm-up loop
count, which one compiled program serves, grouped so that no point of a batch waits for a
longer warm-up), cut into chunks (each batch pads its own to a few shapes)."""

import jax
import jax.numpy as jnp


def padded(part, starts, size):
    """A batch of the points `part` padded to `size` by repeating its last point, and their
    orbits `starts` (a batched `State`, or None) likewise: few batch shapes, few programs."""
    extra = size - len(part)
    part = list(part) + [part[-1]] * extra
    if starts is not None:
        starts = jax.tree_util.tree_map(
            lambda a: jnp.concatenate([a, jnp.repeat(a[-1:], extra, 0)]), starts)
    return part, starts


def chunks(keys, chunk):
    """Yield (key, part) for the indices of `keys` grouped by key (in order of first
    appearance), `chunk` at a time."""
    groups = {}
    for i, k in enumerate(keys):
        groups.setdefault(k, []).append(i)
    for key, members in groups.items():
        for s in range(0, len(members), chunk):
            yield key, members[s:s + chunk]
