"""The bridge's offboard client against the PX4-like simulator, over UDP on loopback."""

import math
import time

import numpy as np
import pytest

from px4_bridge.offboard import OffboardClient, OffboardParams
from px4_bridge.px4_protocol import Geofence, MainMode
from px4_bridge.px4_sim import Px4Sim, Px4SimParams
from tests.udp_kit import free_ports


@pytest.fixture
def pair():
    sim_port, port = free_ports(2)
    sim = Px4Sim(Px4SimParams(port=sim_port, client_port=port, seed=5))
    client = OffboardClient(OffboardParams(bind_host='127.0.0.1', port=port,
                                           peer_host='127.0.0.1', peer_port=sim_port))
    yield sim, client
    sim.close()
    client.close()


def run(sim, client, seconds, sim_on=True, client_on=True, command=None,
        until=lambda: False):
    """Both ends at 50 Hz for ``seconds`` (or until ``until()``); ``command`` (velocity,
    climb) renewed each tick."""
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        now = time.monotonic()
        if command is not None:
            client.set_command(np.asarray(command[0], float), command[1], now)
        if sim_on:
            sim.step(now)
        if client_on:
            client.tick(now)
        if until():
            return
        time.sleep(0.02)


def start(sim, client):
    client.start(time.monotonic())
    run(sim, client, 5.0, command=([0.0, 0.0], 0.5), until=lambda: client.in_offboard)
    assert client.in_offboard, client.reports
    run(sim, client, 0.5, command=([0.0, 0.0], 0.5))      # off the ground


def test_start_streams_then_switches_to_offboard_and_arms(pair):
    sim, client = pair
    run(sim, client, 0.5)
    assert client.link_up and 'link up' in client.reports[0]
    start(sim, client)
    assert 'in OFFBOARD and armed' in client.reports
    assert sim.in_mode(MainMode.OFFBOARD) and sim.armed
    assert client.streamed >= 20 * 3                       # ≥ 20 Hz from the start


def test_cmd_vel_east_flies_east_and_the_altitude_is_held(pair):
    sim, client = pair
    start(sim, client)
    run(sim, client, 1.0, command=([0.0, 0.0], 0.0))
    before = client.telemetry.position_enu.copy()
    run(sim, client, 2.0, command=([0.4, 0.0], 0.0))
    moved = client.telemetry.position_enu - before
    assert moved[0] > 0.6 and abs(moved[1]) < 0.15 and abs(moved[2]) < 0.05, moved
    assert np.allclose(client.telemetry.position_enu, sim.true_position_enu, atol=0.05)


def test_a_stopped_cmd_vel_stream_makes_the_vehicle_hover(pair):
    sim, client = pair
    start(sim, client)
    run(sim, client, 1.0, command=([0.4, 0.0], 0.0))
    run(sim, client, 1.5)                                  # no more cmd_vel
    assert np.array_equal(client.last_setpoint, [0.0, 0.0, 0.0])
    assert np.linalg.norm(sim.velocity[:2]) < 0.05
    assert sim.in_mode(MainMode.OFFBOARD)                  # the stream itself goes on


def test_a_stopped_setpoint_stream_sends_px4_to_hold_and_the_bridge_brings_it_back(pair):
    sim, client = pair
    start(sim, client)
    run(sim, client, 1.5, client_on=False)                 # the bridge stalls
    assert sim.in_mode(MainMode.AUTO, 3)                   # AUTO.LOITER: PX4's Hold
    def back():
        return (any('left OFFBOARD' in r for r in client.reports)
                and client.in_offboard and sim.in_mode(MainMode.OFFBOARD))
    run(sim, client, 6.0, command=([0.0, 0.0], 0.0), until=back)
    assert any('left OFFBOARD for AUTO.LOITER' in r for r in client.reports), client.reports
    assert client.in_offboard and sim.in_mode(MainMode.OFFBOARD)


def test_a_dropped_link_is_detected_and_recovered(pair):
    sim, client = pair
    start(sim, client)
    run(sim, client, 2.5, sim_on=False, command=([0.0, 0.0], 0.0))   # the autopilot is silent
    assert not client.link_up and any('link lost' in r for r in client.reports)
    run(sim, client, 5.0, command=([0.0, 0.0], 0.0),
        until=lambda: client.link_up and client.in_offboard)
    assert client.link_up and client.in_offboard, client.reports


def test_the_geofence_keeps_setpoints_from_leaving_the_domain(pair):
    sim, client = pair
    client.fence = Geofence(-1.0, 0.05, -1.0, 1.0, margin_m=0.1)      # the east edge is here
    start(sim, client)
    # The fence needs the vehicle's position: on a slow machine its telemetry can come later
    # than the switch to OFFBOARD, so wait for it (up to 5 s) before judging the setpoints.
    run(sim, client, 5.0, command=([0.5, 0.2], 0.0),
        until=lambda: np.isfinite(client.telemetry.position_enu[:2]).all())
    # Every setpoint beside what the vehicle reported when it was made. The motion noise can
    # carry the vehicle back inside the fence's margin after it stopped there, and then east
    # is allowed again: judge each setpoint by the position it was made at, not the last one.
    # Only the ticks that streamed a setpoint (the stream's rate is not the loop's).
    ticks, sent = [], [client.streamed]

    def record():
        if client.streamed > sent[-1]:
            ticks.append((client.telemetry.position_enu[0], *client.last_setpoint[:2]))
        sent.append(client.streamed)
    run(sim, client, 1.5, command=([0.5, 0.2], 0.0), until=record)
    x, east, north = np.array(ticks).T
    # A position can arrive in the tick after the setpoint it would have changed: 2 cm (a
    # tick's flight at full speed, and the noise) either side of the edge is not judged.
    high = client.fence.x_max - client.fence.margin_m
    past = x >= high + 0.02
    assert past.any(), 'the vehicle never reached the fence'
    assert (east[past] == 0.0).all() and (east[x < high - 0.02] == 0.5).all()
    # (Where the vehicle ends up is not judged: the fence holds back the setpoints, and the
    # motion noise alone carried it a centimetre past x_max with east at 0 in a CI run.)
    assert north == pytest.approx(0.2)                      # along the fence: untouched


