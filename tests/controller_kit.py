"""Small worlds for the controller tests: static temperature maps and a kinematic loop."""

from __future__ import annotations

import numpy as np

from fire_env.grid import Grid
from fire_env.regions import unsafe_region
from fire_env.sensing import ThermalScan
from firefleet.scenario import Scenario
from uav_density_controller.controllers import (CentralizedController, DecentralizedController,
                                                DroneState)
from uav_density_controller.local_map import LocalMap

AMBIENT = 300.0


def ring_fire(grid: Grid, centre=(0.0, 0.0), core_m=0.4, band_m=0.3, core_K=900.0):
    """A burning disc (T ≥ T_high: A) inside a band falling from 600 K to 330 K (D)."""
    x, y = np.meshgrid(grid.x_centres, grid.y_centres)
    r = np.hypot(x - centre[0], y - centre[1])
    t = np.full(grid.shape, AMBIENT)
    band = (r >= core_m) & (r < core_m + band_m)
    t[band] = 600.0 - (r[band] - core_m) / band_m * 270.0
    t[r < core_m] = core_K
    return t


def full_scan(grid: Grid, temperature: np.ndarray, stamp: float) -> ThermalScan:
    rows, cols = np.indices(grid.shape)
    return ThermalScan(stamp, rows.ravel(), cols.ravel(), temperature.ravel().copy())


def decentralized(scenario: Scenario, team_size: int = 1,
                  **changes) -> DecentralizedController:
    import dataclasses
    params = dataclasses.replace(scenario.controller, **changes)
    return DecentralizedController(scenario.grid, scenario.regions,
                                   scenario.fire.ambient_temperature_K,
                                   scenario.fire.spray_sigma_m, params, scenario.energy,
                                   scenario.charger, scenario.sensing, team_size=team_size)


def centralized(scenario: Scenario, n: int, **changes) -> CentralizedController:
    import dataclasses
    params = dataclasses.replace(scenario.controller, **changes)
    return CentralizedController(n, scenario.grid, scenario.regions,
                                 scenario.fire.ambient_temperature_K,
                                 scenario.fire.spray_sigma_m, params, scenario.energy,
                                 scenario.charger, scenario.sensing)


def known_map(scenario: Scenario, temperature: np.ndarray, stamp: float) -> LocalMap:
    m = LocalMap(scenario.grid, scenario.sensing.certainty_decay_s)
    m.fuse(full_scan(scenario.grid, temperature, stamp))
    return m


def unsafe_of(scenario: Scenario, temperature: np.ndarray) -> np.ndarray:
    return unsafe_region(temperature, scenario.regions)


def state(x, y, water=1.0, energy=0.9, velocity=(0.0, 0.0), docked=False,
          returning=False) -> DroneState:
    return DroneState(np.array([x, y], dtype=float), water, energy,
                      np.array(velocity, dtype=float), docked, returning)
