"""A vehicle that speaks MAVLink the way PX4 does in offboard control (SPEC §5).

What a client sees, as from PX4 SITL on its offboard API port:

* HEARTBEAT at 1 Hz: quadrotor (2), autopilot PX4 (12), base_mode with the custom-mode flag
  (and 128 when armed), custom_mode AUTO.LOITER when idle;
* LOCAL_POSITION_NED at 30 Hz, SYS_STATUS and BATTERY_STATUS (battery) and
  EXTENDED_SYS_STATE (landed state) at 1 Hz, NAMED_VALUE_FLOAT ``water`` (the tank) at 2 Hz;
* PARAM_VALUE for every PARAM_SET, PARAM_REQUEST_READ and PARAM_REQUEST_LIST, of the
  parameters it has (bytewise-encoded, as PX4): ``COM_OF_LOSS_T`` (the offboard timeout,
  0..60 s, settable), ``COM_OBL_RC_ACT`` (5, Hold: the only offboard-loss failsafe it flies;
  a set to another value is answered with 5), ``COM_LOW_BAT_ACT`` (the battery failsafe:
  0 warning only, 2 Land, 3 Return then Land; this vehicle lands for 2 and 3, ``low_battery_
  action``) and ``BAT_EMERGEN_THR`` (the emergency level, ``emergency_battery``);
* at or below BAT_EMERGEN_THR in the air, with COM_LOW_BAT_ACT 2 or 3, it switches to
  AUTO.LAND where it is (a STATUSTEXT says so), lands and disarms, as PX4's failsafe does
  at the emergency level; at that level it refuses to arm and to enter OFFBOARD (PX4 does
  not arm with a critical or emergency battery);
* COMMAND_ACK for every COMMAND_LONG: DO_SET_MODE (176), COMPONENT_ARM_DISARM (400),
  NAV_TAKEOFF (22), NAV_LAND (21), DO_SET_ACTUATOR (187: actuator 1 is the pump, 0..1), and
  SET_MESSAGE_INTERVAL / REQUEST_MESSAGE (accepted); anything else UNSUPPORTED;
* OFFBOARD is refused (TEMPORARILY_REJECTED) unless setpoints are streaming; once in OFFBOARD,
  SET_POSITION_TARGET_LOCAL_NED velocity setpoints are tracked with a first-order lag and
  motion noise; when they stop for COM_OF_LOSS_T (``offboard_loss_s`` at start, 1 s as in
  PX4) the vehicle falls back to AUTO.LOITER (Hold: PX4's COM_OBL_RC_ACT = 5) and says so
  in a STATUSTEXT;
* landed and disarmed on the charging pad (``pad_enu_m``, ``pad_radius_m``), it charges and
  refills;
* with a signing key, MAVLink 2 signing: it signs what it sends and ignores anything unsigned
  or signed with another key.

Frames: the simulator keeps NED like PX4; ``true_position_enu`` gives the world's view.
Plain Python (numpy, pymavlink, a UDP socket); ``step(now)`` does one tick (the caller
keeps the rate: a node's timer, a test's loop).
"""

from __future__ import annotations

import dataclasses
import math
import time
from typing import Any

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from fire_env.params import ParameterError, param, require_positive, require_range
from px4_bridge.autopilot_params import (EMERGENCY_BATTERY, LOW_BATTERY_ACTION,
                                         LOW_BATTERY_ACTIONS, LOW_BATTERY_LANDS,
                                         OFFBOARD_LOSS_ACTION,
                                         OFFBOARD_LOSS_TIMEOUT, decode, encode, param_id,
                                         read_id)
from px4_bridge.mavlink_link import UdpLink, load_signing_key
from px4_bridge.px4_params import OFFBOARD_LOSS_TIMEOUT_MAX_S
from px4_bridge.px4_protocol import AutoMode, MainMode, custom_mode, enu_to_ned, ned_to_enu
from uav_density_controller.params import ChargerParams, ControllerParams, EnergyParams

