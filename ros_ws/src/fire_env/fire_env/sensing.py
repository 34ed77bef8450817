"""The simulated thermal sensor: a drone sees the temperature of the cells within its radius d.

A scan is sparse (only the cells within d), so its size does not grow with the domain; the
same type carries a drone's own measurements to its neighbours (``local_map`` in ROS).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fire_env.grid import Grid


@dataclasses.dataclass(frozen=True)
class ThermalScan:
    """Temperatures of some cells, measured at one time.

    Attributes
    ----------
    stamp_s : float
        Measurement time [s].
    rows, cols : ndarray of int, shape (k,)
        Cell indices (row = y, col = x).
    temperature_K : ndarray, shape (k,)
        Measured T [K].
    """

    stamp_s: float
    rows: np.ndarray
    cols: np.ndarray
    temperature_K: np.ndarray

    def __len__(self) -> int:
        return len(self.rows)


def scan_disc(grid: Grid, temperature: np.ndarray, x: float, y: float, radius_m: float,
              stamp_s: float) -> ThermalScan:
    """What a downward thermal camera at (x, y) sees: every cell centre within ``radius_m``."""
    rows, cols = grid.window(x, y, radius_m)
    dx = grid.x_centres[cols] - x
    dy = grid.y_centres[rows] - y
    inside = dy[:, None] ** 2 + dx[None, :] ** 2 <= radius_m * radius_m
    r, c = np.nonzero(inside)
    r = r + rows.start
    c = c + cols.start
    return ThermalScan(float(stamp_s), r, c, temperature[r, c].astype(float))
