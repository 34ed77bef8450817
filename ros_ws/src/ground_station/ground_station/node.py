"""The ground-station node: the whole mission, from DDS, to rerun and to PNG maps.

It listens, never commands. Each fire step (``/fire/diagnostics``, the mission's clock) it
takes the newest of every stream — ``/fire/temperature``; per drone ``pose``, ``battery``,
``water``, ``cmd_vel``, ``charge_path``, ``local_map``, ``diagnostics``, and ``true_pose``
where a simulator publishes it — describes the mission as one ``frame.MissionFrame`` and
hands it to ``recorder.Recorder`` (a .rrd file and/or a viewer) and
``snapshots.SnapshotWriter``, exactly as the batch simulator does. If the fire node falls
silent for ``fire_timeout_s`` after it was heard, the station goes on recording the team on
its own clock from the fire's last time. With ``clock: own`` (a field mission, real thermal
cameras, no fire node) it records on its own clock from its start, at the scenario's rate.

The selected drone's local map is rebuilt as that drone builds it (SPEC §2.9): its own
shared measurements, and its teammates' while they are within the detection radius of it.

It publishes one latched ``/ground_station/ready`` once it has recorded its first frame (the
world's waiting state at t = 0): the mission monitor waits for it, so a recording holds the
whole mission. A drone not heard from is drawn nowhere; a bad message is refused by the
codec, counted and logged (``fire_env.ros_inputs``), and the last good value stands. On
SIGINT/SIGTERM the recording is flushed and closed, so the .rrd file is whole.

Parameters: the scenario sections run, grid, fire, regions, controller, charger, sensing;
``team_size``; ``recording_path`` (.rrd, '' for none); ``viewer_url`` (a viewer or proxy,
e.g. rerun+http://127.0.0.1:9876/proxy, '' for none); ``snapshots_dir`` ('' for none) and
``snapshot_times_s`` (default 4 spread over ``duration_s``); ``selected_drone`` (whose local
map is shown, 0 for none); ``clock`` (fire | own); ``fire_timeout_s``.
"""

from __future__ import annotations

import math
import sys

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from std_msgs.msg import Header

from fire_env import messages as msg
from fire_env.fire_model import FireParams
from fire_env.grid import GridParams
from fire_env.params import ParameterError
from fire_env.regions import RegionThresholds, fire_area_m2, unsafe_region
from fire_env.ros_inputs import Inputs
from fire_env.ros_node import (NODE_OPTIONS, FleetNode, read_param, read_sections,
                               read_team_size, run_node)
from fire_env.run import RunParams
from fire_env.sensing import SensingParams
from ground_station.frame import DroneView, LocalMapView, MapScene, MissionFrame
from ground_station.recorder import Recorder, Sinks
from uav_density_controller.coefficients import safety_value
from uav_density_controller.densities import Region
from uav_density_controller.local_map import LocalMap
from uav_density_controller.params import ChargerParams, ControllerParams

SECTIONS = {'run': RunParams, 'grid': GridParams, 'fire': FireParams,
            'regions': RegionThresholds, 'controller': ControllerParams,
            'charger': ChargerParams, 'sensing': SensingParams}
# What the mission time line follows: the fire node's steps (simulated worlds), or the
# station's own clock (no fire node).
CLOCKS = ('fire', 'own')
# A drone's stream older than this is shown as unknown (its last value is not news) [s].
STALE_S = 2.0


def controller_figures(m: DiagnosticArray) -> tuple[float, dict]:
    """(stamp, values) of the controller's status in a drone's diagnostics."""
    stamp, statuses = msg.diagnostics_values(m)
    for name, _level, _text, values in statuses:
        if name.endswith('/controller'):
            return stamp, values
    raise msg.MessageError('diagnostics: no controller status')


