"""In-process batch simulation of a scenario: the paper's Algorithm 1, no DDS in the loop.

``simulate`` runs the fire alone (``controller='none'``, the paper's no-drone baseline) or a
team under the decentralized, centralized or clustered controller (``firefleet.team.TeamRun``), and
returns the run's summary with its time series (SPEC §2.11):

========================  ====================================================================
key                       meaning
========================  ====================================================================
extinction_time_s         first t > 0 with A_f = 0 (None if the fire outlives the run)
peak_fire_area_m2         max A_f, and ``peak_time_s`` when
burned_fraction           ∫(1 − S) / |Ω| at the end
min_battery               lowest true battery of any drone at any step
energy_violations         steps with some E_i < E_min
charge_visits             per drone: landings in C with the battery below ``dock_energy``
forced_landings           landings by the vehicles' battery failsafe (E ≤ E_em outside C):
                          drone (1-based), time, true position, battery, and
                          ``engulfed_s``, when A first covered the grounded drone (None: never)
field_waits               landings outside C to wait, the way home closed
                          (``energy.wait_when_cut_off``): drone, time, true position, battery,
                          ``waited_s`` on the ground (to the run's end if it never left), and
                          ``engulfed_s``, when A first covered it there (None: never)
safety_min_h_true         min over steps of h = ε − ∫_A ρ² at the TRUE positions (team)
safety_min_h_measured     the same at the positions the controllers were given
safety_violations         steps with h < 0 on the true positions (``..._measured``: on the
                          positions the controllers were given)
a_entries                 steps with some airborne drone's TRUE position inside A (physical
                          intrusion; a grounded drone the fire reaches is ``engulfed_s``)
collisions                steps with two airborne drones closer than ``PHYSICAL_SIZE_M``
                          in 3-D (true positions and altitudes: ``airborne_collisions_3d``)
water_used                tank fractions sprayed, summed over the team
infeasible_steps          controller steps where a constraint gave way: total, share, and by
                          constraint (energy, safety, collision); ``solved_steps`` counts the
                          steps on which a program was solved (not docked or hovering)
controller_ms_median/p95  wall time per controller call (per drone decentralized, per team
                          centralized)
planner_plans             plans to C the drones' planners made (``planner_ms_median``: wall
                          time per plan; ``planner_s_total``: of all of them together)
planner_timeouts          plans a search of which the wall-clock cap stopped short of its
                          iterations (``planner.max_plan_time_s``): a run with none is the
                          same on any machine
========================  ====================================================================
"""

from __future__ import annotations

import dataclasses
import math
import statistics
import time
from typing import Any, Callable, Sequence

import numpy as np

from fire_env.fire_model import FireField
from fire_env.regions import burned_fraction, fire_area_m2, unsafe_region
from firefleet.scenario import Scenario
from uav_density_controller.coefficients import safety_value
from uav_density_controller.densities import Region

CONTROLLERS = ('none', 'decentralized', 'centralized', 'clustered')
# Controller statuses of steps that solved no program.
UNSOLVED = ('docked', 'hover', 'grounded', 'waiting')
# Tip-to-tip size of a quadcopter (the paper's experiment): closer than this is a collision.
PHYSICAL_SIZE_M = 0.5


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
        # Steps without a fire reading (a silent fire node over DDS) are NaN: skipped.
        known = [k for k, a in enumerate(self.fire_area_m2) if math.isfinite(a)] or [0]
        peak_index = max(known, key=self.fire_area_m2.__getitem__)
        burned = [b for b in self.burned_fraction if math.isfinite(b)]
        return {
            'extinction_time_s': extinction,
            'peak_fire_area_m2': self.fire_area_m2[peak_index],
            'peak_time_s': self.time_s[peak_index],
            'burned_fraction': burned[-1] if burned else math.nan,
        }


