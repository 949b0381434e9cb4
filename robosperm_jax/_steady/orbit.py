"""`PeriodicOrbit`: reach the periodic state by solving for it (the engine is
`_steady.periodic`), and its warm-up."""

import dataclasses
from typing import ClassVar

import equinox as eqx
import jax
import jax.numpy as jnp

from .. import _accuracy
from .._integrate import deflection_monitor, scan_steps
from .._status import RUNAWAY_DEFLECTION
from . import periodic as _periodic
from .base import AbstractSteadyState, no_monitor
from .periodic import (
    FLOAT32_ACCEPT,
    FLOAT32_FLOOR,
    FLOAT32_MAX_ERROR,
    MAX_ERROR,
    MIN_COARSE_STEPS,
    MULTIPLIER_STEPS,
)
from .relaxation import orbit_warmup
from .transient import Transient

# s: the longest relaxation time of an orbit that counts as the robot's state
# (`PeriodicOrbit.max_relaxation`): about a minute, the time a swimming robot is observed for
# (at the paper's 5-20 um/s it crosses a 1 mm field of view in one to three minutes).
MAX_RELAXATION = 60.0


class PeriodicOrbit(AbstractSteadyState):
    """Reach the periodic state by solving for it (the default; see `_steady.periodic`).

    **Arguments:**
    - `warmup`: periods integrated from rest before the solve, to let the nonlinear start-up
      (the BDF start, the head's swing into the field, the tail's first bending) die out,
      since Anderson's extrapolation is only reliable near the orbit. None (default): from
      the physics, `warmup_decay` times the slowest relaxation time (`transient_cycles`
      with decay = `warmup_decay`), at least 4 periods, rounded up to a bucket of
      `_steady.relaxation.TRANSIENT_BUCKETS` so that batches share their scan lengths.
    - `warmup_decay`: relaxation times of warm-up, -. Default 0.5: measured at the hardest
      points of the 512-point benchmark grid (10 Pa s, 6 and 8 Hz, both modes), warm-up +
      solve periods are 42-54 at 0.5 and 62-84 at 1; at 0.25 the planar solves are shorter
      (34-43) but the helical ones fail within 60 iterations (and at 5 Pa s, 8 Hz).
      A tethered run (`tethered`) warms up for one relaxation time instead
      (`_tethered.WARMUP_DECAY`, measured there).
    - `tol`: the fixed point's residual max |Phi(z) - z| in scaled units (tail lengths,
      radians; the BDF increments count unscaled, since they are slaved to the shape) at
      which it counts as converged. Default 1e-8 in float64; float32 uses max(tol, 3e-4),
      its rounding floor (the step's solve leaves ~1e-4 of noise in the shape), for the
      solve, and max(tol, 1e-3) for the reported period's own residual (`acceptance`).
      Where the alignment is slow a residual that large can leave the state far from the
      orbit: at the SPEC box's stiff, long tail in 20 Pa s at 100 Hz float32 reports ok where
      float64 does not converge. Use float64 there, or `error_check` (which flags it, and
      passes float32's slowly aligning points, within 1 % of float64).
    - `max_iterations`: periods of Anderson iteration before the status says `not_converged`.
      Default 60.
    - `coarse`: the warm-up and a first solve run at 1 / `coarse` of the steps per cycle
      (`coarse_start`), and the solve at the configured resolution starts from that coarser
      scheme's orbit, so that the warm-up and most of the alignment cost a quarter (at the
      default 4). Only from rest, where the coarser scheme keeps at least
      `MIN_COARSE_STEPS` steps per cycle and the factor divides the steps; 1 turns it off.
      The reported orbit is the configured scheme's either way: the coarse stage only
      chooses its start (where it ends non-finite, the solve starts from rest). A run that
      diverges there is `diverged`, its failure time after the warm-up's periods (a failure
      at a moment of time is a `Transient` run's to locate).
    - `coarse_tol`: the coarse solve's residual (scaled units), at least `tolerance`.
      Default 1e-5: the coarse orbit is only a start, and is itself O(dt^2) from the fine one.
    - `memory`: Anderson's history length. Default 6.
    - `gmres_tol`, `gmres_restart`, `gmres_maxiter`: the implicit gradient's Krylov solve
      (relative tolerance, Krylov size, restarts). Defaults 1e-8, 20, 3.
    - `store_period`: how the implicit gradient applies the period's linearisation at each
      Krylov step. True (default): linearised once, each step's matrix products and solve
      factorisation stored (`_integrate.STORED_STEP_POLICY`; memory ~ steps x those, several
      times the forward pass's at the default resolution, `benchmarks/bench_gradient.py`; a
      vmapped gradient multiplies it by the batch). False: rematerialised (`jax.checkpoint`, as the
      transient's gradient), memory ~2 sqrt(steps) states, at the cost of recomputing the
      period at every Krylov step. The two give the same gradient (`tests/test_periodic.py`).
    - `fallback`: settle a concrete run that does not converge by a long transient and a
      second solve from its end (`_simulate.asynchronous_fallback`: ok, or
      `Status.asynchronous` for a motion that is not period-T; a tethered run's,
      `_tethered._settled`, has no asynchronous verdict). Default True; False leaves
      such a run `not_converged` at the cost of the engine alone.
    - `error_check`: bound the orbit's error by its residual times the period map's
      amplification (module docstring; `Result.orbit_error`, in the residual's scaled units),
      at the cost of a linearised period and `ARNOLDI_STEPS` (24) tangent passes. Default False
      (`orbit_error` is then NaN).
    - `max_error`: with `error_check`, the largest bound at which the orbit counts as found
      (scaled units); above it the run is `Status.inaccurate`. Default None: 2e-2 in
      float64, 1.0 in float32 (`FLOAT32_MAX_ERROR`: it passes float32's slowly aligning
      points, within 1 % of float64, and flags the stiff-fast corner, where float32 is
      not near the periodic state); `inf` reports the bound without judging it.
    - `multiplier_steps`: Arnoldi steps of the estimate of the period map's slowest
      multiplier at the orbit (`_steady.periodic.anderson`'s probes,
      `Result.stats.orbit.multiplier` and `.relaxation`), each a tangent pass through one
      period. Default `MULTIPLIER_STEPS` (8); 0 turns the estimate off, and with it the two
      statuses it decides: `Status.unstable` (modulus >= 1: no run reaches the orbit) and
      `Status.slow_relaxation`. float64 only (in float32 the multiplier is NaN: the period
      map's rounding is above what the probes' differences resolve).
    - `max_relaxation`: s, the longest relaxation time (`relaxation` periods times the
      period) at which the orbit counts as the robot's state; above it the run is
      `Status.slow_relaxation` (usable: the numbers are the eventual state). Default
      `MAX_RELAXATION`, 60 s, about the time a swimming robot is observed for; `inf` turns
      the flag off.
    """

    warmup: int | None = eqx.field(default=None, static=True)
    warmup_decay: float = eqx.field(default=0.5, static=True)
    tol: float = eqx.field(default=1e-8, static=True)
    max_iterations: int = eqx.field(default=60, static=True)
    coarse: int = eqx.field(default=4, static=True)
    coarse_tol: float = eqx.field(default=1e-5, static=True)
    memory: int = eqx.field(default=6, static=True)
    gmres_tol: float = eqx.field(default=1e-8, static=True)
    gmres_restart: int = eqx.field(default=20, static=True)
    gmres_maxiter: int = eqx.field(default=3, static=True)
    store_period: bool = eqx.field(default=True, static=True)
    fallback: bool = eqx.field(default=True, static=True)
    error_check: bool = eqx.field(default=False, static=True)
    max_error: float | None = eqx.field(default=None, static=True)
    multiplier_steps: int = eqx.field(default=MULTIPLIER_STEPS, static=True)
    max_relaxation: float = eqx.field(default=MAX_RELAXATION, static=True)

    continuable: ClassVar[bool] = True
    default_cycles: ClassVar[int] = 1

    def for_field(self, field):
        # A field whose motion does not repeat (`AbstractField.repeats`) has no orbit.
        return self if field.repeats else Transient()

    def periods_before(self, robot, fluid, field, bucketed=False):
        return orbit_warmup(robot, fluid, field, self)  # always a bucket

    def compiled_transient(self, n_transient):
        return None, jnp.asarray(n_transient, jnp.int32)

    def for_program(self):
        default = PeriodicOrbit.__dataclass_fields__
        return dataclasses.replace(self, warmup=None,
                                   warmup_decay=default["warmup_decay"].default)

    def tolerance(self, dtype):
        """The residual at which the solve stops (`tol`, at least the float32 floor)."""
        return max(self.tol, FLOAT32_FLOOR) if jnp.dtype(dtype) == jnp.float32 else self.tol

    def coarse_steps(self, steps):
        """Steps per cycle of the coarse stage at `steps` (`coarse`), or None where it has
        none: `coarse` <= 1, not a divisor of `steps`, or fewer than `MIN_COARSE_STEPS`
        steps left."""
        if self.coarse <= 1 or steps % self.coarse or steps // self.coarse < MIN_COARSE_STEPS:
            return None
        return steps // self.coarse

    def error_limit(self, dtype):
        """The largest orbit error bound that counts as found (`max_error`; its default
        `MAX_ERROR`, in float32 `FLOAT32_MAX_ERROR`)."""
        if self.max_error is not None:
            return self.max_error
        return FLOAT32_MAX_ERROR if jnp.dtype(dtype) == jnp.float32 else MAX_ERROR

    def acceptance(self, dtype):
        """The residual at which the reported period counts as converged: `tolerance`, and
        in float32 at least `FLOAT32_ACCEPT`. That period is integrated again from the solved
        state by another part of the compiled program, and in float32 its rounding differs
        from the solve's by as much as the floor itself."""
        if jnp.dtype(dtype) == jnp.float32:
            return max(self.tol, FLOAT32_ACCEPT)
        return self.tol

    def reach(self, step, state, config, n_transient, field, make_step=None, theta=None,
              start=None):
        """The warm-up from rest (or the continued `start`), the coarse stage, the orbit's
        solve and its averaged cycles (`AbstractSteadyState.reach`)."""
        inner = config.steps_per_cycle // config.shapes_per_cycle
        steps, shapes = config.steps_per_cycle, config.shapes_per_cycle
        monitor = no_monitor(state)
        plain = 0
        if start is not None:
            state = jax.tree_util.tree_map(lambda a, b: jnp.asarray(a, b.dtype), start, state)
        elif not (isinstance(n_transient, int) and n_transient == 0):
            # The warm-up only starts the solve (its end is not differentiated): its step is built
            # from the parameters without their derivatives.
            fixed = jax.tree_util.tree_map(jax.lax.stop_gradient, theta)
            coarse = self.coarse_steps(steps)
            if coarse is None:
                state, monitor = warm_up(make_step(fixed), state, n_transient, shapes, inner)
            else:
                # No warm-up monitor: a coarse stage that runs away is not the run's failure;
                # the reported period's own checks judge the run (`status_checks`).
                state, plain = coarse_start(make_step, fixed, state, config, coarse,
                                            n_transient)
        # The first reported period comes with the solve, from the linearisation its implicit
        # gradient makes anyway (`_steady.periodic.solve_orbit`); any further ones are integrated
        # on.
        start, saved, sol, rot_ref = _periodic.solve_orbit(make_step, theta, state, steps, shapes,
                                                           self, plain,
                                                           field.prescribes_orientation)
        more = config.averaged_cycles(field) - 1
        if more > 0:
            # Step indices from a period on: every step is full order, the field's phase from 0.
            end = jax.tree_util.tree_map(lambda a: a[-1], saved)
            _, later = scan_steps(step, end, 2 * steps, more * shapes, inner, save=True)
            saved = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a, b]), saved, later)
        saved = jax.tree_util.tree_map(lambda a, b: jnp.concatenate([a[None], b]), start, saved)
        stop = jax.lax.stop_gradient
        end = jax.tree_util.tree_map(lambda a: stop(a[shapes]), saved)
        canon, roll = _periodic.canonical(end, stop(rot_ref))
        z0 = _periodic.pack(stop(start), stop(rot_ref), steps)
        weights = _periodic.residual_weights(start.phi.size, steps, z0.dtype)
        f = weights * (_periodic.pack(canon, stop(rot_ref), steps) - z0)
        residual = jnp.max(jnp.abs(f))
        tol = self.acceptance(state.x.dtype)
        # A field gradient makes the forces depend on the position: the motion does not repeat.
        gradient_free = jnp.all(jnp.asarray(getattr(field, "gradient", 0.0)) == 0)
        # Judged on the residual of the start of the cycles actually reported.
        converged = (residual <= tol) & gradient_free
        # The orbit's error bound (`_steady.periodic`): the amplification times the residual's
        # 2-norm,
        # at least the tolerance (in float32 its floor); NaN and not judged unless `error_check`.
        if self.error_check:
            error = jnp.maximum(jnp.linalg.norm(f), self.tolerance(z0.dtype)) * sol.amplification
            precise = error <= self.error_limit(z0.dtype)
        else:
            error, precise = jnp.asarray(jnp.nan, z0.dtype), jnp.asarray(True)
        return monitor, saved, {"residual": residual, "iterations": sol.iterations,
                                "converged": converged, "error": error, "precise": precise,
                                "roll": roll, "multiplier": sol.multiplier,
                                "max_relaxation": self.max_relaxation}

    def for_companion(self):
        # The companions' orbits are not error-checked: they differ from the run only in
        # resolution, so they share its period map's slow mode and its amplification, which
        # the run's own check has judged (`_accuracy.companions`).
        return dataclasses.replace(self, error_check=False)


