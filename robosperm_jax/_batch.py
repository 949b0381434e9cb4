"""Batching shared by sweeps and design grids: points grouped by the transient they need (a
`Transient` run's scan length; for the engine a warm-up loop count, which one compiled
program serves, grouped so that no point of a batch waits for a longer warm-up), cut into
chunks padded to a few batch shapes."""

import bisect

from ._driver import uses_orbit
from ._simulate import orbit_warmup, transient_cycles

TRANSIENT_BUCKETS = (4, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 320, 400)


def bucket_transient(n):
    """The smallest bucket >= n (n beyond the last bucket is returned as it is). The first
    bucket, 4 cycles, is a floor: two cycles (the least `transient_cycles` returns) leave
    ~0.4 % of the start-up in a short robot's speed."""
    i = bisect.bisect_left(TRANSIENT_BUCKETS, n)
    return TRANSIENT_BUCKETS[i] if i < len(TRANSIENT_BUCKETS) else int(n)


def transient_for(robot, fluid, field, config):
    """`config.n_transient`, or the physics' transient (concrete values) rounded to a bucket."""
    if config.n_transient is not None:
        return config.n_transient
    if uses_orbit(field, config):
        return orbit_warmup(robot, fluid, field, config.steady_state)
    return bucket_transient(transient_cycles(robot, fluid, field))


def chunks(keys, chunk, padded_size):
    """Yield (key, part, padded) for the indices of `keys` grouped by key (in order of first
    appearance), `chunk` at a time; `padded` repeats the last index up to
    `padded_size(len(part))`, so that few batch shapes are compiled."""
    groups = {}
    for i, k in enumerate(keys):
        groups.setdefault(k, []).append(i)
    for key, members in groups.items():
        for s in range(0, len(members), chunk):
            part = members[s:s + chunk]
            yield key, part, part + [part[-1]] * (padded_size(len(part)) - len(part))