@dataclasses.dataclass
class TeamTimeline:
    """The team's metrics, once per step."""

    battery: list[list[float]] = dataclasses.field(default_factory=list)
    water: list[list[float]] = dataclasses.field(default_factory=list)
    h_true: list[float] = dataclasses.field(default_factory=list)
    h_measured: list[float] = dataclasses.field(default_factory=list)
    controller_ms: list[float] = dataclasses.field(default_factory=list)
    call_ms: list[float] = dataclasses.field(default_factory=list)
    collisions: int = 0
    a_entries: int = 0
    solved: int = 0
    gave_way: dict[str, int] = dataclasses.field(
        default_factory=lambda: {'total': 0, 'energy': 0, 'safety': 0, 'collision': 0})
    charge_visits: list[int] = dataclasses.field(default_factory=list)
    forced_landings: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    field_waits: list[dict[str, Any]] = dataclasses.field(default_factory=list)
    water_used: float = 0.0


def _team_safety(region: Region, unsafe: np.ndarray, positions: np.ndarray,
                 scenario: Scenario) -> float:
    c = scenario.controller
    return safety_value(region, unsafe, positions, c.sigma_localization_m, c.safety_epsilon)


def airborne_collisions_3d(positions: np.ndarray, altitudes: np.ndarray, docked: list[bool],
                           scenario: Scenario) -> list[tuple[int, int, float]]:
    """Pairs (i, j, gap) of airborne drones (neither docked nor over C) closer than the
    physical size in 3-D, at their true positions and altitudes (the flight layers are what
    the altitudes make them: a drone climbing to the transit layer meets both)."""
    # In floats: up to 45 pairs a step, where numpy's per-call cost would be most of it.
    xy, z = np.asarray(positions, dtype=float).tolist(), np.asarray(altitudes).tolist()
    up = [i for i, (x, y) in enumerate(xy) if not docked[i]
          and not scenario.charger.contains(x, y)]
    pairs = []
    for a, i in enumerate(up):
        for j in up[a + 1:]:
            gap = math.hypot(xy[i][0] - xy[j][0], xy[i][1] - xy[j][1], z[i] - z[j])
            if gap < PHYSICAL_SIZE_M:
                pairs.append((i, j, gap))
    return pairs


def _percentile(values: list[float], q: float) -> float | None:
    return float(np.percentile(values, q)) if values else None


# Called after the initial state and after every step with (fire, team run or None for a
# fire-only run, A_f, team h on the true positions (nan without a team), each controller
# call's wall time [s] or None): what firefleet.record_run records.
StepObserver = Callable[[FireField, Any, float, float, Sequence[float] | None], None]


