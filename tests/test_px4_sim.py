"""The PX4-like vehicle simulator over UDP on loopback, driven by a plain MAVLink client."""

import math
import time

import numpy as np
import pytest
from pymavlink.dialects.v20 import common as mavlink

from px4_bridge.autopilot_params import decode, encode, read_id
from px4_bridge.mavlink_link import UdpLink
from px4_bridge.px4_protocol import (AutoMode, MainMode, is_armed, mode_name,
                                     ned_to_enu, velocity_setpoint)
from px4_bridge.px4_sim import Px4Sim, Px4SimParams
from tests.udp_kit import free_ports

A = mavlink


class Client:
    """An offboard client (what the bridge will be) bound where PX4 sends."""

    def __init__(self, sim_port, port):
        self.link = UdpLink(('127.0.0.1', port), ('127.0.0.1', sim_port))
        self.got = []
        self.velocity_enu = None         # streamed at 20 Hz while set
        self.climb = 0.0
        self.next_setpoint = 0.0

    def heard(self, kind):
        return [m for m in self.got if m.get_type() == kind]

    def command(self, command, *params):
        params = list(params) + [0.0] * (7 - len(params))
        self.link.send(A.MAVLink_command_long_message(1, 1, command, 0, *params))


@pytest.fixture
def vehicle():
    sim_port, client_port = free_ports(2)
    sim = Px4Sim(Px4SimParams(port=sim_port, client_port=client_port, seed=3))
    client = Client(sim_port, client_port)
    yield sim, client
    sim.close()
    client.link.close()


def run(sim, client, seconds):
    """Tick the vehicle at 50 Hz for ``seconds``, streaming the client's setpoints."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        now = time.monotonic()
        if client.velocity_enu is not None and now >= client.next_setpoint:
            client.link.send(velocity_setpoint(0, 1, 1, np.asarray(client.velocity_enu),
                                               client.climb))
            client.next_setpoint = now + 0.05
        sim.step(now)
        client.got += client.link.receive()
        time.sleep(0.02)


def acks(client, command):
    return [m.result for m in client.heard('COMMAND_ACK') if m.command == command]


def last_mode(client):
    beat = client.heard('HEARTBEAT')[-1]
    return mode_name(beat.custom_mode), is_armed(beat.base_mode)


def offboard(sim, client, climb=0.5):
    """Stream, switch to OFFBOARD, arm, and lift off: PX4's own sequence."""
    client.velocity_enu, client.climb = [0.0, 0.0], climb
    run(sim, client, 1.2)
    client.command(A.MAV_CMD_DO_SET_MODE, A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                   MainMode.OFFBOARD)
    client.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    run(sim, client, 1.5)


def test_it_looks_like_px4_and_refuses_offboard_without_a_setpoint_stream(vehicle):
    sim, client = vehicle
    client.link.send(A.MAVLink_heartbeat_message(A.MAV_TYPE_GCS, A.MAV_AUTOPILOT_INVALID,
                                                 0, 0, 0, 3))
    run(sim, client, 1.1)
    beat = client.heard('HEARTBEAT')[0]
    assert (beat.type, beat.autopilot) == (A.MAV_TYPE_QUADROTOR, A.MAV_AUTOPILOT_PX4)
    assert beat.get_srcSystem() == 1 and beat.get_srcComponent() == 1
    assert last_mode(client) == ('AUTO.LOITER', False)
    assert len(client.heard('LOCAL_POSITION_NED')) >= 25              # ≈ 30 Hz
    client.command(A.MAV_CMD_DO_SET_MODE, A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                   MainMode.OFFBOARD)
    run(sim, client, 0.2)
    assert acks(client, A.MAV_CMD_DO_SET_MODE) == [A.MAV_RESULT_TEMPORARILY_REJECTED]


def test_stream_then_offboard_then_arm_reads_back_offboard_and_climbs(vehicle):
    sim, client = vehicle
    offboard(sim, client)
    assert acks(client, A.MAV_CMD_DO_SET_MODE) == [A.MAV_RESULT_ACCEPTED]
    assert acks(client, A.MAV_CMD_COMPONENT_ARM_DISARM) == [A.MAV_RESULT_ACCEPTED]
    assert last_mode(client) == ('OFFBOARD', True)
    z = client.heard('LOCAL_POSITION_NED')[-1].z
    assert z < -0.4                                         # up is −z in NED


def test_east_moves_east_and_north_moves_north_in_enu(vehicle):
    sim, client = vehicle
    offboard(sim, client)
    for velocity, axis in (([0.5, 0.0], 0), ([0.0, 0.5], 1)):
        client.velocity_enu, client.climb = velocity, 0.0
        run(sim, client, 0.5)                        # the first-order lag settles
        start = sim.true_position_enu
        run(sim, client, 1.0)
        moved = sim.true_position_enu - start
        assert moved[axis] > 0.35 and abs(moved[1 - axis]) < 0.1, moved
        # The client's view (LOCAL_POSITION_NED) agrees with the world's.
        p = client.heard('LOCAL_POSITION_NED')[-1]
        assert np.allclose(ned_to_enu(p.x, p.y, p.z), sim.true_position_enu, atol=0.05)


