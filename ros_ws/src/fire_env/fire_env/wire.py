"""The stream messages every loop takes, read from their serialized (CDR) bytes.

Why: rclpy builds a taken message as its generated Python class, one checked property
setter per field: about 25 µs for a PoseStamped here, eight to ten times what reading the
same bytes with ``struct`` costs (``firefleet bench messages``). A drone's controller takes some 25
poses, velocities, tank levels and batteries a step; with ten drones on one 2-core machine
that building was a large part of every controller's step (docs/ros.md).

Read here: PoseStamped, TwistStamped, Float32 and BatteryState in plain little-endian CDR
(encapsulation 0x0001: XCDR1, as Fast DDS writes them on x86 and ARM), where a primitive is
aligned to its own size counted from the end of the 4-byte encapsulation header. Any other
representation (big-endian, XCDR2) goes to rclpy's own deserializer, so a peer that writes
one is still understood. A reading is a view with the message's attribute paths
(``m.header.stamp.sec``, ``m.pose.position.x``), so the checks of ``fire_env.messages`` read
either; a buffer too short or malformed raises ``MessageError`` with the type's name.
BatteryState's view has its fixed fields only (its cell lists, location and serial number
come after them and are not read: nothing here uses them).
"""

from __future__ import annotations

import struct
from types import SimpleNamespace as View
from typing import Any, Callable

from geometry_msgs.msg import PoseStamped, TwistStamped
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import BatteryState
from std_msgs.msg import Float32

from fire_env.messages import MessageError

# Encapsulation header of plain little-endian CDR (XCDR1), then the two option bytes.
CDR_LE = b'\x00\x01'
BODY = 4                                   # offsets of the body count from here
_STAMP_AND_LENGTH = struct.Struct('<iII')  # header.stamp.sec, .nanosec, frame_id's length
_SEVEN_DOUBLES = struct.Struct('<7d')
_SIX_DOUBLES = struct.Struct('<6d')
_FLOAT = struct.Struct('<f')
# BatteryState's fixed part after its header: 7 float32, 3 uint8, 1 bool.
_BATTERY = struct.Struct('<7f3B?')


def _aligned(offset: int, size: int) -> int:
    return (offset + size - 1) & -size


def _header(raw: bytes) -> tuple[View, int]:
    """The std_msgs/Header at the body's start, and the body offset after it."""
    sec, nanosec, length = _STAMP_AND_LENGTH.unpack_from(raw, BODY)
    start = BODY + 12
    # A CDR string's length counts its terminating NUL.
    if length < 1 or start + length > len(raw) or raw[start + length - 1] != 0:
        raise ValueError(f'frame_id of {length} bytes does not fit')
    frame_id = raw[start:start + length - 1].decode('utf-8')
    return View(stamp=View(sec=sec, nanosec=nanosec), frame_id=frame_id), 12 + length


def _pose(raw: bytes) -> View:
    header, offset = _header(raw)
    px, py, pz, ox, oy, oz, ow = _SEVEN_DOUBLES.unpack_from(raw, BODY + _aligned(offset, 8))
    return View(header=header, pose=View(position=View(x=px, y=py, z=pz),
                                         orientation=View(x=ox, y=oy, z=oz, w=ow)))


def _twist(raw: bytes) -> View:
    header, offset = _header(raw)
    lx, ly, lz, ax, ay, az = _SIX_DOUBLES.unpack_from(raw, BODY + _aligned(offset, 8))
    return View(header=header, twist=View(linear=View(x=lx, y=ly, z=lz),
                                          angular=View(x=ax, y=ay, z=az)))


def _float32(raw: bytes) -> View:
    return View(data=_FLOAT.unpack_from(raw, BODY)[0])


def _battery(raw: bytes) -> View:
    header, offset = _header(raw)
    (voltage, temperature, current, charge, capacity, design_capacity, percentage, status,
     health, technology, present) = _BATTERY.unpack_from(raw, BODY + _aligned(offset, 4))
    return View(header=header, voltage=voltage, temperature=temperature, current=current,
                charge=charge, capacity=capacity, design_capacity=design_capacity,
                percentage=percentage, power_supply_status=status,
                power_supply_health=health, power_supply_technology=technology,
                present=present)


READERS: dict[type, Callable[[bytes], View]] = {
    PoseStamped: _pose, TwistStamped: _twist, Float32: _float32, BatteryState: _battery}


def readable(kind: type) -> bool:
    """Whether messages of ``kind`` are read here (else taken as rclpy builds them)."""
    return kind in READERS


def decode(raw: bytes, kind: type) -> Any:
    """The message of type ``kind`` in the serialized bytes ``raw``: a view where the bytes
    are plain little-endian CDR, else the message rclpy deserializes."""
    try:
        if raw[:2] == CDR_LE:
            return READERS[kind](raw)
        return deserialize_message(raw, kind)
    # UnicodeDecodeError is a ValueError; rclpy's deserializer raises RuntimeErrors.
    except (struct.error, ValueError, IndexError, RuntimeError) as exc:
        raise MessageError(f'{kind.__name__}: {len(raw)} serialized bytes that do not '
                           f'decode ({exc})') from exc