def simulate(scenario: Scenario, controller: str = 'none', drones: int | None = None,
             seed: int | None = None, duration_s: float | None = None,
             observers: Sequence[StepObserver] = ()) -> dict[str, Any]:
    """Run a scenario and return its summary with the time series.

    Parameters
    ----------
    scenario : Scenario
        The validated scenario.
    controller : str
        One of ``CONTROLLERS``.
    drones : int, optional
        Team size (default ``team.size``); ignored for ``none``.
    seed : int, optional
        Seeds the localisation and motion noise (default ``run.seed``).
    duration_s : float, optional
        Overrides ``run.duration_s``.
    observers : sequence of StepObserver
        Each sees every step (recordings, snapshots); they do not change the run.
    """
    if controller not in CONTROLLERS:
        raise ValueError(f'controller {controller!r} is not available; choose from '
                         f'{", ".join(CONTROLLERS)}')
    duration = scenario.run.duration_s if duration_s is None else duration_s
    if not (math.isfinite(duration) and duration > 0):
        raise ValueError(f'duration_s must be finite and > 0, got {duration!r}')
    n = scenario.team.size if drones is None else drones
    if controller != 'none' and n < 1:
        raise ValueError(f'a team needs at least one drone, got {n}')
    seed = scenario.run.seed if seed is None else seed
    if seed < 0:
        raise ValueError(f'seed must be >= 0, got {seed}')
    dt = scenario.run.dt_s
    steps = int(math.floor(duration / dt + 1e-9))
    started = time.perf_counter()
    if controller == 'none':
        field = FireField(scenario.grid, scenario.fire, scenario.wind())
        timeline = FireTimeline()
        timeline.record(field, scenario)
        _notify(observers, field, None, timeline, None, None)
        for _ in range(steps):
            field.advance(dt)
            timeline.record(field, scenario)
            _notify(observers, field, None, timeline, None, None)
        team, n = None, 0
    else:
        from firefleet.team import TeamRun
        run = TeamRun(scenario, n, controller, seed=seed)
        timeline, team = FireTimeline(), TeamTimeline(charge_visits=[0] * n)
        timeline.record(run.fire, scenario)
        _record_team(team, run, scenario, None)
        _notify(observers, run.fire, run, timeline, team, None)
        for _ in range(steps):
            before = [v for v in run.vehicles]
            call_s = run.step()
            timeline.record(run.fire, scenario)
            _record_team(team, run, scenario, call_s, before)
            _notify(observers, run.fire, run, timeline, team, call_s)
    wall = time.perf_counter() - started
    summary = {
        'scenario': scenario.run.name,
        'scenario_file': scenario.source,
        'controller': controller,
        'drones': n,
        'seed': seed,
        'duration_s': steps * dt,
        'dt_s': dt,
        **timeline.summary(),
        'wall_time_s': wall,
    }
    series = {'time_s': timeline.time_s, 'fire_area_m2': timeline.fire_area_m2,
              'burned_fraction': timeline.burned_fraction}
    if team is not None:
        summary.update(_team_summary(team, scenario))
        plans = run.plan_times
        summary.update({'planner_plans': len(plans),
                        'planner_ms_median': statistics.median(plans) * 1e3 if plans else None,
                        'planner_s_total': float(sum(plans)),
                        'planner_timeouts': run.plan_timeouts})
        series.update({'battery': team.battery, 'water': team.water, 'h_true': team.h_true,
                       'h_measured': team.h_measured, 'controller_ms': team.controller_ms})
    summary['series'] = series
    return summary


def _notify(observers: Sequence[StepObserver], field: FireField, run,
            timeline: FireTimeline, team: 'TeamTimeline | None',
            call_s: list[float] | None) -> None:
    h_true = team.h_true[-1] if team is not None else math.nan
    for observer in observers:
        observer(field, run, timeline.fire_area_m2[-1], h_true, call_s)


def _record_team(team: TeamTimeline, run, scenario: Scenario, call_s: list[float] | None,
                 before: list | None = None) -> None:
    region = Region.whole(scenario.grid)
    unsafe = unsafe_region(run.fire.temperature, scenario.regions)
    team.battery.append([round(v.energy, 6) for v in run.vehicles])
    team.water.append([round(v.water, 6) for v in run.vehicles])
    team.h_true.append(_team_safety(region, unsafe, run.position, scenario))
    if call_s is None:            # the initial state
        team.h_measured.append(team.h_true[-1])
        team.controller_ms.append(0.0)
        return
    team.h_measured.append(_team_safety(region, unsafe, run.measured, scenario))
    team.call_ms.extend(t * 1e3 for t in call_s)
    team.controller_ms.append(float(np.median(call_s)) * 1e3 if call_s else 0.0)
    on_ground = [v.docked or v.grounded or v.landed for v in run.vehicles]
    team.collisions += bool(airborne_collisions_3d(run.position, run.altitude, on_ground,
                                                   scenario))
    in_unsafe = [scenario.grid.contains(*p) and bool(unsafe[scenario.grid.index_of(*p)])
                 for p in run.position]
    team.a_entries += any(inside and not v.grounded
                          for inside, v in zip(in_unsafe, run.vehicles))
    record_forced_landings(team, run.time_s, run.position, before, run.vehicles, in_unsafe)
    record_field_waits(team, run.time_s, scenario.run.dt_s, run.position, before, run.vehicles,
                       in_unsafe)
    calls = run.last_team if run.mode == 'centralized' else run.last
    for result in calls:
        if result is None or getattr(result, 'status', 'ok') in UNSOLVED:
            continue
        team.solved += 1
        if result.relaxed:
            team.gave_way['total'] += 1
            for name in result.relaxed:
                team.gave_way[name] += 1
    for i, (old, new) in enumerate(zip(before, run.vehicles)):
        if new.docked and not old.docked and old.energy < scenario.energy.dock_energy:
            team.charge_visits[i] += 1
        team.water_used += max(0.0, old.water - new.water) if not new.docked else 0.0


