"""Calibration: weighted least-squares fit of unknown parameters to measured speeds.

The paper does not give the magnetic moment m or the field strength B0; in a uniform field only
the product m B0 enters the dynamics (SPEC 1.1), so the fit varies m at the field's B0 and
reports m B0. Other parameters may be freed: the sweep and cone angles (the paper's coil signals
give beta0 = pi/4; the cone angle is not printed) and the tail modulus, with a Gaussian prior
from the indentation measurement, 0.58 +/- 0.05 GPa.

Each free parameter x is fitted in an unconstrained coordinate u: a logit of log x between
bounds (the moment: m B0 at most `MAGNETIC_MOMENT_BOUND` x `COIL_MAX_FIELD`, what saturated
particles in the strongest field the coils make could give), a logit for angles in (0, pi/2),
log x otherwise. A parameter that ends at its bound is reported as such and held there for
the covariance of the others. Levenberg-Marquardt on the weighted residuals
(U_model - U_measured) / sigma, with the Jacobian by forward-mode differentiation through the
simulation; the covariance is the Gauss-Newton one, (J^T J)^-1 in the physical parameters.
"""

import dataclasses
import functools
import os
import pickle
from collections.abc import Callable, Sequence

import jax
import jax.numpy as jnp
import numpy as np

from .. import _accuracy
from .._driver import control
from .._fields import HelicalField, PlanarField
from .._io import atomic_write
from .._params import COIL_MAX_FIELD, MAGNETIC_MOMENT_BOUND, Fluid, Robot, SimConfig
from .._simulate import FreeSwimmer, plain_run
from .._status import Status
from .._steady.relaxation import transient_for
from .design import apply_design, fingerprint
from .least_squares import Fit, levenberg_marquardt

# Parameter -> (where it lives, unconstrained coordinate).
CALIBRATION_PARAMETERS = {
    "magnetic_moment": ("robot", "log"),
    "youngs_modulus": ("robot", "log"),
    "tail_radius": ("robot", "log"),
    "sweep": ("planar", "angle"),
    "cone_angle": ("helical", "angle"),
}
AT_BOUND = 6.0  # |u| beyond which a bounded parameter is within 0.25 % of its range's end
# Indentation modulus of the tail (paper, Experimental section): 0.58 +/- 0.05 GPa.
MODULUS_PRIOR = (0.58e9, 0.05e9)


@dataclasses.dataclass(frozen=True)
class SpeedMeasurement:
    """One measured mean speed (SI units): mode 'planar' or 'helical'."""

    mode: str
    viscosity: float  # Pa s
    frequency: float  # Hz
    speed: float  # m/s
    uncertainty: float  # m/s, one standard deviation


@dataclasses.dataclass(frozen=True)
class CalibrationResult:
    """The fit of `calibrate`: parameters in SI units, speeds in m/s, residuals in units of
    the measurements' uncertainties (see the fields)."""

    values: dict  # fitted parameters, SI
    std: dict  # their standard deviations (Gauss-Newton)
    covariance: np.ndarray  # in the order of `names` (NaN rows for those at a bound)
    names: tuple
    at_bound: tuple  # names of parameters that ended at a bound (held fixed for `covariance`)
    predictions: np.ndarray  # model speeds at the measurements, m/s
    residuals: np.ndarray  # (model - measured) / uncertainty, one per measurement
    prior_residuals: dict  # (value - prior mean) / prior std
    chi2: float  # sum of squares of all residuals (measurements and priors)
    n_transient: tuple  # transient cycles per measurement (with the engine: of its first run)
    history: list  # (step, chi2, values) per accepted step
    status: tuple  # `Status` name of the simulation at each measurement (all 'ok' when fitted)
    speed_error: np.ndarray | None = None  # error bound of each prediction, m/s (error control)
    resolution: tuple = ()  # (n_nodes, steps_per_cycle) the fit ended at


