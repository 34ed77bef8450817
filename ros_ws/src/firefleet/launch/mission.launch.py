"""The multi-drone mission for machines with a ROS 2 Jazzy install (``ros2 launch``).

    colcon build && . install/setup.bash
    ros2 launch firefleet mission.launch.py drones:=4 scenario:=experiment
    ros2 launch firefleet mission.launch.py drones:=4 record:=mission.rrd snapshots:=maps
    ros2 launch firefleet mission.launch.py drones:=4 realtime_priority:=0   # no SCHED_FIFO

Built from the same configuration code as ``firefleet mission`` (``firefleet.mission_config``):
the same nodes, namespaces and parameters, one resolved scenario file for every node. The
mission monitor gates the start, records the run and writes ``summary``; when it exits the
launch shuts down. (Not run here: ros2 launch is not on PyPI; see README.)
"""

import tempfile
from pathlib import Path

from launch import LaunchDescription
from launch.actions import (DeclareLaunchArgument, EmitEvent, OpaqueFunction,
                            RegisterEventHandler, SetEnvironmentVariable)
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from firefleet.mission_config import (PUBLICATION_MODE, REALTIME_PRIORITY, GroundStationSpec,
                                      backend_scenario, mission_nodes, write_params_file)
from firefleet.scenario import load_scenario


def _nodes(context):
    value = lambda name: LaunchConfiguration(name).perform(context)   # noqa: E731
    scenario = backend_scenario(load_scenario(value('scenario')), value('backend'))
    drones = int(value('drones')) if value('drones') else scenario.team.size
    duration = float(value('duration')) if value('duration') else None
    seed = int(value('seed')) if value('seed') else None
    params_file = write_params_file(scenario, Path(tempfile.mkdtemp(prefix='firefleet_'))
                                    / 'params.yaml')
    station = None
    if value('record') or value('snapshots') or value('viewer_url'):
        station = GroundStationSpec(recording_path=value('record'),
                                    snapshots_dir=value('snapshots'),
                                    viewer_url=value('viewer_url'))
    actions = []
    for spec in mission_nodes(scenario, drones, value('controller'), seed, duration,
                              str(Path(value('summary')).resolve()),
                              ground_station=station, backend=value('backend'),
                              realtime_priority=int(value('realtime_priority'))):
        node = Node(package=spec.package, executable=spec.executable, name=spec.name,
                    namespace=spec.namespace or None, output='screen',
                    parameters=[str(params_file), spec.parameters],
                    prefix=f'nice -n {spec.nice}' if spec.nice else None)
        actions.append(node)
        if spec.name == 'mission_monitor':
            actions.append(RegisterEventHandler(OnProcessExit(
                target_action=node, on_exit=[EmitEvent(event=Shutdown(reason='mission over'))])))
    return actions


def generate_launch_description():
    return LaunchDescription([
        DeclareLaunchArgument('drones', default_value='', description='team size'),
        DeclareLaunchArgument('controller', default_value='decentralized',
                              description='decentralized | centralized'),
        DeclareLaunchArgument('scenario', default_value='experiment',
                              description='shipped scenario name or YAML file'),
        DeclareLaunchArgument('duration', default_value='', description='mission time [s]'),
        DeclareLaunchArgument('seed', default_value='', description='noise seed'),
        DeclareLaunchArgument('summary', default_value='mission_summary.json',
                              description='where the monitor writes the summary'),
        DeclareLaunchArgument('backend', default_value='sim',
                              description='sim | mavlink (bridge nodes and PX4-like '
                                          'simulators) | px4 (bridge nodes to PX4 SITL or '
                                          'real drones, the scenario\'s px4 section)'),
        DeclareLaunchArgument('record', default_value='',
                              description='ground station: rerun recording (.rrd)'),
        DeclareLaunchArgument('snapshots', default_value='',
                              description='ground station: folder for PNG maps'),
        DeclareLaunchArgument('viewer_url', default_value='',
                              description='ground station: stream to this rerun viewer, '
                                          'e.g. rerun+http://127.0.0.1:9876/proxy'),
        DeclareLaunchArgument('realtime_priority', default_value=str(REALTIME_PRIORITY),
                              description='SCHED_FIFO priority of the control path\'s nodes '
                                          'where the machine permits, 0 for none '
                                          '(docs/ros.md)'),
        # As firefleet mission: Fast DDS sends inside publish() (docs/ros.md).
        SetEnvironmentVariable('RMW_FASTRTPS_PUBLICATION_MODE', PUBLICATION_MODE),
        OpaqueFunction(function=_nodes),
    ])
