"""Nodes read the one scenario YAML with --params-file; a bad value stops them by name."""

import os

import pytest
import rclpy
from rclpy.parameter import Parameter
from sensor_msgs.msg import BatteryState

from fire_env.params import ParameterError
from fire_env.ros_node import AlignedTimer, delay_to_tick_s, vehicle_phase_s
from firefleet.scenario import SCENARIO_DIR
from px4_bridge.sim_vehicle import SimVehicle
from charger_planner.planner_node import PlannerNode
from uav_density_controller.controller_node import ControllerNode


@pytest.fixture
def context_with(tmp_path):
    contexts = []

    def make(params_file, domain_id):
        os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
        context = rclpy.Context()
        rclpy.init(args=['test', '--ros-args', '--params-file', str(params_file)],
                   context=context, domain_id=domain_id)
        contexts.append(context)
        return context
    yield make
    for context in contexts:
        rclpy.try_shutdown(context=context)


def test_a_vehicle_started_with_the_shipped_scenario_takes_its_drone_s_start(context_with):
    context = context_with(SCENARIO_DIR / 'experiment.yaml', 176)
    vehicle = SimVehicle(context=context, namespace='uav3',
                         parameter_overrides=[Parameter('drone', value=3)])
    try:
        # experiment.yaml: team.start_x_m[2] = 1.3, start_y_m[2] = 1.3, start_energy 0.65.
        assert tuple(vehicle.position) == (1.3, 1.3) and vehicle.state.energy == 0.65
        assert vehicle.get_namespace() == '/uav3' and vehicle.run.dt_s == 0.05
        # Drone 3 of the experiment's 4 ticks 3/5 into each 50 ms period, the fire at 0.
        assert vehicle.timer.phase_s == pytest.approx(0.03)
    finally:
        vehicle.destroy_node()


@pytest.mark.parametrize('node', [SimVehicle, ControllerNode, PlannerNode])
def test_a_drone_numbered_beyond_its_team_is_refused_by_name(context_with, node):
    context = context_with(SCENARIO_DIR / 'experiment.yaml', 175)
    with pytest.raises(ParameterError, match=r'drone \(5\) must not exceed team_size \(4\)'):
        node(context=context, namespace='uav5',
             parameter_overrides=[Parameter('drone', value=5), Parameter('team_size', value=4)])


def test_a_vehicle_refuses_a_team_size_that_is_no_count_by_name(context_with, tmp_path):
    text = (SCENARIO_DIR / 'experiment.yaml').read_text().replace('size: 4', 'size: four')
    bad = tmp_path / 'bad_team.yaml'
    bad.write_text(text)
    context = context_with(bad, 174)
    with pytest.raises(ParameterError, match="team.size must be an int >= 1, got 'four'"):
        SimVehicle(context=context, namespace='uav1',
                   parameter_overrides=[Parameter('drone', value=1)])


def test_the_world_ticks_on_a_fixed_schedule_with_each_vehicle_at_its_own_phase():
    period = 0.05
    phases = [vehicle_phase_s(i, 10, period) for i in range(1, 11)]
    # Ten vehicles and the fire (phase 0): eleven distinct phases, evenly spread.
    gaps = [b - a for a, b in zip([0.0] + phases, phases + [period])]
    assert gaps == pytest.approx([period / 11] * 11)
    # The next tick k · period + phase, from any instant.
    assert delay_to_tick_s(1_000_000_000, period, 0.02) == pytest.approx(0.02)
    assert delay_to_tick_s(1_020_000_000, period, 0.02) == 0.0
    assert delay_to_tick_s(1_030_000_000, period, 0.02) == pytest.approx(0.04)
    for phase in (-0.01, period):
        with pytest.raises(ValueError, match='phase_s'):
            AlignedTimer(None, period, lambda: None, phase_s=phase)


@pytest.mark.parametrize('edit, domain_id, why', [
    ('max_speed_mps: -0.5', 177, 'controller.max_speed_mps must be > 0'),               # bad value
    ('max_speed_mps: 0.5\n      max_sped_mps: 0.5', 178,
     'controller.max_sped_mps is not a known'),                                        # a typo
])
def test_a_bad_parameter_file_is_refused_with_the_parameter_s_name(context_with, tmp_path,
                                                                    edit, domain_id, why):
    text = (SCENARIO_DIR / 'experiment.yaml').read_text().replace('max_speed_mps: 0.5', edit)
    bad = tmp_path / 'bad.yaml'
    bad.write_text(text)
    context = context_with(bad, domain_id)
    with pytest.raises(ParameterError, match=why):
        ControllerNode(context=context, namespace='uav1')


def test_a_vehicle_grounded_by_its_battery_failsafe_stays_down_and_says_so(context_with):
    context = context_with(SCENARIO_DIR / 'paper.yaml', 173)
    vehicle = SimVehicle(context=context, namespace='uav1', parameter_overrides=[
        Parameter('drone', value=1), Parameter('start_x_m', value=1.5),
        Parameter('start_y_m', value=1.5), Parameter('start_energy', value=0.053)])
    try:
        sent = []
        vehicle.pub_battery.publish = sent.append
        for k in range(10):                      # hovering: c_2 dt = 0.001 a step
            vehicle.advance(0.05 * k, 0.05)
        assert vehicle.state.grounded and vehicle.altitude == 0.0
        where, energy = vehicle.position.copy(), vehicle.state.energy
        assert energy <= vehicle.energy.emergency_energy
        for k in range(10, 20):
            assert vehicle.advance(0.05 * k, 0.05) == 0.0          # nothing sprayed
        assert vehicle.position.tolist() == where.tolist() and vehicle.state.energy == energy
        vehicle.publish(1.0, 0.0)
        assert sent[-1].power_supply_status == BatteryState.POWER_SUPPLY_STATUS_NOT_CHARGING
    finally:
        vehicle.destroy_node()
