"""A drone team in the loop with the fire: the paper's Algorithm 1, in process, no DDS.

Per step t_k (SPEC §2.10):

1. each drone's position is measured, x̂_i ~ N(x_i, σ_l² I) (the paper's noise, afresh
   each step), and filtered as the vehicle's autopilot would (``sensing.position_filter``);
2. each drone's planner keeps its path to C (replanning by its policy);
3. each drone senses the cells within d of its TRUE position and fuses its neighbours' own
   scans (one hop, neighbours by measured distance ≤ d);
4. the controllers compute (u_i, f_i) from what each is allowed to know;
5. x_i ← x_i + u_i dt + √(2 D_m dt) ξ; battery, tank, docking and the battery failsafe
   advance (``energy.step_energy``: a grounded drone is out of the team for good; one whose
   controller asks to land, its way home closed, descends and waits on the ground); each drone
   climbs or descends towards its flight layer (``uav_density_controller.layers``) as the
   vehicles over DDS do, so a drone that commits to flying home is between the layers for
   a while, and waits below a teammate in transit;
6. the fire advances with the water landing at the true positions.

The decentralized controllers see only their own map, their neighbours' broadcasts and the
broadcast unsafe region; the centralized one sees the true field; the clustered one
(``uav_density_controller.clustered``) runs one joint program per group of drones in reach of
one another at the fire, on their pooled maps, and the decentralized one elsewhere.
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Sequence

import numpy as np

from fire_env.fire_model import FireField

from fire_env.regions import unsafe_region, unsafe_weight
from fire_env.sensing import scan_disc
from charger_planner.planner import ChargerPlanner
from firefleet.scenario import Scenario
from firefleet.team_start import scenario_start_positions, start_energies
from uav_density_controller.clustered import ClusteredController
from uav_density_controller.controllers import (CentralizedController, DecentralizedController,
                                                DroneState, StepResult)
from uav_density_controller.energy import VehicleEnergy, step_energy, straight_path
from uav_density_controller.layers import (WORKING_ALTITUDE_M, climb_rate, in_transit,
                                           transit_clear)
from uav_density_controller.local_map import LocalMap
from uav_density_controller.localiser import PositionFilter

MODES = ('decentralized', 'centralized', 'clustered')

class TeamRun:
    """One run of a team of ``n`` drones under ``mode`` on ``scenario``.

    Parameters
    ----------
    scenario : Scenario
    n : int
        Team size.
    mode : str
        'decentralized', 'centralized' or 'clustered' (``uav_density_controller.clustered``).
    seed : int
        Seeds the localisation and motion noise.
    start : ndarray (n, 2), optional
        True initial positions (default: the scenario's ``team`` section).
    energy : sequence of float, optional
        Initial batteries (default: the scenario's ``team`` section).
    """

    def __init__(self, scenario: Scenario, n: int, mode: str, seed: int = 0,
                 start: np.ndarray | None = None, energy: Sequence[float] | None = None) -> None:
        if mode not in MODES:
            raise ValueError(f'mode {mode!r} is not one of {", ".join(MODES)}')
        if n < 1:
            raise ValueError(f'a team needs at least one drone, got {n}')
        self.scenario = sc = scenario
        self.grid = sc.grid
        self.mode = mode
        self.n = n
        self.rng = np.random.default_rng(seed)
        self.fire = FireField(self.grid, sc.fire, sc.wind())
        self.time_s = 0.0
        args = (self.grid, sc.regions, sc.fire.ambient_temperature_K, sc.fire.spray_sigma_m,
                sc.controller, sc.energy, sc.charger, sc.sensing)
        if mode == 'decentralized':
            self.controllers = [DecentralizedController(*args, team_size=n) for _ in range(n)]
        elif mode == 'clustered':
            self.clustered = ClusteredController(n, *args)
        else:
            self.team = CentralizedController(n, *args)
        if mode != 'centralized':
            self.maps = [LocalMap(self.grid, sc.sensing.certainty_decay_s) for _ in range(n)]
        unsafe0 = unsafe_region(self.fire.temperature, sc.regions)
        self.position = (np.array(start, dtype=float).reshape(n, 2) if start is not None else
                         scenario_start_positions(sc, n, unsafe0))
        e0 = (start_energies(sc.team, n, sc.energy.initial_energy) if energy is None
              else list(energy))
        self.vehicles = [VehicleEnergy(float(e), 1.0, False) for e in e0]
        self.velocity = np.zeros((n, 2))
        # True altitudes [m]: the vehicles take off into the working layer, as over DDS.
        self.altitude = np.full(n, WORKING_ALTITUDE_M)
        self.paths = [straight_path(sc.charger) for _ in range(n)]
        # Each planner checks the drone's part of the barrier, as its controller keeps it.
        self.planners = [ChargerPlanner.for_controller(self.grid, sc.charger, sc.planner,
                                                       sc.controller, seed,
                                                       mode == 'centralized', n, drone=i)
                         for i in range(n)]
        self.plan_times: list[float] = []
        # Plans a search of which the wall-clock cap stopped (planner.max_plan_time_s).
        self.plan_timeouts = 0
        self.noise_m = sc.controller.sigma_localization_m
        self.diffusion = sc.controller.motion_diffusion_m2ps
        self.filter = (PositionFilter(n, self.noise_m, self.diffusion)
                       if sc.sensing.position_filter else None)
        self.last: list[StepResult] = []
        self.last_team: list = []          # the centralized step's TeamResult
        self.measured = self.position.copy()   # positions the controllers were last given

    @property
    def returning(self) -> list[bool]:
        """Which drones are committed to flying home, as of the last step (in the transit
        layer, or climbing to it: ``altitude``)."""
        if self.mode == 'decentralized':
            return [c.returning for c in self.controllers]
        if self.mode == 'clustered':
            return self.clustered.returning
        return list(self.team.returning)

    def measure(self) -> np.ndarray:
        """Each drone's position as its controller gets it.

        A fix x̂_i ~ N(x_i, σ² I) (the paper's noise, afresh each step), clipped into the
        domain as a real localiser would report it; then, with ``sensing.position_filter``,
        the vehicle's filtered estimate from its fixes and its commands (``localiser``).
        """
        noisy = self.position + self.rng.normal(scale=self.noise_m, size=self.position.shape)
        x_min, x_max, y_min, y_max = self.grid.bounds
        fixes = np.column_stack([np.clip(noisy[:, 0], x_min, x_max),
                                 np.clip(noisy[:, 1], y_min, y_max)])
        if self.filter is None:
            return fixes
        return self.filter.update(fixes, self.velocity, self.scenario.run.dt_s)

    def plan(self, time_s: float, measured: np.ndarray, unsafe: np.ndarray,
             near_of: list[list[int]]) -> None:
        """Keep each drone's path to C (its neighbours, ``near_of`` from
        ``within_detection``, frozen where they are).

        Until a drone's first plan succeeds it uses the straight segment to C's centre.
        """
        for i, planner in enumerate(self.planners):
            if self.vehicles[i].grounded:
                continue
            result = planner.update(time_s, measured[i], unsafe, measured[near_of[i]])
            if result is not None:
                self.plan_times.append(result.plan_time_s)
                self.plan_timeouts += result.timed_out
            if planner.path is not None:
                self.paths[i] = planner.path

    def within_detection(self, measured: np.ndarray) -> list[list[int]]:
        """For each drone, the teammates within the detection radius d of it (measured
        positions), in index order; a grounded drone hears and is heard by no one."""
        gap = measured[:, None, :] - measured[None, :, :]
        near = np.hypot(gap[..., 0], gap[..., 1]) <= self.scenario.sensing.detection_radius_m
        np.fill_diagonal(near, False)
        down = [i for i, v in enumerate(self.vehicles) if v.grounded]
        if down:
            near[down, :] = False
            near[:, down] = False
        # One nonzero for the team and the rows split in Python: a numpy call per drone
        # cost more than the whole test.
        out: list[list[int]] = [[] for _ in range(self.n)]
        for i, j in zip(*(index.tolist() for index in np.nonzero(near))):
            out[i].append(j)
        return out

    def step(self) -> list[float]:
        """Advance one control step; returns each controller call's wall time [s]."""
        sc, dt, t = self.scenario, self.scenario.run.dt_s, self.time_s
        temperature = self.fire.temperature
        # The broadcast no-fly weight χ_A (controllers) and its support (planner).
        unsafe = unsafe_weight(temperature, sc.regions)
        measured = self.measured = self.measure()
        returning = self.returning
        up = [in_transit(z) for z in self.altitude]
        # Whose broadcasts reach whom: the radio's part, not the controllers'.
        near_of = self.within_detection(measured)
        self.plan(t, measured, unsafe > 0.0, near_of)
        # The way home is closed where this step's plan (or the last one) found no path, and
        # open where it found one (the path the controller has is that plan's).
        status = [p.last.status if p.last is not None else '' for p in self.planners]
        states = [DroneState(measured[i], v.water, v.energy, self.velocity[i], v.docked,
                             returning[i], in_transit=up[i], number=i + 1,
                             grounded=v.grounded, plan_status=status[i], landed=v.landed)
                  for i, v in enumerate(self.vehicles)]
        if self.mode == 'centralized':
            started = time.perf_counter()
            team = self.team.step(t, states, temperature, unsafe, self.paths)
            times = [time.perf_counter() - started]
            results = list(team.drones)
            self.last_team = [team]
        else:
            d = sc.sensing.detection_radius_m
            # A teammate as its broadcasts show it: its layer read from its altitude.
            seen = [dataclasses.replace(s, returning=up[j], in_transit=None)
                    for j, s in enumerate(states)]
            for i, m in enumerate(self.maps):
                if not self.vehicles[i].grounded:
                    m.measure(scan_disc(self.grid, temperature, *self.position[i], d, t))
            if self.mode == 'decentralized':
                results, times = [], []
                for i, ctl in enumerate(self.controllers):
                    started = time.perf_counter()
                    for j in near_of[i]:
                        self.maps[i].fuse(self.maps[j].own_scan)
                    results.append(ctl.step(t, states[i], [seen[j] for j in near_of[i]],
                                            self.maps[i], unsafe, self.paths[i]))
                    times.append(time.perf_counter() - started)
            else:
                # Each drone fuses what it hears first (one hop); a group pools its maps.
                for i, near in enumerate(near_of):
                    for j in near:
                        self.maps[i].fuse(self.maps[j].own_scan)
                results, calls = self.clustered.step(t, states, seen, self.maps, unsafe,
                                                     self.paths)
                times = [seconds for _, seconds in calls]
        self.last = results
        velocity = np.array([r.velocity_mps for r in results])
        # The tank gives at most what it holds.
        flows = np.array([min(r.flow_ps, v.water / dt) for r, v in zip(results, self.vehicles)])
        sprays = np.column_stack([self.position, flows])
        # A drone asked to land touches down once its descent has brought it to the ground
        # (``climb``); until then it holds its place within its barriers, on its battery.
        self.vehicles = [step_energy(v, velocity[i], flows[i], dt,
                                     sc.charger.contains(*self.position[i]), sc.energy,
                                     land=results[i].land and self.altitude[i] <= 0.0)
                         for i, v in enumerate(self.vehicles)]
        noise = self.rng.normal(size=self.position.shape) * math.sqrt(2 * self.diffusion * dt)
        # Motion noise is the hover's; a drone on its pad, grounded or waiting on the ground
        # stays where it landed (a controller asks to land with zero velocity: ``hover``).
        noise[[v.docked or v.grounded or v.landed for v in self.vehicles]] = 0.0
        self.position = self.position + velocity * dt + noise
        self.velocity = velocity
        self.altitude = self.climb(measured, up, dt)
        self.fire.advance(dt, sprays)
        self.time_s = self.fire.time_s
        return times

    def climb(self, measured: np.ndarray, up: list[bool], dt: float) -> np.ndarray:
        """Altitudes after one step: each drone towards its layer (``layers.climb_rate``),
        climbing to the transit layer only where no teammate there is within d_c; 0 on a
        pad or waiting on the ground; a drone asked to land (``StepResult.land``) descends at
        the climb limit. As the vehicles over DDS (``px4_bridge.sim_vehicle``)."""
        radius = self.scenario.controller.collision_radius_m
        returning = self.returning
        altitude = self.altitude.copy()
        for i, vehicle in enumerate(self.vehicles):
            if vehicle.docked or vehicle.grounded or vehicle.landed:
                altitude[i] = 0.0
                continue
            clear = transit_clear(measured[i], [(measured[j], up[j]) for j in range(self.n)
                                                if j != i], radius)
            rate = climb_rate(float(altitude[i]), returning[i], clear,
                              land=bool(self.last) and self.last[i].land)
            altitude[i] = max(0.0, altitude[i] + rate * dt)
        return altitude
