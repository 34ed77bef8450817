"""World grid geometry, shared by every package: one place for cells, centres and indices.

Frame: ENU metres in frame ``map`` (REP 103/105). Arrays are indexed ``[row, col]`` with
row = y (row 0 at the lowest y) and col = x, so ``field[row, col]`` is the value of the cell
whose centre is ``(x_centres[col], y_centres[row])``. The ``/fire/temperature`` image uses the
same convention.
"""

from __future__ import annotations

import dataclasses
import math
from functools import cached_property

import numpy as np

from fire_env.params import ParameterError, param, require_positive

# A cell size "divides" the side when side / cell is an integer to this relative tolerance,
# so 4.0 / 0.1 (39.99999999999999 in floating point) is accepted.
_DIVIDES_RTOL = 1e-9


@dataclasses.dataclass(frozen=True)
class Grid:
    """A uniform grid of square cells over an axis-aligned rectangle.

    Attributes
    ----------
    origin_x_m, origin_y_m : float
        Lower-left corner of the domain [m; map frame].
    cell_m : float
        Cell side Δ [m].
    nx, ny : int
        Number of columns (along x) and rows (along y).
    """

    origin_x_m: float
    origin_y_m: float
    cell_m: float
    nx: int
    ny: int

    def __post_init__(self) -> None:
        require_positive('grid.cell_m', self.cell_m)
        if self.nx < 1 or self.ny < 1:
            raise ParameterError(f'grid must have at least one cell, got {self.ny}x{self.nx}')

    @classmethod
    def square(cls, side_m: float, cell_m: float, center_x_m: float = 0.0,
               center_y_m: float = 0.0) -> Grid:
        """A square domain of side ``side_m`` centred at ``(center_x_m, center_y_m)``."""
        require_positive('grid.side_m', side_m)
        require_positive('grid.cell_m', cell_m)
        ratio = side_m / cell_m
        n = round(ratio)
        if n < 1 or abs(ratio - n) > _DIVIDES_RTOL * ratio:
            raise ParameterError(
                f'grid.cell_m ({cell_m}) must divide grid.side_m ({side_m}) into a whole '
                f'number of cells; {side_m} / {cell_m} = {ratio:.6g}')
        half = 0.5 * side_m
        return cls(center_x_m - half, center_y_m - half, cell_m, n, n)

    @property
    def shape(self) -> tuple[int, int]:
        """Array shape ``(ny, nx)`` of a field on this grid."""
        return (self.ny, self.nx)

    @property
    def cell_area_m2(self) -> float:
        return self.cell_m * self.cell_m

    @property
    def area_m2(self) -> float:
        return self.nx * self.ny * self.cell_area_m2

    @property
    def bounds(self) -> tuple[float, float, float, float]:
        """``(x_min, x_max, y_min, y_max)`` of the domain [m]."""
        return (self.origin_x_m, self.origin_x_m + self.nx * self.cell_m,
                self.origin_y_m, self.origin_y_m + self.ny * self.cell_m)

    @cached_property
    def x_centres(self) -> np.ndarray:
        """Cell-centre x coordinates, shape (nx,) [m]."""
        return self.origin_x_m + (np.arange(self.nx) + 0.5) * self.cell_m

    @cached_property
    def y_centres(self) -> np.ndarray:
        """Cell-centre y coordinates, shape (ny,) [m]."""
        return self.origin_y_m + (np.arange(self.ny) + 0.5) * self.cell_m

    def contains(self, x: float, y: float) -> bool:
        """True when the point lies in the closed domain (NaN is never inside)."""
        x_min, x_max, y_min, y_max = self.bounds
        return bool(x_min <= x <= x_max and y_min <= y <= y_max)

    def index_of(self, x: float, y: float) -> tuple[int, int]:
        """``(row, col)`` of the cell holding point ``(x, y)``.

        Points on the upper or right edge belong to the last cell. Raises ValueError for a
        point outside the domain or a non-finite coordinate.
        """
        if not self.contains(x, y):
            raise ValueError(f'point ({x}, {y}) is outside the domain {self.bounds}')
        col = min(int((x - self.origin_x_m) / self.cell_m), self.nx - 1)
        row = min(int((y - self.origin_y_m) / self.cell_m), self.ny - 1)
        return (row, col)

    def point_of(self, row: int, col: int) -> tuple[float, float]:
        """Centre ``(x, y)`` of cell ``(row, col)`` [m]."""
        if not (0 <= row < self.ny and 0 <= col < self.nx):
            raise IndexError(f'cell ({row}, {col}) is outside a {self.ny}x{self.nx} grid')
        return (float(self.x_centres[col]), float(self.y_centres[row]))

    def window(self, x: float, y: float, radius_m: float) -> tuple[slice, slice]:
        """Row and column slices of the cells whose centres may lie within ``radius_m`` of (x, y).

        The window is clipped to the grid and may be empty; it lets a computation that only
        matters near a point cost the same on any grid size.
        """
        col0 = math.floor((x - radius_m - self.origin_x_m) / self.cell_m)
        col1 = math.ceil((x + radius_m - self.origin_x_m) / self.cell_m)
        row0 = math.floor((y - radius_m - self.origin_y_m) / self.cell_m)
        row1 = math.ceil((y + radius_m - self.origin_y_m) / self.cell_m)
        return (slice(max(row0, 0), max(min(row1, self.ny), 0)),
                slice(max(col0, 0), max(min(col1, self.nx), 0)))

    def disc(self, x: float, y: float, radius_m: float) -> tuple[slice, slice, np.ndarray]:
        """The cells whose centres lie within ``radius_m`` of (x, y): the ``window`` and,
        over it, the mask of those centres (rows × columns of the window)."""
        rows, cols = self.window(x, y, radius_m)
        dx = self.x_centres[cols] - x
        dy = self.y_centres[rows] - y
        return rows, cols, dy[:, None] ** 2 + dx[None, :] ** 2 <= radius_m * radius_m

    def bbox(self, points: np.ndarray, radius_m: float) -> tuple[slice, slice]:
        """Row and column slices of the cells within ``radius_m`` of any of ``points`` (n, 2).

        The bounding box of the points' windows, clipped to the grid (empty when all points
        are far outside).
        """
        points = np.asarray(points, dtype=float).reshape(-1, 2)
        if len(points) == 1:
            return self.window(*points[0].tolist(), radius_m)
        (x_low, y_low), (x_high, y_high) = points.min(axis=0).tolist(), \
            points.max(axis=0).tolist()
        low = self.window(x_low, y_low, radius_m)
        high = self.window(x_high, y_high, radius_m)
        return (slice(low[0].start, high[0].stop), slice(low[1].start, high[1].stop))

    def disc_coverage(self, x: float, y: float, radius_m: float,
                      samples_per_side: int = 8) -> np.ndarray:
        """Fraction of each cell's area inside the disc, shape (ny, nx), in [0, 1].

        Estimated on ``samples_per_side``² points per cell, so a disc has (nearly) the same area
        on every grid resolution, which a centre-in-disc test would not give.
        """
        coverage = np.zeros(self.shape)
        rows, cols = self.window(x, y, radius_m + self.cell_m)
        if rows.start >= rows.stop or cols.start >= cols.stop:
            return coverage
        offsets = (np.arange(samples_per_side) + 0.5) / samples_per_side
        xs = self.origin_x_m + (np.arange(cols.start, cols.stop)[:, None] + offsets) * self.cell_m
        ys = self.origin_y_m + (np.arange(rows.start, rows.stop)[:, None] + offsets) * self.cell_m
        # inside[r, i, c, j]: sample i of row r and sample j of column c lie in the disc.
        dx2 = (xs - x) ** 2
        dy2 = (ys - y) ** 2
        inside = dy2[:, :, None, None] + dx2[None, None, :, :] <= radius_m * radius_m
        coverage[rows, cols] = inside.mean(axis=(1, 3))
        return coverage


@dataclasses.dataclass(frozen=True)
class GridParams:
    """Scenario section ``grid``: a square domain Ω of side L, cell size Δ."""

    side_m: float = param(4.0, 'm', 'side L of the square domain Ω')
    cell_m: float = param(0.1, 'm', 'cell size Δ of the uniform grid')
    center_x_m: float = param(0.0, 'm', 'x of the domain centre (map frame)')
    center_y_m: float = param(0.0, 'm', 'y of the domain centre (map frame)')

    def __post_init__(self) -> None:
        # Building the grid runs every geometric check (positive sizes, Δ divides L).
        self.grid()

    def grid(self) -> Grid:
        return Grid.square(self.side_m, self.cell_m, self.center_x_m, self.center_y_m)
