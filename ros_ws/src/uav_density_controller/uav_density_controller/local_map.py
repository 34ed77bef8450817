"""A drone's local temperature map: linearly decaying certainty, fusion, one-hop sharing
(SPEC §2.9).

Each cell keeps the last temperature known and the time it was measured. Certainty is derived
from that time, C(t) = max(0, 1 − (t − stamp)/τ), which is exactly the linear decay
C ← max(0, C − dt/τ) without touching every cell at every step: a step costs what the scans
cost, whatever the size of the grid. With one τ for the team, "the more certain value wins"
is "the newer value wins".

Sharing is one hop: a drone shares only its own measurements (``own_scan``, the scan of this
step); maps received from neighbours are fused but never forwarded. Over a link that stays up,
sending each step's own scan delivers the same information as sending the whole own map, at a
size bounded by the sensing disc.
"""

from __future__ import annotations

import math

import numpy as np

from fire_env.grid import Grid
from fire_env.sensing import ThermalScan


class LocalMap:
    """Fused temperature map of one drone.

    Parameters
    ----------
    grid : Grid
    certainty_decay_s : float
        τ [s]: a measurement's certainty falls linearly from 1 to 0 in this time.
    """

    def __init__(self, grid: Grid, certainty_decay_s: float) -> None:
        if not (math.isfinite(certainty_decay_s) and certainty_decay_s > 0):
            raise ValueError(f'certainty_decay_s must be > 0, got {certainty_decay_s!r}')
        self.grid = grid
        self.tau_s = certainty_decay_s
        # Owned, C-contiguous and never replaced, so their flat views alias them (``fuse``).
        self._temperature = np.full(grid.shape, np.nan)
        self._stamp = np.full(grid.shape, -np.inf)
        self.own_scan: ThermalScan | None = None

    @property
    def temperature(self) -> np.ndarray:
        """Last known T per cell [K], NaN where never measured; shape (ny, nx)."""
        return self._temperature

    @property
    def stamp(self) -> np.ndarray:
        """When each cell was measured [s], −∞ where never; shape (ny, nx)."""
        return self._stamp

    def load(self, temperature: np.ndarray, stamp: np.ndarray) -> None:
        """Replace the whole map (a checkpoint's), copied into this map's own arrays."""
        if np.shape(temperature) != self.grid.shape or np.shape(stamp) != self.grid.shape:
            raise ValueError(f'a map of shape {np.shape(temperature)} / {np.shape(stamp)} '
                             f'cannot replace one of shape {self.grid.shape}')
        self._temperature[...] = temperature
        self._stamp[...] = stamp

    def measure(self, scan: ThermalScan) -> int:
        """Fuse the drone's own scan and keep it as what this drone shares. Returns cells used."""
        used = self.fuse(scan)
        self.own_scan = scan
        return used

    def fuse(self, scan: ThermalScan) -> int:
        """Fuse a scan (own or a neighbour's): per cell the newer measurement wins.

        Cells with non-finite temperatures, indices outside the grid, or a scan with
        mismatched arrays or a non-finite stamp are ignored (``ThermalScan.usable_cells``).
        Returns the number of cells taken.
        """
        if not math.isfinite(scan.stamp_s):
            return 0
        cells, values = scan.usable_cells(self.grid.shape)
        if not cells.size:
            return 0
        stamp, temperature = self._stamp.reshape(-1), self._temperature.reshape(-1)
        newer = stamp[cells] < scan.stamp_s
        # Whole scans are the rule (a neighbour's disc of cells is all newer, or all of
        # this step's already): no per-cell selection then. (count_nonzero: a fraction of
        # the cost of ndarray.all and .any.)
        taken = np.count_nonzero(newer)
        if taken == 0:
            return 0
        if taken < cells.size:
            cells, values = cells[newer], values[newer]
        temperature[cells] = values
        stamp[cells] = scan.stamp_s
        return int(cells.size)

    def certainty(self, time_s: float, rows: slice = slice(None),
                  cols: slice = slice(None)) -> np.ndarray:
        """C = max(0, 1 − (t − stamp)/τ) on the given part of the grid."""
        return self.certainty_of(self._stamp[rows, cols], time_s)

    def certainty_of(self, stamp: np.ndarray, time_s: float) -> np.ndarray:
        """C of cells measured at ``stamp`` [s] (−∞: never), at ``time_s``."""
        # 1 − (t − stamp)/τ, clipped to [0, 1]; a cell never measured (stamp −∞) gets 0.
        fresh = (stamp - time_s) * (1.0 / self.tau_s) + 1.0
        return np.minimum(np.maximum(fresh, 0.0), 1.0)


def merge_own_scans(scans: list[ThermalScan], now_s: float, certainty_decay_s: float
                    ) -> tuple[np.ndarray, np.ndarray, np.ndarray, np.ndarray]:
    """The drone's own scans since it last shared, as one message's worth of cells.

    Per cell the newest measurement, with its certainty at ``now_s``,
    c = max(0, 1 − (now − stamp)/τ): a receiver that dates each cell back by (1 − c) τ
    (``fire_env.messages.cloud_scans``) fuses exactly what it would have fused from every
    scan, while a drone shares a few times a second instead of at every step. Cells whose
    certainty has reached 0 are left out. Returns (rows, cols, temperature_K, certainty).
    """
    ordered = sorted(scans, key=lambda s: s.stamp_s)
    rows = np.concatenate([np.zeros(0, dtype=int)] + [np.asarray(s.rows) for s in ordered])
    if not rows.size:
        empty = np.zeros(0)
        return empty.astype(int), empty.astype(int), empty, empty
    cols = np.concatenate([np.asarray(s.cols) for s in ordered])
    temperature = np.concatenate([np.asarray(s.temperature_K, dtype=float) for s in ordered])
    stamps = np.repeat([s.stamp_s for s in ordered], [len(s.rows) for s in ordered])
    # Per cell the last of the measurements in time order: the first of them reversed. The
    # cell's key is exact for any integer indices (shifted to start at 0).
    width = int(cols.max()) - int(cols.min()) + 1
    key = (rows - rows.min()) * width + (cols - cols.min())
    _, last = np.unique(key[::-1], return_index=True)
    last = len(key) - 1 - last
    certainty = np.clip(1.0 - (now_s - stamps[last]) / certainty_decay_s, 0.0, 1.0)
    keep = certainty > 0.0
    last = last[keep]
    return rows[last], cols[last], temperature[last], certainty[keep]
