"""Tail models: what the tail's unknowns are and how one implicit step solves for them.

A tail model is a strategy (`AbstractTail`): everything that differs between the paper's
small-deflection beam and the large-deflection rod lives in its class, and the rest of the
library (the BDF step of `_integrate`, the drivers, the error control) calls these methods
without asking which model it has. Both keep the state's shape: (N - 1, 2) unknowns per
instant, the beam's lateral deflections phi at nodes 1..N-1 (Eqs 1-3), the rod's link
angles psi (`_rod`), which the same BDF formulas advance.

`SimConfig(tail_model=...)` takes an instance or its name ("small_deflection", "rod");
`SimConfig.tail` is the instance.
"""

import abc
from typing import ClassVar

import equinox as eqx
import jax.numpy as jnp
import numpy as np

from . import _rod
from ._banded import BANDED_FROM, BandedElastic
from ._model import elastic_operator, implicit_solve


class AbstractTail(eqx.Module):
    """A tail model. Subclasses set `name` and implement the methods below; they hold no
    data (a model is chosen, not parameterised: the robot's parameters are in `Robot`)."""

    name: ClassVar[str]

    @abc.abstractmethod
    def operator(self, s, grid, timoshenko: bool):
        """What the step needs of the elasticity, built once per run (None if nothing)."""

    @abc.abstractmethod
    def solver(self, s, field, grid, operator, inertia: bool, banded: bool | None):
        """The step's implicit solve, `solve(beta, t, rot, hist_phi, hist_theta, theta_ex,
        x_ex, phi_ex, acc, hold, omega) -> (phi, V, Omega, theta, holder, tail_force)`, the
        interface of `_model.implicit_solve` (`_integrate.make_step` calls it)."""

    @abc.abstractmethod
    def body_shapes(self, grid, phi):
        """(S, N, 3) tail nodes in the body frame (tail lengths) from unknowns (S, N-1, 2)."""

    @abc.abstractmethod
    def slopes(self, grid, phi):
        """(S, k) the tail's slope |d(lateral)/dq| along it, -, from unknowns (S, N-1, 2)."""

    #: Whether the model is valid at any slope (no `Status.large_slope` check).
    exact_at_any_slope: ClassVar[bool] = False

    @abc.abstractmethod
    def unknown_positions(self, n_nodes: int):
        """(N - 1,) positions q (tail lengths) the unknowns belong to."""

    @abc.abstractmethod
    def interpolation_matrix(self, n_from: int, n_to: int):
        """(n_to - 1, n_from - 1) NumPy matrix carrying the unknowns to another node count
        (`_accuracy.regrid`): a start guess, not a solution."""

    def check(self, config) -> None:
        """Raise a ValueError for options of `config` this model does not support."""


class Beam(AbstractTail):
    """The paper's small-deflection Euler-Bernoulli beam (Eqs 1-3): the graph
    p = [-q, phi_y, phi_z] clamped at the head, with the Timoshenko-Rayleigh terms of Eq 3
    where `SimConfig.timoshenko`. Valid while the slope stays small (`Status.large_slope`
    past 1)."""

    name: ClassVar[str] = "small_deflection"

    def operator(self, s, grid, timoshenko):
        return elastic_operator(s, grid, timoshenko=timoshenko)

    def solver(self, s, field, grid, operator, inertia, banded):
        if banded is None:
            # O(n) at high resolution; the nonlocal drag couples every node (dense).
            banded = grid.q.shape[0] >= BANDED_FROM and not inertia and s.hydro.local
        if banded:
            elastic2 = BandedElastic.from_dense(operator)
        else:
            zero = jnp.zeros_like(operator)
            elastic2 = jnp.block([[operator, zero], [zero, operator]])  # phi_y, phi_z

        def solve(beta, t, rot, hist_phi, hist_th, th_ex, x_ex, phi_ex, acc, hold, omega):
            return implicit_solve(s, field, grid, elastic2, beta, t, rot, hist_phi, hist_th,
                                  th_ex, x_ex, phi_ex, acc, hold=hold, omega=omega)
        return solve

    def body_shapes(self, grid, phi):
        lateral = jnp.concatenate([jnp.zeros((phi.shape[0], 1, 2), phi.dtype), phi], axis=1)
        axial = jnp.broadcast_to(-grid.q[None, :, None], lateral.shape[:2] + (1,))
        return jnp.concatenate([axial, lateral], axis=2)

    def slopes(self, grid, phi):
        # The model's own dphi/dq at the nodes (Grid.slope; 0 at the clamp).
        return jnp.linalg.norm(jnp.einsum("jn,snc->sjc", grid.slope, phi), axis=-1)

    def unknown_positions(self, n_nodes):
        return np.arange(1, n_nodes) / (n_nodes - 1)

    def interpolation_matrix(self, n_from, n_to):
        # Deflections, zero at the clamp (q = 0): interpolated with that zero.
        qa = np.concatenate([[0.0], self.unknown_positions(n_from)])
        return _interpolate(qa, self.unknown_positions(n_to))[:, 1:]

    def check(self, config):
        if config.solver == "banded" and (config.timoshenko or not config.hydro.local):
            raise ValueError("SimConfig.solver = 'banded' needs the small-deflection beam without "
                             "Timoshenko terms, under RFT (their elastic operator is dense; the "
                             "nonlocal drag is dense)")