A = mavlink
# base_mode PX4 reports when disarmed: custom mode enabled, auto, guided, stabilize (SPEC §5).
BASE_MODE = 29
LANDED_STATES = {True: A.MAV_LANDED_STATE_ON_GROUND, False: A.MAV_LANDED_STATE_IN_AIR}
# Hold and the end of a takeoff steer back to their point at this rate [1/s].
HOLD_GAIN_PS = 1.5
# COM_OBL_RC_ACT: Hold, the one offboard-loss failsafe this vehicle flies.
HOLD_ACTION = 5


@dataclasses.dataclass
class SimParameter:
    """One of the vehicle's parameters: its MAV_PARAM_TYPE, value, and the range a
    PARAM_SET may move it in."""

    param_type: int
    value: float
    low: float
    high: float


@dataclasses.dataclass(frozen=True)
class Px4SimParams:
    """A PX4-like vehicle: its link, its dynamics, its battery and tank."""

    system_id: int = param(1, '', 'MAVLink system id (PX4 SITL instance i: i + 1)')
    host: str = param('127.0.0.1', '', 'address to bind and to send to')
    port: int = param(14580, '', 'own UDP port (PX4 SITL instance i: 14580 + i)')
    client_port: int = param(14540, '', 'offboard API port it sends to (14540 + i)')
    velocity_tau_s: float = param(0.15, 's', 'first-order lag from setpoint to velocity')
    max_speed_mps: float = param(5.0, 'm/s', 'largest horizontal speed it flies')
    motion_diffusion_m2ps: float = param(0.001, 'm²/s', 'motion noise D_m per axis')
    offboard_loss_s: float = param(1.0, 's', 'COM_OF_LOSS_T: setpoint gap before Hold')
    takeoff_speed_mps: float = param(1.0, 'm/s', 'climb rate of AUTO.TAKEOFF')
    land_speed_mps: float = param(0.5, 'm/s', 'descent rate of AUTO.LAND')
    hover_drain_ps: float = param(0.002, '1/s', 'battery used per second in the air')
    motion_drain_ps2_m2: float = param(0.004, 's/m²', 'battery used per second per (m/s)²')
    pump_flow_ps: float = param(0.05, '1/s', 'tank fraction sprayed per second at full pump')
    start_enu_m: tuple[float, float, float] = param((0.0, 0.0, 0.0), 'm',
                                                    'start position (ENU, on the ground)')
    start_battery: float = param(1.0, '', 'battery at start, fraction')
    pad_enu_m: tuple[float, float] = param((0.0, 0.0), 'm', 'centre of the charging pad area')
    pad_radius_m: float = param(0.0, 'm', 'its radius (0: no charging)')
    charge_rate_ps: float = param(0.5, '1/s', 'battery gained per second landed, disarmed, '
                                             'on the pad')
    refill_rate_ps: float = param(0.5, '1/s', 'tank refilled per second on the pad')
    low_battery_action: int = param(2, '', 'COM_LOW_BAT_ACT (0, 2, 3; PX4 ships 0): with 2 '
                                    'or 3 it lands at the emergency level')
    emergency_battery: float = param(0.05, '', "BAT_EMERGEN_THR: the emergency level "
                                     "(PX4's default 0.05)")
    seed: int = param(0, '', 'motion noise seed')
    signing_key_file: str = param('', '', 'MAVLink 2 signing key (32 bytes or 64 hex '
                                          "digits); '' : unsigned")

    def __post_init__(self) -> None:
        require_range('px4_sim.system_id', self.system_id, 1, 255)
        for name in ('velocity_tau_s', 'max_speed_mps', 'offboard_loss_s',
                     'takeoff_speed_mps', 'land_speed_mps'):
            require_positive(f'px4_sim.{name}', getattr(self, name))
        require_range('px4_sim.start_battery', self.start_battery, 0.0, 1.0)
        require_range('px4_sim.offboard_loss_s', self.offboard_loss_s, 0.0,
                      OFFBOARD_LOSS_TIMEOUT_MAX_S)
        if self.low_battery_action not in LOW_BATTERY_ACTIONS:
            raise ParameterError(f'px4_sim.low_battery_action must be one of '
                                 f'{sorted(LOW_BATTERY_ACTIONS)}, got {self.low_battery_action!r}')
        require_range('px4_sim.emergency_battery', self.emergency_battery, 0.0, 1.0)


