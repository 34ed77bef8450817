"""The bridge node over real DDS, talking MAVLink to the PX4-like simulator on loopback."""

import json
import threading
import time

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from rclpy.node import Node
from sensor_msgs.msg import BatteryState
from std_msgs.msg import Float32, Header
from std_srvs.srv import Trigger

from fire_env import messages as m
from fire_env.params import ParameterError
from firefleet.cli import main
from firefleet.mission_config import NodeSpec
from firefleet.scenario import load_scenario
from px4_bridge.px4_protocol import MainMode
from px4_bridge.px4_sim import Px4Sim, Px4SimParams
from tests.ros_kit import build, ros_domain, spin
from tests.udp_kit import free_ports

BRIDGE = NodeSpec('px4_bridge', 'bridge_node', 'px4_bridge.bridge_node', 'bridge', 'uav1',
                  {'drone': 1, 'team_size': 1})


class Pilot(Node):
    """Plays the controller: cmd_vel and flow_cmd out, the vehicle's topics in."""

    def __init__(self):
        super().__init__('pilot')
        self.velocity = np.zeros(2)
        self.climb = 0.3                 # off the ground: the pump sprays only in the air
        self.cmd = self.create_publisher(m.TwistStamped, '/uav1/cmd_vel', m.STREAM_QOS)
        self.flow = self.create_publisher(Float32, '/uav1/flow_cmd', m.STREAM_QOS)
        self.start = self.create_publisher(Header, '/mission/start', m.LATCHED_QOS)
        self.got = {'pose': [], 'battery': [], 'water': [], 'diagnostics': []}
        for name, kind, qos in (('pose', PoseStamped, m.STREAM_QOS),
                                ('battery', BatteryState, m.STREAM_QOS),
                                ('water', Float32, m.STREAM_QOS),
                                ('diagnostics', DiagnosticArray, m.RECORD_QOS)):
            self.create_subscription(kind, f'/uav1/{name}',
                                     lambda message, n=name: self.got[n].append(message), qos)
        self.create_timer(0.05, self.send)
        self.sending = True

    def send(self):
        if self.sending:
            now = self.get_clock().now().nanoseconds * 1e-9
            self.cmd.publish(m.twist_message(now, self.velocity, self.climb))
            self.flow.publish(Float32(data=0.025))


@pytest.fixture
def flight():
    experiment = load_scenario('experiment')
    sim_port, port = free_ports(2)
    sim = Px4Sim(Px4SimParams(port=sim_port, client_port=port, start_enu_m=(0.5, -0.5, 0.0)))
    stop = threading.Event()

    def autopilot():                     # PX4 runs on its own clock, beside the node
        while not stop.is_set():
            sim.step()
            time.sleep(0.02)
    thread = threading.Thread(target=autopilot, daemon=True)
    thread.start()
    with ros_domain(189) as executor:
        bridge = build(BRIDGE, experiment, port=port, peer_host='127.0.0.1',
                       peer_port=sim_port, bind_host='127.0.0.1')
        pilot = Pilot()
        for node in (bridge, pilot):
            executor.add_node(node)
        yield sim, bridge, pilot, executor
        bridge.close()
    stop.set()
    thread.join(timeout=5)
    sim.close()


def test_mission_start_puts_px4_in_offboard_and_cmd_vel_east_flies_east(flight):
    sim, bridge, pilot, executor = flight
    pilot.start.publish(m.header(0.0))
    spin(executor, 8.0, until=lambda: bridge.client.in_offboard)
    assert bridge.client.in_offboard, bridge.client.reports
    spin(executor, 1.0)
    pilot.velocity = np.array([0.3, 0.0])
    start = sim.true_position_enu
    spin(executor, 2.0)
    moved = sim.true_position_enu - start
    assert moved[0] > 0.35 and abs(moved[1]) < 0.15, moved
    poses = pilot.got['pose']
    assert poses and all(p.header.frame_id == 'map' for p in poses)
    last = poses[-1].pose.position
    assert np.allclose([last.x, last.y], sim.true_position_enu[:2], atol=0.1)
    assert pilot.got['battery'] and 0.0 < pilot.got['battery'][-1].percentage <= 1.0
    assert pilot.got['water'] and pilot.got['water'][-1].data < 1.0     # the pump ran
    assert sim.pump == pytest.approx(0.025 / 0.05)            # flow_cmd / f_max
    values = m.diagnostics_values(pilot.got['diagnostics'][-1])[1][0][3]
    assert values['mode'] == 'OFFBOARD' and values['phase'] == 'offboard'
    # The offboard timeout the bridge set on the autopilot, and its failsafe (Hold).
    assert m.diagnostic_number(values, 'offboard_loss_timeout_s') == pytest.approx(0.5)
    assert m.diagnostic_number(values, 'offboard_loss_action') == 5
    assert sim.offboard_loss_s == pytest.approx(0.5)
    # The battery failsafe it read: land at 5 %.
    assert m.diagnostic_number(values, 'low_battery_action') == 2
    assert m.diagnostic_number(values, 'emergency_battery') == pytest.approx(0.05)
    assert 'COM_LOW_BAT_ACT = 2 (Land)' in bridge.client.reports


