"""A drone's position estimate from noisy fixes: the job a flight controller's EKF does.

The paper's Algorithm 1 hands the controller a fresh fix x̂ ~ N(x, σ_l² I) every step. Fed
raw, the barriers see the drone jump by σ_l (0.15 m) from one step to the next: a drone
riding the edge of the safe set 0.3 m from A finds h_s at −1 to −3 after a 2σ fix towards
A, which no speed can repair in one step (docs/controller.md has the measured shares). A
real vehicle reports a filtered estimate. This is the per-axis Kalman filter of a random walk
driven by the known command::

    predict:  x̃ ← x̃ + u dt,        P ← P + 2 D_m dt
    update:   K = P / (P + σ_l²),   x̃ ← x̃ + K (x̂ − x̃),   P ← (1 − K) P

With the defaults (σ_l = 0.15 m, D_m = 0.001 m²/s, dt = 0.05 s) its steady-state standard
deviation is about 0.04 m. The controllers keep σ_l as the width of the densities, so the
belief they guard is wider than the estimate's error.
"""

from __future__ import annotations

import numpy as np


class PositionFilter:
    """Kalman filters for n drones' positions (independent axes, one variance per drone)."""

    def __init__(self, n: int, fix_sigma_m: float, diffusion_m2ps: float) -> None:
        if n < 1 or not fix_sigma_m > 0 or not diffusion_m2ps >= 0:
            raise ValueError(f'bad filter parameters: n={n}, sigma={fix_sigma_m}, '
                             f'diffusion={diffusion_m2ps}')
        self.fix_var = fix_sigma_m ** 2
        self.diffusion = diffusion_m2ps
        self.estimate: np.ndarray | None = None
        self.variance = np.full(n, self.fix_var)

    def update(self, fixes: np.ndarray, commanded: np.ndarray, dt_s: float) -> np.ndarray:
        """The new estimates (n, 2) from this step's fixes and the last commanded velocities.

        A non-finite fix is skipped (the prediction stands); the first fix is taken as is.
        """
        fixes = np.asarray(fixes, dtype=float)
        if self.estimate is None:
            self.estimate = fixes.copy()
            return self.estimate.copy()
        predicted = self.estimate + np.asarray(commanded, dtype=float) * dt_s
        variance = self.variance + 2.0 * self.diffusion * dt_s
        gain = variance / (variance + self.fix_var)
        usable = np.isfinite(fixes).all(axis=1)
        innovation = np.where(usable[:, None], fixes - predicted, 0.0)
        self.estimate = predicted + gain[:, None] * innovation
        self.variance = np.where(usable, (1.0 - gain) * variance, variance)
        return self.estimate.copy()
