"""The periodic swimming state as a fixed point of the period map (SPEC 1.9).

Every diagnostic the simulator reports (mean speed, wave, drift, thrust) is a property of the
robot's periodic state. Instead of integrating the transient until it has died out, the state
at the start of a period, z, is solved for as the fixed point z* = Phi(z*) of the *same
discrete scheme*: Phi runs one period of `steps_per_cycle` BDF steps of `_integrate` (full
order, with its history) from z.

State. What repeats from period to period: the tail coordinates (beam deflections or rod link
angles) with their two BDF increments, the orientation's BDF history (local coordinates), the
junction's two position increments, and the orientation. Not the position (the robot swims;
with no field gradient nothing depends on it, so a period starts at x = 0).

Roll. Turning the robot about its own head axis by an angle a maps solutions to solutions:
the head is an axisymmetric spheroid magnetised along that axis, the tail's section is round
and its stiffness isotropic, and gravity acts on the rolled shape as on the original. So the
lab-frame geometry repeats while the body frame may come back turned (in helical mode by
tens of degrees per period, a geometric phase of the coning). The fixed point is taken
modulo that roll: the orientation is stored as R = R_ref S, S a *swing* (a rotation about an
axis across the head axis: two coordinates), and after a period the twist T = S'^T R_ref^T R'
(a rotation about the head axis) is removed from the orientation and applied to every body-
frame vector of the state (R -> R T^T, v -> T v, theta -> T theta, an exact symmetry). The
removed angle per period is the roll rate.

Unknowns are scaled so that one tolerance fits them all: positions and angles in tail lengths
and radians, the BDF increments as rates per period (increment x steps per cycle).

Solver: Anderson acceleration (type II, Walker & Ni 2011) of Phi after a short warm-up from
rest (both first at a quarter of the steps, `PeriodicOrbit.coarse`: the coarse scheme's
orbit is the start of the solve at the configured steps). The period map is strongly
contracting except for a few slow modes (the magnetic alignment: multiplier ~0.9 per period
at 5 Pa s), which Anderson's least-squares
extrapolation removes in a handful of periods where plain iteration (the transient) needs
hundreds (measured against Newton-GMRES, which cost 174 period-equivalents at planar 5 Pa s,
4 Hz where Anderson took 27 with its warm-up, and diverged at helical 10 Pa s, 8 Hz). Its
least squares fits the shape and the orientation, not the BDF increments slaved to them
(`fitted_components`): 23 periods there, and about half the solve periods at the slowest
points (10 Pa s, 6-8 Hz). Gradients follow by the
implicit function theorem (`_steady.adjoint`, a `jax.custom_jvp`): the tangent system
(I - dPhi/dz) dz = (dPhi/dtheta) dtheta is solved by GMRES on Phi linearised once at z*, one
tangent pass (or, transposed in reverse mode, one cotangent pass) through a period per Krylov
step. The iterations are never differentiated, and the cost does not depend on how long the
transient would have been.

Slowest multiplier. Whether the orbit is the robot's state depends on whether it attracts:
Anderson finds roots of Phi(z) - z whatever their stability. After it converges, a few more
evaluations of Phi in the same loop (`anderson`'s `probes`) make Arnoldi steps of dPhi/dz
at z* by difference quotients, from the direction the solve approached z* along; the Ritz
value of largest modulus is the slowest multiplier rho (`Result.stats.orbit.multiplier`), and
-1 / ln |rho| the relaxation time in periods. |rho| >= 1 is `Status.unstable`, a relaxation
longer than `PeriodicOrbit.max_relaxation` seconds is `Status.slow_relaxation`.

Error bound. A residual r = |Phi(z) - z| says how far z is from the orbit only through the
period map's slowest mode: to first order z - z* = (I - dPhi/dz)^-1 (Phi(z) - z), whose norm
is up to r / (1 - rho) for a multiplier rho. With `PeriodicOrbit(error_check=True)` the solve
estimates the amplification A = |(I - dPhi/dz)^-1| (`amplification`: `ARNOLDI_STEPS` Arnoldi
steps on dPhi/dz at the solution, A = 1 / sigma_min of the projected I - dPhi/dz) and reports
the bound max(|Phi(z) - z|_2, tol) A (`Result.orbit_error`: to first order, and with A
estimated from below, a bound on |z - z*|_2 >= max |z - z*| in the residual's scaled units);
above `PeriodicOrbit.max_error` the run's status is `inaccurate`. A is a Krylov estimate, from
below, so the bound is too: a first-order estimate, not a guarantee. Measured at the SPEC box's
corners and slowly aligning points (`experiments/float32_box.py`): at float64's default
tolerance the bound is far below 1e-4 wherever the solve converges; at float32's floor it
reaches 0.2-0.3 at slowly aligning points where float32's speed is within 1 % of float64's,
and 5-15 at the stiff, long tail in 20 Pa s at 100 Hz, where float32's ok is not the periodic
state (float64 does not converge there). The default `max_error` is 2e-2 in float64 (it
judges only a tolerance loosened by hand) and 1.0 in float32, between the two (`MAX_ERROR`,
`FLOAT32_MAX_ERROR`). The check costs a linearised period and `ARNOLDI_STEPS` tangent
passes, which is why it is not on by default; in float32 at slow alignments, turn it on.
"""