def test_the_autopilot_s_battery_failsafe_grounds_the_drone_and_the_bridge_stands_down(
        flight):
    sim, bridge, pilot, executor = flight
    pilot.start.publish(m.header(0.0))
    spin(executor, 8.0, until=lambda: bridge.client.in_offboard)
    assert bridge.client.in_offboard, bridge.client.reports
    pilot.velocity = np.array([0.3, 0.0])
    spin(executor, 1.0)
    sim.battery = 0.05                        # outside C (the experiment's is at -1.2, -1.2)
    spin(executor, 6.0, until=lambda: sim.landed and not sim.armed and bridge.grounded)
    assert bridge.grounded and sim.landed and not sim.armed
    assert 'Failsafe: battery emergency, landing' in sim.events
    spin(executor, 2.0)                       # and it stays down: the bridge asks no more
    assert not sim.armed and bridge.client.phase == 'idle'
    assert pilot.got['battery'][-1].power_supply_status == \
        BatteryState.POWER_SUPPLY_STATUS_NOT_CHARGING
    values = m.diagnostics_values(pilot.got['diagnostics'][-1])[1][0][3]
    assert values['grounded'] == 'True'


def test_a_silent_controller_means_hover_and_the_hold_service_means_px4_hold(flight):
    sim, bridge, pilot, executor = flight
    pilot.start.publish(m.header(0.0))
    spin(executor, 8.0, until=lambda: bridge.client.in_offboard)
    pilot.velocity = np.array([0.3, 0.2])
    spin(executor, 1.0)
    pilot.sending = False                                  # cmd_vel stops
    spin(executor, 1.5)
    assert np.array_equal(bridge.client.last_setpoint, [0.0, 0.0, 0.0])
    assert np.linalg.norm(sim.velocity[:2]) < 0.05
    client = pilot.create_client(Trigger, '/uav1/hold')
    assert client.wait_for_service(timeout_sec=5.0)
    future = client.call_async(Trigger.Request())
    # The bridge sends the mode command inside the service call, so the simulator can be in
    # Hold before the service's response has reached the client: wait for both.
    spin(executor, 3.0, until=lambda: future.done() and sim.in_mode(MainMode.AUTO, 3))
    assert future.done() and future.result().success
    assert sim.in_mode(MainMode.AUTO, 3)                   # AUTO.LOITER


def test_a_bad_link_parameter_is_refused_by_name():
    experiment = load_scenario('experiment')
    with ros_domain(190):
        with pytest.raises(ParameterError, match='offboard.peer_port'):
            build(BRIDGE, experiment, peer_port=0)
        with pytest.raises(ParameterError, match='offboard.offboard_loss_timeout_s'):
            build(BRIDGE, experiment, offboard_loss_timeout_s=0.05)


def test_a_bad_cmd_vel_is_refused_and_never_reaches_px4(flight):
    sim, bridge, pilot, executor = flight
    pilot.sending = False
    nan = m.twist_message(0.0, np.array([float('nan'), 0.0]), 0.0)
    odom = m.twist_message(0.0, np.array([0.3, 0.0]), 0.0)
    odom.header.frame_id = 'odom'
    for message in (nan, odom) * 5:
        pilot.cmd.publish(message)
        spin(executor, 0.05)
    spin(executor, 0.5)
    assert bridge.inputs.rejected['cmd_vel'] >= 2
    assert np.isfinite(bridge.client.last_setpoint).all()
    assert np.isfinite(sim.setpoint).all() and not np.any(sim.setpoint[:2])


def test_bench_bridge_prints_and_writes_the_same_figures_for_both_phase_cases(tmp_path,
                                                                             capsys):
    out = tmp_path / 'bridge.json'
    assert main(['bench', 'bridge', '--drones', '2', '--duration', '1',
                 '--json', str(out)]) == 0
    printed = capsys.readouterr().out
    result = json.loads(out.read_text())
    assert result['bridges'] == 2 and set(result['cases']) == {'independent', 'burst'}
    for case in result['cases'].values():
        assert case['commands'] >= 30 and case['commands_lost'] < case['commands']
        assert 0 < case['latency_ms_p50'] <= case['latency_ms_p95']
        assert f'p95 {case["latency_ms_p95"]:.2f}' in printed
        assert min(case['setpoint_rate_hz']) >= 15.0        # the stream fills the gaps
        assert len(case['cpu_share_per_bridge']) == 2


def test_the_bench_commander_keeps_each_drones_phase_and_numbers_its_commands():
    from firefleet.bench_bridge import Commander, phase_cases

    cases = phase_cases(3, 20.0)
    assert cases['burst'] == [0.0] * 3
    independent = cases['independent']
    assert all(0.0 <= p < 0.05 for p in independent) and len(set(independent)) == 3
    assert phase_cases(3, 20.0) == cases                          # seeded: every run alike
    with ros_domain(198) as executor:
        commander = Commander(3, 20.0)
        executor.add_node(commander)
        commander.set_phases(independent)
        # The schedule: drone i due phase i into every period, whatever it published before.
        offsets = (np.array(commander.due) - commander.due[0]) % 0.05
        assert np.allclose(offsets, (np.array(independent) - independent[0]) % 0.05)
        commander.publish_until(max(commander.due))                 # under way
        commander.sent = [{} for _ in range(3)]
        commander.publish_until(time.monotonic() + 0.5)
        assert np.allclose((np.array(commander.due) - commander.due[0]) % 0.05, offsets)
        for sent in commander.sent:             # about ten each, numbered without a gap
            seqs = sorted(sent)
            assert seqs == list(range(seqs[0], seqs[0] + len(seqs))) and len(seqs) >= 8
