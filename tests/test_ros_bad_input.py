"""Bad input on every subscribed topic of every node: logged and ignored, never a crash or NaN.

The nodes run in one executor, where an exception raised in any callback would come out of
``spin_once`` and fail the test.
"""

import math

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import OccupancyGrid, Path
from rclpy.node import Node
from rclpy.serialization import serialize_message
from sensor_msgs.msg import BatteryState, PointCloud2
from std_msgs.msg import Float32

from fire_env import messages as m
from fire_env.grid import Grid
from rerun.chunk import RrdReader

from firefleet.mission_config import GroundStationSpec, mission_nodes
from firefleet.scenario import load_scenario
from tests.ros_kit import build, controller_and_feeder, ros_domain, spin


def garbage(now, grid):
    """(topic, type, QoS, message) of every kind of bad message the stack subscribes to."""
    nan_pose = m.pose_message(now, math.nan, 0.0, 2.0)
    odom_pose = m.pose_message(now, 0.0, 0.0, 2.0)
    odom_pose.header.frame_id = 'odom'
    nan_twist = m.twist_message(now, np.array([math.nan, 0.0]))
    bad_battery = m.battery_message(now, 0.5, False, False)
    bad_battery.percentage = math.nan
    no_temperature = m.make_cloud(now, {'x': [0.0], 'y': [0.0]})
    short_cloud = m.make_cloud(now, {'x': [0.0], 'y': [0.0], 'temperature': [400.0]})
    short_cloud.width = 5
    small = m.unsafe_grid(Grid.square(2.0, 0.1), np.zeros((20, 20)), now)
    empty_path = Path(header=m.header(now))
    stream, latched = m.STREAM_QOS, m.LATCHED_QOS
    # Bytes that are no message of the topic's type (a writer's bug): read from the bytes
    # (fire_env.wire), they are refused as any bad message.
    cut_status = serialize_message(m.diagnostics_message(now, 'uav1/controller', 0, 'ok',
                                                         {'step': 3}))[:-9]
    cut_scan = serialize_message(m.make_cloud(now, {'x': [0.0], 'y': [0.0],
                                                    'temperature': [400.0]}))[:40]
    return [
        ('/uav1/diagnostics', DiagnosticArray, m.RECORD_QOS, cut_status),   # to the planner
        ('/uav1/planner_diagnostics', DiagnosticArray, m.RECORD_QOS, cut_status),  # controller
        ('/uav1/thermal', PointCloud2, stream, cut_scan),
        ('/uav1/pose', PoseStamped, stream, nan_pose),
        ('/uav1/pose', PoseStamped, stream, odom_pose),
        ('/uav1/battery', BatteryState, stream, bad_battery),
        ('/uav1/water', Float32, stream, Float32(data=7.0)),
        ('/uav1/thermal', PointCloud2, stream, no_temperature),
        ('/fire/unsafe_region', OccupancyGrid, latched, small),
        ('/uav1/charge_path', Path, latched, empty_path),
        ('/uav2/pose', PoseStamped, stream, nan_pose),
        ('/uav2/cmd_vel', TwistStamped, stream, nan_twist),
        ('/uav2/water', Float32, stream, Float32(data=-1.0)),
        ('/uav2/local_map', PointCloud2, stream, short_cloud),      # no certainty either
        ('/uav2/flow_cmd', Float32, stream, Float32(data=math.nan)),  # to uav2's vehicle
        ('/uav1/true_pose', PoseStamped, stream, nan_pose),          # to the fire
        ('/uav1/spray', Float32, stream, Float32(data=-0.5)),
    ]