import equinox as eqx
import jax
import jax.numpy as jnp

from .._integrate import State, scan_steps
from .._rotation import expm_so3
from .adjoint import attach_implicit_gradient, gram_schmidt

# float32's rounding floor of the residual: the period map's tail shape is reproducible to
# ~1e-4 (tail lengths) there, measured at the default robot and resolution. Measured at 12
# nodes, 64 steps per period (planar and helical; 0.1, 1, 5 Pa s; 1-8 Hz), the residual of
# the converged float32 orbit is noise between 1e-5 and 4e-4 from one period to the next,
# and the speed within 1e-3 of float64's. The reported period's residual was between 4e-4
# and 6e-4 (rejected at 4e-4, accepted at 6e-4) where the solve had stopped at 2.2e-4
# (helical, 1 Pa s, 1 Hz, XLA's CPU fusion emitters off): the acceptance has a margin of
# about 2 over that.
FLOAT32_FLOOR = 3e-4
# The default `max_error` (scaled units). float64's bound is at most ~2e-6 wherever its solve
# converges at the default tolerance, so MAX_ERROR only judges a tolerance loosened by hand.
# float32's bound, at its floor, is 0.2-0.3 at slowly aligning points where its speed is
# within 1 % of float64's (of max(|U|, 1e-3 L f)), and 5-15 at the stiff, long tail in
# 20 Pa s at 100 Hz, where its ok is not the periodic state (`experiments/float32_box.py`,
# and 24 random draws over the SPEC box: at most 0.25 where both precisions were ok):
# FLOAT32_MAX_ERROR sits between, a factor 4-5 from each.
MAX_ERROR = 2e-2
FLOAT32_MAX_ERROR = 1.0
FLOAT32_ACCEPT = 1e-3
# The fewest steps per cycle of `PeriodicOrbit.coarse`'s stage: at 16 the coarse solve at the
# paper's robot (planar, 1 Pa s, 1 Hz) took 38 periods, at 32 three.
MIN_COARSE_STEPS = 32
# Tangent passes of the amplification's estimate (`amplification`): with 12, a spectrum with
# several moderately slow multipliers (0.95, 0.9, 0.8 beside the slow one) was estimated 5-100
# times too low; 24 recovered it (tests/test_periodic.py).
ARNOLDI_STEPS = 24
# Arnoldi steps of the slowest multiplier's estimate (`anderson`'s `probes`,
# `PeriodicOrbit.multiplier_steps`); 0 turns the estimate off.
MULTIPLIER_STEPS = 8


# ---------------------------------------------------------------------------------------------
# Roll symmetry and the packed state.

