"""The calibration's least squares: its resumable state (`Fit`) and the Levenberg-Marquardt
steps on the weighted residuals (`levenberg_marquardt`), run on the host."""


import dataclasses

import jax.numpy as jnp
import numpy as np


@dataclasses.dataclass
class Fit:
    """The resumable state of a calibration: the iterate, its round's transients, the damping,
    the accepted steps of this round, the history, whether it has converged, and (with the
    periodic-orbit engine) the iterate's orbits, which the next evaluations start from."""

    u: np.ndarray
    n_tr: tuple | None
    lam: float
    steps: int
    history: list
    finished: bool
    resolution: tuple = ()  # (n_nodes, steps_per_cycle) of this round
    starts: tuple | None = None  # per measurement, the orbit state at `u` (numpy leaves)
    residuals: np.ndarray | None = None  # at `u`, as evaluated when it was accepted


def levenberg_marquardt(fun, jac, fit, max_steps, tol, build, callback, save):
    """Levenberg-Marquardt steps from `fit` (updated in place; `save(fit)` after each accepted
    step) until chi^2 falls by less than `tol` relatively or `max_steps` steps this round.
    Written here, not `optimistix.LevenbergMarquardt`: the fit's loop runs on the host, so
    that each step can be checkpointed and resumed, rejects a step whose simulation is not
    ok, and changes the simulations' resolution and orbits between rounds."""
    history = fit.history
    # The residuals of the accepted iterate as it was evaluated (with continuation they
    # depend on the orbits it started from, to the orbit's tolerance): a resumed fit goes on
    # from the same numbers.
    r = np.asarray(fun(fit.u)[0]) if fit.residuals is None else fit.residuals
    chi2 = float(r @ r)
    while fit.steps < max_steps:
        j = np.asarray(jac(fit.u))
        jtj, g = j.T @ j, j.T @ r
        improved = False
        lam = fit.lam
        for _ in range(12):
            step = -np.linalg.solve(jtj + lam * np.diag(np.diag(jtj) + 1e-12), g)
            u_new = fit.u + step
            r_new, _, orbits = fun(u_new)
            r_new = np.asarray(r_new)
            chi2_new = float(r_new @ r_new)
            if np.isfinite(chi2_new) and chi2_new < chi2:
                improved = True
                break
            lam *= 4.0
        if not improved:
            return
        done = chi2 - chi2_new <= tol * chi2
        fit.u, r, chi2 = u_new, r_new, chi2_new
        fit.residuals = r
        if orbits is not None:  # the next evaluations continue from the new iterate's
            fit.starts = orbits
        fit.lam, fit.steps = max(lam / 4.0, 1e-6), fit.steps + 1
        values = {n: float(v) for n, v in build(jnp.asarray(fit.u))[0].items()}
        history.append((len(history) + 1, chi2, values))
        save(fit)
        if callback is not None:
            callback(len(history), chi2, values)
        if done:
            return
