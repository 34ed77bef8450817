"""The charger planner node: one per quadcopter, keeps ``charge_path`` (nav_msgs/Path, latched).

Its own process, so replanning (RRT, up to ``planner.max_plan_time_s``) never delays the
control loop. At 10 Hz (or the control rate if slower) it runs the planner's policy
(``ChargerPlanner.update``: replan when there is no path, periodically, or when the drone
strays or A moves near the path) on the drone's measured pose, the broadcast unsafe region
and the teammates within the detection radius, and publishes the path whenever it changes
(waypoints already reached are dropped). Without a fresh pose or unsafe region it does nothing: the controller keeps the
last path it got.

Parameters: scenario sections ``run``, ``grid``, ``controller``, ``charger``, ``planner``,
``sensing``; ``drone`` (1-based), ``team_size``, ``seed``.
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from nav_msgs.msg import Path
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup

from charger_planner.planner import ChargerPlanner, PlannerParams
from fire_env import messages as msg
from fire_env.grid import GridParams
from fire_env.ros_node import (NODE_OPTIONS, FleetNode, read_drone, read_param, read_sections,
                             read_seed, read_team_size, run_node)
from fire_env.run import RunParams
from fire_env.sensing import SensingParams
from uav_density_controller.params import ChargerParams, ControllerParams
from fire_env.ros_inputs import Inputs

INPUT_TIMEOUT_S = 0.5
TICK_S = 0.1


class PlannerNode(FleetNode):
    """Drone ``drone``'s path to the charger."""

    def __init__(self, **kwargs) -> None:
        super().__init__('charger_planner', **NODE_OPTIONS, **kwargs)
        s = read_sections(self, {'run': RunParams, 'grid': GridParams,
                                 'controller': ControllerParams, 'charger': ChargerParams,
                                 'planner': PlannerParams, 'sensing': SensingParams})
        self.grid = s['grid'].grid()
        self.sensing = s['sensing']
        self.drone = read_drone(self)
        self.team_size = read_team_size(self)
        seed = read_seed(self, s['run'].seed)
        centralized = read_param(self, 'centralized', False, bool)
        c = s['controller']
        # The path is checked against the drone's share of the barrier, as its controller
        # keeps it (the whole ε for the centralized team's program).
        share = c.safety_epsilon / (1 if centralized else self.team_size)
        self.planner = ChargerPlanner(self.grid, s['charger'], s['planner'],
                                      c.sigma_localization_m, share, seed + self.drone)
        self.inputs = Inputs(self)
        self.inputs.pose('pose', 'pose')
        self.inputs.unsafe('unsafe', self.grid)
        self.teammates = [j for j in range(1, self.team_size + 1) if j != self.drone]
        for j in self.teammates:
            self.inputs.pose(f'pose{j}', f'/uav{j}/pose')
        self.pub_path = self.create_publisher(Path, 'charge_path', msg.LATCHED_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, 'planner_diagnostics',
                                              msg.RECORD_QOS)
        self.published: np.ndarray | None = None
        # The policy's fastest reason to replan comes every quarter replan period; 10 Hz
        # keeps the path and its dropped waypoints current without a tick per pose.
        self.create_timer(max(s['run'].dt_s, TICK_S), self._tick,
                          callback_group=MutuallyExclusiveCallbackGroup())

    def _tick(self) -> None:
        now = self.now_s()
        pose = self.inputs.get('pose', now, INPUT_TIMEOUT_S)
        unsafe = self.inputs.get('unsafe', now, INPUT_TIMEOUT_S)
        if pose is None or unsafe is None:
            return
        x = pose.value[0]
        d = self.sensing.detection_radius_m
        near = []
        for j in self.teammates:
            other = self.inputs.get(f'pose{j}', now, INPUT_TIMEOUT_S)
            if other is not None and float(np.hypot(*(other.value[0] - x))) <= d:
                near.append(other.value[0])
        result = self.planner.update(now, x, unsafe.value > 0.0,
                                     np.array(near).reshape(-1, 2))
        if result is not None:
            self.pub_diag.publish(msg.diagnostics_message(
                now, f'uav{self.drone}/charger_planner', 0 if result.status == 'ok' else 1,
                result.reason or result.status,
                {'status': result.status, 'plan_ms': result.plan_time_s * 1e3}))
        path = self.planner.path
        if path is not None and (self.published is None or path.shape != self.published.shape
                                 or not np.array_equal(path, self.published)):
            self.pub_path.publish(msg.path_message(now, path))
            self.published = path.copy()


def main(args: list[str] | None = None) -> int:
    return run_node(PlannerNode, 'Safe path to the charger for one quadcopter (OMPL RRT).', args)


if __name__ == '__main__':
    raise SystemExit(main())