def _swing_vector(m):
    """w = (0, w_y, w_z): the rotation vector of the shortest rotation taking e_x to the unit
    vector m (a swing: its axis is across e_x), smooth at m = e_x."""
    s2 = m[1] ** 2 + m[2] ** 2
    small = s2 < 1e-12
    s = jnp.sqrt(jnp.where(small, 1.0, s2))
    c = m[0]
    # atan2(s, c) / s -> 1/c (1 - s^2 / (3 c^2)) as s -> 0 (c > 0 near the solution).
    ratio = jnp.where(small, (1.0 - s2 / (3.0 * c * c)) / c, jnp.arctan2(s, c) / s)
    return jnp.stack([0.0 * c, -m[2] * ratio, m[1] * ratio])


def _roll(v, c, s):
    """Body-frame (..., 2) vectors (y, z components) turned about the head axis by the
    angle whose cosine and sine are c, s."""
    y, z = v[..., 0], v[..., 1]
    return jnp.stack([c * y - s * z, s * y + c * z], axis=-1)


def _roll3(v, c, s):
    return jnp.concatenate([v[..., :1], _roll(v[..., 1:], c, s)], axis=-1)


def canonical(state, rot_ref):
    """(state with the twist about the head axis removed, the twist angle a, rad): the
    orientation becomes R_ref S with S a swing, and the body-frame vectors turn by the twist
    (an exact symmetry of the equations; module docstring)."""
    rel = rot_ref.T @ state.rot
    swing = expm_so3(_swing_vector(rel[:, 0]))
    twist = swing.T @ rel  # a rotation about e_x (to rounding)
    angle = jnp.arctan2(twist[2, 1] - twist[1, 2], twist[1, 1] + twist[2, 2])
    c, s = jnp.cos(angle), jnp.sin(angle)
    return eqx.tree_at(
        lambda st: (st.rot, st.phi, st.phi_prev, st.phi_prev2, st.phi_acc, st.theta_prev,
                    st.theta_prev2),
        state,
        (rot_ref @ swing, _roll(state.phi, c, s), _roll(state.phi_prev, c, s),
         _roll(state.phi_prev2, c, s), _roll(state.phi_acc, c, s),
         _roll3(state.theta_prev, c, s), _roll3(state.theta_prev2, c, s))), angle


def pack(state, rot_ref, steps):
    """The unknowns z (1-D, scaled) of a canonical `state` (its orientation a swing of
    `rot_ref`): phi, the two increments of phi, theta and x as rates per period, the swing."""
    d1 = state.phi - state.phi_prev
    d2 = state.phi_prev - state.phi_prev2
    w = _swing_vector((rot_ref.T @ state.rot)[:, 0])
    parts = [state.phi.ravel(), steps * d1.ravel(), steps * d2.ravel(),
             steps * state.theta_prev, steps * state.theta_prev2, steps * state.dx_prev,
             steps * state.dx_prev2, w[1:]]
    return jnp.concatenate(parts)


def residual_weights(n, steps, dtype):
    """Weights of the residual's max-norm: 1 on the shape and the orientation, 1 / steps on
    the increments (stored as rates per period): those are slaved to the shape, and in float32
    the step's solve leaves their rates noisier than the shape by about the steps per period."""
    return jnp.ones(3 * n + 14, dtype).at[_increments(n)].set(1.0 / steps)


def _increments(n):
    """Where `pack` puts the BDF increments (of phi, theta and x) among the 3 n + 14 unknowns
    of a tail with n lateral unknowns: after the shape, before the swing."""
    return slice(n, 3 * n + 12)


def probed_components(n, dtype, fixed_orientation=False):
    """Where the multiplier's probes act (`anderson`'s `probed`): 1 on every unknown the
    period map evolves; 0 on the swing where the drive prescribes the orientation (a held
    robot's angle), which the period carries over unchanged whatever it is (a multiplier of
    exactly 1 that no dynamics has)."""
    mask = jnp.ones(3 * n + 14, dtype)
    return mask.at[3 * n + 12:].set(0.0) if fixed_orientation else mask


