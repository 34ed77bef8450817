"""Waiting on the ground over real DDS: the controller node hears its planner's no_path and
asks its vehicle to land (``land_cmd``); the built-in vehicle and the PX4 bridge (to the
PX4-like simulator, over MAVLink) land where they are, go on down and stay down while the
way home is longer than the battery allows, and take off again when A comes near or a way opens."""

import numpy as np
import pytest
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped
from nav_msgs.msg import OccupancyGrid, Path
from rclpy.node import Node
from sensor_msgs.msg import BatteryState, Image
from std_msgs.msg import Bool, Header

from fire_env import messages as m
from fire_env.regions import unsafe_region
from firefleet.mission_config import mission_nodes
from firefleet.scenario import load_scenario
from tests.ros_kit import build, ros_domain, spin
from tests.test_field_wait import wall_fire
from tests import test_px4_bridge_node


# The bridge on the PX4-like simulator, with a pilot playing the controller.
flight = test_px4_bridge_node.flight


@pytest.fixture(scope='module')
def experiment():
    return load_scenario('experiment')


class Planner:
    """Plays uav1's planner (and the fire: a band of A around C, wall to wall, that cuts
    every way home): a path to C, and what the last plan gave on ``planner_diagnostics``."""

    def __init__(self, node, scenario):
        self.node, self.status, self.grid = node, 'no_path', scenario.grid
        self.field = wall_fire(scenario)
        self.wall = unsafe_region(self.field, scenario.regions).astype(float)
        now = node.get_clock().now().nanoseconds * 1e-9
        node.create_publisher(Path, '/uav1/charge_path', m.LATCHED_QOS).publish(
            m.path_message(now, np.array([scenario.charger.center_m])))
        self.unsafe = node.create_publisher(OccupancyGrid, '/fire/unsafe_region',
                                            m.LATCHED_QOS)
        self.diag = node.create_publisher(DiagnosticArray, '/uav1/planner_diagnostics',
                                          m.RECORD_QOS)
        # The centralized controller's true field.
        self.temperature = node.create_publisher(Image, '/fire/temperature', m.STREAM_QOS)
        node.create_timer(0.25, self.say)

    def say(self):
        now = self.node.get_clock().now().nanoseconds * 1e-9
        self.unsafe.publish(m.unsafe_grid(self.grid, self.wall, now))
        self.temperature.publish(m.temperature_image(self.grid, self.field, now))
        self.diag.publish(m.diagnostics_message(now, 'uav1/charger_planner', 1, self.status,
                                                {'status': self.status, 'plan_ms': 1.0}))


@pytest.mark.parametrize('mode', ['decentralized', 'centralized'])
def test_a_controller_told_no_path_lands_its_vehicle_which_keeps_its_battery(experiment, mode):
    specs = {s.label: s for s in mission_nodes(experiment, 1, mode)}
    with ros_domain(176 if mode == 'decentralized' else 178) as executor:
        # Far from C with E = 0.3: h_E < 0, committed to flying home from the first step.
        vehicle = build(specs['uav1_vehicle'], experiment, start_x_m=1.0, start_y_m=1.0,
                        start_energy=0.3)
        controller = build(specs['uav1_controller' if mode == 'decentralized'
                                 else 'team_controller'], experiment)
        feeder = Node('feeder')
        for node in (vehicle, controller, feeder):
            executor.add_node(node)
        planner = Planner(feeder, experiment)
        land, poses, batteries = [], [], []
        feeder.create_subscription(Bool, '/uav1/land_cmd', lambda b: land.append(b.data),
                                   m.STREAM_QOS)
        feeder.create_subscription(PoseStamped, '/uav1/true_pose', poses.append, m.STREAM_QOS)
        feeder.create_subscription(BatteryState, '/uav1/battery', batteries.append,
                                   m.STREAM_QOS)
        feeder.create_publisher(Header, '/mission/start', m.LATCHED_QOS).publish(m.header(0.0))
        spin(executor, 10.0, until=lambda: land and land[-1])
        assert land and land[-1] and not vehicle.state.landed, controller.controller.returning
        high = vehicle.altitude
        # On its way down, a path home again, but 3.1 m long: more than this battery can fly
        # with E_min left (h_E < 0 on it). It goes on down.
        planner.status = 'ok'
        spin(executor, 10.0, until=lambda: vehicle.state.landed)
        assert vehicle.state.landed and land[-1] and high > 0.5, controller.controller.returning
        energy, where = vehicle.state.energy, vehicle.position.copy()
        spin(executor, 1.5)
        # Down: on the ground where it landed, the battery kept, the request still on.
        assert vehicle.state.landed and vehicle.state.energy == energy
        assert np.array_equal(vehicle.position, where) and land[-1]
        assert poses[-1].pose.position.z == 0.0 and poses[-1].header.frame_id == 'map'
        assert batteries[-1].power_supply_status == \
            BatteryState.POWER_SUPPLY_STATUS_DISCHARGING
        # The way closed again, then the long path again: it stays down, battery kept.
        planner.status = 'no_path'
        spin(executor, 1.0)
        planner.status = 'ok'
        spin(executor, 1.5)
        assert vehicle.state.landed and vehicle.state.energy == energy and land[-1]
        # A near (the planner refuses the start): it takes off and flies home.
        planner.status = 'start_unsafe'
        spin(executor, 3.0, until=lambda: not vehicle.state.landed
             and vehicle.altitude > 0.2)
        assert not vehicle.state.landed and not land[-1]
        spin(executor, 1.0)
        assert vehicle.state.energy < energy
        assert np.hypot(*(vehicle.position - experiment.charger.center_m)) < \
            np.hypot(*(where - experiment.charger.center_m)) - 0.1


