"""O(n) solves of the beam's step system: block cyclic reduction of the lateral rows
and a Schur complement on the six rigid unknowns.

The lateral rows of `_tails.beam.implicit_solve` couple a node's (phi_y, phi_z) to the nodes at most
two away (the bending stencil is pentadiagonal, the drag is 2x2 per node): ordered node by node
and grouped two nodes at a time, they form a symmetric positive definite block tridiagonal
matrix of 4x4 blocks. It is solved by block cyclic reduction (`block_tridiagonal_solve`):
~log2(n) levels, each vectorised over the blocks, with the blocks' inverses by Gauss-Jordan
sweeps over whole blocks and the small products as broadcast sums, so that each level is a
few fused kernels and no LAPACK call. At these sizes a kernel's fixed cost, not its
arithmetic, sets a step's time: a block-by-block Cholesky (`lax.scan`, an earlier version)
was a chain of n/2 dependent small steps, ~1 us each. `benchmarks/bench_profile.py` measures
both paths per step; `_integrate.make_step` uses this one from `BANDED_FROM` nodes.
"""

import equinox as eqx
import jax
import jax.numpy as jnp
from jax.ad_checkpoint import checkpoint_name
from jaxtyping import Array

BANDED_FROM = 20  # n_nodes from which the beam's step uses the block tridiagonal solve
NODES_PER_BLOCK = 2  # consecutive nodes per block (at least 2: the stencil reaches 2 nodes)
BLOCK = 2 * NODES_PER_BLOCK  # x (phi_y, phi_z)
FACTOR_NAME = "banded_factor"  # `jax.ad_checkpoint.checkpoint_name` of the step's factorisation


def small_spd_solve(a, b):
    """a^-1 b for a (k, k) symmetric positive definite `a`, k small (the step's 6 x 6 Schur
    complement), by `spd_inverse`: no LAPACK call. Differentiated implicitly, like
    `spd_block_solve`: a tangent or cotangent costs one product with the inverse (named
    `FACTOR_NAME`), not the transposed Gauss-Jordan sweeps."""
    inv = checkpoint_name(spd_inverse(jax.lax.stop_gradient(a)), FACTOR_NAME)
    return jax.lax.custom_linear_solve(lambda x: _mm(a, x), b,
                                       solve=lambda _, r: _mm(inv, r), symmetric=True)


def _mm(a, b):
    """a @ b for small matrices as a broadcast product and sum, which XLA fuses with the
    surrounding elementwise work (a dot per 4x4 product costs more than its arithmetic)."""
    return jnp.sum(a[..., :, :, None] * b[..., None, :, :], axis=-2)


def spd_inverse(a):
    """(..., k, k) inverses of symmetric positive definite blocks by in-place Gauss-Jordan
    elimination (no pivoting: an SPD matrix's pivots are its positive Schur complements).
    Each of the k eliminations is one elementwise expression over the whole block, which XLA
    fuses into one kernel (unrolled scalar formulas become one kernel per entry)."""
    k = a.shape[-1]
    eye = jnp.eye(k, dtype=bool)
    for j in range(k):
        p = a[..., j:j + 1, j:j + 1]
        col, row = a[..., :, j:j + 1], a[..., j:j + 1, :]
        is_row, is_col = eye[j][:, None], eye[j][None, :]
        a = jnp.where(is_row & is_col, 1.0 / p,
                      jnp.where(is_row, row / p,
                                jnp.where(is_col, -col / p, a - col * row / p)))
    return a


def _swap(m):
    return jnp.swapaxes(m, -1, -2)


class _Level(eqx.Module):
    """One level of the block cyclic reduction of `block_tridiagonal_factor`: what the
    right-hand side's elimination and back substitution need (matrices only)."""

    inv: Array  # (k, b, b) inverses of the odd blocks' diagonals
    a_t: Array  # (k, b, b) A_k^T, A_k = T_{2k+1, 2k} (odd block k to its left even block)
    b_t: Array  # (k, b, b) B_k^T, B_k = T_{2k+1, 2k+2} (to its right even block)
    p: Array  # (k, b, b) inv_k A_k
    q: Array  # (k, b, b) inv_k B_k
    padded: bool = eqx.field(static=True)  # an inert last block was added at this level


