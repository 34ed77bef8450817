"""The messages the nodes take, read from their serialized (CDR) bytes.

Why: rclpy builds a taken message as its generated Python class, one checked property
setter per field: about 25 µs for a PoseStamped here, eight to ten times what reading the
same bytes with ``struct`` costs (``firefleet bench messages``). A drone's controller takes
some 25 poses, velocities, tank levels and batteries a step; with ten drones on one 2-core
machine that building was a large part of every controller's step (docs/ros.md).

Read here: PoseStamped, TwistStamped, Float32, BatteryState, PointCloud2, OccupancyGrid,
Image and DiagnosticArray in plain little-endian CDR (encapsulation 0x0001: XCDR1, as Fast
DDS writes them on x86 and ARM), where a primitive is aligned to its own size counted from
the end of the 4-byte encapsulation header. Any other representation (big-endian, XCDR2)
goes to rclpy's own deserializer, so a peer that writes one is still understood. A reading
is a view with the message's attribute paths (``m.header.stamp.sec``,
``m.pose.position.x``), so the checks of ``fire_env.messages`` read either; a buffer too
short or malformed raises ``MessageError`` with the type's name.
BatteryState's view has its fixed fields only (its cell lists, location and serial number
come after them and are not read: nothing here uses them). The ``data`` of a
PointCloud2, an OccupancyGrid or an Image is a ``memoryview`` of the bytes taken (of signed
bytes for the grid's int8 cells), not a copy (rclpy's is an ``array.array``): the scans, the
unsafe region and the temperature field are a drone's largest messages, and their readers
in ``fire_env.messages`` take them with one ``numpy`` call.
"""

from __future__ import annotations

import struct
from types import SimpleNamespace as View
from typing import Any, Callable

from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import OccupancyGrid
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import BatteryState, Image, PointCloud2
from std_msgs.msg import Float32

from fire_env.messages import MessageError

# Encapsulation header of plain little-endian CDR (XCDR1), then the two option bytes.
CDR_LE = b'\x00\x01'
BODY = 4                                   # offsets of the body count from here
_STAMP = struct.Struct('<iI')               # header.stamp.sec, .nanosec
_SEVEN_DOUBLES = struct.Struct('<7d')
_SIX_DOUBLES = struct.Struct('<6d')
_FLOAT = struct.Struct('<f')
# BatteryState's fixed part after its header: 7 float32, 3 uint8, 1 bool.
_BATTERY = struct.Struct('<7f3B?')
_UINT32 = struct.Struct('<I')
# PointCloud2 after its fields: point_step, row_step, data's length; a PointField after its
# name: offset, datatype (then 3 bytes of padding), count.
_CLOUD_SIZES = struct.Struct('<3I')
_POINT_FIELD = struct.Struct('<IB3xI')
# OccupancyGrid's MapMetaData: map_load_time (sec, nanosec), resolution, width, height; then
# its origin, a Pose, at the next multiple of 8.
_MAP_META = struct.Struct('<iIfII')
_TWO_UINT32 = struct.Struct('<2I')         # height, width; Image's step, data's length


def _aligned(offset: int, size: int) -> int:
    return (offset + size - 1) & -size


def _string(raw: bytes, offset: int, what: str) -> tuple[str, int]:
    """The CDR string at body ``offset`` (its length aligned to 4), and the offset after it."""
    offset = _aligned(offset, 4)
    (length,) = _UINT32.unpack_from(raw, BODY + offset)
    start = BODY + offset + 4
    # A CDR string's length counts its terminating NUL.
    if length < 1 or start + length > len(raw) or raw[start + length - 1] != 0:
        raise ValueError(f'{what} of {length} bytes does not fit')
    return raw[start:start + length - 1].decode('utf-8'), offset + 4 + length


def _header(raw: bytes) -> tuple[View, int]:
    """The std_msgs/Header at the body's start, and the body offset after it."""
    sec, nanosec = _STAMP.unpack_from(raw, BODY)
    frame_id, offset = _string(raw, 8, 'frame_id')
    return View(stamp=View(sec=sec, nanosec=nanosec), frame_id=frame_id), offset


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


def _sequence(raw: bytes, start: int, length: int, what: str) -> memoryview:
    """``length`` bytes of a sequence's data from absolute offset ``start``, not copied."""
    if start + length > len(raw):
        raise ValueError(f'{what} of {length} bytes does not fit')
    return memoryview(raw)[start:start + length]


