"""Diagnostics of SPEC 1.9: sperm number, the tail wave's amplitude and wavelength, Frenet frame."""

import jax.numpy as jnp

from ._hydrodynamics.resistance import rft_coefficients
from ._validate import check_range


def sperm_number(robot, fluid, frequency, mode="planar", convention="standard"):
    """Sperm number of the tail (SPEC 1.9).

    **Arguments:**
    - `robot`, `fluid`: the robot and the fluid.
    - `frequency`: actuation frequency f, Hz (array or float).
    - `mode`: "planar" or "helical" (only the paper's convention distinguishes them).
    - `convention`: "standard", Sp = L (C_n 2 pi f / (E I))^(1/4); or "paper", the printed
      Sp = L (8 f C_n / (r^4 E))^(1/4), with G = E / (2(1+nu)) instead of E for helical waves.

    **Returns:** Sp, dimensionless, the shape of `frequency`.
    """
    if mode not in ("planar", "helical"):
        raise ValueError(f"sperm_number: mode must be 'planar' or 'helical', got {mode!r}")
    if convention not in ("standard", "paper"):
        raise ValueError("sperm_number: convention must be 'standard' or 'paper', got "
                         f"{convention!r}")
    check_range("sperm_number", "frequency", frequency, "Hz", 0.0)
    frequency = jnp.asarray(frequency)
    _, c_n = rft_coefficients(robot, fluid)
    if convention == "standard":
        return robot.tail_length * (c_n * 2 * jnp.pi * frequency / robot.bending_stiffness) ** 0.25
    modulus = robot.youngs_modulus if mode == "planar" else robot.shear_modulus
    return robot.tail_length * (8 * frequency * c_n / (robot.tail_radius**4 * modulus)) ** 0.25


def first_harmonic(signal, n_per_cycle):
    """Complex first-harmonic amplitude of `signal` (T, ...) sampled n_per_cycle per period
    over whole periods: signal ~ Re(A exp(2 pi i t / period))."""
    n = signal.shape[0]
    # In the signal's precision: float32 inputs in a float64 session stay complex64.
    phase = 2 * jnp.pi * jnp.arange(n, dtype=signal.dtype) / n_per_cycle
    basis = jnp.exp(-1j * phase)
    return 2.0 * jnp.tensordot(basis, signal, axes=(0, 0)) / n


def wave_fit(lateral, arclength, n_per_cycle):
    """Amplitude and wavelength of the travelling wave in `lateral` (T, N, 2) displacements
    (perpendicular to the swimming direction) at material points of `arclength` (N,).

    The first temporal harmonic A(q) (complex, per lateral axis) gives the envelope
    max_t |Re(A e^{i w t})| (the amplitude is its value at the tip) and the phase; the wave
    number is the slope of a least-squares line through the unwrapped phase along the tail,
    taken from the dominant lateral axis (for a helix both axes give the same).
    Returns (amplitude, wavelength) in the units of the inputs.
    """
    a = first_harmonic(lateral, n_per_cycle)  # (N, 2) complex
    wt = jnp.linspace(0, 2 * jnp.pi, 65, dtype=lateral.dtype)[:-1]
    env = jnp.abs(jnp.real(a[None, :, :] * jnp.exp(1j * wt)[:, None, None]))
    envelope = jnp.max(jnp.linalg.norm(env, axis=-1), axis=0)
    axis = jnp.argmax(jnp.sum(jnp.abs(a) ** 2, axis=0))
    phase = jnp.unwrap(jnp.angle(a[:, axis]))
    s = arclength
    w = jnp.abs(a[:, axis]) ** 2  # weight by the local amplitude squared
    sm = jnp.sum(w * s) / jnp.sum(w)
    pm = jnp.sum(w * phase) / jnp.sum(w)
    slope = jnp.sum(w * (s - sm) * (phase - pm)) / jnp.sum(w * (s - sm) ** 2)
    wavelength = 2 * jnp.pi / jnp.abs(slope)
    return envelope[-1], wavelength


def frenet_frame(points):
    """Frenet-Serret frame (t, n, b) (Eq 2) of a curve `points` (N, 3), any length unit, for
    plots: three (N, 3) arrays of unit vectors (dimensionless).

    Uses central differences; where the curvature vanishes the normal is undefined and is
    returned as NaN (the dynamics never uses it: SPEC 1.3).
    """
    d = jnp.gradient(points, axis=0)
    t = d / jnp.linalg.norm(d, axis=1, keepdims=True)
    dt = jnp.gradient(t, axis=0)
    norm = jnp.linalg.norm(dt, axis=1, keepdims=True)
    n = jnp.where(norm > 1e-12 * jnp.max(norm), dt / jnp.where(norm > 0, norm, 1.0), jnp.nan)
    b = jnp.cross(t, n)
    return t, n, b
