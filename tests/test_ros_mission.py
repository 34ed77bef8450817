"""The ROS 2 stack in one process over real DDS: a short mission, frames, units, one-hop maps."""

import dataclasses
import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import OccupancyGrid, Path
from rclpy.node import Node
from sensor_msgs.msg import BatteryState, Image, PointCloud2

from fire_env import messages as m
from fire_env.regions import deployment_band
from firefleet.scenario import load_scenario
from firefleet.mission_config import mission_nodes
from tests.ros_kit import build, controller_and_feeder, mission, ros_domain, spin
from uav_density_controller.layers import WORKING_ALTITUDE_M


class Probe(Node):
    """Keeps every message of the topics it is told about."""

    def __init__(self, topics):
        super().__init__('probe')
        self.got = {topic: [] for topic, _, _ in topics}
        for topic, kind, qos in topics:
            self.create_subscription(kind, topic, lambda msg, t=topic: self.got[t].append(msg),
                                     qos)


@pytest.fixture(scope='module')
def experiment():
    return load_scenario('experiment')


def test_a_two_drone_mission_over_dds_flies_to_the_fire_sprays_and_stays_out_of_a(experiment):
    topics = [('/uav2/cmd_vel', TwistStamped, m.STREAM_QOS),
              ('/uav2/pose', PoseStamped, m.STREAM_QOS),
              ('/uav2/battery', BatteryState, m.STREAM_QOS),
              ('/uav2/local_map', PointCloud2, m.STREAM_QOS),
              ('/uav2/charge_path', Path, m.LATCHED_QOS),
              ('/uav2/diagnostics', DiagnosticArray, m.RECORD_QOS),
              ('/fire/temperature', Image, m.STREAM_QOS),
              ('/fire/unsafe_region', OccupancyGrid, m.LATCHED_QOS)]
    with ros_domain(171) as executor:
        nodes = mission(executor, experiment, 2, duration_s=4.0)
        probe = Probe(topics)
        executor.add_node(probe)
        monitor = nodes['mission_monitor']
        spin(executor, 60.0, until=lambda: monitor.done)
        assert monitor.done, f'the mission did not finish; missing: {monitor.missing()}'
        summary = monitor.summary(False)
        got = probe.got

    assert not summary['not_ready']
    assert summary['duration_s'] >= 4.0 - 1e-6
    # Frames and units (REP 103/105): metres, m/s, kelvin, fractions, frame map.
    for topic in ('/uav2/cmd_vel', '/uav2/pose', '/uav2/battery', '/uav2/local_map',
                  '/uav2/charge_path', '/fire/temperature', '/fire/unsafe_region'):
        assert got[topic], f'nothing arrived on {topic}'
        assert all(msg.header.frame_id == 'map' for msg in got[topic]), topic
    speeds = [np.hypot(c.twist.linear.x, c.twist.linear.y) for c in got['/uav2/cmd_vel']]
    assert max(speeds) <= experiment.controller.max_speed_mps + 1e-9 and max(speeds) > 0.05
    assert all(np.isfinite([c.twist.linear.x, c.twist.linear.y]).all()
               for c in got['/uav2/cmd_vel'])
    assert got['/uav2/pose'][-1].pose.position.z == pytest.approx(WORKING_ALTITUDE_M, abs=0.2)
    energy = [b.percentage for b in got['/uav2/battery']]
    assert all(0.0 <= e <= 1.0 for e in energy) and energy[-1] < energy[0]
    grid = experiment.grid
    _, temperature = m.image_temperature(got['/fire/temperature'][-1], grid)
    assert 250.0 < temperature.min() and temperature.max() < 3000.0      # kelvin
    _, path = m.path_waypoints(got['/uav2/charge_path'][-1])
    assert experiment.charger.contains(*path[-1])
    assert [f.name for f in got['/uav2/local_map'][0].fields] == ['x', 'y', 'temperature',
                                                                  'certainty']
    # Drone 2 starts 0.8 m from the fire: it closes in on the band D and sprays.
    band = deployment_band(temperature, experiment.regions)
    cells = np.column_stack([grid.x_centres[np.nonzero(band)[1]],
                             grid.y_centres[np.nonzero(band)[0]]])

    def gap(pose):
        return float(np.min(np.hypot(*(cells - [pose.pose.position.x,
                                                pose.pose.position.y]).T)))
    assert gap(got['/uav2/pose'][-1]) < gap(got['/uav2/pose'][0])
    assert summary['water_used'] > 0.0
    assert summary['a_entries'] == 0 and summary['collisions'] == 0
    assert summary['energy_violations'] == 0
    assert summary['controller_ms_median'] is not None
    # Per step, each drone's true position, last h_E and whether it flies home: enough to
    # trace a failure afterwards from the summary alone.
    series = summary['series']
    steps = len(series['time_s'])
    assert [len(series[k]) for k in ('true_position_m', 'energy_barrier', 'returning',
                                     'planner_status')] == [steps] * 4
    # Each planner's newest result, per step: both planned a path home at some point.
    for drone in range(2):
        assert 'ok' in {row[drone] for row in series['planner_status']}
    final = series['true_position_m'][-1]
    assert len(final) == 2 and all(experiment.grid.contains(*xy) for xy in final)
    # h_E is NaN (null in the JSON) only while a drone is over C, where it has none.
    for drone in range(2):
        assert any(math.isfinite(h[drone]) for h in series['energy_barrier'])
    assert all(isinstance(r, bool) for r in series['returning'][-1])
    # A step's latency runs from its pose's stamp to its command handed to DDS: it spans the
    # step's own compute time (one clock here: the ROS clock is the system's).
    steps = [values for _, _, _, values in
             (s for d in got['/uav2/diagnostics'] for s in m.diagnostics_values(d)[1])
             if 'latency_ms' in values]
    assert steps
    assert all(float(v['latency_ms']) >= float(v['step_ms']) for v in steps)


