"""Standard ROS 2 messages to and from the core's arrays (SPEC §4): one codec for every node.

REP 103/105: ENU metres, seconds, frame ``map``. Every reader checks what it is given and
raises ``MessageError`` with the reason; a node logs it and keeps its last good input, so a
malformed message is never turned into a command.

===========================  ============================================================
message                      meaning here
===========================  ============================================================
Image 32FC1                  temperature [K] on the grid, row 0 = lowest y
OccupancyGrid                no-fly weight χ_A as 0..100 (100 = in A), rounded up; origin at
                             the grid's lower-left corner, one cell per grid cell
PointCloud2 x,y,temperature  a thermal scan: cell centres within the detection radius
 (+ certainty)               (local_map: a drone's own scan; certainty 1 when measured)
PoseStamped                  position [m]; z is the flight layer's altitude
TwistStamped                 velocity command [m/s]; linear.z holds the layer's altitude
BatteryState                 percentage = E ∈ [0, 1]; CHARGING or FULL while on a pad in C
Path                         waypoints to the charger, the last one inside C
===========================  ============================================================
"""

from __future__ import annotations

import functools
import math
from typing import Any, Mapping

import numpy as np
from builtin_interfaces.msg import Time
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import OccupancyGrid, Path
from rclpy.qos import (DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy)
from sensor_msgs.msg import BatteryState, Image, PointCloud2, PointField
from std_msgs.msg import Header

from fire_env.grid import Grid
from fire_env.sensing import ThermalScan

FRAME = 'map'

# Streams that are replaced 20 times a second: the newest sample is the only one worth
# having, and a lost one is replaced 50 ms later (the ROS sensor-data norm, depth 1).
STREAM_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                        reliability=ReliabilityPolicy.BEST_EFFORT,
                        durability=DurabilityPolicy.VOLATILE)
# State a late joiner must get at once (the unsafe region, a drone's path, the start signal).
LATCHED_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=1,
                         reliability=ReliabilityPolicy.RELIABLE,
                         durability=DurabilityPolicy.TRANSIENT_LOCAL)
# Records that must all arrive (diagnostics, the fire's per-step figures).
RECORD_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=50,
                        reliability=ReliabilityPolicy.RELIABLE,
                        durability=DurabilityPolicy.VOLATILE)


class MessageError(ValueError):
    """A message cannot be used; the text says why."""


def to_time(seconds: float) -> Time:
    whole = math.floor(seconds)
    return Time(sec=int(whole), nanosec=min(int(round((seconds - whole) * 1e9)), 999_999_999))


def seconds(stamp: Time) -> float:
    return stamp.sec + stamp.nanosec * 1e-9


def header(stamp_s: float) -> Header:
    return Header(stamp=to_time(stamp_s), frame_id=FRAME)


def _check_frame(msg_header: Header, what: str) -> float:
    if msg_header.frame_id != FRAME:
        raise MessageError(f'{what}: frame {msg_header.frame_id!r}, expected {FRAME!r}')
    stamp = seconds(msg_header.stamp)
    if not math.isfinite(stamp):
        raise MessageError(f'{what}: stamp is not finite')
    return stamp


def start_stamp(msg_header: Header) -> float:
    """The stamp of a start signal (``/mission/start``); raises for a wrong frame or a
    non-finite stamp."""
    return _check_frame(msg_header, 'start')


# --- the temperature field ------------------------------------------------------------------

def temperature_image(grid: Grid, temperature: np.ndarray, stamp_s: float) -> Image:
    field = np.ascontiguousarray(temperature, dtype='<f4')
    if field.shape != grid.shape:
        raise MessageError(f'temperature has shape {field.shape}, grid is {grid.shape}')
    return Image(header=header(stamp_s), height=grid.ny, width=grid.nx, encoding='32FC1',
                 is_bigendian=0, step=4 * grid.nx, data=field.tobytes())


def image_temperature(msg: Image, grid: Grid) -> tuple[float, np.ndarray]:
    """(stamp, temperature (ny, nx)) from a 32FC1 image on ``grid``."""
    stamp = _check_frame(msg.header, 'temperature')
    if msg.encoding != '32FC1' or msg.is_bigendian:
        raise MessageError(f'temperature: encoding {msg.encoding!r}, expected little-endian '
                           f'32FC1')
    if (msg.height, msg.width) != grid.shape or msg.step != 4 * msg.width \
            or len(msg.data) != 4 * msg.width * msg.height:
        raise MessageError(f'temperature: {msg.height}x{msg.width} image (step {msg.step}, '
                           f'{len(msg.data)} bytes), expected {grid.ny}x{grid.nx}')
    field = np.frombuffer(msg.data, dtype='<f4').reshape(grid.shape).astype(float)
    if not np.isfinite(field).all() or field.min() <= 0.0:
        raise MessageError('temperature: values must be finite and > 0 K')
    return stamp, field


