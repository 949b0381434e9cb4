"""`Transient`: reach the periodic state by integrating from rest (the reference)."""



import jax
import jax.numpy as jnp

from .._integrate import scan_steps
from .base import AbstractSteadyState, no_monitor
from .relaxation import bucket_transient, transient_cycles


class Transient(AbstractSteadyState):
    """Reach the periodic state by integrating a transient from rest (the reference, and the
    only way for a field that is not periodic, such as `SwitchingField`): `n_transient`
    periods (`SimConfig`, None: `transient_cycles`), then `n_cycles` averaged."""

    def periods_before(self, robot, fluid, field, bucketed=False):
        n = transient_cycles(robot, fluid, field)
        return bucket_transient(n) if bucketed else n

    def reach(self, step, state, config, n_transient, field, make_step=None, theta=None,
              start=None):
        """`n_transient` periods from rest, then the averaged cycles (`scan_run`); no orbit."""
        n_cycles = self.default_cycles if config.n_cycles is None else config.n_cycles
        monitor, saved = scan_run(step, state, config, n_transient, n_cycles)
        return monitor, saved, None


def scan_run(step, state, config, n_transient, n_cycles):
    """The transient (not saved: a per-block deflection monitor instead), then `n_cycles`
    averaged cycles, saved `shapes_per_cycle` times per period together with their starting
    state."""
    inner = config.steps_per_cycle // config.shapes_per_cycle
    monitor = no_monitor(state)
    if n_transient > 0:
        state, values = scan_steps(step, state, 0, n_transient * config.shapes_per_cycle,
                                   inner, save=False)
        monitor = (values, jnp.arange(1, values.shape[0] + 1))
    _, saved = scan_steps(step, state, n_transient * config.steps_per_cycle,
                          n_cycles * config.shapes_per_cycle, inner,
                          save=True)
    saved = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), state, saved)
    return monitor, saved
