"""The quadratic program shared by the decentralized (n = 1) and centralized (n = N) controllers.

Variables z = (u_1, f_1, …, u_n, f_n, s, σ_E,1..n, σ_S, σ_C); written for the OSQP backend,
whose discs are inscribed polygons (the Clarabel backend keeps the exact discs as cones)::

    min  Σ_i |u_i − u_i°|² + ζ f_i²  +  γ s  +  W_E Σ_i σ_E,i  +  W_S (σ_S + σ_C)
    s.t. Σ_i a_i·u_i + b_i f_i − s        ≤ −α_v V − c            (CLF)
         −Σ_i 2 g_i·u_i − σ_S             ≤ α_h h_s − 2 D_m Σ q_i − δ   (spatial safety)
         n_k·u_i                          ≤ u_max cos(π/M)        (speed polygon, per drone)
         n_k·u_i − σ_E,i                  ≤ n_k·u_c,i + R_i cos(π/M)    (energy polygon)
         ∓u_i,x, ∓u_i,y                   ≤ geofence bounds       (stay inside Ω)
         −d_k·(u_p − u_q) − σ_C           ≤ r_k                   (collision rows)
         0 ≤ f_i ≤ f_max,i,   s ≥ 0,   0 ≤ σ ≤ σ_max

u_i° is a preferred velocity, 0 except for a drone flying home to refill its tank.

The relaxation variables σ are held at 0 (σ_max = 0) unless the program is infeasible; then
they are released in the documented priority order, each stage a re-solve of the same solver
workspace with new bounds (SPEC §2.7): first the energy barrier gives way, then spatial safety
and collision together. The CLF always has its slack s, and leaves the program in the relaxed
stages: the task gives way entirely before any barrier does (with its slack alone, a CLF of
large scale could outbid a barrier's relaxation weight and pull a drone with an empty battery
towards the fire). The speed polygon and the flow bounds
never give way, so the last stage is always feasible.

Solvers, both set up once on the fixed sparsity and only updated each step:

* ``clarabel`` (default): an interior-point method with the speed and energy discs exact,
  as second-order cones |u_i| ≤ u_max and |u_i − u_c,i| ≤ R_i + σ_E,i; its iteration count
  hardly depends on the conditioning.
* ``osqp``: ADMM, warm-started from the previous step. Fast when it converges, but on this
  program it often does not within a useful budget: the CLF's linear slack cost makes the
  program LP-like and the CLF, safety and collision rows are often nearly parallel
  (``firefleet bench controller`` prints both, and docs/controller.md has the figures). Its
  discs are inscribed regular M-gons, a safe inner approximation. Should every OSQP stage
  fail, the step is solved by Clarabel as a safety net.

Only if Clarabel fails too is the step 'failed'.

Nominal pass-through: the cost is ≥ 0 on the feasible set (s, σ ≥ 0) and 0 only at the
nominal point z° = (u_i°, f_i = 0, s = 0, σ = 0). When z° meets every constraint it is the
unique optimum, and it is returned without a solver call (status ``nominal: feasible``): the
safety filter's "a safe nominal input passes unchanged". These are the steps with nothing to
do: no fire in view and no barrier near, or a CLF that already decreases fast enough
(``firefleet bench controller`` prints their share).

OSQP is set up once with the sparsity of every row (coefficients that may be 0 are kept as
explicit entries) and each step only updates the changing coefficients and bounds.

Tolerance: with OSQP the hard rows (speed, energy, safety, collision) are tightened by 5 × its
tolerance (5e-4 m/s), so an answer accurate only to that tolerance still meets them exactly.

Conditioning: every row is divided by the norm of its coefficients on (u, f), so that all rows
and all relaxations are in velocity units; the CLF slack's weight is multiplied by the same
factor, which leaves the optimum unchanged. Relaxations held at 0 carry no cost while held.
Without this, ADMM needed thousands of iterations (or never converged) on steps where the CLF
and the safety rows are nearly parallel; with it, about a hundred.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Sequence

import clarabel
import numpy as np
import osqp
import scipy.sparse as sp

from uav_density_controller.energy import inscribed_polygon

INF = np.inf
STAGES = ('none', 'energy', 'safety')      # which relaxations are open, in order
FAMILIES = ('clf', 'safety', 'speed', 'energy', 'geofence', 'collision')
_SPEED, _ENERGY = FAMILIES.index('speed'), FAMILIES.index('energy')
# A row whose coefficients on (u, f) are this small cannot be acted on by any input: it is
# dropped (its bound opened) instead of being divided by ~0.
NEGLIGIBLE_ROW = 1e-6


@dataclasses.dataclass(frozen=True)
class QPSettings:
    """Solver settings and the weights of the relaxations (fixed per controller instance)."""

    flow_weight: float
    clf_slack_weight: float
    energy_slack_weight: float     # per m/s by which the energy polygon is widened
    safety_slack_weight: float     # per m/s by which a safety or collision row is moved
    polygon_sides: int
    solver: str = 'clarabel'       # 'clarabel' or 'osqp'
    eps: float = 1e-4              # OSQP's tolerances
    max_iter: int = 4000


@dataclasses.dataclass
class QPData:
    """One step's coefficients and bounds; arrays are per decision drone unless noted."""

    clf_a: np.ndarray              # (n, 2)
    clf_b: np.ndarray              # (n,)
    clf_rhs: float                 # −α_v V − c (all constant terms)
    safety_g: np.ndarray           # (n, 2): the row is −2 g_i·u_i ≤ safety_rhs
    safety_rhs: float
    speed_limit: float             # u_max
    energy_centre: np.ndarray      # (n, 2)
    energy_radius_sq: np.ndarray   # (n,); +inf drops the row (inside C)
    geofence: np.ndarray           # (n, 4): bounds of (−u_x, +u_x, −u_y, +u_y)
    collision_d: np.ndarray        # (K, 2): rows −d_k·(u_p − u_q) ≤ r_k
    collision_rhs: np.ndarray      # (K,), +inf for unused rows
    max_flow: np.ndarray           # (n,)
    preferred: np.ndarray | None = None   # (n, 2): u_i° of the cost |u_i − u_i°|² (None: 0)