# --- the no-fly weight ----------------------------------------------------------------------

def unsafe_grid(grid: Grid, weight: np.ndarray, stamp_s: float) -> OccupancyGrid:
    """χ_A ∈ [0, 1] as occupancy 0..100, rounded up (a cell never looks safer than it is)."""
    msg = OccupancyGrid(header=header(stamp_s))
    msg.info.map_load_time = msg.header.stamp
    msg.info.resolution = float(grid.cell_m)
    msg.info.width, msg.info.height = grid.nx, grid.ny
    msg.info.origin.position.x = float(grid.origin_x_m)
    msg.info.origin.position.y = float(grid.origin_y_m)
    msg.info.origin.orientation.w = 1.0
    occupancy = np.ceil(np.clip(np.asarray(weight, dtype=float), 0.0, 1.0) * 100.0 - 1e-9)
    msg.data = occupancy.astype(np.int8).ravel().tolist()
    return msg


def grid_unsafe(msg: OccupancyGrid, grid: Grid) -> tuple[float, np.ndarray]:
    """(stamp, χ (ny, nx) in [0, 1]); unknown cells (−1) count as unsafe."""
    stamp = _check_frame(msg.header, 'unsafe_region')
    info = msg.info
    if (info.height, info.width) != grid.shape or len(msg.data) != grid.nx * grid.ny:
        raise MessageError(f'unsafe_region: {info.height}x{info.width} grid with '
                           f'{len(msg.data)} cells, expected {grid.ny}x{grid.nx}')
    tolerance = 1e-6 * max(1.0, abs(grid.cell_m))
    # Written as 'not within' so that a NaN resolution or origin is refused too.
    if not (abs(info.resolution - grid.cell_m) <= tolerance
            and abs(info.origin.position.x - grid.origin_x_m) <= 1e-4
            and abs(info.origin.position.y - grid.origin_y_m) <= 1e-4):
        raise MessageError('unsafe_region: resolution or origin differs from the scenario grid')
    # The int8 cells read in place (a message's array.array or a wire view's memoryview).
    cells = np.frombuffer(msg.data, dtype=np.int8).reshape(grid.shape)
    if cells.min(initial=0) < -1 or cells.max(initial=0) > 100:
        raise MessageError('unsafe_region: occupancy outside -1..100')
    return stamp, np.where(cells < 0, 1.0, cells / 100.0)


# --- point clouds: thermal scans and shared maps ---------------------------------------------

_FLOAT32 = PointField.FLOAT32


def make_cloud(stamp_s: float, columns: dict[str, np.ndarray]) -> PointCloud2:
    """An unordered (height 1) cloud of float32 fields, in the order given."""
    names = list(columns)
    n = len(next(iter(columns.values()))) if columns else 0
    packed = np.empty(n, dtype=[(name, '<f4') for name in names])
    for name in names:
        packed[name] = columns[name]
    fields = [PointField(name=name, offset=4 * k, datatype=_FLOAT32, count=1)
              for k, name in enumerate(names)]
    return PointCloud2(header=header(stamp_s), height=1, width=n, fields=fields,
                       is_bigendian=False, point_step=4 * len(names), row_step=4 * len(names) * n,
                       data=packed.tobytes(), is_dense=True)


def read_cloud(msg: PointCloud2, names: tuple[str, ...], what: str
               ) -> tuple[float, dict[str, np.ndarray]]:
    """(stamp, {field: float array}) for the float32 ``names`` of a cloud (a message, or
    its ``fire_env.wire`` view)."""
    stamp = _check_frame(msg.header, what)
    if msg.is_bigendian:
        raise MessageError(f'{what}: big-endian clouds are not supported')
    offsets = {f.name: f for f in msg.fields}
    for name in names:
        f = offsets.get(name)
        if f is None or f.datatype != _FLOAT32 or f.count != 1 \
                or f.offset + 4 > msg.point_step:
            raise MessageError(f'{what}: needs a float32 field {name!r}')
    n = msg.width * msg.height
    if len(msg.data) != n * msg.point_step:
        raise MessageError(f'{what}: {len(msg.data)} bytes for {n} points of '
                           f'{msg.point_step} bytes')
    # Every point read in place as one record of the named fields (no copy of the data).
    points = np.frombuffer(msg.data, count=n, dtype=_records(
        names, tuple(offsets[name].offset for name in names), msg.point_step))
    return stamp, {name: points[name].astype(float) for name in names}


