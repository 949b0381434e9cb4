"""How a run reaches the robot's steady swimming state: a strategy (`AbstractSteadyState`),
`PeriodicOrbit` (the default: solve for the periodic state, `_steady.periodic`) or `Transient`
(integrate from rest: the reference). `SimConfig(steady_state=...)` holds it; the run's step
and the steady state it reaches are the same for both, so that their numbers agree to the
orbit's tolerance (tests/test_periodic.py).
"""

from .base import AbstractSteadyState as AbstractSteadyState
from .orbit import PeriodicOrbit as PeriodicOrbit
from .transient import Transient as Transient
