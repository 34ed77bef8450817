"""The ROS message codec: round trips in frame `map` with SI units, and refusal of bad messages."""

import math

import numpy as np
import pytest
from sensor_msgs.msg import BatteryState, PointField

from fire_env import messages as m
from fire_env.grid import Grid
from fire_env.sensing import scan_disc
from uav_density_controller.local_map import LocalMap


@pytest.fixture
def grid():
    return Grid.square(4.0, 0.1)


def test_temperature_image_round_trips_with_row_zero_at_the_lowest_y(grid):
    field = np.full(grid.shape, 300.0)
    field[0, 5] = 812.5          # lowest y row
    image = m.temperature_image(grid, field, 12.25)
    assert (image.encoding, image.height, image.width, image.header.frame_id) == \
        ('32FC1', grid.ny, grid.nx, 'map')
    stamp, back = m.image_temperature(image, grid)
    assert stamp == pytest.approx(12.25) and back[0, 5] == pytest.approx(812.5)
    np.testing.assert_allclose(back, field, rtol=1e-6)


@pytest.mark.parametrize('change, why', [
    (lambda i: setattr(i, 'encoding', 'mono8'), 'encoding'),
    (lambda i: setattr(i, 'width', 39), 'expected 40x40'),
    (lambda i: setattr(i.header, 'frame_id', 'odom'), 'frame'),
])
def test_temperature_image_refuses_wrong_encoding_size_and_frame(grid, change, why):
    image = m.temperature_image(grid, np.full(grid.shape, 300.0), 0.0)
    change(image)
    with pytest.raises(m.MessageError, match=why):
        m.image_temperature(image, grid)


def test_nan_temperatures_are_refused(grid):
    field = np.full(grid.shape, 300.0)
    field[3, 3] = np.nan
    with pytest.raises(m.MessageError, match='finite'):
        m.image_temperature(m.temperature_image(grid, field, 0.0), grid)


def test_unsafe_grid_is_rounded_up_and_unknown_cells_count_as_unsafe(grid):
    weight = np.zeros(grid.shape)
    weight[2, 3], weight[4, 4] = 0.331, 1.0
    msg = m.unsafe_grid(grid, weight, 1.0)
    assert msg.info.resolution == pytest.approx(0.1)
    assert (msg.info.origin.position.x, msg.info.origin.position.y) == (-2.0, -2.0)
    msg.data[0] = -1
    _, back = m.grid_unsafe(msg, grid)
    assert back[2, 3] == pytest.approx(0.34) and back[4, 4] == 1.0 and back[0, 0] == 1.0
    assert back[1, 1] == 0.0


def test_unsafe_grid_from_another_map_is_refused(grid):
    msg = m.unsafe_grid(grid, np.zeros(grid.shape), 1.0)
    msg.info.resolution = 0.05
    with pytest.raises(m.MessageError, match='resolution'):
        m.grid_unsafe(msg, grid)
    msg = m.unsafe_grid(Grid.square(2.0, 0.1), np.zeros((20, 20)), 1.0)
    with pytest.raises(m.MessageError, match='expected 40x40'):
        m.grid_unsafe(msg, grid)


def test_a_shared_scan_fuses_into_a_neighbours_map_exactly(grid):
    field = 300.0 + np.arange(grid.nx * grid.ny, dtype=float).reshape(grid.shape)
    scan = scan_disc(grid, field, 0.3, -0.4, 1.1, 7.5)
    cloud = m.scan_cloud(grid, scan, certainty=True)
    assert [f.name for f in cloud.fields] == ['x', 'y', 'temperature', 'certainty']
    assert cloud.width == len(scan)
    (back,) = m.cloud_scans(cloud, grid, certainty_decay_s=5.0, what='local_map')
    assert back.stamp_s == pytest.approx(7.5)
    other = LocalMap(grid, 5.0)
    assert other.fuse(back) == len(scan)
    np.testing.assert_allclose(other.temperature[scan.rows, scan.cols], scan.temperature_K,
                               rtol=1e-6)


def test_certainty_below_one_dates_the_cells_back(grid):
    cloud = m.make_cloud(10.0, {'x': [0.05, 0.15], 'y': [0.05, 0.05],
                                'temperature': [400.0, 500.0], 'certainty': [1.0, 0.6]})
    scans = sorted(m.cloud_scans(cloud, grid, 5.0, 'local_map'), key=lambda s: s.stamp_s)
    assert [s.stamp_s for s in scans] == pytest.approx([8.0, 10.0])


def test_cloud_points_outside_the_domain_or_nan_are_dropped(grid):
    cloud = m.make_cloud(1.0, {'x': [0.05, 9.0, np.nan], 'y': [0.05, 0.0, 0.0],
                               'temperature': [400.0, 400.0, 400.0]})
    (scan,) = m.cloud_scans(cloud, grid)
    assert len(scan) == 1


