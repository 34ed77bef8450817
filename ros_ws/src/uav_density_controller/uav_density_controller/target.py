"""The target density ρ_d built from a temperature map (SPEC §2.3, the paper's §4.2).

    ρ_d = κ · clip((T − T_a) / (T_high − T_a), 0, 1) · (1 + β·1_D) · 1{T ≥ T_low} · C

The temperature above ambient, scaled so that the unsafe threshold maps to κ, boosted by
(1 + β) inside the deployment band D, and weighted by the map's certainty C ∈ [0, 1]: a cell
never measured, or measured too long ago, asks for no water (C = 0). The centralized
controller sees the true field, C = 1.

Cells cooler than D (T < T_low) ask for nothing (our addition): they are within a few tens of
kelvin of ambient — burned-out ground cooling down, or the far edge of the heat — and no
threat. With the residual warmth in the target, drones kept working on the ashes long after
the fire was out, bunching where it was warmest, and the collision barriers gave way.
"""

from __future__ import annotations

import numpy as np

from fire_env.regions import RegionThresholds
from uav_density_controller.params import ControllerParams


def target_density(temperature: np.ndarray, certainty: np.ndarray | float,
                   ambient_K: float, thresholds: RegionThresholds,
                   params: ControllerParams) -> np.ndarray:
    """ρ_d on the cells given (any shape); NaN temperatures count as unknown (0)."""
    span = thresholds.unsafe_K - ambient_K
    heat = np.clip((temperature - ambient_K) / span, 0.0, 1.0)
    warm = temperature >= thresholds.deploy_low_K
    band = warm & (temperature <= thresholds.unsafe_K)
    rho = params.target_scale * heat * (1.0 + params.deploy_boost * band) * warm * certainty
    if not np.isfinite(rho).all():
        rho = np.nan_to_num(rho, nan=0.0, posinf=0.0, neginf=0.0)
    return rho
