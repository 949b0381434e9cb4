"""The swimming speed of a prescribed stroke: the instantaneous force-free problem at every
sample of one period of measured (or simulated) tail shapes (SPEC 1.3, 1.5, 1.6).

Given the body-frame tail shape p_k(t) at S instants of one period, the body moves rigidly with
the junction velocity V and the angular velocity Omega (body frame) that make the fluid's force
on the whole robot balance its buoyant weight (Eq 7 without the magnetic terms):
- the tail, by resistive-force theory (Eq 5): f_k = -K_k (V + Omega x p_k + dp_k/dt),
  K = C_t t t^T + C_n (I - t t^T), integrated along the tail with |dp/dq| dq (SPEC 1.3);
- the head (Eqs 9-13, or the exact spheroid, `head_resistance`): -D (V + Omega x c_h) at its
  centre c_h and the torque -N Omega;
- or, with `hydrodynamics="nonlocal"` (or a `Nonlocal`), regularized Stokeslets on the head's
  surface and along the tail, coupled both ways (`_hydrodynamics.stokeslets`), which give the same
  (6, 6) resistance and stroke load in place of the two above.
With `orientation` the head's rotation is prescribed (whatever torque the field applies closes
the torque balance) and the force balance gives V. Without it the motion is also torque-free,
and the orientation is integrated from Omega (fourth-order Magnus); the lab frame is then the
first sample's body frame and gravity, whose direction it does not know, is left out.

Time derivatives are sixth-order finite differences over the samples (one-sided at the ends),
which need not repeat in the body frame (a helical stroke rolls about the head axis); tangents
are second-order differences along the nodes, as in the simulator (`_tails.beam.geometry`).
"""

import equinox as eqx
import jax
import jax.numpy as jnp
import numpy as np
from jaxtyping import Array, Float

from ._hydrodynamics import as_hydrodynamics
from ._hydrodynamics.resistance import tail_geometry
from ._rotation import expm_so3

_STENCIL = 7  # points of the time-difference stencils: sixth order


class StrokeResult(eqx.Module):
    """The motion a prescribed stroke produces. Lab frame; for a stroke without `orientation`
    the lab frame is the body frame of its first sample."""

    mean_speed: Array  # m/s, net head-centre displacement over the period along `heading`
    mean_velocity: Array  # (3,) m/s, net head-centre displacement over the period / period
    heading: Array  # (3,) unit: the head axis averaged over the period
    velocity: Array  # (S, 3) m/s, the head centre's velocity at each sample, lab
    angular_velocity: Array  # (S, 3) rad/s, body frame
    orientation: Array  # (S, 3, 3) lab <- body (given, or integrated)


def _fornberg(offsets, order=1):
    """Finite-difference weights at 0 for the derivative `order` from points at `offsets`
    (Fornberg 1988)."""
    x = np.asarray(offsets, float)
    n = len(x)
    c = np.zeros((n, order + 1))
    c1, c4 = 1.0, x[0]
    c[0, 0] = 1.0
    for i in range(1, n):
        mn = min(i, order)
        c2, c5, c4 = 1.0, c4, x[i]
        for j in range(i):
            c3 = x[i] - x[j]
            c2 *= c3
            if j == i - 1:
                for k in range(mn, 0, -1):
                    c[i, k] = c1 * (k * c[i - 1, k - 1] - c5 * c[i - 1, k]) / c2
                c[i, 0] = -c1 * c5 * c[i - 1, 0] / c2
            for k in range(mn, 0, -1):
                c[j, k] = (c4 * c[j, k] - k * c[j, k - 1]) / c3
            c[j, 0] = c4 * c[j, 0] / c3
        c1 = c2
    return c[:, order]


