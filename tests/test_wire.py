"""Reading stream messages from their serialized bytes: the same fields rclpy reads, refusal of
bytes that do not decode, rclpy's own deserializer for any other representation."""

import math
import struct

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import OccupancyGrid
from rclpy.serialization import deserialize_message, serialize_message
from sensor_msgs.msg import BatteryState, Image, PointCloud2, PointField
from std_msgs.msg import Float32

from fire_env import messages as m
from fire_env import wire
from fire_env.grid import Grid

KINDS = [PoseStamped, TwistStamped, Float32, BatteryState, PointCloud2, OccupancyGrid, Image,
         DiagnosticArray]

FRAMES = ['', 'm', 'map', 'odom', 'base_link', 'a' * 7, 'a' * 8, 'kärta', 'uav10/base_link_ned']
SPECIALS = [math.nan, math.inf, -math.inf, -0.0, 1e-300, -1.5e300]
SPECIALS_32 = [math.nan, math.inf, -math.inf, -0.0, 1e-40, -3e38]


def _value(rng):
    return float(rng.choice(SPECIALS)) if rng.random() < 0.2 else float(rng.normal(0.0, 50.0))


def _value_32(rng):
    """A value a float32 field holds exactly."""
    special = rng.random() < 0.2
    return float(np.float32(rng.choice(SPECIALS_32) if special else rng.normal(0.0, 50.0)))


def _text(rng, repeats=1):
    """One of FRAMES reversed (0-19 bytes, non-ASCII too), repeated."""
    return FRAMES[int(rng.integers(len(FRAMES)))][::-1] * repeats


def _header(message, rng, frame):
    message.header.frame_id = frame
    message.header.stamp.sec = int(rng.integers(-2**31, 2**31))
    message.header.stamp.nanosec = int(rng.integers(0, 2**32))


def _random(kind, rng, frame):
    message = kind()
    if kind is Float32:
        message.data = _value_32(rng)
        return message
    _header(message, rng, frame)
    if kind is PoseStamped:
        for part, names in ((message.pose.position, 'xyz'), (message.pose.orientation, 'xyzw')):
            for name in names:
                setattr(part, name, _value(rng))
    elif kind is TwistStamped:
        for part in (message.twist.linear, message.twist.angular):
            for name in 'xyz':
                setattr(part, name, _value(rng))
    elif kind is PointCloud2:
        # Any layout CDR can carry, not only the clouds this stack makes: field names of 0–19
        # bytes, every datatype, any sizes, and data of every length mod 4.
        message.height, message.width = (int(v) for v in rng.integers(0, 2**32, 2))
        message.fields = [
            PointField(name=_text(rng),
                       offset=int(rng.integers(0, 2**32)),
                       datatype=int(rng.integers(0, 256)), count=int(rng.integers(0, 2**32)))
            for _ in range(int(rng.integers(0, 5)))]
        message.is_bigendian = bool(rng.integers(0, 2))
        message.point_step, message.row_step = (int(v) for v in rng.integers(0, 2**32, 2))
        message.data = rng.integers(0, 256, int(rng.integers(0, 50)), dtype=np.uint8).tobytes()
        message.is_dense = bool(rng.integers(0, 2))
    elif kind is OccupancyGrid:
        info = message.info
        info.map_load_time.sec = int(rng.integers(-2**31, 2**31))
        info.map_load_time.nanosec = int(rng.integers(0, 2**32))
        info.resolution = _value_32(rng)
        info.width, info.height = (int(v) for v in rng.integers(0, 2**32, 2))
        for part, names in ((info.origin.position, 'xyz'), (info.origin.orientation, 'xyzw')):
            for name in names:
                setattr(part, name, _value(rng))
        message.data = [int(v) for v in rng.integers(-128, 128, int(rng.integers(0, 50)))]
    elif kind is DiagnosticArray:
        def text():
            return _text(rng, int(rng.integers(1, 3)))
        message.status = [
            DiagnosticStatus(level=bytes([int(rng.integers(0, 256))]), name=text(),
                             message=text(), hardware_id=text(),
                             values=[KeyValue(key=text(), value=text())
                                     for _ in range(int(rng.integers(0, 4)))])
            for _ in range(int(rng.integers(0, 4)))]
    elif kind is Image:
        message.height, message.width = (int(v) for v in rng.integers(0, 2**32, 2))
        message.encoding = _text(rng)
        message.is_bigendian = int(rng.integers(0, 256))
        message.step = int(rng.integers(0, 2**32))
        message.data = rng.integers(0, 256, int(rng.integers(0, 50)), dtype=np.uint8).tobytes()
    else:
        for name in ('voltage', 'temperature', 'current', 'charge', 'capacity',
                     'design_capacity', 'percentage'):
            setattr(message, name, _value_32(rng))
        message.power_supply_status = int(rng.integers(0, 256))
        message.power_supply_health = int(rng.integers(0, 256))
        message.power_supply_technology = int(rng.integers(0, 256))
        message.present = bool(rng.integers(0, 2))
        message.cell_voltage = [float(v) for v in rng.normal(size=int(rng.integers(0, 4)))]
        message.location = frame[::-1]
    return message


