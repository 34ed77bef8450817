"""The MAVLink bridge node of one drone: cmd_vel and flow_cmd to PX4, telemetry back.

A thin adapter over ``offboard.OffboardClient``; the controller cannot tell it from the
built-in simulator's vehicle (``sim_vehicle``): it takes ``cmd_vel`` (TwistStamped, map
frame: linear.x/y the horizontal velocity, linear.z the climb rate that holds the flight
layer) and ``flow_cmd`` (Float32, tank fraction per second), and publishes ``pose``,
``battery`` (CHARGING while landed inside C), ``water`` and ``diagnostics`` (link, PX4 mode,
start sequence, the last events).

Services (std_srvs/Trigger): ``start`` (stream, OFFBOARD, arm), ``hold`` (PX4 Hold),
``land``. With ``autostart`` the mission's ``/mission/start`` starts it as well. It docks
like the built-in simulator's vehicle (``energy.docks``): in C and low on battery, out of
water or idle, it lands on its pad (NAV_LAND; PX4 disarms on the ground), and once charged
and commanded to move it runs the start sequence again. It waits on the ground the same way
outside C: once its controller's ``land_cmd`` (std_msgs/Bool) has said true for
``LAND_REQUEST_S`` (a lone or corrupt message lands no drone) and cmd_vel's descent has
brought the drone below ``LAND_BELOW_M``, it lands where it is (NAV_LAND), and once the
request is withdrawn and it is commanded to move it takes off again (the start sequence).
When the autopilot's battery
failsafe lands the drone outside C (AUTO.LAND at BAT_EMERGEN_THR, ``COM_LOW_BAT_ACT`` 2 or
3: the bridge reads both and warns when PX4's default 0, a warning only, is set), the bridge
stands down for good and its ``battery`` says NOT_CHARGING (grounded). A cmd_vel
older than ``command_timeout_s`` streams as hover, a setpoint that would leave the domain
loses its outward part (geofence), and a lost link is reported and recovered
(``offboard``).

Against real PX4 or PX4 SITL (``firefleet mission --backend px4``): ``origin_x_m``,
``origin_y_m`` say where the autopilot's local frame begins in the map (SITL: where the
vehicle was spawned); ``tank`` model integrates the pump's flow (and refills on the pad),
since PX4 reports no tank; ``world`` publishes ``true_pose`` and ``spray`` for the fire
simulator, from the autopilot's estimate and the pump: a real flight has no other truth.

Parameters: the scenario sections run, grid, controller, energy, charger; ``drone``; the link's
``port`` (default 14540 + drone − 1), ``peer_host`` ('' : wait to be spoken to),
``peer_port`` (14580 + drone − 1), ``target_system`` (drone), ``command_timeout_s``,
``link_timeout_s``, ``offboard_loss_timeout_s`` (COM_OF_LOSS_T it sets on the autopilot;
0: leave it), ``geofence_margin_m``, ``autostart``, ``signing_key_file``,
``origin_x_m``, ``origin_y_m``, ``tank`` (telemetry | model), ``world``.
"""

from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped
from sensor_msgs.msg import BatteryState
from std_msgs.msg import Float32, Header
from std_srvs.srv import Trigger

from fire_env import messages as msg
from fire_env.grid import GridParams
from fire_env.params import ParameterError
from fire_env.ros_inputs import Inputs
from fire_env.ros_node import (NODE_OPTIONS, FleetNode, read_drone, read_param, read_sections,
                               run_node, start_signal)
from fire_env.run import RunParams
from px4_bridge.autopilot_params import (EMERGENCY_BATTERY, LOW_BATTERY_ACTION,
                                         OFFBOARD_LOSS_ACTION, OFFBOARD_LOSS_TIMEOUT)
from px4_bridge.offboard import OffboardClient, OffboardParams
from px4_bridge.px4_protocol import (AutoMode, Geofence, MainMode, custom_mode, limit_speed,
                                     mode_name)