def good(now, grid):
    """Good messages on the same topics: the nodes must keep working from these."""
    stream, latched = m.STREAM_QOS, m.LATCHED_QOS
    scan = m.make_cloud(now, {'x': [0.55], 'y': [0.55], 'temperature': [400.0]})
    shared = m.make_cloud(now, {'x': [0.65], 'y': [0.55], 'temperature': [420.0],
                                'certainty': [1.0]})
    return [
        ('/uav1/pose', PoseStamped, stream, m.pose_message(now, 0.5, 0.5, 2.0)),
        ('/uav1/battery', BatteryState, stream, m.battery_message(now, 0.8, False, False)),
        ('/uav1/water', Float32, stream, Float32(data=1.0)),
        ('/uav1/thermal', PointCloud2, stream, scan),
        ('/fire/unsafe_region', OccupancyGrid, latched,
         m.unsafe_grid(grid, np.zeros(grid.shape), now)),
        ('/uav1/charge_path', Path, latched, m.path_message(now, np.array([[-1.2, -1.2]]))),
        ('/uav2/pose', PoseStamped, stream, m.pose_message(now, 0.9, 0.5, 2.0)),
        ('/uav2/cmd_vel', TwistStamped, stream, m.twist_message(now, np.zeros(2))),
        ('/uav2/water', Float32, stream, Float32(data=0.5)),
        ('/uav2/local_map', PointCloud2, stream, shared),
        ('/uav1/true_pose', PoseStamped, stream, m.pose_message(now, 0.5, 0.5, 2.0)),
        ('/uav1/spray', Float32, stream, Float32(data=0.0)),
    ]


class Saboteur(Node):
    """Every 20 ms one set of messages, in turn: all bad; bad but for a good own pose (so
    that the controller steps and takes the bad rest); all good."""

    def __init__(self, grid):
        super().__init__('saboteur')
        self.grid = grid
        self.pubs = {}
        self.sent = 0
        self.create_timer(0.02, self.send)

    def send(self):
        now = self.get_clock().now().nanoseconds * 1e-9
        phase = self.sent % 3
        if phase == 2:
            batch = good(now, self.grid)
        else:
            batch = garbage(now, self.grid)
            if phase == 1:
                batch = [b for b in batch if b[0] != '/uav1/pose'] + good(now, self.grid)[:1]
        for topic, kind, qos, message in batch:
            key = (topic, kind)
            if key not in self.pubs:
                self.pubs[key] = self.create_publisher(kind, topic, qos)
            self.pubs[key].publish(message)
        self.sent += 1


def record(node, *publishers):
    """Keep every message the node publishes through the named publishers."""
    sent = {name: [] for name in publishers}
    for name in publishers:
        pub = getattr(node, name)
        original = pub.publish

        def publish(message, original=original, name=name):
            sent[name].append(message)
            original(message)
        pub.publish = publish
    return sent


@pytest.fixture(scope='module')
def experiment():
    return load_scenario('experiment')


def test_every_node_survives_garbage_on_every_topic_and_never_commands_nan(experiment):
    specs = {s.label: s for s in mission_nodes(experiment, 2)}
    with ros_domain(173) as executor:
        nodes = {label: build(specs[label], experiment)
                 for label in ('fire_env', 'uav1_controller', 'uav1_charger_planner',
                               'uav2_vehicle')}
        for node in nodes.values():
            executor.add_node(node)
        saboteur = Saboteur(experiment.grid)
        executor.add_node(saboteur)
        # What the controller itself sends (the saboteur writes on its topics too).
        sent = record(nodes['uav1_controller'], 'pub_cmd', 'pub_flow')
        nodes['fire_env'].started = True           # the world runs (no monitor here)
        nodes['uav2_vehicle'].started = True
        controller, planner = nodes['uav1_controller'], nodes['uav1_charger_planner']

        def every_kind_refused() -> bool:
            # On a slow machine the one executor takes few messages of each stream in a few
            # seconds (the latched ones keep only the newest): wait for a bad one of each.
            # 20 s was too short once, for the planner's unsafe region, with a study running
            # beside the tests (a fresh-clone CI run); the wait ends as soon as all are seen.
            wanted = [(controller, ('pose', 'battery', 'water', 'thermal', 'unsafe', 'path',
                                    'pose2', 'cmd2', 'water2', 'map2')),
                      (planner, ('pose', 'unsafe', 'diagnostics')),
                      (nodes['fire_env'], ('true_pose0', 'spray0')),
                      (nodes['uav2_vehicle'], ('cmd_vel', 'flow_cmd'))]
            return controller.steps > 20 and all(node.inputs.rejected.get(key, 0) > 0
                                                 for node, keys in wanted for key in keys)

        spin(executor, 4.0)
        spin(executor, 40.0, until=every_kind_refused)
        rejected = dict(controller.inputs.rejected)
        planner_rejected = dict(planner.inputs.rejected)
        fire_rejected = dict(nodes['fire_env'].inputs.rejected)
        vehicle_rejected = dict(nodes['uav2_vehicle'].inputs.rejected)
        steps = controller.steps
        fire = nodes['fire_env'].field
        vehicle = nodes['uav2_vehicle']

    assert saboteur.sent > 50
    for key in ('pose', 'battery', 'water', 'thermal', 'unsafe', 'path', 'pose2', 'cmd2',
                'water2', 'map2'):
        assert rejected.get(key, 0) > 0, f'no bad {key} message was refused: {rejected}'
    assert planner_rejected.get('pose', 0) > 0 and planner_rejected.get('unsafe', 0) > 0
    assert planner_rejected.get('diagnostics', 0) > 0      # bytes that decode to nothing
    assert fire_rejected.get('true_pose0', 0) > 0 and fire_rejected.get('spray0', 0) > 0
    assert vehicle_rejected.get('cmd_vel', 0) > 0 and vehicle_rejected.get('flow_cmd', 0) > 0
    assert steps > 20                     # the controller kept computing from good inputs
    assert sent['pub_cmd'] and sent['pub_flow']
    assert all(math.isfinite(c.twist.linear.x) and math.isfinite(c.twist.linear.y)
               and math.isfinite(c.twist.linear.z) for c in sent['pub_cmd'])
    assert all(math.isfinite(f.data) and f.data >= 0.0 for f in sent['pub_flow'])
    assert np.isfinite(fire.temperature).all()
    assert np.isfinite(vehicle.position).all() and math.isfinite(vehicle.state.energy)


