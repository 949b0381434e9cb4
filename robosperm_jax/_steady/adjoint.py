"""The implicit gradient of the periodic state (SPEC 1.9), apart from its solve
(`_steady.periodic`): the implicit function theorem's tangent system
(I - dPhi/dz) dz = (dPhi/dtheta) dtheta on the period map linearised once at the fixed point,
by restarted GMRES (one tangent or, transposed, cotangent pass through a period per Krylov
step), attached to the solution as a `jax.custom_jvp` (`attach_implicit_gradient`)."""

import jax
import jax.numpy as jnp


def gram_schmidt(basis, w, j):
    """(w orthogonalised against the rows 0..j of `basis`, classical Gram-Schmidt applied
    twice; its coefficients on all rows, zero beyond j)."""
    mask = (jnp.arange(basis.shape[0]) <= j).astype(w.dtype)
    c1 = (basis @ w) * mask
    w = w - c1 @ basis
    c2 = (basis @ w) * mask
    return w - c2 @ basis, c1 + c2


def gmres(linear, b, tol, restart, max_restarts):
    """x with |linear(x) - b| <= tol |b|: restarted GMRES (Saad & Schultz 1986), Arnoldi by
    classical Gram-Schmidt applied twice, each cycle stopping as soon as its least-squares
    residual is small enough, at most `max_restarts` cycles of `restart` steps. The residual
    a cycle starts from is the last one's, from the Arnoldi relation, so each Krylov step
    costs one product with `linear` and a cycle no more (x starts at 0). Plain loops, under
    `custom_linear_solve` in the implicit gradient; under `vmap` each point stops on its
    own. Written here, not `lineax.GMRES`: lineax checks convergence only after each restart
    cycle (every cycle makes all `restart` products, each a pass through a period), this
    stops within one (`benchmarks/bench_krylov.py` counts and times both)."""
    n = b.shape[0]
    dtype = b.dtype
    b_norm = jnp.linalg.norm(b)
    target = tol * b_norm

    def small_lsq(h, beta):
        # min |beta e_1 - H y| (columns beyond the Arnoldi steps taken are zero: y is zero
        # there); returns y and the residual vector in the Krylov basis.
        rhs = jnp.zeros(restart + 1, dtype).at[0].set(beta)
        y = jnp.linalg.lstsq(h, rhs)[0]
        return y, rhs - h @ y

    def cycle(carry):
        x, r, _, count = carry
        beta = jnp.linalg.norm(r)
        v = jnp.zeros((restart + 1, n), dtype).at[0].set(r / jnp.where(beta > 0, beta, 1.0))
        h = jnp.zeros((restart + 1, restart), dtype)

        def arnoldi_cond(c):
            j, _, _, est = c
            return (j < restart) & (est > target)

        def arnoldi(c):
            j, v, h, _ = c
            w, coef = gram_schmidt(v, linear(v[j]), j)
            norm = jnp.linalg.norm(w)
            col = coef.at[j + 1].set(norm)
            h = h.at[:, j].set(col)
            v = v.at[j + 1].set(w / jnp.where(norm > 0, norm, 1.0))
            est = jnp.linalg.norm(small_lsq(h, beta)[1])
            est = jnp.where(norm > 0, est, 0.0)  # a breakdown solves exactly
            return j + 1, v, h, est

        _, v, h, est = jax.lax.while_loop(arnoldi_cond, arnoldi,
                                          (jnp.asarray(0), v, h, beta))
        y, r_small = small_lsq(h, beta)
        # The next cycle's residual from the Arnoldi relation b - A x = V (beta e_1 - H y):
        # no product with `linear` (each is a pass through a period).
        return x + y @ v[:restart], r_small @ v, est, count + 1

    def cond(carry):
        _, _, est, count = carry
        return (count < max_restarts) & (est > target)

    x, _, _, _ = jax.lax.while_loop(cond, cycle,
                                    (jnp.zeros_like(b), b, b_norm, jnp.asarray(0)))
    return x


def fixed_point_jvp(period, orbit, primals, tangents):
    """Implicit function theorem: dz* = (I - dPhi/dz)^-1 (dPhi/dtheta) dtheta, the linear
    system by GMRES with one JVP through a period per Krylov step; in reverse mode JAX
    transposes it into the adjoint (I - dPhi/dz)^T lambda = dJ/dz, one VJP per step. The
    reported period's states follow from the same linearisation: d saved = (d saved/dz) dz* +
    (d saved/dtheta) dtheta."""
    z_star, theta, frame = primals
    _, dtheta, _ = tangents
    # Linearised once, in z and theta together, with the period's saved states as a second
    # output: the right-hand side is its theta part, every Krylov step costs a tangent (or,
    # transposed, a cotangent) pass through the period's stored residuals, not a
    # recomputation of the period (with `PeriodicOrbit(store_period=False)` `period` is
    # checkpointed: a recomputation, no store), and the reported period, from which the
    # diagnostics are taken, is neither integrated nor linearised a second time.
    # benchmarks/bench_gradient.py times the passes.
    (_, saved), lin = jax.linearize(lambda z, th: period(z, th, frame), z_star, theta)
    rhs = lin(jnp.zeros_like(z_star), dtheta)[0]
    no_dtheta = jax.tree_util.tree_map(
        lambda t: t if t.dtype == jax.dtypes.float0 else jnp.zeros_like(t), dtheta)

    def phi_z(v):
        return lin(v, no_dtheta)[0]

    def matvec(v):
        return v - phi_z(v)

    def solve(linear, b):
        return gmres(linear, b, orbit.gmres_tol, orbit.gmres_restart, orbit.gmres_maxiter)

    dz = jax.lax.custom_linear_solve(matvec, rhs, solve=solve, transpose_solve=solve)
    return (z_star, saved), (dz, lin(dz, dtheta)[1])


def attach_implicit_gradient(period, orbit, z_star, theta, frame, saved):
    """(`z_star`, the states `period` saves along the period from it): `z_star` is a fixed
    point of z -> period(z, theta, frame)[0] (found without differentiation), and both carry
    the derivatives of the implicit function theorem with respect to the pytree `theta`
    (`frame`: constants of the map, not differentiated; custom rules take no closures over
    traced values). `saved`: those states, from the solve's last evaluation of the period
    (at `z_star`): the undifferentiated value returns them as they are, so that a forward
    run integrates its reported period once (and compiles one copy of the period fewer); a
    derivative recomputes them in its linearisation."""
    fn = jax.custom_jvp(lambda z, th, fr, sv: (z, sv))

    @fn.defjvp
    def _jvp(primals, tangents):
        return fixed_point_jvp(period, orbit, primals[:3], tangents[:3])

    stop = jax.lax.stop_gradient
    return fn(stop(z_star), theta, stop(frame), stop(saved))