def fitted_components(n, dtype):
    """Where Anderson's least squares fits the residual (`anderson`'s `fit`): 1 on the shape
    and the orientation, 0 on the BDF increments. Those are slaved to the shape, and their
    rates (increments x steps per period) would dominate the fit's 2-norm. Measured over ten
    points (planar and helical; 1 Pa s 1 Hz, 5 Pa s 4 and 8 Hz, 10 Pa s 6 and 8 Hz; the
    default robot, resolution and warm-up), the solves took 157 periods in all, against 254
    with every component fitted alike; weighting the increments by 1 / steps took 173, by
    its square root 223, by its square 157 (as leaving them out), and with that square
    Anderson memories 5 and 8 took 158 and 173 (memory 6, the default, 157)."""
    return jnp.ones(3 * n + 14, dtype).at[_increments(n)].set(0.0)


def unpack(z, rot_ref, steps, like):
    """The integrator `State` of unknowns `z` (the inverse of `pack`), junction at the origin;
    `like` gives the shapes."""
    n = like.phi.size
    shape = like.phi.shape
    phi = z[:n].reshape(shape)
    d1, d2 = z[n:2 * n].reshape(shape) / steps, z[2 * n:3 * n].reshape(shape) / steps
    o = 3 * n
    th1, th2 = z[o:o + 3] / steps, z[o + 3:o + 6] / steps
    dx1, dx2 = z[o + 6:o + 9] / steps, z[o + 9:o + 12] / steps
    w = jnp.concatenate([jnp.zeros(1, z.dtype), z[o + 12:o + 14]])
    phi_prev = phi - d1
    phi_prev2 = phi_prev - d2
    dt = 1.0 / steps
    return State(x=jnp.zeros(3, z.dtype), rot=rot_ref @ expm_so3(w), phi=phi, dx_prev=dx1,
                 dx_prev2=dx2, theta_prev=th1, theta_prev2=th2, phi_prev=phi_prev,
                 phi_prev2=phi_prev2, phi_acc=(d1 - d2) / dt**2, velocity=like.velocity,
                 angular_velocity=like.angular_velocity, holder=like.holder,
                 tail_force=like.tail_force)


def period_map(step, steps, shapes, rot_ref, like, remat=False, save=False):
    """z -> (Phi(z), the period's roll angle a (rad), its end state before the roll is
    removed, and with `save` the states after each of its `shapes` blocks): one period of the
    full-order scheme (step indices from `steps` on, so that every step is BDF of the
    configured order and the field's phase starts at 0); `remat`: differentiated with
    `scan_steps`' checkpoints instead of every step's residuals."""
    inner = steps // shapes

    def phi_map(z):
        start = unpack(z, rot_ref, steps, like)
        end, saved = scan_steps(step, start, steps, shapes, inner, save=save, remat=remat)
        canon, angle = canonical(end, rot_ref)
        out = pack(canon, rot_ref, steps), angle, end
        return out + (saved,) if save else out

    return phi_map


# ---------------------------------------------------------------------------------------------
# Anderson acceleration.

class AndersonResult(eqx.Module):
    z: jax.Array  # the last evaluated iterate (its residual is `residual`)
    residual: jax.Array  # max |weights (Phi(z) - z)| (`residual_weights`)
    iterations: jax.Array  # evaluations of Phi
    amplification: jax.Array  # |(I - dPhi/dz)^-1| at z (`amplification`; NaN: not estimated)
    multiplier: jax.Array = None  # |slowest multiplier| of dPhi/dz at z (NaN: not estimated)
    aux: object = None  # what g returned beside g(z) at z (`anderson`'s `aux_like`)


def _arnoldi(tangent, weights, v0, steps):
    """`steps` Arnoldi steps (Gram-Schmidt twice) of v -> `tangent(v)` in the coordinates
    `weights` z from `v0` (weighted coordinates): the (steps + 1, steps) Hessenberg matrix H
    of J V_k = V_{k+1} H."""
    d = weights.shape[0]
    dtype = weights.dtype
    basis = jnp.zeros((steps + 1, d), dtype).at[0].set(v0 / jnp.linalg.norm(v0))
    h = jnp.zeros((steps + 1, steps), dtype)

    def arnoldi(j, c):
        basis, h = c
        w, coef = gram_schmidt(basis, weights * tangent(basis[j] / weights), j)
        norm = jnp.linalg.norm(w)
        h = h.at[:, j].set(coef.at[j + 1].set(norm))
        return basis.at[j + 1].set(w / jnp.where(norm > 0, norm, 1.0)), h

    return jax.lax.fori_loop(0, steps, arnoldi, (basis, h))[1]


