"""PX4 over MAVLink: the facts the bridge and the PX4-like vehicle simulator share (SPEC §5).

Plain Python (pymavlink's message definitions); no ROS, no sockets.

Frames. The stack's map frame is ENU (REP 103: x east, y north, z up); PX4's local frame is
NED (x north, y east, z down): (x, y, z)_ENU = (y, x, −z)_NED, and the same for velocities.

Velocity setpoints go in SET_POSITION_TARGET_LOCAL_NED (id 84) in MAV_FRAME_LOCAL_NED with a
type mask that ignores position, acceleration and yaw: 3527 (1479 with a yaw rate). PX4
reports its mode in HEARTBEAT.custom_mode: main mode in bits 16–23, sub mode in bits 24–31;
it is armed when base_mode has MAV_MODE_FLAG_SAFETY_ARMED (128).
"""

from __future__ import annotations

import dataclasses
import enum
import math

import numpy as np
from pymavlink.dialects.v20 import common as mavlink

_IGNORE = {name: getattr(mavlink, f'POSITION_TARGET_TYPEMASK_{name}_IGNORE')
           for name in ('X', 'Y', 'Z', 'VX', 'VY', 'VZ', 'AX', 'AY', 'AZ', 'YAW', 'YAW_RATE')}
# Velocity only: position, acceleration, yaw and yaw rate ignored.
VELOCITY_MASK = sum(_IGNORE[k] for k in ('X', 'Y', 'Z', 'AX', 'AY', 'AZ', 'YAW', 'YAW_RATE'))
# Velocity and yaw rate.
VELOCITY_YAW_RATE_MASK = VELOCITY_MASK & ~_IGNORE['YAW_RATE']


SetpointMessage = mavlink.MAVLink_set_position_target_local_ned_message


class MainMode(enum.IntEnum):
    """PX4's main modes (custom_mode bits 16–23)."""

    MANUAL = 1
    ALTCTL = 2
    POSCTL = 3
    AUTO = 4
    ACRO = 5
    OFFBOARD = 6
    STABILIZED = 7
    RATTITUDE = 8


class AutoMode(enum.IntEnum):
    """PX4's AUTO sub modes (custom_mode bits 24–31)."""

    READY = 1
    TAKEOFF = 2
    LOITER = 3          # 'Hold' in QGroundControl: where the offboard-loss failsafe goes
    MISSION = 4
    RTL = 5
    LAND = 6


def custom_mode(main: MainMode, sub: int = 0) -> int:
    """HEARTBEAT.custom_mode of a PX4 mode."""
    return (int(main) << 16) | (int(sub) << 24)


def decode_custom_mode(value: int) -> tuple[int, int]:
    """(main, sub) of a HEARTBEAT.custom_mode."""
    return (value >> 16) & 0xFF, (value >> 24) & 0xFF


def mode_name(value: int) -> str:
    """'OFFBOARD', 'AUTO.LOITER', … ('MODE(main.sub)' for a mode PX4 does not define)."""
    main, sub = decode_custom_mode(value)
    try:
        name = MainMode(main).name
    except ValueError:
        return f'MODE({main}.{sub})'
    if main == MainMode.AUTO and sub:
        try:
            return f'{name}.{AutoMode(sub).name}'
        except ValueError:
            return f'{name}.{sub}'
    return name


def is_armed(base_mode: int) -> bool:
    return bool(base_mode & mavlink.MAV_MODE_FLAG_SAFETY_ARMED)


def enu_to_ned(x: float, y: float, z: float) -> tuple[float, float, float]:
    return y, x, -z


def ned_to_enu(north: float, east: float, down: float) -> tuple[float, float, float]:
    return east, north, -down


