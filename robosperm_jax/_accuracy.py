"""Error control: every result's discretisation error, estimated, and the resolution chosen
per point to bring it under `SimConfig.accuracy` (SPEC 2: "within 0.5 %" over the whole
parameter box, the resolution chosen per parameter set, every result carrying its estimate).

Estimate. The mean speed U(h, dt) of the periodic state converges as U* + a h^2 + b dt^p,
second order in the node spacing h (the centred differences of `_elastic`, and the rod's
links) and, asymptotically, of order p = `SimConfig.time_order` in the time step (BDF;
`experiments/convergence.py`). Two companion orbits at coarser resolution separate the two
parts (Richardson): at half the steps per cycle, e_t = (U(h, 2 dt) - U) / (2^q - 1); at two
thirds of the links, e_s = (U(h r, dt) - U) / (r^2 - 1), r = (N - 1) / (N_c - 1). The time
part is divided at q = `TIME_RATE` = 2, not 3: at coarse steps the observed order falls to
about 2 (tests/test_accuracy.py: 64 against 32 steps at planar 5 Pa s, 4 Hz), where
dividing by 7 would halve the error; at the asymptotic third order q = 2 overstates it by
7 / 3. Below `MIN_STEPS` = 64 steps per cycle the time part is not trusted: a 32-step run's
companion, at 16 steps, is not asymptotic (the same point's speed, the rod at 24 nodes,
moves by -0.91 % from 16 to 32 steps and +1.19 % from 32 to 64, and from there on at third
order; without this rule a run from 12 x 32 at a 2 % target was passed at 24 x 32 with a
bound of 0.82 %, 1.58 % from its run at 47 x 64), so such a run is refined to 64 steps
before it is judged.
Each companion starts from the orbit itself, carried to its resolution (`regrid`: the
tail interpolated along the tail, the BDF increments rescaled to the new step), so its solve
takes a handful of periods (4-10 measured) instead of a warm-up and a solve.

Bound. The run is judged on |e_t| + |e_s| (no credit for the two parts cancelling) against
`accuracy` x max(|U|, SPEED_FLOOR L f) (slow speeds are judged on the same floor as the
statuses). Space and time errors are not always separable: at a soft, weakly driven tail the
finer grid's faster modes raise the time error at a fixed step, and the companions then
overstate the error (a safe failure: the point is refined further than it needs).
`experiments/accuracy.py` measures the estimate against refined references.

Nonlocal hydrodynamics (where `SimConfig.accuracy` asks for it). The tail's nonlocal drag
adds to the shape's second-order error a quadrature error of the links that is small but not
regular at coarse grids: the paper's robot's speed at 16 / 24 / 36 / 54 nodes (rod, 1 Pa s,
1 Hz, 256 steps) moves by +2.1e-4, -4.5e-4, -2.1e-4 of itself (planar) and -0.6e-4, -5.5e-4,
-2.5e-4 (helical): the observed order is 1.9 from 24 nodes on and negative below. The space
part is therefore divided at first order (r - 1, `Nonlocal.space_rate`), which overstates a
second-order error r + 1 = 2.5 times and bounds an irregular one up to 1 / (r - 1) = 1.9
times the companions' difference; the refinement keeps the h^2 law (`next_resolution`),
which that overstatement makes generous. Measured against runs at twice the links and steps
(target 0.5 %, from 12 x 64): planar 5 Pa s, 4 Hz accepted at 64 x 128 with a bound of
0.20 %, 0.09 % from its reference; helical 1 Pa s, 1 Hz at 32 x 128, 0.13 %, 0.05 %; the
paper's robot, started at 24 x 128, accepted there, 0.07 %, 0.07 % (a difference that holds the
reference's own error). tests/test_accuracy.py checks one such speed.

Refinement. Where the bound exceeds the target, each part is brought under half of it by the
rates h^2 and dt^TIME_RATE, rounded up to a ladder of resolutions (`NODE_LADDER`, steps
doubling), so that batches of points share their compiled programs; the refined orbit starts
from the coarse one and is estimated again with its own companions. A point still above the
target at the ladder's top (`MAX_NODES`, `MAX_STEPS`) or whose companions fail is
`Status.inaccurate`.
"""

import dataclasses
import math

import jax
import jax.numpy as jnp
import numpy as np

from ._integrate import State
from ._memory import relieve
from ._results import integrator_state
from ._status import FOUND, SPEED_FLOOR, Status