def _coordinate(kind, bounds):
    """(x(u), u(x)) of one parameter: 'log', 'angle' (0, pi/2) or 'log' within `bounds`."""
    if kind == "angle":
        lo, hi, log = 0.0, np.pi / 2, False
    elif bounds is not None:
        (lo, hi), log = np.log(bounds), True
    else:
        return jnp.exp, np.log
    span = hi - lo

    def to_x(u):
        y = lo + span * jax.nn.sigmoid(u)
        return jnp.exp(y) if log else y

    def to_u(x):  # a start on (or beyond) a bound moves 2 % of the range inside
        s = np.clip(((np.log(x) if log else x) - lo) / span, 0.02, 0.98)
        return np.log(s) - np.log1p(-s)

    return to_x, to_u


def model_speed(robot, planar, helical, m: SpeedMeasurement, config, n_transient):
    """The simulated mean speed (m/s) and its `Status` at the conditions of measurement `m`
    (traceable)."""
    out = _speed_at(robot, planar, helical, m.mode, m.viscosity, m.frequency, config,
                    n_transient)
    return out.speed, out.status


def _speed_at(robot, planar, helical, mode, viscosity, frequency, config, n_transient,
              start=None):
    """The `Outcome` of `model_speed` in `mode` ('planar' or 'helical') at `viscosity` and
    `frequency`, started from `start` (an orbit state, continuation) when given."""
    fluid = Fluid(viscosity=viscosity)
    if mode == "planar":
        field = apply_design(robot, planar, {"frequency": frequency})[1]
    elif mode == "helical":
        field = apply_design(robot, helical, {"frequency": frequency})[1]
    else:
        raise ValueError(f"measurement mode must be 'planar' or 'helical', got {mode!r}")
    return plain_run(robot, fluid, field, config, n_transient, full=False, start=start)


def _split(values):
    """{name: value} -> {'robot': {...}, 'planar': {...}, 'helical': {...}}."""
    parts = {"robot": {}, "planar": {}, "helical": {}}
    for name, v in values.items():
        parts[CALIBRATION_PARAMETERS[name][0]][name] = v
    return parts


@dataclasses.dataclass(frozen=True)
class _Problem:
    """The static part of a fit, the key its compiled programs are shared on: the free
    parameters and their coordinates, the measurements' conditions (not their speeds and
    uncertainties, which are arguments), the priors and the resolution. Fits that differ only
    in data, starting values or what is held fixed reuse one compile."""

    free: tuple  # names
    coords: tuple  # (kind, bounds or None) per free parameter
    conditions: tuple  # (mode, viscosity, frequency) per measurement
    types: tuple  # the types of those values (1 and 1.0 are equal keys, but not equal arrays)
    priors: tuple  # (name, mean, std) of the priors on free parameters, in `priors`' order
    config: SimConfig


def _build(uv, robot, planar, helical, problem):
    """(values, robot, planar, helical) at the unconstrained coordinates `uv`."""
    values = {n: _coordinate(*c)[0](uv[i])
              for i, (n, c) in enumerate(zip(problem.free, problem.coords, strict=True))}
    parts = _split(values)
    r = apply_design(robot, planar, parts["robot"])[0]
    p = apply_design(r, planar, parts["planar"])[1]
    h = apply_design(r, helical, parts["helical"])[1]
    return values, r, p, h


def _residual_and_status_impl(uv, robot, planar, helical, target, sigma, starts, problem,
                              n_tr):
    """(residuals, statuses, orbit states) at `uv`; each measurement starts from its entry of
    `starts` (continuation, with `n_tr` zeros) or, with `starts` None, from rest after its
    transient."""
    values, r, p, h = _build(uv, robot, planar, helical, problem)
    starts = (None,) * len(n_tr) if starts is None else starts
    out = [_speed_at(r, p, h, *c, problem.config, n, st)
           for c, n, st in zip(problem.conditions, n_tr, starts, strict=True)]
    status = jnp.stack([o.status for o in out])
    # A point that is not `ok` (outside the model, diverged) has no residual: NaN, which
    # the Levenberg-Marquardt step rejects like a rise of chi^2.
    speeds = jnp.where(status == Status.ok, jnp.stack([o.speed for o in out]), jnp.nan)
    prior = [(values[n] - mu) / sd for n, mu, sd in problem.priors]
    res = jnp.concatenate([(speeds - target) / sigma, jnp.asarray(prior).reshape(-1)])
    return res, status, tuple(o.orbit_state for o in out)


