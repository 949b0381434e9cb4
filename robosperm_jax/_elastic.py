"""Finite-difference Euler-Bernoulli tail, clamped at the head and free at the tip (Eq 3, SPEC 1.4).

Lengths are in units of the tail length, so q in [0, 1] on `n_nodes` equally spaced nodes
q_j = j h, h = 1/(n_nodes - 1). Node 0 is clamped (phi = phi' = 0) and carries no unknown; the
unknowns are phi at nodes 1..n_nodes-1.

The bending operator comes from the discrete bending energy (1/2) sum_j omega_j kappa_j^2 with
kappa_j the central second difference: kappa_0 uses the clamped ghost node (phi_-1 = phi_1),
kappa at the tip is zero (free end: phi'' = 0), and omega are trapezoid weights. Its gradient,
divided by the nodes' trapezoid weights, is the standard ghost-node stencil for phi'''' with
both boundary conditions (phi''' = 0 at the tip follows from the variational form), and the
matrix is symmetric positive definite, so the implicit step is well posed.
"""

import numpy as np


def tail_grid(n_nodes):
    """Nodes q (n_nodes,) and trapezoid weights w (n_nodes,), in tail lengths."""
    h = 1.0 / (n_nodes - 1)
    q = np.arange(n_nodes) * h
    w = np.full(n_nodes, h)
    w[0] = w[-1] = h / 2
    return q, w


def curvature_matrix(n_nodes):
    """D2 (n_nodes, n_nodes - 1): kappa at nodes 0..N-1 from phi at nodes 1..N-1 (tip row zero)."""
    n = n_nodes - 1
    h = 1.0 / n
    d2 = np.zeros((n_nodes, n))
    d2[0, 0] = 2.0 / h**2  # clamped: phi_-1 = phi_1, phi_0 = 0
    for j in range(1, n):
        d2[j, j - 1] = -2.0 / h**2
        d2[j, j] = 1.0 / h**2
        if j >= 2:
            d2[j, j - 2] = 1.0 / h**2
    # row n (tip) stays zero: phi'' = 0 at the free end
    return d2


def bending_matrix(n_nodes):
    """A (n, n), SPD: dimensionless nodal elastic force = (E I / L^3) A phi (lengths in L).

    A = D2^T diag(omega) D2, omega the trapezoid weights of kappa (tip weight irrelevant).
    """
    _, w = tail_grid(n_nodes)
    d2 = curvature_matrix(n_nodes)
    return d2.T @ (w[:, None] * d2)


def slope_matrix(n_nodes):
    """S (n_nodes, n_nodes - 1): phi' at every node, second order (clamped: phi'_0 = 0)."""
    n = n_nodes - 1
    h = 1.0 / n
    s = np.zeros((n_nodes, n))
    for j in range(1, n):
        s[j, j] = 1.0 / (2 * h)  # phi_{j+1}
        if j >= 2:
            s[j, j - 2] = -1.0 / (2 * h)  # phi_{j-1}
    s[n, n - 1] = 3.0 / (2 * h)
    s[n, n - 2] = -4.0 / (2 * h)
    if n >= 3:
        s[n, n - 3] = 1.0 / (2 * h)
    return s


def second_difference_matrix(n_nodes):
    """d2/dq2 at nodes 1..N-1 of a tail quantity that vanishes at the clamp (phi, or phi_tt for
    Eq 3's rotary inertia), with zero slope at the free tip."""
    n = n_nodes - 1
    h = 1.0 / n
    m = np.zeros((n, n))
    for i in range(n):
        m[i, i] = -2.0
        if i > 0:
            m[i, i - 1] = 1.0
        if i < n - 1:
            m[i, i + 1] = 1.0
    # Node 1's left neighbour is the clamped node (phi_0 = 0, so its entry simply drops);
    # zero slope at the free tip (ghost value equal to the tip's).
    m[n - 1, n - 1] = -1.0
    return m / h**2
