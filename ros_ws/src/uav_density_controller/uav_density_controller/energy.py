"""Energy: the battery model, the energy to reach the charger along a path, and the energy CBF.

SPEC §2.5::

    outside C:  Ė = −c_1 |u|² − c_2;   docked in C: Ė = +charge rate
    P(g, x) = e_m L(x),  L(x) = |x − g_1| + (length of the rest of the path),
    e_m = (c_1 v_r² + c_2) / v_r,  ∇P = e_m (x − g_1)/|x − g_1|
    h_E = E − E_min − E_land − P,   ḣ_E = −c_1|u|² − c_2 − ∇P·u
    CBF:  c_1 |u|² + ∇P·u ≤ α_E h_E − c_2,
          i.e. the disc |u − u_c|² ≤ R²,  u_c = −∇P/(2 c_1),  R² = (α_E h_E − c_2)/c_1 + |u_c|²

Flying home along the path at v_r keeps h_E constant, so the disc is non-empty whenever
h_E ≥ 0. E_land (``landing_reserve``, 0 in the paper) is what the descent onto the pad costs
a vehicle that lands rather than docks on arrival (PX4's AUTO.LAND from the transit layer:
c_2 × altitude / landing speed), so that E_min still holds on the pad. Docking
(hysteresis): a drone in C below ``dock_energy``, out of water, or idle there, docks (lands
on a pad) and stays, charging and refilling its tank, until E ≥ E_full and the tank is full
(``ready``). A ready drone stays parked on its pad until its controller commands it to move.

The battery failsafe (not in the paper; the vehicle's, not the controller's): outside C, a
drone whose battery falls to E_em (``emergency_energy``, under E_min) lands where it is and
stays down, motors off, for the rest of the mission (``VehicleEnergy.grounded``), as PX4 does
at BAT_EMERGEN_THR with COM_LOW_BAT_ACT set to Land. The energy barrier is meant to make this
never happen; when the barrier could not hold (a path home cut by the fire), a landing
outside the fire beats a battery that empties in the air. With E_em = 0 the drone comes down
where its battery runs out.

Waiting on the ground (not in the paper; its controller's request, ``land``): a drone
committed to flying home, cut off from C by A, descends and lands where it is, motors off,
battery and tank kept (``VehicleEnergy.landed``), and takes off again when its controller
commands it to move (a path has opened, or A comes near: the controllers' rule,
``controllers._Program.waits``). Hovering at a closed corridor spent the battery that the
way home needed once it opened (docs/results.md, "Waiting on the ground").
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from uav_density_controller.params import ChargerParams, EnergyParams

# Below this distance to the first waypoint the path's own direction gives ∇P.
_REACHED_M = 1e-6
# A drone in C commanded slower than this is idle there, and lands.
IDLE_SPEED_MPS = 0.01


class PathError(ValueError):
    """The path to the charger cannot be used (empty, non-finite, of length 0, not ending in C)."""


@dataclasses.dataclass(frozen=True)
class PathEnergy:
    """P(g, x) and ∇P at the drone's position."""

    energy: float            # P, battery fraction needed to reach C along the path
    gradient: np.ndarray     # ∇P, shape (2,)
    length_m: float          # L(x)


@dataclasses.dataclass(frozen=True)
class EnergyDisc:
    """The energy CBF as a disc in u; ``radius_sq < 0`` means no u satisfies it."""

    barrier: float           # h_E
    centre: np.ndarray       # u_c, shape (2,)
    radius_sq: float         # R²


def straight_path(charger: ChargerParams) -> np.ndarray:
    """The default path: straight to the centre of C, as waypoints shape (1, 2)."""
    return np.array([charger.center_m], dtype=float)


def path_energy(position: np.ndarray, waypoints: np.ndarray, charger: ChargerParams,
                params: EnergyParams) -> PathEnergy:
    """P and ∇P for a drone at ``position`` following ``waypoints`` (k, 2) to C.

    Raises PathError for a path that cannot bound the energy home.
    """
    path = np.asarray(waypoints, dtype=float)
    if path.ndim != 2 or path.shape[1] != 2 or len(path) == 0:
        raise PathError(f'path must be a non-empty (k, 2) array of waypoints, got shape '
                        f'{path.shape}')
    # A path has a few waypoints: as Python floats they cost a fraction of numpy's calls,
    # in a function every controller step runs.
    points = path.tolist()
    if not all(math.isfinite(x) and math.isfinite(y) for x, y in points):
        raise PathError('path has non-finite waypoints')
    end_x, end_y = points[-1]
    if not charger.contains(end_x, end_y):
        raise PathError(f'path ends at ({end_x}, {end_y}), outside the charger')
    rest = sum(map(math.dist, points[:-1], points[1:]))
    px, py = float(position[0]), float(position[1])
    first_x, first_y = points[0]
    ox, oy = px - first_x, py - first_y
    distance = math.hypot(ox, oy)
    e_m = params.energy_per_metre
    if distance > _REACHED_M:
        direction = np.array([ox / distance, oy / distance])
    elif rest > 0:
        # On the first waypoint: moving along the next segment shortens L.
        (sx, sy), (nx, ny) = points[0], points[1]
        norm = math.hypot(nx - sx, ny - sy)
        direction = (np.array([(sx - nx) / norm, (sy - ny) / norm]) if norm > 0
                     else np.zeros(2))
    else:
        if not charger.contains(px, py):
            raise PathError('path has length 0 but the drone is outside the charger')
        direction = np.zeros(2)
    return PathEnergy(energy=e_m * (distance + rest), gradient=e_m * direction,
                      length_m=distance + rest)


