"""What the ground station shows at one instant of a mission: one frame, whoever made it.

The batch simulator (``firefleet.record_run``) and the ground-station node (``node``) both
describe each step as a ``MissionFrame``; the rerun recorder (``recorder``) and the still
pictures (``snapshots``) draw frames and nothing else, so a study's run and a live mission
look the same. Plain Python (numpy): no ROS, no rerun import.

Unknown values are NaN (a drone not heard from yet has a NaN position and is not drawn; a
battery never reported is NaN), never a made-up number.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from fire_env.grid import Grid
from fire_env.regions import RegionThresholds


@dataclasses.dataclass(frozen=True)
class MapScene:
    """What stays fixed over a mission: the grid, the region thresholds (D, A, F from T), the
    colour range of the temperature map, the charging disc C and the density width σ_l."""

    grid: Grid
    thresholds: RegionThresholds
    temperature_range_K: tuple[float, float]
    charger_centre_m: tuple[float, float]
    charger_radius_m: float
    sigma_localization_m: float

    def __post_init__(self) -> None:
        low, high = self.temperature_range_K
        if not (math.isfinite(low) and math.isfinite(high) and low < high):
            raise ValueError(f'temperature range {self.temperature_range_K} must be finite '
                             'with low < high')
        if not (self.charger_radius_m > 0 and self.sigma_localization_m > 0):
            raise ValueError('charger radius and sigma_localization_m must be > 0')

    @classmethod
    def of(cls, grid: Grid, fire, regions: RegionThresholds, charger, controller) -> 'MapScene':
        """From the scenario sections: colours span ambient .. ignition temperature."""
        return cls(grid, regions, (fire.ambient_temperature_K, fire.ignition_temperature_K),
                   tuple(float(v) for v in charger.center_m), float(charger.radius_m),
                   float(controller.sigma_localization_m))


@dataclasses.dataclass(frozen=True)
class DroneView:
    """One drone as the ground station knows it.

    ``position`` is what the drone reports (its filtered estimate x̂_i); ``true_position``
    only exists in a simulator. ``h_s`` and ``controller_ms`` are its controller's last
    figures (NaN for a centralized team, whose program has one h_s for everyone).
    """

    name: str
    position: np.ndarray                        # (2,) [m], NaN when unknown
    battery: float = math.nan                   # E_i in [0, 1]
    water: float = math.nan                     # w_i in [0, 1]
    velocity: np.ndarray | None = None          # commanded (u_x, u_y) [m/s]
    path: np.ndarray | None = None              # (k, 2) waypoints to the charger [m]
    docked: bool = False
    returning: bool = False
    h_s: float = math.nan
    controller_ms: float = math.nan
    true_position: np.ndarray | None = None

    @property
    def known(self) -> bool:
        return bool(np.isfinite(self.position).all())

    def route(self) -> np.ndarray | None:
        """The path as flown: from the drone through its waypoints, (k + 1, 2), or None."""
        if self.path is None or not len(self.path) or not self.known:
            return None
        return np.vstack([self.position, self.path])


@dataclasses.dataclass(frozen=True)
class LocalMapView:
    """A drone's fused temperature map: NaN where it knows nothing, certainty in [0, 1]."""

    drone: str
    temperature_K: np.ndarray                   # (ny, nx)
    certainty: np.ndarray                       # (ny, nx)


@dataclasses.dataclass(frozen=True)
class MissionFrame:
    """The mission at ``time_s``: the fire, the team, and the figures plotted over time.

    ``h_team`` is the team's spatial safety h = ε − ∫_A ρ² (on the true positions where the
    source knows them); ``team_ms`` the centralized program's time, NaN otherwise.
    """

    time_s: float
    temperature_K: np.ndarray                   # (ny, nx), row 0 = lowest y
    fire_area_m2: float
    drones: tuple[DroneView, ...]
    h_team: float = math.nan
    team_ms: float = math.nan
    local_map: LocalMapView | None = None


def check_frame(frame: MissionFrame, grid: Grid) -> None:
    """Refuse a frame that cannot be drawn on ``grid`` (a programming error, not bad data)."""
    if frame.temperature_K.shape != grid.shape:
        raise ValueError(f'frame temperature has shape {frame.temperature_K.shape}, the grid '
                         f'is {grid.shape}')
    if not math.isfinite(frame.time_s):
        raise ValueError(f'frame time {frame.time_s!r} is not finite')
