"""Hydrodynamics models: how the fluid resists the robot's motion in a time step.

A hydrodynamics model is a strategy (`AbstractHydrodynamics`): `RFT`, the paper's local
resistive-force theory on the tail (Eqs 4-5) beside the head's own resistance (`head_model`),
and `_nonlocal.Nonlocal`, the Stokes flow of the whole robot with the head-tail interaction.
What a run needs of it: the tail's local drag coefficients (the local terms of every model,
and the physics estimates: relaxation times, error scales), what it prepares once per run
(the head's flow modes of a nonlocal model), whether its drag is local (a banded step solve,
error control by default) and the order its spatial error is estimated at.

`SimConfig(hydrodynamics=...)` takes an instance or its name ("rft", "nonlocal");
`SimConfig.hydro` is the instance.
"""

from typing import ClassVar

import equinox as eqx

from ._hydro import rft_coefficients


class AbstractHydrodynamics(eqx.Module):
    """A hydrodynamics model. Subclasses may override each method and class variable."""

    #: Whether the tail's drag is local (per node): the beam's O(n) banded solve applies, and
    #: `SimConfig(accuracy="auto")` controls the error at the default resolution.
    local: ClassVar[bool] = True
    #: The order in the node spacing at which the error control estimates the space part.
    space_rate: ClassVar[int] = 2

    def tail_coefficients(self, robot, fluid):
        """(C_t, C_n): the tail's tangential and normal drag per unit length, Pa s (Eq 5)."""
        return rft_coefficients(robot, fluid)

    def prepare(self, robot, dtype):
        """What the step needs of this model, made once per run (None for a local model)."""
        return None


class RFT(AbstractHydrodynamics):
    """The paper's resistive-force theory on the tail (Eqs 4-5, `rft_coefficients`), beside
    the head's resistance (`SimConfig.head_model`). Subclass it and override
    `tail_coefficients` for other local drag coefficients."""
