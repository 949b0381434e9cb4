"""The interface of a hydrodynamics model (`AbstractHydrodynamics`: prepare once per run,
resistance per step) and the paper's local model, `RFT`."""

from typing import ClassVar

import equinox as eqx

from .resistance import rft_coefficients, rft_stroke_resistance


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

    def resistance(self, prepared, nodes, link_map):
        """A nonlocal model's dissipation in a time step: for the tail's polyline `nodes`
        (M + 1, 3), junction first, and `link_map` (3M, D), the link midpoints' velocities
        per unit unknown (the last six unknowns the body's [V; Omega]), the robot's (D, D)
        dissipation matrix and the (3, D) map from the unknowns to the fluid's force on the
        tail, in the step's scaled units; `prepared` is what `prepare` made. A local model
        (`local`) has none: the tails use its node-local drag (`tail_coefficients`)."""
        raise NotImplementedError(f"{type(self).__name__} is a local model: its drag is "
                                  "node-local (tail_coefficients)")

    def stroke_resistance(self, robot, fluid, shapes, shape_rates, head_model="exact"):
        """`stroke_speed`'s (S, 6, 6) resistances on [V; Omega] and (S, 6) loads of the
        stroke's own deformation, body frame, SI units, at S tail shapes (S, N, 3) m with
        their rates (S, N, 3) m/s: the tail's local drag (`tail_coefficients`, Eq 5 with
        this model's coefficients) beside the head's resistance (`head_model`)."""
        return rft_stroke_resistance(robot, fluid, shapes, shape_rates, head_model,
                                     self.tail_coefficients(robot, fluid))


class RFT(AbstractHydrodynamics):
    """The paper's resistive-force theory on the tail (Eqs 4-5, `rft_coefficients`), beside
    the head's resistance (`SimConfig.head_model`). Subclass it and override
    `tail_coefficients` for other local drag coefficients."""