NODE_LADDER = (16, 24, 32, 48, 64, 96, 128, 192, 256)  # n_nodes a refinement may take
MAX_NODES = 256
MAX_STEPS = 4096  # steps per cycle
MAX_LEVELS = 4  # refinements of one point
SPACE_RATIO = 1.5  # links of the run / links of its spatial companion (about)
TIME_RATE = 2  # the order the time part is estimated and extrapolated at (module docstring)
MIN_STEPS = 64  # steps per cycle from which the time part is trusted (module docstring)


def regrid(state: State, config_from, config_to) -> State:
    """A start state at `config_to`'s resolution from `state` at `config_from`'s (works on
    batched states, leading axes first): tail unknowns interpolated along the tail, BDF
    increments (displacements per step) rescaled to the new step. A start guess for the
    orbit solve, not a solution. `state` may be a `Result.orbit_state` (`OrbitState`)."""
    state = integrator_state(state)
    w = jnp.asarray(config_from.tail.interpolation_matrix(config_from.n_nodes,
                                                          config_to.n_nodes), state.phi.dtype)
    k = config_from.steps_per_cycle / config_to.steps_per_cycle

    def along(a):
        return jnp.einsum("ij,...jc->...ic", w, a)

    phi = along(state.phi)
    d1 = (phi - along(state.phi_prev)) * k
    d2 = (along(state.phi_prev) - along(state.phi_prev2)) * k
    return dataclasses.replace(
        state, phi=phi, phi_prev=phi - d1, phi_prev2=phi - d1 - d2,
        phi_acc=along(state.phi_acc), theta_prev=state.theta_prev * k,
        theta_prev2=state.theta_prev2 * k, dx_prev=state.dx_prev * k,
        dx_prev2=state.dx_prev2 * k)


def at_resolution(config, n_nodes, steps):
    """`config` at `n_nodes` nodes and `steps` steps per cycle (shapes per cycle kept where
    they divide the steps), without error control (the companions and levels are plain runs)."""
    shapes = math.gcd(config.shapes_per_cycle, steps)
    return dataclasses.replace(config, n_nodes=n_nodes, steps_per_cycle=steps,
                               shapes_per_cycle=shapes, accuracy=None)