def test_a_local_map_reaches_a_neighbour_and_never_a_drone_out_of_range(experiment):
    # A and B 0.9 m apart (within d = 1.1 m), C 2.5 m away from both, all far from the fire.
    team = dataclasses.replace(experiment.team, size=3, start_x_m=(1.2, 1.2, -1.3),
                               start_y_m=(1.3, 0.4, 1.3), start_energy=(0.9, 0.9, 0.9))
    scenario = dataclasses.replace(experiment, team=team)
    with ros_domain(172) as executor:
        nodes = mission(executor, scenario, 3, duration_s=2.0)
        # Every scan the fire sends each drone, recorded where it is published (a listener
        # could miss one under load; the controllers must not fuse anything else).
        own = {k: set() for k in (1, 2, 3)}
        fire = nodes['fire_env']
        for k in (1, 2, 3):
            publisher = fire.pub_thermal[k - 1]

            def publish(cloud, k=k, original=publisher.publish):
                for scan in m.cloud_scans(cloud, scenario.grid):
                    own[k].update(zip(scan.rows.tolist(), scan.cols.tolist()))
                original(cloud)
            publisher.publish = publish
        monitor = nodes['mission_monitor']
        spin(executor, 60.0, until=lambda: monitor.done)
        assert monitor.done
        maps = {k: nodes[f'uav{k}_controller'].map for k in (1, 2, 3)}

    def known(k):
        rows, cols = np.nonzero(np.isfinite(maps[k].temperature))
        return set(zip(rows.tolist(), cols.tolist()))
    # B holds cells only A measured; C holds nothing but its own measurements.
    assert known(2) - own[2] and (known(2) - own[2]) <= own[1]
    assert known(3) <= own[3]
    assert not (known(3) & (own[1] - own[3]))


def test_the_controller_rate_counts_control_steps_not_the_watchdog_hovers(experiment):
    spec = next(s for s in mission_nodes(experiment, 1) if s.label == 'mission_monitor')
    with ros_domain(188) as executor:
        monitor = build(spec, experiment)
        executor.add_node(monitor)
        monitor.started_at = 0.0
        step = m.diagnostics_message(1.0, 'uav1/controller', 0, 'ok',
                                     {'status': 'ok', 'step': 1, 'step_ms': 2.5,
                                      'latency_ms': 3.0, 'vx_mps': 0.1, 'vy_mps': 0.0,
                                      'flow_ps': 0.0})
        watchdog = m.diagnostics_message(1.5, 'uav1/controller', 1, 'stale input: pose',
                                         {'status': 'hover', 'step': 1, 'vx_mps': 0.0,
                                          'vy_mps': 0.0, 'flow_ps': 0.0})
        for message in (step, watchdog, watchdog):
            monitor._on_diag(0, message)
        assert monitor.step_count == [1]
        assert monitor.latency_ms == [[3.0]]


