"""The mission monitor: starts a DDS mission when every node is up, records it, writes its summary.

It is the referee of the built-in simulator: it reads the world-only topics (``true_pose``)
beside what the drones publish, and samples the team once per fire step, on
``/fire/diagnostics``, into the same timelines as the batch simulator
(``firefleet.simulate``), so ``firefleet mission`` writes the same summary keys as
``firefleet simulate``.

1. waiting: until the fire and every drone's vehicle, controller and planner have been heard
   from (or ``ready_timeout_s`` passed: the summary lists who was missing), the world holds;
2. it publishes ``/mission/start`` (latched) and records;
3. at ``duration_s`` of mission time it writes ``summary_path`` and exits. Stopped early
   (SIGINT/SIGTERM), it writes what it has, marked ``interrupted``.

It trusts no message: a controller's diagnostic must carry a finite step and a finite command
within the speed and flow limits, a fire step a time that moves forward and not ahead of the
clock; anything else is counted (``diagnostics_refused``) and ignored. If the fire falls
silent for ``FIRE_SILENT_S`` it samples on its own clock (fire figures NaN), so a mission
whose fire node died still ends and says so (``fire_silent_steps``). Beside the timelines of
the batch simulator it records, per step and drone, the teammates each controller counts as
cooperating neighbours, its step count, and (MAVLink backend) its bridge's link and phase and
its autopilot's true mode: what ``firefleet faults`` reads to say what a fault did.

Parameters: every scenario section; ``team_size``, ``controller`` (decentralized |
centralized), ``duration_s``, ``summary_path``, ``ready_timeout_s``, ``exit_when_done``,
``ground_station`` (wait for ``/ground_station/ready`` too).
"""

from __future__ import annotations

import json
import math
import statistics
import time
from pathlib import Path

import numpy as np
import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Header

from fire_env import messages as msg
from fire_env.regions import unsafe_region
from fire_env.ros_inputs import Inputs
from fire_env.ros_node import (NODE_OPTIONS, FleetNode, read_param, read_sections, read_team_size,
                             run_node)
from firefleet.scenario import SECTIONS, Scenario
from firefleet.simulate import (UNSOLVED, FireTimeline, TeamTimeline, _team_safety,
                                _team_summary,
                                airborne_collisions_3d, record_field_waits,
                                record_forced_landings)
from uav_density_controller.densities import Region
from uav_density_controller.energy import VehicleEnergy
from uav_density_controller.home_status import HomeStatus, landed_outside

CONTROLLERS = ('decentralized', 'centralized')
# How long the monitor, done, waits for the ground station to record the last step [s].
STATION_GRACE_S = 5.0
# The fire node is taken for silent after this long without a step [s]: longer than a
# busy machine stalls it (1 s was seen with the fault injector and a test run beside).
FIRE_SILENT_S = 3.0


