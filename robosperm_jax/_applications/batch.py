"""Batching shared by sweeps and design grids: points grouped by the transient they need
(`_steady.relaxation.transient_for`: a `Transient` run's scan length; for the engine a warm-up loop
count, which one compiled program serves, grouped so that no point of a batch waits for a
longer warm-up), cut into chunks padded to a few batch shapes."""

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
