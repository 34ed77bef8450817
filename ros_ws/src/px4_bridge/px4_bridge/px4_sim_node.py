"""The PX4-like simulator of one drone as a node of the built-in world (``--backend mavlink``).

It runs ``px4_sim.Px4Sim`` — MAVLink on its own UDP port, for that drone's bridge node —
with the scenario's physics: the battery drains at the energy section's hover and motion
costs, the pump sprays up to ``controller.max_flow_ps``, and landed on its pad inside C the
drone charges at ``energy.charge_rate_ps`` and refills at ``energy.refill_rate_ps``. For the
world only (as ``sim_vehicle`` does) it publishes ``true_pose`` and ``spray`` (the flow
really released), which the fire node reads, and twice a second a ``diagnostics`` status
``uavI/px4`` with the autopilot's true mode (the referee's view: while the link is cut the
bridge cannot see it). It starts on the ground at the drone's start
position; the world holds (no motion, no charging) until ``/mission/start``, and nothing
moves until its bridge arms it.

Parameters: the scenario sections run, grid, controller, energy, charger; ``drone``;
``start_x_m``, ``start_y_m``, ``start_energy`` (default: the scenario's team entries);
``port`` (its own UDP port), ``client_port`` (the bridge's), ``seed``.
"""

from __future__ import annotations

import math

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from std_msgs.msg import Float32, Header

from fire_env import messages as msg
from fire_env.grid import GridParams
from fire_env.params import ParameterError
from fire_env.ros_node import (NODE_OPTIONS, FleetNode, read_drone, read_param, read_sections,
                               read_seed, run_node, start_signal)
from fire_env.run import RunParams
from px4_bridge.px4_protocol import mode_name
from px4_bridge.px4_sim import Px4Sim, Px4SimParams, scenario_physics
from px4_bridge.sim_vehicle import read_start
from uav_density_controller.params import ChargerParams, ControllerParams, EnergyParams

# The simulator's physics and link tick [Hz]; the world topics go out at the scenario rate.
SIM_HZ = 50.0
# How often the true mode is reported [s].
DIAGNOSTICS_PERIOD_S = 0.5


class Px4SimNode(FleetNode):
    """Drone ``drone``'s PX4-like autopilot and airframe."""

    def __init__(self, **kwargs) -> None:
        super().__init__('px4', **NODE_OPTIONS, **kwargs)
        s = read_sections(self, {'run': RunParams, 'grid': GridParams,
                                 'controller': ControllerParams, 'energy': EnergyParams,
                                 'charger': ChargerParams})
        energy, charger, controller = s['energy'], s['charger'], s['controller']
        grid = s['grid'].grid()
        self.drone = k = read_drone(self)
        cx, cy = charger.center_m
        x0, y0, e0 = read_start(self, k, grid, charger, energy)
        try:
            params = Px4SimParams(
                system_id=k, host='127.0.0.1',
                port=read_param(self, 'port', 14580 + k - 1, int),
                client_port=read_param(self, 'client_port', 14540 + k - 1, int),
                start_enu_m=(x0, y0, 0.0), start_battery=e0, pad_enu_m=(float(cx), float(cy)),
                seed=read_seed(self, s['run'].seed) + k,
                **scenario_physics(controller, energy, charger))
            self.sim = Px4Sim(params)
        except OSError as exc:
            raise ParameterError(f'port: cannot listen on 127.0.0.1:{params.port}: {exc}') \
                from exc
        # The world holds (no motion, no charging) until the mission starts, as sim_vehicle.
        self.sim.world_holds = True
        self.logged = 0
        self.create_subscription(Header, '/mission/start', self._on_start, msg.LATCHED_QOS)
        self.pub_true = self.create_publisher(PoseStamped, 'true_pose', msg.STREAM_QOS)
        self.pub_spray = self.create_publisher(Float32, 'spray', msg.STREAM_QOS)
        self.create_timer(1.0 / SIM_HZ, self._step)
        self.pub_diag = self.create_publisher(DiagnosticArray, 'diagnostics', msg.RECORD_QOS)
        self.create_timer(s['run'].dt_s, self._publish)
        self.create_timer(DIAGNOSTICS_PERIOD_S, self._diagnose)

    def _on_start(self, m: Header) -> None:
        if start_signal(self, m):
            self.sim.world_holds = False

    def _step(self) -> None:
        self.sim.step()
        # What it told its client (the failsafe's Hold), in the node's log too.
        for text in self.sim.events[self.logged:]:
            self.get_logger().warning(f'{text} (after {self.sim.offboard_loss_s:g} s without '
                                      'a setpoint)' if 'offboard' in text else text)
        self.logged = len(self.sim.events)

    def _publish(self) -> None:
        now = self.now_s()
        x, y, z = self.sim.true_position_enu
        self.pub_true.publish(msg.pose_message(now, x, y, z))
        self.pub_spray.publish(Float32(data=float(self.sim.released_ps)))

    def _diagnose(self) -> None:
        sim = self.sim
        since = (sim.last_step_s or 0.0) - sim.setpoint_s
        self.pub_diag.publish(msg.diagnostics_message(
            self.now_s(), f'uav{self.drone}/px4', 0, mode_name(sim.mode),
            {'mode': mode_name(sim.mode), 'armed': sim.armed,
             'since_setpoint_s': since if math.isfinite(since) else -1.0}))

    def close(self) -> None:
        self.sim.close()


def main(args: list[str] | None = None) -> int:
    return run_node(Px4SimNode, 'PX4-like MAVLink vehicle of the built-in world (for the '
                    'MAVLink bridge).', args)


if __name__ == '__main__':
    raise SystemExit(main())