def _probe(d, dtype):
    """A fixed pseudo-random unit vector (d,): Krylov starts that reach every mode."""
    v = jax.random.normal(jax.random.PRNGKey(0), (d,), dtype)
    return v / jnp.linalg.norm(v)


def amplification(tangent, weights, steps=ARNOLDI_STEPS):
    """An estimate of |(I - J)^-1| (2-norm, in the coordinates `weights` z) of the linear map
    v -> J v = `tangent(v)` (d,): `steps` Arnoldi steps (Gram-Schmidt twice) from a fixed
    pseudo-random vector give J V_k = V_{k+1} H, so (I - J) V_k = V_{k+1} (I - H) and
    1 / sigma_min(I - H) is the largest amplification over the Krylov space. It converges
    from below, first along J's eigenvalues nearest 1 when they stand apart from the rest
    (the slow alignment), which is the case it is for. Under `vmap` every point takes the
    same `steps`. Written here: lineax has no estimate of a map's inverse norm."""
    dtype = weights.dtype
    h = _arnoldi(tangent, weights, _probe(weights.shape[0], dtype), steps)
    sigma = jnp.linalg.svd(jnp.eye(steps + 1, steps, dtype=dtype) - h, compute_uv=False)
    return 1.0 / sigma[-1]


def anderson(g, z0, tol, max_iterations, memory, weights=None, fit=None, aux_like=None,
             plain=0, probes=0, probed=None):
    """Type-II Anderson acceleration of z -> g(z) (Walker & Ni 2011) with mixing 1: the next
    iterate is the combination of the last `memory` images whose residuals best cancel in the
    least-squares sense, over the components where `fit` (default all) is 1 (0: left out of
    the fit, carried along by the same combination). Stops at max |weights (g(z) - z)| <= tol,
    a non-finite residual, or `max_iterations` evaluations; under `vmap` each point stops on
    its own (the loop's batched predicate freezes converged points). With `aux_like` (a
    pytree of arrays, the initial value) g returns (g(z), aux), and the result carries the
    aux of the last evaluation, the one at the returned z. The first `plain` evaluations (may
    be traced) are plain iterations z -> g(z), a warm-up that shares the loop's one copy of g:
    they are not in the history, and `iterations` counts the evaluations after them.
    `probes` evaluations after convergence make Arnoldi steps of J = dg/dz at the solution by
    differences (step sqrt(eps) in the weighted norm), in the same loop and its one copy of
    g: `multiplier` is the largest modulus of their Ritz values (the slowest multiplier,
    estimated at no extra compile; NaN where the solve did not converge), over the components
    where `probed` (default all) is 1."""
    d = z0.shape[0]
    dtype = z0.dtype
    weights = jnp.ones(d, dtype) if weights is None else weights
    fit = jnp.ones(d, dtype) if fit is None else fit
    probed = jnp.ones(d, dtype) if probed is None else probed
    big = jnp.asarray(jnp.finfo(dtype).max, dtype)  # "not evaluated yet" (finite)
    eps = jnp.sqrt(jnp.finfo(dtype).eps)  # the probes' step, weighted units
    plain = jnp.asarray(plain, jnp.int32)

    def cond(c):
        solving = (c["k"] < max_iterations + plain) & (c["res"] > tol) & jnp.isfinite(c["res"])
        return solving | (~(c["res"] > tol) & (c["j"] < probes))

    def body(c):
        solve = c["res"] > tol  # else probing the converged orbit (`probes`)
        probe_x = c["z_eval"] + eps * c["basis"][jnp.minimum(c["j"], probes)] / weights
        x = jnp.where(solve, c["z"], probe_x)
        gz, aux = g(x) if aux_like is not None else (g(x), None)
        # Anderson's step, where solving.
        f = gz - x
        res = jnp.max(jnp.abs(weights * f))
        j = c["k"] - plain  # Anderson's own evaluations (negative: the warm-up's)
        slot = (j - 1) % memory
        fill = j > 0
        df = jnp.where(fill, c["df"].at[slot].set(f - c["f"]), c["df"])
        dg = jnp.where(fill, c["dg"].at[slot].set(gz - c["g"]), c["dg"])
        # min |fit (f - df^T gamma)| over the filled columns (the empty ones are zero rows).
        gamma = jnp.linalg.lstsq((fit * df).T, fit * f)[0]
        z_next = gz - dg.T @ gamma
        z_next = jnp.where(jnp.all(jnp.isfinite(z_next)) & (j >= 0), z_next, gz)
        done = ~(res > tol)
        solved = {"k": c["k"] + 1, "z": jnp.where(done, x, z_next), "f": f, "g": gz,
                  "df": df, "dg": dg, "res": res, "z_eval": x, "aux": aux,
                  "g_star": gz,
                  "basis": c["basis"].at[0].set(_approach(z0 - x, weights, probed)),
                  "h": c["h"], "j": c["j"]}
        # An Arnoldi step of J = dg/dz at the orbit, by a difference, where probing.
        i = jnp.minimum(c["j"], probes - 1)
        w, coef = gram_schmidt(c["basis"], probed * weights * (gz - c["g_star"]) / eps, i)
        norm = jnp.linalg.norm(w)
        probing = {**c, "j": c["j"] + 1,
                  "h": c["h"].at[:, i].set(coef.at[i + 1].set(norm)),
                  "basis": c["basis"].at[i + 1].set(w / jnp.where(norm > 0, norm, 1.0))}
        return jax.tree_util.tree_map(lambda a, b: jnp.where(solve, a, b), solved, probing)

    zeros = jnp.zeros((memory, d), dtype)
    n = max(probes, 1)
    init = {"k": jnp.asarray(0, jnp.int32), "z": z0, "f": jnp.zeros(d, dtype),
            "g": jnp.zeros(d, dtype), "df": zeros, "dg": zeros, "res": big, "z_eval": z0,
            "aux": aux_like, "g_star": jnp.zeros(d, dtype),
            "basis": jnp.zeros((n + 1, d), dtype), "h": jnp.zeros((n + 1, n), dtype),
            "j": jnp.asarray(0, jnp.int32)}
    c = jax.lax.while_loop(cond, body, init)
    nan = jnp.asarray(jnp.nan, dtype)
    multiplier = nan
    if probes:
        ritz = jnp.linalg.eigvals(c["h"][:probes])
        multiplier = jnp.where(c["j"] == probes, jnp.max(jnp.abs(ritz)).astype(dtype), nan)
    return AndersonResult(z=c["z_eval"], residual=c["res"],
                          iterations=jnp.maximum(c["k"] - plain, 0), amplification=nan,
                          multiplier=multiplier, aux=c["aux"])


