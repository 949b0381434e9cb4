"""Tail models: what the tail's unknowns are and how one implicit step solves for them.

A tail model is a strategy (`AbstractTail`): everything that differs between the paper's
small-deflection beam and the large-deflection rod lives in its class, and the rest of the
library (the BDF step of `_integrate`, the drivers, the error control) calls these methods
without asking which model it has. Both keep the state's shape: (N - 1, 2) unknowns per
instant, the beam's lateral deflections phi at nodes 1..N-1 (Eqs 1-3), the rod's link
angles psi (`_tails.rod`), which the same BDF formulas advance.

`SimConfig(tail_model=...)` takes an instance or its name ("small_deflection", "rod");
`SimConfig.tail` is the instance.
"""

from .base import AbstractTail as AbstractTail
from .beam import Beam as Beam
from .rod import Rod as Rod

TAILS = {tail.name: tail for tail in (Beam(), Rod())}


def as_tail(tail_model) -> AbstractTail:
    """The tail model named or given by `SimConfig.tail_model`."""
    if isinstance(tail_model, AbstractTail):
        return tail_model
    if tail_model in TAILS:
        return TAILS[tail_model]
    raise ValueError(f"SimConfig.tail_model = {tail_model!r} is invalid: valid values are "
                     f"{', '.join(map(repr, TAILS))} or an AbstractTail")
