"""JAX's persistent compilation cache for a benchmark's child process, as the Makefile's model
targets set it (Makefile, `JAX_CACHE`): JAX's own environment variables, read when it starts."""

import os


def cache_env(folder):
    """The environment for a child process with the cache in `folder` (None: no cache)."""
    env = {k: v for k, v in os.environ.items() if not k.startswith(("JAX_COMPILATION_CACHE",
                                                                      "JAX_PERSISTENT_CACHE"))}
    if folder:
        env.update(JAX_COMPILATION_CACHE_DIR=str(folder),
                   JAX_PERSISTENT_CACHE_MIN_COMPILE_TIME_SECS="0",  # every program
                   JAX_COMPILATION_CACHE_MAX_SIZE=str(4 * 2**30))
    return env
