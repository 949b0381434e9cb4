"""robosperm_jax: a differentiable JAX simulator of the magnetically actuated soft robotic sperm.

Model: Khalil et al., "Controllable switching between planar and helical flagellar swimming
of a soft robotic sperm", PLoS ONE (2018). The project's SPEC lists the readings used.
"""

from ._applications.calibrate import MODULUS_PRIOR as MODULUS_PRIOR
from ._applications.calibrate import CalibrationResult as CalibrationResult
from ._applications.calibrate import SpeedMeasurement as SpeedMeasurement
from ._applications.calibrate import calibrate as calibrate
from ._applications.design import DESIGN_BOUNDS as DESIGN_BOUNDS
from ._applications.design import OBJECTIVES as OBJECTIVES
from ._applications.design import DesignResult as DesignResult
from ._applications.design import DesignStep as DesignStep
from ._applications.design import optimize_design as optimize_design
from ._applications.evaluate import evaluate_designs as evaluate_designs
from ._applications.sweep import DIAGNOSTICS as DIAGNOSTICS
from ._applications.sweep import sweep as sweep
from ._diagnostics import frenet_frame as frenet_frame
from ._diagnostics import sperm_number as sperm_number
from ._diagnostics import wave_fit as wave_fit
from ._fields import DEFAULT_FIELD_STRENGTH as DEFAULT_FIELD_STRENGTH
from ._fields import AbstractField as AbstractField
from ._fields import FourierPlanarField as FourierPlanarField
from ._fields import HelicalField as HelicalField
from ._fields import PlanarField as PlanarField
from ._fields import SwitchingField as SwitchingField
from ._hydrodynamics import RFT as RFT
from ._hydrodynamics import AbstractHydrodynamics as AbstractHydrodynamics
from ._hydrodynamics.resistance import head_resistance as head_resistance
from ._hydrodynamics.resistance import rft_coefficients as rft_coefficients
from ._hydrodynamics.stokeslets import Nonlocal as Nonlocal
from ._params import COIL_MAX_FIELD as COIL_MAX_FIELD
from ._params import DEFAULT_MAGNETIC_MOMENT as DEFAULT_MAGNETIC_MOMENT
from ._params import MAGNETIC_MOMENT_BOUND as MAGNETIC_MOMENT_BOUND
from ._params import Fluid as Fluid
from ._params import Robot as Robot
from ._params import SimConfig as SimConfig
from ._results import OrbitState as OrbitState
from ._results import OrbitStats as OrbitStats
from ._results import Result as Result
from ._results import SpeedError as SpeedError
from ._results import Stats as Stats
from ._simulate import choose_resolution as choose_resolution
from ._simulate import mean_speed as mean_speed
from ._simulate import simulate as simulate
from ._status import SimulationError as SimulationError
from ._status import Status as Status
from ._steady import AbstractSteadyState as AbstractSteadyState
from ._steady import PeriodicOrbit as PeriodicOrbit
from ._steady import Transient as Transient
from ._steady.relaxation import transient_cycles as transient_cycles
from ._stroke import StrokeResult as StrokeResult
from ._stroke import stroke_speed as stroke_speed
from ._tails import AbstractTail as AbstractTail
from ._tails import Beam as Beam
from ._tails import Rod as Rod
from ._tethered import PrescribedAngle as PrescribedAngle
from ._tethered import TetheredResult as TetheredResult
from ._tethered import tethered as tethered
from ._tethered import tethered_transient as tethered_transient

__version__ = "0.1.0"