def _count(raw: bytes, offset: int, least: int, what: str) -> tuple[int, int]:
    """A sequence's length at body ``offset`` and the offset after it; a length the rest of
    the buffer cannot hold (``least`` bytes an element) is refused before a loop over it."""
    offset = _aligned(offset, 4)
    (count,) = _UINT32.unpack_from(raw, BODY + offset)
    if least * count > len(raw) - BODY - offset - 4:
        raise ValueError(f'{count} {what} do not fit')
    return count, offset + 4


def _cloud(raw: bytes) -> View:
    header, offset = _header(raw)
    offset = _aligned(offset, 4)
    height, width = _TWO_UINT32.unpack_from(raw, BODY + offset)
    # Each field takes at least 16 bytes (an empty name, offset, datatype, count).
    count, offset = _count(raw, offset + 8, 16, 'fields')
    fields = []
    for _ in range(count):
        name, offset = _string(raw, offset, 'a field name')
        offset = _aligned(offset, 4)
        at, datatype, n = _POINT_FIELD.unpack_from(raw, BODY + offset)
        offset += 12
        fields.append(View(name=name, offset=at, datatype=datatype, count=n))
    is_bigendian = bool(raw[BODY + offset])
    offset = _aligned(offset + 1, 4)
    point_step, row_step, length = _CLOUD_SIZES.unpack_from(raw, BODY + offset)
    start = BODY + offset + 12
    data = _sequence(raw, start, length, 'data')
    return View(header=header, height=height, width=width, fields=fields,
                is_bigendian=is_bigendian, point_step=point_step, row_step=row_step,
                data=data, is_dense=bool(raw[start + length]))     # IndexError: cut short


def _occupancy(raw: bytes) -> View:
    header, offset = _header(raw)
    offset = _aligned(offset, 4)
    sec, nanosec, resolution, width, height = _MAP_META.unpack_from(raw, BODY + offset)
    offset = _aligned(offset + 20, 8)
    px, py, pz, ox, oy, oz, ow = _SEVEN_DOUBLES.unpack_from(raw, BODY + offset)
    offset += 56
    (length,) = _UINT32.unpack_from(raw, BODY + offset)
    data = _sequence(raw, BODY + offset + 4, length, 'data').cast('b')     # int8 cells
    origin = View(position=View(x=px, y=py, z=pz), orientation=View(x=ox, y=oy, z=oz, w=ow))
    return View(header=header, data=data, info=View(
        map_load_time=View(sec=sec, nanosec=nanosec), resolution=resolution, width=width,
        height=height, origin=origin))


def _image(raw: bytes) -> View:
    header, offset = _header(raw)
    offset = _aligned(offset, 4)
    height, width = _TWO_UINT32.unpack_from(raw, BODY + offset)
    encoding, offset = _string(raw, offset + 8, 'encoding')
    is_bigendian = raw[BODY + offset]                   # uint8, straight after the string
    offset = _aligned(offset + 1, 4)
    step, length = _TWO_UINT32.unpack_from(raw, BODY + offset)
    return View(header=header, height=height, width=width, encoding=encoding,
                is_bigendian=is_bigendian, step=step,
                data=_sequence(raw, BODY + offset + 8, length, 'data'))


def _diagnostics(raw: bytes) -> View:
    header, offset = _header(raw)
    # A status takes at least 21 bytes (level, three empty strings, no values); a KeyValue 10.
    count, offset = _count(raw, offset, 21, 'statuses')
    statuses = []
    for _ in range(count):
        level = raw[BODY + offset:BODY + offset + 1]          # a ROS byte: bytes of one
        if not level:
            raise ValueError('a status cut short')
        name, offset = _string(raw, offset + 1, 'a status name')
        message, offset = _string(raw, offset, 'a status message')
        hardware_id, offset = _string(raw, offset, 'a hardware id')
        n, offset = _count(raw, offset, 10, 'values')
        values = []
        for _ in range(n):
            key, offset = _string(raw, offset, 'a key')
            value, offset = _string(raw, offset, 'a value')
            values.append(View(key=key, value=value))
        statuses.append(View(level=level, name=name, message=message,
                             hardware_id=hardware_id, values=values))
    return View(header=header, status=statuses)


READERS: dict[type, Callable[[bytes], View]] = {
    PoseStamped: _pose, TwistStamped: _twist, Float32: _float32, BatteryState: _battery,
    PointCloud2: _cloud, OccupancyGrid: _occupancy, Image: _image,
    DiagnosticArray: _diagnostics}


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
