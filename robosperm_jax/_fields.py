"""Actuation fields B(t) in the lab frame (SPEC 1.8, paper's Experimental section and Fig 1).

A field is an equinox Module with
- `__call__(t) -> (3,)` the uniform field at time t (s), tesla, lab frame;
- `frequency`: the actuation frequency f (Hz; the paper's "omega"), which sets the time unit
  and the averaging cycles;
- `gradient`: a constant field gradient dB_i/dx_j (3, 3), T/m (zero by default); the magnetic
  force is (m . grad) B (Eq 8);
- `heading_vector()`: the unit direction of swimming used for the mean speed;
- `reference_strength()`: a bound on |B| over the run, used to treat the magnetic alignment
  implicitly in the time step.
Subclass `AbstractField` for any other field.
"""

import abc
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
from jaxtyping import Array

from ._validate import check_range

# The coils' largest field, 70 mT: with `DEFAULT_MAGNETIC_MOMENT` the calibrated product m B0.
DEFAULT_FIELD_STRENGTH = 70e-3  # T


def to_array(x):
    return jnp.asarray(x)


def _zero_gradient():
    return jnp.zeros((3, 3))


class AbstractField(eqx.Module):
    """Base class of the actuation fields: subclass it (an equinox Module) and implement
    `__call__(t)`, the uniform field B (3,) in T at time t in s; give it a `frequency` (Hz)
    field, the period the simulator resolves. Optional: a `gradient` field (3, 3), T/m (none:
    zero), and `heading_vector()`, the unit swimming direction (default: the direction of
    the field's mean over a period)."""

    # Whether the field's motion repeats every period, so that a periodic state exists
    # (`PeriodicOrbit.for_field`).
    repeats: ClassVar[bool] = True
    # Whether the drive sets the head's orientation itself (a held robot's prescribed angle):
    # then no start of the orientation is forgotten, and the steady state's multiplier is
    # estimated over the rest of the state (`_steady.periodic.probed_components`).
    prescribes_orientation: ClassVar[bool] = False

    @abc.abstractmethod
    def __call__(self, t):
        raise NotImplementedError

    def check_duration(self, n_periods):
        """Raise a ValueError if a run of `n_periods` periods cannot resolve the field
        (concrete values; nothing to check for a field that repeats)."""

    def heading_vector(self):
        """Unit swimming direction: the direction of the field's mean over one period.

        A field whose mean vanishes (one rotating in a plane) has no such direction: override
        this method; until then the lab x axis is used.
        """
        t = jnp.arange(64) / (64 * self.frequency)
        mean = jnp.mean(jnp.stack([self(ti) for ti in t]), axis=0)
        norm = jnp.linalg.norm(mean)
        ok = norm > 1e-9 * jnp.max(jnp.abs(self(0.0)))
        return jnp.where(ok, mean / jnp.where(ok, norm, 1.0),
                         jnp.array([1.0, 0.0, 0.0], dtype=mean.dtype))

    def gradient_at(self, t):
        """The constant field gradient in force at time t (s), T/m, (3, 3): the field's
        `gradient`, zero for a field that declares none."""
        gradient = getattr(self, "gradient", None)
        return _zero_gradient() if gradient is None else gradient

    def reference_strength(self):
        return jnp.linalg.norm(self(0.0))

    def field_at(self, t, x):
        """B at time t (s) and lab position x (m): the uniform part plus the constant gradient."""
        return self(t) + self.gradient_at(t) @ x


class PlanarField(AbstractField):
    """Oscillating planar field (Fig 1b): B0 [cos(psi + beta0 cos 2 pi f t), sin(...), 0].

    The coil signals sin(Omega_z + (pi/4) cos(2 pi w t)) read as a field angle swinging by
    beta0 = pi/4 about the heading psi (SPEC 5).

    **Arguments:**
    - `frequency`: f, Hz. Default 1.0.
    - `strength`: B0, T. Default `DEFAULT_FIELD_STRENGTH` (calibrated with the moment).
    - `sweep`: beta0, rad, in (0, pi/2). Default pi/4.
    - `heading`: psi, rad, the mean field direction in the lab x-y plane. Default 0.
    - `gradient`: constant dB_i/dx_j, T/m, shape (3, 3). Default zero.
    """

    frequency: Array = eqx.field(default=1.0, converter=to_array)
    strength: Array = eqx.field(default=DEFAULT_FIELD_STRENGTH, converter=to_array)
    sweep: Array = eqx.field(default=jnp.pi / 4, converter=to_array)
    heading: Array = eqx.field(default=0.0, converter=to_array)
    gradient: Array = eqx.field(default_factory=_zero_gradient, converter=to_array)

    def __check_init__(self):
        check_range("PlanarField", "frequency", self.frequency, "Hz", 0.0)
        check_range("PlanarField", "strength", self.strength, "T", 0.0, lo_open=False)
        check_range("PlanarField", "sweep", self.sweep, "rad", 0.0, jnp.pi / 2, hi_open=True)
        check_range("PlanarField", "heading", self.heading, "rad")

    def __call__(self, t):
        angle = self.heading + self.sweep * jnp.cos(2 * jnp.pi * self.frequency * t)
        return self.strength * jnp.stack([jnp.cos(angle), jnp.sin(angle), jnp.zeros_like(angle)])

    def heading_vector(self):
        h = self.heading
        return jnp.stack([jnp.cos(h), jnp.sin(h), jnp.zeros_like(h)])

    def reference_strength(self):
        return self.strength


