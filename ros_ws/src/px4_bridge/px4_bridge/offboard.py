"""The bridge's side of PX4 offboard control: link, start sequence, setpoint stream, telemetry.

Plain Python over ``mavlink_link.UdpLink``; the ROS node (``bridge_node``) only feeds it
commands and publishes what it reads. Each ``tick(now)``:

1. takes every message from the autopilot (its HEARTBEAT: mode, armed; LOCAL_POSITION_NED;
   SYS_STATUS; EXTENDED_SYS_STATE; NAMED_VALUE_FLOAT ``water``; COMMAND_ACK; STATUSTEXT);
2. sends its own HEARTBEAT at 1 Hz (an onboard controller), so that a mavlink-server that
   waits for peers (VOXL 2) opens the link;
3. streams a velocity setpoint at ``setpoint_rate_hz``: the last command while it is younger
   than ``command_timeout_s``, else zero (hover); the geofence removes what would leave the
   domain; never NaN (``push`` sends one at once, for a command that just arrived);
4. at every link-up sets the autopilot's offboard timeout COM_OF_LOSS_T to
   ``offboard_loss_timeout_s`` and reads its failsafe COM_OBL_RC_ACT (``autopilot_params``),
   and reports both: how far a drone flies blind on its last setpoint when this stream stops
   is that timeout times its speed; it reads and reports the battery failsafe too
   (COM_LOW_BAT_ACT, BAT_EMERGEN_THR), with a warning when it would not land the drone;
5. runs the start sequence when asked (``start``): stream for ``stream_before_offboard_s``
   (and until the parameters are confirmed or given up on), then DO_SET_MODE OFFBOARD, then
   ARM, each retried until acknowledged, until the autopilot's heartbeat reads OFFBOARD and
   armed; ``hold`` and ``land`` end it, and ``stand_down`` (the autopilot's failsafe has the
   vehicle) for good.

The link is lost when no heartbeat came for ``link_timeout_s``; the client reports it, keeps
streaming (the autopilot's own failsafe decides), and, when heartbeats return while a mission
is on, runs the start sequence again. When PX4 leaves OFFBOARD by itself (its offboard-loss
failsafe), the client reports the mode it went to and, with a live stream, asks again.
"""

from __future__ import annotations

import dataclasses
import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

from fire_env.params import param, require_positive, require_range
from px4_bridge.autopilot_params import (EMERGENCY_BATTERY, LOW_BATTERY_ACTION,
                                         OFFBOARD_LOSS_ACTION, OFFBOARD_LOSS_TIMEOUT, Entry,
                                         ParamSync)
from px4_bridge.mavlink_link import UdpLink, load_signing_key
from px4_bridge.px4_params import OFFBOARD_LOSS_TIMEOUT_S, require_offboard_loss_timeout
from px4_bridge.px4_protocol import (AutoMode, Geofence, MainMode, custom_mode, is_armed,
                                     mode_name, ned_to_enu, setpoint_velocity,
                                     velocity_setpoint)

A = mavlink
# How long a command waits for its COMMAND_ACK before it is sent again [s].
ACK_RETRY_S = 0.5


