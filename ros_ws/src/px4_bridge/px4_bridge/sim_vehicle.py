"""A simulated quadcopter for the built-in simulator: what the PX4 bridge stands for on a real one.

Per step dt (SPEC §2.10, the same physics as the batch simulator's ``firefleet.team``):
x ← x + u dt + √(2 D_m dt) ξ; battery, tank, docking and the battery failsafe (a drone down
outside C for good, battery ``NOT_CHARGING``) by ``energy.step_energy``; the
position it reports is a fresh fix N(x, σ_l² I) through the vehicle's Kalman filter
(``localiser``). The altitude follows the commanded vertical velocity (flight layers,
``layers``) and is 0 on a pad.

Publishes (in its namespace): ``pose``, ``battery``, ``water``; and for the world only
``true_pose`` and ``spray`` (the flow really released: no more than the tank holds, none on a
pad). Takes ``cmd_vel``, ``flow_cmd`` and ``land_cmd`` (true: land where it is and wait,
outside C: it touches down once cmd_vel's descent has brought it to the ground, then motors
off, battery kept, until commanded to move: ``energy.step_energy``); a
command older than ``cmd_timeout_s`` is replaced by hover (zero velocity, no spray, no
landing), as PX4 does with a lost offboard stream. Holds still,
battery untouched, until ``/mission/start``. Ticks at a phase of its own within the period
(``ros_node.vehicle_phase_s``: drone i of N at i / (N + 1) of it, the fire at 0).

Parameters: scenario sections ``run``, ``grid``, ``controller``, ``energy``, ``charger``,
``sensing``; ``drone`` (1-based, matches the namespace), ``team_size`` (default: the scenario's
``team.size``), ``start_x_m``, ``start_y_m``,
``start_energy`` (default: the drone's entry of the scenario's ``team`` lists, else the
charger's centre and ``energy.initial_energy``), ``seed``, ``cmd_timeout_s``.
"""

from __future__ import annotations

import math

import numpy as np
from geometry_msgs.msg import PoseStamped
from sensor_msgs.msg import BatteryState
from std_msgs.msg import Float32, Header

from fire_env import messages as msg
from fire_env.grid import GridParams
from fire_env.params import ParameterError
from fire_env.ros_inputs import Inputs
from fire_env.ros_node import (NODE_OPTIONS, AlignedTimer, FleetNode, read_drone, read_param,
                             read_sections, read_seed, read_team_size, run_node, team_entry,
                             start_signal, vehicle_phase_s)
from fire_env.run import RunParams
from fire_env.sensing import SensingParams
from uav_density_controller.energy import VehicleEnergy, ready, step_energy
from uav_density_controller.layers import MAX_CLIMB_MPS, WORKING_ALTITUDE_M
from px4_bridge.px4_protocol import limit_speed
from uav_density_controller.localiser import PositionFilter
from uav_density_controller.params import ChargerParams, ControllerParams, EnergyParams

DEFAULT_CMD_TIMEOUT_S = 0.5


def read_start(node: FleetNode, drone: int, grid, charger: ChargerParams,
               energy: EnergyParams) -> tuple[float, float, float]:
    """``start_x_m``, ``start_y_m``, ``start_energy`` of a simulated vehicle (default: the
    drone's entries of the scenario's team lists, else C's centre and the initial energy)."""
    cx, cy = charger.center_m
    x0 = read_param(node, 'start_x_m', team_entry(node, drone, 'start_x_m', float(cx)), float,
                    math.isfinite, 'a finite number')
    y0 = read_param(node, 'start_y_m', team_entry(node, drone, 'start_y_m', float(cy)), float,
                    math.isfinite, 'a finite number')
    if not grid.contains(x0, y0):
        raise ParameterError(f'start_x_m, start_y_m: ({x0}, {y0}) is outside the domain '
                             f'{grid.bounds}')
    e0 = read_param(node, 'start_energy',
                    team_entry(node, drone, 'start_energy', energy.initial_energy), float,
                    lambda v: 0.0 <= v <= 1.0, 'in [0, 1]')
    return x0, y0, e0