class MissionMonitor(FleetNode):
    """Gate, record and summarise one mission."""

    def __init__(self, **kwargs) -> None:
        super().__init__('mission_monitor', **NODE_OPTIONS, **kwargs)
        s = read_sections(self, SECTIONS)
        self.scenario = sc = Scenario(run=s['run'], grid_params=s['grid'], fire=s['fire'],
                                      regions=s['regions'], controller=s['controller'],
                                      energy=s['energy'], charger=s['charger'],
                                      sensing=s['sensing'], planner=s['planner'],
                                      team=s['team'])
        self.grid = sc.grid
        self.n = read_team_size(self, sc.team.size)
        self.mode = read_param(self, 'controller', 'decentralized', str,
                               lambda v: v in CONTROLLERS, ' or '.join(CONTROLLERS))
        self.duration = read_param(self, 'duration_s', sc.run.duration_s, float,
                                   lambda v: math.isfinite(v) and v > 0, 'a number > 0')
        self.summary_path = read_param(self, 'summary_path', '', str)
        self.ready_timeout = read_param(self, 'ready_timeout_s', 60.0, float,
                                        lambda v: v > 0, 'a number > 0')
        # The process ends with the mission (the launcher stops the rest then).
        self.exit_when_done = read_param(self, 'exit_when_done', True, bool)
        # Wait for the ground station too, so that its recording holds the whole mission.
        self.wait_for_ground_station = read_param(self, 'ground_station', False, bool)
        self.ground_station_ready = False
        n = self.n
        self.true_pos = np.full((n, 2), np.nan)
        self.measured = np.full((n, 2), np.nan)
        self.altitude = np.zeros(n)
        self.battery = np.full(n, np.nan)
        self.docked = [False] * n
        self.grounded = [False] * n        # down outside C by the battery failsafe
        self.water = np.full(n, np.nan)
        self.returning = [False] * n
        self.waiting = [False] * n          # its controller waits on the ground, way home shut
        self.heard = {key: [False] * n for key in ('vehicle', 'controller', 'planner')}
        self.temperature: np.ndarray | None = None
        self.fire_heard = False
        self.started_at: float | None = None
        self.created = time.monotonic()
        self.fire = FireTimeline()
        self.team = TeamTimeline(charge_visits=[0] * n)
        self.calls: list[tuple[int, int, dict]] = []    # (drone, step, figures) since a sample
        self.latency_ms: list[list[float]] = [[] for _ in range(n)]
        self.step_count = [0] * n
        self.before: list[VehicleEnergy] | None = None
        self.done = False
        self.not_ready: list[str] = []
        c = sc.controller
        self.max_speed, self.max_flow = c.max_speed_mps, c.max_flow_ps
        self.refused = [0] * n                      # controller diagnostics not trusted
        self.in_a_steps = [0] * n                   # steps each drone spent inside A
        self.in_a_series: list[list[int]] = []      # per step, the drones inside A
        self.fire_refused = 0
        self.neighbour_ids: list[list[int]] = [[] for _ in range(n)]
        # Teammates each drone keeps where it last saw them (their pose stopped).
        self.lost_ids: list[list[int]] = [[] for _ in range(n)]
        self.vehicle_state: list[dict] = [{} for _ in range(n)]
        self.neighbour_series: list[list[list[int]]] = []
        self.lost_series: list[list[list[int]]] = []
        self.steps_series: list[list[int]] = []
        self.vehicle_series: list[list[dict]] = []
        # Per step and drone, what a failed case is traced from afterwards (an energy
        # violation that struck once in ~40 runs left nothing to say where the drone flew):
        # its true position, its controller's last h_E and whether it was flying home.
        self.energy_barrier = [math.nan] * n
        self.position_series: list[list[list[float]]] = []
        self.energy_barrier_series: list[list[float]] = []
        self.returning_series: list[list[bool]] = []
        # ... and its planner's newest result ('ok', 'no_path', 'start_unsafe', ...; '' before
        # the first), read as the controllers read it: a path kept because no new one could
        # be planned shows here (its freshness is theirs to judge, not the record's).
        self.plan_status = [HomeStatus(i + 1) for i in range(n)]
        self.planner_series: list[list[str]] = []
        self.last_fire_t = -math.inf                # the fire's last step [s]
        # Node clock when the last fire step was taken (the start, before the first): the
        # fire's silence and its steps' pace are both measured from it.
        self.last_fire_clock = -math.inf
        self.last_sample_t = -math.inf              # the timeline's last time [s]
        self.fire_late = 0                          # steps behind own-clock samples
        self.fire_silent_steps = 0

        self.inputs = inp = Inputs(self)
        for i in range(n):
            ns = f'/uav{i + 1}'
            inp.watch_drone(i, ns, self.grid)
            inp.records(f'planner{i}', DiagnosticArray, f'{ns}/planner_diagnostics',
                        msg.RECORD_QOS)
            inp.records(f'diagnostics{i}', DiagnosticArray, f'{ns}/diagnostics', msg.RECORD_QOS)
        inp.temperature('temperature', self.grid)
        inp.subscribe('ground_station', Header, '/ground_station/ready',
                      lambda m: (msg.seconds(m.stamp), True), msg.LATCHED_QOS)
        inp.subscribe('station_recorded', Header, '/ground_station/recorded',
                      lambda m: (msg.seconds(m.stamp), msg.seconds(m.stamp)), msg.LATCHED_QOS)
        self.finished_at: float | None = None
        # The fire's step is the monitor's clock: its callback takes every other input.
        self.create_subscription(DiagnosticArray, '/fire/diagnostics', self._on_fire,
                                 msg.RECORD_QOS)
        self.pub_start = self.create_publisher(Header, '/mission/start', msg.LATCHED_QOS)
        self.create_timer(0.1, self._check_ready)
        self.create_timer(sc.run.dt_s, self._watch_fire)

    # -- inputs ---------------------------------------------------------------------------------

    def refresh(self) -> None:
        """Take the newest of every input (and every controller diagnostic since the last)."""
        inp, now = self.inputs, self.inputs.now_s()
        for i in range(self.n):
            true = inp.get(f'true_pose{i}', now)
            if true is not None:
                self.true_pos[i], self.altitude[i] = true.value
                self.heard['vehicle'][i] = True
            pose = inp.get(f'pose{i}', now)
            if pose is not None:
                self.measured[i] = pose.value[0]
            battery = inp.get(f'battery{i}', now)
            if battery is not None:
                self.battery[i], self.docked[i], self.grounded[i] = battery.value
            water = inp.get(f'water{i}', now)
            if water is not None:
                self.water[i] = water.value
            if inp.get(f'path{i}', now) is not None:
                self.heard['planner'][i] = True
            for m in inp.take(f'diagnostics{i}'):
                self._on_diag(i, m)
            for m in inp.take(f'planner{i}'):
                self.plan_status[i].take(now, msg.diagnostics_values(m)[1])
        temperature = inp.get('temperature', now)
        if temperature is not None:
            self.temperature = temperature.value
        if inp.get('ground_station', now) is not None:
            self.ground_station_ready = True

    def _on_diag(self, i: int, m: DiagnosticArray) -> None:
        _, statuses = msg.diagnostics_values(m)
        if not statuses:
            self.refused[i] += 1
            return
        for name, _level, text, values in statuses:
            if name in (f'uav{i + 1}/bridge', f'uav{i + 1}/px4'):
                self._on_vehicle_status(i, name.split('/')[1], values)
                continue
            if name != f'uav{i + 1}/controller':
                self.refused[i] += 1
                continue
            reason = msg.controller_step_problem(values, self.max_speed, self.max_flow, self.n)
            if reason:
                self.refused[i] += 1
                self.get_logger().warning(f'uav{i + 1}/controller diagnostic ignored: '
                                          f'{reason}', throttle_duration_sec=5.0)
                continue
            self.heard['controller'][i] = True
            self.neighbour_ids[i] = _ids(values.get('neighbour_ids', ''))
            self.lost_ids[i] = _ids(values.get('lost_ids', ''))
            self.returning[i] = values.get('returning') == 'True'
            self.waiting[i] = values.get('status') == 'waiting'
            self.energy_barrier[i] = msg.diagnostic_number(values, 'energy_value')
            if self.started_at is None:
                continue
            step = msg.diagnostic_number(values, 'step')
            step = int(step) if math.isfinite(step) else 0
            self.calls.append((i, step, values))
            latency = msg.diagnostic_number(values, 'latency_ms')
            if math.isfinite(latency):
                self.latency_ms[i].append(latency)
            # A control step reports its time; the watchdog's hover (no pose) does not, and
            # is no step of the controller's rate.
            if 'step_ms' in values:
                self.step_count[i] += 1

    def _on_vehicle_status(self, i: int, source: str, values: dict[str, str]) -> None:
        state = self.vehicle_state[i]
        if source == 'bridge':
            state.update({'link_up': values.get('link_up') == 'True',
                          'phase': values.get('phase', ''),
                          'bridge_mode': values.get('mode', '')})
        else:                          # the autopilot's own (true) mode
            state['mode'] = values.get('mode', '')

    # -- gate -----------------------------------------------------------------------------------

    def missing(self) -> list[str]:
        out = [] if self.fire_heard and self.temperature is not None else ['fire_env']
        for key, flags in self.heard.items():
            out += [f'uav{i + 1}/{key}' for i, ok in enumerate(flags) if not ok]
        if self.wait_for_ground_station and not self.ground_station_ready:
            out.append('ground_station')
        return out

    def _check_ready(self) -> None:
        if self.started_at is not None:
            return
        self.refresh()
        missing = self.missing()
        waited = time.monotonic() - self.created
        if missing and waited < self.ready_timeout:
            return
        if missing:
            self.not_ready = missing
            self.get_logger().warning(f'starting without: {", ".join(missing)}')
        self.started_at = self.last_fire_clock = self.now_s()
        self.get_logger().info(f'every node is up after {waited:.1f} s: mission start')
        self.pub_start.publish(msg.header(self.started_at))
        if self.summary_path:
            # Tells the launcher the mission runs (it samples each node's CPU from here, and
            # times the fault plan from the stamp): written whole, then renamed into place,
            # so the launcher never reads a half-written stamp.
            flag = Path(self.summary_path + '.started')
            tmp = flag.with_name(flag.name + '.part')
            tmp.write_text(f'{self.started_at!r}\n')
            tmp.replace(flag)

    # -- recording ------------------------------------------------------------------------------

    def vehicles(self) -> list[VehicleEnergy]:
        # Waiting on the ground outside C: its controller says so, and its true pose is
        # there (a drone on the ground before its take-off is not waiting).
        charger = self.scenario.charger
        return [VehicleEnergy(float(e), float(w), bool(d), bool(g),
                              landed=wait and not g and bool(np.isfinite(xy).all())
                              and landed_outside(charger, xy, float(z), bool(d)))
                for e, w, d, g, wait, xy, z in zip(self.battery, self.water, self.docked,
                                                   self.grounded, self.waiting, self.true_pos,
                                                   self.altitude)]

    def _on_fire(self, m: DiagnosticArray) -> None:
        self.fire_heard = True
        if self.started_at is None or self.done:
            return
        self.refresh()
        if self.temperature is None:
            return
        _, statuses = msg.diagnostics_values(m)
        values = statuses[0][3] if statuses else {}
        if values.get('started') != 'True':
            return
        t = msg.diagnostic_number(values, 'time_s')
        problem = msg.fire_step_problem(t, self.last_fire_t, self.now_s() - self.last_fire_clock)
        if problem:
            self.fire_refused += 1
            self.get_logger().warning(f'fire step ignored: {problem}',
                                      throttle_duration_sec=5.0)
            return
        self.last_fire_t, self.last_fire_clock = t, self.now_s()
        if t <= self.last_sample_t:
            # Behind the samples taken on the own clock while the fire was silent: the
            # timeline does not go back.
            self.fire_late += 1
            return
        self.sample(t, msg.diagnostic_number(values, 'fire_area_m2'),
                    msg.diagnostic_number(values, 'burned_fraction'))

    def _watch_fire(self) -> None:
        """No fire step for FIRE_SILENT_S: sample on the own clock (fire figures NaN)."""
        if self.started_at is None or self.done \
                or self.now_s() - self.last_fire_clock < FIRE_SILENT_S:
            return
        t = self.now_s() - self.started_at
        if t <= self.last_sample_t:
            return
        if self.fire_silent_steps == 0:
            self.get_logger().warning(f'no fire step for {FIRE_SILENT_S:g} s: sampling on '
                                      f'the own clock')
        self.fire_silent_steps += 1
        self.refresh()
        self.sample(t, math.nan, math.nan)

    def sample(self, t: float, fire_area_m2: float, burned_fraction: float) -> None:
        self.last_sample_t = t
        self.fire.time_s.append(round(t, 9))
        self.fire.fire_area_m2.append(fire_area_m2)
        self.fire.burned_fraction.append(burned_fraction)
        self.record_team()
        self.neighbour_series.append([list(ids) for ids in self.neighbour_ids])
        self.lost_series.append([list(ids) for ids in self.lost_ids])
        self.steps_series.append(list(self.step_count))
        self.position_series.append([[round(float(c), 4) for c in xy] for xy in self.true_pos])
        self.energy_barrier_series.append([round(float(h), 5) for h in self.energy_barrier])
        self.returning_series.append(list(self.returning))
        self.planner_series.append([status.status[:32] for status in self.plan_status])
        if any(self.vehicle_state):
            self.vehicle_series.append([dict(v) for v in self.vehicle_state])
        if t >= self.duration - 1e-9:
            self.finish(interrupted=False)

    def record_team(self) -> None:
        sc, team = self.scenario, self.team
        region = Region.whole(self.grid)
        unsafe = unsafe_region(self.temperature, sc.regions)
        vehicles = self.vehicles()
        positions = np.where(np.isfinite(self.true_pos), self.true_pos, 1e6)
        team.battery.append([round(float(e), 6) for e in self.battery])
        team.water.append([round(float(w), 6) for w in self.water])
        team.h_true.append(_team_safety(region, unsafe, positions, sc))
        measured = np.where(np.isfinite(self.measured), self.measured, 1e6)
        team.h_measured.append(_team_safety(region, unsafe, measured, sc))
        calls = self.calls
        self.calls = []
        step_ms = [msg.diagnostic_number(v, 'step_ms') for _, _, v in calls]
        if self.mode == 'centralized':      # one team call per step, seen by every drone
            step_ms = [msg.diagnostic_number(v, 'step_ms') for i, _, v in calls if i == 0]
        step_ms = [s for s in step_ms if math.isfinite(s)]
        team.call_ms.extend(step_ms)
        team.controller_ms.append(statistics.median(step_ms) if step_ms else 0.0)
        on_ground = [v.docked or v.grounded or v.landed for v in vehicles]
        pairs = airborne_collisions_3d(positions, self.altitude, on_ground, sc)
        team.collisions += bool(pairs)
        for i, j, gap in pairs:
            self.get_logger().warning(
                f't={self.fire.time_s[-1]:.2f} s: uav{i + 1} and uav{j + 1} {gap:.2f} m apart '
                f'at ({positions[i][0]:.2f}, {positions[i][1]:.2f}, {self.altitude[i]:.2f}) and '
                f'({positions[j][0]:.2f}, {positions[j][1]:.2f}, {self.altitude[j]:.2f}); '
                f'flying home: {self.returning[i]}, {self.returning[j]}')
        in_unsafe = [self.grid.contains(*p) and bool(unsafe[self.grid.index_of(*p)])
                     for p in positions]
        # In A in the air; a grounded drone the fire reaches is its landing's ``engulfed_s``.
        inside = [flag and not g for flag, g in zip(in_unsafe, self.grounded)]
        team.a_entries += any(inside)
        for i, flag in enumerate(inside):
            self.in_a_steps[i] += flag
        self.in_a_series.append([i + 1 for i, flag in enumerate(inside) if flag])
        self.count_calls(calls)
        if self.before is not None:
            record_forced_landings(team, self.fire.time_s[-1], positions, self.before,
                                   vehicles, in_unsafe)
            record_field_waits(team, self.fire.time_s[-1], sc.run.dt_s, positions,
                               self.before, vehicles, in_unsafe)
            for i, (old, new) in enumerate(zip(self.before, vehicles)):
                if new.docked and not old.docked and old.energy < sc.energy.dock_energy:
                    team.charge_visits[i] += 1
                if not new.docked and math.isfinite(old.water) and math.isfinite(new.water):
                    team.water_used += max(0.0, old.water - new.water)
        self.before = vehicles

    def count_calls(self, calls: list[tuple[int, int, dict]]) -> None:
        """Solved and relaxed controller calls (per drone; per team step centralized)."""
        team = self.team
        if self.mode == 'centralized':
            steps: dict[int, set[str]] = {}
            for _, step, values in calls:
                if values.get('status') in UNSOLVED:
                    continue
                relaxed = {r for r in values.get('relaxed', '').split(',') if r}
                steps.setdefault(step, set()).update(relaxed)
            groups = list(steps.values())
        else:
            groups = [{r for r in v.get('relaxed', '').split(',') if r} for _, _, v in calls
                      if v.get('status') not in UNSOLVED]
        for relaxed in groups:
            team.solved += 1
            if relaxed:
                team.gave_way['total'] += 1
                for name in relaxed:
                    team.gave_way[name] = team.gave_way.get(name, 0) + 1

    # -- the end --------------------------------------------------------------------------------

    def summary(self, interrupted: bool) -> dict:
        sc = self.scenario
        out = {'scenario': sc.run.name, 'scenario_file': sc.source, 'controller': self.mode,
               'drones': self.n, 'seed': sc.run.seed, 'backend': 'ros2',
               'duration_s': self.fire.time_s[-1] if self.fire.time_s else 0.0,
               'dt_s': sc.run.dt_s, 'interrupted': interrupted, 'not_ready': self.not_ready}
        if self.fire.time_s:
            out.update(self.fire.summary())
            out.update(_team_summary(self.team, sc))
        elapsed = (self.now_s() - self.started_at
                   if self.started_at is not None else 0.0)
        latencies = [v for per in self.latency_ms for v in per]
        out['dds'] = {
            'wall_time_s': elapsed,
            'controller_rate_hz': [c / elapsed if elapsed > 0 else 0.0
                                   for c in self.step_count],
            'latency_ms_median': statistics.median(latencies) if latencies else None,
            'latency_ms_p95': float(np.percentile(latencies, 95)) if latencies else None,
        }
        out['a_entries_by_drone'] = list(self.in_a_steps)
        out['diagnostics_refused'] = list(self.refused)
        out['fire_steps_refused'] = self.fire_refused
        out['fire_silent_steps'] = self.fire_silent_steps
        out['fire_steps_late'] = self.fire_late
        out['series'] = {'time_s': self.fire.time_s, 'fire_area_m2': self.fire.fire_area_m2,
                         'burned_fraction': self.fire.burned_fraction,
                         'battery': self.team.battery, 'water': self.team.water,
                         'h_true': self.team.h_true, 'h_measured': self.team.h_measured,
                         'controller_ms': self.team.controller_ms,
                         'neighbours': self.neighbour_series, 'lost': self.lost_series,
                         'controller_steps': self.steps_series,
                         'in_a': self.in_a_series,
                         'true_position_m': self.position_series,
                         'energy_barrier': self.energy_barrier_series,
                         'returning': self.returning_series,
                         'planner_status': self.planner_series}
        if self.vehicle_series:
            out['series']['vehicle'] = self.vehicle_series
        return out

    def finish(self, interrupted: bool) -> None:
        if self.done:
            return
        self.done = True
        if self.summary_path:
            path = Path(self.summary_path)
            path.parent.mkdir(parents=True, exist_ok=True)
            tmp = path.with_suffix(path.suffix + '.part')
            tmp.write_text(json.dumps(finite(self.summary(interrupted)), indent=1,
                                      allow_nan=False))
            tmp.replace(path)
        self.get_logger().info('mission recorded' + (' (interrupted)' if interrupted else ''))
        if not interrupted and self.exit_when_done:
            if self.wait_for_ground_station:
                # The launcher stops every node when the monitor exits: first let the ground
                # station record the mission's last step.
                self.finished_at = time.monotonic()
                self.create_timer(0.05, self._exit_after_station)
            else:
                rclpy.try_shutdown(context=self.context)

    def _exit_after_station(self) -> None:
        recorded = self.inputs.get('station_recorded', self.inputs.now_s())
        last = self.fire.time_s[-1] if self.fire.time_s else 0.0
        if (recorded is not None and recorded.value >= last - 1e-6) \
                or time.monotonic() - self.finished_at > STATION_GRACE_S:
            rclpy.try_shutdown(context=self.context)

    def close(self) -> None:
        """Stopped by a signal: keep what was recorded."""
        self.finish(interrupted=True)


def _ids(text: str) -> list[int]:
    return [int(s) for s in text.split(',') if s.isdigit()]


def finite(value):
    """The summary as plain JSON: numpy scalars as numbers, NaN and inf as null."""
    if isinstance(value, dict):
        return {k: finite(v) for k, v in value.items()}
    if isinstance(value, (list, tuple)):
        return [finite(v) for v in value]
    if isinstance(value, (np.floating, np.integer)):
        value = value.item()
    if isinstance(value, float) and not math.isfinite(value):
        return None
    return value


def main(args: list[str] | None = None) -> int:
    return run_node(MissionMonitor, 'Mission monitor: start gate, recording and summary of a '
                    'DDS mission.', args)


if __name__ == '__main__':
    raise SystemExit(main())
