"""Safe paths to the charging region C: OMPL RRT-Connect over the spatial-safety barrier field.

A state x is valid when it lies in the domain and the drone's share of the spatial-safety
barrier (the one its controller keeps, ``coefficients.safety_share_terms``), with its
neighbours frozen where they are, would hold there (SPEC §2.8)::

    h(x) = ε_i − ∫_A ρ_x (ρ_x + ρ_N) dr ≥ 0,     ρ_x = N(x, σ_l² I)

with the drone's part ε_i of ε as its controller sets it (``coefficients.drone_epsilon``:
ε over the drone and its neighbours, or ε / N).

Every term is a Gaussian convolution of a field on the grid, so h is computed for all x at
once with ``scipy.ndimage.gaussian_filter``:

    ∫_A ρ_x²       = (1/(4πσ²)) · (G_{σ/√2} * 1_A)(x)
    ∫_A ρ_x ρ_N    = (G_σ * (1_A ρ_N))(x)

The barrier inflates A by exactly the margin the drone's density spread needs. Edges are
checked at a resolution finer than the grid (``check_resolution_m``), on h resampled to
that resolution. The goal is the disc C itself (a goal region, ``goal_margin_m`` inside
its rim). A path that is not nearly straight (``straight_enough``) is searched for again,
up to ``attempts`` times, since RRT-Connect's first path may go the long way round the
fire; the shortest is shortened by OMPL's simplifier and handed on as waypoints after the
start. A start that breaks the barrier (a drone riding its own barrier at A's edge) is
refused, or with ``escape_m`` > 0 joined to the nearest valid point within that distance,
which becomes the first waypoint.

With ``front_reach`` > 0 a plan is made against the fire's spread: the cells of A that became
unsafe in the last ``FRONT_WINDOW_S`` are its growing edge, and a point x is unsafe if it
lies within ``min(front_reach · |x − start|, front_horizon_m)`` of that edge — the edge
advances ``front_reach`` metres per metre the drone flies (the front's speed over the speed
home), so a corridor the fire will have closed by the time the drone gets there is no way
home, and the energy barrier budgets the way that will still be open.

OMPL objects are created per plan and released before returning: a long-lived nanobind object
would be reported as leaked at interpreter exit. Each plan of a ``ChargerPlanner`` seeds OMPL's
random numbers (``ompl.util.RNG.setSeed``, which reseeds the generator that seeds the RNG of
every OMPL object made after it) from the planner's seed and the plan's number
(``plan_seed``), so a plan does not depend on what was planned before it in the process: a
run of the batch simulator is the same whichever runs came before it.
"""

from __future__ import annotations

import collections
import dataclasses
import functools
import math
import time
from typing import Sequence

import numpy as np
from scipy import ndimage

from fire_env.grid import Grid
from fire_env.params import ParameterError, param, require_non_negative, require_positive
from uav_density_controller.coefficients import drone_epsilon, guard_band
from uav_density_controller.params import ChargerParams

_SEEDED: list[int] = []
# The growing edge of A is what turned unsafe in this long [s]: a front at the model's median
# speed (~0.12 m/s) crosses about one 0.1 m cell in it.
FRONT_WINDOW_S = 1.0


