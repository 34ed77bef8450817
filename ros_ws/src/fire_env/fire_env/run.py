"""Scenario section ``run``: what every process of a run agrees on (its length and step)."""

from __future__ import annotations

import dataclasses
import math

from fire_env.params import ParameterError, param, require_positive, require_range

# The fire sub-steps itself; this bounds the control/simulation step that callers may ask for.
MAX_DT_S = 1.0


@dataclasses.dataclass(frozen=True)
class RunParams:
    """Scenario section ``run``: name, length and step of a run."""

    name: str = param('unnamed', '', 'scenario name')
    duration_s: float = param(50.0, 's', 'simulated length of a run')
    dt_s: float = param(0.05, 's', 'control and simulation step')
    seed: int = param(0, '', 'seed of the run\'s random numbers')

    def __post_init__(self) -> None:
        require_positive('run.duration_s', self.duration_s)
        require_range('run.dt_s', self.dt_s, 1e-6, MAX_DT_S)
        if self.dt_s > self.duration_s:
            raise ParameterError(
                f'run.dt_s ({self.dt_s}) must not exceed run.duration_s ({self.duration_s})')
        if self.seed < 0:
            raise ParameterError(f'run.seed must be >= 0, got {self.seed}')

    @property
    def steps(self) -> int:
        return int(math.floor(self.duration_s / self.dt_s + 1e-9))