def test_the_pump_follows_flow_cmd_through_an_actuator_command(pair):
    sim, client = pair
    start(sim, client)
    client.set_pump(0.6)
    run(sim, client, 0.5, command=([0.0, 0.0], 0.0))
    assert sim.pump == pytest.approx(0.6)
    client.set_pump(float('nan'))                          # ignored
    run(sim, client, 0.3, command=([0.0, 0.0], 0.0))
    assert sim.pump == pytest.approx(0.6)


def test_a_non_finite_command_is_refused_and_streams_hover(pair):
    sim, client = pair
    start(sim, client)
    client.set_command(np.array([float('nan'), 0.0]), 0.0, time.monotonic())
    run(sim, client, 0.2)
    assert np.array_equal(client.last_setpoint, [0.0, 0.0, 0.0])
    assert any('non-finite' in r for r in client.reports)


def test_with_signing_on_only_commands_signed_with_the_key_are_obeyed(tmp_path):
    key, other = tmp_path / 'key', tmp_path / 'other'
    key.write_text(bytes(range(32)).hex() + '\n')
    other.write_bytes(bytes(range(1, 33)))
    sim_port, port = free_ports(2)
    sim = Px4Sim(Px4SimParams(port=sim_port, client_port=port, signing_key_file=str(key)))
    try:
        for key_file, obeyed in (('', False), (str(other), False), (str(key), True)):
            client = OffboardClient(OffboardParams(
                bind_host='127.0.0.1', port=port, peer_host='127.0.0.1', peer_port=sim_port,
                signing_key_file=key_file))
            try:
                rejected = sim.link.bad
                client.start(time.monotonic())
                # The signed pair stops as soon as it is in OFFBOARD: a long limit costs
                # nothing and rides out a busy machine (a full suite run once needed > 3 s).
                run(sim, client, 8.0 if obeyed else 3.0, command=([0.0, 0.0], 0.3),
                    until=lambda: client.in_offboard)
                assert sim.armed == obeyed and client.in_offboard == obeyed, key_file
                if not obeyed:
                    assert sim.link.bad > rejected           # heard, and dropped
                    assert sim.setpoint_s == -math.inf
            finally:
                client.close()
    finally:
        sim.close()


def test_a_bad_signing_key_file_is_refused(tmp_path):
    bad = tmp_path / 'bad'
    bad.write_text('not a key')
    with pytest.raises(ValueError, match='32 bytes or 64 hex digits'):
        OffboardClient(OffboardParams(bind_host='127.0.0.1', port=0,
                                      signing_key_file=str(bad)))


def flown_blind(offboard_loss_timeout_s):
    """How far a drone flying east at 0.5 m/s goes once its bridge falls silent, with the
    bridge's COM_OF_LOSS_T; and the client's reports."""
    sim_port, port = free_ports(2)
    sim = Px4Sim(Px4SimParams(port=sim_port, client_port=port, seed=5))
    client = OffboardClient(OffboardParams(bind_host='127.0.0.1', port=port,
                                           peer_host='127.0.0.1', peer_port=sim_port,
                                           offboard_loss_timeout_s=offboard_loss_timeout_s))
    try:
        start(sim, client)
        run(sim, client, 1.0, command=([0.5, 0.0], 0.0))      # at speed
        cut = sim.true_position_enu
        run(sim, client, 2.5, client_on=False)                 # silent: Hold, and held
        assert sim.in_mode(MainMode.AUTO, 3), sim.events
        return float(np.hypot(*(sim.true_position_enu - cut)[:2])), client.reports
    finally:
        sim.close()
        client.close()


def test_the_bridge_sets_a_short_offboard_timeout_so_a_silent_bridge_costs_less_blind_flight():
    short, reports = flown_blind(0.5)
    assert 'COM_OF_LOSS_T = 0.5 (set)' in reports and 'COM_OBL_RC_ACT = 5 (Hold)' in reports
    default, reports = flown_blind(0.0)                        # the autopilot's own: 1 s
    assert 'COM_OF_LOSS_T = 1' in reports
    # 0.5 m/s for the timeout, plus the tick's and the lag's share.
    assert short < 0.5 * 0.5 + 0.12 and default > 0.5 * 1.0 - 0.05, (short, default)
    assert default - short > 0.15


def test_an_autopilot_that_keeps_its_timeout_is_reported_and_the_mission_still_starts(pair):
    sim, client = pair
    sim.params['COM_OF_LOSS_T'].high = 0.2                     # it takes no more than 0.2 s
    start(sim, client)
    assert any('COM_OF_LOSS_T: the autopilot keeps 1, not 0.5' in r for r in client.reports), \
        client.reports
    assert sim.offboard_loss_s == 1.0 and client.in_offboard


@pytest.mark.parametrize('value', [-0.1, 0.05, 61.0, math.nan])
def test_an_offboard_timeout_out_of_range_is_refused_by_name(value):
    with pytest.raises(ValueError, match='offboard_loss_timeout_s'):
        OffboardParams(offboard_loss_timeout_s=value)