def record_forced_landings(team: TeamTimeline, time_s: float, positions: np.ndarray,
                           before: Sequence, after: Sequence, in_unsafe: Sequence[bool]
                           ) -> None:
    """Note each drone the battery failsafe grounded in the step from ``before`` to
    ``after`` (VehicleEnergy per drone), and when A reaches a grounded drone."""
    for i, (old, new) in enumerate(zip(before, after)):
        if new.grounded and not old.grounded:
            team.forced_landings.append(_landing(i, time_s, positions[i], new.energy))
    for landing in team.forced_landings:
        if landing['engulfed_s'] is None and in_unsafe[landing['drone'] - 1]:
            landing['engulfed_s'] = round(time_s, 9)


def _landing(i: int, time_s: float, position: np.ndarray, energy: float,
             **more: float) -> dict[str, Any]:
    """A landing outside C as the summaries list it (``engulfed_s`` None until A covers it)."""
    return {'drone': i + 1, 'time_s': round(time_s, 9),
            'position_m': [round(float(v), 4) for v in position],
            'battery': round(energy, 6), **more, 'engulfed_s': None}


def record_field_waits(team: TeamTimeline, time_s: float, dt: float, positions: np.ndarray,
                       before: Sequence, after: Sequence, in_unsafe: Sequence[bool]) -> None:
    """Note each drone that landed outside C to wait in the step from ``before`` to
    ``after`` (VehicleEnergy per drone), the time the waiting ones spend down, and when A
    reaches one on the ground."""
    for i, (old, new) in enumerate(zip(before, after)):
        if not new.landed:
            continue
        wait = next((w for w in reversed(team.field_waits) if w['drone'] == i + 1), None)
        if wait is None or not old.landed:
            wait = _landing(i, time_s, positions[i], new.energy, waited_s=0.0)
            team.field_waits.append(wait)
        else:
            wait['waited_s'] = round(wait['waited_s'] + dt, 9)
        if in_unsafe[i] and wait['engulfed_s'] is None:
            wait['engulfed_s'] = round(time_s, 9)


def _team_summary(team: TeamTimeline, scenario: Scenario) -> dict[str, Any]:
    battery = np.array(team.battery, dtype=float)
    # Over DDS the monitor has no battery of a drone until its first message (NaN): the
    # lowest is that of the batteries heard, not NaN (the fault report lost link-cut's).
    heard = battery[np.isfinite(battery)]
    e_min = scenario.energy.min_energy
    h_true = np.array(team.h_true)
    solved = max(team.solved, 1)
    return {
        'min_battery': float(heard.min()) if heard.size else None,
        'energy_violations': int(np.count_nonzero((battery < e_min).any(axis=1))),
        'charge_visits': list(team.charge_visits),
        'forced_landings': list(team.forced_landings),
        'field_waits': list(team.field_waits),
        'safety_min_h_true': float(h_true.min()),
        'safety_min_h_measured': float(min(team.h_measured)),
        'safety_violations': int(np.count_nonzero(h_true < 0.0)),
        'safety_violations_measured': int(np.count_nonzero(np.array(team.h_measured) < 0.0)),
        'a_entries': team.a_entries,
        'collisions': team.collisions,
        'water_used': round(team.water_used, 6),
        'infeasible_steps': {**team.gave_way, 'share': team.gave_way['total'] / solved},
        'solved_steps': team.solved,
        'controller_ms_median': (statistics.median(team.call_ms) if team.call_ms else None),
        'controller_ms_p95': _percentile(team.call_ms, 95),
    }