@dataclasses.dataclass(frozen=True)
class QPSolution:
    velocity: np.ndarray           # (n, 2)
    flow: np.ndarray               # (n,)
    clf_slack: float
    energy_relaxation: np.ndarray  # (n,)
    safety_relaxation: float
    collision_relaxation: float
    stage: str                     # the last relaxation stage used ('none' when feasible)
    clamped: tuple[str, ...]       # barriers demanding more than full speed (gave way too)
    status: str                    # '<solver>: <status>' of the accepted solve, or why none was
    iterations: int
    solve_time_s: float
    active: tuple[str, ...]        # constraint families holding with equality


class TeamQP:
    """OSQP workspace for n decision drones and the given collision rows.

    Parameters
    ----------
    n : int
        Decision drones.
    collision_pairs : sequence of (p, q)
        Row k constrains u_p − u_q (q = None: u_p alone, the decentralized form).
    settings : QPSettings
    """

    def __init__(self, n: int, collision_pairs: Sequence[tuple[int, int | None]],
                 settings: QPSettings) -> None:
        self.n = n
        self.pairs = list(collision_pairs)
        self.settings = settings
        self.normals, self.cos_half = inscribed_polygon(settings.polygon_sides)
        m = settings.polygon_sides
        k = len(self.pairs)
        # variable layout: u_i at 3i, 3i+1 and f_i at 3i+2, then the slacks
        self.js = 3 * n
        self.jE = 3 * n + 1
        self.jS = 4 * n + 1
        self.jC = 4 * n + 2
        self.nv = 4 * n + 3
        # row layout
        self.r_clf, self.r_safe = 0, 1
        self.r_speed = 2
        self.r_energy = self.r_speed + n * m
        self.r_fence = self.r_energy + n * m
        self.r_coll = self.r_fence + 4 * n
        self.r_bound = self.r_coll + k
        bound_cols = [3 * i + 2 for i in range(n)] + [self.js] + \
            [self.jE + i for i in range(n)] + [self.jS, self.jC]
        self.nr = self.r_bound + len(bound_cols)

        rows, cols, vals = [], [], []

        def entry(r: int, c: int, v: float = 0.0) -> int:
            rows.append(r)
            cols.append(c)
            vals.append(v)
            return len(rows) - 1

        # Entries whose values change every step, as index arrays into the entry list.
        self._e_clf_u = np.array([[entry(0, 3 * i), entry(0, 3 * i + 1)] for i in range(n)])
        self._e_clf_f = np.array([entry(0, 3 * i + 2) for i in range(n)])
        entry(0, self.js, -1.0)
        self._e_safe_u = np.array([[entry(1, 3 * i), entry(1, 3 * i + 1)] for i in range(n)])
        entry(1, self.jS, -1.0)
        for i in range(n):
            for s in range(m):
                nx, ny = self.normals[s]
                r = self.r_speed + i * m + s
                entry(r, 3 * i, nx)
                entry(r, 3 * i + 1, ny)
                r = self.r_energy + i * m + s
                entry(r, 3 * i, nx)
                entry(r, 3 * i + 1, ny)
                entry(r, self.jE + i, -1.0)
            for s, (axis, sign) in enumerate(((0, -1.0), (0, 1.0), (1, -1.0), (1, 1.0))):
                entry(self.r_fence + 4 * i + s, 3 * i + axis, sign)
        # Collision row r: −d_r/|d_r| on u_p and, for a pair, +d_r/|d_r| on u_q.
        coll_p, coll_q, coll_q_rows = [], [], []
        for r, (p, q) in enumerate(self.pairs):
            coll_p.append([entry(self.r_coll + r, 3 * p), entry(self.r_coll + r, 3 * p + 1)])
            if q is not None:
                coll_q.append([entry(self.r_coll + r, 3 * q),
                               entry(self.r_coll + r, 3 * q + 1)])
                coll_q_rows.append(r)
            entry(self.r_coll + r, self.jC, -1.0)
        self._e_coll_p = np.array(coll_p, dtype=np.int64).reshape(-1, 2)
        self._e_coll_q = np.array(coll_q, dtype=np.int64).reshape(-1, 2)
        self._coll_q_rows = np.array(coll_q_rows, dtype=np.int64)
        # A pair row moves u_p − u_q, which can change twice as fast as one drone.
        self._pair_reach = 2.0 if coll_q_rows else 1.0
        for r, c in enumerate(bound_cols):
            entry(self.r_bound + r, c, 1.0)

        # CSC with every entry kept (even zeros): remember where each entry lands.
        order = sp.coo_matrix((np.arange(1, len(rows) + 1, dtype=float), (rows, cols)),
                              shape=(self.nr, self.nv)).tocsc()
        self._perm = order.data.astype(np.int64) - 1
        self._values = np.array(vals, dtype=float)
        self._rows = np.array(rows, dtype=np.int64)
        self._cols = np.array(cols, dtype=np.int64)
        self._csc_index = (order.indices.copy(), order.indptr.copy())

        p_diag = np.zeros(self.nv)
        for i in range(n):
            p_diag[3 * i] = p_diag[3 * i + 1] = 2.0
            p_diag[3 * i + 2] = 2.0 * settings.flow_weight
        self._q = np.zeros(self.nv)
        self._q[self.js] = settings.clf_slack_weight
        self._q[self.jE:self.jE + n] = settings.energy_slack_weight
        self._q[self.jS] = self._q[self.jC] = settings.safety_slack_weight
        self._lower = np.full(self.nr, -INF)
        self._upper = np.full(self.nr, INF)
        self._lower[self.r_bound:] = 0.0
        self._released: str | None = None   # the stage ``_release`` last set up
        # Row → constraint family, for reporting which constraints are active.
        self._family = np.repeat(np.arange(len(FAMILIES)), [
            1, 1, self.r_energy - self.r_speed, self.r_fence - self.r_energy,
            self.r_coll - self.r_fence, self.r_bound - self.r_coll])
        self._active_tol = 10.0 * settings.eps
        self._linear_row = np.ones(self.r_bound, dtype=bool)   # the polygons are judged apart
        self._linear_row[self.r_speed:self.r_fence] = False
        # OSQP's hard rows are tightened by a few of its tolerances, so that an answer
        # accurate only to that tolerance still meets the exact constraint (Clarabel solves
        # to 1e-8 and needs none).
        self._margin = 5.0 * settings.eps if settings.solver == 'osqp' else 0.0
        self._p = sp.diags(p_diag).tocsc()
        # Clarabel workspaces: the first stage's, without the relaxations (the last columns
        # of z), and the relaxed stages'.
        self._interior = {'none': _InteriorPoint(self, self.jE),
                          'relaxed': _InteriorPoint(self, self.nv)}
        if settings.solver == 'osqp':
            self._solver = osqp.OSQP()
            self._solver.setup(self._p, self._q, self._matrix(), self._lower,
                               self._upper, verbose=False, eps_abs=settings.eps,
                               eps_rel=settings.eps, polishing=True,
                               max_iter=settings.max_iter, warm_starting=True)

    def _matrix(self) -> sp.csc_matrix:
        indices, indptr = self._csc_index
        return sp.csc_matrix((self._values[self._perm], indices, indptr),
                             shape=(self.nr, self.nv))

    def _fill(self, data: QPData) -> None:
        v, up = self._values, self._upper
        n = self.n
        clf_scale = _row_scale(data.clf_a, data.clf_b)
        safety_scale = _row_scale(data.safety_g, factor=2.0)    # the row's −2 g
        self._clf_scale = clf_scale or 1.0
        v[self._e_clf_u] = data.clf_a / self._clf_scale
        v[self._e_clf_f] = data.clf_b / self._clf_scale
        v[self._e_safe_u] = -2.0 * data.safety_g / (safety_scale or 1.0)
        # Normalised right-hand sides are kept O(u_max): a CLF demand beyond any reachable
        # decrease only adds a constant to the slack (same optimum), and a barrier demand
        # beyond full speed becomes "full speed along its gradient", reported as giving way.
        # Huge values would otherwise loosen OSQP's relative tolerances.
        reach = data.speed_limit * self.cos_half
        margin = self._margin
        clf_floor = -2.0 * max(data.speed_limit, float(data.max_flow.max())) - 1.0
        up[self.r_clf] = max(data.clf_rhs / clf_scale, clf_floor) if clf_scale else INF
        self._clf_upper = up[self.r_clf]
        safety_rhs = data.safety_rhs / safety_scale if safety_scale else INF
        barrier_floor = -reach * self._pair_reach
        self.clamped = []
        if safety_rhs < -reach:
            self.clamped.append('safety')
        up[self.r_safe] = max(safety_rhs, -reach) - margin
        if len(self.pairs):
            d, rhs = data.collision_d, data.collision_rhs
            scale = np.hypot(d[:, 0], d[:, 1])
            used = np.isfinite(rhs) & (scale > NEGLIGIBLE_ROW)
            if not used.all():          # unused rows: no coefficients, no bound
                scale = np.where(used, scale, 1.0)
                d = np.where(used[:, None], d, 0.0)
                rhs = np.where(used, rhs, INF)
            coef = d / -scale[:, None]
            v[self._e_coll_p] = coef
            if len(self._coll_q_rows):
                v[self._e_coll_q] = -coef[self._coll_q_rows]
            rhs = rhs / scale
            if rhs.min() < barrier_floor:
                self.clamped.append('collision')
            rows = up[self.r_coll:self.r_bound]
            np.maximum(rhs, barrier_floor, out=rows)
            if margin:
                rows -= margin
        if self.settings.solver == 'osqp':     # the polygons (Clarabel has exact discs)
            up[self.r_speed:self.r_energy] = reach - margin
            radius = np.sqrt(np.maximum(data.energy_radius_sq, 0.0))
            energy = (data.energy_centre @ self.normals.T + (radius * self.cos_half)[:, None]
                      - margin)
            energy[np.isinf(data.energy_radius_sq)] = INF
            up[self.r_energy:self.r_fence] = energy.ravel()
        up[self.r_fence:self.r_coll] = data.geofence.reshape(-1)
        b = self.r_bound
        up[b:b + n] = data.max_flow
        up[b + n] = INF
        self._q[self.js] = self.settings.clf_slack_weight * self._clf_scale
        # |u − u°|² = |u|² − 2 u°·u + const
        if data.preferred is None:
            self._q[0:3 * n:3] = self._q[1:3 * n:3] = 0.0
        else:
            self._q[0:3 * n:3] = -2.0 * data.preferred[:, 0]
            self._q[1:3 * n:3] = -2.0 * data.preferred[:, 1]

    def _release(self, stage: str) -> None:
        """Open the relaxations of ``stage`` (and the stages before it); pin the others at 0."""
        n, b, q = self.n, self.r_bound + self.n + 1, self._q
        energy_open = stage in ('energy', 'safety')
        safety_open = stage == 'safety'
        # The task comes last: once a barrier must give way, the CLF leaves the program, so
        # that no slack cost, however large the CLF's scale, buys a barrier's violation.
        self._upper[self.r_clf] = INF if energy_open else self._clf_upper
        if stage == self._released:       # the bounds and costs below are as they were
            return
        self._released = stage
        self._upper[b:b + n] = INF if energy_open else 0.0
        self._upper[b + n:b + n + 2] = INF if safety_open else 0.0
        q[self.jE:self.jE + n] = self.settings.energy_slack_weight if energy_open else 0.0
        q[self.jS] = q[self.jC] = self.settings.safety_slack_weight if safety_open else 0.0

    def solve(self, data: QPData, first_stage: str = 'none') -> QPSolution:
        """Solve, relaxing in order from ``first_stage`` until a stage is feasible.

        An energy disc that misses the speed disc rules out the first stage without asking the
        solver, whose infeasibility detection is slow.
        """
        started = time.perf_counter()
        first_stage = STAGES[max(STAGES.index(first_stage),
                                 STAGES.index(self._hopeless_up_to(data)))]
        self._fill(data)
        iterations, status, z, stage = 0, 'not solved', None, first_stage
        if first_stage == 'none':
            self._release('none')
            z = self._nominal_if_feasible(data)
            status = 'nominal: feasible'
        if z is None and self.settings.solver == 'osqp':
            self._solver.update(Ax=self._values[self._perm])
            for stage in STAGES[STAGES.index(first_stage):]:
                self._release(stage)
                self._solver.update(q=self._q, l=self._lower, u=self._upper)
                result = self._solver.solve(raise_error=False)
                iterations += result.info.iter
                status = f'osqp: {result.info.status}'
                if result.info.status == 'solved' and np.isfinite(result.x).all():
                    z = np.array(result.x)     # our own copy: the answer outlives the workspace
                    break
            first_stage = 'safety'    # what is left for the safety net below
        if z is None:
            for stage in STAGES[STAGES.index(first_stage):]:
                self._release(stage)
                workspace = self._interior['none' if stage == 'none' else 'relaxed']
                z, status, count = workspace.solve(data)
                iterations += count
                if z is not None:
                    break
        elapsed = time.perf_counter() - started
        if z is None:
            zero = np.zeros(self.n)
            return QPSolution(np.zeros((self.n, 2)), zero, 0.0, zero, 0.0, 0.0, stage,
                              tuple(self.clamped), f'failed: {status}', iterations, elapsed, ())
        n = self.n
        per_drone = z[:3 * n].reshape(n, 3)
        velocity, flow = per_drone[:, :2], per_drone[:, 2]
        return QPSolution(
            velocity=velocity, flow=flow,
            clf_slack=max(0.0, float(np.vdot(data.clf_a, velocity) + data.clf_b @ flow
                                     - data.clf_rhs)),
            energy_relaxation=np.maximum(z[self.jE:self.jE + n], 0.0),
            safety_relaxation=max(0.0, float(z[self.jS])),
            collision_relaxation=max(0.0, float(z[self.jC])),
            stage=stage, clamped=tuple(self.clamped), status=status, iterations=iterations,
            solve_time_s=elapsed, active=self._active(z, data))

    def _activity(self, z: np.ndarray) -> np.ndarray:
        """A z for every row (the polygons included)."""
        return np.bincount(self._rows, weights=self._values * z[self._cols], minlength=self.nr)

    def _nominal_if_feasible(self, data: QPData) -> np.ndarray | None:
        """z° = (u_i°, f_i = 0, s = 0, σ = 0) if it meets every row of the current stage and
        the exact discs, else None (see the module's docstring: then it is the optimum)."""
        # Most steps fail on the CLF row alone: look at it before the whole matrix.
        clf = (0.0 if data.preferred is None else
               float(np.vdot(data.clf_a, data.preferred)) / self._clf_scale)
        if not clf <= self._upper[self.r_clf]:
            return None
        preferred = np.zeros((self.n, 2)) if data.preferred is None else data.preferred
        z = np.zeros(self.nv)
        z[:3 * self.n].reshape(self.n, 3)[:, :2] = preferred
        activity = self._activity(z)
        if not ((activity <= self._upper).all() and (activity >= self._lower).all()):
            return None
        # The exact discs (Clarabel's; OSQP's polygons lie inside them and are rows above).
        speed_sq = np.einsum('ij,ij->i', preferred, preferred)
        if not (speed_sq <= data.speed_limit ** 2).all():
            return None
        off = preferred - data.energy_centre
        inside = np.einsum('ij,ij->i', off, off) <= data.energy_radius_sq   # inf: no row
        return z if inside.all() else None

    def _hopeless_up_to(self, data: QPData) -> str:
        """'energy' when some energy disc misses the speed disc (or is empty), else 'none'."""
        reach = data.speed_limit * self.cos_half
        # Per drone in floats: n is small, and numpy's per-call cost is this test's cost.
        for (cx, cy), r_sq in zip(data.energy_centre.tolist(), data.energy_radius_sq.tolist()):
            if math.isfinite(r_sq) and (r_sq < 0 or math.hypot(cx, cy) - math.sqrt(r_sq)
                                        > reach):
                return 'energy'
        return 'none'

    def _active(self, z: np.ndarray, data: QPData) -> tuple[str, ...]:
        """Constraint families holding with equality at z (within solver accuracy).

        Linear rows are judged by their slack; the discs by geometry, so that the polygon
        (OSQP) and the exact-disc (Clarabel) answers are judged alike: on a disc when within
        the polygon's ring, |u − c| ≥ R cos(π/M).
        """
        activity = self._activity(z)[:self.r_bound]
        upper = self._upper[:self.r_bound]
        # Open rows (upper = inf) would compare inf ≤ inf: the mask leaves them out.
        tight = (np.isfinite(upper) & self._linear_row
                 & (upper - activity <= self._active_tol * (1.0 + np.abs(upper))))
        hit = np.zeros(len(FAMILIES), dtype=bool)
        hit[self._family[tight]] = True
        hit = hit.tolist()
        # The discs per drone in floats (a few numbers each: numpy's per-call cost is most
        # of it otherwise).
        ring = self.cos_half - 10 * self._active_tol
        speed = data.speed_limit * ring
        for (ux, uy), (cx, cy), r_sq in zip(z[:3 * self.n].reshape(self.n, 3)[:, :2].tolist(),
                                            data.energy_centre.tolist(),
                                            data.energy_radius_sq.tolist()):
            hit[_SPEED] = hit[_SPEED] or math.hypot(ux, uy) >= speed
            hit[_ENERGY] = hit[_ENERGY] or (math.isfinite(r_sq) and math.hypot(
                ux - cx, uy - cy) >= math.sqrt(max(r_sq, 0.0)) * ring)
        return tuple(name for name, on in zip(FAMILIES, hit) if on)


