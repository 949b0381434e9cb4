"""Physical parameters (SI) of the robot and the fluid, and the numerical configuration.

Defaults are the paper's values (SPEC 1.1, "Numerical scheme" and "Experimental" sections).
"""

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from ._hydrodynamics import AbstractHydrodynamics, as_hydrodynamics
from ._hydrodynamics.resistance import HEAD_MODELS
from ._steady import AbstractSteadyState, PeriodicOrbit
from ._tails import AbstractTail, as_tail
from ._validate import check_int, check_range

# Not given by the paper (SPEC 1.1). Calibrated (optimize/calibrate.py, fit A): the weighted
# least-squares fit of m B0 to the four measured 1-Hz speeds runs to the physical bound, so the
# default is that bound: saturated magnetite at ~24 vol % in the 1.3e-14 m^3 head, 1.5e-9 A m^2,
# in the coils' strongest field, 70 mT (m B0 = 1.05e-10 N m). Even there the small-deflection
# model swims at 0.43 (planar) and 0.42 (helical) of the measured speeds at 1 Pa s.
DEFAULT_MAGNETIC_MOMENT = 1.5e-9  # A m^2
MAGNETIC_MOMENT_BOUND = DEFAULT_MAGNETIC_MOMENT  # A m^2, the bound above
COIL_MAX_FIELD = 70e-3  # T, the paper's 8 coils at 4 A
# Particles:polystyrene 3:2 by weight (magnetite 5170 kg/m^3, polystyrene 1050 kg/m^3).
DEFAULT_HEAD_DENSITY = 2010.0  # kg/m^3


def _arr(x):
    return jnp.asarray(x)


