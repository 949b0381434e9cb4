"""The implicit gradient's Krylov solve: the package's GMRES against lineax's.

The gradient of a periodic-orbit run solves (I - dPhi/dz) dz = rhs (or its transpose) with
one pass through the linearised period per Krylov step (`_steady.adjoint`). This script
differentiates `rsj.mean_speed` with respect to the tail length and the viscosity at a few
points, once with the package's GMRES and once with `lineax.GMRES` (same relative
tolerance, restart length and number of restarts) swapped in, and prints per point the
matrix-vector products (passes through a period) each needed, the time of a gradient after
its compile, and how far apart the two gradients are.

    python benchmarks/bench_krylov.py [--repeats 3]
"""

import argparse
import time

import jax
import jax.numpy as jnp
import lineax as lx
import numpy as np

import robosperm_jax as rsj
from robosperm_jax._steady import adjoint

jax.config.update("jax_enable_x64", True)

POINTS = (("planar", 1.0, 1.0), ("planar", 10.0, 8.0), ("helical", 5.0, 4.0))
OWN = adjoint.gmres


def lineax_gmres(linear, b, tol, restart, max_restarts):
    """`adjoint.gmres`'s interface on `lineax.GMRES` (max_steps counts restart cycles)."""
    operator = lx.FunctionLinearOperator(linear, jax.eval_shape(lambda: b))
    solver = lx.GMRES(rtol=tol, atol=0.0, restart=restart, max_steps=max_restarts,
                      stagnation_iters=max_restarts)
    return lx.linear_solve(operator, b, solver, throw=False).value


def counting(solve, counter):
    """`solve` whose operator counts its products (a host callback; for counting only)."""
    def wrapped(linear, b, *args):
        def counted(v):
            jax.debug.callback(lambda: counter.append(1))
            return linear(v)
        return solve(counted, b, *args)
    return wrapped


def gradient(mode, mu, f):
    field = rsj.PlanarField(frequency=f) if mode == "planar" else rsj.HelicalField(frequency=f)
    config = rsj.SimConfig(accuracy=None)

    def speed(length, viscosity):
        return rsj.mean_speed(rsj.Robot(tail_length=length), rsj.Fluid(viscosity=viscosity),
                              field, config)

    return jax.grad(speed, argnums=(0, 1))(jnp.asarray(300e-6), jnp.asarray(mu))


def use(solve):
    """Swap the solve in; the compiled programs that traced the other one are dropped."""
    adjoint.gmres = solve
    jax.clear_caches()


def measure(solve, point, repeats):
    counter = []
    use(counting(solve, counter))
    gradient(*point)
    products = len(counter)
    use(solve)
    np.asarray(gradient(*point))  # compile
    times = []
    for _ in range(repeats):
        t0 = time.perf_counter()
        g = np.asarray(gradient(*point))
        times.append(time.perf_counter() - t0)
    return products, min(times), g


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--repeats", type=int, default=3)
    args = parser.parse_args()
    print(f"{'point':>22} {'own: products':>14} {'lineax':>7} {'own: s':>8} {'lineax':>8} "
          f"{'ratio':>6} {'gradients apart':>16}")
    for point in POINTS:
        own = measure(OWN, point, args.repeats)
        lin = measure(lineax_gmres, point, args.repeats)
        apart = float(np.max(np.abs(own[2] - lin[2]) / np.abs(own[2])))
        label = f"{point[0]} {point[1]:g} Pa s {point[2]:g} Hz"
        print(f"{label:>22} {own[0]:>14} {lin[0]:>7} {own[1]:>8.3f} {lin[1]:>8.3f} "
              f"{lin[1] / own[1]:>6.2f} {apart:>16.1e}")
    use(OWN)


if __name__ == "__main__":
    main()
