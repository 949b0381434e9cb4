"""O(n) solves of the beam's step system at high resolution (issue 5): block tridiagonal
Cholesky of the lateral rows and a Schur complement on the six rigid unknowns.

The lateral rows of `_model.implicit_solve` couple a node's (phi_y, phi_z) to the nodes at most
two away (the bending stencil is pentadiagonal, the drag is 2x2 per node): ordered node by node
and grouped two nodes at a time, they form a symmetric positive definite block tridiagonal
matrix of 4x4 blocks. Its Cholesky factor is computed block by block (`lax.scan`, O(n)), with
the 4x4 factorisations and inverses written out as elementwise formulas: they vectorise under
`vmap` and need no LAPACK call per block, and the small products are written as broadcast
sums so that each block's work fuses into a few kernels. Measured per step
(`benchmarks/bench_profile.py`, 2-core CPU): 3.2 ms dense against 0.28 ms banded at the
paper's 250 nodes (11.5x); at 48 nodes 69 against 51 us; at the default 24 nodes the dense
LAPACK call is faster (24 against 37 us), so `_integrate.make_step` uses this path from
`BANDED_FROM` nodes.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jaxtyping import Array

BANDED_FROM = 48  # n_nodes from which the beam's step uses the block tridiagonal solve
NODES_PER_BLOCK = 2  # consecutive nodes per block (at least 2: the stencil reaches 2 nodes)
BLOCK = 2 * NODES_PER_BLOCK  # x (phi_y, phi_z)


def small_cholesky(a):
    """Lower Cholesky factor of (..., k, k) symmetric positive definite matrices, k small and
    static, as unrolled elementwise formulas."""
    k = a.shape[-1]
    low = [[None] * k for _ in range(k)]
    for j in range(k):
        d = a[..., j, j]
        for m in range(j):
            d = d - low[j][m] ** 2
        low[j][j] = jnp.sqrt(d)
        for i in range(j + 1, k):
            t = a[..., i, j]
            for m in range(j):
                t = t - low[i][m] * low[j][m]
            low[i][j] = t / low[j][j]
    return _assemble_lower(low, a)


def small_lower_inverse(low):
    """Inverse of (..., k, k) lower triangular matrices by unrolled forward substitution."""
    k = low.shape[-1]
    inv = [[None] * k for _ in range(k)]
    for j in range(k):
        inv[j][j] = 1.0 / low[..., j, j]
        for i in range(j + 1, k):
            t = low[..., i, j] * inv[j][j]
            for m in range(j + 1, i):
                t = t + low[..., i, m] * inv[m][j]
            inv[i][j] = -t / low[..., i, i]
    return _assemble_lower(inv, low)


def _assemble_lower(entries, like):
    k = like.shape[-1]
    zero = jnp.zeros_like(like[..., 0, 0])
    return jnp.stack([jnp.stack([entries[i][j] if j <= i else zero for j in range(k)], axis=-1)
                      for i in range(k)], axis=-2)


def _mm(a, b):
    """a @ b for small matrices as a broadcast product and sum, which XLA fuses with the
    surrounding elementwise work (a dot per 4x4 product costs more than its arithmetic)."""
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def block_tridiagonal_solve(diag, sub, rhs):
    """x with T x = rhs for a symmetric positive definite block tridiagonal T.

    `diag` (nb, b, b) the diagonal blocks T_ii, `sub` (nb, b, b) the blocks below them,
    sub[i] = T_{i, i-1} (sub[0] unused), `rhs` (nb, b, r). Block Cholesky T = L L^T with
    L_ii L_ii^T = T_ii - C_i C_i^T, C_i = T_{i,i-1} L_{i-1,i-1}^-T, then the two triangular
    sweeps."""
    nb, b, r = rhs.shape
    swap = lambda m: jnp.swapaxes(m, -1, -2)  # noqa: E731

    def forward(carry, blocks):
        inv_prev, y_prev = carry
        t_ii, t_sub, r_i = blocks
        c = _mm(t_sub, swap(inv_prev))
        inv = small_lower_inverse(small_cholesky(t_ii - _mm(c, swap(c))))
        y = _mm(inv, r_i - _mm(c, y_prev))
        return (inv, y), (inv, c, y)

    init = (jnp.zeros((b, b), rhs.dtype), jnp.zeros((b, r), rhs.dtype))
    _, (inv, c, y) = jax.lax.scan(forward, init, (diag, sub, rhs))
    c_next = jnp.concatenate([c[1:], jnp.zeros((1, b, b), c.dtype)])

    def backward(x_next, blocks):
        inv_i, c_i1, y_i = blocks
        x = _mm(swap(inv_i), y_i - _mm(swap(c_i1), x_next))
        return x, x

    _, x = jax.lax.scan(backward, jnp.zeros((b, r), rhs.dtype), (inv, c_next, y), reverse=True)
    return x


class BandedElastic(eqx.Module):
    """The elastic operator diag(E, E) of both lateral components in node-major 4x4 blocks,
    two nodes per block (the last block padded with an inert node when n is odd)."""

    diag: Array  # (nb, 4, 4)
    sub: Array  # (nb, 4, 4), sub[i] couples block i to block i - 1
    n: int = eqx.field(static=True)  # lateral nodes (unknowns per component)

    @staticmethod
    def from_dense(elastic):
        """From the (n, n) pentadiagonal operator (`_model.elastic_operator`, no Timoshenko
        terms: those make it dense)."""
        n = elastic.shape[0]
        nb = -(-n // NODES_PER_BLOCK)
        size = nb * NODES_PER_BLOCK
        pad = jnp.zeros((size, size), elastic.dtype).at[:n, :n].set(elastic)
        pad = pad.at[n:, n:].add(jnp.eye(size - n, dtype=elastic.dtype))  # inert nodes
        node_major = jnp.kron(pad, jnp.eye(2, dtype=elastic.dtype))
        blocks = node_major.reshape(nb, BLOCK, nb, BLOCK)
        idx = jnp.arange(nb)
        diag = blocks[idx, :, idx, :]
        sub = jnp.concatenate([jnp.zeros((1, BLOCK, BLOCK), elastic.dtype),
                               blocks[idx[1:], :, idx[1:] - 1, :]])
        return BandedElastic(diag=diag, sub=sub, n=n)

    def to_blocks(self, nodal):
        """(n, 2, ...) node-major values -> (nb, 4, ...) blocks (padding with zeros)."""
        nb = self.diag.shape[0]
        pad = jnp.zeros((nb * NODES_PER_BLOCK - self.n,) + nodal.shape[1:], nodal.dtype)
        full = jnp.concatenate([nodal, pad], axis=0)
        return full.reshape((nb, BLOCK) + nodal.shape[2:])

    def from_blocks(self, blocks):
        """(nb, 4, ...) -> (n, 2, ...)."""
        nb = blocks.shape[0]
        return blocks.reshape((nb * NODES_PER_BLOCK, 2) + blocks.shape[2:])[:self.n]

    def drag_blocks(self, k_ll):
        """(nb, 4, 4) block diagonal of the per-node 2x2 drag blocks `k_ll` (n, 2, 2)."""
        nb = self.diag.shape[0]
        k = jnp.concatenate([k_ll, jnp.zeros((nb * NODES_PER_BLOCK - self.n, 2, 2),
                                             k_ll.dtype)])
        out = jnp.zeros((nb, BLOCK, BLOCK), k_ll.dtype)
        for m in range(NODES_PER_BLOCK):
            out = out.at[:, 2 * m:2 * m + 2, 2 * m:2 * m + 2].set(k[m::NODES_PER_BLOCK])
        return out
