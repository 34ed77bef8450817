"""The fallback pilot: where a drone flies when its controller has gone silent.

A drone at work hovers at the fire's edge, as close to A as its barrier allows; if its
controller dies there, the vehicle's own failsafe (hover, as PX4 holds on offboard loss) keeps
it in place while the fire front moves into it (a killed controller left a drone in A for
6 s in a 3-drone mission). The charger planner runs in its own process on the same drone and
holds a path home that keeps out of A, so it is the one to take over: once the controller
has been silent for ``FALLBACK_AFTER_S`` it flies the drone home along that path, in the
transit layer, spraying nothing; over C it stops, and the vehicle lands on its pad (the
docking rule, ``energy.docks``). The controller takes over again with its first step.

The path may be older than the fire's last move (the planner cannot plan from a start the
barrier field already forbids, which is where a drone at work is), so the pilot filters its
heading (``clear_heading``): of the headings within reach of the one home, it takes the
closest whose next ``LOOKAHEAD_S`` of flight keeps ``MARGIN_M`` from A, and with none,
the one that gains the most distance from A. (A 3-drone mission whose killed controller's
drone followed a straight path planned before the fire crossed it spent 1.9 s in A.)
"""

from __future__ import annotations

import math

import numpy as np
from scipy import ndimage

from fire_env.grid import Grid
from uav_density_controller.energy import PathError, path_energy
from uav_density_controller.params import ChargerParams, EnergyParams

# Silence of the controller before the fallback pilot flies [s]: the vehicle's command
# timeout (0.5 s), when it would start to hover.
FALLBACK_AFTER_S = 0.5
# The heading filter: how far ahead it looks [s], the clearance it keeps from A [m], and how
# many headings it weighs.
LOOKAHEAD_S = 1.0
MARGIN_M = 0.15
HEADINGS = 32


def fly_home_velocity(position_m: np.ndarray, path: np.ndarray | None, charger: ChargerParams,
                      energy: EnergyParams, speed_mps: float) -> np.ndarray:
    """Velocity [m/s, map frame] home along ``path`` (waypoints (k, 2) ending in C; None:
    straight to C, all a planner that never planned can offer) at ``speed_mps``; straight to
    C's centre once over C, zero there. Zero for a non-finite position or a path that cannot
    be followed (the vehicle then holds)."""
    x = np.asarray(position_m, dtype=float)
    if x.shape != (2,) or not np.isfinite(x).all() or not (speed_mps > 0):
        return np.zeros(2)
    if path is None:
        path = np.array([charger.center_m], dtype=float)
    if charger.contains(*x):
        offset = np.asarray(charger.center_m, dtype=float) - x
        gap = float(np.hypot(*offset))
        return np.zeros(2) if gap < 1e-3 else offset / gap * min(speed_mps, gap)
    try:
        home = path_energy(x, path, charger, energy)
    except PathError:
        return np.zeros(2)
    norm = float(np.hypot(*home.gradient))
    if not (math.isfinite(norm) and norm > 0.0):
        return np.zeros(2)
    return -home.gradient / norm * speed_mps


def distance_to_unsafe(grid: Grid, unsafe: np.ndarray) -> np.ndarray:
    """Per cell, the distance [m] from its centre to the nearest cell of A (inf without A)."""
    unsafe = np.asarray(unsafe, dtype=bool)
    if not unsafe.any():
        return np.full(grid.shape, np.inf)
    return ndimage.distance_transform_edt(~unsafe) * grid.cell_m


def clear_heading(position_m: np.ndarray, velocity_mps: np.ndarray, grid: Grid,
                  distance_m: np.ndarray) -> np.ndarray:
    """``velocity_mps`` turned, if it must be, so that flying it for ``LOOKAHEAD_S`` keeps
    ``MARGIN_M`` from A (``distance_m``: ``distance_to_unsafe``); the same speed. Where every
    heading comes closer, the one that ends farthest from A."""
    x = np.asarray(position_m, dtype=float)
    v = np.asarray(velocity_mps, dtype=float)
    speed = float(np.hypot(*v))
    if speed == 0.0 or not np.isfinite(distance_m).any():
        return v
    wanted = math.atan2(v[1], v[0])
    turns = np.linspace(-math.pi, math.pi, HEADINGS, endpoint=False)
    turns = turns[np.argsort(np.abs(turns))]                  # the least turn first
    steps = np.linspace(0.0, 1.0, 6)[1:]
    best, best_far = v, -np.inf
    for turn in turns:
        heading = np.array([math.cos(wanted + turn), math.sin(wanted + turn)]) * speed
        points = x + np.outer(steps * LOOKAHEAD_S, heading)
        clearance = min(_distance_at(grid, distance_m, p) for p in points)
        if clearance >= MARGIN_M:
            return heading
        end = _distance_at(grid, distance_m, points[-1])
        if end > best_far:
            best, best_far = heading, end
    return best


def _distance_at(grid: Grid, distance_m: np.ndarray, point: np.ndarray) -> float:
    if not grid.contains(*point):
        return -np.inf                 # the domain's edge is no way out
    return float(distance_m[grid.index_of(*point)])
