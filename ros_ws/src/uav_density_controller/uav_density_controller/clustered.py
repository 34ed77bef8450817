"""Clustered coordination: the paper's suggested improvement, tried as a third controller.

The paper closes by suggesting stronger coordination in the main suppression phase while
keeping decentralized behaviour elsewhere. Here, at every step:

* the team is split into groups: the connected components of the detection graph (teammates
  within the detection radius d of each other, chained);
* a group of two or more drones whose pooled map shows active fire (T ≥ T_ignite, still
  certain) is in the suppression phase: it solves ONE joint program, the centralized program
  over the group (``CentralizedController``), on the group's pooled map;
* every other drone runs its own decentralized program (``DecentralizedController``).

The pooled map holds per cell the newest measurement among the group's maps: the members
relay within their group (multi-hop inside it), where the decentralized drones share one hop.
A group of k guards the sum of its members' parts of ε, k ε_i with ε_i of a neighbourhood
of k (``coefficients.drone_epsilon``): ε with ``controller.safety_share`` neighbourhood (the
group is one neighbourhood, chained), ε k / N with team, where the shares add up to the
team's ε; two groups are farther than d apart, where the overlap of their densities,
e^{−d²/(4σ_l²)}, is negligible. Collision pairs are never between groups
for the same reason. What a drone commits to (flying home) is its own and follows it from
program to program.

No ROS here: the batch simulator (``firefleet.team``) runs it as ``clustered``.
"""

from __future__ import annotations

import time
from typing import Sequence

import numpy as np
from scipy.sparse import csr_matrix
from scipy.sparse.csgraph import connected_components

from uav_density_controller.coefficients import drone_epsilon
from uav_density_controller.controllers import (CentralizedController, DecentralizedController,
                                                DroneState, StepResult)
from uav_density_controller.local_map import LocalMap


def detection_groups(positions: np.ndarray, radius_m: float) -> list[list[int]]:
    """The connected components of "within ``radius_m`` of each other", each in index
    order, ordered by their first member."""
    x = np.asarray(positions, dtype=float).reshape(-1, 2)
    gap = x[:, None, :] - x[None, :, :]
    linked = np.hypot(gap[..., 0], gap[..., 1]) <= radius_m
    count, label = connected_components(csr_matrix(linked), directed=False)
    groups = [np.flatnonzero(label == k).tolist() for k in range(count)]
    return sorted(groups, key=lambda g: g[0])


def pooled_map(maps: Sequence[LocalMap], time_s: float) -> tuple[np.ndarray, np.ndarray]:
    """(temperature, certainty) of the group's maps: per cell the newest measurement."""
    stamps = np.stack([m.stamp for m in maps])
    newest = np.argmax(stamps, axis=0)
    temperature = np.take_along_axis(np.stack([m.temperature for m in maps]),
                                     newest[None], axis=0)[0]
    return temperature, maps[0].certainty_of(np.max(stamps, axis=0), time_s)


class ClusteredController:
    """The clustered controller for a team of ``n`` drones (arguments as the programs')."""

    def __init__(self, n: int, grid, thresholds, ambient_K: float, spray_sigma_m: float,
                 controller, energy, charger, sensing) -> None:
        if n < 1:
            raise ValueError(f'a team needs at least one drone, got {n}')
        self.n = n
        self.args = (grid, thresholds, ambient_K, spray_sigma_m, controller, energy, charger,
                     sensing)
        self.controller = controller
        self.ignite_K = thresholds.ignite_K
        self.radius_m = sensing.detection_radius_m
        self.solo = [DecentralizedController(*self.args, team_size=n) for _ in range(n)]
        self._joint: dict[int, CentralizedController] = {}   # one program per group size
        self._previous: tuple[np.ndarray | None, float] = (None, -np.inf)
        self.last_groups: list[list[int]] = []    # the joint groups of the last step

    @property
    def returning(self) -> list[bool]:
        """Which drones are committed to flying home (each drone's own flag)."""
        return [c.returning for c in self.solo]

    def joint(self, k: int) -> CentralizedController:
        """The program of a group of ``k`` (set up on first use, then kept)."""
        if k not in self._joint:
            program = CentralizedController(k, *self.args)
            c = self.controller
            program.safety_epsilon = k * drone_epsilon(c.safety_epsilon, c.safety_share,
                                                       self.n, k)
            self._joint[k] = program
        return self._joint[k]

    def in_suppression(self, temperature: np.ndarray, certainty: np.ndarray) -> bool:
        """Whether a pooled map shows active fire that is still certain."""
        return bool(np.any((temperature >= self.ignite_K) & (certainty > 0.0)))

    def step(self, time_s: float, states: Sequence[DroneState],
             seen: Sequence[DroneState], maps: Sequence[LocalMap], unsafe: np.ndarray,
             paths: Sequence[np.ndarray | None]
             ) -> tuple[list[StepResult], list[tuple[list[int], float]]]:
        """Every drone's command for one step.

        ``states``: each drone as its own controller knows it; ``seen``: as its teammates'
        broadcasts show it; ``maps``: each drone's map (its own scans and its neighbours').
        Returns the results (index order) and, per program call, (its drones, wall time s).
        """
        positions = np.array([s.position_m for s in states], dtype=float).reshape(-1, 2)
        # A drone grounded by its battery failsafe joins no group (its own step says so).
        usable = np.isfinite(positions).all(axis=1) & ~np.array([s.grounded for s in states])
        results: list[StepResult | None] = [None] * self.n
        calls: list[tuple[list[int], float]] = []
        previous = self._previous
        self._previous = (unsafe, time_s)
        self.last_groups = []
        groups = detection_groups(np.where(usable[:, None], positions, 1e9), self.radius_m)
        for group in groups:
            started = time.perf_counter()
            pooled = pooled_map([maps[i] for i in group], time_s) if len(group) > 1 else None
            if pooled is not None and all(usable[group]) and self.in_suppression(*pooled):
                program = self.joint(len(group))
                program.set_previous_weight(*previous)
                # Each drone's memory is its own controller's, whichever program steps it.
                program.returning = [self.solo[i].returning for i in group]
                program.descending = [self.solo[i].descending for i in group]
                team = program.step(time_s, [states[i] for i in group], pooled[0], unsafe,
                                    [paths[i] for i in group], certainty=pooled[1])
                for k, i in enumerate(group):
                    results[i] = team.drones[k]
                    self.solo[i].returning = program.returning[k]
                    self.solo[i].descending = program.descending[k]
                self.last_groups.append(group)
                calls.append((group, time.perf_counter() - started))
                continue
            for i in group:
                started = time.perf_counter()
                ctl = self.solo[i]
                ctl.set_previous_weight(*previous)
                near = [seen[j] for j in group if j != i]
                results[i] = ctl.step(time_s, states[i], near, maps[i], unsafe, paths[i])
                calls.append(([i], time.perf_counter() - started))
        return results, calls
