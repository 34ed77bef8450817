"""The decentralized controller node: one per quadcopter, the paper's program (9) over DDS.

Subscribes (in its namespace ``uavI``): ``pose``, ``battery``, ``water``, ``thermal``,
``charge_path``, ``planner_diagnostics`` (the way home closed: ``home_status``);
``/fire/unsafe_region``; and every teammate's ``pose``, ``cmd_vel``, ``water``, ``battery``
(docked, and ready: who leaves the pads first) and ``local_map``. Publishes ``cmd_vel``,
``flow_cmd``, ``land_cmd`` (std_msgs/Bool, every step: true while the drone is to land where
it is and wait, its way home closed: ``controllers._Program.waits``), ``local_map`` (its own
scans only, merged every ``map_share_period_s``: one-hop sharing, SPEC §2.9) and
``diagnostics``. A teammate whose pose is on the ground outside C is waiting there
(``DroneState.landed``): nobody to avoid.

A step runs when the drone's own pose arrives (so a command follows its pose by the compute
time, not by a timer's phase), in the node's control callback group; every other input is
taken from DDS by the step itself (``fire_env.ros_inputs``), so no message callback can hold
the loop up. Teammates are neighbours when their pose is fresh and within the detection
radius and its controller speaks (a fresh ``cmd_vel``): a teammate whose controller has gone
silent still flies there, so it stays an obstacle (collision and spatial safety, at rest,
with no water to spray) but no longer counts in the coverage; the diagnostics list both
(``neighbour_ids``, ``silent_ids``). A teammate whose pose has stopped (a cut radio link) is
taken to be where it was last seen, for ``lost_timeout_s``: every failsafe of this stack holds
a drone in place (the vehicle's command timeout, PX4's Hold on offboard loss), so it stays an
obstacle there, at rest with no water (``lost_ids``), instead of vanishing from its
teammates' barriers while it still hangs in the air (the ``link-cut`` fault case: 19 steps
of a collision with a drone held by its autopilot, docs/reliability.md). A teammate's map
is fused only while it is a neighbour. With ``state_dir`` the node keeps a checkpoint of its
local map and its commitment to fly home (``checkpoint``) every ``CHECKPOINT_PERIOD_S``, and
a restarted node resumes from it. A stale or missing own input (battery, water, unsafe
region) gives the safe hover (zero velocity, no spray) and a diagnostic saying which; a
watchdog sends the same when the pose stream stops.

Parameters: scenario sections ``grid``, ``fire``, ``regions``, ``controller``, ``energy``,
``charger``, ``sensing``, ``run``; ``drone`` (1-based), ``team_size``, ``input_timeout_s``
(own inputs), ``neighbour_timeout_s``, ``lost_timeout_s``, ``map_share_period_s``,
``plan_status_timeout_s`` (``home_status``), ``state_dir``, ``executor``.
"""

from __future__ import annotations

import math
import time
from pathlib import Path

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import TwistStamped
from rclpy.callback_groups import MutuallyExclusiveCallbackGroup
from sensor_msgs.msg import PointCloud2
from std_msgs.msg import Bool, Float32

from fire_env import messages as msg
from fire_env import wire
from fire_env.fire_model import FireParams
from fire_env.grid import GridParams
from fire_env.regions import RegionThresholds
from fire_env.ros_node import (NODE_OPTIONS, FleetNode, read_drone, read_param, read_sections,
                             read_team_size, run_node)
from fire_env.run import RunParams
from fire_env.sensing import SensingParams
from uav_density_controller import checkpoint
from uav_density_controller.controllers import DecentralizedController, DroneState, StepResult, \
    hover
from uav_density_controller.energy import straight_path
from uav_density_controller.home_status import (DEFAULT_PLAN_STATUS_TIMEOUT_S, HomeStatus,
                                                landed_outside)
