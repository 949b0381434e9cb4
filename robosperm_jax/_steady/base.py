"""The interface of a steady-state strategy (`AbstractSteadyState`)."""

import abc
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp


class AbstractSteadyState(eqx.Module):
    """How the steady state is reached. Subclasses implement `reach` and `periods_before`,
    and say whether their runs end on a state another run continues from (`continuable`)."""

    # Whether a run ends on its periodic state, from which a run at the same resolution
    # continues (`start=`): continuation in sweeps and designs, the error control's refined
    # runs (which start there) and the implicit gradient need it.
    continuable: ClassVar[bool] = False
    # Whether a concrete run the strategy did not converge on is settled by a long transient
    # (`_simulate.asynchronous_fallback`).
    fallback: ClassVar[bool] = False
    # Periods averaged where `SimConfig.n_cycles` is None.
    default_cycles: ClassVar[int] = 5

    def for_field(self, field) -> "AbstractSteadyState":
        """The strategy that runs for `field` (this one; `PeriodicOrbit` hands a field whose
        motion does not repeat to `Transient`)."""
        return self

    @abc.abstractmethod
    def periods_before(self, robot, fluid, field, bucketed=False) -> int:
        """Periods run before the averaged ones (the warm-up, or the transient) where
        `SimConfig.n_transient` is None, from the physics (concrete values); `bucketed`:
        rounded up to a `_steady.relaxation.TRANSIENT_BUCKETS` length, so that batches share
        their programs."""

    def compiled_transient(self, n_transient):
        """`n_transient` as a compiled program takes it: (a static scan length, None), or
        (None, a traced warm-up length: one program for every length)."""
        return n_transient, None

    def for_program(self):
        """This strategy without what does not enter the compiled program (the choice of a
        traced warm-up's length), so that runs differing only there share a program."""
        return self

    @abc.abstractmethod
    def reach(self, step, state, config, n_transient, field, make_step=None, theta=None,
              start=None):
        """From `state` (at rest, or `start` to continue from), the warm-up or transient,
        then the averaged cycles, with `step` (`_integrate.make_step`).

        Returns (monitor of the warm-up or transient: (values, block numbers), saved states
        (S, ...), orbit): orbit None for a run that solves no orbit, else a dict of the
        solve's `residual`, `iterations`, `converged`, the error bound `error` (NaN where not
        estimated, `PeriodicOrbit.error_check`) and whether it is within `max_error`
        (`precise`), and the `roll` angle per period (rad). `make_step(theta, config=config)`
        builds `step` from the parameters `theta` (`_steady.periodic.solve_orbit`), and at another
        resolution's `config` the coarse stage's step (`coarse_start`). With the engine,
        `n_transient` (the warm-up) may be traced (`warm_up`)."""

    def for_companion(self):
        """This strategy for the error control's coarser companion runs (`_accuracy`)."""
        return self


def no_monitor(state):
    """The deflection monitor of no transient: (values (0,), block numbers (0,))."""
    return jnp.zeros(0, state.x.dtype), jnp.zeros(0, jnp.int32)
