"""Small shared fixtures of the physics tests."""

import dataclasses

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np

import robosperm_jax as rsj
from robosperm_jax._hydrodynamics.stokeslets import _tail_line

COARSE = rsj.SimConfig(n_nodes=16, steps_per_cycle=128, shapes_per_cycle=32, n_cycles=2,
                       n_transient=3)


def speed(robot, fluid, field, config=COARSE):
    """The mean speed (m/s) of one run at `config`'s resolution and transient, without error
    control; a run whose status is not usable raises (`SimulationError`), so that no
    comparison of speeds passes on a failed run's NaN."""
    return float(rsj.mean_speed(robot, fluid, field, dataclasses.replace(config, accuracy=None)))


class _Derived(rsj.AbstractField):
    """A user field built from `base`: frequency, gradient, heading and strength forwarded."""

    base: rsj.AbstractField

    @property
    def frequency(self):
        return self.base.frequency

    @property
    def gradient(self):
        return self.base.gradient

    def heading_vector(self):
        return self.base.heading_vector()

    def reference_strength(self):
        return self.base.reference_strength()


class TimeShifted(_Derived):
    """`base` delayed by `shift` seconds (reverses a planar sweep's phase)."""

    shift: float

    def __call__(self, t):
        return self.base(t + self.shift)


class Mirrored(_Derived):
    """`base` reflected through the lab x-y plane (the helical sense reversed)."""

    def __call__(self, t):
        return self.base(t) * jnp.array([1.0, 1.0, -1.0])


def tail_point_rates(shape, rate, method):
    """The node rates (N, 3) m/s at the tail's force points of `robot_mobility` for `method`
    (a `Nonlocal`): `stroke_speed`'s own map (`_hydrodynamics.stokeslets._tail_line`)."""
    return np.asarray(_tail_line_compiled(jnp.asarray(shape)[None], jnp.asarray(rate)[None],
                                          0.0, method, 1.0)[1][0])


_tail_line_compiled = eqx.filter_jit(_tail_line)


def as_dtype(tree, dtype):
    """`tree` (a Robot, Fluid or field) with its floating leaves cast to `dtype`: a run's
    precision follows its inputs'."""
    def cast(x):
        x = jnp.asarray(x)
        return x.astype(dtype) if jnp.issubdtype(x.dtype, jnp.floating) else x
    return jax.tree_util.tree_map(cast, tree)


def rounding_tolerance(defect32, safety=10.0):
    """The float64 tolerance of a comparison that holds exactly in exact arithmetic, from the
    same comparison's defect in float32 (`defect32`, its max-norm).

    Both defects are rounding propagated through the same computation, so each is its unit
    roundoff times the computation's own amplification (condition numbers of the step's solves,
    the cancellation in increments, the steps between them), whatever that is on this machine.
    The float64 defect is therefore `defect32 * eps64 / eps32` (2^-29 of it), within the spread
    of rounding's random walk, for which `safety` allows. A broken property is a defect at the
    size of what breaks it in both precisions, far above 2^-29 of it: the test still fails."""
    return safety * float(defect32) * np.finfo(np.float64).eps / np.finfo(np.float32).eps