def warm_up(step, state, n_periods, shapes, inner):
    """`n_periods` periods from `state` in blocks of `inner` steps, `shapes` blocks a period:
    the engine's warm-up. `n_periods` may be traced, so that one compiled program serves every
    warm-up length (a loop, not a scan: `step` must carry no derivatives, the warm-up is not
    differentiated). Returns the end state and the deflection monitor's verdict, (values (1,),
    block numbers (1,)): the first block whose `deflection_monitor` ran away (value inf), or
    0 at block 1 if none did (the checks of `status_checks`)."""

    def block(i, carry):
        st, first = carry
        st, _ = jax.lax.scan(lambda c, k: (step(c, k), None), st, i * inner + jnp.arange(inner))
        bad = ~(deflection_monitor(st) <= RUNAWAY_DEFLECTION)  # NaN counts as runaway
        return st, jnp.where((first < 0) & bad, i, first)

    n_blocks = jnp.asarray(n_periods, jnp.int32) * shapes
    state, first = jax.lax.fori_loop(0, n_blocks, block, (state, jnp.asarray(-1, jnp.int32)))
    ran_away = first >= 0
    values = jnp.where(ran_away, jnp.inf, 0.0).astype(state.x.dtype)[None]
    return state, (values, jnp.where(ran_away, first + 1, 1)[None])


def coarse_start(make_coarse, theta, rest, config, coarse, n_transient):
    """The engine's start from rest with `PeriodicOrbit.coarse`: the warm-up and a first
    solve at `coarse` steps per cycle (`_steady.periodic.coarse_orbit`), carried to `config`'s steps
    (`_accuracy.regrid`). Returns (that start, the periods of plain iteration the solve at
    `config`'s steps is to begin with: 0, or where the coarse stage ended non-finite
    `n_transient` from `rest`, the warm-up it would have had without it, inside its solve).
    `benchmarks/bench_orbit.py` counts the periods with and without the stage."""
    ccfg = _accuracy.at_resolution(config, config.n_nodes, coarse)
    shapes = ccfg.shapes_per_cycle
    cstate, finite = _periodic.coarse_orbit(make_coarse(theta, ccfg),
                                            _accuracy.regrid(rest, config, ccfg), coarse,
                                            shapes, config.steady_state, n_transient)

    def pick(a, b):
        return jnp.where(finite, a, b)

    state = jax.tree_util.tree_map(pick, _accuracy.regrid(cstate, ccfg, config), rest)
    return state, jnp.where(finite, 0, jnp.asarray(n_transient, jnp.int32))
