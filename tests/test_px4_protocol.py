"""PX4 facts shared by the MAVLink bridge and the PX4-like simulator: frames, masks, modes."""

import math
import struct

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from px4_bridge.autopilot_params import decode, encode
from px4_bridge.px4_protocol import (VELOCITY_MASK, VELOCITY_YAW_RATE_MASK, AutoMode, Geofence,
                                     MainMode, custom_mode, decode_custom_mode, enu_to_ned,
                                     is_armed, mode_name, ned_to_enu, setpoint_velocity,
                                     velocity_setpoint)


def test_enu_and_ned_swap_north_and_east_and_flip_up():
    assert enu_to_ned(1.0, 0.0, 0.0) == (0.0, 1.0, -0.0)      # east is NED y
    assert enu_to_ned(0.0, 1.0, 0.0) == (1.0, 0.0, -0.0)      # north is NED x
    assert enu_to_ned(0.0, 0.0, 2.0) == (0.0, 0.0, -2.0)      # up is NED −z
    for p in np.random.default_rng(1).normal(size=(20, 3)):
        assert ned_to_enu(*enu_to_ned(*p)) == pytest.approx(tuple(p))


def test_the_type_masks_are_px4s_and_keep_only_velocity():
    assert (VELOCITY_MASK, VELOCITY_YAW_RATE_MASK) == (3527, 1479)      # SPEC §5
    for bit in ('VX', 'VY', 'VZ'):
        assert not VELOCITY_MASK & getattr(mavlink, f'POSITION_TARGET_TYPEMASK_{bit}_IGNORE')
    assert VELOCITY_YAW_RATE_MASK & mavlink.POSITION_TARGET_TYPEMASK_YAW_IGNORE
    assert not VELOCITY_YAW_RATE_MASK & mavlink.POSITION_TARGET_TYPEMASK_YAW_RATE_IGNORE


def test_px4_custom_modes_encode_and_decode():
    # What a real PX4 SITL sent when idle (SPEC §5): AUTO/LOITER.
    assert decode_custom_mode(0x03040000) == (MainMode.AUTO, AutoMode.LOITER)
    assert mode_name(0x03040000) == 'AUTO.LOITER'
    assert custom_mode(MainMode.OFFBOARD) == 0x00060000 and mode_name(0x00060000) == 'OFFBOARD'
    assert custom_mode(MainMode.AUTO, AutoMode.LAND) == 0x06040000
    assert mode_name(custom_mode(MainMode.AUTO, AutoMode.TAKEOFF)) == 'AUTO.TAKEOFF'
    assert mode_name(0x00630000) == 'MODE(99.0)'
    assert is_armed(29 | 128) and not is_armed(29)             # base_mode 29: PX4 disarmed


def test_a_velocity_setpoint_goes_on_the_wire_in_ned_with_the_velocity_mask():
    link = mavlink.MAVLink(None, srcSystem=255, srcComponent=190)
    message = velocity_setpoint(1234, 1, 1, np.array([0.3, -0.2]), 0.5)
    decoded = link.decode(bytearray(message.pack(link)))
    assert decoded.get_type() == 'SET_POSITION_TARGET_LOCAL_NED'
    assert decoded.coordinate_frame == mavlink.MAV_FRAME_LOCAL_NED
    assert decoded.type_mask == VELOCITY_MASK
    # 0.3 m/s east, 0.2 m/s south, climbing 0.5 m/s: NED (−0.2, 0.3, −0.5).
    assert (decoded.vx, decoded.vy, decoded.vz) == pytest.approx((-0.2, 0.3, -0.5))
    with_yaw = velocity_setpoint(0, 1, 1, np.zeros(2), 0.0, yaw_rate=0.4)
    assert with_yaw.type_mask == VELOCITY_YAW_RATE_MASK and with_yaw.yaw_rate == 0.4


@pytest.mark.parametrize('velocity, climb, yaw_rate', [
    ([math.nan, 0.0], 0.0, None), ([0.1, 0.1], math.inf, None), ([0.1, 0.1], 0.0, math.nan)])
def test_a_non_finite_command_becomes_a_hover_setpoint_never_nan_on_the_wire(velocity, climb,
                                                                           yaw_rate):
    message = velocity_setpoint(0, 1, 1, np.array(velocity), climb, yaw_rate)
    values = (message.vx, message.vy, message.vz, message.yaw_rate)
    assert values == (0.0, 0.0, 0.0, 0.0)