class HelicalField(AbstractField):
    """Conical field (Fig 1c): B0 [cos a, sin a cos 2 pi f t, sin a sin 2 pi f t].

    The field follows a cone of half-angle a about the lab x axis, the direction of motion.

    **Arguments:**
    - `frequency`: f, Hz. Default 1.0.
    - `strength`: B0, T. Default `DEFAULT_FIELD_STRENGTH` (calibrated with the moment).
    - `cone_angle`: a, rad, in (0, pi/2). Default pi/4.
    - `gradient`: constant dB_i/dx_j, T/m, shape (3, 3). Default zero.
    """

    frequency: Array = eqx.field(default=1.0, converter=to_array)
    strength: Array = eqx.field(default=DEFAULT_FIELD_STRENGTH, converter=to_array)
    cone_angle: Array = eqx.field(default=jnp.pi / 4, converter=to_array)
    gradient: Array = eqx.field(default_factory=_zero_gradient, converter=to_array)

    def __check_init__(self):
        check_range("HelicalField", "frequency", self.frequency, "Hz", 0.0)
        check_range("HelicalField", "strength", self.strength, "T", 0.0, lo_open=False)
        check_range("HelicalField", "cone_angle", self.cone_angle, "rad", 0.0, jnp.pi / 2,
                    hi_open=True)

    def __call__(self, t):
        phase = 2 * jnp.pi * self.frequency * t
        a = self.cone_angle
        return self.strength * jnp.stack(
            [jnp.cos(a) * jnp.ones_like(phase), jnp.sin(a) * jnp.cos(phase),
             jnp.sin(a) * jnp.sin(phase)]
        )

    def heading_vector(self):
        return jnp.array([1.0, 0.0, 0.0], dtype=jnp.result_type(self.strength))

    def reference_strength(self):
        return self.strength


class FourierPlanarField(AbstractField):
    """Planar field of any periodic sweep waveform (for designing the waveform):
    B0 [cos angle(t), sin angle(t), 0],
    angle = psi + sum_k a_k cos(2 pi k f t) + b_k sin(2 pi k f t).

    `PlanarField` is the case cosine = (beta0,), sine = ().

    **Arguments:**
    - `frequency`: f, Hz. Default 1.0.
    - `strength`: B0, T. Default `DEFAULT_FIELD_STRENGTH`.
    - `cosine`: a_k (k = 1..K), rad. Default (pi/4,).
    - `sine`: b_k (k = 1..K'), rad. Default ().
    - `heading`: psi, rad. Default 0.
    - `gradient`: constant dB_i/dx_j, T/m, shape (3, 3). Default zero.
    """

    frequency: Array = eqx.field(default=1.0, converter=to_array)
    strength: Array = eqx.field(default=DEFAULT_FIELD_STRENGTH, converter=to_array)
    cosine: Array = eqx.field(default_factory=lambda: jnp.array([jnp.pi / 4]), converter=to_array)
    sine: Array = eqx.field(default_factory=lambda: jnp.zeros(0), converter=to_array)
    heading: Array = eqx.field(default=0.0, converter=to_array)
    gradient: Array = eqx.field(default_factory=_zero_gradient, converter=to_array)

    def __check_init__(self):
        check_range("FourierPlanarField", "frequency", self.frequency, "Hz", 0.0)
        check_range("FourierPlanarField", "strength", self.strength, "T", 0.0, lo_open=False)
        check_range("FourierPlanarField", "heading", self.heading, "rad")
        for name in ("cosine", "sine"):
            if jnp.ndim(getattr(self, name)) != 1:
                raise ValueError(f"FourierPlanarField.{name} must be a 1-D array of Fourier "
                                 f"coefficients (rad), got shape {jnp.shape(getattr(self, name))}")

    def sweep_angle(self, t):
        """angle(t) - psi, rad."""
        phase = 2 * jnp.pi * self.frequency * t

        def series(coef, fn):
            k = jnp.arange(1, coef.shape[0] + 1, dtype=jnp.result_type(phase))
            return jnp.sum(coef * fn(k * phase))

        return series(self.cosine, jnp.cos) + series(self.sine, jnp.sin)

    def __call__(self, t):
        angle = self.heading + self.sweep_angle(t)
        return self.strength * jnp.stack([jnp.cos(angle), jnp.sin(angle), jnp.zeros_like(angle)])

    def heading_vector(self):
        h = self.heading
        return jnp.stack([jnp.cos(h), jnp.sin(h), jnp.zeros_like(h)])

    def reference_strength(self):
        return self.strength


class SwitchingField(AbstractField):
    """`first` before `switch_time`, `second` after (Fig 6's planar-to-helical switch).

    The period used for the time step and averaging is that of `first`.

    **Arguments:**
    - `first`, `second`: any fields.
    - `switch_time`: s.
    """

    first: AbstractField
    second: AbstractField
    switch_time: Array = eqx.field(converter=to_array)

    repeats: ClassVar[bool] = False  # and its periodic checks do not apply

    def check_duration(self, n_periods):
        """The field must switch within the run (a concrete check, before compiling)."""
        t_s, f = float(jnp.asarray(self.switch_time)), float(jnp.asarray(self.frequency))
        end = n_periods / f
        if not 0.0 < t_s < end:
            raise ValueError(f"SwitchingField.switch_time = {t_s:g} s is invalid: valid range "
                             f"is (0, {end:g}) s, the run's {n_periods} periods")

    def __check_init__(self):
        check_range("SwitchingField", "switch_time", self.switch_time, "s", 0.0, lo_open=False)

    @property
    def frequency(self):
        return self.first.frequency

    def __call__(self, t):
        return jnp.where(t < self.switch_time, self.first(t), self.second(t))

    def gradient_at(self, t):
        return jnp.where(t < self.switch_time, self.first.gradient_at(t),
                         self.second.gradient_at(t))

    def heading_vector(self):
        return self.first.heading_vector()

    def reference_strength(self):
        return jnp.maximum(self.first.reference_strength(), self.second.reference_strength())