@functools.lru_cache(maxsize=32)
def _records(names: tuple[str, ...], offsets: tuple[int, ...], point_step: int) -> np.dtype:
    """The record of a cloud's point with the float32 ``names`` at ``offsets``."""
    return np.dtype({'names': list(names), 'formats': ['<f4'] * len(names),
                     'offsets': list(offsets), 'itemsize': point_step})


def scan_cloud(grid: Grid, scan: ThermalScan, certainty: bool = False) -> PointCloud2:
    """A scan as a cloud of cell centres (``certainty``: add the field, 1 for own data)."""
    columns = {'x': grid.x_centres[scan.cols], 'y': grid.y_centres[scan.rows],
               'temperature': np.asarray(scan.temperature_K)}
    if certainty:
        columns['certainty'] = np.ones(len(scan))
    return make_cloud(scan.stamp_s, columns)


def cloud_scans(msg: PointCloud2, grid: Grid, certainty_decay_s: float | None = None,
                what: str = 'thermal') -> list[ThermalScan]:
    """The cells of a cloud as scans on ``grid``; points outside Ω or non-finite are dropped.

    Without ``certainty_decay_s``: one scan at the cloud's stamp (a thermal image). With it,
    the cloud must carry ``certainty``, and a cell of certainty c counts as measured (1 − c) τ
    before the stamp, which is what c means (SPEC §2.9): one scan per distinct age. Raises
    MessageError for a malformed cloud.
    """
    names = ('x', 'y', 'temperature') + (('certainty',) if certainty_decay_s else ())
    stamp, f = read_cloud(msg, names, what)
    x, y, t = f['x'], f['y'], f['temperature']
    x_min, x_max, y_min, y_max = grid.bounds
    # A NaN fails every comparison: the bounds keep finite x and y only, 0 < t < ∞ finite t.
    ok = ((x >= x_min) & (x <= x_max) & (y >= y_min) & (y <= y_max)
          & (t > 0) & (t < math.inf))
    if certainty_decay_s:
        c = f['certainty']
        ok &= (c > 0) & (c <= 1)
    cols = np.minimum(((x[ok] - grid.origin_x_m) / grid.cell_m).astype(int), grid.nx - 1)
    rows = np.minimum(((y[ok] - grid.origin_y_m) / grid.cell_m).astype(int), grid.ny - 1)
    t = t[ok]
    if not certainty_decay_s or not t.size:
        return [ThermalScan(stamp, rows, cols, t)]
    # One scan per distinct age, youngest first: the points sorted by age (stable: in the
    # cloud's order within an age), then cut where the age changes.
    ages = (1.0 - c[ok]) * certainty_decay_s
    order = np.argsort(ages, kind='stable')
    ages, rows, cols, t = ages[order], rows[order], cols[order], t[order]
    cuts = [0, *(np.flatnonzero(ages[1:] != ages[:-1]) + 1).tolist(), len(ages)]
    return [ThermalScan(stamp - float(ages[a]), rows[a:b], cols[a:b], t[a:b])
            for a, b in zip(cuts, cuts[1:])]


# --- vehicle state --------------------------------------------------------------------------

def _finite_xyz(vector, what: str, quantity: str) -> None:
    """Refuse a Point or Vector3 with a non-finite component."""
    if not all(math.isfinite(c) for c in (vector.x, vector.y, vector.z)):
        raise MessageError(f'{what}: {quantity} ({vector.x}, {vector.y}, {vector.z}) is not '
                           f'finite')


def pose_message(stamp_s: float, x: float, y: float, z: float) -> PoseStamped:
    msg = PoseStamped(header=header(stamp_s))
    msg.pose.position.x, msg.pose.position.y, msg.pose.position.z = float(x), float(y), float(z)
    msg.pose.orientation.w = 1.0
    return msg


def pose_position(msg: PoseStamped, what: str = 'pose') -> tuple[float, np.ndarray, float]:
    """(stamp, (x, y), z) of a pose in ``map``; raises for non-finite values."""
    stamp = _check_frame(msg.header, what)
    p = msg.pose.position
    _finite_xyz(p, what, 'position')
    return stamp, np.array([p.x, p.y]), float(p.z)


