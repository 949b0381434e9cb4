"""Small shared fixtures of the physics tests."""

import equinox as eqx
import jax.numpy as jnp

import robosperm_jax as rsj
from robosperm_jax._simulate import _run

COARSE = rsj.SimConfig(n_nodes=16, steps_per_cycle=128, shapes_per_cycle=32, n_cycles=2,
                       n_transient=3)


def speed(robot, fluid, field, config=COARSE):
    return float(_run(robot, fluid, field, config, config.n_transient, full=False))


class TimeShifted(rsj.AbstractField):
    """A user field: `base` delayed by `shift` seconds (reverses a planar sweep's phase)."""

    base: rsj.AbstractField
    shift: float

    @property
    def frequency(self):
        return self.base.frequency

    @property
    def gradient(self):
        return self.base.gradient

    def __call__(self, t):
        return self.base(t + self.shift)

    def heading_vector(self):
        return self.base.heading_vector()

    def reference_strength(self):
        return self.base.reference_strength()


class Mirrored(rsj.AbstractField):
    """A user field: `base` reflected through the lab x-y plane (helical sense reversed)."""

    base: rsj.AbstractField

    @property
    def frequency(self):
        return self.base.frequency

    @property
    def gradient(self):
        return self.base.gradient

    def __call__(self, t):
        return self.base(t) * jnp.array([1.0, 1.0, -1.0])

    def heading_vector(self):
        return self.base.heading_vector()

    def reference_strength(self):
        return self.base.reference_strength()