# Compiled once per static problem (`_Problem`, the transients `n_tr`) and reused by every
# call of `calibrate` with it (a resumed fit, a refit to other data or from another start).
# One program gives the residuals, the statuses and the orbits; the Jacobian is forward mode
# (the orbits' starts are constants: the implicit gradient does not depend on them).
_residual_and_status = jax.jit(_residual_and_status_impl, static_argnames=("problem", "n_tr"))


@functools.partial(jax.jit, static_argnames=("problem", "n_tr"))
def _residual_jacobian(uv, robot, planar, helical, target, sigma, starts, problem, n_tr):
    return jax.jacfwd(lambda u: _residual_and_status_impl(
        u, robot, planar, helical, target, sigma, starts, problem, n_tr)[0])(uv)


def calibrate(
    measurements: Sequence[SpeedMeasurement],
    robot: Robot | None = None,
    planar: PlanarField | None = None,
    helical: HelicalField | None = None,
    config: SimConfig | None = None,
    *,
    free: Sequence[str] = ("magnetic_moment",),
    priors: dict | None = None,
    bounds: dict | None = None,
    max_steps: int = 40,
    tol: float = 1e-5,
    callback: Callable[[int, float, dict], None] | None = None,
    checkpoint: str | os.PathLike | None = None,
) -> CalibrationResult:
    """Fit the `free` parameters (names of `CALIBRATION_PARAMETERS`) to `measurements`.

    **Arguments:**
    - `robot`, `planar`, `helical`: the starting values and everything held fixed; each
      measurement runs `planar` or `helical` at its frequency in a `Fluid(viscosity=...)`.
    - `config`: resolution; its `n_transient=None` picks each measurement's transient from
      `transient_cycles` (rounded up to a bucket). With the periodic-orbit engine (the
      default) that is the warm-up of each measurement's first run only: every later
      evaluation (the Levenberg-Marquardt trials, the Jacobian, the error control) starts
      from the orbits of the fit's current iterate (continuation). With `Transient()` the
      transients are chosen again at the solution, refitting until they no longer grow.
    - `priors`: {name: (mean, std)} Gaussian priors, added as residuals
      (default: `MODULUS_PRIOR` on youngs_modulus when it is free).
    - `bounds`: {name: (lo, hi)} for positive parameters (default: the physical bound on the
      magnetic moment at the fields' B0). Angles are always within (0, pi/2).
    - `max_steps`, `tol`: Levenberg-Marquardt iterations, and the relative decrease of chi^2
      below which it stops.
    - `callback(step, chi2, values)` after each accepted step.
    - `checkpoint`: a file the fit's state is written to (atomically) after every accepted
      step; a fit started again with the same arguments resumes from it and ends where an
      uninterrupted one ends.

    Error control (`SimConfig.accuracy`, default "auto"): at the fitted values each
    measurement's predicted speed is error-controlled as in `simulate`. Where one needs a
    finer resolution, the fit goes on from where it stands at the finest resolution any
    measurement needs (one resolution for all, so that one program serves the fit), until
    every prediction is within the target there. `CalibrationResult.speed_error` holds the
    bounds and `resolution` the resolution; a prediction that cannot meet the target has
    status 'inaccurate'.
    """
    robot = Robot() if robot is None else robot
    planar = PlanarField() if planar is None else planar
    helical = HelicalField() if helical is None else helical
    config = SimConfig() if config is None else config
    free = tuple(free)
    for name in free:
        if name not in CALIBRATION_PARAMETERS:
            raise ValueError(f"cannot calibrate {name!r}; choose from "
                             f"{tuple(CALIBRATION_PARAMETERS)}")
    if priors is None:
        priors = {"youngs_modulus": MODULUS_PRIOR} if "youngs_modulus" in free else {}
    if bounds is None:
        b0 = float(jnp.maximum(planar.strength, helical.strength))
        bounds = {"magnetic_moment": (1e-14, MAGNETIC_MOMENT_BOUND * COIL_MAX_FIELD / b0)}
    task = _Calibration(list(measurements), robot, planar, helical, config, free, priors,
                        bounds)
    key = fingerprint(robot, planar, helical, config, task.meas, free, priors, bounds,
                       max_steps, tol)
    task.resume(checkpoint, key)
    task.start()
    task.fit_rounds(max_steps, tol, callback, lambda f: _save(checkpoint, key, f))
    return task.result()


