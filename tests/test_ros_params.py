"""Nodes read the one scenario YAML with --params-file; a bad value stops them by name."""

import os

import pytest
import rclpy
from rclpy.parameter import Parameter

from fire_env.params import ParameterError
from firefleet.scenario import SCENARIO_DIR
from px4_bridge.sim_vehicle import SimVehicle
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
    finally:
        vehicle.destroy_node()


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
