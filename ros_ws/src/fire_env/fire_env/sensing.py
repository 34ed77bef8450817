"""The simulated thermal sensor: a drone sees the temperature of the cells within its radius d.

A scan is sparse (only the cells within d), so its size does not grow with the domain; the
same type carries a drone's own measurements to its neighbours (``local_map`` in ROS).
"""

from __future__ import annotations

import dataclasses

import numpy as np

from fire_env.grid import Grid
from fire_env.params import param, require_positive


@dataclasses.dataclass(frozen=True)
class SensingParams:
    """Scenario section ``sensing``: local thermal sensing and map sharing (SPEC §2.9)."""

    detection_radius_m: float = param(1.1, 'm', 'd: sensing and neighbour radius')
    certainty_decay_s: float = param(5.0, 's', 'τ: certainty falls from 1 to 0 in this time')
    position_filter: bool = param(True, '', 'feed the controller a filtered position estimate '
                                  '(a Kalman filter over the raw fixes and the commanded '
                                  'velocity) instead of the raw fix of each step')

    def __post_init__(self) -> None:
        require_positive('sensing.detection_radius_m', self.detection_radius_m)
        require_positive('sensing.certainty_decay_s', self.certainty_decay_s)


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

    def usable_cells(self, shape: tuple[int, int]) -> tuple[np.ndarray, np.ndarray]:
        """(flat cell indices, temperatures [K]) of the cells a map of ``shape`` can take:
        integer indices inside it, finite temperatures; both empty for a scan whose arrays do
        not match.

        Worked out once per shape and kept: in a team each drone's scan is fused by every
        neighbour that hears it (a scan, like any message, is not changed once made).
        """
        kept = self.__dict__.setdefault('_usable', {})    # frozen: its own dict, not a field
        if shape not in kept:
            kept[shape] = _usable_cells(self, shape)
        return kept[shape]


def _usable_cells(scan: ThermalScan, shape: tuple[int, int]
                  ) -> tuple[np.ndarray, np.ndarray]:
    rows = np.asarray(scan.rows)
    cols = np.asarray(scan.cols)
    values = np.asarray(scan.temperature_K, dtype=float)
    nothing = np.zeros(0, dtype=np.intp), np.zeros(0)
    if not (rows.shape == cols.shape == values.shape and rows.ndim == 1):
        return nothing
    # Integer kinds only ('i' signed, 'u' unsigned; not 'b', bool): np.issubdtype says the
    # same at several times the cost.
    if rows.size == 0 or rows.dtype.kind not in 'iu' or cols.dtype.kind not in 'iu':
        return nothing
    # A scan with nothing to drop (every scan the sensor makes) costs no per-cell mask:
    # ravel_multi_index checks the indices as it flattens them (cheaper than (r, c)).
    try:
        cells = np.ravel_multi_index((rows, cols), shape)
        if np.isfinite(values).all():
            return cells, values
    except ValueError:
        pass
    ny, nx = shape
    ok = np.isfinite(values) & (rows >= 0) & (rows < ny) & (cols >= 0) & (cols < nx)
    return np.ravel_multi_index((rows[ok], cols[ok]), shape), values[ok]


def scan_disc(grid: Grid, temperature: np.ndarray, x: float, y: float, radius_m: float,
              stamp_s: float) -> ThermalScan:
    """What a downward thermal camera at (x, y) sees: every cell centre within ``radius_m``."""
    rows, cols, inside = grid.disc(x, y, radius_m)
    r, c = np.nonzero(inside)
    r += rows.start
    c += cols.start
    # The gather is a new array already: no second copy for a float field.
    return ThermalScan(float(stamp_s), r, c, np.asarray(temperature[r, c], dtype=float))