def energy_disc(energy: float, path: PathEnergy, params: EnergyParams,
                alpha_energy: float) -> EnergyDisc:
    """The energy CBF c_1|u|² + ∇P·u ≤ α_E h_E − c_2 as a disc in u."""
    barrier = energy - params.min_energy - params.landing_reserve - path.energy
    c1 = params.motion_cost
    gx, gy = path.gradient.tolist()        # two floats: cheaper than numpy on a 2-vector
    cx, cy = -gx / (2.0 * c1), -gy / (2.0 * c1)
    radius_sq = (alpha_energy * barrier - params.hover_cost) / c1 + cx * cx + cy * cy
    return EnergyDisc(barrier=barrier, centre=np.array([cx, cy]), radius_sq=radius_sq)


@dataclasses.dataclass(frozen=True)
class VehicleEnergy:
    """Battery, tank and docking state of one drone."""

    energy: float            # E ∈ [0, 1]
    water: float             # w ∈ [0, 1]
    docked: bool
    grounded: bool = False   # down outside C by the battery failsafe, for good
    landed: bool = False     # on the ground outside C at its controller's request, waiting


def ready(energy: float, water: float, params: EnergyParams) -> bool:
    """Charged to E_full and (when the station refills) a full tank: free to take off."""
    return energy >= params.full_energy and (water >= 1.0 or params.refill_rate_ps == 0)


def docks(energy: float, water: float, velocity: np.ndarray, in_charger: bool,
          params: EnergyParams) -> bool:
    """Whether a drone in C lands on its pad: low on battery, out of water, or with nothing to
    do there (commanded to stand still). The built-in simulator docks it at once
    (``step_energy``); the MAVLink bridge lands it through the autopilot."""
    idle = float(np.dot(velocity, velocity)) < IDLE_SPEED_MPS ** 2
    return in_charger and (energy < params.dock_energy or water <= 0.0 or idle)


def step_energy(state: VehicleEnergy, velocity: np.ndarray, flow: float, dt: float,
                in_charger: bool, params: EnergyParams, land: bool = False) -> VehicleEnergy:
    """Advance battery, tank and docking by ``dt`` (the vehicle's physics, not the controller's).

    ``flow`` is the commanded flow rate; the tank cannot give more than it holds. A docked
    drone takes off only when it is ready and its controller commands it to move; until then
    it stays parked on its pad, so a drone with nothing to do never hovers over C, in the way
    of the drones coming to charge. A grounded drone stays as it is (``grounded``).

    ``land``: its controller asks it to land where it is and wait, and it has touched down
    (the vehicle's descent to the ground is its caller's: the built-in vehicles descend at
    the climb limit, hovering on the battery). Outside C it is ``landed`` this step: motors
    off, nothing drained or sprayed. Once
    down it takes off when commanded to move (a request withdrawn with no command to move,
    a silent controller's, keeps it down, as a parked drone on its pad). Over C the request
    is the docking rule's (a drone over C lands on its pad by ``docks``).
    """
    if state.grounded:
        return state
    speed_sq = float(np.dot(velocity, velocity))
    idle = speed_sq < IDLE_SPEED_MPS ** 2
    if (land or (state.landed and idle)) and not state.docked and not in_charger:
        return VehicleEnergy(state.energy, state.water, False, landed=True)
    docked = state.docked or docks(state.energy, state.water, velocity, in_charger, params)
    if docked and not (ready(state.energy, state.water, params) and not idle):
        energy = min(1.0, state.energy + params.charge_rate_ps * dt)
        water = min(1.0, state.water + params.refill_rate_ps * dt)
        return VehicleEnergy(energy, water, True)
    drain = (params.motion_cost * speed_sq + params.hover_cost) * dt
    water = max(0.0, state.water - max(0.0, flow) * dt)
    energy = max(0.0, state.energy - drain)
    # In flight and not docking, so outside C (a drone in C this low docks: ``docks``).
    return VehicleEnergy(energy, water, False, grounded=energy <= params.emergency_energy)


def inscribed_polygon(sides: int) -> tuple[np.ndarray, float]:
    """Unit normals (sides, 2) and the factor cos(π/sides) of a regular polygon inscribed in a
    disc.

    The disc |u − c| ≤ R is replaced by n_k·(u − c) ≤ R cos(π/sides), k = 1..sides: every u of
    the polygon lies in the disc (a safe, inner approximation).
    """
    angles = 2.0 * math.pi * (np.arange(sides) + 0.5) / sides
    return np.column_stack([np.cos(angles), np.sin(angles)]), math.cos(math.pi / sides)