def _same(view, message, path=''):
    """Every attribute of the view equals the message's (NaN equal to NaN)."""
    for name, got in vars(view).items():
        want = getattr(message, name)
        if isinstance(got, wire.View):
            _same(got, want, f'{path}.{name}')
        elif isinstance(got, list):
            assert len(got) == len(want), f'{path}.{name}'
            for k, (item, wanted) in enumerate(zip(got, want)):
                _same(item, wanted, f'{path}.{name}[{k}]')
        elif isinstance(got, memoryview):       # a sequence's data: rclpy's is an array.array
            assert got.format == want.typecode and got.tolist() == want.tolist(), \
                f'{path}.{name}'
        elif isinstance(got, float) and math.isnan(got):
            assert math.isnan(want), f'{path}.{name}'
        else:
            assert got == want and type(got) is type(want), f'{path}.{name}'
            if isinstance(got, float):
                assert math.copysign(1.0, got) == math.copysign(1.0, want), f'{path}.{name}'


@pytest.mark.parametrize('kind', KINDS)
def test_a_reading_has_every_field_rclpy_reads(kind):
    rng = np.random.default_rng(7)
    for k in range(200):
        message = _random(kind, rng, FRAMES[k % len(FRAMES)])
        view = wire.decode(serialize_message(message), kind)
        _same(view, message)


def test_the_checks_of_the_codec_read_a_view_as_the_message():
    message = m.pose_message(12.5, 1.0, -2.0, 3.0)
    view = wire.decode(serialize_message(message), PoseStamped)
    got, want = m.pose_position(view), m.pose_position(message)
    assert got[0] == want[0] and got[2] == want[2] and (got[1] == want[1]).all()
    battery = serialize_message(m.battery_message(3.0, 0.4, True, False))
    assert m.battery_state(wire.decode(battery, BatteryState)) == \
        m.battery_state(deserialize_message(battery, BatteryState))
    twist = m.twist_message(2.0, np.array([0.5, -0.25]), 0.1)
    view = wire.decode(serialize_message(twist), TwistStamped)
    assert m.twist_velocity(view)[2] == m.twist_velocity(twist)[2] == pytest.approx(0.1)
    nan_pose = m.pose_message(1.0, math.nan, 0.0, 2.0)
    with pytest.raises(m.MessageError, match='not finite'):
        m.pose_position(wire.decode(serialize_message(nan_pose), PoseStamped))


def test_big_endian_bytes_go_to_rclpys_deserializer():
    assert wire.decode(b'\x00\x00\x00\x00' + struct.pack('>f', 0.5), Float32).data == 0.5
    frame = b'odom\x00'           # ends at 17: the doubles start at 24
    body = struct.pack('>iII', 7, 250, len(frame)) + frame + bytes(7)
    body += struct.pack('>7d', 1.0, 2.0, 3.0, 0.0, 0.0, 0.0, 1.0)
    pose = wire.decode(b'\x00\x00\x00\x00' + body, PoseStamped)
    assert isinstance(pose, PoseStamped)
    assert (pose.header.frame_id, pose.header.stamp.sec, pose.pose.position.y) == ('odom', 7, 2.0)