class _Calibration:
    """One fit: the problem (`_Problem`), its state (`Fit`, checkpointed), the residual and
    its Jacobian at the fit's resolution and orbits, the rounds of Levenberg-Marquardt and
    error control (`fit_rounds`), and the result with its covariance (`result`)."""

    def __init__(self, meas, robot, planar, helical, config, free, priors, bounds):
        self.meas, self.config, self.free, self.priors, self.bounds = (
            meas, config, free, priors, bounds)
        self.owners = (robot, planar, helical)
        coord_keys = tuple((CALIBRATION_PARAMETERS[n][1],
                            None if bounds.get(n) is None else tuple(float(b) for b in bounds[n]))
                           for n in free)
        self.coords = [_coordinate(*c) for c in coord_keys]
        owners = {"robot": robot, "planar": planar, "helical": helical}
        x0 = [float(getattr(owners[CALIBRATION_PARAMETERS[n][0]], n)) for n in free]
        u = np.array([c[1](x) for c, x in zip(self.coords, x0, strict=True)])
        self.target = jnp.array([m.speed for m in meas])
        self.sigma = jnp.array([m.uncertainty for m in meas])
        self.problem = _Problem(
            free=free, coords=coord_keys,
            conditions=tuple((m.mode, m.viscosity, m.frequency) for m in meas),
            types=tuple((type(m.viscosity), type(m.frequency)) for m in meas),
            priors=tuple((n, float(mu), float(sd)) for n, (mu, sd) in priors.items()
                         if n in free),
            config=config)
        self.data = (robot, planar, helical, self.target, self.sigma)
        self.plain = dataclasses.replace(config, accuracy=None)
        # With the periodic-orbit engine every evaluation after the first starts from the
        # orbits of the fit's current iterate (continuation); the transient reference starts
        # from rest.
        self.orbits = all(config.steady_for(f).continuable for f in (planar, helical))
        self.controlled = all(config.error_controlled(f) for f in (planar, helical))
        self.fit = Fit(u=u, n_tr=None, lam=1e-2, steps=0, history=[], finished=False,
                        resolution=(config.n_nodes, config.steps_per_cycle))

    def resume(self, checkpoint, key):
        """The fit saved in `checkpoint` by the same fit (fingerprint `key`), if any."""
        if checkpoint is None or not os.path.exists(checkpoint):
            return
        try:
            with open(checkpoint, "rb") as fh:
                saved = pickle.load(fh)
        except (AttributeError, ImportError, pickle.UnpicklingError, EOFError):
            return  # written by another version of the package: the fit starts afresh
        if saved["fingerprint"] == key:
            fit = self.fit = saved["fit"]
            fit.resolution = getattr(fit, "resolution", None) or (self.config.n_nodes,
                                                                  self.config.steps_per_cycle)

    def build(self, uv):
        return _build(uv, *self.owners, self.problem)

    def transients(self, uv):
        _, r, p, h = self.build(jnp.asarray(uv))
        return tuple(transient_for(r, Fluid(viscosity=m.viscosity), apply_design(
            r, p if m.mode == "planar" else h, {"frequency": m.frequency})[1], self.config)
            for m in self.meas)

    def at(self):
        """The problem at the fit's current resolution."""
        return dataclasses.replace(self.problem, config=_accuracy.at_resolution(
            self.plain, *self.fit.resolution))

    def n_tr_now(self):
        """The transients the residual program runs: none from the fit's orbits."""
        fit = self.fit
        return (0,) * len(self.meas) if fit.starts is not None else fit.n_tr

    def fun(self, uv):
        """(residuals, statuses, orbit states or None) at `uv`."""
        res, codes, states = _residual_and_status(jnp.asarray(uv), *self.data, self.fit.starts,
                                                  self.at(), self.n_tr_now())
        return res, codes, (_host(states) if self.orbits else None)

    def jac(self, uv):
        return _residual_jacobian(jnp.asarray(uv), *self.data, self.fit.starts, self.at(),
                                  self.n_tr_now())

    def start(self):
        """The first transients and orbits (or a resumed fit's orbits): a ValueError where
        the starting values are not simulated ok."""
        fit, meas = self.fit, self.meas
        if fit.n_tr is None:
            fit.n_tr = self.transients(fit.u)
            if self.orbits:
                start, fit.starts = _warm_starts(self.build(jnp.asarray(fit.u)), meas,
                                                 self.at().config, fit.n_tr)
            else:
                start = np.asarray(self.fun(fit.u)[1])
            if np.any(start != Status.ok):
                bad = {f"{m.mode} {m.viscosity:g} Pa s {m.frequency:g} Hz": Status(int(c)).name
                       for m, c in zip(meas, start, strict=True) if c != Status.ok}
                raise ValueError(f"calibration cannot start: the starting values are not "
                                 f"simulated ok at {bad}")
        elif self.orbits and fit.starts is None:  # a checkpoint written before continuation
            _, fit.starts = _warm_starts(self.build(jnp.asarray(fit.u)), meas,
                                         self.at().config, fit.n_tr)

    def fit_rounds(self, max_steps, tol, callback, save):
        """Levenberg-Marquardt rounds until the fit is finished: a `Transient` fit again at
        longer transients while they grow, an error-controlled one again at the finest
        resolution a prediction needs while that changes. Leaves `self.errors`."""
        fit, errors = self.fit, None
        while not fit.finished or errors is None:
            if not fit.finished:
                levenberg_marquardt(self.fun, self.jac, fit, max_steps, tol, self.build,
                                     callback, save)
                if not self.orbits:  # the transient reference: its value depends on it
                    longer = tuple(max(a, b) for a, b in zip(fit.n_tr, self.transients(fit.u),
                                                             strict=True))
                    if longer != fit.n_tr:  # a new round at the longer transients
                        fit.n_tr, fit.lam, fit.steps, fit.residuals = longer, 1e-2, 0, None
                        save(fit)
                        continue
            if not self.controlled:
                fit.finished, errors = True, (np.full(len(self.meas), np.nan), None)
                break
            errors = _prediction_errors(self.build(jnp.asarray(fit.u)), self.meas,
                                        self.config, fit)
            finest = errors[2]
            fit.finished = finest == fit.resolution
            if not fit.finished:  # a new round at the resolution every prediction needs
                coarse = self.at().config
                fit.resolution, fit.lam, fit.steps, fit.residuals = finest, 1e-2, 0, None
                fit.starts = tuple(_host(_accuracy.regrid(st, coarse, self.at().config))
                                   for st in fit.starts)
                errors = None
            save(fit)
        self.errors = errors

    def result(self):
        """The `CalibrationResult` at the fit's values: Gauss-Newton covariance in u,
        (J_u^T J_u)^-1, mapped to x by the diagonal dx/du; parameters pinned at a bound are
        held fixed."""
        fit, free, meas, errors = self.fit, self.free, self.meas, self.errors
        u, n_tr = fit.u, fit.n_tr
        u_j = jnp.asarray(u)
        res, final_status, _ = self.fun(u_j)
        res = np.asarray(res)
        dx_du = np.array([float(jax.grad(lambda ui, c=c: c[0](ui))(u_j[i]))
                          for i, c in enumerate(self.coords)])
        j_u = np.asarray(self.jac(u_j))
        values = {n: float(v) for n, v in self.build(u_j)[0].items()}
        bounded = [CALIBRATION_PARAMETERS[n][1] == "angle" or n in self.bounds for n in free]
        at_bound = tuple(n for i, n in enumerate(free) if bounded[i] and abs(u[i]) > AT_BOUND)
        inner = [i for i, n in enumerate(free) if n not in at_bound]
        cov = np.full((len(free), len(free)), np.nan)
        if inner:
            sub = j_u[:, inner]
            d = dx_du[inner]
            cov[np.ix_(inner, inner)] = d[:, None] * np.linalg.pinv(sub.T @ sub) * d[None, :]
        n_m = len(meas)
        return CalibrationResult(
            values=values, std={n: float(np.sqrt(cov[i, i])) for i, n in enumerate(free)},
            covariance=cov, names=free, at_bound=at_bound,
            predictions=np.asarray(self.target) + res[:n_m] * np.asarray(self.sigma),
            residuals=res[:n_m],
            prior_residuals={n: float(r) for n, r in zip(
                [p for p in self.priors if p in values], res[n_m:], strict=True)},
            chi2=float(np.sum(res**2)), n_transient=n_tr, history=fit.history,
            status=tuple(Status(int(c)).name if e is None or Status(int(c)) is not Status.ok
                         else e.name for c, e in zip(np.asarray(final_status),
                                                     errors[1] or [None] * n_m, strict=True)),
            speed_error=errors[0], resolution=fit.resolution)