def test_the_ground_station_survives_garbage_on_every_topic_and_draws_only_good_data(
        experiment, tmp_path):
    station = GroundStationSpec(recording_path=str(tmp_path / 'bad.rrd'))
    specs = {s.label: s for s in mission_nodes(experiment, 2, ground_station=station)}
    with ros_domain(186) as executor:
        # The fire gives the station its clock; no vehicle, so every drone topic is the
        # saboteur's alone.
        fire, node = build(specs['fire_env'], experiment), build(specs['ground_station'],
                                                                  experiment)
        for n in (fire, node):
            executor.add_node(n)
        saboteur = Saboteur(experiment.grid)
        executor.add_node(saboteur)
        fire.started = True
        spin(executor, 4.0)
        rejected = dict(node.inputs.rejected)
        node.close()
        frames = node.frames
    for key in ('pose0', 'battery0', 'water0', 'path0', 'true_pose0', 'pose1', 'cmd1',
                'water1', 'map1'):
        assert rejected.get(key, 0) > 0, f'no bad {key} message was refused: {rejected}'
    assert frames > 20
    drawn = [p for chunk in RrdReader(tmp_path / 'bad.rrd').stream()
             if chunk.entity_path == '/map/drones' and not chunk.is_static
             and 'Points2D:positions' in chunk.to_record_batch().schema.names
             for row in chunk.to_record_batch().column('Points2D:positions').to_pylist()
             if row is not None for p in row]
    assert drawn and np.isfinite(np.array(drawn)).all()


def test_a_controller_without_battery_or_water_hovers_and_says_which_input_is_stale(experiment):
    with ros_domain(174) as executor:
        controller, feeder = controller_and_feeder(executor, experiment)
        pose_pub = feeder.create_publisher(PoseStamped, '/uav1/pose', m.STREAM_QOS)
        sent = record(controller, 'pub_cmd', 'pub_flow')
        diags = []
        feeder.create_subscription(m.DiagnosticArray, '/uav1/diagnostics', diags.append,
                                   m.RECORD_QOS)
        feeder.create_timer(0.05, lambda: pose_pub.publish(m.pose_message(
            feeder.get_clock().now().nanoseconds * 1e-9, 0.5, 0.5, 2.0)))
        spin(executor, 1.5)
    assert sent['pub_cmd'] and all(c.twist.linear.x == 0.0 and c.twist.linear.y == 0.0
                                   for c in sent['pub_cmd'])
    assert all(f.data == 0.0 for f in sent['pub_flow'])
    texts = {m.diagnostics_values(d)[1][0][2] for d in diags}
    assert 'stale input: battery, water, unsafe_region' in texts
