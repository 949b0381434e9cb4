"""Convergence orders of the mean speed in time (BDF2 and BDF3) and in space (SPEC 2)."""

import numpy as np
import pytest
from helpers import speed

import robosperm_jax as rsj

FLUID = rsj.Fluid(viscosity=1.0, gravity=0.0)
FIELD = rsj.PlanarField(frequency=1.0)


def _config(n_nodes, steps, time_order=3):
    return rsj.SimConfig(n_nodes=n_nodes, steps_per_cycle=steps, shapes_per_cycle=16,
                         n_cycles=1, n_transient=2, time_order=time_order)


@pytest.mark.slow
@pytest.mark.parametrize("time_order, field, steps, least", [
    # Order from three halvings of dt (Richardson): |u(h) - u(h/2)| / |u(h/2) - u(h/4)| = 2^p.
    # BDF2 is pre-asymptotic below ~512 steps per cycle; BDF3 (the default) from ~128 (its
    # error there is ~1e-3, ~1e-5 at 512). Measured: 1.98, 3.02, 3.20.
    pytest.param(2, FIELD, [512, 1024, 2048], 1.8, marks=pytest.mark.nightly),
    pytest.param(3, FIELD, [128, 256, 512], 2.7, marks=pytest.mark.nightly),
    # 3-D rotation: BDF3 needs the orientation two steps back carried to the new local
    # coordinates with its Baker-Campbell-Hausdorff term (without it the order is 2.5).
    (3, rsj.HelicalField(frequency=1.0), [128, 256, 512], 2.7),
])
def test_order_in_time(time_order, field, steps, least):
    u = np.array([speed(rsj.Robot(), FLUID, field, _config(12, n, time_order)) for n in steps])
    order = np.log2(abs(u[0] - u[1]) / abs(u[1] - u[2]))
    assert order >= least, (u, order)


@pytest.mark.slow
def test_second_order_in_space():
    nodes = [15, 29, 57]  # h halves: 1/14, 1/28, 1/56 (8 nodes is pre-asymptotic)
    u = np.array([speed(rsj.Robot(), FLUID, FIELD, _config(n, 128)) for n in nodes])
    order = np.log2(abs(u[0] - u[1]) / abs(u[1] - u[2]))
    assert order >= 1.8, (u, order)
