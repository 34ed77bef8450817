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
    unit = params.target_scale / span
    # NaN (unknown) cells stay NaN through the arithmetic and fail every comparison, so the
    # final selection sets them to 0 without a separate clean-up pass. The boost is a
    # product with the mask of D rather than a selection: fewer passes over the cells.
    heat = np.clip(temperature - ambient_K, 0.0, span)
    heat *= (temperature <= thresholds.unsafe_K) * (params.deploy_boost * unit) + unit
    heat *= certainty
    rho = np.where(temperature >= thresholds.deploy_low_K, heat, 0.0)
    if not np.isfinite(rho).all():         # a non-finite certainty: also unknown
        rho = np.nan_to_num(rho, nan=0.0, posinf=0.0, neginf=0.0)
    return rho