class Rod(AbstractTail):
    """The inextensible, geometrically exact Kirchhoff rod of `_rod`: valid at any
    deflection short of folding (no slope limit)."""

    name: ClassVar[str] = "rod"
    exact_at_any_slope: ClassVar[bool] = True

    def operator(self, s, grid, timoshenko):
        return None  # the rod evaluates its elasticity at every step

    def solver(self, s, field, grid, operator, inertia, banded):
        def solve(beta, t, rot, hist_phi, hist_th, th_ex, x_ex, phi_ex, acc, hold, omega):
            return _rod.implicit_solve(s, field, grid, beta, t, rot, hist_phi, hist_th, th_ex,
                                       x_ex, phi_ex, hold=hold, omega=omega)
        return solve

    def body_shapes(self, grid, phi):
        return _rod.nodes(phi)

    def slopes(self, grid, phi):
        # The graph slope |t_lateral| / (-t_x) of the links (infinite past 90 degrees).
        t = _rod.tangents(phi)
        across = jnp.linalg.norm(t[..., 1:], axis=-1)
        ahead = -t[..., 0] > 0
        return jnp.where(ahead, across / jnp.where(ahead, -t[..., 0], 1.0), jnp.inf)

    def unknown_positions(self, n_nodes):
        m = n_nodes - 1
        return (np.arange(1, m + 1) - 0.5) / m  # the link midpoints

    def interpolation_matrix(self, n_from, n_to):
        # Link angles, held constant beyond the first and last midpoints.
        return _interpolate(self.unknown_positions(n_from), self.unknown_positions(n_to))

    def check(self, config):
        if config.solver == "banded":
            raise ValueError("SimConfig.solver = 'banded' needs the small-deflection beam without "
                             "Timoshenko terms, under RFT (the rod's system is dense)")
        if config.timoshenko:
            raise ValueError("SimConfig.timoshenko = True needs tail_model = 'small_deflection' "
                             "(Eq 3's Timoshenko-Rayleigh terms belong to the beam model)")


def _interpolate(qa, qb):
    """(len(qb), len(qa)) linear interpolation from points qa to qb (constant outside)."""
    eye = np.eye(len(qa))
    return np.stack([np.interp(qb, qa, eye[:, j]) for j in range(len(qa))], axis=1)


TAILS = {tail.name: tail for tail in (Beam(), Rod())}


def as_tail(tail_model) -> AbstractTail:
    """The tail model named or given by `SimConfig.tail_model`."""
    if isinstance(tail_model, AbstractTail):
        return tail_model
    if tail_model in TAILS:
        return TAILS[tail_model]
    raise ValueError(f"SimConfig.tail_model = {tail_model!r} is invalid: valid values are "
                     f"{', '.join(map(repr, TAILS))} or an AbstractTail")