def twist_message(stamp_s: float, velocity: np.ndarray, vertical_mps: float = 0.0
                  ) -> TwistStamped:
    msg = TwistStamped(header=header(stamp_s))
    msg.twist.linear.x, msg.twist.linear.y = float(velocity[0]), float(velocity[1])
    msg.twist.linear.z = float(vertical_mps)
    return msg


# A command this many times the speed limit is no command a controller sends: garbage,
# refused rather than clipped to a full-speed command in a random direction.
ABSURD_SPEED_FACTOR = 1.5


def twist_velocity(msg: TwistStamped, what: str = 'cmd_vel', max_speed_mps: float | None = None
                   ) -> tuple[float, np.ndarray, float]:
    """(stamp, (v_x, v_y), v_z) of a velocity command in ``map``; with ``max_speed_mps``,
    refused above ``ABSURD_SPEED_FACTOR`` times it (horizontally)."""
    stamp = _check_frame(msg.header, what)
    v = msg.twist.linear
    _finite_xyz(v, what, 'velocity')
    if max_speed_mps is not None and math.hypot(v.x, v.y) > ABSURD_SPEED_FACTOR * max_speed_mps:
        raise MessageError(f'{what}: speed {math.hypot(v.x, v.y):.3g} m/s is far above the '
                           f'limit ({max_speed_mps:g} m/s)')
    return stamp, np.array([v.x, v.y]), float(v.z)


def battery_message(stamp_s: float, energy: float, docked: bool, full: bool,
                    grounded: bool = False) -> BatteryState:
    """A vehicle's battery: ``power_supply_status`` CHARGING or FULL on a pad, DISCHARGING in
    the air, NOT_CHARGING grounded by the battery failsafe (motors off, no pad)."""
    msg = BatteryState(header=header(stamp_s))
    msg.percentage = float(energy)
    msg.present = True
    if docked:
        msg.power_supply_status = (BatteryState.POWER_SUPPLY_STATUS_FULL if full
                                   else BatteryState.POWER_SUPPLY_STATUS_CHARGING)
    elif grounded:
        msg.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_NOT_CHARGING
    else:
        msg.power_supply_status = BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
    return msg


def battery_state(msg: BatteryState) -> tuple[float, float, bool, bool]:
    """(stamp, E, docked, grounded): docked when the pad charges it or holds it full,
    grounded when it is down outside C, neither charging nor discharging."""
    stamp = _check_frame(msg.header, 'battery')
    if not (math.isfinite(msg.percentage) and 0.0 <= msg.percentage <= 1.0):
        raise MessageError(f'battery: percentage {msg.percentage} is not in [0, 1]')
    docked = msg.power_supply_status in (BatteryState.POWER_SUPPLY_STATUS_CHARGING,
                                         BatteryState.POWER_SUPPLY_STATUS_FULL)
    grounded = msg.power_supply_status == BatteryState.POWER_SUPPLY_STATUS_NOT_CHARGING
    return stamp, float(msg.percentage), docked, grounded


def fraction(value: float, what: str) -> float:
    """A Float32 that must be a fraction (tank level) or a non-negative rate (flow)."""
    if not (math.isfinite(value) and value >= 0.0):
        raise MessageError(f'{what}: {value} is not a finite value >= 0')
    return float(value)


# --- the path to the charger ----------------------------------------------------------------

def path_message(stamp_s: float, waypoints: np.ndarray) -> Path:
    msg = Path(header=header(stamp_s))
    for x, y in np.asarray(waypoints, dtype=float).reshape(-1, 2):
        msg.poses.append(pose_message(stamp_s, x, y, 0.0))
    return msg


def path_waypoints(msg: Path, grid: Grid | None = None) -> tuple[float, np.ndarray]:
    """(stamp, waypoints (k, 2)); raises for an empty or non-finite path, a wrong frame, or
    (with ``grid``) a waypoint outside the domain."""
    stamp = _check_frame(msg.header, 'charge_path')
    if not msg.poses:
        raise MessageError('charge_path: empty path')
    points = np.array([(p.pose.position.x, p.pose.position.y) for p in msg.poses])
    if not np.isfinite(points).all():
        raise MessageError('charge_path: non-finite waypoints')
    if any(p.header.frame_id not in ('', FRAME) for p in msg.poses):
        raise MessageError(f'charge_path: waypoints must be in {FRAME!r}')
    if grid is not None and not all(grid.contains(x, y) for x, y in points):
        raise MessageError('charge_path: a waypoint lies outside the domain')
    return stamp, points