@dataclasses.dataclass(frozen=True)
class Geofence:
    """The domain a setpoint may not push a drone out of (map frame, ENU) [m].

    ``margin_m``: within this distance of an edge (or beyond it) the outward component of a
    velocity is dropped; the inward one stands, so a drone that drifted out can come back.
    """

    x_min: float
    x_max: float
    y_min: float
    y_max: float
    margin_m: float = 0.1

    def __post_init__(self) -> None:
        values = (self.x_min, self.x_max, self.y_min, self.y_max, self.margin_m)
        if not all(math.isfinite(v) for v in values):
            raise ValueError(f'geofence bounds must be finite, got {values}')
        if not (self.x_min < self.x_max and self.y_min < self.y_max):
            raise ValueError(f'geofence needs x_min < x_max and y_min < y_max, got {values}')
        if not 0.0 <= 2 * self.margin_m < min(self.x_max - self.x_min, self.y_max - self.y_min):
            raise ValueError(f'geofence margin_m {self.margin_m} must be >= 0 and leave room '
                             'inside the fence')

    def limit(self, position: np.ndarray, velocity: np.ndarray) -> np.ndarray:
        """``velocity`` (2-D, ENU) without what would carry ``position`` out of the fence.

        A non-finite position or velocity gives zero velocity: hover is the safe command.
        """
        p = np.asarray(position, dtype=float)
        v = np.array(velocity, dtype=float)
        if p.shape != (2,) or v.shape != (2,) or not (np.isfinite(p).all()
                                                     and np.isfinite(v).all()):
            return np.zeros(2)
        low = (self.x_min + self.margin_m, self.y_min + self.margin_m)
        high = (self.x_max - self.margin_m, self.y_max - self.margin_m)
        for k in range(2):
            if (p[k] >= high[k] and v[k] > 0.0) or (p[k] <= low[k] and v[k] < 0.0):
                v[k] = 0.0
        return v


def velocity_setpoint(time_boot_ms: int, target_system: int, target_component: int,
                      velocity_enu: np.ndarray, climb_mps: float,
                      yaw_rate: float | None = None) -> SetpointMessage:
    """SET_POSITION_TARGET_LOCAL_NED for a horizontal ENU velocity and a climb rate (up > 0).

    ``yaw_rate`` [rad/s, NED: clockwise seen from above] is sent only when given. Non-finite
    inputs become a zero setpoint (hover), never a NaN on the wire.
    """
    v = np.asarray(velocity_enu, dtype=float)
    values = [float(v[0]), float(v[1]), float(climb_mps)]
    if not all(math.isfinite(c) for c in values) or (yaw_rate is not None
                                                     and not math.isfinite(yaw_rate)):
        values, yaw_rate = [0.0, 0.0, 0.0], (None if yaw_rate is None else 0.0)
    vn, ve, vd = enu_to_ned(*values)
    return mavlink.MAVLink_set_position_target_local_ned_message(
        time_boot_ms & 0xFFFFFFFF, target_system, target_component,
        mavlink.MAV_FRAME_LOCAL_NED,
        VELOCITY_MASK if yaw_rate is None else VELOCITY_YAW_RATE_MASK,
        0.0, 0.0, 0.0, vn, ve, vd, 0.0, 0.0, 0.0, 0.0, 0.0 if yaw_rate is None else yaw_rate)


def limit_speed(velocity: np.ndarray, max_speed_mps: float) -> np.ndarray:
    """``velocity`` scaled down to at most ``max_speed_mps``, its direction kept."""
    v = np.asarray(velocity, dtype=float)
    speed = float(np.hypot(*v))
    return v * (max_speed_mps / speed) if speed > max_speed_mps else v


def setpoint_velocity(command: np.ndarray | None, age_s: float, timeout_s: float) -> np.ndarray:
    """The velocity to stream: the last command while it is younger than ``timeout_s``, else
    zero (hover), as PX4 itself would do once its offboard stream is lost."""
    if command is None or not (math.isfinite(age_s) and 0.0 <= age_s <= timeout_s):
        return np.zeros(2)
    v = np.asarray(command, dtype=float)
    return v.copy() if v.shape == (2,) and np.isfinite(v).all() else np.zeros(2)
