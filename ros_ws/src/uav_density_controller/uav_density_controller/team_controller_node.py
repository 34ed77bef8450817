"""The centralized controller node: the paper's program (6) for the whole team, over DDS.

The comparison the paper makes: one node sees every drone's pose, battery, water and path
and the true temperature field (``/fire/temperature``), and at the control rate publishes
every drone's ``cmd_vel``, ``flow_cmd``, ``land_cmd`` and ``diagnostics``. A drone whose
inputs are stale is held (hover) by the program, the others go on. Each drone's
``planner_diagnostics`` say when its way home is closed (``home_status``), as for the
decentralized node.

Parameters: the scenario sections of ``controller_node``; ``team_size``, ``input_timeout_s``,
``plan_status_timeout_s``.
"""

from __future__ import annotations

import math
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from std_msgs.msg import Bool, Float32

from fire_env import messages as msg
from fire_env.ros_node import (NODE_OPTIONS, FleetNode, read_param, read_sections, read_team_size,
                             run_node)
from uav_density_controller.controller_node import (DEFAULT_INPUT_TIMEOUT_S, SECTIONS,
                                                    level_of, step_figures)
from uav_density_controller.controllers import CentralizedController, DroneState, hover
from uav_density_controller.energy import straight_path
from uav_density_controller.home_status import (DEFAULT_PLAN_STATUS_TIMEOUT_S, HomeStatus,
                                                landed_outside)
from uav_density_controller.layers import climb_rate, in_transit, transit_clear
from fire_env.ros_inputs import Inputs


class TeamControllerNode(FleetNode):
    """The team's centralized controller."""

    def __init__(self, **kwargs) -> None:
        super().__init__('team_controller', **NODE_OPTIONS, **kwargs)
        s = read_sections(self, SECTIONS)
        self.grid = s['grid'].grid()
        self.charger = s['charger']
        self.n = read_team_size(self)
        self.input_timeout = read_param(self, 'input_timeout_s', DEFAULT_INPUT_TIMEOUT_S, float,
                                        lambda v: v > 0, 'a number > 0')
        fire = s['fire']
        self.controller = CentralizedController(
            self.n, self.grid, s['regions'], fire.ambient_temperature_K, fire.spray_sigma_m,
            s['controller'], s['energy'], self.charger, s['sensing'])
        self.inputs = Inputs(self)
        self.inputs.temperature('temperature', self.grid)
        self.inputs.unsafe('unsafe', self.grid)
        timeout = read_param(self, 'plan_status_timeout_s', DEFAULT_PLAN_STATUS_TIMEOUT_S,
                             float, lambda v: v > 0, 'a number > 0')
        self.home = [HomeStatus(k, timeout) for k in range(1, self.n + 1)]
        self.pub_cmd, self.pub_flow, self.pub_land, self.pub_diag = [], [], [], []
        for k in range(1, self.n + 1):
            ns = f'/uav{k}'
            self.inputs.pose(f'pose{k}', f'{ns}/pose')
            self.inputs.battery(f'battery{k}', f'{ns}/battery')
            self.inputs.water(f'water{k}', f'{ns}/water')
            self.inputs.path(f'path{k}', f'{ns}/charge_path', self.grid)
            self.inputs.records(f'planner{k}', DiagnosticArray, f'{ns}/planner_diagnostics',
                                msg.RECORD_QOS)
            self.pub_land.append(self.create_publisher(Bool, f'{ns}/land_cmd', msg.STREAM_QOS))
            self.pub_cmd.append(self.create_publisher(TwistStamped, f'{ns}/cmd_vel',
                                                      msg.STREAM_QOS))
            self.pub_flow.append(self.create_publisher(Float32, f'{ns}/flow_cmd',
                                                       msg.STREAM_QOS))
            self.pub_diag.append(self.create_publisher(DiagnosticArray, f'{ns}/diagnostics',
                                                       msg.RECORD_QOS))
        self.velocity = np.zeros((self.n, 2))
        self.steps = 0
        self.create_timer(s['run'].dt_s, self._tick,
                          callback_group=MutuallyExclusiveCallbackGroup())

    def _tick(self) -> None:
        started = time.perf_counter()
        now = self.now_s()
        inp, t_in = self.inputs, self.input_timeout
        temperature = inp.get('temperature', now, t_in)
        unsafe = inp.get('unsafe', now, t_in)
        states, paths, altitudes, stamps = [], [], [], []
        for k in range(1, self.n + 1):
            pose = inp.get(f'pose{k}', now, t_in)
            battery = inp.get(f'battery{k}', now, t_in)
            water = inp.get(f'water{k}', now, t_in)
            path = inp.get(f'path{k}', now)
            for m in inp.take(f'planner{k}'):
                self.home[k - 1].take(now, msg.diagnostics_values(m)[1])
            if pose is None or battery is None or water is None:
                # Held by the program (an unusable position gives the hover).
                states.append(DroneState(np.full(2, math.nan), 0.0, 0.0))
                altitudes.append(None)
                stamps.append(None)
            else:
                energy, docked, grounded = battery.value
                states.append(DroneState(pose.value[0], water.value, energy,
                                         self.velocity[k - 1], docked,
                                         self.controller.returning[k - 1],
                                         in_transit=in_transit(pose.value[1]), number=k,
                                         grounded=grounded,
                                         plan_status=self.home[k - 1].current(now),
                                         landed=landed_outside(self.charger, pose.value[0],
                                                               pose.value[1], docked)))
                altitudes.append(pose.value[1])
                stamps.append(pose.stamp_s)
            paths.append(path.value if path is not None else straight_path(self.charger))
        if temperature is None or unsafe is None:
            results = [hover('stale input: ' + ('temperature' if temperature is None
                                                else 'unsafe_region'))] * self.n
        else:
            results = list(self.controller.step(now, states, temperature.value, unsafe.value,
                                                paths).drones)
        step_ms = (time.perf_counter() - started) * 1e3
        self.steps += 1
        for k, result in enumerate(results):
            if altitudes[k] is None and result.status != 'hover':
                result = hover('stale input: pose, battery or water')
            velocity = np.asarray(result.velocity_mps, dtype=float)
            if not np.isfinite(velocity).all():
                result, velocity = hover('non-finite command replaced by hover'), np.zeros(2)
            z = altitudes[k]
            others = [(states[j].position_m, in_transit(a)) for j, a in enumerate(altitudes)
                      if j != k and a is not None]
            vz = 0.0 if z is None else climb_rate(
                z, self.controller.returning[k],
                transit_clear(states[k].position_m, others,
                              self.controller.p.collision_radius_m), land=result.land)
            self.pub_cmd[k].publish(msg.twist_message(now, velocity, vz))
            self.pub_land[k].publish(Bool(data=bool(result.land)))
            # From the pose's stamp to this drone's command handed to DDS.
            handed = self.now_s()
            self.pub_flow[k].publish(Float32(data=float(result.flow_ps)))
            self.velocity[k] = velocity
            extra = {'returning': self.controller.returning[k], 'step': self.steps,
                     'step_ms': step_ms}
            if stamps[k] is not None:
                extra['latency_ms'] = (handed - stamps[k]) * 1e3
            self.pub_diag[k].publish(msg.diagnostics_message(
                now, f'uav{k + 1}/controller', level_of(result),
                result.reason or result.status, step_figures(result, **extra)))


def main(args: list[str] | None = None) -> int:
    return run_node(TeamControllerNode, 'Centralized density controller of the whole team.', args)


if __name__ == '__main__':
    raise SystemExit(main())
