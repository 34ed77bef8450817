"""Where a team starts: scenario section ``team`` and the start layouts.

The paper does not say where its simulated drones start; its text describes an initial
response phase in which they move towards the fire. Our default, ``charger``, launches them
from their base: a lattice next to C, nearest first. ``spread`` places them at the centres of
equal tiles covering Ω (a team already patrolling its area). Neither depends on the noise
seed, so every seed of a study starts alike. Explicit positions and batteries
(``start_x_m``, ``start_y_m``, ``start_energy``) override both, e.g. the paper's experiment
with one drone low on battery and one isolated far from the fire.
"""

from __future__ import annotations

import dataclasses
import math
from typing import TYPE_CHECKING, Sequence

import numpy as np

from fire_env.grid import Grid
from fire_env.params import ParameterError, param

if TYPE_CHECKING:      # scenario.py imports this module
    from firefleet.scenario import Scenario

LAYOUTS = ('spread', 'charger')


@dataclasses.dataclass(frozen=True)
class TeamParams:
    """Scenario section ``team``: the team's size and how it starts."""

    size: int = param(4, '', 'number of drones (a command-line --drones overrides it)')
    layout: str = param('charger', '', 'start layout when no positions are given: ' +
                        '|'.join(LAYOUTS))
    start_x_m: tuple[float, ...] = param((), 'm', 'explicit start x per drone (empty: layout)')
    start_y_m: tuple[float, ...] = param((), 'm', 'explicit start y per drone (empty: layout)')
    start_energy: tuple[float, ...] = param((), '1', 'explicit start battery per drone '
                                            '(empty: energy.initial_energy for all)')

    def __post_init__(self) -> None:
        if self.size < 1:
            raise ParameterError(f'team.size must be >= 1, got {self.size}')
        if self.layout not in LAYOUTS:
            raise ParameterError(f'team.layout must be one of {", ".join(LAYOUTS)}, got '
                                 f'{self.layout!r}')
        if len(self.start_x_m) != len(self.start_y_m):
            raise ParameterError(f'team.start_x_m and team.start_y_m must have the same length, '
                                 f'got {len(self.start_x_m)} and {len(self.start_y_m)}')
        for name in ('start_x_m', 'start_y_m', 'start_energy'):
            values = getattr(self, name)
            if not all(math.isfinite(v) for v in values):
                raise ParameterError(f'team.{name} must be finite, got {values}')
        if not all(0.0 <= e <= 1.0 for e in self.start_energy):
            raise ParameterError(f'team.start_energy must lie in [0, 1], got {self.start_energy}')

    def check_size(self, n: int) -> None:
        """Explicit starts must cover a team of ``n`` (they may list more drones)."""
        if self.start_x_m and len(self.start_x_m) < n:
            raise ParameterError(f'team.start_x_m lists {len(self.start_x_m)} drones, the team '
                                 f'has {n}')
        if self.start_energy and len(self.start_energy) < n:
            raise ParameterError(f'team.start_energy lists {len(self.start_energy)} drones, the '
                                 f'team has {n}')


def lattice_positions(n: int, grid: Grid, start: Sequence[float], spacing_m: float,
                      margin_m: float, avoid: np.ndarray | None = None) -> np.ndarray:
    """``n`` points of a square lattice inside Ω (``margin_m`` from the walls), nearest ``start``.

    Cells flagged in ``avoid`` (e.g. the unsafe region at t = 0) are skipped. The spacing
    shrinks by 10 % at a time until n points fit.
    """
    x_min, x_max, y_min, y_max = grid.bounds
    while True:
        xs = np.arange(x_min + margin_m, x_max - margin_m + 1e-9, spacing_m)
        ys = np.arange(y_min + margin_m, y_max - margin_m + 1e-9, spacing_m)
        points = np.array([(x, y) for y in ys for x in xs]).reshape(-1, 2)
        if avoid is not None and len(points):
            points = points[[not _flagged(grid, avoid, p) for p in points]]
        if len(points) >= n:
            order = np.argsort(np.hypot(points[:, 0] - start[0], points[:, 1] - start[1]),
                               kind='stable')
            return points[order[:n]]
        spacing_m *= 0.9


def spread_positions(n: int, grid: Grid, margin_m: float,
                     avoid: np.ndarray | None = None) -> np.ndarray:
    """Centres of n of the k × m equal tiles of Ω (k = ⌈√n⌉ columns, m = ⌈n/k⌉ rows).

    Tiles are taken row by row from the south-west; a centre flagged in ``avoid`` moves to
    the nearest unflagged cell centre at least ``margin_m`` inside Ω.
    """
    cols = math.ceil(math.sqrt(n))
    rows = math.ceil(n / cols)
    x_min, x_max, y_min, y_max = grid.bounds
    xs = x_min + (np.arange(cols) + 0.5) * (x_max - x_min) / cols
    ys = y_min + (np.arange(rows) + 0.5) * (y_max - y_min) / rows
    points = np.array([(x, y) for y in ys for x in xs])[:n]
    if avoid is None or not avoid.any():
        return points
    cx, cy = np.meshgrid(grid.x_centres, grid.y_centres)
    inside = ((cx >= x_min + margin_m) & (cx <= x_max - margin_m)
              & (cy >= y_min + margin_m) & (cy <= y_max - margin_m) & ~avoid)
    free = np.column_stack([cx[inside], cy[inside]])
    for k, p in enumerate(points):
        if _flagged(grid, avoid, p):
            points[k] = free[np.argmin(np.hypot(*(free - p).T))]
    return points


def _flagged(grid: Grid, mask: np.ndarray, point: np.ndarray) -> bool:
    row, col = grid.index_of(float(point[0]), float(point[1]))
    return bool(mask[row, col])


def start_positions(params: TeamParams, n: int, grid: Grid, charger_centre: Sequence[float],
                    separation_m: float, margin_m: float, avoid: np.ndarray) -> np.ndarray:
    """The team's true positions at t = 0, shape (n, 2)."""
    params.check_size(n)
    if params.start_x_m:
        points = np.column_stack([params.start_x_m[:n], params.start_y_m[:n]]).astype(float)
        for k, (x, y) in enumerate(points):
            if not grid.contains(x, y):
                raise ParameterError(f'team.start_x_m[{k}], team.start_y_m[{k}] = ({x}, {y}) '
                                     f'is outside the domain {grid.bounds}')
        return points
    if params.layout == 'charger':
        return lattice_positions(n, grid, charger_centre, separation_m, margin_m, avoid)
    return spread_positions(n, grid, margin_m, avoid)


def start_energies(params: TeamParams, n: int, initial_energy: float) -> list[float]:
    params.check_size(n)
    if params.start_energy:
        return [float(e) for e in params.start_energy[:n]]
    return [initial_energy] * n


def scenario_start_positions(scenario: 'Scenario', n: int, unsafe0: np.ndarray) -> np.ndarray:
    """The team's true start positions (n, 2) for a scenario.

    Drones start a little more than the collision radius apart and a little inside the
    geofence margin, clear of the unsafe region at t = 0 (``unsafe0``). The batch simulator
    and the DDS mission both place their teams here.
    """
    c = scenario.controller
    return start_positions(scenario.team, n, scenario.grid, scenario.charger.center_m,
                           c.collision_radius_m + 0.1, c.geofence_margin_m + 0.1, unsafe0)