def scenario_physics(controller: ControllerParams, energy: EnergyParams,
                     charger: ChargerParams) -> dict[str, Any]:
    """The ``Px4SimParams`` fields a scenario sets: top speed, motion noise, battery costs,
    pump, the pad's size and its charge and refill rates. (Where the pad is depends on the
    vehicle's local frame, so the caller gives ``pad_enu_m``.)"""
    return {'max_speed_mps': controller.max_speed_mps,
            'motion_diffusion_m2ps': controller.motion_diffusion_m2ps,
            'hover_drain_ps': energy.hover_cost, 'motion_drain_ps2_m2': energy.motion_cost,
            'pump_flow_ps': controller.max_flow_ps, 'pad_radius_m': charger.radius_m,
            'charge_rate_ps': energy.charge_rate_ps, 'refill_rate_ps': energy.refill_rate_ps,
            'emergency_battery': energy.emergency_energy}


class Px4Sim:
    """One simulated PX4 vehicle on its own UDP port."""

    def __init__(self, params: Px4SimParams = Px4SimParams()) -> None:
        self.p = p = params
        self.link = UdpLink((p.host, p.port), (p.host, p.client_port), system_id=p.system_id,
                            component_id=A.MAV_COMP_ID_AUTOPILOT1)
        if p.signing_key_file:
            self.link.enable_signing(load_signing_key(p.signing_key_file))
        self.rng = np.random.default_rng(p.seed)
        self.position = np.array(enu_to_ned(*p.start_enu_m), dtype=float)    # NED [m]
        self.position[2] = min(self.position[2], 0.0)
        self.velocity = np.zeros(3)                                          # NED [m/s]
        self.setpoint = np.zeros(3)
        self.setpoint_s = -math.inf
        self.armed = False
        self.mode = custom_mode(MainMode.AUTO, AutoMode.LOITER)
        self.hold_at: np.ndarray | None = None     # where Hold keeps it (None: on the ground)
        self.takeoff_altitude_m = 2.0
        self.battery = float(p.start_battery)
        self.water = 1.0
        self.pump = 0.0
        self.released_ps = 0.0                    # tank fraction sprayed per second, last tick
        self.world_holds = False                  # True: the link runs, time stands still
        self.started_s = time.monotonic()
        self.last_step_s: float | None = None
        self.next_s = {'heartbeat': 0.0, 'position': 0.0, 'status': 0.0, 'water': 0.0}
        self.params = {
            OFFBOARD_LOSS_TIMEOUT: SimParameter(A.MAV_PARAM_TYPE_REAL32, float(p.offboard_loss_s),
                                                0.0, OFFBOARD_LOSS_TIMEOUT_MAX_S),
            OFFBOARD_LOSS_ACTION: SimParameter(A.MAV_PARAM_TYPE_INT32, float(HOLD_ACTION),
                                               HOLD_ACTION, HOLD_ACTION),
            LOW_BATTERY_ACTION: SimParameter(A.MAV_PARAM_TYPE_INT32,
                                             float(p.low_battery_action), 0, 3),
            EMERGENCY_BATTERY: SimParameter(A.MAV_PARAM_TYPE_REAL32, float(p.emergency_battery),
                                            0.0, 1.0)}
        self.events: list[str] = []           # what it told the client, for tests and logs

    # -- the world's view ------------------------------------------------------------------------

    @property
    def true_position_enu(self) -> np.ndarray:
        return np.array(ned_to_enu(*self.position))

    @property
    def on_pad(self) -> bool:
        """Landed inside the charging area."""
        x, y, _ = self.true_position_enu
        cx, cy = self.p.pad_enu_m
        return self.landed and math.hypot(x - cx, y - cy) <= self.p.pad_radius_m

    @property
    def landed(self) -> bool:
        return self.position[2] >= -0.05 and abs(self.velocity[2]) < 0.1

    def in_mode(self, main: MainMode, sub: int = 0) -> bool:
        return self.mode == custom_mode(main, sub)

    @property
    def offboard_loss_s(self) -> float:
        """COM_OF_LOSS_T now [s]."""
        return self.params[OFFBOARD_LOSS_TIMEOUT].value

    @property
    def battery_emergency(self) -> bool:
        """At or below BAT_EMERGEN_THR with a battery failsafe that lands (COM_LOW_BAT_ACT 2
        or 3)."""
        return (int(self.params[LOW_BATTERY_ACTION].value) in LOW_BATTERY_LANDS
                and self.battery <= self.params[EMERGENCY_BATTERY].value)

    def hold(self) -> None:
        """AUTO.LOITER at the present position (PX4's Hold)."""
        self.mode = custom_mode(MainMode.AUTO, AutoMode.LOITER)
        self.hold_at = None if self.landed else self.position.copy()

    # -- one tick --------------------------------------------------------------------------------

    def step(self, now: float | None = None) -> None:
        now = time.monotonic() if now is None else now
        dt = 0.0 if self.last_step_s is None else min(now - self.last_step_s, 0.2)
        self.last_step_s = now
        for message in self.link.receive():
            self.handle(message, now)
        if self.in_mode(MainMode.OFFBOARD) and now - self.setpoint_s > self.offboard_loss_s:
            self.hold()
            self.say(A.MAV_SEVERITY_WARNING, 'Failsafe: offboard signal lost, holding')
        if self.armed and not self.landed and self.battery_emergency \
                and not self.in_mode(MainMode.AUTO, AutoMode.LAND):
            self.mode = custom_mode(MainMode.AUTO, AutoMode.LAND)
            self.say(A.MAV_SEVERITY_CRITICAL, 'Failsafe: battery emergency, landing')
        if dt > 0.0 and not self.world_holds:
            self.advance(dt)
        self.telemetry(now)

    def advance(self, dt: float) -> None:
        p = self.p
        target = np.zeros(3)
        if not self.armed:
            self.velocity[:] = 0.0
            self.released_ps = 0.0
            if self.on_pad:
                self.battery = min(1.0, self.battery + p.charge_rate_ps * dt)
                self.water = min(1.0, self.water + p.refill_rate_ps * dt)
            return
        if self.in_mode(MainMode.OFFBOARD):
            target = self.setpoint.copy()
            speed = math.hypot(target[0], target[1])
            if speed > p.max_speed_mps:
                target[:2] *= p.max_speed_mps / speed
        elif self.in_mode(MainMode.AUTO, AutoMode.TAKEOFF):
            # Up at the climb rate, slowing over the last metre, then Hold there.
            remaining = self.takeoff_altitude_m + self.position[2]
            target[2] = -min(p.takeoff_speed_mps, max(0.05, HOLD_GAIN_PS * remaining))
            if remaining <= 0.02:
                self.hold()
        elif self.in_mode(MainMode.AUTO, AutoMode.LAND):
            target[2] = p.land_speed_mps
        elif self.hold_at is not None:
            # AUTO.LOITER (Hold): back to the point where it began holding.
            target = np.clip(HOLD_GAIN_PS * (self.hold_at - self.position), -p.max_speed_mps,
                             p.max_speed_mps)
        self.velocity += (target - self.velocity) * min(1.0, dt / p.velocity_tau_s)
        noise = self.rng.normal(size=3) * math.sqrt(2.0 * p.motion_diffusion_m2ps * dt)
        noise[2] = 0.0
        airborne = self.position[2] < -0.05 or self.velocity[2] < 0.0
        self.position += self.velocity * dt + (noise if airborne else 0.0)
        if self.position[2] > 0.0:            # the ground
            self.position[2] = 0.0
            self.velocity[2] = min(self.velocity[2], 0.0)
            self.velocity[:2] = 0.0
            if self.in_mode(MainMode.AUTO, AutoMode.LAND):
                self.armed = False
                self.hold()
        if airborne:
            speed2 = float(self.velocity[0] ** 2 + self.velocity[1] ** 2)
            self.battery = max(0.0, self.battery - (p.hover_drain_ps + p.motion_drain_ps2_m2
                                                    * speed2) * dt)
        flow = min(self.pump * p.pump_flow_ps * dt, self.water) if airborne else 0.0
        self.water -= flow
        self.released_ps = flow / dt

    # -- what the client sends ------------------------------------------------------------------

    def handle(self, m, now: float) -> None:
        kind = m.get_type()
        if kind == 'SET_POSITION_TARGET_LOCAL_NED':
            if m.target_system not in (0, self.p.system_id):
                return
            if m.coordinate_frame != A.MAV_FRAME_LOCAL_NED:
                return                         # PX4 takes LOCAL_NED and BODY_NED only
            v = np.array([m.vx, m.vy, m.vz], dtype=float)
            if np.isfinite(v).all():
                self.setpoint = v
                self.setpoint_s = now
        elif kind == 'COMMAND_LONG' and m.target_system in (0, self.p.system_id):
            self.command(m)
        elif kind in ('PARAM_SET', 'PARAM_REQUEST_READ', 'PARAM_REQUEST_LIST') \
                and m.target_system in (0, self.p.system_id):
            self.parameter(m)

    def parameter(self, m) -> None:
        """The parameter protocol: every request answered with PARAM_VALUE (the value held
        after a set, taken or not); an unknown name gets no answer, as from PX4."""
        names = list(self.params)
        kind = m.get_type()
        if kind == 'PARAM_REQUEST_LIST':
            asked = names
        elif kind == 'PARAM_REQUEST_READ' and m.param_index >= 0:
            asked = names[m.param_index:m.param_index + 1]
        else:
            name = read_id(m.param_id)
            asked = [name] if name in self.params else []
        if kind == 'PARAM_SET' and asked:
            entry = self.params[asked[0]]
            value = decode(m.param_value, m.param_type)
            if m.param_type == entry.param_type and math.isfinite(value) \
                    and entry.low <= value <= entry.high:
                entry.value = value
        for name in asked:
            entry = self.params[name]
            self.link.send(A.MAVLink_param_value_message(
                param_id(name), encode(entry.value, entry.param_type), entry.param_type,
                len(names), names.index(name)))

    def command(self, m) -> None:
        result = A.MAV_RESULT_UNSUPPORTED
        c = m.command
        if c == A.MAV_CMD_DO_SET_MODE:
            result = self.set_mode(int(m.param1), int(m.param2), int(m.param3))
        elif c == A.MAV_CMD_COMPONENT_ARM_DISARM:
            if m.param1 >= 0.5:
                if self.battery_emergency:
                    result = A.MAV_RESULT_DENIED
                else:
                    self.armed, result = True, A.MAV_RESULT_ACCEPTED
            elif self.landed or int(m.param2) == 21196:       # 21196: force
                self.armed, result = False, A.MAV_RESULT_ACCEPTED
            else:
                result = A.MAV_RESULT_DENIED
        elif c == A.MAV_CMD_NAV_TAKEOFF:
            if not self.armed:
                result = A.MAV_RESULT_DENIED
            else:
                if math.isfinite(m.param7) and m.param7 > 0:
                    self.takeoff_altitude_m = float(m.param7)
                self.mode = custom_mode(MainMode.AUTO, AutoMode.TAKEOFF)
                result = A.MAV_RESULT_ACCEPTED
        elif c == A.MAV_CMD_NAV_LAND:
            self.mode = custom_mode(MainMode.AUTO, AutoMode.LAND)
            result = A.MAV_RESULT_ACCEPTED
        elif c == A.MAV_CMD_DO_SET_ACTUATOR:
            if math.isfinite(m.param1) and 0.0 <= m.param1 <= 1.0:
                self.pump, result = float(m.param1), A.MAV_RESULT_ACCEPTED
            else:
                result = A.MAV_RESULT_DENIED
        elif c in (A.MAV_CMD_SET_MESSAGE_INTERVAL, A.MAV_CMD_REQUEST_MESSAGE):
            result = A.MAV_RESULT_ACCEPTED
        self.link.send(A.MAVLink_command_ack_message(c, result, 0, 0, m.get_srcSystem(),
                                                     m.get_srcComponent()))

    def set_mode(self, base: int, main: int, sub: int) -> int:
        if not base & A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED:
            return A.MAV_RESULT_UNSUPPORTED
        if main == MainMode.OFFBOARD:
            if self.battery_emergency:
                return A.MAV_RESULT_DENIED                   # the failsafe keeps it down
            if (self.last_step_s or 0.0) - self.setpoint_s > self.offboard_loss_s:
                return A.MAV_RESULT_TEMPORARILY_REJECTED      # no setpoint stream: PX4 refuses
            self.mode = custom_mode(MainMode.OFFBOARD)
            return A.MAV_RESULT_ACCEPTED
        if main == MainMode.AUTO and sub == AutoMode.LOITER:
            self.hold()
            return A.MAV_RESULT_ACCEPTED
        if main == MainMode.AUTO and sub in (AutoMode.LAND, AutoMode.TAKEOFF):
            self.mode = custom_mode(MainMode.AUTO, sub)
            return A.MAV_RESULT_ACCEPTED
        return A.MAV_RESULT_UNSUPPORTED

    # -- what it sends ---------------------------------------------------------------------------

    def say(self, severity: int, text: str) -> None:
        self.events.append(text)
        self.link.send(A.MAVLink_statustext_message(severity, text.encode()[:50]))

    def _due(self, key: str, now: float, rate_hz: float) -> bool:
        if now < self.next_s[key]:
            return False
        self.next_s[key] = max(self.next_s[key] + 1.0 / rate_hz, now)
        return True

    def telemetry(self, now: float) -> None:
        link, boot_ms = self.link, int((now - self.started_s) * 1e3) & 0xFFFFFFFF
        if self._due('heartbeat', now, 1.0):
            base = BASE_MODE | (A.MAV_MODE_FLAG_SAFETY_ARMED if self.armed else 0)
            state = A.MAV_STATE_ACTIVE if self.armed else A.MAV_STATE_STANDBY
            link.send(A.MAVLink_heartbeat_message(A.MAV_TYPE_QUADROTOR, A.MAV_AUTOPILOT_PX4,
                                                  base, self.mode, state, 3))
        if self._due('position', now, 30.0):
            x, y, z = self.position
            vx, vy, vz = self.velocity
            link.send(A.MAVLink_local_position_ned_message(boot_ms, x, y, z, vx, vy, vz))
        if self._due('status', now, 1.0):
            remaining = int(round(self.battery * 100))
            link.send(A.MAVLink_sys_status_message(0, 0, 0, 0, 16000, -1, remaining,
                                                   0, 0, 0, 0, 0, 0))
            link.send(A.MAVLink_battery_status_message(
                0, A.MAV_BATTERY_FUNCTION_ALL, A.MAV_BATTERY_TYPE_LIPO, 2500,
                [16000] + [65535] * 9, -1, -1, -1, remaining))
            link.send(A.MAVLink_extended_sys_state_message(A.MAV_VTOL_STATE_UNDEFINED,
                                                           LANDED_STATES[self.landed]))
        if self._due('water', now, 2.0):
            link.send(A.MAVLink_named_value_float_message(boot_ms, b'water', self.water))

    def close(self) -> None:
        self.link.close()