def _save(checkpoint, key, fit):
    """The fit's state to `checkpoint` (atomically), if one is kept."""
    if checkpoint is None:
        return
    payload = pickle.dumps({"fingerprint": key, "fit": fit})

    def write(tmp):
        with open(tmp, "wb") as fh:
            fh.write(payload)

    atomic_write(checkpoint, write)


def _prediction_errors(built, meas, config, fit):
    """Error control of each measurement's prediction at the fit's values, from the fit's
    resolution and orbits (the driver's `control` of the free swimmer, single runs):
    (bounds (M,) m/s, the statuses it ends with, the finest (n_nodes, steps_per_cycle) any
    prediction was accepted at)."""
    _, r, p, h = built
    level = _accuracy.at_resolution(config, *fit.resolution)
    target = dataclasses.replace(level, accuracy=config.accuracy_target)
    bounds, codes, finest = [], [], fit.resolution
    for m, start in zip(meas, fit.starts, strict=True):
        fluid = Fluid(viscosity=m.viscosity)
        field = apply_design(r, p if m.mode == "planar" else h, {"frequency": m.frequency})[1]
        first = plain_run(r, fluid, field, level, 0, full=False, start=start)
        decided = control(FreeSwimmer(full=False), r, fluid, field, target, first)
        if decided is None:  # the prediction is not ok: its status says so already
            bounds.append(float("nan"))
            codes.append(Status(int(first.status)))
            continue
        _, accepted, estimate, code = decided
        bounds.append(float("nan") if estimate is None else estimate.bound)
        codes.append(code)
        if code is Status.ok:
            finest = (max(finest[0], accepted.n_nodes), max(finest[1], accepted.steps_per_cycle))
    return np.array(bounds), codes, finest


def _host(tree):
    """`tree` with numpy leaves (a fit's orbits are checkpointed with it)."""
    return jax.tree_util.tree_map(np.asarray, tree)


def _warm_starts(built, meas, config, n_tr):
    """(statuses, orbit states) of each measurement at the fit's start, from rest after its
    transient: the orbits the fit's later evaluations continue from."""
    _, r, p, h = built
    outs = [_speed_at(r, p, h, m.mode, m.viscosity, m.frequency, config, n)
            for m, n in zip(meas, n_tr, strict=True)]
    return (np.array([int(o.status) for o in outs]),
            tuple(_host(o.orbit_state) for o in outs))


