"""How long a run warms up before its averaged cycles: the physics' relaxation times
(`transient_cycles`, SPEC 1.9), the periodic-orbit engine's warm-up (`orbit_warmup`), and the
few transient lengths batches round up to (`TRANSIENT_BUCKETS`), so that they share compiled
programs."""

import bisect

import jax
import numpy as np

from .._hydrodynamics.resistance import head_resistance, rft_coefficients

TRANSIENT_BUCKETS = (4, 8, 12, 16, 24, 32, 48, 64, 96, 128, 192, 256, 320, 400)


def bucket_transient(n):
    """The smallest bucket >= n (n beyond the last bucket is returned as it is). The first
    bucket, 4 cycles, is a floor: two cycles (the least `transient_cycles` returns) leave
    ~0.4 % of the start-up in a short robot's speed."""
    i = bisect.bisect_left(TRANSIENT_BUCKETS, n)
    return TRANSIENT_BUCKETS[i] if i < len(TRANSIENT_BUCKETS) else int(n)


def transient_for(robot, fluid, field, config):
    """`config.n_transient`, or the physics' transient (concrete values) rounded to a bucket."""
    if config.n_transient is not None:
        return config.n_transient
    return config.steady_for(field).periods_before(robot, fluid, field, bucketed=True)


def transient_cycles(robot, fluid, field, decay=10.0, max_cycles=400):
    """Periods to simulate before averaging, from the slowest relaxation times (SPEC 1.9).

    - Magnetic alignment: tau_m = R_rot / (m |B|), R_rot the rotational drag of the robot held
      straight about its junction (head N_yz + D_yz a^2 plus tail C_n L^3 / 3): an upper bound,
      since a soft tail adds less.
    - Elastic relaxation of the first clamped-free mode: tau_e = C_n L^4 / (1.875^4 E I).
    Returns ceil(decay * max(tau_m, tau_e) * f) clipped to [2, max_cycles]. The first cycle's
    speed can be ~10x the periodic one, so decay = 10 brings the transient below ~5e-4 of it
    (measured: the default robot at 1 Pa s relaxes by a factor ~4 per cycle, tau ~ tau_e).
    Needs concrete (not traced) parameters.

    **Arguments:** `robot`, `fluid`, `field` (SI units); `decay`: relaxation times to
    simulate, -; `max_cycles`: the cap, periods. **Returns:** an int, periods of the field.
    """
    try:
        vals = jax.tree_util.tree_map(lambda x: float(np.asarray(x)), (
            robot.tail_length, robot.magnetic_moment, robot.bending_stiffness, field.frequency,
            field.reference_strength()))
    except (jax.errors.ConcretizationTypeError, jax.errors.TracerArrayConversionError,
            TypeError) as err:
        raise ValueError(
            "SimConfig.n_transient=None chooses the transient from concrete parameter values; "
            "inside jit/vmap pass SimConfig(n_transient=...) (e.g. the maximum of "
            "rsj.transient_cycles over your grid)") from err
    length, moment, ei, freq, b_ref = vals
    c_t, c_n = (float(np.asarray(c)) for c in rft_coefficients(robot, fluid))
    (_, d_yz), (_, n_yz) = head_resistance(robot, fluid)
    a = float(np.asarray(robot.head_semi_axes[0]))
    rot_drag = float(np.asarray(n_yz)) + float(np.asarray(d_yz)) * a**2 + c_n * length**3 / 3
    tau_m = rot_drag / max(moment * b_ref, 1e-300)
    tau_e = c_n * length**4 / (1.875**4 * ei)
    n = int(np.ceil(decay * max(tau_m, tau_e) * freq))
    return int(min(max(n, 2), max_cycles))


MIN_WARMUP = 4  # periods: the BDF start and the head's first swing into the field


def orbit_warmup(robot, fluid, field, orbit):
    """Warm-up periods of the periodic-orbit engine: `orbit.warmup`, or `orbit.warmup_decay`
    relaxation times (`transient_cycles`) rounded up to a transient bucket (concrete values)."""
    if orbit.warmup is not None:
        return orbit.warmup
    n = transient_cycles(robot, fluid, field, decay=orbit.warmup_decay)
    return bucket_transient(max(n, MIN_WARMUP))
