"""Bad messages of every type the stack exchanges, for fault injection and the tests.

``corrupt_message(type_name, kind, stamp_s, grid, topic)`` builds one message of the topic's
own type (DDS matches by type, so garbage must be well-typed to reach a reader) that is
wrong in the way ``kind`` says:

* ``nan``    a non-finite number where a number is read;
* ``size``   a payload whose length disagrees with its declared shape (a cloud, image or
  grid), an empty path or status list; for fixed-size messages a non-finite orientation
  or similar field that the readers must not trip on;
* ``frame``  a frame other than ``map``;
* ``absurd`` finite but impossible values: a position 10⁶ m away, a battery of 700 %, a
  velocity of 10⁴ m/s, a temperature below 0 K.

A Bool (``land_cmd``) cannot be malformed: every kind is a spurious request to land, which
the vehicles must survive (a flying drone touches down only after its descent; the bridge
lands only on a request held for ``bridge_node.LAND_REQUEST_S``).

Every kind of every type is what a reader must refuse or survive (tests/test_faults.py
decodes each with ``fire_env.messages`` and checks it is refused or harmless).
"""

from __future__ import annotations

import math

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import OccupancyGrid, Path
from sensor_msgs.msg import BatteryState, Image, PointCloud2
from std_msgs.msg import Bool, Float32, Header

from fire_env import messages as m
from fire_env.grid import Grid

FAR_M = 1.0e6             # "absurd" distance [m]
WRONG_FRAME = 'odom'

TYPES = {
    'geometry_msgs/msg/PoseStamped': PoseStamped,
    'geometry_msgs/msg/TwistStamped': TwistStamped,
    'std_msgs/msg/Float32': Float32,
    'sensor_msgs/msg/PointCloud2': PointCloud2,
    'sensor_msgs/msg/BatteryState': BatteryState,
    'nav_msgs/msg/Path': Path,
    'sensor_msgs/msg/Image': Image,
    'nav_msgs/msg/OccupancyGrid': OccupancyGrid,
    'diagnostic_msgs/msg/DiagnosticArray': DiagnosticArray,
    'std_msgs/msg/Header': Header,
    'std_msgs/msg/Bool': Bool,
}


def message_type(type_name: str) -> type:
    try:
        return TYPES[type_name]
    except KeyError:
        raise ValueError(f'no message type {type_name!r} in this stack') from None


def corrupt_message(type_name: str, kind: str, stamp_s: float, grid: Grid, topic: str = ''):
    """One bad message of ``type_name`` (see the module docstring for ``kind``)."""
    build = _BUILDERS[message_type(type_name)]
    message = build(kind, stamp_s, grid, topic)
    if kind == 'frame' and isinstance(message, Header):
        message.frame_id = WRONG_FRAME
    elif kind == 'frame' and hasattr(message, 'header'):
        message.header.frame_id = WRONG_FRAME
    return message


def _pose(kind, now, grid, topic):
    x, y = grid.x_centres[grid.nx // 2], grid.y_centres[grid.ny // 2]
    message = m.pose_message(now, x, y, 2.0)
    if kind == 'nan':
        message.pose.position.x = math.nan
    elif kind == 'size':
        message.pose.orientation.w = math.nan
        message.pose.position.z = math.inf
    elif kind == 'absurd':
        message.pose.position.x = message.pose.position.y = FAR_M
    return message


def _twist(kind, now, grid, topic):
    message = m.twist_message(now, np.zeros(2))
    if kind == 'nan':
        message.twist.linear.y = math.nan
    elif kind == 'size':
        message.twist.angular.z = math.inf
        message.twist.linear.z = math.nan
    elif kind == 'absurd':
        message.twist.linear.x = 1.0e4
    return message


def _float(kind, now, grid, topic):
    return Float32(data={'nan': math.nan, 'size': math.inf, 'frame': -1.0,
                         'absurd': 1.0e9}.get(kind, math.nan))


def _battery(kind, now, grid, topic):
    message = m.battery_message(now, 0.5, False, False)
    if kind == 'nan':
        message.percentage = math.nan
    elif kind == 'size':
        message.cell_voltage = [math.nan] * 3
        message.percentage = -0.5
    elif kind == 'absurd':
        message.percentage = 7.0
        message.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_CHARGING
    return message


def _cloud(kind, now, grid, topic):
    x, y = grid.x_centres[: 3], grid.y_centres[: 3]
    columns = {'x': x, 'y': y, 'temperature': np.full(3, 400.0), 'certainty': np.ones(3)}
    if kind == 'nan':
        columns['temperature'] = np.full(3, math.nan)
        columns['certainty'] = np.full(3, math.nan)
    elif kind == 'absurd':
        columns['x'] = np.full(3, FAR_M)
        columns['temperature'] = np.full(3, -1.0e9)
        columns['certainty'] = np.full(3, 50.0)
    message = m.make_cloud(now, columns)
    if kind == 'size':
        message.width = 1000                      # 3 points' bytes for 1000 declared
    return message


def _path(kind, now, grid, topic):
    if kind == 'size':
        return Path(header=m.header(now))
    points = np.array([[grid.x_centres[0], grid.y_centres[0]]])
    if kind == 'nan':
        points = np.array([[math.nan, 0.0]])
    elif kind == 'absurd':
        points = np.array([[FAR_M, -FAR_M]])
    return m.path_message(now, points)


def _image(kind, now, grid, topic):
    field = np.full(grid.shape, 300.0)
    if kind == 'nan':
        field[0, 0] = math.nan
    elif kind == 'absurd':
        field[:] = -1.0e9
    message = m.temperature_image(grid, field, now)
    if kind == 'size':
        message.width = grid.nx + 7
    return message


def _occupancy(kind, now, grid, topic):
    message = m.unsafe_grid(grid, np.zeros(grid.shape), now)
    if kind == 'nan':
        message.info.resolution = math.nan
    elif kind == 'size':
        message.data = message.data[: len(message.data) // 2]
    elif kind == 'absurd':
        message.info.origin.position.x = FAR_M
    return message


def _diagnostics(kind, now, grid, topic):
    # A status named as the drone's controller would name it (uavI/controller), wrong inside.
    parts = topic.strip('/').split('/')
    name = f'{parts[0]}/controller' if parts and parts[0].startswith('uav') else 'fire_env'
    if kind in ('size', 'frame'):
        return DiagnosticArray(header=m.header(now), status=[])
    value = 'nan' if kind == 'nan' else '1e12'
    keys = ('step', 'step_ms', 'vx_mps', 'vy_mps', 'flow_ps', 'time_s', 'fire_area_m2',
            'burned_fraction', 'latency_ms')
    status = DiagnosticStatus(level=bytes([0]), name=name, message='ok', hardware_id=name,
                              values=[KeyValue(key=k, value=value) for k in keys]
                              + [KeyValue(key='started', value='True'),
                                 KeyValue(key='status', value='ok')])
    return DiagnosticArray(header=m.header(now), status=[status])


def _header(kind, now, grid, topic):
    message = m.header(now)
    if kind == 'absurd':
        message.stamp.sec = 2 ** 31 - 1
    elif kind in ('nan', 'size'):
        message.frame_id = ''
    return message


def _bool(kind, now, grid, topic):
    return Bool(data=True)


_BUILDERS = {PoseStamped: _pose, TwistStamped: _twist, Float32: _float, BatteryState: _battery,
             PointCloud2: _cloud, Path: _path, Image: _image, OccupancyGrid: _occupancy,
             DiagnosticArray: _diagnostics, Header: _header, Bool: _bool}
