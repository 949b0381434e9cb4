"""A guard against the process's limit on memory mappings.

XLA's CPU backend keeps each compiled program's code in memory mappings of its own (about a
thousand for a period-orbit program, counted in /proc/self/maps), and Linux allows a process
`vm.max_map_count` of them (65530 by default). A process that compiles more than about fifty
programs, which a long error-controlled sweep or a benchmark can (each resolution the control
visits compiles its own), then fails in the middle of a compile ("LLVM compilation error:
Cannot allocate memory") and is killed. `relieve()` drops JAX's compiled programs before
that: they are compiled again when next called, which costs time but changes no result.
"""

import gc

import jax

HEADROOM = 0.6  # drop the compiled programs once the mappings exceed this share of the limit


def _count(path):
    try:
        with open(path) as fh:
            return sum(1 for _ in fh)
    except OSError:  # not Linux: no such limit to mind
        return None


def _limit():
    try:
        with open("/proc/sys/vm/max_map_count") as fh:
            return int(fh.read())
    except (OSError, ValueError):
        return None


def relieve() -> bool:
    """Drop JAX's compiled programs (`jax.clear_caches`) if this process holds more than
    `HEADROOM` of its allowed memory mappings; returns whether it did. Cheap (a read of
    /proc/self/maps); call it between compiles, never inside a traced function."""
    limit, used = _limit(), _count("/proc/self/maps")
    if limit is None or used is None or used < HEADROOM * limit:
        return False
    jax.clear_caches()
    gc.collect()
    return True