class SimVehicle(FleetNode):
    """One simulated drone."""

    def __init__(self, **kwargs) -> None:
        super().__init__('vehicle', **NODE_OPTIONS, **kwargs)
        s = read_sections(self, {'run': RunParams, 'grid': GridParams,
                                 'controller': ControllerParams, 'energy': EnergyParams,
                                 'charger': ChargerParams, 'sensing': SensingParams})
        self.run, self.p, self.energy = s['run'], s['controller'], s['energy']
        self.charger, self.sensing = s['charger'], s['sensing']
        self.grid = s['grid'].grid()
        self.drone = read_drone(self)
        self.team_size = read_team_size(self, read_param(self, 'team.size', self.drone, int,
                                                         lambda v: v >= 1, 'an int >= 1'),
                                        drone=self.drone)
        x0, y0, e0 = read_start(self, self.drone, self.grid, self.charger, self.energy)
        seed = read_seed(self, self.run.seed)
        self.cmd_timeout = read_param(self, 'cmd_timeout_s', DEFAULT_CMD_TIMEOUT_S, float,
                                      lambda v: v > 0, 'a number > 0')
        self.rng = np.random.default_rng([seed, self.drone])
        self.position = np.array([x0, y0], dtype=float)
        self.altitude = WORKING_ALTITUDE_M
        self.state = VehicleEnergy(e0, 1.0, False)
        self.filter = (PositionFilter(1, self.p.sigma_localization_m,
                                      self.p.motion_diffusion_m2ps)
                       if self.sensing.position_filter else None)
        self.velocity = np.zeros(2)        # applied over the last step
        self.started = False

        self.pub_pose = self.create_publisher(PoseStamped, 'pose', msg.STREAM_QOS)
        self.pub_true = self.create_publisher(PoseStamped, 'true_pose', msg.STREAM_QOS)
        self.pub_battery = self.create_publisher(BatteryState, 'battery', msg.STREAM_QOS)
        self.pub_water = self.create_publisher(Float32, 'water', msg.STREAM_QOS)
        self.pub_spray = self.create_publisher(Float32, 'spray', msg.STREAM_QOS)
        self.inputs = Inputs(self)
        self.inputs.velocity('cmd_vel', 'cmd_vel', True, self.p.max_speed_mps)
        self.inputs.velocity('fallback', 'fallback_cmd_vel', True, self.p.max_speed_mps)
        self.inputs.rate('flow_cmd', 'flow_cmd')
        self.inputs.flag('land_cmd', 'land_cmd')
        self.create_subscription(Header, '/mission/start', self._on_start, msg.LATCHED_QOS)
        # Each vehicle ticks at a phase of its own (AlignedTimer): so do a real team's.
        self.timer = AlignedTimer(self, self.run.dt_s, self._tick, phase_s=vehicle_phase_s(
            self.drone, self.team_size, self.run.dt_s))

    def _on_start(self, m: Header) -> None:
        if start_signal(self, m):
            self.started = True

    def commanded(self, now: float) -> tuple[np.ndarray, float, float]:
        """(u, v_z, f) now: the last fresh command, clipped to the vehicle's limits; without
        one the fallback pilot's (the planner's, once the controller is silent); else hover."""
        u, vz, f = np.zeros(2), 0.0, 0.0
        command = self.inputs.get('cmd_vel', now, self.cmd_timeout)
        if command is None:
            command = self.inputs.get('fallback', now, self.cmd_timeout)
        if command is not None:
            u, vz = command.value
            u = limit_speed(u, self.p.max_speed_mps)
        flow = self.inputs.get('flow_cmd', now, self.cmd_timeout)
        if flow is not None:
            f = min(flow.value, self.p.max_flow_ps)
        return u, max(-MAX_CLIMB_MPS, min(MAX_CLIMB_MPS, vz)), f

    def _tick(self) -> None:
        now = self.now_s()
        released = 0.0
        if self.started:
            dt = self.timer.step_length(now)
            if dt > 0.0:
                released = self.advance(now, dt)
        self.publish(now, released)

    def advance(self, now: float, dt: float) -> float:
        """One step of the vehicle's physics; returns the flow released [1/s]."""
        u, vz, f = self.commanded(now)
        land = self.inputs.get('land_cmd', now, self.cmd_timeout)
        # Touch-down: asked to land and on the ground (the controller's descent got it there).
        land = land is not None and land.value and self.altitude <= 0.0
        was_grounded = self.state.grounded
        released = (min(f, self.state.water / dt)
                    if not (self.state.docked or was_grounded or land) else 0.0)
        was_landed = self.state.landed
        self.state = step_energy(self.state, u, released, dt,
                                 self.charger.contains(*self.position), self.energy, land=land)
        if self.state.landed != was_landed:
            x, y = self.position
            self.get_logger().info(f'landed at ({x:.2f}, {y:.2f}) to wait, battery '
                                   f'{self.state.energy:.3f}' if self.state.landed
                                   else f'taking off from ({x:.2f}, {y:.2f})')
        on_ground = self.state.docked or self.state.grounded or self.state.landed
        if self.state.grounded and not was_grounded:
            self.get_logger().error(
                f'battery failsafe: E = {self.state.energy:.3f} <= energy.emergency_energy '
                f'({self.energy.emergency_energy}) outside the charger: landed at '
                f'({self.position[0]:.2f}, {self.position[1]:.2f}), down for the rest of the '
                f'mission')
        # Docking and the touch-down to wait are at once; the step that grounds a drone was
        # flown (and sprayed).
        if self.state.docked or self.state.landed or was_grounded:
            u, released = np.zeros(2), 0.0
        noise = self.rng.normal(size=2) * math.sqrt(2.0 * self.p.motion_diffusion_m2ps * dt)
        if on_ground:
            noise[:] = 0.0     # the hover's noise: on the ground a drone stays where it landed
        x_min, x_max, y_min, y_max = self.grid.bounds
        moved = self.position + u * dt + noise
        # The cage's walls: a vehicle cannot leave the domain.
        self.position = np.array([min(max(moved[0], x_min), x_max),
                                  min(max(moved[1], y_min), y_max)])
        self.altitude = 0.0 if on_ground else max(0.0, self.altitude + vz * dt)
        self.velocity = u
        return released

    def measured(self) -> np.ndarray:
        fix = self.position + self.rng.normal(scale=self.p.sigma_localization_m, size=2)
        x_min, x_max, y_min, y_max = self.grid.bounds
        fix = np.array([min(max(fix[0], x_min), x_max), min(max(fix[1], y_min), y_max)])
        if self.filter is None:
            return fix
        return self.filter.update(fix[None, :], self.velocity[None, :], self.run.dt_s)[0]

    def publish(self, now: float, released: float) -> None:
        x, y = self.measured()
        self.pub_pose.publish(msg.pose_message(now, x, y, self.altitude))
        self.pub_true.publish(msg.pose_message(now, *self.position, self.altitude))
        full = ready(self.state.energy, self.state.water, self.energy)
        self.pub_battery.publish(msg.battery_message(now, self.state.energy, self.state.docked,
                                                     full, self.state.grounded))
        self.pub_water.publish(Float32(data=float(self.state.water)))
        self.pub_spray.publish(Float32(data=float(released)))


def main(args: list[str] | None = None) -> int:
    return run_node(SimVehicle, 'Simulated quadcopter of the built-in simulator (kinematics, '
                    'localisation noise, battery, tank).', args)


if __name__ == '__main__':
    raise SystemExit(main())