class Robot(eqx.Module):
    """The soft robotic sperm: rigid prolate-spheroid magnetic head + elastic tail (SPEC 1.1).

    Every field is a scalar array in SI units and may be differentiated or vmapped.

    **Arguments:**
    - `tail_length`: tail length L, m. Default 300e-6.
    - `tail_radius`: tail radius r, m. Default 1.5e-6 (3 um diameter).
    - `youngs_modulus`: tail Young's modulus E, Pa. Default 0.58e9 (indentation, 0.58 +/- 0.05 GPa).
    - `poisson_ratio`: tail Poisson ratio nu, -. Default 0.4 (SPEC 1.1: implied by Fig 7).
    - `head_length`: head major diameter, m. Default 56e-6.
    - `head_width`: head minor diameter, m. Default 21e-6.
    - `magnetic_moment`: head moment |m| along +x_r, A m^2. Default: `DEFAULT_MAGNETIC_MOMENT`,
      1.5e-9, calibrated with the 70 mT default field (optimize/calibrate.py: at its bound).
    - `head_density`: head density, kg/m^3. Default 2010 (3:2 particles:polystyrene by weight).
    - `tail_density`: tail density, kg/m^3. Default 1050 (polystyrene).
    - `stiffness_profile`: coefficients c_k (k = 1..K, -) of a bending stiffness varying along
      the tail at the same mean: E I(q) = E I g(q) / mean(g), g = exp(sum_k c_k cos(k pi q / L)).
      Default empty: uniform.
    """

    tail_length: Array = eqx.field(default=300e-6, converter=_arr)
    tail_radius: Array = eqx.field(default=1.5e-6, converter=_arr)
    youngs_modulus: Array = eqx.field(default=0.58e9, converter=_arr)
    poisson_ratio: Array = eqx.field(default=0.4, converter=_arr)
    head_length: Array = eqx.field(default=56e-6, converter=_arr)
    head_width: Array = eqx.field(default=21e-6, converter=_arr)
    magnetic_moment: Array = eqx.field(default=DEFAULT_MAGNETIC_MOMENT, converter=_arr)
    head_density: Array = eqx.field(default=DEFAULT_HEAD_DENSITY, converter=_arr)
    tail_density: Array = eqx.field(default=1050.0, converter=_arr)
    stiffness_profile: Array = eqx.field(default_factory=lambda: jnp.zeros(0), converter=_arr)

    def __check_init__(self):
        c = "Robot"
        if jnp.ndim(self.stiffness_profile) != 1:
            raise ValueError("Robot.stiffness_profile must be a 1-D array of cosine coefficients "
                             f"(-), got shape {jnp.shape(self.stiffness_profile)}")
        check_range(c, "tail_length", self.tail_length, "m", 0.0)
        # Slender-body theory (RFT, Eq 5) needs a slender tail: radius < tail_length / 20.
        check_range(c, "tail_radius", self.tail_radius, "m", 0.0)
        check_range(c, "tail_length / tail_radius", self.tail_length / self.tail_radius, "-", 20.0)
        check_range(c, "youngs_modulus", self.youngs_modulus, "Pa", 0.0)
        check_range(c, "poisson_ratio", self.poisson_ratio, "-", -1.0, 0.5, hi_open=True)
        check_range(c, "head_width", self.head_width, "m", 0.0)
        # The tail is clamped to the head's rear pole: a head narrower than the tail is not
        # the robot of the model.
        check_range(c, "head_width / (2 tail_radius)", self.head_width / (2 * self.tail_radius),
                    "-", 1.0)
        # Prolate spheroid (Eqs 12-13): major >= minor diameter.
        check_range(c, "head_length", self.head_length, "m", 0.0)
        check_range(c, "head_length / head_width", self.head_length / self.head_width, "-",
                    1.0, lo_open=False)
        check_range(c, "magnetic_moment", self.magnetic_moment, "A m^2", 0.0, lo_open=False)
        check_range(c, "head_density", self.head_density, "kg/m^3", 0.0)
        check_range(c, "tail_density", self.tail_density, "kg/m^3", 0.0)

    # Derived quantities (SPEC 1.1).
    @property
    def second_moment_of_area(self):
        return jnp.pi * self.tail_radius**4 / 4  # I = pi r^4 / 4

    @property
    def cross_section_area(self):
        return jnp.pi * self.tail_radius**2

    @property
    def bending_stiffness(self):
        return self.youngs_modulus * self.second_moment_of_area  # E I, N m^2

    @property
    def shear_modulus(self):
        return self.youngs_modulus / (2 * (1 + self.poisson_ratio))  # G = E / (2(1+nu))

    @property
    def head_semi_axes(self):
        return self.head_length / 2, self.head_width / 2  # a, b (SPEC 5: semi-axes)

    @property
    def head_volume(self):
        a, b = self.head_semi_axes
        return 4.0 / 3.0 * jnp.pi * a * b**2


class Fluid(eqx.Module):
    """Newtonian fluid (silicone oil in the paper).

    **Arguments:**
    - `viscosity`: dynamic viscosity mu, Pa s. Default 1.0.
    - `density`: fluid density, kg/m^3. Default 970.
    - `gravity`: gravitational acceleration along -z of the lab, m/s^2. Default 9.81; 0 switches
      gravity and buoyancy off.
    """

    viscosity: Array = eqx.field(default=1.0, converter=_arr)
    density: Array = eqx.field(default=970.0, converter=_arr)
    gravity: Array = eqx.field(default=9.81, converter=_arr)

    def __check_init__(self):
        check_range("Fluid", "viscosity", self.viscosity, "Pa s", 0.0)
        check_range("Fluid", "density", self.density, "kg/m^3", 0.0, lo_open=False)
        check_range("Fluid", "gravity", self.gravity, "m/s^2", 0.0, lo_open=False)


SOLVERS = ("auto", "dense", "banded")
TIME_ORDERS = (2, 3)
DEFAULT_NODES, DEFAULT_STEPS = 24, 128
DEFAULT_ACCURACY = 0.005  # SPEC 2: within 0.5 % of a refined reference