def test_a_teammate_whose_pose_stops_stays_an_obstacle_where_last_seen_until_lost_timeout(
        experiment):
    # A cut radio link: the autopilot holds the drone in place, and its pose stops coming.
    with ros_domain(175) as executor:
        controller, feeder = controller_and_feeder(executor, experiment)
        pose_pub = feeder.create_publisher(PoseStamped, '/uav2/pose', m.STREAM_QOS)
        cmd_pub = feeder.create_publisher(TwistStamped, '/uav2/cmd_vel', m.STREAM_QOS)
        here = np.array([0.0, -0.5])

        def heard_of_uav2():
            pose_pub.publish(m.pose_message(1.0, 0.3, -0.5, WORKING_ALTITUDE_M))
            cmd_pub.publish(m.twist_message(1.0, np.array([0.2, 0.0])))
            spin(executor, 0.1)
            return 2 in controller.neighbours(100.0, here)
        assert any(heard_of_uav2() for _ in range(50)), 'uav2 never became a neighbour'
        assert controller.lost == [] and controller.silent == []
        assert controller.neighbours(100.0, here)[2].velocity_mps.tolist() == [0.2, 0.0]
        assert not controller.neighbours(100.0, here)[2].docked

        def seen_on_its_pad():     # a pose at 0 m: docked, as the batch team has it
            pose_pub.publish(m.pose_message(1.1, 0.3, -0.5, 0.0))
            spin(executor, 0.1)
            return controller.neighbours(100.0, here)[2].docked
        assert any(seen_on_its_pad() for _ in range(50)), 'uav2 on its pad not seen docked'
        assert math.isnan(controller.neighbours(100.0, here)[2].energy)   # no battery heard
        battery_pub = feeder.create_publisher(BatteryState, '/uav2/battery', m.STREAM_QOS)

        def battery_heard():       # ready on its pad: who leaves first needs its battery
            battery_pub.publish(m.battery_message(1.1, 0.95, docked=True, full=True))
            spin(executor, 0.1)
            seen = controller.neighbours(100.0, here)[2]
            return seen.docked and seen.energy == pytest.approx(0.95) and seen.number == 2
        assert any(battery_heard() for _ in range(50)), 'uav2 battery not heard'

        def grounded_seen():       # down outside C by its battery failsafe: no neighbour
            battery_pub.publish(m.battery_message(1.2, 0.04, False, False, grounded=True))
            pose_pub.publish(m.pose_message(1.2, 0.3, -0.5, 0.0))
            spin(executor, 0.1)
            return 2 not in controller.neighbours(100.0, here)
        assert any(grounded_seen() for _ in range(50)), 'a grounded uav2 is still a neighbour'
        assert controller.silent == [] and controller.lost == []
        # Nothing more from uav2: past the neighbour timeout it is lost, not gone, and kept
        # at rest where it was last seen, with nothing to spray, until the lost timeout.
        later = 100.0 + controller.neighbour_timeout + 0.5
        kept = controller.neighbours(later, here)
        assert controller.lost == [2] and controller.silent == [2]
        assert kept[2].position_m.tolist() == [0.3, -0.5]
        assert kept[2].velocity_mps.tolist() == [0.0, 0.0] and kept[2].water == 0.0
        assert controller.neighbours(100.0 + controller.lost_timeout + 0.1, here) == {}
        assert controller.lost == []


def test_a_drone_the_battery_failsafe_grounds_stays_down_and_leaves_the_team(experiment):
    # Two drones 0.9 m apart (neighbours: d = 1.1 m), the second with a battery at the
    # failsafe's level: it lands at once, where it is, and its teammate flies on without it.
    # The teammate has the fire at (0.5, -0.4) in view, so that it flies to it: with no fire
    # in view it holds still, and what it moves is the motion noise's random walk.
    team = dataclasses.replace(experiment.team, size=2, start_x_m=(1.2, 1.2),
                               start_y_m=(0.4, 1.3), start_energy=(0.9, 0.053))
    scenario = dataclasses.replace(experiment, team=team)
    with ros_domain(174) as executor:
        nodes = mission(executor, scenario, 2, duration_s=3.0)
        monitor = nodes['mission_monitor']
        spin(executor, 60.0, until=lambda: monitor.done)
        assert monitor.done, f'the mission did not finish; missing: {monitor.missing()}'
        summary = monitor.summary(False)
    (landing,) = summary['forced_landings']
    assert landing['drone'] == 2 and landing['time_s'] < 1.0
    assert landing['battery'] <= experiment.energy.emergency_energy
    series = summary['series']
    after = [k for k, t in enumerate(series['time_s']) if t > landing['time_s'] + 0.2]
    assert len(after) > 20
    # Down for good: it stays where it landed, on the ground, its battery untouched, ...
    where = {tuple(series['true_position_m'][k][1]) for k in after}
    assert len(where) == 1
    assert {series['battery'][k][1] for k in after} == {landing['battery']}
    # ... and its teammate no longer counts it a neighbour, and keeps flying.
    assert all(2 not in series['neighbours'][k][0] for k in after)
    assert summary['a_entries'] == 0 and summary['collisions'] == 0
    moved = np.hypot(*np.subtract(series['true_position_m'][-1][0],
                                  series['true_position_m'][after[0]][0]))
    assert moved > 0.05
