"""In-process batch simulation of a scenario (no DDS in the loop).

Only the fire runs for now (``controller='none'``, the paper's no-drone baseline); the drone
team and its controllers join this loop in later issues.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

from fire_env.fire_model import FireField
from fire_env.regions import burned_fraction, fire_area_m2
from firefleet.scenario import Scenario

CONTROLLERS = ('none',)


@dataclasses.dataclass
class FireTimeline:
    """Fire metrics sampled once per step (SPEC §2.11)."""

    time_s: list[float] = dataclasses.field(default_factory=list)
    fire_area_m2: list[float] = dataclasses.field(default_factory=list)
    burned_fraction: list[float] = dataclasses.field(default_factory=list)

    def record(self, field: FireField, scenario: Scenario) -> None:
        self.time_s.append(round(field.time_s, 9))
        self.fire_area_m2.append(fire_area_m2(field.temperature, scenario.regions, field.grid))
        self.burned_fraction.append(burned_fraction(field.fuel))

    def summary(self) -> dict[str, Any]:
        """Extinction time (first t > 0 with A_f = 0, None if the fire outlives the run), peak."""
        extinction = next((t for t, a in zip(self.time_s, self.fire_area_m2)
                           if t > 0 and a == 0.0), None)
        peak_index = max(range(len(self.fire_area_m2)), key=self.fire_area_m2.__getitem__)
        return {
            'extinction_time_s': extinction,
            'peak_fire_area_m2': self.fire_area_m2[peak_index],
            'peak_time_s': self.time_s[peak_index],
            'burned_fraction': self.burned_fraction[-1],
        }


def simulate(scenario: Scenario, controller: str = 'none',
             duration_s: float | None = None) -> dict[str, Any]:
    """Run a scenario and return its summary with the time series.

    Parameters
    ----------
    scenario : Scenario
        The validated scenario.
    controller : str
        One of ``CONTROLLERS``.
    duration_s : float, optional
        Overrides ``run.duration_s``.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f'controller {controller!r} is not available; choose from '
                         f'{", ".join(CONTROLLERS)}')
    duration = scenario.run.duration_s if duration_s is None else duration_s
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f'duration_s must be finite and > 0, got {duration!r}')
    dt = scenario.run.dt_s
    steps = int(math.floor(duration / dt + 1e-9))
    field = FireField(scenario.grid, scenario.fire, scenario.wind())
    timeline = FireTimeline()
    timeline.record(field, scenario)
    started = time.perf_counter()
    for _ in range(steps):
        field.advance(dt)
        timeline.record(field, scenario)
    wall = time.perf_counter() - started
    return {
        'scenario': scenario.run.name,
        'scenario_file': scenario.source,
        'controller': controller,
        'drones': 0,
        'duration_s': steps * dt,
        'dt_s': dt,
        **timeline.summary(),
        'wall_time_s': wall,
        'series': {
            'time_s': timeline.time_s,
            'fire_area_m2': timeline.fire_area_m2,
            'burned_fraction': timeline.burned_fraction,
        },
    }