@dataclasses.dataclass(frozen=True)
class OffboardParams:
    """One bridge's link to its autopilot."""

    target_system: int = param(1, '', 'MAVLink system id of the autopilot')
    system_id: int = param(1, '', 'own MAVLink system id (PX4 takes offboard setpoints from '
                                  'its own system, component 191+)')
    component_id: int = param(191, '', 'own MAVLink component id (191: onboard computer)')
    bind_host: str = param('0.0.0.0', '', 'address to listen on')
    port: int = param(14540, '', 'UDP port to listen on (PX4 SITL instance i: 14540 + i)')
    peer_host: str = param('', '', 'autopilot address to send to before it is heard '
                                   "('' : wait for it)")
    peer_port: int = param(14580, '', 'its port (PX4 SITL instance i: 14580 + i)')
    setpoint_rate_hz: float = param(20.0, 'Hz', 'velocity setpoints per second (PX4 > 2)')
    command_timeout_s: float = param(0.5, 's', 'a cmd_vel older than this streams as hover')
    stream_before_offboard_s: float = param(1.2, 's', 'setpoints streamed before OFFBOARD '
                                                      '(PX4 wants > 1 s)')
    link_timeout_s: float = param(2.0, 's', 'no heartbeat for this long: link lost')
    offboard_loss_timeout_s: float = param(
        OFFBOARD_LOSS_TIMEOUT_S, 's', "COM_OF_LOSS_T set on the autopilot at each link-up: "
        "how long it flies the last setpoint once this stream stops, before its failsafe "
        "(PX4's default: 1 s; 0: leave the autopilot's value)")
    signing_key_file: str = param('', '', 'MAVLink 2 signing key shared with the autopilot '
                                          "(32 bytes or 64 hex digits); '' : unsigned")

    def __post_init__(self) -> None:
        require_range('offboard.target_system', self.target_system, 1, 255)
        require_range('offboard.system_id', self.system_id, 1, 255)
        require_range('offboard.component_id', self.component_id, 0, 255)
        require_range('offboard.port', self.port, 0, 65535)
        require_range('offboard.peer_port', self.peer_port, 1, 65535)
        for name in ('command_timeout_s', 'stream_before_offboard_s', 'link_timeout_s'):
            require_positive(f'offboard.{name}', getattr(self, name))
        require_range('offboard.setpoint_rate_hz', self.setpoint_rate_hz, 2.0, 1000.0)
        require_offboard_loss_timeout('offboard.offboard_loss_timeout_s',
                                      self.offboard_loss_timeout_s, self.setpoint_rate_hz)


@dataclasses.dataclass
class Telemetry:
    """What the autopilot last said (NaN or None until it said it)."""

    position_enu: np.ndarray = dataclasses.field(default_factory=lambda: np.full(3, np.nan))
    velocity_enu: np.ndarray = dataclasses.field(default_factory=lambda: np.full(3, np.nan))
    position_s: float = -math.inf
    battery: float = math.nan
    water: float = math.nan
    landed: bool | None = None
    mode: int | None = None
    armed: bool = False


