"""Resistive-force theory of the tail and the head's resistance (paper Eqs 5, 9-13, SPEC 1.3, 1.5)."""

import jax.numpy as jnp


def rft_coefficients(robot, fluid):
    """Tangential and normal drag per unit length, Pa s (Eq 5, read as in SPEC 5).

    C_t = 2 pi mu / (ln(L/r) - 0.807),  C_n = C_b = 4 pi mu / (ln(L/r) + 0.193).
    """
    log = jnp.log(robot.tail_length / robot.tail_radius)
    c_t = 2 * jnp.pi * fluid.viscosity / (log - 0.807)
    c_n = 4 * jnp.pi * fluid.viscosity / (log + 0.193)
    return c_t, c_n


def head_resistance(robot, fluid):
    """Slender prolate-spheroid resistances in head axes (Eqs 12-13 with semi-axes, SPEC 1.5).

    Returns (D_x, D_yz) in N s/m and (N_x, N_yz) in N m s; the fluid force and torque at the
    head centre are -diag(D) U_h and -diag(N) Omega.
    """
    a, b = robot.head_semi_axes
    mu = fluid.viscosity
    ell = jnp.log(2 * a / b)
    d_x = 4 * jnp.pi * mu * a / (ell - 0.5)  # Eq 12
    d_yz = 8 * jnp.pi * mu * a / (ell + 0.5)  # Eq 12
    n_x = 16.0 / 3.0 * jnp.pi * mu * a * b**2  # Eq 13
    n_yz = 8.0 / 3.0 * jnp.pi * mu * a**3 / (ell - 0.5)  # Eq 13, a^3 restored (SPEC 5)
    return (d_x, d_yz), (n_x, n_yz)
