"""The temperature sets of the paper and the fire metrics built on them.

=================  =============================  =================================
paper              here                           meaning
=================  =============================  =================================
T_low, T_high      ``deploy_low_K``, ``unsafe_K``  deployment band D = {T_low ≤ T ≤ T_high}
A                  ``unsafe``                      no-fly region {T ≥ T_high}
χ_A (ours)         ``unsafe_weight``               graded no-fly weight, 1 on A, ramping
                                                   up over ``unsafe_ramp_K`` below T_high
T_ignite           ``ignite_K``                    active fire F = {T ≥ T_ignite}
A_f                ``fire_area_m2``                |F|
=================  =============================  =================================

D is the fire's edge, where water is wanted; A is the burning core the drones must avoid;
F is the metric's notion of "burning". The default thresholds and why they fit the default
fire are in docs/fire_model.md.

The controllers' safety barrier integrates ρ² against χ_A ≥ 1_A rather than against 1_A
(docs/controller.md): as the front advances, a cell's weight grows with its temperature
instead of jumping from 0 to 1 when it crosses T_high, so the barrier changes smoothly in
time, and keeping ∫ χ_A ρ² ≤ ε keeps ∫_A ρ² ≤ ε.
"""

from __future__ import annotations

import dataclasses

import numpy as np
from scipy import ndimage

from fire_env.grid import Grid
from fire_env.params import ParameterError, param, require_positive, require_range


@dataclasses.dataclass(frozen=True)
class RegionThresholds:
    """Scenario section ``regions``: the temperature thresholds of D, A and F."""

    deploy_low_K: float = param(330.0, 'K', 'T_low: lower edge of the deployment band D')
    unsafe_K: float = param(600.0, 'K', 'T_high: upper edge of D; A = {T >= T_high}')
    ignite_K: float = param(475.0, 'K', 'T_ignite: F = {T >= T_ignite} (fire-area metric)')
    unsafe_ramp_K: float = param(25.0, 'K', 'the no-fly weight rises from 0 at '
                                 'T_high - ramp to 1 at T_high (0: the plain mask of A)')

    def __post_init__(self) -> None:
        for name in ('deploy_low_K', 'unsafe_K', 'ignite_K'):
            require_positive(f'regions.{name}', getattr(self, name))
        if not self.deploy_low_K < self.unsafe_K:
            raise ParameterError(
                f'regions.deploy_low_K ({self.deploy_low_K}) must be below regions.unsafe_K '
                f'({self.unsafe_K})')
        require_range('regions.unsafe_ramp_K', self.unsafe_ramp_K, 0.0,
                      self.unsafe_K - self.deploy_low_K)

    def check_above_ambient(self, ambient_K: float) -> None:
        for name in ('deploy_low_K', 'ignite_K'):
            if getattr(self, name) <= ambient_K:
                raise ParameterError(
                    f'regions.{name} ({getattr(self, name)}) must be above '
                    f'fire.ambient_temperature_K ({ambient_K})')


def deployment_band(temperature: np.ndarray, thr: RegionThresholds) -> np.ndarray:
    """Boolean mask of D = {T_low ≤ T ≤ T_high}."""
    return (temperature >= thr.deploy_low_K) & (temperature <= thr.unsafe_K)


def unsafe_region(temperature: np.ndarray, thr: RegionThresholds) -> np.ndarray:
    """Boolean mask of A = {T ≥ T_high}."""
    return temperature >= thr.unsafe_K


def unsafe_weight(temperature: np.ndarray, thr: RegionThresholds) -> np.ndarray:
    """χ_A ∈ [0, 1]: 1 on A, rising linearly from 0 at T_high − ramp (float array)."""
    if thr.unsafe_ramp_K == 0.0:
        return (temperature >= thr.unsafe_K).astype(float)
    return np.clip((temperature - (thr.unsafe_K - thr.unsafe_ramp_K)) / thr.unsafe_ramp_K,
                   0.0, 1.0)


def separated(unsafe: np.ndarray, grid: Grid, points: np.ndarray,
              goal: tuple[float, float]) -> list[bool]:
    """For each of ``points`` (n, 2), whether the mask ``unsafe`` (A) separates it from
    ``goal``: the two lie in different 4-connected components of the cells outside A (a
    point in A or outside the domain, or a goal in A, counts as separated)."""
    free, _ = ndimage.label(~np.asarray(unsafe, dtype=bool))
    home = free[grid.index_of(*goal)] if grid.contains(*goal) else 0
    out = []
    for x, y in np.asarray(points, dtype=float).reshape(-1, 2).tolist():
        out.append(home == 0 or not grid.contains(x, y) or free[grid.index_of(x, y)] != home)
    return out


def active_fire(temperature: np.ndarray, thr: RegionThresholds) -> np.ndarray:
    """Boolean mask of F = {T ≥ T_ignite}."""
    return temperature >= thr.ignite_K


def fire_area_m2(temperature: np.ndarray, thr: RegionThresholds, grid: Grid) -> float:
    """A_f = |F| [m²]."""
    return float(np.count_nonzero(temperature >= thr.ignite_K)) * grid.cell_area_m2


def burned_fraction(fuel: np.ndarray) -> float:
    """Fraction of the domain's fuel consumed, ∫(1 − S) dr / |Ω|, in [0, 1]."""
    return float(1.0 - fuel.mean())