def test_the_geofence_drops_outward_velocity_at_its_edges_only():
    fence = Geofence(-2.0, 2.0, -1.0, 1.0, margin_m=0.1)
    assert np.array_equal(fence.limit([0.0, 0.0], [0.5, -0.5]), [0.5, -0.5])
    assert np.array_equal(fence.limit([1.95, 0.0], [0.5, 0.2]), [0.0, 0.2])     # east edge
    assert np.array_equal(fence.limit([1.95, 0.0], [-0.5, 0.2]), [-0.5, 0.2])   # inward stays
    assert np.array_equal(fence.limit([0.0, -1.3], [0.1, -0.4]), [0.1, 0.0])    # out: no further
    assert np.array_equal(fence.limit([0.0, -1.3], [0.1, 0.4]), [0.1, 0.4])     # back in
    assert np.array_equal(fence.limit([math.nan, 0.0], [0.1, 0.1]), [0.0, 0.0])
    assert np.array_equal(fence.limit([0.0, 0.0], [math.inf, 0.1]), [0.0, 0.0])
    with pytest.raises(ValueError, match='x_min < x_max'):
        Geofence(1.0, -1.0, 0.0, 1.0)
    with pytest.raises(ValueError, match='margin_m'):
        Geofence(0.0, 1.0, 0.0, 1.0, margin_m=0.6)


def test_a_stale_or_bad_command_streams_as_hover():
    assert np.array_equal(setpoint_velocity(np.array([0.2, 0.1]), 0.1, 0.5), [0.2, 0.1])
    assert np.array_equal(setpoint_velocity(np.array([0.2, 0.1]), 0.6, 0.5), [0.0, 0.0])
    assert np.array_equal(setpoint_velocity(None, 0.0, 0.5), [0.0, 0.0])
    assert np.array_equal(setpoint_velocity(np.array([math.nan, 0.1]), 0.0, 0.5), [0.0, 0.0])
    assert np.array_equal(setpoint_velocity(np.array([0.2, 0.1]), math.nan, 0.5), [0.0, 0.0])


def test_integer_parameters_travel_bytewise_and_floats_as_themselves():
    integer, real = mavlink.MAV_PARAM_TYPE_INT32, mavlink.MAV_PARAM_TYPE_REAL32
    # PX4's bytewise encoding: the INT32 5 is the float whose bits are 5 ...
    assert struct.pack('<f', encode(5, integer)) == struct.pack('<i', 5)
    for value in (0, 5, -3, 2**31 - 1):
        assert decode(encode(value, integer), integer) == value
    assert decode(encode(0.5, real), real) == 0.5
    # ... and 5 sent as a float would land as 1084227584: the mistake the codec prevents.
    assert decode(5.0, integer) == 1084227584


def test_a_parameter_the_autopilot_never_answers_is_given_up_and_said_so():
    from px4_bridge.autopilot_params import MAX_TRIES, RETRY_S, Entry, ParamSync
    sent = []
    sync = ParamSync([Entry('COM_OF_LOSS_T', mavlink.MAV_PARAM_TYPE_REAL32, 0.5)], 1)
    t = 0.0
    while not sync.settled and t < 10.0:
        sync.tick(t, sent.append)
        t += 0.02
    assert sync.settled and len(sent) == MAX_TRIES
    assert t == pytest.approx(MAX_TRIES * RETRY_S, abs=0.05)
    assert sent[0].get_type() == 'PARAM_SET' and sent[0].param_value == 0.5
    assert sync.reports == ['COM_OF_LOSS_T: no answer from the autopilot (6 tries)']
    assert sync.value('COM_OF_LOSS_T') is None
    sync.restart()                                   # a new link-up asks again
    assert not sync.settled


def test_a_battery_failsafe_that_would_not_land_the_drone_is_reported_with_a_warning():
    from px4_bridge.autopilot_params import Entry, ParamSync, encode
    integer = mavlink.MAV_PARAM_TYPE_INT32
    for value, said in ((0, 'COM_LOW_BAT_ACT = 0 (Warning only); warning: no battery '
                            'failsafe landing'),
                        (3, 'COM_LOW_BAT_ACT = 3 (Return, then land at emergency)')):
        sync = ParamSync([Entry('COM_LOW_BAT_ACT', integer)], 1)
        sync.take(mavlink.MAVLink_param_value_message(b'COM_LOW_BAT_ACT',
                                                      encode(value, integer), integer, 1, 0))
        assert sync.settled and sync.value('COM_LOW_BAT_ACT') == value
        (report,) = sync.reports
        assert report.startswith(said), report
        assert ('warning' in report) == (value == 0)
