"""JAX's persistent compilation cache: compiled programs kept on disk between processes.

On a CPU most of a sweep's or a design study's first call is compiling (10-20 s a program:
`benchmarks/bench_compile.py`, and `bench_orbit.py`'s compile column), and a Python process
forgets its programs when it ends. With the cache on, a later process that builds the same
program (the same resolution, options and shapes, the same jax and XLA flags) loads it
instead of compiling it. The `robosperm` command turns it on; a library user opts in by
calling `enable_compilation_cache` before the first simulation. Nothing here runs on import.
"""

import os
import pathlib

DEFAULT_MAX_BYTES = 4 * 2**30  # least recently used programs are dropped beyond this


def default_cache_dir():
    """Where the cache lives unless told: `$ROBOSPERM_CACHE_DIR`, else
    `$XDG_CACHE_HOME/robosperm_jax/jax`, else `~/.cache/robosperm_jax/jax`."""
    if os.environ.get("ROBOSPERM_CACHE_DIR"):
        return pathlib.Path(os.environ["ROBOSPERM_CACHE_DIR"]).expanduser()
    base = os.environ.get("XDG_CACHE_HOME") or pathlib.Path.home() / ".cache"
    return pathlib.Path(base).expanduser() / "robosperm_jax" / "jax"


def enable_compilation_cache(directory=None, *, max_bytes=DEFAULT_MAX_BYTES,
                             min_compile_seconds=0.0):
    """Keep compiled programs in `directory` (default: `$ROBOSPERM_CACHE_DIR`, else
    `$XDG_CACHE_HOME/robosperm_jax/jax`, else `~/.cache/robosperm_jax/jax`), so that a later
    process loads them instead of compiling them again; returns the directory.

    - `max_bytes`: the cache's size, beyond which the least recently used programs are
      dropped (-1: unbounded).
    - `min_compile_seconds`: programs that compile faster are not written. By default all
      are: a sweep's host-side work compiles a hundred or more small programs, a few ms
      each, which together cost more than loading them.

    This sets JAX's global options `jax_compilation_cache_dir`,
    `jax_compilation_cache_max_size` and `jax_persistent_cache_min_compile_time_secs` (see
    JAX's persistent compilation cache guide), for the whole process. Call it before the
    first compile: JAX opens its cache once. The cache holds executable code: keep it in a
    folder only you can write to. Programs that carry a host callback are not cached.
    """
    import jax

    path = pathlib.Path(directory if directory is not None else default_cache_dir())
    path = path.expanduser()
    path.mkdir(parents=True, exist_ok=True)
    jax.config.update("jax_compilation_cache_dir", str(path))
    jax.config.update("jax_compilation_cache_max_size", int(max_bytes))
    jax.config.update("jax_persistent_cache_min_compile_time_secs", float(min_compile_seconds))
    return path
