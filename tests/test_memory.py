"""The guard against the process's limit on memory mappings (`_memory.relieve`)."""

import jax
import jax.numpy as jnp

from robosperm_jax import _memory


def test_relieve_drops_compiled_programs_only_near_the_limit(monkeypatch):
    f = jax.jit(lambda x: 2.0 * x)
    f(jnp.ones(3))
    assert f._cache_size() == 1
    monkeypatch.setattr(_memory, "_limit", lambda: 10**9)  # far from the limit: kept
    assert not _memory.relieve()
    assert f._cache_size() == 1
    used = _memory._count("/proc/self/maps")
    if used is None:  # not Linux: there is no such limit, and nothing is dropped
        monkeypatch.setattr(_memory, "_limit", lambda: 1)
        assert not _memory.relieve()
        return
    monkeypatch.setattr(_memory, "_limit", lambda: int(used / _memory.HEADROOM) - 1)
    assert _memory.relieve()
    assert f._cache_size() == 0
    assert float(f(jnp.ones(3))[0]) == 2.0  # compiled again when next called
