"""Gaussian densities on a region of the grid and their moments: the one formula under every
CBF/CLF.

Every coefficient of the programs is an integral of a field F against a drone's Gaussian or
its derivatives (SPEC §2.2–2.4)::

    ∫ F G_j,   ∫ F ∇G_j,   ∫ F ΔG_j,        G_j(r) = exp(−|r − x_j|² / (2σ²))

G_j is separable, G_j = g_y ⊗ g_x, and so are its derivatives,

    ∂_x G_j = −(dx/σ²) G_j,   ΔG_j = ((dx² + dy²)/σ⁴ − 2/σ²) G_j,

so all four integrals for all drones come from one product Y F Xᵀ of F with the stacked y and
x factors: O(region × drones), no per-drone loop.

Regions are rectangular parts of the grid (``Region``): a decentralized controller uses the box
around itself and its neighbours, so its cost does not depend on the size of the grid; the
centralized one uses the whole grid. Integrals run over the region's cells (∫ f ≈ Σ f Δ²).
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np

from fire_env.grid import Grid


@dataclasses.dataclass(frozen=True)
class Region:
    """A rectangle of grid cells: ``rows`` (y) and ``cols`` (x) slices of a (ny, nx) field."""

    rows: slice
    cols: slice
    x: np.ndarray            # cell-centre x of the columns, shape (C,)
    y: np.ndarray            # cell-centre y of the rows, shape (R,)
    cell_area_m2: float

    @classmethod
    def of(cls, grid: Grid, rows: slice, cols: slice) -> Region:
        return cls(rows, cols, grid.x_centres[cols], grid.y_centres[rows], grid.cell_area_m2)

    @classmethod
    def whole(cls, grid: Grid) -> Region:
        return cls.of(grid, slice(0, grid.ny), slice(0, grid.nx))

    @classmethod
    def around(cls, grid: Grid, points: np.ndarray, radius_m: float) -> Region:
        """The cells within ``radius_m`` of any point, as one box clipped to the grid."""
        return cls.of(grid, *grid.bbox(points, radius_m))

    @property
    def shape(self) -> tuple[int, int]:
        return (len(self.y), len(self.x))

    def take(self, field: np.ndarray) -> np.ndarray:
        """The region's part of a (ny, nx) field (a view)."""
        return field[self.rows, self.cols]


@dataclasses.dataclass(frozen=True)
class Moments:
    """∫ F G_j, ∫ F ∇G_j, ∫ F ΔG_j for each drone j: shapes (n,), (n, 2), (n,) (with a leading
    axis for several fields F)."""

    mass: np.ndarray
    gradient: np.ndarray
    laplacian: np.ndarray

    @property
    def grad_x(self) -> np.ndarray:
        return self.gradient[..., 0]

    @property
    def grad_y(self) -> np.ndarray:
        return self.gradient[..., 1]


class SeparableGaussians:
    """G_j(r) = exp(−|r − x_j|²/(2σ²)) for n centres, evaluated on a region as x and y factors.

    Parameters
    ----------
    region : Region
    centres : ndarray, shape (n, 2)
        x_j [m; map frame].
    sigma : float
        σ [m].
    """

    def __init__(self, region: Region, centres: np.ndarray, sigma: float) -> None:
        self.region = region
        self.sigma = sigma
        centres = np.asarray(centres, dtype=float).reshape(-1, 2)
        self.n = len(centres)
        # The factors d^a g for a = 0, 1, 2 stacked as (3, n, ·), built in place: a step
        # of the decentralized program is mostly the fixed cost of small numpy calls.
        inv = -0.5 / (sigma * sigma)
        self.dx = region.x[None, :] - centres[:, :1]      # (n, C)
        self.dy = region.y[None, :] - centres[:, 1:]      # (n, R)
        self._x = _powers_times_gaussian(self.dx, inv)
        self._y = _powers_times_gaussian(self.dy, inv)

    @property
    def gx(self) -> np.ndarray:
        """g_x of each centre, (n, C)."""
        return self._x[0]

    @property
    def gy(self) -> np.ndarray:
        """g_y of each centre, (n, R)."""
        return self._y[0]

    def total(self) -> np.ndarray:
        """Σ_j G_j on the region, shape (R, C)."""
        return self.gy.T @ self.gx

    def moments(self, f: np.ndarray) -> Moments:
        """The integrals of ``f`` (shape (R, C), or (k, R, C) for k fields at once) against
        each G_j and its derivatives; the arrays of the result gain the same leading k."""
        n = self.n
        s2 = self.sigma * self.sigma
        area = self.region.cell_area_m2
        # One product for every drone and every factor: rows of y factors times f times the
        # columns of x factors; the integrals are the diagonals of its (n × n) blocks:
        # diagonal[..., a, b, j] = ∫ f dy^a dx^b G_j.
        blocks = self._y.reshape(3 * n, -1) @ f @ self._x.reshape(3 * n, -1).T
        diagonal = blocks.reshape(blocks.shape[:-2] + (3, n, 3, n)).diagonal(axis1=-3,
                                                                             axis2=-1)
        plain = diagonal[..., 0, 0, :]
        gradient = np.empty(plain.shape + (2,))
        gradient[..., 0] = diagonal[..., 0, 1, :]          # ∫ f dx G_j
        gradient[..., 1] = diagonal[..., 1, 0, :]          # ∫ f dy G_j
        gradient *= -area / s2
        return Moments(mass=plain * area,
                       gradient=gradient,
                       laplacian=((diagonal[..., 0, 2, :] + diagonal[..., 2, 0, :]) / (s2 * s2)
                                  - 2.0 * plain / s2) * area)


def _powers_times_gaussian(offset: np.ndarray, inv: float) -> np.ndarray:
    """(g, d g, d² g) for offsets d of shape (n, m), g = exp(inv d²): shape (3, n, m)."""
    out = np.empty((3,) + offset.shape)
    np.exp(inv * offset * offset, out=out[0])
    np.multiply(offset, out[0], out=out[1])
    np.multiply(offset, out[1], out=out[2])
    return out


def normalisation(sigma: float) -> float:
    """1 / (2π σ²): a 2-D Gaussian density integrates to 1 (SPEC §2.2)."""
    return 1.0 / (2.0 * math.pi * sigma * sigma)
