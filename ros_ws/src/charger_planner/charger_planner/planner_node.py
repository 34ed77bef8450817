"""The charger planner node: one per quadcopter, keeps ``charge_path`` (nav_msgs/Path, latched).

Its own process, so replanning (RRT, up to ``planner.max_plan_iterations`` a search, capped at
``planner.max_plan_time_s``) never delays the control loop. At 10 Hz (or the control rate if
slower) it runs the planner's policy (``ChargerPlanner.update``: replan when there is no path,
periodically, or when the drone strays or A moves near the path) on the drone's measured pose,
the broadcast unsafe region and the teammates within the detection radius, and publishes the
path whenever it changes (waypoints already reached are dropped). Without a fresh pose or
unsafe region it does nothing: the controller keeps the last path it got.

It is also the drone's fallback pilot (``charger_planner.fallback``): once the mission runs,
if no trustworthy step of the drone's controller (its ``diagnostics``) came for
``FALLBACK_AFTER_S``, it publishes ``fallback_cmd_vel`` home along its path in the transit
layer at every tick, and says so on ``planner_diagnostics``, until the controller steps
again. The vehicle flies a fallback command only while ``cmd_vel`` is stale (a command mux
with two priorities, as ROS's twist_mux), so teammates, who read ``cmd_vel``, see the drone's
controller as silent: no longer a cooperating neighbour, still an obstacle.

Parameters: scenario sections ``run``, ``grid``, ``controller``, ``charger``, ``planner``,
``sensing``, ``energy``; ``drone`` (1-based), ``team_size``, ``seed``.
"""

from __future__ import annotations

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from nav_msgs.msg import Path
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from std_msgs.msg import Header

from charger_planner.fallback import (FALLBACK_AFTER_S, clear_heading, distance_to_unsafe,
                                      fly_home_velocity)
from charger_planner.planner import ChargerPlanner, PlannerParams
from fire_env import messages as msg
from fire_env.grid import GridParams
from fire_env.ros_node import (NODE_OPTIONS, FleetNode, read_drone, read_param, read_sections,
                             read_seed, read_team_size, run_node)
from fire_env.run import RunParams
from fire_env.sensing import SensingParams
from uav_density_controller.layers import climb_rate, in_transit, transit_clear
from uav_density_controller.params import ChargerParams, ControllerParams, EnergyParams
from fire_env.ros_inputs import Inputs

INPUT_TIMEOUT_S = 0.5
TICK_S = 0.1


class PlannerNode(FleetNode):
    """Drone ``drone``'s path to the charger."""

    def __init__(self, **kwargs) -> None:
        super().__init__('charger_planner', **NODE_OPTIONS, **kwargs)
        s = read_sections(self, {'run': RunParams, 'grid': GridParams,
                                 'controller': ControllerParams, 'charger': ChargerParams,
                                 'planner': PlannerParams, 'sensing': SensingParams,
                                 'energy': EnergyParams})
        self.grid = s['grid'].grid()
        self.sensing = s['sensing']
        self.drone = read_drone(self)
        self.team_size = read_team_size(self, drone=self.drone)
        seed = read_seed(self, s['run'].seed)
        centralized = read_param(self, 'centralized', False, bool)
        c = s['controller']
        self.controller_p, self.charger, self.energy = c, s['charger'], s['energy']
        # The path is checked against the drone's part of the barrier, as its controller
        # keeps it (the whole ε for the centralized team's program).
        self.planner = ChargerPlanner.for_controller(self.grid, s['charger'], s['planner'], c,
                                                     seed, centralized, self.team_size,
                                                     drone=self.drone)
        self.inputs = Inputs(self)
        self.inputs.pose('pose', 'pose')
        self.inputs.unsafe('unsafe', self.grid)
        self.teammates = [j for j in range(1, self.team_size + 1) if j != self.drone]
        for j in self.teammates:
            self.inputs.pose(f'pose{j}', f'/uav{j}/pose')
        self.inputs.records('diagnostics', DiagnosticArray, 'diagnostics', msg.RECORD_QOS)
        self.inputs.subscribe('start', Header, '/mission/start',
                              lambda m: (msg.start_stamp(m), True), msg.LATCHED_QOS)
        self.controller_heard_s = -np.inf
        self.flying_home = False         # the fallback pilot has the drone
        self.pub_fallback = self.create_publisher(TwistStamped, 'fallback_cmd_vel',
                                                  msg.STREAM_QOS)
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
        self._watch_controller(now)
        unsafe = self.inputs.get('unsafe', now, INPUT_TIMEOUT_S)
        others = []
        for j in self.teammates:
            other = self.inputs.get(f'pose{j}', now, INPUT_TIMEOUT_S)
            if other is not None:
                others.append(other.value)
        if pose is not None:
            self._fallback(now, pose.value, others)
        if pose is None or unsafe is None:
            return
        x = pose.value[0]
        d = self.sensing.detection_radius_m
        near = [xj for xj, _ in others if float(np.hypot(*(xj - x))) <= d]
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

    def _watch_controller(self, now: float) -> None:
        """Note the time of the controller's newest trustworthy control step (one that
        reports its compute time: a watchdog's hover for want of a pose is none)."""
        c, name = self.controller_p, f'uav{self.drone}/controller'
        for m in self.inputs.take('diagnostics'):
            for status, _, _, values in msg.diagnostics_values(m)[1]:
                if status == name and 'step_ms' in values and not msg.controller_step_problem(
                        values, c.max_speed_mps, c.max_flow_ps, self.team_size):
                    self.controller_heard_s = now

    def _fallback(self, now: float, own: tuple, others: list[tuple]) -> None:
        """Fly home while the controller is silent (``charger_planner.fallback``)."""
        silent_s = now - self.controller_heard_s
        if self.inputs.get('start', now) is None or silent_s <= FALLBACK_AFTER_S:
            if self.flying_home:
                self.flying_home = False
                self._say(now, 0, 'controller back: fallback pilot off')
            return
        if not self.flying_home:
            self.flying_home = True
            self._say(now, 1, 'controller silent: fallback pilot flying home')
        x, z = own
        velocity = fly_home_velocity(x, self.planner.path, self.charger, self.energy,
                                     self.controller_p.max_speed_mps)
        unsafe = self.inputs.get('unsafe', now, INPUT_TIMEOUT_S)
        if unsafe is not None:
            velocity = clear_heading(x, velocity, self.grid,
                                     distance_to_unsafe(self.grid, unsafe.value > 0.0))
        clear = transit_clear(x, [(xj, in_transit(zj)) for xj, zj in others],
                              self.controller_p.collision_radius_m)
        self.pub_fallback.publish(msg.twist_message(now, velocity, climb_rate(z, True, clear)))

    def _say(self, now: float, level: int, text: str) -> None:
        if level:
            self.get_logger().warning(text)
        else:
            self.get_logger().info(text)
        self.pub_diag.publish(msg.diagnostics_message(
            now, f'uav{self.drone}/fallback_pilot', level, text,
            {'flying_home': self.flying_home}))


def main(args: list[str] | None = None) -> int:
    return run_node(PlannerNode, 'Safe path to the charger for one quadcopter (OMPL RRT).', args)


if __name__ == '__main__':
    raise SystemExit(main())