def block_tridiagonal_factor(diag, sub):
    """The block cyclic reduction of a symmetric positive definite block tridiagonal T
    (`diag` (nb, b, b) its diagonal blocks T_ii, `sub` (nb, b, b) the blocks below them,
    sub[i] = T_{i, i-1}, sub[0] unused), for `block_tridiagonal_substitute`.

    The odd-numbered blocks are eliminated all at once, which leaves a block tridiagonal
    system on the even-numbered ones (their Schur complement: symmetric positive definite
    again, so no pivoting is needed), and so on until two blocks remain. That is ~log2(nb)
    levels of work vectorised over the blocks (a few fused kernels each) where a
    block-by-block Cholesky is a chain of nb dependent small steps: a kernel's fixed cost,
    not its arithmetic, sets the step's time at these sizes (`benchmarks/bench_profile.py`).
    Returns (the levels, the inverse of the last one or two blocks' dense matrix): all that
    depends on T alone, so that a second right-hand side (a tangent, a cotangent: the step's
    linearisation solves with the same matrix) costs only the substitutions. The block
    inverses are named `FACTOR_NAME`: a stored period keeps them (the Gauss-Jordan sweeps)
    and recomputes the products from them (measured no slower than keeping those too, at
    half the memory; `_integrate.STORED_STEP_POLICY`)."""
    levels = []
    while diag.shape[0] > 2:
        nb, b, _ = diag.shape
        padded = nb % 2 == 0
        if padded:  # an inert last block (identity, uncoupled) makes the count odd
            diag = jnp.concatenate([diag, jnp.eye(b, dtype=diag.dtype)[None]])
            sub = jnp.concatenate([sub, jnp.zeros((1, b, b), sub.dtype)])
        # Odd block k (global 2k + 1) couples to the even blocks 2k (by A_k = T_{2k+1, 2k})
        # and 2k + 2 (by B_k = T_{2k+1, 2k+2} = T_{2k+2, 2k+1}^T).
        inv = checkpoint_name(spd_inverse(diag[1::2]), FACTOR_NAME)
        a_blk, b_blk = sub[1::2], _swap(sub[2::2])
        p, q = _mm(inv, a_blk), _mm(inv, b_blk)
        a_t, b_t = _swap(a_blk), _swap(b_blk)
        # Even block k's Schur complement: -A_k^T inv_k A_k from its right odd neighbour and
        # -B_{k-1}^T inv_{k-1} B_{k-1} from its left one.
        zero = jnp.zeros((1, b, b), diag.dtype)
        diag = (diag[::2] - jnp.concatenate([_mm(a_t, p), zero])
                - jnp.concatenate([zero, _mm(b_t, q)]))
        sub = -jnp.concatenate([zero, _mm(b_t, p)])  # T'_{k, k-1} = -B_{k-1}^T inv A_{k-1}
        levels.append(_Level(inv=inv, a_t=a_t, b_t=b_t, p=p, q=q, padded=padded))
    nb, b, _ = diag.shape
    full = diag[0] if nb == 1 else jnp.block([[diag[0], sub[1].T], [sub[1], diag[1]]])
    return tuple(levels), checkpoint_name(spd_inverse(full), FACTOR_NAME)


def block_tridiagonal_substitute(factor, rhs):
    """x with T x = rhs (rhs (nb, b, r)) from `block_tridiagonal_factor(T)`: the right-hand
    side eliminated level by level, one small dense product, back substitution."""
    levels, last = factor
    kept = []  # (blocks before the level's padding, inv_k r_k)
    for lv in levels:  # elimination of the odd blocks' right-hand sides
        nb = rhs.shape[0]
        if lv.padded:
            rhs = jnp.concatenate([rhs, jnp.zeros((1,) + rhs.shape[1:], rhs.dtype)])
        s = _mm(lv.inv, rhs[1::2])
        zero = jnp.zeros((1,) + rhs.shape[1:], rhs.dtype)
        rhs = (rhs[::2] - jnp.concatenate([_mm(lv.a_t, s), zero])
               - jnp.concatenate([zero, _mm(lv.b_t, s)]))
        kept.append((nb, s))
    nb, b = rhs.shape[:2]
    x = _mm(last, rhs.reshape(nb * b, -1)).reshape(rhs.shape)
    for lv, (nb, s) in zip(reversed(levels), reversed(kept), strict=True):
        x_o = s - _mm(lv.p, x[:-1]) - _mm(lv.q, x[1:])  # x_odd = inv (r - A x_l - B x_r)
        interleaved = jnp.stack([x[:-1], x_o], axis=1).reshape((-1,) + x.shape[1:])
        x = jnp.concatenate([interleaved, x[-1:]])[:nb]  # [:nb]: the inert block dropped
    return x


def block_tridiagonal_solve(diag, sub, rhs):
    """x with T x = rhs for a symmetric positive definite block tridiagonal T (`diag`, `sub`
    as in `block_tridiagonal_factor`, `rhs` (nb, b, r)): block cyclic reduction."""
    return block_tridiagonal_substitute(block_tridiagonal_factor(diag, sub), rhs)


def block_tridiagonal_matvec(diag, sub, x):
    """T x for the block tridiagonal T of `block_tridiagonal_solve` (x (nb, b, r))."""
    zero = jnp.zeros_like(x[:1])
    below = _mm(sub[1:], x[:-1])  # T_{i, i-1} x_{i-1}
    above = _mm(_swap(sub[1:]), x[1:])  # T_{i, i+1} x_{i+1} = T_{i+1, i}^T x_{i+1}
    return (_mm(diag, x) + jnp.concatenate([zero, below])
            + jnp.concatenate([above, zero]))


def spd_block_solve(diag, sub, rhs):
    """`block_tridiagonal_solve`, differentiated implicitly: a tangent or cotangent costs the
    substitutions of one more solve with the same factorisation (the matrix is symmetric),
    and the matrix's cotangent comes through `block_tridiagonal_matvec`, where reverse mode
    through the cyclic reduction's levels would store and transpose every level (measured: a
    gradient 2x the cost). The factorisation's block inverses are named `FACTOR_NAME`, so
    that a checkpoint policy can keep them (`_integrate.STORED_STEP_POLICY`) instead of
    refactorising."""
    fixed = jax.lax.stop_gradient((diag, sub))
    factor = block_tridiagonal_factor(*fixed)
    return jax.lax.custom_linear_solve(
        lambda x: block_tridiagonal_matvec(diag, sub, x), rhs,
        solve=lambda _, r: block_tridiagonal_substitute(factor, r), symmetric=True)


class BandedElastic(eqx.Module):
    """The elastic operator diag(E, E) of both lateral components in node-major 4x4 blocks,
    two nodes per block (the last block padded with an inert node when n is odd)."""

    diag: Array  # (nb, 4, 4)
    sub: Array  # (nb, 4, 4), sub[i] couples block i to block i - 1
    n: int = eqx.field(static=True)  # lateral nodes (unknowns per component)

    @staticmethod
    def from_dense(elastic):
        """From the (n, n) pentadiagonal operator (`_tails.beam.elastic_operator`, no Timoshenko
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