def test_a_stopped_setpoint_stream_makes_it_hold_after_the_offboard_timeout(vehicle):
    sim, client = vehicle
    offboard(sim, client)
    client.velocity_enu = None                       # the stream stops
    run(sim, client, 0.7)
    assert sim.in_mode(MainMode.OFFBOARD)            # not yet: COM_OF_LOSS_T is 1 s
    run(sim, client, 0.8)
    assert last_mode(client)[0] == 'AUTO.LOITER'
    assert any('offboard signal lost' in m.text for m in client.heard('STATUSTEXT'))
    held = sim.true_position_enu
    run(sim, client, 1.0)
    assert np.linalg.norm(sim.true_position_enu - held) < 0.1     # Hold stays put


def test_takeoff_climbs_to_the_altitude_and_holds(vehicle):
    sim, client = vehicle
    client.command(A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.5)
    run(sim, client, 0.1)
    assert acks(client, A.MAV_CMD_NAV_TAKEOFF) == [A.MAV_RESULT_DENIED]      # not armed
    client.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    client.command(A.MAV_CMD_NAV_TAKEOFF, 0, 0, 0, 0, 0, 0, 1.5)
    run(sim, client, 3.0)
    assert sim.true_position_enu[2] == pytest.approx(1.5, abs=0.15)
    assert sim.in_mode(MainMode.AUTO, AutoMode.LOITER)


def test_bad_input_is_ignored_or_refused(vehicle):
    sim, client = vehicle
    client.link.sock.sendto(b'\xfd\x09garbage that is not mavlink', ('127.0.0.1', sim.p.port))
    bad = velocity_setpoint(0, 1, 1, np.zeros(2), 0.0)
    bad.vx = math.nan
    client.link.send(bad)
    body = velocity_setpoint(0, 1, 1, np.array([1.0, 0.0]), 0.0)
    body.coordinate_frame = A.MAV_FRAME_BODY_FRD
    client.link.send(body)
    client.command(A.MAV_CMD_DO_FLIGHTTERMINATION, 1)
    client.command(A.MAV_CMD_DO_SET_ACTUATOR, 2.0)
    run(sim, client, 0.3)
    assert not np.any(sim.setpoint) and sim.setpoint_s == -math.inf
    assert acks(client, A.MAV_CMD_DO_FLIGHTTERMINATION) == [A.MAV_RESULT_UNSUPPORTED]
    assert acks(client, A.MAV_CMD_DO_SET_ACTUATOR) == [A.MAV_RESULT_DENIED]
    assert np.isfinite(sim.position).all()


def test_the_pump_drains_the_tank_and_flight_drains_the_battery(vehicle):
    sim, client = vehicle
    offboard(sim, client)
    client.command(A.MAV_CMD_DO_SET_ACTUATOR, 1.0)
    client.velocity_enu, client.climb = [0.5, 0.0], 0.0
    battery = sim.battery
    run(sim, client, 2.0)
    assert sim.water == pytest.approx(1.0 - 2.0 * sim.p.pump_flow_ps, abs=0.02)
    assert sim.battery < battery
    water = [m.value for m in client.heard('NAMED_VALUE_FLOAT') if m.name == 'water']
    assert water[-1] < 1.0
    remaining = client.heard('SYS_STATUS')[-1].battery_remaining
    assert remaining == round(sim.battery * 100) or remaining == round(battery * 100)


def test_a_link_stamps_each_message_with_its_arrival_and_counts_garbage():
    """receive_stamped: the kernel's arrival time of each datagram (the bridge benchmark's
    clock), between sending and reading; a datagram that is no MAVLink is counted as bad."""
    a_port, b_port = free_ports(2)
    a = UdpLink(('127.0.0.1', a_port), ('127.0.0.1', b_port), system_id=1)
    b = UdpLink(('127.0.0.1', b_port), ('127.0.0.1', a_port), system_id=2)
    try:
        b.stamp_arrivals()
        # Linux turns receive stamping on for the whole stack a moment later (a deferred
        # switch), when no socket had it on.
        time.sleep(0.2)
        sent = time.time()
        a.send(A.MAVLink_heartbeat_message(6, 8, 0, 0, 4, 3))
        a.sock.sendto(b'not mavlink at all', ('127.0.0.1', b_port))
        time.sleep(0.2)
        got = b.receive_stamped()
        read = time.time()
        assert [m.get_type() for m, _ in got] == ['HEARTBEAT']
        (_, stamp), = got
        assert sent <= stamp <= read - 0.1        # stamped on arrival, not when read
        assert b.bad >= 1 and b.peer == ('127.0.0.1', a_port)
    finally:
        a.close()
        b.close()