class GroundStation(FleetNode):
    """Records a mission of ``team_size`` drones."""

    def __init__(self, **kwargs) -> None:
        super().__init__('ground_station', **NODE_OPTIONS, **kwargs)
        s = read_sections(self, SECTIONS)
        self.grid = s['grid'].grid()
        self.regions, self.controller = s['regions'], s['controller']
        self.sensing, self.dt = s['sensing'], s['run'].dt_s
        self.scene = MapScene.of(self.grid, s['fire'], s['regions'], s['charger'],
                                 s['controller'])
        self.n = n = read_team_size(self)
        self.names = [f'uav{i + 1}' for i in range(n)]
        path = read_param(self, 'recording_path', '', str)
        url = read_param(self, 'viewer_url', '', str)
        snapshots = read_param(self, 'snapshots_dir', '', str)
        duration = read_param(self, 'duration_s', s['run'].duration_s, float,
                              lambda v: math.isfinite(v) and v > 0, 'a number > 0')
        # A double array; ROS cannot declare an empty one, so it exists only when given.
        times = (list(self.get_parameter('snapshot_times_s').value or [])
                 if self.has_parameter('snapshot_times_s') else [])
        selected = read_param(self, 'selected_drone', 1, int, lambda v: 0 <= v <= n,
                              f'an int from 0 (none) to team_size ({n})')
        self.clock = read_param(self, 'clock', 'fire', str, lambda v: v in CLOCKS,
                                ' or '.join(CLOCKS))
        self.fire_timeout = read_param(self, 'fire_timeout_s', 2.0, float,
                                       lambda v: math.isfinite(v) and v > 0, 'a number > 0')
        if not (path or url or snapshots):
            raise ParameterError('recording_path, viewer_url or snapshots_dir must be given: '
                                 'the ground station has nowhere to put the mission')
        try:
            times = [float(t) for t in times] or [duration * k / 3 for k in range(4)]
            sinks = Sinks(path=path or None, connect=url or None) if (path or url) else None
        except (TypeError, ValueError) as exc:
            raise ParameterError(f'recording_path / viewer_url / snapshot_times_s: {exc}') \
                from exc
        self.selected = selected - 1 if selected else None
        selected_name = self.names[self.selected] if self.selected is not None else None
        self.recorder = (Recorder(self.scene, self.names, sinks, selected=selected_name)
                         if sinks is not None else None)
        self.snapshots = None
        if snapshots:
            # pyplot only when pictures are asked for: importing it takes seconds on a busy
            # machine, and the mission waits for the station.
            from ground_station.snapshots import SnapshotWriter
            try:
                self.snapshots = SnapshotWriter(snapshots, times, self.scene, 'mission')
            except ValueError as exc:
                raise ParameterError(f'snapshot_times_s: {exc}') from exc
        self.local = LocalMap(self.grid, self.sensing.certainty_decay_s)
        self.temperature: np.ndarray | None = None
        self.last_fire_s: float | None = None     # node clock of the last fire step
        self.fire_time_s = 0.0
        self.last_time_s = -math.inf          # of the last frame recorded
        self.skipped = 0                      # fire steps not recorded (the station lagged)
        self.started_s = self.now_s()
        self.waiting_logged = False
        self.frames = 0

        self.inputs = inp = Inputs(self)
        for i, name in enumerate(self.names):
            ns = f'/{name}'
            inp.watch_drone(i, ns, self.grid)
            inp.velocity(f'cmd{i}', f'{ns}/cmd_vel')
            inp.scans(f'map{i}', f'{ns}/local_map', self.grid, self.sensing.certainty_decay_s)
            # The newest only (depth 1): a frame shows the last step's figures, and decoding
            # every DiagnosticArray a team of 10 sends was most of a station's work.
            inp.subscribe(f'figures{i}', DiagnosticArray, f'{ns}/diagnostics',
                          controller_figures, msg.STREAM_QOS)
        inp.temperature('temperature', self.grid)
        # The newest fire step only: a station that falls behind (the launcher nices it)
        # skips steps rather than pairing an old field with new poses; ``skipped`` counts
        # them.
        self.create_subscription(DiagnosticArray, '/fire/diagnostics', self._on_fire,
                                 msg.STREAM_QOS)
        self.create_timer(self.dt, self._own_tick)
        self.pub_ready = self.create_publisher(Header, '/ground_station/ready', msg.LATCHED_QOS)
        # The mission time of the last frame recorded (stamp), so that the monitor ends the
        # mission only once the recording holds its end.
        self.pub_recorded = self.create_publisher(Header, '/ground_station/recorded',
                                                  msg.LATCHED_QOS)
        self.ready_sent = False

    # -- clock ---------------------------------------------------------------------------------

    def _on_fire(self, m: DiagnosticArray) -> None:
        if self.clock == 'own':
            return
        try:
            _, statuses = msg.diagnostics_values(m)
        except msg.MessageError as exc:
            self.inputs.reject('/fire/diagnostics', exc)
            return
        values = statuses[0][3] if statuses else {}
        started = values.get('started') == 'True'
        t = msg.diagnostic_number(values, 'time_s')
        now = self.now_s()
        if not started and self.waiting_logged and t == 0.0:
            self.last_fire_s = now
            return            # the world holds at t = 0 until the mission starts
        # The time line never goes back (a restarted fire node starts again from 0) and
        # never runs ahead of the clock (a step claiming 10^12 s would overflow it).
        since = now - (self.last_fire_s if self.last_fire_s is not None else self.started_s)
        last = self.last_time_s if math.isfinite(self.last_time_s) else -math.inf
        problem = msg.fire_step_problem(t, last - 1e-9 if started else -math.inf, since)
        if problem:
            self.inputs.reject('/fire/diagnostics', ValueError(problem))
            return
        self.last_fire_s = now
        if started and math.isfinite(self.last_time_s) and self.fire_time_s > 0.0:
            self.skipped += max(0, round((t - self.fire_time_s) / self.dt) - 1)
        self.fire_time_s = t
        if self.record(t, msg.diagnostic_number(values, 'fire_area_m2')) and not started:
            self.waiting_logged = True

    def _own_tick(self) -> None:
        """The own clock: always with ``clock: own`` (from 0 at the node's start); with the
        fire's clock only once a fire that was heard has fallen silent (from its last time)."""
        now = self.now_s()
        if self.clock == 'own':
            self.record(now - self.started_s, math.nan, own_clock=True)
            return
        if self.last_fire_s is None or now - self.last_fire_s < self.fire_timeout:
            return
        self.record(self.fire_time_s + now - self.last_fire_s, math.nan, own_clock=True)

    # -- one frame -----------------------------------------------------------------------------

    def record(self, time_s: float, area_m2: float, own_clock: bool = False) -> bool:
        """Record the frame at ``time_s``; False while there is nothing to draw it on."""
        frame = self.frame(time_s, area_m2, own_clock)
        if frame is None:
            return False
        if self.recorder is not None:
            self.recorder.log(frame)
        if self.snapshots is not None:
            self.snapshots.offer(frame)
        self.frames += 1
        self.last_time_s = time_s
        self.pub_recorded.publish(msg.header(time_s))
        if not self.ready_sent:
            # Latched: the mission monitor starts the mission once the station records.
            self.ready_sent = True
            self.pub_ready.publish(msg.header(self.now_s()))
        return True

    def frame(self, time_s: float, area_m2: float,
              own_clock: bool = False) -> MissionFrame | None:
        inp, now = self.inputs, self.now_s()
        temperature = inp.get('temperature', now)
        if temperature is not None:
            self.temperature = temperature.value
        if self.temperature is None and not own_clock:
            return None            # the fire's first image is on its way
        # With no fire node at all, the field is unknown (NaN: drawn as nothing).
        field = (self.temperature if self.temperature is not None
                 else np.full(self.grid.shape, np.nan))
        if not math.isfinite(area_m2) and self.temperature is not None:
            area_m2 = fire_area_m2(self.temperature, self.regions, self.grid)
        drones = [self.drone(i, now) for i in range(self.n)]
        self.update_local_map(drones, now, time_s)
        local = (LocalMapView(self.names[self.selected], self.local.temperature.copy(),
                              self.local.certainty(time_s))
                 if self.selected is not None else None)
        return MissionFrame(time_s, field, area_m2, tuple(drones),
                            h_team=self.team_safety(drones, field),
                            team_ms=math.nan, local_map=local)

    def drone(self, i: int, now: float) -> DroneView:
        inp = self.inputs
        figures = inp.get(f'figures{i}', now, STALE_S)
        pose = inp.get(f'pose{i}', now, STALE_S)
        true = inp.get(f'true_pose{i}', now, STALE_S)
        battery = inp.get(f'battery{i}', now, STALE_S)
        water = inp.get(f'water{i}', now, STALE_S)
        cmd = inp.get(f'cmd{i}', now, STALE_S)
        path = inp.get(f'path{i}', now)
        figures = figures.value if figures is not None else {}
        return DroneView(
            name=self.names[i],
            position=pose.value[0] if pose is not None else np.full(2, np.nan),
            battery=battery.value[0] if battery is not None else math.nan,
            water=water.value if water is not None else math.nan,
            velocity=cmd.value if cmd is not None else None,
            path=path.value if path is not None else None,
            docked=bool(battery.value[1]) if battery is not None else False,
            returning=figures.get('returning') == 'True',
            h_s=msg.diagnostic_number(figures, 'safety_value'),
            controller_ms=msg.diagnostic_number(figures, 'step_ms'),
            true_position=true.value[0] if true is not None else None)

    def update_local_map(self, drones: list[DroneView], now: float, time_s: float) -> None:
        """Fuse what the selected drone would fuse; drop the rest unread."""
        k = self.selected
        for j in range(self.n):
            if k is None:
                self.inputs.discard(f'map{j}')
                continue
            near = (j == k or (drones[k].known and drones[j].known
                               and float(np.hypot(*(drones[j].position - drones[k].position)))
                               <= self.sensing.detection_radius_m))
            if not near:
                self.inputs.discard(f'map{j}')
                continue
            for scan in self.inputs.drain(f'map{j}'):
                self.local.fuse(scan)

    def team_safety(self, drones: list[DroneView], field: np.ndarray) -> float:
        """h = ε − ∫_A ρ² over the drones known (true positions where published)."""
        points = [d.true_position if d.true_position is not None else d.position
                  for d in drones if d.known]
        if not points or not np.isfinite(field).all():
            return math.nan
        unsafe = unsafe_region(field, self.regions)
        c = self.controller
        return float(safety_value(Region.whole(self.grid), unsafe, np.array(points),
                                  c.sigma_localization_m, c.safety_epsilon))

    def close(self) -> None:
        """Stopped by a signal or at the end: the recording is flushed and closed."""
        if self.recorder is not None:
            self.recorder.close()
        # stderr, not the ROS logger: at shutdown the context may already be gone.
        print(f'ground_station: recorded {self.frames} frames, skipped {self.skipped} fire '
              'steps', file=sys.stderr, flush=True)


def main(args: list[str] | None = None) -> int:
    return run_node(GroundStation, 'Ground station: records a mission to rerun (.rrd file or '
                    'a live viewer) and PNG maps.', args)


if __name__ == '__main__':
    raise SystemExit(main())
