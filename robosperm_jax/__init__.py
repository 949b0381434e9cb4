"""robosperm_jax: a differentiable JAX simulator of the magnetically actuated soft robotic sperm.

Model: Khalil et al., "Controllable switching between planar and helical flagellar swimming
of a soft robotic sperm", PLoS ONE (2018). The project's SPEC lists the readings used.
"""

from ._diagnostics import frenet_frame as frenet_frame
from ._diagnostics import sperm_number as sperm_number
from ._diagnostics import wave_fit as wave_fit
from ._fields import DEFAULT_FIELD_STRENGTH as DEFAULT_FIELD_STRENGTH
from ._fields import AbstractField as AbstractField
from ._fields import HelicalField as HelicalField
from ._fields import PlanarField as PlanarField
from ._fields import SwitchingField as SwitchingField
from ._hydro import head_resistance as head_resistance
from ._hydro import rft_coefficients as rft_coefficients
from ._params import DEFAULT_MAGNETIC_MOMENT as DEFAULT_MAGNETIC_MOMENT
from ._params import Fluid as Fluid
from ._params import Robot as Robot
from ._params import SimConfig as SimConfig
from ._simulate import Result as Result
from ._simulate import mean_speed as mean_speed
from ._simulate import simulate as simulate
from ._simulate import transient_cycles as transient_cycles

__version__ = "0.1.0"