from uav_density_controller.layers import climb_rate, in_transit, on_pad, transit_clear
from uav_density_controller.local_map import LocalMap, merge_own_scans
from uav_density_controller.params import ChargerParams, ControllerParams, EnergyParams
from fire_env.ros_inputs import Inputs

DEFAULT_INPUT_TIMEOUT_S = 0.5
DEFAULT_NEIGHBOUR_TIMEOUT_S = 1.0
# How long a teammate whose pose stopped stays an obstacle where it was last seen [s]: longer
# than a link cut that PX4 rides out in Hold and the bridge's reconnection (a few seconds),
# short enough that a drone that landed or crashed does not block its airspace for long.
DEFAULT_LOST_TIMEOUT_S = 10.0
# Own scans are shared merged, this often: 5 Hz instead of every 20 Hz step cuts each
# teammate's incoming messages by a quarter and the map bytes by ~4, for a delay (0.2 s)
# that is small beside the certainty's decay (τ = 5 s).
DEFAULT_SHARE_PERIOD_S = 0.2
# How often the controller's state is written to its checkpoint (with ``state_dir``) [s].
CHECKPOINT_PERIOD_S = 1.0

SECTIONS = {'run': RunParams, 'grid': GridParams, 'fire': FireParams,
            'regions': RegionThresholds, 'controller': ControllerParams,
            'energy': EnergyParams, 'charger': ChargerParams, 'sensing': SensingParams}


def step_figures(result: StepResult, **extra) -> dict:
    """The diagnostics of one step (SPEC §4: solve time, V, h_s, h_E, slack, what gave way)."""
    return {'status': result.status, 'reason': result.reason,
            'relaxed': ','.join(result.relaxed), 'active': ','.join(result.active),
            'clf_value': result.clf_value, 'clf_slack': result.clf_slack,
            'safety_value': result.safety_value, 'energy_value': result.energy_value,
            'solve_ms': result.solve_time_s * 1e3, 'solver': result.solver,
            'neighbours': result.neighbours, 'flow_ps': result.flow_ps,
            'vx_mps': float(result.velocity_mps[0]), 'vy_mps': float(result.velocity_mps[1]),
            **extra}


def level_of(result: StepResult) -> int:
    return 0 if result.status in ('ok', 'docked') else 1


