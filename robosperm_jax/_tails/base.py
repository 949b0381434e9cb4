"""The interface every tail model implements (`AbstractTail`), and the regridding helper
they share."""

import abc
from typing import ClassVar

import equinox as eqx
import numpy as np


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
        interface of `_tails.beam.implicit_solve` (`_integrate.make_step` calls it)."""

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


def interpolate(qa, qb):
    """(len(qb), len(qa)) linear interpolation from points qa to qb (constant outside)."""
    eye = np.eye(len(qa))
    return np.stack([np.interp(qb, qa, eye[:, j]) for j in range(len(qa))], axis=1)