@pytest.mark.parametrize('kind', KINDS)
def test_bytes_that_do_not_decode_are_refused_by_type_name(kind):
    raw = serialize_message(_random(kind, np.random.default_rng(1), 'map'))
    # BatteryState's tail (cell lists, strings) is not read: its fixed part ends at byte 52
    # (encapsulation 4, header 16, seven float32 and four bytes).
    read = 52 if kind is BatteryState else len(raw)
    for cut in range(read):
        with pytest.raises(m.MessageError, match=kind.__name__):
            wire.decode(raw[:cut], kind)
    wire.decode(raw[:read], kind)


def test_a_frame_id_that_overruns_or_is_not_text_is_refused():
    good = serialize_message(m.pose_message(1.0, 0.0, 0.0, 2.0))
    overrun = good[:12] + struct.pack('<I', 10**6) + good[16:]
    with pytest.raises(m.MessageError, match='PoseStamped.*does not fit'):
        wire.decode(overrun, PoseStamped)
    unterminated = good[:19] + b'x' + good[20:]        # 'map' + NUL: the NUL replaced
    with pytest.raises(m.MessageError, match='does not fit'):
        wire.decode(unterminated, PoseStamped)
    not_text = good[:16] + b'\xff\xfe\xfd\x00' + good[20:]
    with pytest.raises(m.MessageError, match='PoseStamped'):
        wire.decode(not_text, PoseStamped)


def test_a_count_the_bytes_cannot_hold_is_refused_before_reading_its_elements():
    raw = serialize_message(m.make_cloud(1.0, {'x': [0.05], 'y': [0.05]}))
    at = 4 + 16 + 8                       # encapsulation, header ('map'), height, width
    assert struct.unpack_from('<I', raw, at)[0] == 2
    with pytest.raises(m.MessageError, match='PointCloud2.*fields do not fit'):
        wire.decode(raw[:at] + struct.pack('<I', 2**31) + raw[at + 4:], PointCloud2)
    raw = serialize_message(m.diagnostics_message(1.0, 'uav1/controller', 0, 'ok', {'a': 1}))
    at = 4 + 16                           # encapsulation, header ('map')
    assert struct.unpack_from('<I', raw, at)[0] == 1
    with pytest.raises(m.MessageError, match='DiagnosticArray.*statuses do not fit'):
        wire.decode(raw[:at] + struct.pack('<I', 2**31) + raw[at + 4:], DiagnosticArray)


def _reference_scans(cloud, grid, tau):
    """cloud_scans as its docstring says it, the plain way: keep the finite points inside the
    domain with 0 < T and 0 < c <= 1, one scan per distinct age (1 - c) tau, youngest first."""
    n = cloud.width
    points = np.frombuffer(bytes(cloud.data), dtype='<f4').reshape(n, 4).astype(float)
    x, y, t, c = points.T
    x_min, x_max, y_min, y_max = grid.bounds
    with np.errstate(invalid='ignore'):
        ok = (np.isfinite(points).all(axis=1) & (x >= x_min) & (x <= x_max) & (y >= y_min)
              & (y <= y_max) & (t > 0) & (c > 0) & (c <= 1))
    cols = np.minimum(((x[ok] - grid.origin_x_m) / grid.cell_m).astype(int), grid.nx - 1)
    rows = np.minimum(((y[ok] - grid.origin_y_m) / grid.cell_m).astype(int), grid.ny - 1)
    ages = (1.0 - c[ok]) * tau
    stamp = m.seconds(cloud.header.stamp)
    return [(stamp - age, rows[ages == age], cols[ages == age], t[ok][ages == age])
            for age in np.unique(ages)]