def time_derivative_matrix(n_samples):
    """(S, S) d/dt on S equally spaced samples, per unit sample spacing: centred 7-point
    stencils inside, the nearest 7 samples one-sided at the ends (sixth order)."""
    width = min(_STENCIL, n_samples)
    d = np.zeros((n_samples, n_samples))
    for i in range(n_samples):
        start = min(max(i - width // 2, 0), n_samples - width)
        cols = np.arange(start, start + width)
        d[i, cols] = _fornberg(cols - i)
    return d


def _magnus_step(omega_0, omega_1, omega_2, omega_3, dt):
    """exp of the fourth-order Magnus exponent of dR/dt = R [Omega]x over one sample interval,
    Omega at the Gauss points from the cubic through four samples around the interval."""
    # Python floats (weakly typed), so that a float32 stroke stays float32 under x64.
    root3 = 3.0**0.5
    g1, g2 = 0.5 - root3 / 6, 0.5 + root3 / 6

    def cubic(u):  # Lagrange through u = -1, 0, 1, 2
        w = [-u * (u - 1) * (u - 2) / 6, (u + 1) * (u - 1) * (u - 2) / 2,
             -(u + 1) * u * (u - 2) / 2, (u + 1) * u * (u - 1) / 6]
        return w[0] * omega_0 + w[1] * omega_1 + w[2] * omega_2 + w[3] * omega_3

    a1, a2 = cubic(g1), cubic(g2)
    exponent = 0.5 * dt * (a1 + a2) + root3 / 12 * dt**2 * jnp.cross(a1, a2)
    return expm_so3(exponent)


def _integrate_orientation(omega, dt):
    """R (S, 3, 3) from R_0 = I and body angular velocities `omega` (S, 3) at the samples."""
    padded = jnp.concatenate([2 * omega[:1] - omega[1:2], omega,
                              2 * omega[-1:] - omega[-2:-1]], axis=0)  # linear end extension
    steps = jax.vmap(_magnus_step, in_axes=(0, 0, 0, 0, None))(
        padded[:-3], padded[1:-2], padded[2:-1], padded[3:], dt)

    def advance(r, step):
        r = r @ step
        return r, r

    eye = jnp.eye(3, dtype=omega.dtype)
    _, rs = jax.lax.scan(advance, eye, steps)
    return jnp.concatenate([eye[None], rs], axis=0)


def stroke_speed(robot, fluid, times: Float[Array, " S"], tail_shapes: Float[Array, "S N 3"],
                 orientation: Float[Array, "S 3 3"] | None = None, hydrodynamics="rft",
                 head_model="exact", gravity=True) -> StrokeResult:
    """The speed of a prescribed stroke: the force-free (and, without `orientation`,
    torque-free) motion of the robot whose tail takes the given shapes.

    **Arguments:**
    - `robot`, `fluid`: the `Robot` (its head and tail radius enter; its elasticity and moment
      do not) and the `Fluid`.
    - `times`: (S,) s, one period sampled at equal intervals, both ends included.
    - `tail_shapes`: (S, N, 3) m, the tail's node positions in the body frame (head axis x,
      junction at the origin, tail along -x), as in `Result.tail_shape`.
    - `orientation`: (S, 3, 3) lab <- body rotations, as in `Result.orientation`, or None.
      With it the head's rotation is prescribed; without it the motion is torque-free too.
    - `hydrodynamics`: `"rft"`, the tail's resistive-force theory (Eq 5) beside the head's
      resistance; `"nonlocal"`, regularized Stokeslets on the head's surface and along the
      tail with the head-tail interaction (`Nonlocal()`'s default resolution); or any
      `AbstractHydrodynamics` (a `Nonlocal` with its own resolution, an `RFT` subclass),
      whose `stroke_resistance` is used.
    - `head_model`: `"exact"` or `"paper"` (`head_resistance`), for local models only.
    - `gravity`: include the buoyant weights of head and tail (needs `orientation`, which
      says where down is; lab z is up). Default True.

    **Returns:** a `StrokeResult`; `mean_speed` in m/s.
    """
    hydrodynamics = as_hydrodynamics(hydrodynamics)
    times = jnp.asarray(times)
    shapes = jnp.asarray(tail_shapes, times.dtype)
    if shapes.ndim != 3 or shapes.shape[-1] != 3 or shapes.shape[0] != times.shape[0]:
        raise ValueError(f"tail_shapes must be (S, N, 3) with S = len(times) = {times.shape[0]}, "
                         f"got {shapes.shape}")
    n_samples, n_nodes = shapes.shape[:2]
    if n_samples < _STENCIL or n_nodes < 3:
        raise ValueError(f"stroke_speed needs at least {_STENCIL} samples and 3 nodes, got "
                         f"{n_samples} and {n_nodes}")
    return _stroke_speed(robot, fluid, times, shapes, orientation, hydrodynamics, head_model,
                         bool(gravity))


# One compiled program per stroke size and options: run op by op, its hundred-odd operations
# would each be compiled by themselves on a first call.
@eqx.filter_jit
def _stroke_speed(robot, fluid, times, shapes, orientation, hydrodynamics, head_model, gravity):
    n_samples = shapes.shape[0]
    period = times[-1] - times[0]
    dt = period / (n_samples - 1)
    deriv = jnp.asarray(time_derivative_matrix(n_samples), times.dtype) / dt
    shape_rate = jnp.einsum("st,tnk->snk", deriv, shapes)
    a = robot.head_semi_axes[0]
    c_h = jnp.stack([a, 0.0 * a, 0.0 * a]).astype(times.dtype)
    resist, stroke_load = hydrodynamics.stroke_resistance(robot, fluid, shapes, shape_rate,
                                                          head_model)

    if orientation is None:
        xi = jnp.linalg.solve(resist, stroke_load[..., None])[..., 0]  # force- and torque-free
        omega = xi[:, 3:]
        rot = _integrate_orientation(omega, dt)
    else:
        rot = jnp.asarray(orientation, times.dtype)
        rot_rate = jnp.einsum("st,tij->sij", deriv, rot)
        skew = jnp.einsum("sji,sjk->sik", rot, rot_rate)  # R^T dR/dt = [Omega]x
        omega = 0.5 * jnp.stack([skew[:, 2, 1] - skew[:, 1, 2], skew[:, 0, 2] - skew[:, 2, 0],
                                 skew[:, 1, 0] - skew[:, 0, 1]], axis=1)
        load = stroke_load[:, :3] - jnp.einsum("sab,sb->sa", resist[:, :3, 3:], omega)
        if gravity:
            down = jnp.einsum("sji,j->si", rot, jnp.array([0.0, 0.0, -1.0], times.dtype))
            g = fluid.gravity
            head_w = (robot.head_density - fluid.density) * robot.head_volume * g
            _, dl = jax.vmap(tail_geometry)(shapes)
            tail_w = (robot.tail_density - fluid.density) * robot.cross_section_area * g
            load = load + (head_w + tail_w * jnp.sum(dl, axis=1))[:, None] * down
        v = jnp.linalg.solve(resist[:, :3, :3], load[..., None])[..., 0]
        xi = jnp.concatenate([v, omega], axis=1)
    v, omega = xi[:, :3], xi[:, 3:]
    u_head_body = v + jnp.cross(omega, jnp.broadcast_to(c_h, v.shape))
    u_head = jnp.einsum("sij,sj->si", rot, u_head_body)
    # Trapezoid over the period: the lab velocity repeats, so this is spectrally accurate.
    weights = jnp.ones(n_samples, times.dtype).at[0].set(0.5).at[-1].set(0.5) * dt
    mean_velocity = jnp.sum(weights[:, None] * u_head, axis=0) / period
    axis = jnp.sum(weights[:, None] * rot[:, :, 0], axis=0)
    heading = axis / jnp.linalg.norm(axis)
    return StrokeResult(mean_speed=mean_velocity @ heading, mean_velocity=mean_velocity,
                        heading=heading, velocity=u_head, angular_velocity=omega,
                        orientation=rot)