def _approach(a, weights, probed):
    """The unit start of the multiplier's probes: the direction the solve approached the orbit
    along, `a` = z_start - z* (weighted; near the orbit, the slow modes'), plus the fixed
    probe so that a start on the orbit still reaches every mode; over the components where
    `probed` is 1."""
    a = probed * weights * a
    norm = jnp.linalg.norm(a)
    v = jnp.where(norm > 0, a / jnp.where(norm > 0, norm, 1.0), 0.0) + probed * _probe(
        a.shape[0], a.dtype)
    return v / jnp.linalg.norm(v)


def _anderson_orbit(g, z0, n, steps, tol, orbit, plain=0, aux_like=None, probes=0,
                    probed=None):
    """`anderson` on the packed unknowns `z0` of a tail with `n` lateral unknowns at `steps`
    steps per cycle: the engine's residual weights and fitted components, `orbit`'s budget
    and memory."""
    return anderson(g, z0, tol, orbit.max_iterations, orbit.memory,
                    residual_weights(n, steps, z0.dtype), fitted_components(n, z0.dtype),
                    aux_like=aux_like, plain=plain, probes=probes, probed=probed)


def solve_orbit(make_step, theta, warm_state, steps, shapes, orbit, plain=0,
                fixed_orientation=False):
    """The periodic state from `warm_state` (the end of the warm-up, at the field's phase 0).

    `make_step(theta)` builds the BDF step from the parameters `theta` (a pytree). Anderson
    runs on stop-gradient parameters (its loop is never differentiated); the solution then
    carries the implicit function theorem's derivatives (`attach_implicit_gradient`).
    `plain`: periods of plain iteration first (a warm-up inside the solve, `anderson`).
    Returns (start state of the periodic orbit (canonical, junction at 0), the states after
    each of the `shapes` blocks of one period from it (as `scan_steps` saves them), the
    solver's `AndersonResult` (not differentiated; its `amplification` NaN unless
    `orbit.error_check`), the reference orientation R_ref)."""
    warm = jax.lax.stop_gradient(warm_state)
    rot_ref = warm.rot
    like = warm
    z0 = pack(warm, rot_ref, steps)  # the warm state is canonical for R_ref = its rotation
    tol = orbit.tolerance(z0.dtype)

    def period(z, th, frame, remat=not orbit.store_period):
        """(Phi(z), the period's saved states); `remat` only matters when differentiated
        (Anderson's evaluations are not: plain scans)."""
        ref, shapes_like = frame
        out = period_map(make_step(th), steps, shapes, ref, shapes_like, remat=remat,
                         save=True)(z)
        return out[0], out[3]

    const = jax.lax.stop_gradient(theta)
    frame = (rot_ref, like)
    saved_like = jax.tree_util.tree_map(lambda a: jnp.zeros((shapes,) + a.shape, a.dtype), warm)
    # In float32 the step's solve leaves ~1e-4 of noise in the shape (`FLOAT32_FLOOR`), above
    # what a difference quotient of the period map can resolve: no probes, no estimate.
    probes = orbit.multiplier_steps if z0.dtype != jnp.float32 else 0
    out = _anderson_orbit(lambda z: period(z, const, frame, remat=False), z0,
                          warm.phi.size, steps, tol, orbit, plain, saved_like, probes,
                          probed_components(warm.phi.size, z0.dtype, fixed_orientation))
    out = jax.lax.stop_gradient(out)
    if orbit.error_check:
        def g(z):
            return period(z, const, frame)[0]

        if orbit.store_period:  # linearised once, as the implicit gradient's Krylov steps
            tangent = jax.linearize(g, out.z)[1]
        else:
            def tangent(v):
                return jax.jvp(g, (out.z,), (v,))[1]
        weights = residual_weights(warm.phi.size, steps, z0.dtype)
        amp = jax.lax.stop_gradient(amplification(tangent, weights))
        out = eqx.tree_at(lambda o: o.amplification, out, amp)

    z_star, saved = attach_implicit_gradient(period, orbit, out.z, theta, frame, out.aux)
    return unpack(z_star, rot_ref, steps, like), saved, out, rot_ref


