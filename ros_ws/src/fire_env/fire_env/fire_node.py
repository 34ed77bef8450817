"""The fire-field simulator node: the world of the built-in simulator (SPEC §4).

Steps the fire on its clock with the water the vehicles really release, and publishes:

* ``/fire/temperature`` (Image 32FC1) and ``/fire/unsafe_region`` (OccupancyGrid, latched);
* ``/fire/diagnostics``: per step the mission time, the fire area and the burned fraction
  (what the mission's summary is made of);
* ``/uavI/thermal``: each drone's thermal scan, the cells within the detection radius of its
  TRUE position (the simulated downward camera).

It listens to ``/uavI/true_pose`` and ``/uavI/spray`` (world-only topics of the simulated
vehicles) and to ``/mission/start``: until the launcher says start, the world holds still, so
that no drone misses the beginning while its processes are still starting.

Parameters: the scenario sections ``run``, ``grid``, ``fire``, ``regions``, ``sensing``; and
``team_size`` (drones uav1..uavN), ``wait_for_start`` (default true).
"""

from __future__ import annotations

from pathlib import Path

import numpy as np
from std_msgs.msg import Float32, Header

from fire_env import messages as msg
from fire_env.fire_model import FireField, FireParams, WindField
from fire_env.grid import GridParams
from fire_env.params import ParameterError
from fire_env.regions import RegionThresholds, burned_fraction, fire_area_m2, unsafe_weight
from fire_env.ros_node import NODE_OPTIONS, FleetNode, read_param, read_sections, run_node
from fire_env.run import RunParams
from fire_env.sensing import SensingParams, scan_disc

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid
from sensor_msgs.msg import Image, PointCloud2

# A vehicle's true pose or spray older than this is not used (the vehicle is gone).
WORLD_INPUT_TIMEOUT_S = 0.5
# One tick advances the fire by the time since the last one, at most this many steps (a
# stalled process must not make the fire jump).
MAX_STEPS_PER_TICK = 4


def drone_namespace(index: int) -> str:
    """Namespace of drone ``index`` (0-based): uav1, uav2, ..."""
    return f'uav{index + 1}'