# --- diagnostics ----------------------------------------------------------------------------

def diagnostics_message(stamp_s: float, name: str, level: int, message: str,
                        values: Mapping[str, Any]) -> DiagnosticArray:
    """One status (OK = 0, WARN = 1, ERROR = 2) with its figures as key/value strings."""
    status = DiagnosticStatus(level=bytes([level]), name=name, message=message,
                              hardware_id=name)
    status.values = [KeyValue(key=k, value=_text(v)) for k, v in values.items()]
    return DiagnosticArray(header=header(stamp_s), status=[status])


def _text(value: Any) -> str:
    if isinstance(value, float):
        return repr(value)
    if isinstance(value, (list, tuple)):
        return ','.join(str(v) for v in value)
    return str(value)


def diagnostics_values(msg: DiagnosticArray) -> tuple[float, list[tuple[str, int, str,
                                                                        dict[str, str]]]]:
    """(stamp, [(name, level, message, {key: value})]) of a diagnostics message."""
    stamp = seconds(msg.header.stamp)
    out = []
    for status in msg.status:
        level = status.level[0] if isinstance(status.level, (bytes, bytearray)) \
            else int(status.level)
        out.append((status.name, level, status.message,
                    {kv.key: kv.value for kv in status.values}))
    return stamp, out


def diagnostic_number(values: dict[str, str], key: str) -> float:
    """The number under ``key`` of a status's values; NaN when absent, not a number, or not
    finite."""
    try:
        value = float(values.get(key, 'nan'))
    except ValueError:
        return math.nan
    return value if math.isfinite(value) else math.nan


def controller_step_problem(values: dict[str, str], max_speed_mps: float,
                            max_flow_ps: float, team_size: int) -> str:
    """Why a ``uavI/controller`` status cannot be a step a controller really took ('' if
    it can): a controller always reports a whole step number and a finite command within
    its limits (the mission monitor and the planner's fallback pilot trust no other)."""
    step = diagnostic_number(values, 'step')
    if not (math.isfinite(step) and step >= 1 and step == int(step) and step < 1e9):
        return f'step {values.get("step")!r}'
    vx, vy = (diagnostic_number(values, k) for k in ('vx_mps', 'vy_mps'))
    flow = diagnostic_number(values, 'flow_ps')
    if not (math.isfinite(vx) and math.isfinite(vy)
            and math.hypot(vx, vy) <= 1.01 * max_speed_mps + 1e-6):
        return f'command ({values.get("vx_mps")!r}, {values.get("vy_mps")!r})'
    if not (math.isfinite(flow) and 0.0 <= flow <= 1.01 * max_flow_ps + 1e-6):
        return f'flow {values.get("flow_ps")!r}'
    if 'step_ms' in values and not (diagnostic_number(values, 'step_ms') >= 0.0):
        return f'step_ms {values.get("step_ms")!r}'
    ids = values.get('neighbour_ids', '')
    if ids and not all(s.isdigit() and 1 <= int(s) <= team_size for s in ids.split(',')):
        return f'neighbour_ids {ids!r}'
    return ''


# A fire step may claim at most this much more time than passed on the reader's clock [s].
FIRE_CLOCK_SLACK_S = 2.0


def fire_step_problem(time_s: float, last_time_s: float, elapsed_s: float) -> str:
    """Why a fire step's ``time_s`` cannot be the fire's next step ('' if it can): it must be
    finite, after the last one (``last_time_s``, -inf for none), and not ahead of the
    reader's clock: no more than ``elapsed_s`` (wall time since that last step, or since
    the reader started) plus ``FIRE_CLOCK_SLACK_S`` later. A step claiming 10^12 s would
    otherwise end a mission at once or overflow a recording's timeline."""
    if not math.isfinite(time_s) or time_s < 0.0:
        return f'time_s {time_s!r}'
    if time_s <= last_time_s:
        return f'time_s {time_s:g} is not after the last step ({last_time_s:g})'
    base = max(last_time_s, 0.0)
    if time_s > base + elapsed_s + FIRE_CLOCK_SLACK_S:
        return (f'time_s {time_s:g} runs ahead of the clock ({elapsed_s:.2f} s since '
                f'{base:g} s)')
    return ''