from uav_density_controller.energy import IDLE_SPEED_MPS, docks, ready
from uav_density_controller.params import ChargerParams, ControllerParams, EnergyParams

# The bridge's own tick: faster than the setpoint stream, so that a stream of 20 Hz is kept.
TICK_HZ = 50.0
# A land_cmd must say true this long before the bridge lands the drone [s]: six of the
# controller's 20 Hz requests, so that a lone or corrupt one (a Bool has no stamp) lands none.
LAND_REQUEST_S = 0.3
# Asked to land outside C, the controller's cmd_vel descends the drone in OFFBOARD, holding its
# place within its barriers; the bridge hands the last of the descent to PX4 below this [m].
LAND_BELOW_M = 0.5


class BridgeNode(FleetNode):
    """Drone ``drone``'s link to its PX4 autopilot."""

    def __init__(self, **kwargs) -> None:
        super().__init__('bridge', **NODE_OPTIONS, **kwargs)
        s = read_sections(self, {'run': RunParams, 'grid': GridParams,
                                 'controller': ControllerParams, 'energy': EnergyParams,
                                 'charger': ChargerParams})
        self.charger, self.p, self.energy = s['charger'], s['controller'], s['energy']
        # pose goes out at the scenario's rate (the controller steps on each one), from the
        # newest of PX4's 30 Hz LOCAL_POSITION_NED.
        self.pose_period = s['run'].dt_s
        self.pose_sent_s = self.water_sent_s = -math.inf
        grid = s['grid'].grid()
        self.drone = k = read_drone(self)
        defaults = OffboardParams()
        try:
            link = OffboardParams(
                target_system=read_param(self, 'target_system', k, int),
                port=read_param(self, 'port', defaults.port + k - 1, int),
                peer_host=read_param(self, 'peer_host', '', str),
                peer_port=read_param(self, 'peer_port', defaults.peer_port + k - 1, int),
                bind_host=read_param(self, 'bind_host', defaults.bind_host, str),
                command_timeout_s=read_param(self, 'command_timeout_s',
                                             defaults.command_timeout_s, float),
                link_timeout_s=read_param(self, 'link_timeout_s', defaults.link_timeout_s,
                                          float),
                offboard_loss_timeout_s=read_param(self, 'offboard_loss_timeout_s',
                                                   defaults.offboard_loss_timeout_s, float),
                signing_key_file=read_param(self, 'signing_key_file', '', str))
            self.origin = np.array([read_param(self, 'origin_x_m', 0.0, float),
                                    read_param(self, 'origin_y_m', 0.0, float)])
            if not np.isfinite(self.origin).all():
                raise ParameterError(f'origin_x_m, origin_y_m must be finite, got '
                                     f'{self.origin.tolist()}')
            # The fence is checked on the autopilot's own (local) positions.
            x_min, x_max, y_min, y_max = grid.bounds
            ox, oy = self.origin
            fence = Geofence(x_min - ox, x_max - ox, y_min - oy, y_max - oy,
                             read_param(self, 'geofence_margin_m', 0.1, float))
        except ValueError as exc:          # ParameterError is one
            raise ParameterError(str(exc)) from exc
        self.autostart = read_param(self, 'autostart', True, bool)
        self.world = read_param(self, 'world', False, bool)
        self.tank = read_param(self, 'tank', 'telemetry', str,
                               lambda v: v in ('telemetry', 'model'), 'telemetry or model')
        self.water_model = 1.0                  # the tank, with tank: model
        self.released_ps = 0.0
        self.tank_s: float | None = None
        try:
            self.client = OffboardClient(link, fence)
        except ValueError as exc:          # the signing key
            raise ParameterError(f'signing_key_file: {exc}') from exc
        except OSError as exc:
            raise ParameterError(f'port / signing_key_file: {link.bind_host}:{link.port}, '
                                 f'{link.signing_key_file!r}: {exc}') from exc
        self.reported = 0
        self.docking = False                   # landed (or landing) on the pad to charge
        self.grounded = False                  # landed outside C by the battery failsafe
        self.waiting = False                   # landed (or landing) outside C to wait
        self.land_asked_s = math.inf           # since when land_cmd has said true
        self.mission_started = False

        self.pub_pose = self.create_publisher(PoseStamped, 'pose', msg.STREAM_QOS)
        self.pub_battery = self.create_publisher(BatteryState, 'battery', msg.STREAM_QOS)
        self.pub_water = self.create_publisher(Float32, 'water', msg.STREAM_QOS)
        self.pub_diag = self.create_publisher(DiagnosticArray, 'diagnostics', msg.RECORD_QOS)
        if self.world:
            self.pub_true = self.create_publisher(PoseStamped, 'true_pose', msg.STREAM_QOS)
            self.pub_spray = self.create_publisher(Float32, 'spray', msg.STREAM_QOS)
        self.inputs = Inputs(self)
        self.inputs.rate('flow_cmd', 'flow_cmd')
        self.inputs.flag('land_cmd', 'land_cmd')
        # cmd_vel is forwarded the moment it arrives (one callback per command; taking it on
        # the next tick would add up to 20 ms before it reaches PX4).
        self.create_subscription(TwistStamped, 'cmd_vel', self._on_cmd, msg.STREAM_QOS)
        # The planner's fallback pilot, flown only while cmd_vel is stale (sim_vehicle too).
        self.inputs.velocity('fallback', 'fallback_cmd_vel', True, self.p.max_speed_mps)
        self.controller_cmd_s = -math.inf
        self.create_subscription(Header, '/mission/start', self._on_start, msg.LATCHED_QOS)
        for name, action in (('start', self.client.start), ('hold', self.client.hold),
                             ('land', self.client.land)):
            self.create_service(Trigger, name,
                                lambda request, response, action=action, name=name:
                                self._service(name, action, response))
        self.create_timer(1.0 / TICK_HZ, self._tick)
        self.create_timer(1.0, self._diagnose)
        self.last_position_s = -math.inf

    def _on_start(self, m: Header) -> None:
        # The first start only: a repeated one must not lift a docked drone off its pad.
        if self.autostart and not self.mission_started and start_signal(self, m):
            self.mission_started = True
            self.client.start(self.now_s())

    def _service(self, name: str, action, response: Trigger.Response) -> Trigger.Response:
        action(self.now_s())
        response.success = name != 'start' or self.client.link_up
        response.message = (f'{name}: link {"up" if self.client.link_up else "down"}, '
                            f'phase {self.client.phase}')
        return response

    def _on_cmd(self, m: TwistStamped) -> None:
        now = self.now_s()
        try:
            _, velocity, climb = msg.twist_velocity(m, 'cmd_vel', self.p.max_speed_mps)
        except msg.MessageError as exc:
            self.inputs.reject('cmd_vel', exc)
            return
        self.controller_cmd_s = now
        self.client.set_command(limit_speed(velocity, self.p.max_speed_mps), climb, now)
        self.client.push(now)

    def _tick(self) -> None:
        now, client = self.now_s(), self.client
        flow = self.inputs.get('flow_cmd', now, client.p.command_timeout_s)
        # flow_cmd is tank fraction per second; the pump's setting is its share of f_max.
        client.set_pump(flow.value / self.p.max_flow_ps if flow is not None else 0.0)
        if now - self.controller_cmd_s > client.p.command_timeout_s:
            fallback = self.inputs.get('fallback', now, client.p.command_timeout_s)
            if fallback is not None:
                velocity, climb = fallback.value
                client.set_command(limit_speed(velocity, self.p.max_speed_mps), climb, now)
        client.tick(now)
        self._update_tank(now)
        self._failsafe(now)
        self._dock(now)
        self._wait(now)
        self._publish(now)

    def map_position(self) -> np.ndarray:
        """The autopilot's position [m; map frame, ENU]: its local one plus the origin."""
        local = self.client.telemetry.position_enu
        return np.array([local[0] + self.origin[0], local[1] + self.origin[1], local[2]])

    def water(self) -> float:
        """The tank level: the vehicle's report, or (tank: model) the bridge's own."""
        return self.water_model if self.tank == 'model' else self.client.telemetry.water

    def _update_tank(self, now: float) -> None:
        """tank: model: the pump drains the tank while airborne; the pad refills it."""
        dt = 0.0 if self.tank_s is None else min(max(now - self.tank_s, 0.0), 0.2)
        self.tank_s = now
        t, c = self.client.telemetry, self.client
        airborne = t.landed is False and t.armed
        flow = (c.pump or 0.0) * self.p.max_flow_ps if airborne else 0.0
        self.released_ps = flow if self.water() > 0.0 else 0.0
        if self.tank != 'model':
            return
        if airborne:
            self.water_model = max(0.0, self.water_model - flow * dt)
        elif t.landed and np.isfinite(t.position_enu).all() \
                and self.charger.contains(*self.map_position()[:2]):
            self.water_model = min(1.0, self.water_model + self.energy.refill_rate_ps * dt)

    def emergency_level(self) -> float:
        """BAT_EMERGEN_THR as the autopilot holds it, else the scenario's emergency level."""
        held = self.client.params.value(EMERGENCY_BATTERY)
        return self.energy.emergency_energy if held is None else held

    def _failsafe(self, now: float) -> None:
        """The autopilot's battery failsafe took the drone down outside C: the bridge stands
        down for good (no more OFFBOARD requests), and the drone is grounded."""
        c, t = self.client, self.client.telemetry
        if self.grounded or self.docking or self.waiting or not math.isfinite(t.battery) \
                or t.battery > self.emergency_level():
            return
        landing = t.mode == custom_mode(MainMode.AUTO, AutoMode.LAND)
        if not (landing or (t.landed and not t.armed)):
            return
        x, y, _ = self.map_position()
        if self.charger.contains(x, y):
            return                              # on its pad it charges (``_dock``)
        self.grounded = True
        c.stand_down(now)
        c.report(f'battery failsafe: the autopilot lands at ({x:.2f}, {y:.2f}) with battery '
                 f'{t.battery:.2f} <= {EMERGENCY_BATTERY} {self.emergency_level():g}; '
                 f'the bridge stands down')

    def _dock(self, now: float) -> None:
        """Charging: in C and low, out of water, or idle, land on the pad (the built-in
        simulator's rule, ``energy.docks``); charged and commanded to move, take off again."""
        c, t = self.client, self.client.telemetry
        if not (np.isfinite(t.position_enu).all() and math.isfinite(t.battery)):
            return
        water = self.water() if math.isfinite(self.water()) else 1.0
        command = self.command_now(now)
        in_c = self.charger.contains(*self.map_position()[:2])
        if self.grounded:
            return
        if c.phase == 'offboard' and docks(t.battery, water, command, in_c, self.energy):
            c.report(f'docking: battery {t.battery:.2f}, water {water:.2f}')
            c.land(now)
            self.docking = True
        elif self.docking and t.landed and not t.armed \
                and ready(t.battery, water, self.energy) and np.hypot(*command) > IDLE_SPEED_MPS:
            c.report('charged: taking off')
            self.docking = False
            c.start(now)

    def command_now(self, now: float) -> np.ndarray:
        """The controller's horizontal command while fresh, else zero (standing still)."""
        c = self.client
        fresh = c.command is not None and now - c.command_s <= c.p.command_timeout_s
        return c.command if fresh else np.zeros(2)

    def _wait(self, now: float) -> None:
        """Waiting on the ground outside C (``land_cmd``, the way home closed): land where
        it is; withdrawn and commanded to move, take off again. Its battery failsafe still
        has the last word (``_failsafe``: a drone at the emergency level stays down)."""
        c, t = self.client, self.client.telemetry
        if self.grounded or self.docking or not np.isfinite(t.position_enu).all():
            return
        request = self.inputs.get('land_cmd', now, c.p.command_timeout_s)
        asked = request is not None and request.value
        self.land_asked_s = min(self.land_asked_s, now) if asked else math.inf
        land = asked and now - self.land_asked_s >= LAND_REQUEST_S
        moving = float(np.hypot(*self.command_now(now))) > IDLE_SPEED_MPS
        x, y, z = self.map_position()
        if c.phase == 'offboard' and land and z < LAND_BELOW_M \
                and not self.charger.contains(x, y):
            c.report(f'no safe way home: landing at ({x:.2f}, {y:.2f}) to wait, battery '
                     f'{t.battery:.2f}')
            c.land(now)
            self.waiting = True
        elif self.waiting and t.landed and not t.armed and not asked and moving:
            c.report('a way home: taking off')
            self.waiting = False
            c.start(now)

    def _publish(self, now: float) -> None:
        t = self.client.telemetry
        if t.position_s > self.last_position_s and np.isfinite(t.position_enu).all() \
                and now - self.pose_sent_s >= self.pose_period - 1e-3:
            self.last_position_s, self.pose_sent_s = t.position_s, now
            x, y, z = self.map_position()
            self.pub_pose.publish(msg.pose_message(now, x, y, z))
            if self.world:
                self.pub_true.publish(msg.pose_message(now, x, y, z))
                self.pub_spray.publish(Float32(data=float(self.released_ps)))
            if math.isfinite(t.battery):
                docked = bool(t.landed) and self.charger.contains(x, y)
                self.pub_battery.publish(msg.battery_message(
                    now, t.battery, docked, t.battery >= 0.999,
                    grounded=self.grounded and bool(t.landed)))
        # The tank at the scenario's rate too, as the built-in vehicle sends it, not at every
        # tick (50 Hz): each message wakes the drone's controller, the monitor and the station.
        if math.isfinite(self.water()) and now - self.water_sent_s >= self.pose_period - 1e-3:
            self.water_sent_s = now
            self.pub_water.publish(Float32(data=float(self.water())))

    def _diagnose(self) -> None:
        c, t = self.client, self.client.telemetry
        events = c.reports[self.reported:]
        self.reported = len(c.reports)
        for text in events:
            self.get_logger().info(text)
        level = 0 if c.link_up and (c.phase in ('idle', 'offboard')) else 1
        self.pub_diag.publish(msg.diagnostics_message(
            self.now_s(), f'uav{self.drone}/bridge', level,
            events[-1] if events else ('link up' if c.link_up else 'no link'),
            {'link_up': c.link_up, 'phase': c.phase,
             'mode': mode_name(t.mode) if t.mode is not None else '',
             'armed': t.armed, 'setpoints_sent': c.streamed,
             'setpoint_vx_mps': float(c.last_setpoint[0]),
             'setpoint_vy_mps': float(c.last_setpoint[1]),
             'setpoint_vz_mps': float(c.last_setpoint[2]),
             # What the autopilot holds (-1: it has not said).
             'offboard_loss_timeout_s': _or_minus_one(c.params.value(OFFBOARD_LOSS_TIMEOUT)),
             'offboard_loss_action': _or_minus_one(c.params.value(OFFBOARD_LOSS_ACTION)),
             'low_battery_action': _or_minus_one(c.params.value(LOW_BATTERY_ACTION)),
             'emergency_battery': _or_minus_one(c.params.value(EMERGENCY_BATTERY)),
             'grounded': self.grounded, 'waiting': self.waiting}))

    def close(self) -> None:
        self.client.close()


def _or_minus_one(value: float | None) -> float:
    return -1.0 if value is None else float(value)


def main(args: list[str] | None = None) -> int:
    return run_node(BridgeNode, 'MAVLink offboard bridge of one quadcopter to its PX4 '
                    'autopilot (or SITL, or the PX4-like simulator).', args)


if __name__ == '__main__':
    raise SystemExit(main())