class SimConfig(eqx.Module):
    """Numerical configuration. All fields are static (they fix array shapes and loop lengths).

    **Arguments:**
    - `n_nodes`: tail nodes including the clamped one, -. Default 24 (convergence study,
      `experiments/convergence.py`: -0.2 % from the converged value at 1 Pa s, 1 Hz).
    - `steps_per_cycle`: time steps per field period, -. Default 128 (+0.11 % with BDF3, same
      study; the two add to < 0.5 % even without their partial cancellation).
    - `time_order`: order of the BDF time integration, 2 or 3 (`_integrate`). Default 3: at 128
      steps per cycle it is as accurate as BDF2 at ~300 (`experiments/convergence.py`).
    - `steady_state`: how the periodic swimming state is reached: `PeriodicOrbit()` (the
      default) solves for it as the fixed point of the period map (`_steady.periodic`: Anderson
      acceleration, implicit gradients); `Transient()` integrates from rest for `n_transient`
      periods, the reference (and what a `SwitchingField` or a field gradient, whose motion
      does not repeat, always uses).
    - `n_cycles`: field periods averaged for the mean speed, -. Default None: 1 with
      `PeriodicOrbit` (the periodic state repeats exactly), 5 with `Transient` (paper).
    - `n_transient`: periods simulated before averaging (`Transient`) or before the solve
      (`PeriodicOrbit`, its warm-up); `None` chooses it: `PeriodicOrbit.warmup`, or for
      `Transient` from the physics (`transient_cycles`: magnetic alignment and elastic
      relaxation times). Default None.
    - `shapes_per_cycle`: tail shapes saved per period, -. Default 32.
    - `timoshenko`: include the Timoshenko-Rayleigh terms of Eq 3, bool. Default False.
    - `tail_model`: the tail model (`_tails.AbstractTail`), or its name: `"small_deflection"`
      (`Beam`), the paper's graph p = [-q, phi_y, phi_z] (Eqs 1-3), or `"rod"` (`Rod`), the
      inextensible, geometrically exact Kirchhoff rod (`_tails.rod`; valid at any deflection; see
      the README for which to use when). `SimConfig.tail` is the model. Default
      "small_deflection".
    - `solver`: the beam's step solve: `"dense"` (a Cholesky of the whole (2n + 6) system),
      `"banded"` (O(n): block cyclic reduction with a Schur complement, equal to rounding) or
      `"auto"`: banded from 20 nodes, where it is the faster in float64, alone and under
      `vmap` (`benchmarks/bench_profile.py`); for float32 sweeps under `vmap` the dense solve
      is about twice as fast (`benchmarks/bench_throughput.py`). Default "auto".
    - `head_model`: the head's resistance (`head_resistance`): `"exact"`, the exact
      prolate-spheroid resistance, or `"paper"`, the slender-body Eqs 12-13 (13 % too much
      axial drag and 12 % too little axial torque for the paper's head). Default "exact".
    - `hydrodynamics`: the hydrodynamics model (`_hydrodynamics.AbstractHydrodynamics`;
      `SimConfig.hydro` is the model), or its name: `"rft"` (`RFT`), the paper's
      resistive-force theory on the tail (Eqs 4-5)
      beside the head's resistance (`head_model`); `"nonlocal"`, the Stokes flow of the whole
      robot with the head-tail interaction both ways (`_hydrodynamics.stokeslets`: exact
      regularized-Stokeslet
      segments on the tail's links, the rod's or the chords between the beam's nodes, the
      head's surface flow in its rigid modes at `Nonlocal().head_points` points), or a
      `Nonlocal` that sets the head's points and the tail's blob (its `tail_points` are not
      used: the tail is resolved by its links, `n_nodes`). Either tail model. Its error
      control is asked for: `accuracy` "auto" is None under nonlocal hydrodynamics (a nonlocal
      step costs several RFT steps, and the control runs two companions per level); a number
      turns it on, with the space part estimated at first order
      (`AbstractHydrodynamics.space_rate`). Default "rft". The docs' hydrodynamics page
      shows its convergence (tests/test_nonlocal_step.py, experiments/nonlocal_box.py).
    - `accuracy`: the target on the mean speed's discretisation error, a fraction of
      max(|U|, 1e-3 L f), -, or None. Where it is set, every concrete periodic-orbit run
      (`simulate`, `mean_speed`, `sweep`) estimates its time and space error from two coarser
      companion orbits and refines its resolution per point, starting from `n_nodes` and
      `steps_per_cycle`, until the estimate is under the target (`_accuracy`; the status is
      `inaccurate` where the ladder ends first). None: exactly the resolution given, no
      estimate. Default "auto": 0.005 (SPEC 2's 0.5 %) when `n_nodes` and `steps_per_cycle`
      are left at their defaults under RFT, None when either is set (a resolution you choose
      is the one you get) and under nonlocal hydrodynamics (`hydrodynamics`). A run below
      64 steps per cycle is refined to 64 before it is judged (`_accuracy.MIN_STEPS`).
      Under `jax.grad` without `jit` a run is controlled as a concrete one (its derivative is
      that of the run it returns); traced runs (inside jit / vmap) use the resolution given:
      `choose_resolution`
      finds a point's resolution to use there.
    - `periodic_tol`: the averaged cycles' speeds may differ from their mean by this fraction
      of max(|U|, 1e-3 L f) before the status is `not_periodic`; None skips the check (a field
      that is not periodic). Default 0.01 (the default transient leaves < 2e-4 over
      0.1-50 Hz, 1 and 5 Pa s).
    """

    n_nodes: int = eqx.field(default=DEFAULT_NODES, static=True)
    steps_per_cycle: int = eqx.field(default=DEFAULT_STEPS, static=True)
    n_cycles: int | None = eqx.field(default=None, static=True)
    n_transient: int | None = eqx.field(default=None, static=True)
    shapes_per_cycle: int = eqx.field(default=32, static=True)
    timoshenko: bool = eqx.field(default=False, static=True)
    periodic_tol: float | None = eqx.field(default=0.01, static=True)
    tail_model: str | AbstractTail = eqx.field(default="small_deflection", static=True)
    solver: str = eqx.field(default="auto", static=True)
    time_order: int = eqx.field(default=3, static=True)
    steady_state: AbstractSteadyState = eqx.field(default=PeriodicOrbit(), static=True)
    head_model: str = eqx.field(default="exact", static=True)
    hydrodynamics: str | AbstractHydrodynamics = eqx.field(default="rft", static=True)
    accuracy: float | str | None = eqx.field(default="auto", static=True)

    @property
    def accuracy_target(self) -> float | None:
        """The accuracy target in force (fraction, -), or None for none (`accuracy`): "auto"
        is 0.005 at the default resolution, None at a resolution set by hand; a `Transient`
        run (the reference) has none."""
        if not self.steady_state.continuable:  # a transient run is the reference
            return None
        if self.accuracy == "auto":
            default = (self.n_nodes, self.steps_per_cycle) == (DEFAULT_NODES, DEFAULT_STEPS)
            # Nonlocal hydrodynamics is error-controlled where asked for (`hydrodynamics`).
            return DEFAULT_ACCURACY if default and self.hydro.local else None
        return self.accuracy

    def averaged_cycles(self, field=None) -> int:
        """The periods averaged in a run for `field` (None: any field whose motion repeats):
        `n_cycles`, or the steady state's default (`AbstractSteadyState.default_cycles`: 1
        for a solved periodic orbit, 5 for a transient run)."""
        if self.n_cycles is not None:
            return self.n_cycles
        steady = self.steady_state if field is None else self.steady_for(field)
        return steady.default_cycles

    def error_controlled(self, field) -> bool:
        """Whether concrete runs for `field` are error-controlled: an accuracy target in
        force and a steady state whose runs continue (`AbstractSteadyState.continuable`:
        the control's refined runs start on the first run's orbit)."""
        return self.accuracy_target is not None and self.steady_for(field).continuable

    def steady_for(self, field) -> AbstractSteadyState:
        """The steady-state strategy a run for `field` uses: `steady_state`, or what it hands
        a field whose motion does not repeat to (`AbstractSteadyState.for_field`)."""
        return self.steady_state.for_field(field)

    @property
    def hydro(self) -> AbstractHydrodynamics:
        """The hydrodynamics model (`_hydrodynamics`): `hydrodynamics` itself, or the model it
        names."""
        return as_hydrodynamics(self.hydrodynamics)

    @property
    def tail(self) -> AbstractTail:
        """The tail model (`_tails`): `tail_model` itself, or the model it names."""
        return as_tail(self.tail_model)

    def __check_init__(self):
        c = "SimConfig"
        check_int(c, "n_nodes", self.n_nodes, 8, 4096)
        check_int(c, "steps_per_cycle", self.steps_per_cycle, 8)
        if self.n_cycles is not None:
            check_int(c, "n_cycles", self.n_cycles, 1)
        if not isinstance(self.steady_state, AbstractSteadyState):
            raise ValueError("SimConfig.steady_state must be an AbstractSteadyState (e.g. "
                             "PeriodicOrbit() or Transient()), got "
                             f"{self.steady_state!r}")
        if self.n_transient is not None:
            check_int(c, "n_transient", self.n_transient, 0)
        check_int(c, "shapes_per_cycle", self.shapes_per_cycle, 1)
        if self.steps_per_cycle % self.shapes_per_cycle:
            raise ValueError(
                f"SimConfig.shapes_per_cycle = {self.shapes_per_cycle} must divide "
                f"steps_per_cycle = {self.steps_per_cycle}"
            )
        if self.periodic_tol is not None and not (
                isinstance(self.periodic_tol, (int, float))
                and not isinstance(self.periodic_tol, bool) and self.periodic_tol > 0):
            raise ValueError(f"SimConfig.periodic_tol = {self.periodic_tol!r} is invalid: valid "
                             "range is (0, inf) (a fraction, -) or None")
        if self.accuracy != "auto" and self.accuracy is not None and not (
                isinstance(self.accuracy, (int, float)) and not isinstance(self.accuracy, bool)
                and 0 < self.accuracy < 1):
            raise ValueError(f"SimConfig.accuracy = {self.accuracy!r} is invalid: valid values "
                             "are a fraction in (0, 1), 'auto' or None")
        if not isinstance(self.timoshenko, bool):
            raise ValueError(f"SimConfig.timoshenko must be a bool, got {self.timoshenko!r}")
        as_tail(self.tail_model)  # a ValueError for an unknown name
        if (not isinstance(self.time_order, int) or isinstance(self.time_order, bool)
                or self.time_order not in TIME_ORDERS):
            raise ValueError(f"SimConfig.time_order = {self.time_order!r} is invalid: valid "
                             f"values are {', '.join(map(repr, TIME_ORDERS))} (BDF order)")
        if self.head_model not in HEAD_MODELS:
            raise ValueError(f"SimConfig.head_model = {self.head_model!r} is invalid: valid "
                             f"values are {', '.join(map(repr, HEAD_MODELS))}")
        as_hydrodynamics(self.hydrodynamics)  # a ValueError for an unknown name
        if self.solver not in SOLVERS:
            raise ValueError(f"SimConfig.solver = {self.solver!r} is invalid: valid values are "
                             f"{', '.join(map(repr, SOLVERS))}")
        self.tail.check(self)

    @classmethod
    def paper(cls, frequency: float = 1.0, **kwargs) -> "SimConfig":
        """The paper's setting: 250 nodes, dt = 5e-5 s, 5 averaged cycles.

        `frequency` (Hz, a Python float) fixes the steps per period, 1 / (frequency * 5e-5).
        """
        steps = int(round(1.0 / (float(frequency) * 5e-5)))
        shapes = kwargs.pop("shapes_per_cycle", _largest_divisor_at_most(steps, 32))
        return cls(n_nodes=250, steps_per_cycle=steps, n_cycles=5, shapes_per_cycle=shapes,
                   **kwargs)


def _largest_divisor_at_most(n, k):
    for d in range(min(n, k), 0, -1):
        if n % d == 0:
            return d
    return 1