class FireNode(FleetNode):
    """The fire simulator and every drone's thermal sensor."""

    def __init__(self, **kwargs) -> None:
        super().__init__('fire_env', **NODE_OPTIONS, **kwargs)
        s = read_sections(self, {'run': RunParams, 'grid': GridParams, 'fire': FireParams,
                                 'regions': RegionThresholds, 'sensing': SensingParams})
        self.run, self.fire_params, self.regions = s['run'], s['fire'], s['regions']
        self.sensing = s['sensing']
        self.grid = s['grid'].grid()
        self.fire_params.check_within(self.grid)
        self.team_size = read_param(self, 'team_size', 0, int, lambda v: v >= 0, 'an int >= 0')
        self.wait = read_param(self, 'wait_for_start', True, bool)
        self.field = FireField(self.grid, self.fire_params, self._wind())
        self.started = not self.wait
        self.last_tick: float | None = None
        self.steps = 0
        self.true_pose: list[tuple[float, np.ndarray] | None] = [None] * self.team_size
        self.spray: list[tuple[float, float] | None] = [None] * self.team_size

        self.pub_temperature = self.create_publisher(Image, '/fire/temperature', msg.STREAM_QOS)
        self.pub_unsafe = self.create_publisher(OccupancyGrid, '/fire/unsafe_region',
                                                msg.LATCHED_QOS)
        self.pub_status = self.create_publisher(DiagnosticArray, '/fire/diagnostics',
                                                msg.RECORD_QOS)
        self.pub_thermal = []
        for i in range(self.team_size):
            ns = drone_namespace(i)
            self.pub_thermal.append(self.create_publisher(PointCloud2, f'/{ns}/thermal',
                                                          msg.STREAM_QOS))
            self.create_subscription(PoseStamped, f'/{ns}/true_pose',
                                     lambda m, i=i: self._on_pose(i, m), msg.STREAM_QOS)
            self.create_subscription(Float32, f'/{ns}/spray',
                                     lambda m, i=i: self._on_spray(i, m), msg.STREAM_QOS)
        self.create_subscription(Header, '/mission/start', self._on_start, msg.LATCHED_QOS)
        self.timer = self.create_timer(self.run.dt_s, self._tick)

    def _wind(self) -> WindField:
        f = self.fire_params
        if not f.wind_field_file:
            return WindField.uniform(*f.wind_mps)
        try:
            array = np.load(Path(f.wind_field_file), allow_pickle=False)
        except (OSError, ValueError) as exc:
            raise ParameterError(f'fire.wind_field_file: cannot read {f.wind_field_file}: '
                                 f'{exc}') from exc
        return WindField.from_array(array, self.grid, 'fire.wind_field_file')

    def now_s(self) -> float:
        return self.get_clock().now().nanoseconds * 1e-9

    def _on_start(self, _: Header) -> None:
        if not self.started:
            self.get_logger().info('mission start: the fire advances')
        self.started = True

    def _on_pose(self, i: int, m: PoseStamped) -> None:
        try:
            _, xy, _ = msg.pose_position(m, 'true_pose')
        except msg.MessageError as exc:
            self.get_logger().warning(f'uav{i + 1}: ignored: {exc}', throttle_duration_sec=5.0)
            return
        self.true_pose[i] = (self.now_s(), xy)

    def _on_spray(self, i: int, m: Float32) -> None:
        try:
            flow = msg.fraction(m.data, 'spray')
        except msg.MessageError as exc:
            self.get_logger().warning(f'uav{i + 1}: ignored: {exc}', throttle_duration_sec=5.0)
            return
        self.spray[i] = (self.now_s(), flow)

    def sprays(self, now: float) -> np.ndarray:
        """(x, y, flow) of each vehicle whose true pose and spray are fresh and inside Ω."""
        rows = []
        for pose, spray in zip(self.true_pose, self.spray):
            if pose is None or spray is None or spray[1] <= 0.0:
                continue
            if now - pose[0] > WORLD_INPUT_TIMEOUT_S or now - spray[0] > WORLD_INPUT_TIMEOUT_S:
                continue
            if self.grid.contains(*pose[1]):
                rows.append((pose[1][0], pose[1][1], spray[1]))
        return np.array(rows, dtype=float).reshape(-1, 3)

    def _tick(self) -> None:
        now = self.now_s()
        if self.started:
            elapsed = self.run.dt_s if self.last_tick is None else now - self.last_tick
            elapsed = min(max(elapsed, 0.0), MAX_STEPS_PER_TICK * self.run.dt_s)
            self.last_tick = now
            if elapsed > 0.0:
                self.field.advance(elapsed, self.sprays(now))
                self.steps += 1
        self.publish(now)

    def publish(self, now: float) -> None:
        temperature = self.field.temperature
        self.pub_temperature.publish(msg.temperature_image(self.grid, temperature, now))
        self.pub_unsafe.publish(msg.unsafe_grid(self.grid, unsafe_weight(temperature,
                                                                          self.regions), now))
        self.pub_status.publish(msg.diagnostics_message(now, 'fire_env', 0,
                                                        'running' if self.started else 'waiting',
                                                        self.figures()))
        d = self.sensing.detection_radius_m
        for i, pose in enumerate(self.true_pose):
            if pose is None or now - pose[0] > WORLD_INPUT_TIMEOUT_S:
                continue
            scan = scan_disc(self.grid, temperature, float(pose[1][0]), float(pose[1][1]), d,
                             now)
            self.pub_thermal[i].publish(msg.scan_cloud(self.grid, scan))

    def figures(self) -> dict:
        t = self.field.temperature
        return {'started': self.started, 'step': self.steps,
                'time_s': round(self.field.time_s, 9) if self.started else 0.0,
                'fire_area_m2': fire_area_m2(t, self.regions, self.grid),
                'burned_fraction': burned_fraction(self.field.fuel),
                'max_temperature_K': float(t.max())}


def main(args: list[str] | None = None) -> int:
    return run_node(FireNode, 'Fire-field simulator: temperature grids, the unsafe region and '
                    'each drone\'s thermal scan.', args, threads=1)


if __name__ == '__main__':
    raise SystemExit(main())