def companions(config):
    """(time companion, space companion): half the steps per cycle; about 1 / `SPACE_RATIO`
    of the links (at least 7).

    The companions' orbits are not error-checked (`PeriodicOrbit.error_check`): they differ
    from the run only in resolution, so they share its period map's slow mode and its
    amplification, which the run's own check has judged; a companion flagged `inaccurate`
    would otherwise send the point up the resolution ladder, which cannot lower a bound that
    the alignment, not the grid, sets."""
    links = max(7, round((config.n_nodes - 1) / SPACE_RATIO))
    config = dataclasses.replace(config, steady_state=config.steady_state.for_companion())
    return (at_resolution(config, config.n_nodes, config.steps_per_cycle // 2),
            at_resolution(config, links + 1, config.steps_per_cycle))


def space_rate(config):
    """The order at which the space part is estimated: the hydrodynamics model's
    `space_rate`, 2 under RFT and 1 under nonlocal hydrodynamics (module docstring)."""
    return config.hydro.space_rate


def split_error(config, speed, speed_time, speed_space):
    """(e_t, e_s) m/s, signed: the estimated time and space parts of speed - U* from the
    companions' speeds (Richardson at the orders of the module docstring)."""
    _, space = companions(config)
    r = (config.n_nodes - 1) / (space.n_nodes - 1)
    return ((speed_time - speed) / (2.0**TIME_RATE - 1.0),
            (speed_space - speed) / (r**space_rate(config) - 1.0))


def speed_scale(robot, field, speed):
    """max(|U|, SPEED_FLOOR L f), m/s: what the accuracy target is a fraction of."""
    floor = SPEED_FLOOR * robot.tail_length * field.frequency
    return jnp.maximum(jnp.abs(speed), floor)


def next_resolution(config, e_t, e_s, target):
    """The ladder's resolution that brings each part under half of `target` (m/s) by its
    asymptotic rate, or None where the ladder ends (concrete floats)."""
    n, s = config.n_nodes, config.steps_per_cycle
    need_links = (n - 1) * math.sqrt(max(abs(e_s), 1e-300) / (0.5 * target))
    need_steps = s * (max(abs(e_t), 1e-300) / (0.5 * target)) ** (1.0 / TIME_RATE)
    new_n = n if need_links <= n - 1 else next(
        (m for m in NODE_LADDER if m - 1 >= need_links and m > n), MAX_NODES)
    new_s = s
    while new_s < max(need_steps, MIN_STEPS) and new_s < MAX_STEPS:
        new_s *= 2
    if (new_n, new_s) == (n, s):
        return None
    return new_n, new_s


class Estimate:
    """A run's error estimate (concrete floats, m/s): `time`, `space` (signed parts of
    U - U*), `bound` = |time| + |space| (NaN where a companion failed), and `ok` (never
    below `MIN_STEPS` steps per cycle, where the time part is not trusted)."""

    def __init__(self, e_t, e_s, target, steps_per_cycle):
        self.time, self.space = float(e_t), float(e_s)
        self.bound = abs(self.time) + abs(self.space)
        self.target = float(target)
        self.steps_per_cycle = steps_per_cycle
        self.ok = bool(np.isfinite(self.bound) and self.bound <= self.target
                       and steps_per_cycle >= MIN_STEPS)


def control(run, robot, fluid, field, config, first, level=None, scale=None):
    """Estimate and refine one concrete point.

    `run(config, start, full)` runs the periodic orbit at `config` (no error control) from the
    start state `start` and returns (speed, status, orbit state, anything); `full` is False
    for a companion, whose speed is all that is used; `first` is that tuple for `level`
    (default `config`: a resolution the control reached before, for a run that continues).
    `scale(value)`: what the target is a fraction of, in the value's unit (default
    `speed_scale`; a tethered run controls its thrust).
    Returns (the tuple of the accepted run, its config, its `Estimate`, status): status ok,
    `Status.inaccurate`, or a failure of a refined run (its own)."""
    target_fraction = config.accuracy_target
    level, out = (config if level is None else level), first
    estimate = best = None
    for level_index in range(MAX_LEVELS + 1):
        relieve()  # each level compiles its own programs (`_memory`)
        speed, status, state = out[0], out[1], out[2]
        if not Status(int(status)).found:
            return out, level, estimate, Status(int(status))
        size = speed_scale(robot, field, speed) if scale is None else scale(speed)
        target = float(size) * target_fraction
        time_cfg, space_cfg = companions(level)
        speeds = []
        for cfg in (time_cfg, space_cfg):
            c = run(cfg, regrid(state, level, cfg), False)
            ok = Status(int(c[1])).found
            speeds.append(float(c[0]) if ok else float("nan"))
        e_t, e_s = split_error(level, float(speed), *speeds)
        estimate = Estimate(e_t, e_s, target, level.steps_per_cycle)
        if estimate.ok:  # ok, or the orbit's own verdict (`Status.found`)
            return out, level, estimate, Status(int(status))
        if best is not None and at_rounding_floor(best[2], estimate, speed):
            return (*best, Status.inaccurate)  # the best level, with its bound
        if np.isfinite(estimate.bound) and (best is None or estimate.bound < best[2].bound):
            best = (out, level, estimate)
        if not np.isfinite(estimate.bound):  # a companion failed: refine both, if possible
            e_t = e_s = 4.0 * target
        nxt = next_resolution(level, e_t, e_s, target)
        if nxt is None or level_index == MAX_LEVELS:
            break
        new = at_resolution(config, *nxt)
        out = run(new, regrid(state, level, new), True)
        level = new
    return out, level, estimate, Status.inaccurate


def at_rounding_floor(coarse, fine, speed):
    """Whether refining from the estimate `coarse` to `fine` (`Estimate`s of a `speed` in
    float32) found the estimate at float32's rounding floor: the finer level's bound is no
    smaller. In float32 the companions' differences are then rounding, which grows with the
    node count (the beam's h^-4 stiffness): refining further only makes the step's system
    ill-conditioned (measured at helical 5 Pa s, 4 Hz: 24 x 128 bounds the error by 1.5e-7
    m/s, 48 x 256 by 3.7e-7, and 192 x 256, where the control went next, diverges). In
    float64 the floor is ~1e-12 of the speed, far below any target: never."""
    if jnp.result_type(speed) != jnp.float32:
        return False
    return bool(np.isfinite(coarse.bound) and np.isfinite(fine.bound)
                and fine.bound >= coarse.bound and fine.steps_per_cycle >= MIN_STEPS)


def concrete(tree):
    """Whether every array leaf of `tree` is concrete (not traced)."""
    return not any(isinstance(x, jax.core.Tracer) for x in jax.tree_util.tree_leaves(tree))


@dataclasses.dataclass
class Controlled:
    """What the batched control decided for one point: the resolution it ended at (`level`),
    its error bound (m/s, NaN where a companion failed; after a refined run that failed, the
    bound that asked for it, as `control` reports), its `Status` (ok, inaccurate, or the
    failure of a refined run) and `out`, the row of the refined run's outputs (None when the
    point's first run was accepted)."""

    level: object
    bound: float
    status: Status
    out: dict | None = None


def _stack(states):
    return jax.tree_util.tree_map(lambda *a: jnp.stack(a), *states)


def control_batch(points, config, speed, state, run_batch, scale, status=None):
    """`control` for many concrete points at once, batched by resolution.

    `points`: hashable ids of points whose run at `config` was ok; `speed[p]` (m/s) and
    `state[p]` (an unbatched orbit `State`) their runs' speed and orbit.
    `run_batch(cfg, group, starts, full)` runs the points `group` at `cfg` (no error control)
    from the batched `starts` and returns a dict of NumPy arrays with leading axis
    len(group), holding at least "mean_speed", "status" and "orbit_state" (batched `State`);
    `full` is False for companions. `scale(p, speed)`: the point's speed scale, m/s
    (`speed_scale`). `status[p]`: the `Status` of that run (default ok; any that is
    `Status.found`), which an accepted run keeps. Returns {p: `Controlled`}."""
    target = config.accuracy_target
    level = {p: config for p in points}
    speed, state = dict(speed), dict(state)
    found = {p: Status.ok for p in points} if status is None else {
        p: Status(int(status[p])) for p in points}
    final = {}
    best = {}  # p: (level, `Estimate`, refined row or None) of its smallest bound so far
    pts = list(points)
    for index in range(MAX_LEVELS + 1):
        relieve()  # each level compiles its own programs (`_memory`)
        refine = {}
        for cfg in dict.fromkeys(level[p] for p in pts):
            group = [p for p in pts if level[p] == cfg]
            comp = []
            for c in companions(cfg):
                out = run_batch(c, group, regrid(_stack([state[p] for p in group]), cfg, c),
                                False)
                comp.append(np.where(np.isin(out["status"], FOUND), out["mean_speed"], np.nan))
            for i, p in enumerate(group):
                e_t, e_s = split_error(cfg, speed[p], comp[0][i], comp[1][i])
                tol = float(scale(p, speed[p])) * target
                est = Estimate(e_t, e_s, tol, cfg.steps_per_cycle)
                rec = final.setdefault(p, Controlled(cfg, est.bound, found[p]))
                if p in best and at_rounding_floor(best[p][1], est, comp[0][i]):
                    level_b, est_b, row_b = best[p]  # as `control`: the best level's run
                    final[p] = Controlled(level_b, est_b.bound, Status.inaccurate, row_b)
                    continue
                rec.level, rec.bound, rec.status = cfg, est.bound, found[p]
                if est.ok:
                    continue
                if np.isfinite(est.bound) and (p not in best or est.bound < best[p][1].bound):
                    best[p] = (cfg, est, rec.out)
                if not np.isfinite(est.bound):  # a companion failed: refine both
                    e_t = e_s = 4.0 * tol
                nxt = next_resolution(cfg, e_t, e_s, tol)
                if nxt is None or index == MAX_LEVELS:
                    rec.status = Status.inaccurate
                    continue
                refine[p] = at_resolution(config, *nxt)
        pts = []
        for cfg in dict.fromkeys(refine.values()):
            group = [p for p in refine if refine[p] == cfg]
            starts = _stack([regrid(state[p], level[p], cfg) for p in group])
            out = run_batch(cfg, group, starts, True)
            for i, p in enumerate(group):
                row = jax.tree_util.tree_map(lambda a, i=i: a[i], out)
                code = Status(int(row["status"]))
                final[p] = Controlled(cfg, final[p].bound, code, row)  # bound: the last
                if code.found:
                    pts.append(p)
                    found[p] = code
                    level[p], speed[p] = cfg, float(row["mean_speed"])
                    state[p] = jax.tree_util.tree_map(jnp.asarray, row["orbit_state"])
        if not pts:
            break
    return final
