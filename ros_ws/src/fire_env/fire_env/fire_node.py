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
from std_msgs.msg import Header

from fire_env import messages as msg
from fire_env.fire_model import FireField, FireParams, WindField
from fire_env.grid import GridParams
from fire_env.params import ParameterError
from fire_env.regions import RegionThresholds, burned_fraction, fire_area_m2, unsafe_weight
from fire_env.ros_inputs import Inputs
from fire_env.ros_node import (NODE_OPTIONS, AlignedTimer, FleetNode, read_param, read_sections,
                             run_node, start_signal)
from fire_env.run import RunParams
from fire_env.sensing import SensingParams, scan_disc

from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import OccupancyGrid
from sensor_msgs.msg import Image, PointCloud2

# A vehicle's true pose or spray older than this is not used (the vehicle is gone).
WORLD_INPUT_TIMEOUT_S = 0.5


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
        self.steps = 0
        self.inputs = Inputs(self)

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
            self.inputs.pose(f'true_pose{i}', f'/{ns}/true_pose', self.grid)
            self.inputs.rate(f'spray{i}', f'/{ns}/spray')
        self.create_subscription(Header, '/mission/start', self._on_start, msg.LATCHED_QOS)
        self.timer = AlignedTimer(self, self.run.dt_s, self._tick)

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

    def _on_start(self, m: Header) -> None:
        if not start_signal(self, m):
            return
        if not self.started:
            self.get_logger().info('mission start: the fire advances')
        self.started = True

    def true_positions(self, now: float) -> list[np.ndarray | None]:
        """Each vehicle's fresh true position (None when it has gone quiet)."""
        poses = [self.inputs.get(f'true_pose{i}', now, WORLD_INPUT_TIMEOUT_S)
                 for i in range(self.team_size)]
        return [None if p is None else p.value[0] for p in poses]

    def sprays(self, now: float, positions: list[np.ndarray | None]) -> np.ndarray:
        """(x, y, flow) of each vehicle whose true pose and spray are fresh and inside Ω."""
        rows = []
        for i, xy in enumerate(positions):
            spray = self.inputs.get(f'spray{i}', now, WORLD_INPUT_TIMEOUT_S)
            if xy is None or spray is None or spray.value <= 0.0:
                continue
            if self.grid.contains(*xy):
                rows.append((xy[0], xy[1], spray.value))
        return np.array(rows, dtype=float).reshape(-1, 3)

    def _tick(self) -> None:
        now = self.now_s()
        positions = self.true_positions(now)
        if self.started:
            elapsed = self.timer.step_length(now)
            if elapsed > 0.0:
                self.field.advance(elapsed, self.sprays(now, positions))
                self.steps += 1
        self.publish(now, positions)

    def publish(self, now: float, positions: list[np.ndarray | None]) -> None:
        temperature = self.field.temperature
        self.pub_temperature.publish(msg.temperature_image(self.grid, temperature, now))
        self.pub_unsafe.publish(msg.unsafe_grid(self.grid, unsafe_weight(temperature,
                                                                          self.regions), now))
        self.pub_status.publish(msg.diagnostics_message(now, 'fire_env', 0,
                                                        'running' if self.started else 'waiting',
                                                        self.figures()))
        d = self.sensing.detection_radius_m
        for i, xy in enumerate(positions):
            if xy is None:
                continue
            scan = scan_disc(self.grid, temperature, float(xy[0]), float(xy[1]), d, now)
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
                    'each drone\'s thermal scan.', args)


if __name__ == '__main__':
    raise SystemExit(main())
