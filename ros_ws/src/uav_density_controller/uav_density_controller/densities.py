"""Gaussian densities on a region of the grid and their moments: the one formula under every CBF/CLF.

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
    """∫ F G_j, ∫ F ∂_x G_j, ∫ F ∂_y G_j, ∫ F ΔG_j for each drone j, each shape (n,)."""

    mass: np.ndarray
    grad_x: np.ndarray
    grad_y: np.ndarray
    laplacian: np.ndarray

    @property
    def gradient(self) -> np.ndarray:
        """Shape (n, 2)."""
        return np.column_stack([self.grad_x, self.grad_y])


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
        self.dx = region.x[None, :] - centres[:, :1]      # (n, C)
        self.dy = region.y[None, :] - centres[:, 1:]      # (n, R)
        inv = -0.5 / (sigma * sigma)
        self.gx = np.exp(inv * self.dx * self.dx)
        self.gy = np.exp(inv * self.dy * self.dy)

    def field(self, weights: np.ndarray) -> np.ndarray:
        """Σ_j w_j G_j on the region, shape (R, C)."""
        return (self.gy * np.asarray(weights, dtype=float)[:, None]).T @ self.gx

    def moments(self, f: np.ndarray) -> Moments:
        """The integrals of ``f`` (shape (R, C)) against each G_j and its derivatives."""
        n = len(self.gx)
        s2 = self.sigma * self.sigma
        # One product for every drone and every factor: rows of y factors times f times the
        # columns of x factors; the integrals are the diagonals of its (n × n) blocks.
        y_factors = np.concatenate([self.gy, self.dy * self.gy, self.dy * self.dy * self.gy])
        x_factors = np.concatenate([self.gx, self.dx * self.gx, self.dx * self.dx * self.gx])
        blocks = y_factors @ f @ x_factors.T                 # (3n, 3n)
        j = np.arange(n)
        plain = blocks[j, j]                                 # ∫ f G
        x_weighted = blocks[j, n + j]                        # ∫ f dx G
        y_weighted = blocks[n + j, j]                        # ∫ f dy G
        square = blocks[j, 2 * n + j] + blocks[2 * n + j, j]   # ∫ f (dx² + dy²) G
        area = self.region.cell_area_m2
        return Moments(mass=plain * area,
                       grad_x=-x_weighted * (area / s2),
                       grad_y=-y_weighted * (area / s2),
                       laplacian=(square / (s2 * s2) - 2.0 * plain / s2) * area)


def normalisation(sigma: float) -> float:
    """1 / (2π σ²): a 2-D Gaussian density integrates to 1 (SPEC §2.2)."""
    return 1.0 / (2.0 * math.pi * sigma * sigma)
