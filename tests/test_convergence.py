"""Convergence orders of the mean speed in time and in space (SPEC 2)."""

import numpy as np
import pytest

import robosperm_jax as rsj
from helpers import speed

FLUID = rsj.Fluid(viscosity=1.0, gravity=0.0)
FIELD = rsj.PlanarField(frequency=1.0)


def _config(n_nodes, steps):
    return rsj.SimConfig(n_nodes=n_nodes, steps_per_cycle=steps, shapes_per_cycle=16,
                         n_cycles=1, n_transient=2)


@pytest.mark.slow
def test_second_order_in_time():
    # Order from three halvings of dt (Richardson): |u(h) - u(h/2)| / |u(h/2) - u(h/4)| = 2^p.
    # Below ~512 steps per cycle the error is pre-asymptotic (and tiny: ~1e-4 relative).
    steps = [512, 1024, 2048]
    u = np.array([speed(rsj.Robot(), FLUID, FIELD, _config(12, n)) for n in steps])
    order = np.log2(abs(u[0] - u[1]) / abs(u[1] - u[2]))
    assert order >= 1.8, (u, order)


@pytest.mark.slow
def test_second_order_in_space():
    nodes = [15, 29, 57]  # h halves: 1/14, 1/28, 1/56 (8 nodes is pre-asymptotic)
    u = np.array([speed(rsj.Robot(), FLUID, FIELD, _config(n, 256)) for n in nodes])
    order = np.log2(abs(u[0] - u[1]) / abs(u[1] - u[2]))
    assert order >= 1.8, (u, order)