class OffboardClient:
    """The offboard side of one autopilot link; ``tick(now)`` at least at the setpoint rate."""

    def __init__(self, params: OffboardParams = OffboardParams(),
                 fence: Geofence | None = None) -> None:
        self.p = p = params
        peer = (p.peer_host, p.peer_port) if p.peer_host else None
        self.link = UdpLink((p.bind_host, p.port), peer, p.system_id, p.component_id)
        if p.signing_key_file:
            self.link.enable_signing(load_signing_key(p.signing_key_file))
        self.fence = fence
        self.telemetry = Telemetry()
        self.command: np.ndarray | None = None     # the last cmd_vel (ENU, m/s)
        self.climb = 0.0
        self.command_s = -math.inf
        self.pump: float | None = None             # asked for, 0..1
        self.pump_sent: float | None = None        # acknowledged
        self.pump_inflight: float | None = None
        self.active = False                        # a mission is on: keep it in OFFBOARD
        self.phase = 'idle'                        # idle, streaming, mode, arm, offboard
        self.phase_s = 0.0
        self.pending: dict[int, float] = {}        # command -> when it was last sent
        self.heartbeat_s = -math.inf               # autopilot's, on our clock
        self.next_heartbeat_s = 0.0
        self.next_setpoint_s = 0.0
        self.link_up = False
        self.streamed = 0
        self.reports: list[str] = []               # what happened, for diagnostics/logs
        self.last_setpoint = np.zeros(3)
        wanted = p.offboard_loss_timeout_s or None
        self.params = ParamSync([Entry(OFFBOARD_LOSS_TIMEOUT, A.MAV_PARAM_TYPE_REAL32, wanted),
                                 Entry(OFFBOARD_LOSS_ACTION, A.MAV_PARAM_TYPE_INT32),
                                 Entry(LOW_BATTERY_ACTION, A.MAV_PARAM_TYPE_INT32),
                                 Entry(EMERGENCY_BATTERY, A.MAV_PARAM_TYPE_REAL32)],
                                p.target_system)

    # -- what the node feeds it ------------------------------------------------------------------

    def set_command(self, velocity_enu: np.ndarray, climb_mps: float, now: float) -> None:
        """A cmd_vel: horizontal ENU velocity and climb rate. Non-finite: refused (hover)."""
        v = np.asarray(velocity_enu, dtype=float)
        if v.shape != (2,) or not (np.isfinite(v).all() and math.isfinite(climb_mps)):
            self.report('refused a non-finite command: hover')
            self.command, self.command_s = None, -math.inf
            return
        self.command, self.climb, self.command_s = v.copy(), float(climb_mps), now

    def push(self, now: float) -> None:
        """Send a setpoint now (a fresh command should not wait for the next stream tick);
        the stream's next one follows a full period later."""
        self._stream(now)
        self.next_setpoint_s = now + 1.0 / self.p.setpoint_rate_hz

    def set_pump(self, fraction: float) -> None:
        if math.isfinite(fraction):
            self.pump = min(1.0, max(0.0, float(fraction)))

    def start(self, now: float) -> None:
        """Begin (or resume) the mission: stream, OFFBOARD, arm."""
        self.active = True
        if self.phase == 'idle':
            self._enter('streaming', now)

    def hold(self, now: float) -> None:
        self.active = False
        self._enter('idle', now)
        self._send_command(A.MAV_CMD_DO_SET_MODE, now, A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                           MainMode.AUTO, AutoMode.LOITER)

    def stand_down(self, now: float) -> None:
        """Leave the vehicle to its autopilot for good (its failsafe has it): no more mode or
        arming requests; the setpoint stream goes on as hover."""
        self.active = False
        self._enter('idle', now)

    def land(self, now: float) -> None:
        self.active = False
        self._enter('idle', now)
        self._send_command(A.MAV_CMD_NAV_LAND, now)

    # -- one tick --------------------------------------------------------------------------------

    def tick(self, now: float) -> None:
        for message in self.link.receive():
            self._take(message, now)
        if self.link_up and now - self.heartbeat_s > self.p.link_timeout_s:
            self.link_up = False
            self.report(f'link lost: no heartbeat from system {self.p.target_system} for '
                        f'{self.p.link_timeout_s:g} s')
            if self.phase != 'idle':
                self._enter('streaming', now)      # start again when it comes back
        if now >= self.next_heartbeat_s:
            self.next_heartbeat_s = now + 1.0
            self.link.send(A.MAVLink_heartbeat_message(A.MAV_TYPE_ONBOARD_CONTROLLER,
                                                       A.MAV_AUTOPILOT_INVALID, 0, 0,
                                                       A.MAV_STATE_ACTIVE, 3))
        if now >= self.next_setpoint_s:
            self.next_setpoint_s = max(self.next_setpoint_s + 1.0 / self.p.setpoint_rate_hz,
                                       now)
            self._stream(now)
        if self.pump is not None and self.pump != self.pump_sent:
            self._send_command(A.MAV_CMD_DO_SET_ACTUATOR, now, self.pump)
        if self.link_up:
            self.params.tick(now, self.link.send)
            self.reports += self.params.reports
            self.params.reports.clear()
        self._sequence(now)

    @property
    def in_offboard(self) -> bool:
        t = self.telemetry
        return t.armed and t.mode == custom_mode(MainMode.OFFBOARD)

    def _stream(self, now: float) -> None:
        age = now - self.command_s
        velocity = setpoint_velocity(self.command, age, self.p.command_timeout_s)
        climb = self.climb if self.command is not None and 0 <= age <= \
            self.p.command_timeout_s else 0.0
        position = self.telemetry.position_enu[:2]
        if self.fence is not None and np.isfinite(position).all():
            velocity = self.fence.limit(position, velocity)
        self.last_setpoint = np.array([velocity[0], velocity[1], climb])
        if self.link.send(velocity_setpoint(int(now * 1e3), self.p.target_system, 1,
                                            velocity, climb)):
            self.streamed += 1

    def _sequence(self, now: float) -> None:
        """The start sequence, one step at a time, retried until the autopilot agrees."""
        if self.phase == 'streaming' and self.link_up and self.params.settled \
                and now - self.phase_s >= self.p.stream_before_offboard_s:
            self._enter('mode', now)
        if self.phase == 'mode':
            if self.telemetry.mode == custom_mode(MainMode.OFFBOARD):
                self._enter('arm', now)
            else:
                self._send_command(A.MAV_CMD_DO_SET_MODE, now,
                                   A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED, MainMode.OFFBOARD)
        if self.phase == 'arm':
            if self.telemetry.armed:
                self._enter('offboard', now)
                self.report('in OFFBOARD and armed')
            else:
                self._send_command(A.MAV_CMD_COMPONENT_ARM_DISARM, now, 1)
        if self.phase == 'offboard' and self.telemetry.mode != custom_mode(MainMode.OFFBOARD):
            name = mode_name(self.telemetry.mode) if self.telemetry.mode is not None else '?'
            self.report(f'the autopilot left OFFBOARD for {name}')
            self._enter('streaming' if self.active else 'idle', now)

    def _enter(self, phase: str, now: float) -> None:
        self.phase, self.phase_s = phase, now
        self.pending.clear()

    def _send_command(self, command: int, now: float, *params: float) -> None:
        """COMMAND_LONG, at most once per ACK_RETRY_S until it is acknowledged."""
        if now - self.pending.get(command, -math.inf) < ACK_RETRY_S:
            return
        values = [float(v) for v in params] + [0.0] * (7 - len(params))
        self.link.send(A.MAVLink_command_long_message(self.p.target_system, 1, command, 0,
                                                      *values))
        self.pending[command] = now
        if command == A.MAV_CMD_DO_SET_ACTUATOR:
            self.pump_inflight = float(params[0])

    # -- what the autopilot says -----------------------------------------------------------------

    def _take(self, m, now: float) -> None:
        if m.get_srcSystem() != self.p.target_system:
            return
        kind, t = m.get_type(), self.telemetry
        if kind == 'HEARTBEAT' and m.autopilot != A.MAV_AUTOPILOT_INVALID:
            self.heartbeat_s = now
            if not self.link_up:
                self.link_up = True
                self.report(f'link up: system {self.p.target_system} in '
                            f'{mode_name(m.custom_mode)}')
                self.params.restart()
            t.mode, t.armed = m.custom_mode, is_armed(m.base_mode)
        elif kind == 'LOCAL_POSITION_NED':
            values = (m.x, m.y, m.z, m.vx, m.vy, m.vz)
            if all(math.isfinite(v) for v in values):
                t.position_enu = np.array(ned_to_enu(m.x, m.y, m.z))
                t.velocity_enu = np.array(ned_to_enu(m.vx, m.vy, m.vz))
                t.position_s = now
        elif kind == 'SYS_STATUS' and 0 <= m.battery_remaining <= 100:
            t.battery = m.battery_remaining / 100.0
        elif kind == 'EXTENDED_SYS_STATE':
            t.landed = m.landed_state == A.MAV_LANDED_STATE_ON_GROUND
        elif kind == 'NAMED_VALUE_FLOAT' and m.name.rstrip('\x00') == 'water':
            if math.isfinite(m.value) and 0.0 <= m.value <= 1.0:
                t.water = float(m.value)
        elif kind == 'COMMAND_ACK':
            if m.command == A.MAV_CMD_DO_SET_ACTUATOR:
                # Accepted or refused, that value has had its answer: no more retries.
                self.pump_sent = self.pump_inflight
            if m.result == A.MAV_RESULT_ACCEPTED:
                self.pending.pop(m.command, None)
            else:
                self.report(f'command {m.command} refused (result {m.result})')
        elif kind == 'PARAM_VALUE':
            self.params.take(m)
        elif kind == 'STATUSTEXT':
            self.report(f'autopilot: {m.text}')

    def report(self, text: str) -> None:
        self.reports.append(text)

    def close(self) -> None:
        self.link.close()