def test_a_cloud_read_from_its_bytes_gives_the_scans_of_the_message():
    """Thermal images and shared maps, with the points cloud_scans must drop (NaN, ±inf,
    outside the domain, T <= 0, certainty outside (0, 1]) and ages repeated out of order:
    the scans from the bytes, from rclpy's message and from the plain reference agree."""
    grid = Grid.square(4.0, 0.1)
    rng = np.random.default_rng(3)
    for k in range(100):
        n = int(rng.integers(0, 60))
        columns = {'x': rng.uniform(-2.2, 2.2, n), 'y': rng.uniform(-2.2, 2.2, n),
                   'temperature': rng.uniform(-50.0, 900.0, n),
                   'certainty': rng.choice([1.0, 0.95, 0.9, 0.5, 0.0, 1.2, np.nan], n)}
        for name in ('x', 'y', 'temperature'):
            bad = rng.random(n) < 0.05
            columns[name][bad] = rng.choice([np.nan, np.inf, -np.inf], int(bad.sum()))
        cloud = m.make_cloud(20.0 + k / 8, columns)
        raw = serialize_message(cloud)
        want = _reference_scans(cloud, grid, 5.0)
        for source in (wire.decode(raw, PointCloud2), deserialize_message(raw, PointCloud2)):
            got = m.cloud_scans(source, grid, 5.0, 'local_map')
            if not want:                 # nothing kept: one empty scan at the stamp
                assert len(got) == 1 and len(got[0]) == 0
                continue
            assert len(got) == len(want)
            for scan, (stamp, rows, cols, t) in zip(got, want):
                assert scan.stamp_s == stamp
                np.testing.assert_array_equal(scan.rows, rows)
                np.testing.assert_array_equal(scan.cols, cols)
                np.testing.assert_array_equal(scan.temperature_K, t)
        (image,) = m.cloud_scans(wire.decode(raw, PointCloud2), grid)     # no certainty read
        assert len(image) == sum(len(s[1]) for s in _reference_scans(
            m.make_cloud(0.0, {**columns, 'certainty': np.ones(n)}), grid, 5.0))


def _outcome(read, message):
    try:
        stamp, array = read(message)
        return stamp, array.tolist()
    except m.MessageError as exc:
        return str(exc)


def test_the_grids_read_from_their_bytes_decode_as_the_messages():
    """The unsafe region and the temperature field, good and malformed: the decoders of
    fire_env.messages give the same arrays, or refuse with the same reason, either way."""
    grid = Grid.square(4.0, 0.1)
    weight = np.zeros(grid.shape)
    weight[5:9, 3:30] = 1.0
    weight[20, 20] = 0.37
    field = 300.0 + np.arange(grid.nx * grid.ny, dtype=float).reshape(grid.shape)
    unsafe, image = m.unsafe_grid(grid, weight, 4.5), m.temperature_image(grid, field, 4.5)
    unknown = m.unsafe_grid(grid, weight, 4.5)
    unknown.data[7] = -1                            # unknown: unsafe
    below = m.unsafe_grid(grid, weight, 4.5)
    below.data[3] = -2
    small = m.unsafe_grid(Grid.square(2.0, 0.1), np.zeros((20, 20)), 1.0)
    frame = m.temperature_image(grid, field, 4.5)
    frame.header.frame_id = 'odom'
    cold = m.temperature_image(grid, np.where(field > 900.0, -5.0, field), 4.5)
    cases = [(unsafe, m.grid_unsafe), (unknown, m.grid_unsafe), (below, m.grid_unsafe),
             (small, m.grid_unsafe), (image, m.image_temperature),
             (frame, m.image_temperature), (cold, m.image_temperature)]
    outcomes = []
    for message, read in cases:
        view = wire.decode(serialize_message(message), type(message))
        assert isinstance(view, wire.View)
        outcomes.append(_outcome(lambda x: read(x, grid), view))
        assert outcomes[-1] == _outcome(lambda x: read(x, grid), message)
    assert outcomes[1][1][0][7] == 1.0 and isinstance(outcomes[2], str)
    assert isinstance(outcomes[3], str) and outcomes[4][1] == field.tolist()
    assert 'frame' in outcomes[5] and '> 0 K' in outcomes[6]