class ControllerNode(FleetNode):
    """Drone ``drone``'s decentralized controller."""

    def __init__(self, **kwargs) -> None:
        super().__init__('controller', **NODE_OPTIONS, **kwargs)
        s = read_sections(self, SECTIONS)
        self.p, self.sensing, self.charger = s['controller'], s['sensing'], s['charger']
        self.dt = s['run'].dt_s
        self.grid = s['grid'].grid()
        self.drone = read_drone(self)
        self.team_size = read_team_size(self, drone=self.drone)
        self.input_timeout = read_param(self, 'input_timeout_s', DEFAULT_INPUT_TIMEOUT_S, float,
                                        lambda v: v > 0, 'a number > 0')
        self.neighbour_timeout = read_param(self, 'neighbour_timeout_s',
                                            DEFAULT_NEIGHBOUR_TIMEOUT_S, float,
                                            lambda v: v > 0, 'a number > 0')
        self.lost_timeout = read_param(self, 'lost_timeout_s', DEFAULT_LOST_TIMEOUT_S, float,
                                       lambda v: v >= self.neighbour_timeout,
                                       f'a number >= neighbour_timeout_s '
                                       f'({self.neighbour_timeout:g})')
        self.home = HomeStatus(self.drone, read_param(
            self, 'plan_status_timeout_s', DEFAULT_PLAN_STATUS_TIMEOUT_S, float,
            lambda v: v > 0, 'a number > 0'))
        fire = s['fire']
        self.controller = DecentralizedController(
            self.grid, s['regions'], fire.ambient_temperature_K, fire.spray_sigma_m, self.p,
            s['energy'], self.charger, self.sensing, team_size=self.team_size)
        self.map = LocalMap(self.grid, self.sensing.certainty_decay_s)
        self.teammates = [j for j in range(1, self.team_size + 1) if j != self.drone]
        self.last_velocity = np.zeros(2)
        self.last_step_s = -np.inf
        self.transit_clear = True      # no teammate of the transit layer right above
        self.share_period = read_param(self, 'map_share_period_s', DEFAULT_SHARE_PERIOD_S,
                                       float, lambda v: v >= 0, 'a number >= 0')
        self.to_share = []               # own scans not yet sent on local_map
        self.shared_at = -np.inf
        self.silent: list[int] = []      # teammates in range whose controller is silent
        self.lost: list[int] = []        # teammates whose pose stopped, where last seen
        self.neighbour_set: list[int] = []
        state_dir = read_param(self, 'state_dir', '', str)
        self.checkpoint_path = (Path(state_dir) / f'uav{self.drone}_controller.npz'
                                if state_dir else None)
        self.checkpointed_s = -np.inf
        self.resumed = ''
        if self.checkpoint_path is not None:
            self._resume()

        self.inputs = Inputs(self)
        inp = self.inputs
        inp.battery('battery', 'battery')
        inp.water('water', 'water')
        inp.path('path', 'charge_path', self.grid)
        inp.unsafe('unsafe', self.grid)
        inp.scans('thermal', 'thermal', self.grid, None)
        inp.records('planner', DiagnosticArray, 'planner_diagnostics', msg.RECORD_QOS)
        for j in self.teammates:
            inp.pose(f'pose{j}', f'/uav{j}/pose')
            inp.velocity(f'cmd{j}', f'/uav{j}/cmd_vel', max_speed_mps=self.p.max_speed_mps)
            inp.water(f'water{j}', f'/uav{j}/water')
            inp.battery(f'battery{j}', f'/uav{j}/battery')
            inp.scans(f'map{j}', f'/uav{j}/local_map', self.grid,
                      self.sensing.certainty_decay_s)
        control = MutuallyExclusiveCallbackGroup()
        # The own pose triggers the step: its callback is in the control group. It comes as
        # bytes, read by fire_env.wire (as the inputs are).
        self.create_subscription(msg.PoseStamped, 'pose', self._on_pose, msg.STREAM_QOS,
                                 callback_group=control, raw=True)
        self.pub_cmd = self.create_publisher(TwistStamped, 'cmd_vel', msg.STREAM_QOS)
        self.pub_flow = self.create_publisher(Float32, 'flow_cmd', msg.STREAM_QOS)
        self.pub_land = self.create_publisher(Bool, 'land_cmd', msg.STREAM_QOS)
        self.pub_map = self.create_publisher(PointCloud2, 'local_map', msg.STREAM_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, 'diagnostics', msg.RECORD_QOS)
        self.watchdog = self.create_timer(0.5 * self.input_timeout, self._watchdog,
                                          callback_group=control)
        self.steps = 0

    def _resume(self) -> None:
        found, why = checkpoint.load(self.checkpoint_path, self.drone, self.grid.shape,
                                     self.now_s())
        if found is None:
            self.get_logger().info(f'starting afresh: {why}')
            return
        checkpoint.restore(self.map, found)
        self.controller.returning = found.returning
        self.controller.descending = found.descending
        age = self.now_s() - found.saved_s
        self.resumed = f'{age:.1f} s old checkpoint'
        self.get_logger().info(f'resumed from its {self.resumed} ({self.checkpoint_path}): '
                               f'{int(np.isfinite(self.map.temperature).sum())} mapped cells, '
                               f'flying home: {found.returning}, '
                               f'on its way down to wait: {found.descending}')

    def _checkpoint(self, now: float) -> None:
        if self.checkpoint_path is None or now - self.checkpointed_s < CHECKPOINT_PERIOD_S:
            return
        self.checkpointed_s = now
        try:
            checkpoint.save(self.checkpoint_path, self.drone, now, self.map,
                            self.controller.returning, self.controller.descending)
        except OSError as exc:            # a full disk must not stop the drone
            self.get_logger().warning(f'checkpoint not written: {exc}',
                                      throttle_duration_sec=10.0)

    def _on_pose(self, raw: bytes) -> None:
        started = time.perf_counter()
        try:
            stamp, xy, z = msg.pose_position(wire.decode(raw, msg.PoseStamped))
        except msg.MessageError as exc:
            self.inputs.reject('pose', exc)
            return
        now = self.now_s()
        result, returning = self.step(now, xy, z)
        self.send(now, result, z, returning, pose_stamp=stamp,
                  step_ms=(time.perf_counter() - started) * 1e3)

    def _watchdog(self) -> None:
        """No own pose for longer than the input timeout: hover, and say so. Before its
        first step a node only says so: a (re)started controller must not hold the drone in
        place while the fallback pilot flies it home (``charger_planner.fallback``)."""
        now = self.now_s()
        if now - self.last_step_s > self.input_timeout:
            self.neighbour_set, self.silent, self.lost = [], [], []
            self.send(now, hover('stale input: pose'), None, self.controller.returning,
                      command=math.isfinite(self.last_step_s))

    def step(self, now: float, xy: np.ndarray, z: float) -> tuple[StepResult, bool]:
        """One control step at own measured position ``xy``; (result, returning)."""
        self.last_step_s = now
        self.neighbour_set, self.silent, self.lost = [], [], []   # until this step finds them
        inp, t_in = self.inputs, self.input_timeout
        battery, water = inp.get('battery', now, t_in), inp.get('water', now, t_in)
        unsafe = inp.get('unsafe', now, t_in)
        missing = [name for name, item in (('battery', battery), ('water', water),
                                           ('unsafe_region', unsafe)) if item is None]
        if missing:
            return hover('stale input: ' + ', '.join(missing)), self.controller.returning
        energy, docked, grounded = battery.value
        for m in inp.take('planner'):
            self.home.take(now, msg.diagnostics_values(m)[1])
        own = DroneState(xy, water.value, energy, self.last_velocity, docked,
                         self.controller.returning, in_transit=in_transit(z), number=self.drone,
                         grounded=grounded, plan_status=self.home.current(now),
                         landed=landed_outside(self.charger, xy, z, docked))
        for scan in inp.drain('thermal'):
            self.map.measure(scan)
            self.to_share.append(scan)
        neighbours = self.neighbours(now, xy)
        self.neighbour_set = sorted(neighbours)
        # A neighbour's ``returning`` is read from its altitude: in the transit layer.
        self.transit_clear = transit_clear(
            xy, [(n.position_m, n.returning) for n in neighbours.values()],
            self.p.collision_radius_m)
        for j in self.teammates:
            if j in neighbours:
                for scan in inp.drain(f'map{j}'):
                    self.map.fuse(scan)
            else:
                inp.discard(f'map{j}')       # one hop, in range only: never fused later
        path_item = inp.get('path', now)
        path = path_item.value if path_item is not None else straight_path(self.charger)
        result = self.controller.step(now, own, list(neighbours.values()), self.map,
                                      unsafe.value, path)
        self._checkpoint(now)
        return result, self.controller.returning

    def neighbours(self, now: float, xy: np.ndarray) -> dict[int, DroneState]:
        """Teammates with a fresh pose within the detection radius, by drone number.

        One whose commands have stopped (its controller is down) is kept as what it
        physically is, a drone holding its place: at rest and spraying nothing; its number
        goes to ``self.silent``. One whose pose stopped less than ``lost_timeout_s`` ago is
        kept the same way where it was last seen (``self.lost``, and ``self.silent`` too:
        it cooperates no more). One grounded by its battery failsafe is none: on the ground
        it is nobody to avoid, and its maps are not fused.
        """
        out = {}
        self.silent, self.lost = [], []
        d = self.sensing.detection_radius_m
        for j in self.teammates:
            pose = self.inputs.get(f'pose{j}', now, self.neighbour_timeout)
            lost = pose is None
            if lost:
                pose = self.inputs.get(f'pose{j}', now, self.lost_timeout)
                if pose is None:
                    continue
            xj, zj = pose.value
            if float(np.hypot(*(xj - xy))) > d:
                continue
            if lost:
                self.lost.append(j)
            # A lost teammate's last commands say nothing of what it does now.
            cmd = None if lost else self.inputs.get(f'cmd{j}', now, self.neighbour_timeout)
            water = None if lost else self.inputs.get(f'water{j}', now,
                                                      self.neighbour_timeout)
            battery = None if lost else self.inputs.get(f'battery{j}', now,
                                                        self.neighbour_timeout)
            # Docked from its battery (the pad charging it or holding it full), else from
            # its altitude; its energy only for who leaves the pads first (``pad_busy``).
            energy, docked, grounded = (battery.value if battery is not None
                                        else (math.nan, on_pad(zj), False))
            if grounded:
                continue          # down for good (battery failsafe): no neighbour, no maps
            if cmd is None:
                self.silent.append(j)
            out[j] = DroneState(xj, water.value if water is not None and cmd is not None
                                else 0.0, energy,
                                velocity_mps=cmd.value if cmd is not None else np.zeros(2),
                                docked=bool(docked), returning=in_transit(zj), number=j,
                                landed=landed_outside(self.charger, xj, zj, docked))
        return out

    def share(self, now: float) -> None:
        """Publish the own measurements since the last share (one hop: never others')."""
        rows, cols, temperature, certainty = merge_own_scans(self.to_share, now,
                                                             self.sensing.certainty_decay_s)
        self.to_share = []
        self.shared_at = now
        self.pub_map.publish(msg.make_cloud(now, {
            'x': self.grid.x_centres[cols], 'y': self.grid.y_centres[rows],
            'temperature': temperature, 'certainty': certainty}))

    def send(self, now: float, result: StepResult, z: float | None, returning: bool,
             command: bool = True, pose_stamp: float | None = None, **extra) -> None:
        """Publish the step's command (unless not ``command``), map share and diagnostics;
        with the ``pose_stamp`` the step was computed from, its latency: from that stamp to
        the command handed to DDS."""
        velocity = np.asarray(result.velocity_mps, dtype=float)
        if not np.isfinite(velocity).all():          # never: the controllers guarantee it
            result = hover('non-finite command replaced by hover')
            velocity = np.zeros(2)
        vz = (0.0 if z is None
              else climb_rate(z, returning, self.transit_clear, land=result.land))
        if command:
            self.pub_cmd.publish(msg.twist_message(now, velocity, vz))
            self.pub_land.publish(Bool(data=bool(result.land)))
            if pose_stamp is not None:
                extra['latency_ms'] = (self.now_s() - pose_stamp) * 1e3
            self.pub_flow.publish(Float32(data=float(result.flow_ps)))
        self.last_velocity = velocity
        if self.to_share and now - self.shared_at >= self.share_period:
            self.share(now)
        self.steps += 1
        if self.resumed:
            extra['resumed_from'] = self.resumed
        self.pub_diag.publish(msg.diagnostics_message(
            now, f'uav{self.drone}/controller', level_of(result), result.reason or result.status,
            step_figures(result, returning=returning, step=self.steps,
                         neighbour_ids=[j for j in self.neighbour_set if j not in self.silent],
                         silent_ids=[j for j in self.silent if j not in self.lost],
                         lost_ids=self.lost, **extra)))


def main(args: list[str] | None = None) -> int:
    return run_node(ControllerNode, 'Decentralized density controller of one quadcopter '
                    '(CLF/CBF program, OSQP/Clarabel).', args)


if __name__ == '__main__':
    raise SystemExit(main())
