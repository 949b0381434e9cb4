"""Hydrodynamics models: how the fluid resists the robot's motion in a time step.

A hydrodynamics model is a strategy (`AbstractHydrodynamics`): `RFT`, the paper's local
resistive-force theory on the tail (Eqs 4-5) beside the head's own resistance (`head_model`),
and `_hydrodynamics.stokeslets.Nonlocal`, the Stokes flow of the whole robot with the head-tail
interaction.
What a run needs of it: the tail's local drag coefficients (the local terms of every model,
and the physics estimates: relaxation times, error scales), what it prepares once per run
(the head's flow modes of a nonlocal model), a nonlocal model's dissipation in each step
(`resistance`), a prescribed stroke's resistance (`stroke_resistance`), whether its drag is
local (a banded step solve, error control by default) and the order its spatial error is
estimated at.

`SimConfig(hydrodynamics=...)` takes an instance or its name ("rft", "nonlocal");
`SimConfig.hydro` is the instance.
"""

from .base import RFT as RFT
from .base import AbstractHydrodynamics as AbstractHydrodynamics
from .stokeslets import Nonlocal as Nonlocal


def as_hydrodynamics(hydrodynamics) -> AbstractHydrodynamics:
    """The model named or given by `SimConfig.hydrodynamics` (and `stroke_speed`)."""
    if isinstance(hydrodynamics, AbstractHydrodynamics):
        return hydrodynamics
    named = {"rft": RFT, "nonlocal": Nonlocal}
    if isinstance(hydrodynamics, str) and hydrodynamics in named:
        return named[hydrodynamics]()
    raise ValueError(f"hydrodynamics = {hydrodynamics!r} is invalid: valid values are "
                     "'rft', 'nonlocal' or an AbstractHydrodynamics (RFT, Nonlocal)")