def _row_scale(*coefficients: np.ndarray, factor: float = 1.0) -> float:
    """Norm of a row's coefficients on (u, f), ``factor`` times the given ones, or 0 for a
    row no input can act on."""
    norm = factor * math.sqrt(sum(float(np.vdot(c, c)) for c in coefficients))
    return norm if norm > NEGLIGIBLE_ROW else 0.0


class _InteriorPoint:
    """A persistent Clarabel workspace for the program with the EXACT discs (second-order cones).

    The linear rows (all but the polygons) become A z ≤ u (an infinite u becomes ``_OPEN``, far
    beyond any normalised row) and, where l is finite, −A z ≤ −l. Each drone's speed disc
    |u_i| ≤ u_max and energy disc |u_i − u_c| ≤ R + σ_E are second-order cones. The sparsity
    never changes, so each solve only updates the data.

    ``variables``: this workspace has the first ``variables`` entries of z (the others are 0
    in its answers, and the rows left with no entry go). The first stage has no relaxations
    σ, the last entries: held at 0 by the bounds 0 ≤ σ ≤ 0, each would be an equality
    written as two inequalities, which leaves an interior-point method no interior to move
    in.
    """

    _OPEN = 1e3   # normalised rows are in m/s: this bound never binds

    def __init__(self, qp: TeamQP, variables: int) -> None:
        self.qp = qp
        self._width = variables
        kept = qp._cols < variables
        linear = kept & ((qp._rows < qp.r_speed) | (qp._rows >= qp.r_fence))
        self._linear_rows = np.unique(qp._rows[linear])
        self._lower_rows = np.intersect1d(np.flatnonzero(np.isfinite(qp._lower)),
                                          self._linear_rows)
        # Entries of the linear rows, then their negated copies for the lower bounds.
        row_of = np.full(qp.nr, -1)
        row_of[self._linear_rows] = np.arange(len(self._linear_rows))
        upper_entries = np.flatnonzero(linear)
        lower_entries = np.flatnonzero(kept & np.isin(qp._rows, self._lower_rows))
        n_lin = len(self._linear_rows)
        lower_row_of = {r: n_lin + k for k, r in enumerate(self._lower_rows)}
        rows = list(row_of[qp._rows[upper_entries]]) + \
            [lower_row_of[r] for r in qp._rows[lower_entries]]
        cols = list(qp._cols[upper_entries]) + list(qp._cols[lower_entries])
        self._select = np.concatenate([upper_entries, lower_entries])
        self._sign = np.concatenate([np.ones(len(upper_entries)), -np.ones(len(lower_entries))])
        n_nonneg = n_lin + len(self._lower_rows)
        # Cones, per drone: (u_max, u_x, u_y) and (R + σ_E, u_x − c_x, u_y − c_y).
        cone_values = []
        for i in range(qp.n):
            base = n_nonneg + 6 * i
            for r, c in ((base + 1, 3 * i), (base + 2, 3 * i + 1), (base + 3, qp.jE + i),
                         (base + 4, 3 * i), (base + 5, 3 * i + 1)):
                if c < variables:
                    rows.append(r)
                    cols.append(c)
                    cone_values.append(-1.0)
        self._cone_values = np.array(cone_values)
        self._n_nonneg = n_nonneg
        shape = (n_nonneg + 6 * qp.n, variables)
        order = sp.coo_matrix((np.arange(1, len(rows) + 1, dtype=float), (rows, cols)),
                              shape=shape).tocsc()
        # Each matrix entry in CSC order, as an entry of [TeamQP's values, cone values] times a
        # sign, so that a step's update is one gather.
        source = order.data.astype(np.int64) - 1
        linear_entry = source < len(self._select)
        self._gather = np.where(linear_entry, self._select[np.minimum(source, len(self._select)
                                                                      - 1)],
                                len(qp._values) + source - len(self._select))
        self._gather_sign = np.where(linear_entry,
                                     self._sign[np.minimum(source, len(self._sign) - 1)], 1.0)
        self._values = np.concatenate([qp._values, self._cone_values])
        matrix = sp.csc_matrix((self._data(qp._values), order.indices, order.indptr),
                               shape=shape)
        settings = clarabel.DefaultSettings()
        settings.verbose = False
        settings.presolve_enable = False          # both needed for in-place data updates
        settings.input_sparse_dropzeros = False
        settings.max_iter = 100
        # The rows are normalised already, and the program is tiny: equilibration and
        # iterative refinement only cost time here (they doubled the solve time in our
        # measurements, for the same answers to the tests' tolerances).
        settings.equilibrate_enable = False
        settings.iterative_refinement_enable = False
        cones = [clarabel.NonnegativeConeT(n_nonneg)] + \
            [clarabel.SecondOrderConeT(3) for _ in range(2 * qp.n)]
        p = qp._p[:variables, :variables].tocsc()
        self._solver = clarabel.DefaultSolver(p, np.zeros(variables), matrix,
                                              np.full(shape[0], self._OPEN), cones, settings)
        # The lower bounds (0 ≤ f, s, σ) never change: their rows are written once.
        self._bound = np.zeros(shape[0])
        self._bound[len(self._linear_rows):n_nonneg] = -qp._lower[self._lower_rows]

    def _data(self, values: np.ndarray) -> np.ndarray:
        """The matrix's entries in CSC order from TeamQP's ``values``."""
        self._values[:len(values)] = values
        return self._values[self._gather] * self._gather_sign

    def solve(self, data: QPData) -> tuple[np.ndarray | None, str, int]:
        """(z or None, status, iterations) for the current rows and this step's discs."""
        qp, b, m = self.qp, self._bound, self._n_nonneg
        b[:len(self._linear_rows)] = np.minimum(qp._upper[self._linear_rows], self._OPEN)
        # Per drone (u_max, 0, 0; R, −u_c): in floats, a few numbers each; inside C (R² = ∞)
        # the energy disc is open.
        b[m:].reshape(-1, 6)[:] = [
            (data.speed_limit, 0.0, 0.0, self._OPEN, 0.0, 0.0) if math.isinf(r_sq) else
            (data.speed_limit, 0.0, 0.0, math.sqrt(max(r_sq, 0.0)), -cx, -cy)
            for (cx, cy), r_sq in zip(data.energy_centre.tolist(),
                                      data.energy_radius_sq.tolist())]
        self._solver.update(q=qp._q[:self._width], b=b, A=self._data(qp._values))
        solution = self._solver.solve()
        z = np.zeros(qp.nv)
        z[:self._width] = solution.x
        outcome = str(solution.status)
        if outcome in ('Solved', 'AlmostSolved') and np.isfinite(z).all():
            return z, f'clarabel: {outcome}', solution.iterations
        return None, f'clarabel: {outcome}', solution.iterations