@pytest.mark.parametrize('change, why', [
    (lambda c: c.fields.pop(), "needs a float32 field 'temperature'"),
    (lambda c: setattr(c.fields[2], 'datatype', PointField.UINT8), 'float32'),
    (lambda c: setattr(c, 'width', c.width + 1), 'bytes for'),
])
def test_malformed_clouds_are_refused(grid, change, why):
    cloud = m.make_cloud(1.0, {'x': [0.05], 'y': [0.05], 'temperature': [400.0]})
    change(cloud)
    with pytest.raises(m.MessageError, match=why):
        m.cloud_scans(cloud, grid)


def test_pose_and_twist_keep_enu_metres_in_map():
    stamp, xy, z = m.pose_position(m.pose_message(3.5, 1.25, -0.5, 2.0))
    assert stamp == pytest.approx(3.5) and tuple(xy) == (1.25, -0.5) and z == 2.0
    _, u, vz = m.twist_velocity(m.twist_message(0.0, np.array([0.3, -0.1]), 0.2))
    assert tuple(u) == pytest.approx((0.3, -0.1)) and vz == pytest.approx(0.2)
    bad = m.pose_message(0.0, math.nan, 0.0, 0.0)
    with pytest.raises(m.MessageError, match='not finite'):
        m.pose_position(bad)
    wrong = m.pose_message(0.0, 0.0, 0.0, 0.0)
    wrong.header.frame_id = 'base_link'
    with pytest.raises(m.MessageError, match="frame 'base_link'"):
        m.pose_position(wrong)


def test_battery_says_docked_on_the_pad_and_grounded_by_the_failsafe():
    for docked, full, grounded, status in (
            (True, False, False, BatteryState.POWER_SUPPLY_STATUS_CHARGING),
            (True, True, False, BatteryState.POWER_SUPPLY_STATUS_FULL),
            (False, False, False, BatteryState.POWER_SUPPLY_STATUS_DISCHARGING),
            (False, False, True, BatteryState.POWER_SUPPLY_STATUS_NOT_CHARGING)):
        msg = m.battery_message(0.0, 0.5, docked, full, grounded)
        assert msg.power_supply_status == status
        assert m.battery_state(msg)[1:] == (0.5, docked, grounded)
    with pytest.raises(m.MessageError, match='percentage'):
        m.battery_state(m.battery_message(0.0, 1.5, False, False))


def test_paths_round_trip_and_empty_or_nan_paths_are_refused():
    path = np.array([[0.5, 0.5], [-1.2, -1.2]])
    _, back = m.path_waypoints(m.path_message(1.0, path))
    np.testing.assert_allclose(back, path)
    with pytest.raises(m.MessageError, match='empty'):
        m.path_waypoints(m.path_message(1.0, np.zeros((0, 2))))
    with pytest.raises(m.MessageError, match='non-finite'):
        m.path_waypoints(m.path_message(1.0, np.array([[np.nan, 0.0]])))


def test_diagnostics_carry_the_figures_as_key_values():
    msg = m.diagnostics_message(2.0, 'uav1/controller', 1, 'relaxed',
                                {'solve_ms': 0.25, 'relaxed': ('energy',), 'ok': True})
    stamp, ((name, level, text, values),) = m.diagnostics_values(msg)
    assert (stamp, name, level, text) == (2.0, 'uav1/controller', 1, 'relaxed')
    assert values == {'solve_ms': '0.25', 'relaxed': 'energy', 'ok': 'True'}


def test_merged_own_scans_fuse_into_a_neighbour_as_the_scans_one_by_one(grid):
    from uav_density_controller.local_map import merge_own_scans
    rng = np.random.default_rng(3)
    scans = []
    for k, x in enumerate((-0.5, -0.4, -0.3, -0.2)):
        field = 300.0 + 200.0 * rng.random(grid.shape)
        scans.append(scan_disc(grid, field, x, 0.1, 1.1, 10.0 + 0.05 * k))
    one_by_one = LocalMap(grid, 5.0)
    for scan in scans:
        one_by_one.fuse(scan)
    rows, cols, temperature, certainty = merge_own_scans(scans, 10.2, 5.0)
    assert len(rows) == len(set(zip(rows.tolist(), cols.tolist())))      # a cell once
    cloud = m.make_cloud(10.2, {'x': grid.x_centres[cols], 'y': grid.y_centres[rows],
                                'temperature': temperature, 'certainty': certainty})
    merged = LocalMap(grid, 5.0)
    for scan in m.cloud_scans(cloud, grid, 5.0, 'local_map'):
        merged.fuse(scan)
    known = np.isfinite(one_by_one.temperature)
    np.testing.assert_array_equal(np.isfinite(merged.temperature), known)
    np.testing.assert_allclose(merged.temperature[known], one_by_one.temperature[known],
                               rtol=1e-6)
    np.testing.assert_allclose(merged.certainty(12.0)[known], one_by_one.certainty(12.0)[known],
                               atol=1e-5)