@dataclasses.dataclass(frozen=True)
class PlannerParams:
    """Scenario section ``planner``."""

    max_plan_iterations: int = param(4000, '', 'RRT-Connect iterations per search at most: '
                                              'the budget that makes a plan the same on any '
                                              'machine')
    max_plan_time_s: float = param(0.25, 's', 'a search stops after this long even short of '
                                              'its iterations: a safety net for a slow '
                                              'machine (a plan it stops depends on the '
                                              "machine's speed)")
    check_resolution_m: float = param(0.025, 'm', 'edges are checked every this many metres')
    goal_margin_m: float = param(0.1, 'm', 'paths end at least this far inside C')
    replan_period_s: float = param(2.0, 's', 'replan at least this often')
    deviation_tolerance_m: float = param(0.3, 'm', 'replan when the drone strays this far')
    corridor_m: float = param(0.4, 'm', 'A changing within this distance of the path replans')
    reached_m: float = param(0.15, 'm', 'a waypoint this close is reached and dropped')
    escape_m: float = param(0.0, 'm', 'a start that breaks the barrier is joined to the '
                                      'nearest valid point this close, planned from there '
                                      '(0: no plan from such a start)')
    front_reach: float = param(0.0, '1', "metres A's growing edge is assumed to advance per "
                                         'metre flown along a path (0: plan against A as it '
                                         'is)')
    attempts: int = param(3, '', 'RRT-Connect searches per plan at most: while the shortest '
                                 'path found is longer than straight_enough times the '
                                 'straight distance to the goal, search again')
    straight_enough: float = param(1.1, '1', 'a path at most this many times the straight '
                                             "distance to the goal (C's centre, or its valid "
                                             'point nearest the centre) is kept without '
                                             'another search')
    front_horizon_m: float = param(0.5, 'm', "the farthest A's growing edge is assumed to "
                                             'advance (with front_reach)')

    def __post_init__(self) -> None:
        for name in ('attempts', 'max_plan_iterations'):
            value = getattr(self, name)
            if not isinstance(value, int) or isinstance(value, bool) or value < 1:
                raise ParameterError(f'planner.{name} must be an integer >= 1, got '
                                     f'{value!r}')
        if not self.straight_enough >= 1.0:
            raise ParameterError(f'planner.straight_enough must be >= 1, got '
                                 f'{self.straight_enough!r}')
        for f in dataclasses.fields(self):
            check = require_non_negative if f.name in ('escape_m', 'front_reach') \
                else require_positive
            check(f'planner.{f.name}', getattr(self, f.name))


@dataclasses.dataclass(frozen=True)
class PlanResult:
    """What one planning request gave: status, the path (waypoints after the start) and why."""

    status: str                      # 'ok', 'no_path', 'start_unsafe', 'outside_domain',
    #                                  'bad_unsafe'
    path: np.ndarray | None          # (k, 2) waypoints, the last inside C; None unless 'ok'
    reason: str
    plan_time_s: float
    field: BarrierField | None = dataclasses.field(default=None, repr=False)
    # How far the start was from the valid point the plan started from (0: it was valid).
    escape_m: float = 0.0
    # A search was stopped by the wall-clock cap (max_plan_time_s) short of its iterations:
    # this plan depends on the machine's speed.
    timed_out: bool = False
    # Each search of the plan, in order: (RRT-Connect iterations, whether it found a path).
    searches: tuple[tuple[int, bool], ...] = ()

    @property
    def iterations(self) -> int:
        """RRT-Connect iterations, all searches of the plan together."""
        return sum(count for count, _ in self.searches)


