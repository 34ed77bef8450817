"""Whether a drone's way home is closed, as its controller node learns it from its planner.

Over DDS the planner node says what each plan gave on ``planner_diagnostics`` (its
``uavI/charger_planner`` status, value ``status``: ``ok``, ``no_path``, ``start_unsafe``, …),
only when it plans. The controller takes the newest of those as its drone's plan status
(``DroneState.plan_status``: ``no_path`` closes the way home, ``ok`` opens it) while it is
younger than ``timeout_s``: the planner tries again at least every
``planner.replan_period_s`` (2 s by default), so an older word is one that a planner which
stopped planning left behind, and a drone must not wait on it.
"""

from __future__ import annotations

import math
from typing import Iterable

from uav_density_controller.layers import on_pad
from uav_density_controller.params import ChargerParams

# Older than this a planner's no_path is taken as unknown [s]: its replan period and more.
DEFAULT_PLAN_STATUS_TIMEOUT_S = 3.0


class HomeStatus:
    """The newest plan status of one drone's planner, and when it came."""

    def __init__(self, drone: int, timeout_s: float = DEFAULT_PLAN_STATUS_TIMEOUT_S) -> None:
        if not timeout_s > 0.0:
            raise ValueError(f'plan status timeout must be > 0 s, got {timeout_s}')
        self.name = f'uav{drone}/charger_planner'
        self.timeout_s = timeout_s
        self.status = ''
        self.heard_s = -math.inf

    def take(self, now_s: float, statuses: Iterable[tuple[str, int, str, dict]]) -> None:
        """Read one diagnostics message's statuses (``messages.diagnostics_values``)."""
        for name, _, _, values in statuses:
            if name == self.name and values.get('status'):
                self.status, self.heard_s = str(values['status']), now_s

    def current(self, now_s: float) -> str:
        """The planner's newest plan status while fresh, else '' (unknown)."""
        return self.status if now_s - self.heard_s <= self.timeout_s else ''


def landed_outside(charger: ChargerParams, xy, altitude_m: float, docked: bool) -> bool:
    """A pose on the ground outside C of a drone not docked: one waiting there
    (``DroneState.landed``); over DDS its altitude is all a teammate sees of it."""
    return (not docked and on_pad(altitude_m)
            and not charger.contains(float(xy[0]), float(xy[1])))
