"""In-process ROS missions for tests: the launcher's nodes, in one executor, on their own domain.

Nodes are built from ``firefleet.mission_config.mission_nodes``, the list the launcher and
the launch file start, with the same parameters, so an in-process test exercises the
configuration that ships.
"""

from __future__ import annotations

import contextlib
import os
import time
from typing import Callable, Iterator

import rclpy
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from charger_planner.planner_node import PlannerNode
from fire_env.fire_node import FireNode
from fire_env.ros_node import parameter_list
from ground_station.node import GroundStation
from firefleet.mission_config import (GroundStationSpec, NodeSpec, mission_nodes,
                                      parameters_document)
from firefleet.mission_monitor import MissionMonitor
from firefleet.scenario import Scenario
from px4_bridge.bridge_node import BridgeNode
from px4_bridge.px4_sim_node import Px4SimNode
from px4_bridge.sim_vehicle import SimVehicle
from uav_density_controller.controller_node import ControllerNode
from uav_density_controller.team_controller_node import TeamControllerNode

NODE_CLASSES = {'fire_env.fire_node': FireNode, 'px4_bridge.sim_vehicle': SimVehicle,
                'px4_bridge.bridge_node': BridgeNode, 'px4_bridge.px4_sim_node': Px4SimNode,
                'uav_density_controller.controller_node': ControllerNode,
                'uav_density_controller.team_controller_node': TeamControllerNode,
                'charger_planner.planner_node': PlannerNode,
                'firefleet.mission_monitor': MissionMonitor,
                'ground_station.node': GroundStation}


def scenario_parameters(scenario: Scenario) -> dict:
    """The scenario as flat dotted ROS parameters (what --params-file declares)."""
    params = parameters_document(scenario)['/**']['ros__parameters']
    return {f'{section}.{key}': value for section, body in params.items()
            for key, value in body.items()}


def build(spec: NodeSpec, scenario: Scenario, **extra) -> Node:
    flat = {**scenario_parameters(scenario), **spec.parameters, **extra}
    if spec.module == 'firefleet.mission_monitor':
        flat['exit_when_done'] = False      # the test's process goes on
    kwargs = {'parameter_overrides': parameter_list(flat)}
    if spec.namespace:
        kwargs['namespace'] = spec.namespace
    return NODE_CLASSES[spec.module](**kwargs)


@contextlib.contextmanager
def ros_domain(domain_id: int) -> Iterator[SingleThreadedExecutor]:
    """rclpy on its own domain, discovery on this host only; shut down afterwards."""
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    rclpy.init(domain_id=domain_id)
    executor = SingleThreadedExecutor()
    try:
        yield executor
    finally:
        for node in list(executor.get_nodes()):
            executor.remove_node(node)
            node.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()


def mission(executor: SingleThreadedExecutor, scenario: Scenario, n: int,
            controller: str = 'decentralized', duration_s: float = 3.0,
            ground_station: GroundStationSpec | None = None) -> dict[str, Node]:
    """Every node of a mission, added to ``executor``, by label (``uav1_controller``...)."""
    nodes = {}
    for spec in mission_nodes(scenario, n, controller, duration_s=duration_s,
                              ground_station=ground_station):
        node = build(spec, scenario)
        executor.add_node(node)
        nodes[spec.label] = node
    return nodes


def controller_and_feeder(executor: SingleThreadedExecutor, scenario: Scenario,
                          team: int = 2) -> tuple[Node, Node]:
    """uav1's controller node of a ``team``-drone mission, and a bare node to feed it
    messages, both added to ``executor``."""
    spec = next(s for s in mission_nodes(scenario, team) if s.label == 'uav1_controller')
    controller, feeder = build(spec, scenario), Node('feeder')
    executor.add_node(controller)
    executor.add_node(feeder)
    return controller, feeder


def spin(executor: SingleThreadedExecutor, seconds: float,
         until: Callable[[], bool] = lambda: False) -> float:
    """Spin for up to ``seconds`` of wall time or until ``until()``; returns the time spun."""
    start = time.monotonic()
    while time.monotonic() - start < seconds and not until():
        executor.spin_once(timeout_sec=0.01)
    return time.monotonic() - start