def coarse_orbit(step, rest, steps, shapes, orbit, warmup):
    """The orbit of a coarser scheme (`step` at `steps` steps per cycle) from `rest`, its
    `warmup` periods (may be traced) plain iterations inside the solve (`anderson`'s `plain`,
    one compiled copy of the period), to `PeriodicOrbit.coarse_tol`, without derivatives:
    (its start state, canonical, junction at 0; whether the solve ended finite). A start for
    the solve at the configured resolution (`PeriodicOrbit.coarse`), not a result: a solve
    that stops at `max_iterations` still returns its last iterate. From rest the period map
    starts at full order on a history at rest (the robot held before t = 0)."""
    rest = jax.lax.stop_gradient(rest)
    rot_ref = rest.rot
    z0 = pack(rest, rot_ref, steps)
    phi_map = period_map(step, steps, shapes, rot_ref, rest)
    tol = max(orbit.coarse_tol, orbit.tolerance(z0.dtype))
    out = _anderson_orbit(lambda z: phi_map(z)[0], z0, rest.phi.size, steps, tol, orbit,
                          warmup)
    finite = jnp.all(jnp.isfinite(out.z)) & jnp.isfinite(out.residual)
    z = jnp.where(finite, out.z, z0)
    return jax.lax.stop_gradient(unpack(z, rot_ref, steps, rest)), finite