class BarrierField:
    """h(x) of the drone's spatial-safety barrier on the grid, and a fine validity mask."""

    def __init__(self, grid: Grid, unsafe: np.ndarray, neighbours: np.ndarray,
                 sigma_m: float, epsilon: float, resolution_m: float,
                 margin_m: float = 0.0) -> None:
        self.grid = grid
        d = grid.cell_m
        # A widened by the controller's guard band (controller.safety_margin_m), so that a
        # path keeps to where the controller's barrier holds.
        a = guard_band(np.asarray(unsafe, dtype=float), d, margin_m)
        own = ndimage.gaussian_filter(a, sigma_m / (math.sqrt(2.0) * d), mode='constant',
                                      truncate=5.0) / (4.0 * math.pi * sigma_m ** 2)
        h = epsilon - own
        neighbours = np.asarray(neighbours, dtype=float).reshape(-1, 2)
        if len(neighbours):
            x, y = np.meshgrid(grid.x_centres, grid.y_centres)
            rho_n = np.zeros(grid.shape)
            for nx, ny in neighbours:
                rho_n += np.exp(-((x - nx) ** 2 + (y - ny) ** 2) / (2 * sigma_m ** 2))
            rho_n /= 2.0 * math.pi * sigma_m ** 2
            # The drone's share of the barrier, as its controller keeps it
            # (coefficients.safety_share_terms): its own mass and its overlap with the
            # neighbours' densities in A, not the neighbours' own mass.
            cross = ndimage.gaussian_filter(a * rho_n, sigma_m / d, mode='constant',
                                            truncate=5.0)
            h = h - cross
        self.h = h
        self._bounds = grid.bounds
        # Fine mask: bilinear resampling of h, at most 1024 cells a side.
        self.factor = int(max(1, min(math.ceil(d / resolution_m), 1024 // max(grid.shape))))
        fine = upsample_linear(h, self.factor)
        self.fine_cell = d / self.factor
        self.safe = fine >= 0.0
        # Planning uses the safe cells whose 8 neighbours are safe too: an edge checked every
        # fine cell then never passes through an unsafe one between two checks.
        self.valid = erode_3x3(self.safe)

    def _cell(self, x: float, y: float) -> tuple[int, int] | None:
        x_min, x_max, y_min, y_max = self._bounds
        if not (x_min <= x <= x_max and y_min <= y <= y_max):
            return None
        col = min(int((x - x_min) / self.fine_cell), self.valid.shape[1] - 1)
        row = min(int((y - y_min) / self.fine_cell), self.valid.shape[0] - 1)
        return row, col

    def is_valid(self, x: float, y: float) -> bool:
        """Valid for planning: in Ω and a margin of one fine cell inside the safe set."""
        cell = self._cell(x, y)
        return cell is not None and bool(self.valid[cell])

    def validity_checker(self):
        """``is_valid`` of an OMPL state, for the planner's validity callback.

        The callback is called for every sampled state and every step along an edge (about
        two thousand times a plan) and was three quarters of a plan's time; this does the
        same arithmetic as ``_cell`` on the mask's bytes, with no call, tuple or numpy scalar
        in between (tested to agree with ``is_valid``).
        """
        x_min, x_max, y_min, y_max = self._bounds
        fine = self.fine_cell
        rows, cols = self.valid.shape
        last_row, last_col = rows - 1, cols - 1
        mask = np.ascontiguousarray(self.valid, dtype=bool).tobytes()

        def valid(state) -> bool:
            x, y = state[0], state[1]
            if not (x_min <= x <= x_max and y_min <= y <= y_max):
                return False
            col = int((x - x_min) / fine)
            row = int((y - y_min) / fine)
            return mask[(row if row < last_row else last_row) * cols
                        + (col if col < last_col else last_col)] == 1
        return valid

    def nearest_valid(self, x: float, y: float, radius_m: float) -> tuple[float, float] | None:
        """The centre of the valid fine cell nearest to (x, y) within ``radius_m``, or None."""
        cell = self._cell(x, y)
        if cell is None:
            return None
        reach = int(math.ceil(radius_m / self.fine_cell))
        r0, c0 = max(cell[0] - reach, 0), max(cell[1] - reach, 0)
        rows, cols = np.nonzero(self.valid[r0:cell[0] + reach + 1, c0:cell[1] + reach + 1])
        if not len(rows):
            return None
        xs = self._bounds[0] + (cols + c0 + 0.5) * self.fine_cell
        ys = self._bounds[2] + (rows + r0 + 0.5) * self.fine_cell
        gap = np.hypot(xs - x, ys - y)
        k = int(np.argmin(gap))
        return (float(xs[k]), float(ys[k])) if gap[k] <= radius_m else None

    def is_safe(self, x: float, y: float) -> bool:
        """In Ω and the barrier holds there (h ≥ 0, resampled)."""
        cell = self._cell(x, y)
        return cell is not None and bool(self.safe[cell])


@functools.lru_cache(maxsize=8)
def _linear_taps(cells: int, factor: int) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """Per fine cell o of one axis: the two coarse cells it lies between and the weight of
    the second; o samples the coarse field at (o + ½)/factor − ½, held at the edge cells."""
    at = np.clip((np.arange(cells * factor) + 0.5) / factor - 0.5, 0.0, cells - 1.0)
    low = np.floor(at).astype(np.int64)
    return low, np.minimum(low + 1, cells - 1), at - low


def upsample_linear(field: np.ndarray, factor: int) -> np.ndarray:
    """``field`` resampled ``factor`` times finer per axis, linearly, as
    ``ndimage.zoom(field, factor, order=1, mode='nearest', grid_mode=True)`` does it
    (tested): two separable passes of two taps each, where the general spline code cost
    most of a plan."""
    if factor == 1:
        return field
    low, high, t = _linear_taps(field.shape[0], factor)
    rows = field[low] * (1.0 - t)[:, None] + field[high] * t[:, None]
    low, high, t = _linear_taps(field.shape[1], factor)
    return rows[:, low] * (1.0 - t) + rows[:, high] * t


def erode_3x3(mask: np.ndarray) -> np.ndarray:
    """The cells of ``mask`` whose 8 neighbours are in it too (outside the array counts as
    in): ``ndimage.binary_erosion(mask, ones((3, 3)), border_value=1)``, as two separable
    passes (tested)."""
    padded = np.pad(mask, 1, constant_values=True)
    rows = padded[:-2] & padded[1:-1] & padded[2:]
    return rows[:, :-2] & rows[:, 1:-1] & rows[:, 2:]


def plan_to_charger(grid: Grid, start: Sequence[float], unsafe: np.ndarray,
                    charger: ChargerParams, params: PlannerParams, sigma_m: float,
                    epsilon: float, neighbours: np.ndarray | None = None,
                    margin_m: float = 0.0, growth: np.ndarray | None = None,
                    seed: int | None = None) -> PlanResult:
    """One RRT-Connect plan from ``start`` to C; never raises for bad input.

    ``growth``: the cells of A that became unsafe lately, A's growing edge (with
    ``params.front_reach`` > 0 the plan keeps clear of where it will have advanced to).
    ``seed`` (> 0): OMPL's random numbers for this plan, so that the same inputs and seed give
    the same path; None: they go on from the plans before it."""
    from ompl import base as ob, geometric as og, util as ou

    started = time.perf_counter()

    field = None

    escape = 0.0

    search = _SearchBudget(params)

    def result(status: str, reason: str, path: np.ndarray | None = None) -> PlanResult:
        return PlanResult(status, path, reason, time.perf_counter() - started, field, escape,
                          search.timed_out, tuple(search.searches))

    unsafe = np.asarray(unsafe)
    if unsafe.shape != grid.shape:
        return result('bad_unsafe', f'unsafe region has shape {unsafe.shape}, expected '
                                    f'{grid.shape}')
    try:
        sx, sy = (float(v) for v in start)
    except (TypeError, ValueError):
        return result('outside_domain', f'start {start!r} is not a point')
    if not grid.contains(sx, sy):
        return result('outside_domain', f'start ({sx}, {sy}) is outside the domain')
    neighbours = np.empty((0, 2)) if neighbours is None else np.asarray(neighbours, float)
    neighbours = neighbours.reshape(-1, 2)[np.isfinite(neighbours).reshape(-1, 2).all(axis=1)]
    unsafe = unsafe.astype(bool)
    if params.front_reach > 0.0 and growth is not None and np.shape(growth) == grid.shape:
        unsafe = advanced_front(grid, unsafe, np.asarray(growth, dtype=bool), (sx, sy),
                                params.front_reach, params.front_horizon_m)
    field = BarrierField(grid, unsafe, neighbours, sigma_m, epsilon,
                         params.check_resolution_m, margin_m)
    if not field.is_valid(sx, sy):
        # A drone at work at A's edge rides its own barrier, which is not the planner's (the
        # planner guards the support of χ, with a fine cell of margin): without a plan from
        # there it keeps the path of its last valid start, which the fire may have cut.
        # With escape_m, plan from the nearest valid point (off by default: docs/planner.md).
        nearest = (field.nearest_valid(sx, sy, params.escape_m) if params.escape_m > 0.0
                   else None)
        if nearest is None:
            return result('start_unsafe', 'the start breaks the spatial-safety barrier' + (
                f', and no valid point is within {params.escape_m} m' if params.escape_m
                else ''))
        escape = math.hypot(nearest[0] - sx, nearest[1] - sy)
        sx, sy = nearest
    cx, cy = charger.center_m
    goal_radius = max(charger.radius_m - params.goal_margin_m, 1e-3)
    if charger.contains(sx, sy) and math.hypot(sx - cx, sy - cy) <= goal_radius:
        return result('ok', 'already in the charger', np.array([[sx, sy]]))
    goal = safe_goal(field, (cx, cy), goal_radius)
    if goal is None:
        return result('no_path', 'no safe part of the charger to plan to')
    (gx, gy), goal_threshold = goal

    if seed is not None:
        # OMPL logs an error on every reseed after the first ("will not lead to deterministic
        # sampling"): it reseeds all the same, and every OMPL object below is new.
        ou.setLogLevel(ou.LOG_NONE)
        ou.RNG.setSeed(int(seed))
    space = ob.RealVectorStateSpace(2)
    bounds = ob.RealVectorBounds(2)
    x_min, x_max, y_min, y_max = grid.bounds
    bounds.setLow(0, x_min)
    bounds.setHigh(0, x_max)
    bounds.setLow(1, y_min)
    bounds.setHigh(1, y_max)
    space.setBounds(bounds)
    setup = og.SimpleSetup(space)
    setup.setStateValidityChecker(field.validity_checker())
    info = setup.getSpaceInformation()
    # Check edges at least every fine cell (the validity margin is one fine cell).
    step = min(params.check_resolution_m, field.fine_cell)
    info.setStateValidityCheckingResolution(step / space.getMaximumExtent())
    a = space.allocState()
    a[0], a[1] = sx, sy
    b = space.allocState()
    b[0], b[1] = gx, gy
    setup.setStartAndGoalStates(a, b, goal_threshold)
    setup.setPlanner(og.RRTConnect(info))
    # RRT-Connect's first path goes whichever way round the fire its trees met, and the
    # simplifier cannot move it to the other side: in a traced mission one plan in thirteen
    # went the long way (4.9 m against 1.9 m), and the energy barrier, budgeting it, sent the
    # drone home. A path that is not nearly straight is planned again and the shortest kept;
    # each is only cut short of its needless vertices (a tenth of a full simplification, and
    # enough to tell which way round it goes), and the one kept is then simplified.
    straight = math.hypot(gx - sx, gy - sy)
    best, found, simplifier, length = None, None, None, math.inf
    for attempt in range(params.attempts):
        if attempt:
            setup.clear()
        solved = bool(setup.solve(search.condition(ob))) and setup.haveExactSolutionPath()
        search.found(solved)
        if not solved:
            break       # a way hard to find is not sought again
        found = og.PathGeometric(setup.getSolutionPath())
        if simplifier is None:
            simplifier = setup.getPathSimplifier()      # SimpleSetup makes it in solve()
        simplifier.reduceVertices(found)
        if found.length() < length:
            best, length = found, found.length()
        if length <= params.straight_enough * straight:
            break
    path = None
    if best is not None:
        # To the end rather than to a time budget, so that a slower machine plans the same
        # path (the search alone has the budget: a search that succeeds does so in a few
        # hundred microseconds).
        simplifier.simplifyMax(best)
        path = np.array([(best.getState(i)[0], best.getState(i)[1])
                         for i in range(best.getStateCount())])
    del best, found, simplifier
    del a, b, setup, space, bounds, info
    if path is None:
        return result('no_path', 'no safe path to the charger found in '
                                 + (f'{params.max_plan_time_s} s' if search.timed_out else
                                    f'{params.max_plan_iterations} iterations'))
    path = path_into_disc(path, (cx, cy), goal_radius)
    if escape > 0.0:
        # The valid point the plan started from is the first waypoint.
        return result('ok', f'planned from the nearest valid point, {escape:.2f} m away', path)
    return result('ok', '', path[1:] if len(path) > 1 else path)


class _SearchBudget:
    """When an RRT-Connect search stops: after ``max_plan_iterations`` iterations, or after
    ``max_plan_time_s`` of wall-clock time if that comes first.

    RRT-Connect asks its termination condition once per iteration, so counting the questions
    counts iterations: with the same seed a search then samples the same states and finds the
    same path, or none, on a fast machine and a slow one. A budget in seconds alone made a
    search that runs into it (a way hard or impossible to find) end sooner on a slower
    machine, and a study's runs changed with the machine's speed (docs/results.md)."""

    def __init__(self, params: PlannerParams) -> None:
        self.limit, self.cap_s = params.max_plan_iterations, params.max_plan_time_s
        self.timed_out = False
        self.searches: list[tuple[int, bool]] = []
        self._count = 0             # iterations of the search under way

    def condition(self, ompl_base):
        """A fresh OMPL termination condition (``ompl_base``: the module ``ompl.base``,
        imported where a plan is made) for one search of the plan."""
        deadline = time.perf_counter() + self.cap_s
        self._count = 0

        def stop() -> bool:
            if self._count >= self.limit:
                return True
            if time.perf_counter() >= deadline:
                self.timed_out = True
                return True
            self._count += 1
            return False
        return ompl_base.PlannerTerminationCondition(stop)

    def found(self, solved: bool) -> None:
        """The search just made ended, with a path or without."""
        self.searches.append((self._count, solved))


def advanced_front(grid: Grid, unsafe: np.ndarray, growth: np.ndarray,
                   start: Sequence[float], reach: float, horizon_m: float) -> np.ndarray:
    """A with its growing edge advanced as far as it will have got when the drone, flying
    from ``start``, reaches each cell: within ``min(reach · |x − start|, horizon_m)`` of a
    ``growth`` cell (|x − start| is the shortest flight there)."""
    if not growth.any():
        return unsafe
    to_edge = ndimage.distance_transform_edt(~growth) * grid.cell_m
    flown = np.hypot(grid.x_centres[None, :] - start[0], grid.y_centres[:, None] - start[1])
    return unsafe | (to_edge <= np.minimum(reach * flown, horizon_m))


def path_into_disc(path: np.ndarray, centre: Sequence[float], radius_m: float) -> np.ndarray:
    """The path cut where it first enters the disc (the cut point becomes its end).

    RRT-Connect joins its trees at one goal state, C's centre. Every drone would then aim at
    the same point and queue at the rim of C in one another's way; cut at the disc (C less the
    goal margin), each ends where its own path enters C, and lands from there. A path that
    starts inside the disc is returned as it is.
    """
    c = np.asarray(centre, dtype=float)
    for k in range(len(path) - 1):
        a, b = path[k], path[k + 1]
        if np.hypot(*(a - c)) <= radius_m:
            return path
        if np.hypot(*(b - c)) <= radius_m:
            # Solve |a + t (b − a) − c| = r for the first t in [0, 1].
            d, f = b - a, a - c
            qa, qb, qc = d @ d, 2.0 * (f @ d), f @ f - radius_m * radius_m
            t = (-qb - math.sqrt(max(qb * qb - 4.0 * qa * qc, 0.0))) / (2.0 * qa)
            entry = a + min(max(t, 0.0), 1.0) * d
            return np.vstack([path[:k + 1], entry[None, :]])
    return path


def safe_goal(field: BarrierField, centre: tuple[float, float],
              radius_m: float) -> tuple[tuple[float, float], float] | None:
    """The goal: C's centre if it is valid, else the valid point of C nearest to it.

    Returns the point and the goal threshold that keeps every accepted end inside the goal
    disc, or None when no point of the disc is valid.
    """
    cx, cy = centre
    if field.is_valid(cx, cy):
        return (cx, cy), radius_m
    step = field.fine_cell
    offsets = np.arange(-radius_m, radius_m + step, step)
    xs, ys = np.meshgrid(cx + offsets, cy + offsets)
    gap = np.hypot(xs - cx, ys - cy)
    for k in np.argsort(gap, axis=None):
        if gap.flat[k] > radius_m - step:
            break
        if field.is_valid(xs.flat[k], ys.flat[k]):
            return (float(xs.flat[k]), float(ys.flat[k])), float(radius_m - gap.flat[k])
    return None


def plan_seed(seed: int, drone: int, count: int) -> int:
    """OMPL's seed for the ``count``-th plan of drone ``drone``'s planner in a run seeded
    ``seed``: a function of these three only (never 0, which OMPL refuses)."""
    entropy = [int(v) % 2 ** 63 for v in (seed, drone, count)]     # SeedSequence takes no < 0
    state = np.random.SeedSequence(entropy).generate_state(1)
    return int(state[0]) or 1


def seed_ompl(seed: int) -> None:
    """Seed OMPL's process-wide random numbers, once, and silence its log (the plans
    report their failures). Plans given a ``seed`` reseed them (``plan_to_charger``)."""
    from ompl import util as ou
    if not _SEEDED:
        ou.setLogLevel(ou.LOG_NONE)     # failures are reported in PlanResult
        ou.RNG.setSeed(int(seed) + 1)     # OMPL refuses 0
        _SEEDED.append(int(seed))


class ChargerPlanner:
    """Keeps one drone's path to C: plans, follows, and replans when the policy says so.

    Replans when there is no path yet, every ``replan_period_s``, and — at most every quarter
    period — when the drone strays more than ``deviation_tolerance_m`` from its path or A
    changed within ``corridor_m`` of it. A failed plan keeps the last valid path and says why.
    ``epsilon`` is the team's ε; ``share`` and ``team_size`` say which part of it the drone's
    controller keeps (``controller.safety_share``; 'team' of 1 for the centralized team's ε).
    ``seed`` and ``drone`` (the drone's index in the team) seed each plan (``plan_seed``).
    """

    def __init__(self, grid: Grid, charger: ChargerParams, params: PlannerParams,
                 sigma_m: float, epsilon: float, seed: int = 0,
                 margin_m: float = 0.0, share: str = 'team', team_size: int = 1,
                 drone: int = 0) -> None:
        if params.goal_margin_m >= charger.radius_m:
            raise ParameterError(f'planner.goal_margin_m ({params.goal_margin_m}) must be '
                                 f'below charger.radius_m ({charger.radius_m})')
        # Each plan's random numbers: (seed, drone, the plan's number) (``plan_seed``); each
        # plan reseeds OMPL and silences its log, so no process-wide seed (``seed_ompl``).
        self.seed, self.drone, self.plans = int(seed), int(drone), 0
        self.grid, self.charger, self.params = grid, charger, params
        self.sigma_m, self.epsilon, self.margin_m = sigma_m, epsilon, margin_m
        # ε is the team's (the whole ε for a centralized team: share 'team', team_size 1);
        # each plan checks the drone's part of it with the neighbours it is given.
        drone_epsilon(epsilon, share, team_size, 1)        # refuses an unknown share now
        self.share, self.team_size = share, team_size
        self.path: np.ndarray | None = None
        self.last: PlanResult | None = None
        self._planned_at = -math.inf
        self._unsafe_then: np.ndarray | None = None
        # (time, A) of the recent updates, for A's growing edge (front_reach).
        self._history: collections.deque[tuple[float, np.ndarray]] = collections.deque()

    @classmethod
    def for_controller(cls, grid: Grid, charger: ChargerParams, params: PlannerParams,
                       controller, seed: int, centralized: bool,
                       team_size: int, drone: int = 0) -> 'ChargerPlanner':
        """The planner of a drone whose controller has ``controller`` (ControllerParams):
        the part of ε that program keeps — the whole ε for the centralized team's program,
        else ``controller.safety_share`` in a team of ``team_size``."""
        c = controller
        return cls(grid, charger, params, c.sigma_localization_m, c.safety_epsilon, seed,
                   c.safety_margin_m, share='team' if centralized else c.safety_share,
                   team_size=1 if centralized else team_size, drone=drone)

    def update(self, time_s: float, position: Sequence[float], unsafe: np.ndarray,
               neighbours: np.ndarray | None = None) -> PlanResult | None:
        """Replan if needed (returns that plan's result), then drop reached waypoints."""
        x = np.asarray(position, dtype=float)
        result = None
        growth = self._growth(time_s, unsafe) if self.params.front_reach > 0.0 else None
        if self._needs_plan(time_s, x, unsafe):
            near = (np.empty((0, 2)) if neighbours is None
                    else np.asarray(neighbours, dtype=float).reshape(-1, 2))
            epsilon = drone_epsilon(self.epsilon, self.share, self.team_size,
                                    1 + int(np.isfinite(near).all(axis=1).sum()))
            result = plan_to_charger(self.grid, x, unsafe, self.charger, self.params,
                                     self.sigma_m, epsilon, neighbours, self.margin_m,
                                     growth, plan_seed(self.seed, self.drone, self.plans))
            self.plans += 1
            self.last = result
            self._planned_at = time_s
            if result.status == 'ok':
                # RRT paths differ from plan to plan: a longer one would make the energy
                # needed jump. Keep the current path while it is still safe and shorter.
                # Near the start, within the way out to the valid point, nothing is valid.
                field = result.field
                leeway = result.escape_m + field.fine_cell if field and result.escape_m else 0.0
                if not (self.path is not None and field is not None
                        and path_is_safe(field, x, self.path, leeway)
                        and path_length(x, self.path) <= path_length(x, result.path)):
                    self.path = result.path
                self._unsafe_then = np.asarray(unsafe, dtype=bool).copy()
        self._drop_reached(x)
        return result

    def _growth(self, time_s: float, unsafe: np.ndarray) -> np.ndarray | None:
        """The cells of A that turned unsafe within the last ``FRONT_WINDOW_S`` (None until
        an A that old was seen, or for an A of the wrong shape)."""
        now = np.asarray(unsafe).astype(bool)
        if now.shape != self.grid.shape:
            return None
        history = self._history
        history.append((time_s, now))
        # Keep the newest A at least the window old, and what came after it.
        while len(history) > 1 and time_s - history[1][0] >= FRONT_WINDOW_S:
            history.popleft()
        then_s, then = history[0]
        return now & ~then if time_s - then_s >= FRONT_WINDOW_S else None

    def _needs_plan(self, time_s: float, x: np.ndarray, unsafe: np.ndarray) -> bool:
        since = time_s - self._planned_at
        if self.path is None:
            # Without a path, retry often, but not every step (a plan may take its budget).
            return since >= 0.25 * self.params.replan_period_s
        if since >= self.params.replan_period_s:
            return True
        if since < 0.25 * self.params.replan_period_s:
            return False      # the triggers below fire often under noise: not every step
        if distance_to_polyline(x, self.path) > self.params.deviation_tolerance_m:
            return True
        unsafe = np.asarray(unsafe)
        if self._unsafe_then is None or unsafe.shape != self._unsafe_then.shape:
            return True
        changed = unsafe.astype(bool) != self._unsafe_then
        if not changed.any():
            return False
        rows, cols = np.nonzero(changed)
        cells = np.column_stack([self.grid.x_centres[cols], self.grid.y_centres[rows]])
        near = distances_to_polyline(cells, np.vstack([x, self.path]))
        return bool(near.min() <= self.params.corridor_m)

    def _drop_reached(self, x: np.ndarray) -> None:
        while self.path is not None and len(self.path) > 1 and \
                math.hypot(*(self.path[0] - x)) <= self.params.reached_m:
            self.path = self.path[1:]


def path_length(start: np.ndarray, path: np.ndarray) -> float:
    """Length of the polyline from ``start`` through the waypoints."""
    line = np.vstack([start, path])
    return float(np.hypot(*np.diff(line, axis=0).T).sum())


def path_is_safe(field: BarrierField, start: np.ndarray, path: np.ndarray,
                 leeway_m: float = 0.0) -> bool:
    """Every point of the polyline, sampled every fine cell, is valid for planning; points
    within ``leeway_m`` of the start are not checked."""
    line = np.vstack([start, path])
    for a, b in zip(line[:-1], line[1:]):
        n = max(2, int(math.ceil(np.hypot(*(b - a)) / field.fine_cell)) + 1)
        if not all(field.is_valid(x, y) for x, y in np.linspace(a, b, n)
                   if leeway_m <= 0.0 or math.hypot(x - start[0], y - start[1]) > leeway_m):
            return False
    return True


def distances_to_polyline(points: np.ndarray, polyline: np.ndarray) -> np.ndarray:
    """Distance from each of ``points`` (m, 2) to a polyline (k, 2), shape (m,)."""
    p = np.asarray(points, dtype=float).reshape(-1, 2)
    line = np.asarray(polyline, dtype=float).reshape(-1, 2)
    if len(line) == 1:
        return np.hypot(*(p - line[0]).T)
    a, ab = line[:-1], np.diff(line, axis=0)                  # segments (k−1, 2)
    rel = p[:, None, :] - a[None, :, :]                       # (m, k−1, 2)
    t = np.clip(np.einsum('mkj,kj->mk', rel, ab) /
                np.maximum(np.einsum('kj,kj->k', ab, ab), 1e-12), 0.0, 1.0)
    gap = rel - t[..., None] * ab[None, :, :]
    return np.hypot(gap[..., 0], gap[..., 1]).min(axis=1)


def distance_to_polyline(point: np.ndarray, polyline: np.ndarray) -> float:
    """Distance from one point to a polyline (k, 2)."""
    return float(distances_to_polyline(point, polyline)[0])
