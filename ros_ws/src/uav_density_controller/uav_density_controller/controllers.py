"""The decentralized (per drone) and centralized (per team) safe, energy-aware density controllers.

Both assemble the same program (``qp.TeamQP``, whose docstring writes it out) from the same
coefficient builders (``coefficients``, ``energy``); they differ only in who the decision
drones are, what each knows, and where the integrals run:

* decentralized, drone i: decides (u_i, f_i); its neighbours N_i = {j : |x̂_j − x̂_i| ≤ d} enter
  the CLF with their last commanded velocity and f_j = 0, and the safety barrier through the
  worst case δ_i; the target comes from i's fused local map; integrals over the box around
  {i} ∪ N_i, so a step costs the same on any grid;
* centralized: decides every (u_j, f_j) at once from the true temperature field, one CLF and
  one safety barrier for the team, over the whole grid.

Inputs that cannot be trusted (non-finite or out-of-domain positions, a bad path, a malformed
unsafe mask) never raise: the drone gets the safe command — zero velocity, no spray — and the
result says why.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from fire_env.grid import Grid
from fire_env.regions import RegionThresholds
from uav_density_controller.coefficients import (SafetyTerms, clf_terms, collision_gradient,
                                                 collision_value, drone_epsilon, guard_band,
                                                 safety_share_terms, safety_terms,
                                                 spray_footprint_sigma,
                                                 worst_case_neighbour_term)
from uav_density_controller.densities import Region
from uav_density_controller.energy import (IDLE_SPEED_MPS, PathError, energy_disc, path_energy,
                                           ready)
from uav_density_controller.layers import (air_layers, at_work, pad_clear, share_layer,
                                           transit_clear)
from uav_density_controller.local_map import LocalMap
from uav_density_controller.params import (ChargerParams, ControllerParams, EnergyParams,
                                           SensingParams)
from uav_density_controller.qp import QPData, QPSettings, TeamQP
from uav_density_controller.target import target_density

# A relaxation larger than this counts as "the constraint gave way".
RELAXATION_TOL = 1e-6
# Interior-point answers approach bounds to ~1e-9, not exactly: commands below these are
# zero (far below any autopilot's or pump's resolution).
VELOCITY_DEADBAND_MPS = 1e-6
FLOW_DEADBAND_PS = 1e-4
# Where a drone with an unusable position is parked for the team's integrals: so far away that
# its Gaussian is exactly 0 on the grid, yet finite.
_FAR_AWAY = np.array([1e6, 1e6])
_PAD_BUSY = 'docked: a teammate in the air over the pad'
GROUNDED = 'grounded: landed by the battery failsafe'
WAITING = 'waiting on the ground: no safe path home'
WAITING_SHORTER = 'waiting on the ground: the way home is longer than the battery allows'
DESCENDING = 'no safe path home: descending to wait on the ground'


@dataclasses.dataclass(frozen=True)
class DroneState:
    """What a controller knows of one drone at one step.

    Attributes
    ----------
    position_m : ndarray, shape (2,)
        Measured position x̂ [m; map frame, ENU].
    water : float
        Tank level w ∈ [0, 1].
    energy : float
        Battery E ∈ [0, 1] (not needed for neighbours).
    velocity_mps : ndarray, shape (2,)
        Last commanded velocity [m/s; map frame] (the neighbours' motion prediction).
    docked : bool
        Landed on a charging pad in C: it holds still until full (``energy.ready``), then
        stays parked until its controller commands it to move; no collision obstacle to the
        drones in the air.
    returning : bool
        Committed to flying home (``_Program.return_velocity``): it travels in the transit
        layer (``_Program.same_layer``).
    in_transit : bool or None
        Where its altitude is known (over DDS, and in the batch simulator's own state):
        whether it is in the transit layer now; None where a drone is taken to change layer
        the moment it commits (``layers.air_layers``).
    number : int or None
        Its number in the team (``uavN``), where known: of two drones ready on their pads side
        by side the lower number leaves first (``_Program.pad_busy``).
    grounded : bool
        Landed outside C by its vehicle's battery failsafe (``energy.VehicleEnergy``), for good:
        its controller commands nothing, and to its teammates it is no neighbour (on the
        ground: nobody to avoid, no water to spray).
    plan_status : str
        Its planner's newest plan status, while fresh ('' where unknown or stale): ``ok``
        (a safe path to C found; the path the controller has is that plan's), ``no_path`` (a
        valid start, the way home closed by A), ``start_unsafe`` (A so near that the start
        breaks the barrier), … (``charger_planner.planner.PlanResult.status``). Read through
        ``home_closed`` and ``home_open``.
    landed : bool
        On the ground outside C, waiting (``energy.VehicleEnergy.landed``; over DDS, a
        teammate's altitude below ``layers.ON_PAD_BELOW_M`` outside C): below the traffic,
        like a drone on a pad.
    """

    position_m: np.ndarray
    water: float
    energy: float = math.nan
    velocity_mps: np.ndarray = dataclasses.field(default_factory=lambda: np.zeros(2))
    docked: bool = False
    returning: bool = False
    in_transit: bool | None = None
    number: int | None = None
    grounded: bool = False
    plan_status: str = ''
    landed: bool = False

    @property
    def home_closed(self) -> bool:
        """Its planner found no safe path to C from where it is (``no_path``): committed
        home, it waits on the ground (``_Program.waits``)."""
        return self.plan_status == 'no_path'

    @property
    def home_open(self) -> bool:
        """Its planner found a safe path to C (``ok``). Landed to wait, a drone takes off
        again only when this path is one its battery can fly (``_Program.waits``)."""
        return self.plan_status == 'ok'


@dataclasses.dataclass(frozen=True)
class StepResult:
    """One drone's command and why (decentralized step, or one row of a team step)."""

    velocity_mps: np.ndarray
    flow_ps: float
    status: str                      # 'ok', 'relaxed', 'docked', 'hover', 'grounded',
    #                                  'waiting' (landed outside C: ``land``)
    reason: str                      # '' when nothing needs saying
    relaxed: tuple[str, ...] = ()    # constraints that gave way: 'energy', 'safety', 'collision'
    active: tuple[str, ...] = ()     # constraint families holding with equality
    clf_value: float = math.nan      # V (V_i for the decentralized program)
    clf_slack: float = math.nan
    safety_value: float = math.nan   # h_s (h_s,i)
    energy_value: float = math.nan   # h_E (nan inside C)
    solve_time_s: float = 0.0
    iterations: int = 0
    neighbours: int = 0
    solver: str = ''                 # 'osqp', 'clarabel', or 'nominal' (no solver call needed)
    land: bool = False               # land where it is and wait (``_Program.waits``)


@dataclasses.dataclass(frozen=True)
class TeamResult:
    """A centralized step: one StepResult per drone and the team's program figures."""

    drones: tuple[StepResult, ...]
    clf_value: float
    safety_value: float
    relaxed: tuple[str, ...]
    solve_time_s: float

    @property
    def velocities(self) -> np.ndarray:
        return np.array([d.velocity_mps for d in self.drones]).reshape(-1, 2)

    @property
    def flows(self) -> np.ndarray:
        return np.array([d.flow_ps for d in self.drones])


def pair_radius(p: ControllerParams, a_at_work: bool, b_at_work: bool) -> float:
    """The distance a pair's collision barrier keeps between the estimates: d_c + δ_c for two
    drones at work in the working layer, d_c for any other pair.

    The margin δ_c (``collision_margin_m``) is for the estimates' error where drones crowd
    the fire's edge; drones flying home converge on C, where a wider barrier only deflects
    them further from their paths (on tuning seeds, applied to every pair, it traded the
    collisions for runs below E_min: docs/controller.md, Collision).
    """
    return p.collision_barrier_m if a_at_work and b_at_work else p.collision_radius_m


def hover(reason: str, status: str = 'hover', **figures) -> StepResult:
    """The safe command: zero velocity, no spray."""
    return StepResult(np.zeros(2), 0.0, status, reason, **figures)


class _Program:
    """What both controllers share: parameters, validation and the per-drone rows."""

    def __init__(self, grid: Grid, thresholds: RegionThresholds, ambient_K: float,
                 spray_sigma_m: float, controller: ControllerParams, energy: EnergyParams,
                 charger: ChargerParams, sensing: SensingParams) -> None:
        self.grid = grid
        self.thresholds = thresholds
        self.ambient_K = ambient_K
        self.spray_sigma_m = spray_sigma_m
        self.p = controller
        self.energy = energy
        self.charger = charger
        self.sensing = sensing
        self.settings = QPSettings(
            flow_weight=controller.flow_weight, clf_slack_weight=controller.clf_slack_weight,
            energy_slack_weight=controller.energy_slack_weight,
            safety_slack_weight=controller.safety_slack_weight,
            polygon_sides=controller.polygon_sides, solver=controller.qp_solver)
        footprint = max(spray_footprint_sigma(controller.sigma_localization_m, spray_sigma_m),
                        controller.sigma_localization_m)
        self.reach_m = controller.window_sigmas * footprint
        self._previous_unsafe: np.ndarray | None = None
        self._previous_time = -math.inf

    def below_traffic(self, state: DroneState) -> bool:
        """Docked, or over C: on or descending to a pad, out of the collision layer.

        The charging station is a landing zone: over C a drone descends to its pad, below the
        altitude the team flies at (the separate altitudes the paper suggests after its
        experiment, where collision avoidance at the charger cost energy margin). Without this,
        drones converging on the small disc C (radius 0.5 m < d_c = 0.7 m) block one another
        at its edge, each held off by the others' collision barriers, until their batteries
        run out.
        """
        return bool(state.docked) or bool(state.landed) or self.charger.contains(
            *np.asarray(state.position_m, dtype=float).tolist())

    def waits(self, state: DroneState, returning: bool, unsafe: np.ndarray,
              path: np.ndarray | None, descending: bool) -> bool:
        """Whether a drone lands where it is and waits (``energy.wait_when_cut_off``):
        committed to flying home, outside C, its planner's last plan found no safe path to C
        from there (``home_closed``), and no cell of A (``unsafe`` > 0) within
        ``energy.wait_clearance_m`` of it. Once landed it also stays down while its
        planner's new path (``home_open``) is longer than its battery allows, h_E < 0 on it
        (``waits_for_shorter``), and so does a drone on its way down (``descending``: its
        program asked it to land the step before).

        Hovering at a closed corridor spends c_2 a second of the battery the way home needs
        once it opens; on the ground the battery is kept, and h_E with it. On the way down
        (``StepResult.land``, the vehicle descending at the climb limit) the drone holds its
        place within its spatial-safety, collision and geofence barriers: its program with a
        preferred velocity of 0 instead of home and without the energy row, which budgets a
        path that does not exist (pressing home along a closed path only rode A's edge, where
        it could not land); once down (``DroneState.landed``) its step is the hover. It takes
        off again when a plan succeeds with a path its battery can fly, or when A comes so
        near that its start breaks the barrier (the planner's ``start_unsafe``, not
        ``no_path``), or within the clearance: then its barriers fly it away. The clearance
        is for a real vehicle, which needs seconds to arm and climb (the PX4 bridge's start
        sequence) while the front advances (~0.12 m/s). Not in the paper (docs/results.md,
        "Waiting on the ground").
        """
        if not (self.energy.wait_when_cut_off and returning and not state.docked):
            return False
        if not (state.home_closed or self.waits_for_shorter(state, path, descending)):
            return False
        x, y = np.asarray(state.position_m, dtype=float).tolist()
        return not (self.charger.contains(x, y)
                    or self.unsafe_within(unsafe, x, y, self.energy.wait_clearance_m))

    def waits_for_shorter(self, state: DroneState, path: np.ndarray | None,
                          descending: bool) -> bool:
        """A drone landed to wait, or on its way down (``descending``), whose planner found a
        way home again (``home_open``) that is longer than its battery allows (h_E < 0 on
        it): it stays down, or goes on down.

        The corridor that closed was the short way home; the plan that succeeds first is
        often a detour round the fire. In the traces of the runs below E_min after a wait
        (docs/results.md, "Waiting for a way home the battery can fly"), drones took off on
        paths 0.9–2.5 m longer than the one cut, with h_E of −0.09 to −0.22, and ended below
        E_min on the way; on the ground the battery is kept while the fire burns out the
        short way. The same holds on the way down: traced, the centralized pair 1007 of the
        study of 932a64f climbed away 5 cm from the ground on a detour with h_E −0.145 and
        ended below E_min (docs/results.md, "Going on down to wait"). A path that cannot bound
        the energy (``PathError``) is left to the program, which reports it.
        """
        if not ((state.landed or descending) and state.home_open) or path is None:
            return False
        try:
            h_energy, _, _ = self.energy_row(state, path)
        except PathError:
            return False
        return h_energy < 0.0

    def unsafe_within(self, unsafe: np.ndarray, x: float, y: float, radius_m: float) -> bool:
        """Whether a cell of A (``unsafe`` > 0) has its centre within ``radius_m`` of (x, y)."""
        rows, cols, inside = self.grid.disc(x, y, radius_m)
        return bool((inside & (np.asarray(unsafe)[rows, cols] > 0.0)).any())

    def landing(self, state: DroneState, returning: bool) -> bool:
        """Docked, landed outside C (``waits``), or over C while flying home: on or
        descending to the ground, it avoids no one.

        A drone over C that is not flying home is taking off (or crossing C at work): it
        climbs into the traffic outside C, which takes it to be on the pads
        (``below_traffic``), so it is the one that avoids. Exempted as well, drones leaving
        the pads together met the teammates waiting at C's rim the moment they crossed it.
        """
        return bool(state.docked) or bool(state.landed) or (bool(returning) and (
            self.charger.contains(*np.asarray(state.position_m, dtype=float).tolist())))

    def same_layer(self, a: DroneState, a_returning: bool, b: DroneState,
                   b_returning: bool, a_held: bool = False, b_held: bool = False) -> bool:
        """Whether two drones fly at the same altitude, so that they must avoid each other.

        Three layers: the working layer; the transit layer above it, where drones flying home
        travel; and the pads, where drones over C descend (``below_traffic``). This is the
        separation by altitude the paper proposes after its experiment, where collision
        avoidance at the charger cost energy margin. In one layer, traces showed teammates
        holding still near C forming walls that returning drones could not pass until their
        batteries ran out, and, with a right of way instead, returning drones running down
        teammates that could not flee fast enough. With altitudes known (``in_transit``), a
        drone climbing to the transit layer is in both layers (``layers.air_layers``), unless
        its climb is held (``a_held``, ``b_held``: ``climb_held``). A drone taking off from
        C (over C, not flying home: ``landing``) is in the traffic.
        """
        a_layers = self.traffic_layers(a, a_returning, a_held)
        b_layers = self.traffic_layers(b, b_returning, b_held)
        return a_layers is not None and b_layers is not None and share_layer(a_layers, b_layers)

    def traffic_layers(self, state: DroneState, returning: bool, held: bool = False
                       ) -> tuple[bool, bool] | None:
        """The ``air_layers`` a drone occupies among the traffic (``same_layer``), or None for
        one on or down to its pad (``landing``), which avoids no one."""
        if self.landing(state, returning):
            return None
        return air_layers(returning, state.in_transit, held)

    def climb_held(self, own: DroneState, returning: bool, positions: list[list[float]],
                   layers: list[tuple[bool, bool]]) -> bool:
        """Whether this drone, committed but below the transit layer, is held at the working
        altitude by a teammate of the transit layer within d_c (``layers.transit_clear``, the
        rule its vehicle climbs by); ``positions`` and ``layers`` are the teammates'."""
        if not returning or own.in_transit is None or own.in_transit:   # may be numpy's bool
            return False
        return not transit_clear(own.position_m, [(xy, theirs == (False, True)) for xy, theirs
                                                  in zip(positions, layers)],
                                 self.p.collision_radius_m)

    def pad_busy(self, own: DroneState, teammates: Sequence[DroneState]) -> bool:
        """Whether this drone, on its pad, stays there although it may be ready: within d_c
        a teammate is in the air below the transit layer, or is on its pad, ready, with a
        lower ``number`` (``layers.pad_clear``). Drones parked ready side by side are sent
        off by the same change of what they see, in the same step: of two, the lower number
        leaves first and the other once it is clear. A teammate's readiness needs its
        battery; where that is unknown (NaN) it does not hold this drone."""
        if not own.docked:
            return False
        others = []
        for other in teammates:
            x, y = np.asarray(other.position_m, dtype=float).tolist()
            if other.grounded or not (math.isfinite(x) and math.isfinite(y)):
                continue
            if other.docked:
                blocks = (own.number is not None and other.number is not None
                          and other.number < own.number
                          and ready(other.energy, other.water, self.energy))
            else:
                blocks = not (other.returning if other.in_transit is None else other.in_transit)
            others.append(((x, y), blocks))
        return not pad_clear(own.position_m, others, self.p.collision_radius_m)

    def position_problem(self, state: DroneState) -> str:
        """Why a drone's own state cannot be used ('' when it can)."""
        try:
            x, y = (float(v) for v in state.position_m)
        except (TypeError, ValueError):
            return f'position {state.position_m!r} is not a finite (x, y)'
        if not (math.isfinite(x) and math.isfinite(y)):
            return f'position {state.position_m!r} is not a finite (x, y)'
        if not self.grid.contains(x, y):
            return f'position ({x:.3f}, {y:.3f}) is outside the domain'
        if not (math.isfinite(state.water) and math.isfinite(state.energy)):
            return f'water {state.water!r} or battery {state.energy!r} is not finite'
        return ''

    def unsafe_problem(self, unsafe: np.ndarray,
                       window: tuple[slice, slice] | None = None) -> str:
        """Why the no-fly weight cannot be used ('' when it can); its values are checked on
        ``window`` (rows, cols) only (the part the program reads), so the check costs the same
        on any grid."""
        unsafe = np.asarray(unsafe)
        if unsafe.shape != self.grid.shape:
            return f'unsafe region has shape {unsafe.shape}, expected {self.grid.shape}'
        if unsafe.dtype != bool:
            part = unsafe if window is None else unsafe[window]
            # NaN fails both comparisons, so min/max also catch non-finite weights.
            if not (part.min(initial=0.0) >= 0.0 and part.max(initial=0.0) <= 1.0):
                return 'unsafe weights must be finite and in [0, 1]'
        return ''

    def guarded(self, unsafe_part: np.ndarray) -> np.ndarray:
        """The no-fly weight the barrier guards on a region's part of the grid: χ widened by
        ``safety_margin_m`` (``coefficients.guard_band``)."""
        return guard_band(unsafe_part, self.grid.cell_m, self.p.safety_margin_m)

    def set_previous_weight(self, unsafe: np.ndarray | None, time_s: float) -> None:
        """The no-fly weight broadcast at the last step, for a program that did not run then
        (the clustered controller's groups change from step to step: ``clustered``)."""
        self._previous_unsafe, self._previous_time = unsafe, time_s

    def previous_weight(self, time_s: float, region: Region, unsafe: np.ndarray
                        ) -> tuple[np.ndarray | None, float]:
        """The last step's guarded no-fly weight on ``region`` and the time since then
        ((None, NaN) on the first step); remembers this step's ``unsafe`` for the next."""
        previous, then = self._previous_unsafe, self._previous_time
        self._previous_unsafe, self._previous_time = unsafe, time_s
        if previous is None or not time_s > then:
            return None, math.nan
        return self.guarded(region.take(previous)), time_s - then

    @staticmethod
    def safety_drift(safety: SafetyTerms, elapsed_s: float) -> float:
        """∂h_s/∂t from the no-fly weight's change since the last step, at today's densities.

        h_s = ε − ∫ χ(t) ρ² varies in time as the fire spreads; the paper's condition
        α h + ḣ ≥ 0 counts only the drones' motion, so a drone riding the barrier next to an
        advancing front found it broken at every step. The time-varying condition adds this
        rate, estimated one step late (χ changes smoothly, ``unsafe_weight``) from the terms'
        ``value_before``; only its adverse part is used. 0 on the first step.
        """
        if not math.isfinite(safety.value_before):
            return 0.0
        return min(0.0, (safety.value - safety.value_before) / elapsed_s)

    def energy_row(self, state: DroneState, path: np.ndarray | None
                   ) -> tuple[float, np.ndarray, float]:
        """(h_E, disc centre, R²) for one drone; R² = inf inside C. Raises PathError."""
        x = np.asarray(state.position_m, dtype=float)
        if self.charger.contains(*x.tolist()):
            return math.nan, np.zeros(2), math.inf
        if path is None:
            raise PathError('no path to the charger')
        home = path_energy(x, path, self.charger, self.energy)
        disc = energy_disc(state.energy, home, self.energy, self.p.alpha_energy)
        return disc.barrier, disc.centre, disc.radius_sq

    def geofence_row(self, x: np.ndarray) -> np.ndarray:
        """Bounds of (−u_x, u_x, −u_y, u_y): a barrier keeping x̂ a margin inside Ω.

        The demanded return speed is capped so that the row can always be met inside the
        speed polygon, even when noise has put the measured position past the margin.
        """
        x_min, x_max, y_min, y_max = self.grid.bounds
        m, a = self.p.geofence_margin_m, self.p.alpha_geofence
        room = np.array([x[0] - x_min - m, x_max - m - x[0], x[1] - y_min - m, y_max - m - x[1]])
        cap = 0.5 * self.p.max_speed_mps * math.cos(math.pi / self.p.polygon_sides)
        return np.maximum(a * room, -cap)

    def finish(self, velocity: np.ndarray, flow: float, max_flow: float) -> tuple[np.ndarray,
                                                                                 float]:
        """Clip to the exact limits (the solver meets them only to its tolerance)."""
        vx, vy = (v if math.isfinite(v) else 0.0 for v in np.asarray(velocity).tolist())
        speed = math.hypot(vx, vy)
        if speed > self.p.max_speed_mps:
            scale = self.p.max_speed_mps / speed
            vx, vy = vx * scale, vy * scale
        elif speed < VELOCITY_DEADBAND_MPS:
            vx = vy = 0.0
        velocity = np.array([vx, vy])
        flow = float(min(max(flow if math.isfinite(flow) else 0.0, 0.0), max_flow))
        if flow < FLOW_DEADBAND_PS:
            flow = 0.0
        return velocity, flow

    def max_flow(self, water: float) -> float:
        return self.p.max_flow_ps if water > 0.0 else 0.0

    def return_velocity(self, state: DroneState, path: np.ndarray | None, water: float,
                        h_energy: float, returning: bool) -> tuple[np.ndarray | None, str]:
        """(preferred velocity home, why) for a drone that must fly home, else (None, '').

        A drone flies home along its path when its tank is empty (of no use at the fire), or
        once h_E has fallen to ``energy.return_margin`` — and then keeps flying home until it
        has landed in C (``returning``; reset on docking), whatever the fire. Without the
        commitment the energy CBF lets a drone work until h_E = 0 and then holds it there,
        flying home at exactly v_r with no margin, where the per-step localisation noise in
        P(x̂) (e_m σ_l ≈ 0.02 with the defaults) makes the program infeasible on many steps.
        It flies at the most economical speed, min(u_max, √(c_2/c_1)), the one with the least
        energy per metre, so h_E grows on the way. Every barrier still holds: this only sets
        the cost's preferred velocity and drops the CLF.
        """
        x = np.asarray(state.position_m, dtype=float)
        over_charger = self.charger.contains(*x.tolist())
        if path is None or (over_charger and not returning):
            return None, ''
        if water > 0.0 and not returning and not h_energy <= self.energy.return_margin:
            return None, ''
        speed = min(self.p.max_speed_mps,
                    math.sqrt(self.energy.hover_cost / self.energy.motion_cost))
        why = 'tank empty: returning to refill' if water <= 0.0 else 'battery: returning to charge'
        if over_charger:
            # Measured over C but not landed yet (the vehicle lands where it truly is, and
            # the noise may put its estimate over C first): on towards C's centre.
            offset = np.asarray(self.charger.center_m, dtype=float) - x
            gap = float(np.hypot(*offset))
            if gap == 0.0:
                return np.zeros(2), why
            return offset / gap * min(speed, gap), why
        home = path_energy(x, path, self.charger, self.energy)
        norm = float(np.hypot(*home.gradient))
        if norm == 0.0:
            return None, ''
        return -home.gradient / norm * speed, why


def waiting_on_ground(state: DroneState) -> StepResult:
    """The step of a drone landed to wait (``_Program.waits``): motors off, and why."""
    return hover(WAITING if state.home_closed else WAITING_SHORTER, status='waiting',
                 land=True)


def _relaxed(energy: float, safety: float, collision: float,
             clamped: tuple[str, ...] = ()) -> tuple[str, ...]:
    """The constraints that gave way: relaxed beyond the tolerance, or demanding more than
    full speed."""
    return tuple(name for name, value in (('energy', energy), ('safety', safety),
                                          ('collision', collision))
                 if value > RELAXATION_TOL or name in clamped)


class DecentralizedController(_Program):
    """The decentralized program of one drone (the paper's eq. (9), SPEC §2.7).

    One instance per drone; its solver workspace is set up once and updated every step.
    """

    def __init__(self, *args, team_size: int = 1, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if team_size < 1:
            raise ValueError(f'team_size must be >= 1, got {team_size}')
        self.team_size = team_size
        # One workspace per number of collision rows (0 … max_neighbours), all set up now so
        # that no step pays a set-up: an interior-point iteration costs a few percent more per
        # row, and most steps have 0–2 neighbours to avoid.
        self.programs = [TeamQP(1, [(0, None)] * k, self.settings)
                         for k in range(self.p.max_neighbours + 1)]
        self.returning = False     # committed to flying home (see ``return_velocity``)
        self.descending = False    # asked to land the step before (see ``waits``)

    def epsilon_share(self, neighbourhood_size: int) -> float:
        """ε_i, this drone's part of ε with ``neighbourhood_size`` drones within d, itself
        included (``coefficients.drone_epsilon``, by ``controller.safety_share``)."""
        return drone_epsilon(self.p.safety_epsilon, self.p.safety_share, self.team_size,
                             neighbourhood_size)

    def _at_rest(self, result: StepResult) -> StepResult:
        """``result``, for a drone grounded, or on its pad: no longer committed home, nor on
        its way down to wait."""
        self.returning = self.descending = False
        return result

    def step(self, time_s: float, own: DroneState, neighbours: Sequence[DroneState],
             local_map: LocalMap, unsafe: np.ndarray, path: np.ndarray | None) -> StepResult:
        """Command of this drone for one control step.

        Parameters
        ----------
        time_s : float
            Now [s] (ages the map's certainty).
        own : DroneState
            This drone (measured position, water, battery, docked).
        neighbours : sequence of DroneState
            Teammates whose fresh data arrived (position, water, last velocity); those beyond
            the detection radius or with non-finite data are ignored.
        local_map : LocalMap
            This drone's fused map.
        unsafe : ndarray, shape (ny, nx)
            The broadcast no-fly weight χ ∈ [0, 1] (or the mask of A).
        path : ndarray, shape (k, 2), or None
            Waypoints to the charger.
        """
        if own.grounded:
            return self._at_rest(hover(GROUNDED, status='grounded'))
        problem = self.position_problem(own) or self.unsafe_problem(
            unsafe, self.grid.window(*own.position_m,
                                     self.reach_m + self.sensing.detection_radius_m))
        if problem:
            return hover(problem)
        if own.docked and not ready(own.energy, own.water, self.energy):
            return self._at_rest(hover('docked: charging', status='docked'))
        if self.pad_busy(own, neighbours):
            return self._at_rest(hover(_PAD_BUSY, status='docked'))
        descend = self.waits(own, self.returning, unsafe, path, self.descending)
        self.descending = descend
        if descend and own.landed:
            return waiting_on_ground(own)
        x = np.asarray(own.position_m, dtype=float)
        water = min(max(float(own.water), 0.0), 1.0)
        try:
            h_energy, centre, radius_sq = self.energy_row(own, path)
        except PathError as exc:
            return hover(f'bad path to the charger: {exc}')
        if descend:
            radius_sq = math.inf        # no way home to budget: landing keeps the battery

        near = self._neighbours_of(x, neighbours)
        team = [own] + near.states
        positions = np.concatenate([x[None, :], near.position])
        waters = np.concatenate([[water], near.water])
        region = Region.around(self.grid, positions, self.reach_m)
        target = target_density(region.take(local_map.temperature),
                                local_map.certainty(time_s, region.rows, region.cols),
                                self.ambient_K, self.thresholds, self.p)
        notes = []
        p = self.p
        clf = clf_terms(region, target, positions, waters, p.sigma_localization_m,
                        self.spray_sigma_m, p.motion_diffusion_m2ps)
        home, why = self.return_velocity(own, path, water, h_energy, self.returning)
        self.returning = home is not None
        if descend and home is not None:
            home = np.zeros(2)          # on the way down it holds its place (``waits``)
        if home is not None:
            notes.append(why)
            clf_a, clf_b, clf_rhs = np.zeros((1, 2)), np.zeros(1), math.inf
        elif not target.max(initial=0.0) > 0.0:
            # Nothing to do here (the paper's R3): no attraction, no spray; barriers still hold.
            notes.append('no fire in view')
            clf_a, clf_b, clf_rhs = np.zeros((1, 2)), np.zeros(1), math.inf
        else:
            others = float(np.vdot(clf.a[1:], near.velocity) + clf.c[1:].sum())
            clf_a, clf_b = clf.a[:1], clf.b[:1]
            clf_rhs = -p.alpha_clf * clf.value - clf.c[0] - others
        # Every term of this drone's share carries its own density ρ_i, so the share is
        # integrated over the cells within reach of x_i alone, not the team's box: past
        # reach_m (≥ window_sigmas σ_l) ρ_i is below exp(−window_sigmas²/2) of its peak
        # (e^-40 with the defaults), on a fraction of the cells.
        own_region = Region.of(self.grid, *self.grid.window(*x.tolist(), self.reach_m))
        unsafe = np.asarray(unsafe, dtype=float)
        near_unsafe = self.guarded(own_region.take(unsafe))
        before, elapsed = self.previous_weight(time_s, own_region, unsafe)
        epsilon = self.epsilon_share(len(team))
        if not near_unsafe.any() and (before is None or not before.any()):
            # Nothing unsafe near this drone, now or a step ago: the integrals are exactly 0.
            n_team = len(team)
            safety = SafetyTerms(epsilon, np.zeros((n_team, 2)), np.zeros(n_team))
        else:
            safety = safety_share_terms(own_region, near_unsafe, positions,
                                        p.sigma_localization_m, epsilon, before)
        drift = self.safety_drift(safety, elapsed)
        delta = worst_case_neighbour_term(safety, slice(1, None), p.max_speed_mps,
                                          p.motion_diffusion_m2ps)
        coll_d, coll_rhs = self.collision_rows(own, near.states, home is not None,
                                               near.position)
        data = QPData(
            clf_a=clf_a, clf_b=clf_b, clf_rhs=clf_rhs,
            safety_g=safety.g[:1],
            safety_rhs=p.alpha_safety * safety.value + drift
            - 2.0 * p.motion_diffusion_m2ps * safety.q[0] - delta,
            speed_limit=p.max_speed_mps,
            energy_centre=centre[None, :], energy_radius_sq=np.array([radius_sq]),
            geofence=self.geofence_row(x)[None, :],
            collision_d=coll_d, collision_rhs=coll_rhs,
            max_flow=np.array([self.max_flow(water)]),
            preferred=None if home is None else home[None, :])
        first = 'energy' if radius_sq < 0 else 'none'
        sol = self.programs[len(coll_rhs)].solve(data, first_stage=first)
        if sol.status.startswith('failed'):
            return hover(f'solver {sol.status}', solver='', clf_value=clf.value,
                         safety_value=safety.value, energy_value=h_energy,
                         solve_time_s=sol.solve_time_s, iterations=sol.iterations,
                         neighbours=len(team) - 1)
        velocity, flow = self.finish(sol.velocity[0], float(sol.flow[0]),
                                     self.max_flow(water))
        relaxed = _relaxed(float(sol.energy_relaxation[0]), sol.safety_relaxation,
                           sol.collision_relaxation, sol.clamped)
        if relaxed:
            notes.append('gave way: ' + ', '.join(relaxed))
        if descend:
            notes.append(DESCENDING)
        return StepResult(
            velocity_mps=velocity, flow_ps=flow, status='relaxed' if relaxed else 'ok',
            reason='; '.join(notes), relaxed=relaxed, active=sol.active,
            clf_value=clf.value, clf_slack=sol.clf_slack, safety_value=safety.value,
            energy_value=h_energy, solve_time_s=sol.solve_time_s, iterations=sol.iterations,
            neighbours=len(team) - 1, solver=sol.status.split(':')[0], land=descend)

    def collision_rows(self, own: DroneState, neighbours: Sequence[DroneState],
                       returning: bool, positions: np.ndarray | None = None
                       ) -> tuple[np.ndarray, np.ndarray]:
        """Rows d·u_i ≥ −r of the collision barriers with the neighbours to avoid (SPEC §2.6):
        arrays (k, 2) and (k,), k ≤ ``max_neighbours`` (the nearest, ``neighbours`` being
        sorted by distance).

        Reciprocal: each drone of a pair takes half of the decrease allowed,
        d·u_i ≥ −(α_c/2) h_ij, for the pairs that share a flight layer
        (``shares_airspace``). A teammate that does not count this drone back (this one is
        climbing to the transit layer, in both layers, and the teammate is already there:
        ``counted_back``) takes no half, so this drone takes the whole barrier with the
        teammate's last command u_j as its motion, d·u_i ≥ −α_c h_ij + d·u_j, from where
        h_ij ≥ 0: that is where it may climb (``layers.transit_clear``). Inside d_c its climb
        is held (``climb_held``): it waits at the working altitude, a layer below the
        teammate, in the working layer only, and flies on home beneath it.
        The same for a drone taking off from C (``landing``): the teammates outside C do not
        count it. Two drones of the transit layer may queue instead (``transit_queue``).
        ``positions``: the neighbours' as an array, if at hand.
        """
        p = self.p
        if not neighbours or self.landing(own, returning):   # on or down to its pad
            return np.zeros((0, 2)), np.zeros(0)
        x_j = (np.array([other.position_m for other in neighbours], dtype=float)
               if positions is None else positions)
        # Layers compared as Python tuples and the few neighbours' positions as floats: in
        # every step with neighbours, numpy's per-call cost would be most of this.
        layers = [air_layers(other.returning, other.in_transit) for other in neighbours]
        xy = x_j.tolist()
        own_layers = air_layers(returning, own.in_transit,
                                held=self.climb_held(own, returning, xy, layers))
        queue = self.transit_queue(own, own_layers, xy, layers)
        avoided = [k for k, ((px, py), other) in enumerate(zip(xy, neighbours))
                   if not (other.docked or other.landed or self.charger.contains(px, py))
                   and share_layer(own_layers, layers[k])
                   and queue[k] <= 0][:p.max_neighbours]
        x = np.asarray(own.position_m, dtype=float)
        x_k = x_j if len(avoided) == len(x_j) else x_j[avoided]
        d = collision_gradient(x, x_k)
        radius = (np.array([pair_radius(p, True, at_work(neighbours[k].returning, layers[k]))
                            for k in avoided])
                  if p.collision_margin_m and at_work(returning, own_layers)
                  else p.collision_radius_m)
        rhs = 0.5 * p.alpha_collision * collision_value(x, x_k, radius)
        seen = self.seen_layers(own, returning)
        for row, k in enumerate(avoided):
            if rhs[row] >= 0.0 and (queue[k] < 0 or not self.counts_back(seen, layers[k])):
                u_j = np.asarray(neighbours[k].velocity_mps, dtype=float)
                rhs[row] = 2.0 * rhs[row] - float(d[row] @ u_j)
        return d, rhs

    def transit_queue(self, own: DroneState, own_layers: tuple[bool, bool],
                      positions: list[list[float]], layers: list[tuple[bool, bool]]
                      ) -> list[int]:
        """For each neighbour, +1 where this drone goes first, −1 where it yields, 0 where
        both take half (``transit_queue_m``; 0 for all where it is off).

        Two drones flying home in the transit layer (neither climbing) converge on C; each
        taking half of their barrier, five of them were seen to slow one another for seconds
        near C until a battery ran out. They queue instead, by distance to C: one nearer by
        more than q flies on without the row; one farther by more than q/2 takes the whole
        barrier with the other's last command (as for a teammate that does not count it
        back). The bands overlap so that two estimates of the same gap that differ by less
        than q/2 never leave the pair with less than the whole barrier between them.

        A pair already within d_c of each other does not queue: both take half again. The
        one behind then keeps only the reciprocal row that moves it clear (it drops the
        other's command where h_ij < 0, ``collision_rows``), so a leader flying on without
        its row and pushed back by its other rows closed on it unopposed: in a traced run
        (decentralized, 10 drones) two drones flying home converged that way from an
        estimated gap of 0.65 m to 0.52 m, 0.48 m true, in under a second.
        """
        q = self.p.transit_queue_m
        if q <= 0.0 or own_layers != (False, True):
            return [0] * len(layers)
        cx, cy = self.charger.center_m
        ox, oy = (float(v) for v in own.position_m)
        mine = math.hypot(ox - cx, oy - cy)
        d_c = self.p.collision_radius_m
        out = []
        for (px, py), theirs in zip(positions, layers):
            lead = math.hypot(px - cx, py - cy) - mine       # > 0: this drone is nearer
            out.append(0 if theirs != (False, True) or math.hypot(px - ox, py - oy) < d_c
                       else 1 if lead > q else -1 if lead < -0.5 * q else 0)
        return out

    def seen_layers(self, own: DroneState, returning: bool) -> tuple[bool, bool] | None:
        """The layers (``layers.air_layers``) the teammates see this drone in, or None where
        they take it to be on the pads (over C: ``below_traffic``). Over DDS they read it
        from this drone's altitude (``own.in_transit``; without altitudes, from the
        commitment)."""
        if self.below_traffic(own):
            return None
        return air_layers(returning if own.in_transit is None else own.in_transit)

    def counted_back(self, own: DroneState, returning: bool, other: DroneState) -> bool:
        """Whether ``other`` avoids this drone too (``counts_back``)."""
        return self.counts_back(self.seen_layers(own, returning),
                                air_layers(other.returning, other.in_transit))

    @staticmethod
    def counts_back(seen: tuple[bool, bool] | None, theirs: tuple[bool, bool]) -> bool:
        """Whether a teammate in the layers ``theirs`` avoids a drone it sees in the layers
        ``seen`` (``seen_layers``; None: on the pads)."""
        return seen is not None and share_layer(theirs, seen)

    def shares_airspace(self, own: DroneState, returning: bool, other: DroneState) -> bool:
        """Whether this drone must avoid ``other``: neither on or down to a pad (``landing``,
        ``below_traffic``), in the same layer (``same_air_layer``)."""
        if self.landing(own, returning) or self.below_traffic(other):
            return False
        return self.same_air_layer(own, returning, other)

    @staticmethod
    def same_air_layer(own: DroneState, returning: bool, other: DroneState) -> bool:
        """For two drones in the air: whether they fly in one layer (``same_layer``).

        With altitudes (``own.in_transit`` known), a drone that has committed to flying home
        but is still climbing to the transit layer is in both layers (``layers.air_layers``):
        it avoids the drones at work, which still count it as one of theirs, and the drones
        in transit, which do not count it yet. Without the overlap, two drones could close in
        while one of them climbs, each holding the other to a different layer. Over DDS a
        neighbour's ``returning`` is read from its altitude (``in_transit`` None).
        """
        return share_layer(air_layers(returning, own.in_transit),
                           air_layers(other.returning, other.in_transit))

    def _neighbours_of(self, x: np.ndarray, others: Sequence[DroneState]) -> _Neighbours:
        """N_i: teammates in the air with finite data within the detection radius, nearest
        first."""
        if any(o.grounded for o in others):
            others = [o for o in others if not o.grounded]
        k = len(others)
        if not k:
            return _Neighbours([], np.zeros((0, 2)), np.zeros((0, 2)), np.zeros(0))
        try:
            position = np.array([o.position_m for o in others], dtype=float)
            velocity = np.array([o.velocity_mps for o in others], dtype=float)
            # A teammate waiting on the ground sprays nothing, whatever its tank holds.
            water = np.array([0.0 if o.landed else o.water for o in others], dtype=float)
            malformed = position.shape != (k, 2) or velocity.shape != (k, 2) or \
                water.shape != (k,)
        except (TypeError, ValueError):
            malformed = True
        if malformed:                       # check them one by one
            return self._neighbours_of(x, [o for o in others if _well_formed(o)])
        # In Python floats: a drone has a few neighbours, and numpy's per-call cost would be
        # most of this. A non-finite position has a NaN or infinite distance, never in range.
        x0, y0 = x.tolist()
        radius = self.sensing.detection_radius_m
        near = []
        for k, ((px, py), (vx, vy), w) in enumerate(zip(position.tolist(), velocity.tolist(),
                                                        water.tolist())):
            distance = math.hypot(px - x0, py - y0)
            if distance <= radius and math.isfinite(vx) and math.isfinite(vy) \
                    and math.isfinite(w):
                near.append((distance, k))
        order = [k for _, k in sorted(near)]    # nearest first; ties in the given order
        return _Neighbours([others[k] for k in order], position[order], velocity[order],
                           np.clip(water[order], 0.0, 1.0))


@dataclasses.dataclass(frozen=True)
class _Neighbours:
    """N_i as states and as arrays (nearest first): positions and last commanded velocities
    (k, 2), tanks (k,) clipped to [0, 1]."""

    states: list[DroneState]
    position: np.ndarray
    velocity: np.ndarray
    water: np.ndarray


def _well_formed(state: DroneState) -> bool:
    """Whether a neighbour's entry converts to two (2,) vectors and a number (finite or not)."""
    try:
        return (np.asarray(state.position_m, dtype=float).shape == (2,)
                and np.asarray(state.velocity_mps, dtype=float).shape == (2,)
                and np.asarray(state.water, dtype=float).shape == ())
    except (TypeError, ValueError):
        return False


class CentralizedController(_Program):
    """The centralized program for a team of ``n`` drones (the paper's eq. (6), SPEC §2.7)."""

    def __init__(self, n: int, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        if n < 1:
            raise ValueError(f'a team needs at least one drone, got {n}')
        self.n = n
        self.pairs = [(i, j) for i in range(n) for j in range(i + 1, n)]
        self._pair_index = np.array(self.pairs, dtype=np.intp).reshape(-1, 2).T   # (2, pairs)
        self.qp = TeamQP(n, self.pairs, self.settings)
        self.region = Region.whole(self.grid)
        self.returning = [False] * n   # per drone (see ``return_velocity``)
        self.descending = [False] * n  # per drone, asked to land the step before (``waits``)
        self.safety_epsilon = self.p.safety_epsilon   # the team's ε (a group's: ``clustered``)

    def step(self, time_s: float, drones: Sequence[DroneState], temperature: np.ndarray,
             unsafe: np.ndarray, paths: Sequence[np.ndarray | None],
             certainty: np.ndarray | float = 1.0) -> TeamResult:
        """Commands of the whole team from the true field ``temperature`` (ny, nx), or from
        a map of it with its ``certainty`` (ny, nx) in [0, 1] (a group of the clustered
        controller, ``clustered``)."""
        if len(drones) != self.n or len(paths) != self.n:
            raise ValueError(f'expected {self.n} drones and paths, got {len(drones)} and '
                             f'{len(paths)}')
        problem = self.unsafe_problem(unsafe)
        if np.asarray(temperature).shape != self.grid.shape:
            problem = problem or (f'temperature has shape {np.asarray(temperature).shape}, '
                                  f'expected {self.grid.shape}')
        if problem:
            return TeamResult(tuple(hover(problem) for _ in drones), math.nan, math.nan,
                              (), 0.0)
        p = self.p
        n = self.n
        # A grounded drone is out of the program, as one whose state cannot be used.
        reasons = [GROUNDED if d.grounded else self.position_problem(d) for d in drones]
        # Docked drones staying on their pads: charging, or ready with a teammate in the air
        # over the pad (``pad_busy``).
        airborne = [d for d, r in zip(drones, reasons) if not (d.docked or r)]
        charging = [''] * n
        for i, d in enumerate(drones):
            if d.docked and not reasons[i]:
                if not ready(d.energy, d.water, self.energy):
                    charging[i] = 'docked: charging'
                elif self.pad_busy(d, airborne):
                    charging[i] = _PAD_BUSY
        # Drones to wait on the ground: those down there are out of the program, as those on
        # their pads; those descending fly it on their way down.
        descend = [not (reasons[i] or charging[i] or d.docked)
                   and self.waits(d, self.returning[i], unsafe, paths[i], self.descending[i])
                   for i, d in enumerate(drones)]
        self.descending = list(descend)
        waiting = [w and d.landed for w, d in zip(descend, drones)]
        held = [bool(r) or bool(c) or w for r, c, w in zip(reasons, charging, waiting)]
        positions = np.array([_FAR_AWAY if r else np.asarray(d.position_m, dtype=float)
                              for r, d in zip(reasons, drones)])
        # A drone waiting on the ground sprays nothing, whatever its tank holds.
        waters = np.array([0.0 if r or w else min(max(float(d.water), 0.0), 1.0)
                           for r, w, d in zip(reasons, waiting, drones)])
        h_energy = np.full(n, math.nan)
        centres = np.zeros((n, 2))
        radii = np.full(n, math.inf)
        for i, (d, path) in enumerate(zip(drones, paths)):
            if held[i]:
                continue
            try:
                h_energy[i], centres[i], radii[i] = self.energy_row(d, path)
            except PathError as exc:
                reasons[i] = f'bad path to the charger: {exc}'
                held[i] = True
        target = target_density(temperature, certainty, self.ambient_K, self.thresholds, p)
        clf = clf_terms(self.region, target, positions, waters, p.sigma_localization_m,
                        self.spray_sigma_m, p.motion_diffusion_m2ps)
        unsafe = np.asarray(unsafe, dtype=float)
        before, elapsed = self.previous_weight(time_s, self.region, unsafe)
        safety = safety_terms(self.region, self.guarded(unsafe), positions,
                              p.sigma_localization_m, self.safety_epsilon, before)
        drift = self.safety_drift(safety, elapsed)
        fences = np.array([self.geofence_row(x) if not h else np.zeros(4)
                           for x, h in zip(positions, held)])
        preferred = np.zeros((n, 2))
        homing = [''] * n
        for i, (d, path) in enumerate(zip(drones, paths)):
            if waiting[i]:
                continue                  # still committed home
            home, why = (None, '') if held[i] else self.return_velocity(
                d, path, waters[i], float(h_energy[i]), self.returning[i])
            self.returning[i] = home is not None
            if home is not None:
                # On the way down to wait it holds its place (``waits``).
                preferred[i], homing[i] = (np.zeros(2) if descend[i] else home), why
        coll_d = np.zeros((len(self.pairs), 2))
        coll_rhs = np.full(len(self.pairs), math.inf)
        layers = [air_layers(bool(h), d.in_transit) for h, d in zip(homing, drones)]
        xy = positions.tolist()
        below = [self.climb_held(d, bool(homing[i]), xy[:i] + xy[i + 1:],
                                 layers[:i] + layers[i + 1:]) for i, d in enumerate(drones)]
        # Each drone's layers once (``same_layer`` per pair, drone by drone), then the rows of
        # the pairs that share one in one array operation: N(N−1)/2 pairs, and numpy's
        # per-call cost was most of a pair's row.
        traffic = [None if reasons[i] else self.traffic_layers(d, bool(homing[i]), below[i])
                   for i, d in enumerate(drones)]
        working = [at_work(bool(h), layer) for h, layer in zip(homing, layers)]
        rows, pair_radii = [], []
        for k, (i, j) in enumerate(self.pairs):
            if traffic[i] is not None and traffic[j] is not None and \
                    share_layer(traffic[i], traffic[j]):
                rows.append(k)
                pair_radii.append(pair_radius(p, working[i], working[j]))
        if rows:
            first_of, second_of = self._pair_index[:, rows]
            coll_d[rows] = collision_gradient(positions[first_of], positions[second_of])
            coll_rhs[rows] = p.alpha_collision * collision_value(
                positions[first_of], positions[second_of], np.array(pair_radii))
        max_flow = np.array([0.0 if h else self.max_flow(w) for h, w in zip(held, waters)])
        # A drone flying home does no work for the team's CLF.
        flying_home = np.array([bool(h) for h in homing])
        clf_a = np.where(flying_home[:, None], 0.0, clf.a)
        clf_b = np.where(flying_home, 0.0, clf.b)
        # A held drone's speed is pinned to 0 through its geofence rows (both signs ≤ 0).
        data = QPData(
            clf_a=clf_a, clf_b=clf_b, clf_rhs=-p.alpha_clf * clf.value - float(np.sum(clf.c)),
            safety_g=safety.g,
            safety_rhs=p.alpha_safety * safety.value + drift
            - 2.0 * p.motion_diffusion_m2ps * float(np.sum(safety.q)),
            speed_limit=p.max_speed_mps, energy_centre=centres,
            energy_radius_sq=np.where(np.asarray(held) | np.asarray(descend), math.inf, radii),
            geofence=fences,
            collision_d=coll_d, collision_rhs=coll_rhs, max_flow=max_flow,
            preferred=preferred)
        first = 'energy' if np.any((radii < 0) & ~np.asarray(descend)) else 'none'
        sol = self.qp.solve(data, first_stage=first)
        relaxed = _relaxed(float(sol.energy_relaxation.max(initial=0.0)),
                           sol.safety_relaxation, sol.collision_relaxation, sol.clamped)
        results = []
        leaving = []   # drones that leave their pads this step
        for i, d in enumerate(drones):
            takes_off = d.docked and float(np.hypot(*sol.velocity[i])) >= IDLE_SPEED_MPS
            if reasons[i]:
                results.append(hover(reasons[i], status='grounded' if d.grounded else 'hover'))
            elif charging[i]:
                results.append(hover(charging[i], status='docked'))
            elif waiting[i]:
                results.append(waiting_on_ground(d))
            elif takes_off and self.pad_busy(d, leaving):
                # Of two ready side by side, the first leaves now and the second when it is
                # clear; on its pad the second is out of every collision pair, so holding it
                # changes no other drone's constraints.
                results.append(hover(_PAD_BUSY, status='docked'))
            elif sol.status.startswith('failed'):
                results.append(hover(f'solver {sol.status}'))
            else:
                velocity, flow = self.finish(sol.velocity[i], float(sol.flow[i]), max_flow[i])
                mine = _relaxed(float(sol.energy_relaxation[i]), sol.safety_relaxation,
                                sol.collision_relaxation, sol.clamped)
                notes = ([homing[i]] if homing[i] else []) + \
                    (['gave way: ' + ', '.join(mine)] if mine else []) + \
                    ([DESCENDING] if descend[i] else [])
                if takes_off:
                    leaving.append(dataclasses.replace(d, docked=False))   # in the air now
                results.append(StepResult(
                    velocity_mps=velocity, flow_ps=flow, status='relaxed' if mine else 'ok',
                    reason='; '.join(notes), relaxed=mine, active=sol.active,
                    clf_value=clf.value, clf_slack=sol.clf_slack, safety_value=safety.value,
                    energy_value=float(h_energy[i]), solve_time_s=sol.solve_time_s,
                    iterations=sol.iterations, neighbours=n - 1,
                    solver=sol.status.split(':')[0], land=descend[i]))
        return TeamResult(tuple(results), clf.value, safety.value, relaxed, sol.solve_time_s)
