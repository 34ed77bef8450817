"""The wildfire temperature–fuel PDE (SPEC §2.1; the paper's eq. (1)–(2)).

Symbols of the paper and their names here:

=============  ===============================  =========
paper          here                             unit
=============  ===============================  =========
T(r, t)        ``temperature``                  K
S(r, t)        ``fuel`` (remaining fraction)    1
η              ``diffusivity_m2ps``             m²/s
v_f            ``wind_mps`` / wind field        m/s
A              ``heating_rate_Kps``             K/s
γ              ``activation_temperature_K``     K
C_c            ``cooling_coefficient_per_K``    1/K
C_s            ``fuel_burn_rate_ps``            1/s
T_a            ``ambient_temperature_K``        K
σ_s            ``spray_sigma_m``                m
f_i            flow rate of drone i             1/s (tank fraction per second)
κ_w            ``spray_cooling_K``              K per unit of water
=============  ===============================  =========

::

    ∂T/∂t = η ΔT − v_f·∇T + A (S r(T) − C_c (T − T_a)) + u_s(r, t)
    ∂S/∂t = −C_s S r(T),          r(T) = exp(−γ / (T − T_a)) for T > T_a, else 0
    u_s(r, t) = −κ_w Σ_i f_i K(r, x_i),   K(r, x) = exp(−|r − x|² / (2 σ_s²))

The paper writes u_s without κ_w; with f_i a tank fraction per second, κ_w carries the units
(K of cooling per unit of water at the kernel's centre).

Numerical scheme (operator splitting, each part unconditionally stable or sub-stepped):

* transport (diffusion + upwind advection), explicit, sub-stepped so that every cell's new
  value is a convex combination of its neighbours' (monotone: no new extrema, T never below
  T_a) with a margin that also damps the grid-scale checkerboard mode;
* reaction with r(T) frozen over a sub-step, integrated exactly: the fuel burned in a
  sub-step is S (1 − exp(−C_s r dt)) and releases exactly (A / C_s) K per unit of fuel, so
  S stays in [0, 1] and T never exceeds T_max(0) + A / C_s whatever the step;
* cooling towards T_a, integrated exactly (exponential decay);
* water, applied per sub-step and clipped at T_a: water never cools a cell below ambient.

Zero-flux (Neumann) boundaries: ghost cells copy the boundary values.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Sequence

import numpy as np

from fire_env.grid import Grid
from fire_env.params import (ParameterError, param, require_length, require_non_negative,
                             require_positive)

# Sum of the neighbour weights of one explicit transport sub-step. ≤ 1 keeps the update a
# convex combination (monotone); 0.5 also damps the grid-scale checkerboard mode completely.
TRANSPORT_WEIGHT_LIMIT = 0.5
# The spray kernel is evaluated within this many σ_s of the drone along x and along y;
# beyond, it is below exp(−12.5) ≈ 4e-6 of its peak and is taken as zero ("not elsewhere").
SPRAY_CUTOFF_SIGMAS = 5.0
# r(T) underflows to exactly 0 for T − T_a below γ/745; this floor only avoids dividing by 0.
_MIN_EXCESS_K = 1e-12


@dataclasses.dataclass(frozen=True)
class FireParams:
    """Scenario section ``fire``: coefficients of the PDE, the wind, the ignitions and the spray.

    Defaults are the paper's scenario (SPEC §3): Mandel et al. (2008) coefficients with A and
    C_s scaled to the paper's 4 m, 50 s world, calibrated so that the uncontrolled fire dies
    of fuel exhaustion at 45 ± 3 s (see docs/fire_model.md and tests/test_fire_calibration.py).
    """

    ambient_temperature_K: float = param(300.0, 'K', 'ambient temperature T_a')
    diffusivity_m2ps: float = param(0.016, 'm^2/s', 'thermal diffusivity η')
    heating_rate_Kps: float = param(1503.44, 'K/s', 'reaction heating coefficient A')
    activation_temperature_K: float = param(558.49, 'K', 'Arrhenius activation temperature γ')
    cooling_coefficient_per_K: float = param(4.8372e-5, '1/K', 'cooling coefficient C_c')
    fuel_burn_rate_ps: float = param(1.3, '1/s', 'fuel consumption coefficient C_s')
    wind_mps: tuple[float, ...] = param((0.0, 0.0), 'm/s', 'uniform wind v_f (east, north)')
    wind_field_file: str = param(
        '', '', 'optional .npy of shape (2, ny, nx): per-cell wind (east, north) in m/s, '
                'path relative to the scenario file; replaces wind_mps')
    ignition_x_m: tuple[float, ...] = param((-0.3, -0.1, 0.5), 'm', 'x of each ignition centre')
    ignition_y_m: tuple[float, ...] = param((0.4, 0.0, -0.4), 'm', 'y of each ignition centre')
    ignition_radius_m: float = param(0.15, 'm', 'radius of each ignition disc')
    ignition_temperature_K: float = param(1200.0, 'K', 'temperature inside an ignition disc')
    clearing_x_m: tuple[float, ...] = param((), 'm', 'x of each cleared (fuel-free) disc, e.g. '
                                            'the ground around the charging station')
    clearing_y_m: tuple[float, ...] = param((), 'm', 'y of each cleared disc')
    clearing_radius_m: tuple[float, ...] = param((), 'm', 'radius of each cleared disc')
    spray_sigma_m: float = param(0.3, 'm', 'spray kernel width σ_s')
    spray_cooling_K: float = param(
        4800.0, 'K', 'κ_w: cooling rate at the kernel centre per unit flow rate (K/s per 1/s)')

    def __post_init__(self) -> None:
        s = 'fire.'
        require_positive(s + 'ambient_temperature_K', self.ambient_temperature_K)
        require_non_negative(s + 'diffusivity_m2ps', self.diffusivity_m2ps)
        require_non_negative(s + 'heating_rate_Kps', self.heating_rate_Kps)
        require_positive(s + 'activation_temperature_K', self.activation_temperature_K)
        require_non_negative(s + 'cooling_coefficient_per_K', self.cooling_coefficient_per_K)
        require_positive(s + 'fuel_burn_rate_ps', self.fuel_burn_rate_ps)
        require_length(s + 'wind_mps', self.wind_mps, 2)
        if len(self.ignition_x_m) != len(self.ignition_y_m):
            raise ParameterError(
                f'{s}ignition_x_m and {s}ignition_y_m must have the same length, got '
                f'{len(self.ignition_x_m)} and {len(self.ignition_y_m)}')
        require_positive(s + 'ignition_radius_m', self.ignition_radius_m)
        if not len(self.clearing_x_m) == len(self.clearing_y_m) == len(self.clearing_radius_m):
            raise ParameterError(
                f'{s}clearing_x_m, {s}clearing_y_m and {s}clearing_radius_m must have the same '
                f'length, got {len(self.clearing_x_m)}, {len(self.clearing_y_m)} and '
                f'{len(self.clearing_radius_m)}')
        for k, r in enumerate(self.clearing_radius_m):
            require_positive(f'{s}clearing_radius_m[{k}]', r)
        if self.ignition_temperature_K <= self.ambient_temperature_K:
            raise ParameterError(
                f'{s}ignition_temperature_K must be above fire.ambient_temperature_K '
                f'({self.ambient_temperature_K}), got {self.ignition_temperature_K}')
        require_positive(s + 'spray_sigma_m', self.spray_sigma_m)
        require_non_negative(s + 'spray_cooling_K', self.spray_cooling_K)

    def check_within(self, grid: Grid) -> None:
        """Refuse ignition centres outside the domain, naming the offending entry."""
        for k, (x, y) in enumerate(zip(self.ignition_x_m, self.ignition_y_m)):
            if not grid.contains(x, y):
                x_min, x_max, y_min, y_max = grid.bounds
                raise ParameterError(
                    f'fire.ignition_x_m[{k}], fire.ignition_y_m[{k}] = ({x}, {y}) is outside '
                    f'the domain x in [{x_min}, {x_max}], y in [{y_min}, {y_max}]')


@dataclasses.dataclass(frozen=True)
class WindField:
    """Wind v_f [m/s; map frame, east and north], uniform (scalars) or per cell (ny, nx) arrays."""

    east_mps: float | np.ndarray
    north_mps: float | np.ndarray

    @classmethod
    def uniform(cls, east_mps: float, north_mps: float) -> WindField:
        return cls(float(east_mps), float(north_mps))

    @classmethod
    def from_array(cls, field: np.ndarray, grid: Grid, name: str = 'wind field') -> WindField:
        """A per-cell field from an array of shape (2, ny, nx); refuses bad shapes and NaN."""
        field = np.asarray(field, dtype=float)
        if field.shape != (2, *grid.shape):
            raise ParameterError(
                f'{name} must have shape (2, {grid.ny}, {grid.nx}), got {field.shape}')
        if not np.all(np.isfinite(field)):
            raise ParameterError(f'{name} contains non-finite values')
        return cls(field[0].copy(), field[1].copy())

    @property
    def max_speed_sum_mps(self) -> float:
        """max over cells of |v_x| + |v_y|, the advective part of the stability limit."""
        return float(np.max(np.abs(self.east_mps) + np.abs(self.north_mps)))


def spray_cooling_rate(grid: Grid, sprays: np.ndarray, sigma_m: float,
                       kappa_K: float) -> tuple[tuple[slice, slice], np.ndarray] | None:
    """The water term's rate −u_s = κ_w Σ_i f_i K(r, x_i) [K/s] on the cells it touches.

    K is cut to 0 where |x − x_i| or |y − y_i| exceeds ``SPRAY_CUTOFF_SIGMAS`` σ_s, so water
    lands nowhere else. The Gaussian is separable, K = k_y ⊗ k_x, so the team's whole rate is
    one matrix product, (f k_y)ᵀ k_x, over the bounding box of the sprays' squares.

    Parameters
    ----------
    sprays : ndarray, shape (n, 3)
        Rows (x_m, y_m, flow_ps) with flow > 0.

    Returns
    -------
    (rows, cols), rate
        The box (clipped to the grid) and the rate on it; None when no water lands on the grid.
    """
    reach = SPRAY_CUTOFF_SIGMAS * sigma_m
    x, y, flow = sprays[:, 0], sprays[:, 1], sprays[:, 2]
    # The box: cells whose centre lies within reach of some spray along each axis.
    rows = slice(int(np.searchsorted(grid.y_centres, y.min() - reach, 'left')),
                 int(np.searchsorted(grid.y_centres, y.max() + reach, 'right')))
    cols = slice(int(np.searchsorted(grid.x_centres, x.min() - reach, 'left')),
                 int(np.searchsorted(grid.x_centres, x.max() + reach, 'right')))
    if rows.start >= rows.stop or cols.start >= cols.stop:
        return None
    dx = grid.x_centres[cols][None, :] - x[:, None]          # (n, box columns)
    dy = grid.y_centres[rows][None, :] - y[:, None]          # (n, box rows)
    kx = np.exp(-0.5 * (dx / sigma_m) ** 2)
    ky = np.exp(-0.5 * (dy / sigma_m) ** 2)
    kx[np.abs(dx) > reach] = 0.0
    ky[np.abs(dy) > reach] = 0.0
    rate = (ky * (kappa_K * flow)[:, None]).T @ kx
    return (rows, cols), rate


class FireField:
    """Temperature and fuel on a grid, advanced in time by the PDE above.

    Parameters
    ----------
    grid : Grid
        Geometry of the field.
    params : FireParams
        PDE coefficients, ignitions and spray.
    wind : WindField, optional
        Overrides ``params.wind_mps`` (e.g. a per-cell field loaded from a file).

    Attributes
    ----------
    temperature : ndarray, shape (ny, nx)
        T [K] (a fresh array per read).
    excess_K : ndarray, shape (ny, nx)
        T − T_a [K], the state the scheme advances in place. Working on the excess keeps
        ambient cells exactly at 0 and every update a sum of non-negative terms, so T ≥ T_a
        holds exactly, not only up to rounding.
    fuel : ndarray, shape (ny, nx)
        S, remaining fuel fraction in [0, 1].
    time_s : float
        Simulated time [s] since ignition.
    """

    def __init__(self, grid: Grid, params: FireParams, wind: WindField | None = None) -> None:
        params.check_within(grid)
        self.grid = grid
        self.params = params
        self.wind = wind if wind is not None else WindField.uniform(*params.wind_mps)
        ny, nx = grid.shape
        self._padded = np.empty((ny + 2, nx + 2))
        self.excess_K = self._padded[1:-1, 1:-1]
        self.excess_K[...] = 0.0
        self.fuel = np.ones(grid.shape)
        for x, y, r in zip(params.clearing_x_m, params.clearing_y_m, params.clearing_radius_m):
            # Cleared ground: no fuel (area-weighted at the rim); heat still diffuses in.
            self.fuel *= 1.0 - grid.disc_coverage(x, y, r)
        self.time_s = 0.0
        self._new = np.empty(grid.shape)
        self._work = np.empty(grid.shape)
        self._weights_cache: dict[float, tuple] = {}
        # Largest sub-step for which the explicit transport update stays monotone and damped.
        rate = (4.0 * params.diffusivity_m2ps / grid.cell_m ** 2
                + self.wind.max_speed_sum_mps / grid.cell_m)
        self.max_substep_s = TRANSPORT_WEIGHT_LIMIT / rate if rate > 0 else math.inf
        for x, y in zip(params.ignition_x_m, params.ignition_y_m):
            self.ignite(x, y, params.ignition_radius_m, params.ignition_temperature_K)

    @property
    def temperature(self) -> np.ndarray:
        """T [K], shape (ny, nx)."""
        return self.excess_K + self.params.ambient_temperature_K

    def set_temperature(self, temperature: np.ndarray) -> None:
        """Replace T (e.g. a test's initial condition); values below T_a are refused."""
        excess = np.asarray(temperature, dtype=float) - self.params.ambient_temperature_K
        if excess.shape != self.grid.shape or not np.all(np.isfinite(excess)):
            raise ValueError(f'temperature must be finite with shape {self.grid.shape}')
        if np.any(excess < 0):
            raise ValueError('temperature must not be below fire.ambient_temperature_K')
        self.excess_K[...] = excess

    def ignite(self, x: float, y: float, radius_m: float, temperature_K: float) -> None:
        """Raise the cells in a disc to ``temperature_K`` (area-weighted at the disc's rim)."""
        coverage = self.grid.disc_coverage(x, y, radius_m)
        target = coverage * (temperature_K - self.params.ambient_temperature_K)
        np.maximum(self.excess_K, target, out=self.excess_K)

    def substeps(self, dt_s: float) -> int:
        """Number of sub-steps used to advance by ``dt_s``."""
        return max(1, math.ceil(dt_s / self.max_substep_s - 1e-12))

    def advance(self, dt_s: float, sprays: Sequence[tuple[float, float, float]] |
                np.ndarray = ()) -> None:
        """Advance the field by ``dt_s`` seconds.

        Parameters
        ----------
        dt_s : float
            Step [s], finite and positive; any size (the step is sub-divided as needed).
        sprays : sequence of (x_m, y_m, flow_ps)
            Each drone's TRUE position [m; map frame] and flow rate f_i ≥ 0 [1/s], held
            constant over the step. Positions outside the domain spray only what lands inside.
        """
        if not (math.isfinite(dt_s) and dt_s > 0):
            raise ValueError(f'dt_s must be finite and > 0, got {dt_s!r}')
        water = self._water_rate(sprays)
        n = self.substeps(dt_s)
        h = dt_s / n
        for _ in range(n):
            self._transport(h)
            self._react_and_cool(h)
            if water is not None:
                self._apply_water(*water, h)
        self.time_s += dt_s

    # -- parts of one sub-step -------------------------------------------------------------

    def _water_rate(self, sprays) -> tuple[tuple[slice, slice], np.ndarray] | None:
        """Validate the sprays and return the water's cooling rate where it lands."""
        sprays = np.asarray(sprays, dtype=float).reshape(-1, 3) if len(sprays) else \
            np.empty((0, 3))
        bad = ~np.all(np.isfinite(sprays), axis=1) | (sprays[:, 2] < 0)
        if bad.any():
            k = int(np.argmax(bad))
            raise ValueError(f'sprays[{k}] must be finite with flow >= 0, got '
                             f'{tuple(sprays[k])!r}')
        sprays = sprays[sprays[:, 2] > 0]
        if len(sprays) == 0 or self.params.spray_cooling_K == 0:
            return None
        return spray_cooling_rate(self.grid, sprays, self.params.spray_sigma_m,
                                  self.params.spray_cooling_K)

    def _transport_weights(self, h: float) -> tuple:
        """Weights (centre, west, east, south, north) of the explicit transport update."""
        cached = self._weights_cache.get(h)
        if cached is not None:
            return cached
        d = self.grid.cell_m
        c = self.params.diffusivity_m2ps * h / d ** 2
        vx, vy = self.wind.east_mps, self.wind.north_mps
        # Upwind: wind blowing east (vx > 0) carries the west neighbour's value in.
        west = c + np.maximum(vx, 0.0) * h / d
        east = c - np.minimum(vx, 0.0) * h / d
        south = c + np.maximum(vy, 0.0) * h / d
        north = c - np.minimum(vy, 0.0) * h / d
        centre = 1.0 - (west + east + south + north)
        weights = (centre, west, east, south, north)
        self._weights_cache[h] = weights
        return weights

    def _transport(self, h: float) -> None:
        if self.max_substep_s == math.inf:
            return
        p = self._padded
        p[0, 1:-1] = p[1, 1:-1]          # zero-flux: ghosts copy the boundary
        p[-1, 1:-1] = p[-2, 1:-1]
        p[1:-1, 0] = p[1:-1, 1]
        p[1:-1, -1] = p[1:-1, -2]       # (the corners are never read)
        centre, west, east, south, north = self._transport_weights(h)
        new, work = self._new, self._work
        np.multiply(p[1:-1, 1:-1], centre, out=new)
        for neighbour, weight in ((p[1:-1, :-2], west), (p[1:-1, 2:], east),
                                  (p[:-2, 1:-1], south), (p[2:, 1:-1], north)):
            np.multiply(neighbour, weight, out=work)
            new += work
        self.excess_K[...] = new

    def _react_and_cool(self, h: float) -> None:
        prm = self.params
        t, s, work = self.excess_K, self.fuel, self._work
        if prm.heating_rate_Kps > 0:
            # r(T) = exp(−γ / (T − T_a)); exactly 0 at ambient (underflow), never NaN.
            np.maximum(t, _MIN_EXCESS_K, out=work)
            np.divide(-prm.activation_temperature_K, work, out=work)
            np.exp(work, out=work)
            # fuel change over the sub-step, −S (1 − exp(−C_s r h)) ≤ 0, exact for frozen r.
            work *= -prm.fuel_burn_rate_ps * h
            np.expm1(work, out=work)
            work *= s
            s += work
            # heat released: A / C_s kelvin per unit of fuel burned.
            work *= -prm.heating_rate_Kps / prm.fuel_burn_rate_ps
            t += work
        decay = prm.heating_rate_Kps * prm.cooling_coefficient_per_K
        if decay > 0:
            t *= math.exp(-decay * h)

    def _apply_water(self, window: tuple[slice, slice], rate: np.ndarray, h: float) -> None:
        # Water removes heat at κ_w f K(r, x) K/s, but never below ambient.
        patch = self.excess_K[window]
        patch -= np.minimum(rate * h, patch)