def test_the_parameter_protocol_answers_every_request_with_the_value_it_holds(vehicle):
    sim, client = vehicle
    real, integer = A.MAV_PARAM_TYPE_REAL32, A.MAV_PARAM_TYPE_INT32

    def ask(message):
        client.got.clear()
        client.link.send(message)
        run(sim, client, 0.1)
        return {read_id(m.param_id): decode(m.param_value, m.param_type)
                for m in client.heard('PARAM_VALUE')}

    assert ask(A.MAVLink_param_request_list_message(1, 1)) == {
        'COM_OF_LOSS_T': 1.0, 'COM_OBL_RC_ACT': 5.0,               # PX4's default, Hold
        'COM_LOW_BAT_ACT': 2.0, 'BAT_EMERGEN_THR': pytest.approx(0.05)}   # Land at 5 %
    assert ask(A.MAVLink_param_set_message(1, 1, b'COM_OF_LOSS_T', 0.4, real)) == {
        'COM_OF_LOSS_T': pytest.approx(0.4)}
    assert sim.offboard_loss_s == pytest.approx(0.4)
    # Refused sets are answered with the value kept: wrong type, out of range, NaN, and a
    # failsafe this vehicle does not fly.
    for message in (A.MAVLink_param_set_message(1, 1, b'COM_OF_LOSS_T', encode(3, integer),
                                                integer),
                    A.MAVLink_param_set_message(1, 1, b'COM_OF_LOSS_T', 61.0, real),
                    A.MAVLink_param_set_message(1, 1, b'COM_OF_LOSS_T', math.nan, real)):
        assert ask(message) == {'COM_OF_LOSS_T': pytest.approx(0.4)}
    assert ask(A.MAVLink_param_set_message(1, 1, b'COM_OBL_RC_ACT', encode(3, integer),
                                           integer)) == {'COM_OBL_RC_ACT': 5.0}
    # By index, and an unknown name or another system: no answer, as from PX4.
    assert ask(A.MAVLink_param_request_read_message(1, 1, b'', 1)) == {'COM_OBL_RC_ACT': 5.0}
    assert ask(A.MAVLink_param_request_read_message(1, 1, b'NO_SUCH_PARAM', -1)) == {}
    assert ask(A.MAVLink_param_request_read_message(7, 1, b'COM_OF_LOSS_T', -1)) == {}


def test_it_holds_after_the_offboard_timeout_it_was_given(vehicle):
    sim, client = vehicle
    client.link.send(A.MAVLink_param_set_message(1, 1, b'COM_OF_LOSS_T', 0.6,
                                                 A.MAV_PARAM_TYPE_REAL32))
    offboard(sim, client)
    client.velocity_enu = None                       # the stream stops
    run(sim, client, 0.3)
    assert sim.in_mode(MainMode.OFFBOARD)
    run(sim, client, 0.6)                            # 0.9 s: past 0.6, short of PX4's 1 s
    assert sim.in_mode(MainMode.AUTO, AutoMode.LOITER)


def test_at_the_emergency_level_it_lands_where_it_is_and_will_not_take_off_again(vehicle):
    sim, client = vehicle
    offboard(sim, client)
    client.velocity_enu, client.climb = [0.4, 0.0], 0.0
    run(sim, client, 0.5)
    assert last_mode(client) == ('OFFBOARD', True)
    sim.battery = sim.p.emergency_battery          # a flight's worth of drain, at once
    run(sim, client, 4.0)                          # 0.5 m/s down from about 1 m, then disarm
    assert 'Failsafe: battery emergency, landing' in sim.events
    assert sim.landed and not sim.armed and last_mode(client)[1] is False
    where = sim.position.copy()
    # Asked to fly again, it refuses: no OFFBOARD, no arming, and it stays where it landed.
    client.got.clear()
    client.command(A.MAV_CMD_DO_SET_MODE, A.MAV_MODE_FLAG_CUSTOM_MODE_ENABLED,
                   MainMode.OFFBOARD)
    client.command(A.MAV_CMD_COMPONENT_ARM_DISARM, 1)
    run(sim, client, 0.5)
    assert acks(client, A.MAV_CMD_DO_SET_MODE) == [A.MAV_RESULT_DENIED]
    assert acks(client, A.MAV_CMD_COMPONENT_ARM_DISARM) == [A.MAV_RESULT_DENIED]
    assert not sim.armed and np.allclose(sim.position, where)


def test_with_a_warning_only_battery_failsafe_it_flies_on(vehicle):
    sim, client = vehicle
    offboard(sim, client)
    client.link.send(A.MAVLink_param_set_message(1, 1, b'COM_LOW_BAT_ACT',
                                                 encode(0, A.MAV_PARAM_TYPE_INT32),
                                                 A.MAV_PARAM_TYPE_INT32))
    sim.battery = sim.p.emergency_battery
    run(sim, client, 1.0)
    assert last_mode(client) == ('OFFBOARD', True) and not sim.landed