def test_the_bridge_lands_px4_outside_c_on_land_cmd_and_takes_off_when_it_is_withdrawn(
        flight):
    from px4_bridge.bridge_node import LAND_BELOW_M
    assert LAND_BELOW_M < 0.9
    sim, bridge, pilot, executor = flight         # at (0.5, -0.5): outside C
    request = pilot.create_publisher(Bool, '/uav1/land_cmd', m.STREAM_QOS)
    wanted = {'land': False}
    pilot.create_timer(0.05, lambda: request.publish(Bool(data=wanted['land'])))
    pilot.start.publish(m.header(0.0))
    spin(executor, 8.0, until=lambda: bridge.client.in_offboard)
    assert bridge.client.in_offboard, bridge.client.reports
    spin(executor, 4.0, until=lambda: -sim.position[2] > 0.9)    # climb 0.3 m/s
    assert not sim.landed and -sim.position[2] > 0.9
    # A lone request among the controller's (a corrupt one: a Bool has no stamp) lands no
    # drone: the bridge lands on a request held for LAND_REQUEST_S.
    request.publish(Bool(data=True))
    spin(executor, 1.0)
    assert bridge.client.in_offboard and not bridge.waiting and not sim.landed
    pilot.velocity, pilot.climb = np.zeros(2), 0.0
    wanted['land'] = True
    # Asked to land, it is the controller's descent (cmd_vel) that brings it down to
    # LAND_BELOW_M, where the bridge hands the last of it to PX4's AUTO.LAND.
    spin(executor, 1.0)
    assert bridge.client.in_offboard and not bridge.waiting
    pilot.climb = -0.5
    spin(executor, 12.0, until=lambda: sim.landed and not sim.armed)
    assert sim.landed and not sim.armed and bridge.waiting
    assert any(r.startswith('no safe way home: landing at') for r in bridge.client.reports)
    battery = sim.battery
    spin(executor, 1.0)
    assert sim.battery == battery and not sim.armed       # motors off: kept
    assert not bridge.grounded                            # not the failsafe
    values = m.diagnostics_values(pilot.got['diagnostics'][-1])[1][0][3]
    assert values['waiting'] == 'True'
    wanted['land'] = False
    pilot.velocity, pilot.climb = np.array([0.2, 0.0]), 0.3
    spin(executor, 8.0, until=lambda: bridge.client.in_offboard and not sim.landed)
    assert bridge.client.in_offboard and not bridge.waiting
    assert 'a way home: taking off' in bridge.client.reports


def test_a_land_request_alone_brings_no_built_in_vehicle_down_from_the_air(experiment):
    # A spurious or corrupt land_cmd without the controller's descent: the vehicle touches
    # down only from the ground, so one in the air flies on.
    specs = {s.label: s for s in mission_nodes(experiment, 1)}
    with ros_domain(179) as executor:
        vehicle = build(specs['uav1_vehicle'], experiment, start_x_m=1.0, start_y_m=1.0,
                        start_energy=0.9)
        feeder = Node('feeder')
        for node in (vehicle, feeder):
            executor.add_node(node)
        land = feeder.create_publisher(Bool, '/uav1/land_cmd', m.STREAM_QOS)
        cmd = feeder.create_publisher(m.TwistStamped, '/uav1/cmd_vel', m.STREAM_QOS)

        def send():
            now = feeder.get_clock().now().nanoseconds * 1e-9
            land.publish(Bool(data=True))
            cmd.publish(m.twist_message(now, np.zeros(2), 0.0))
        feeder.create_timer(0.05, send)
        feeder.create_publisher(Header, '/mission/start', m.LATCHED_QOS).publish(m.header(0.0))
        spin(executor, 1.5, until=lambda: vehicle.state.landed)
        assert not vehicle.state.landed and vehicle.altitude > 1.5
        assert vehicle.state.energy < 0.9 - 0.5 * experiment.energy.hover_cost  # flying
