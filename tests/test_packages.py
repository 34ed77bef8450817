"""The ROS 2 workspace: real ament_python packages that colcon builds into a runnable install."""

import os
import shutil
import subprocess
import sys
from pathlib import Path

import pytest
from catkin_pkg.package import parse_package

ROOT = Path(__file__).resolve().parents[1]
SRC = ROOT / 'ros_ws' / 'src'
PACKAGES = ['fire_env', 'uav_density_controller', 'charger_planner', 'px4_bridge',
            'ground_station', 'firefleet']
NODE_EXECUTABLES = [('fire_env', 'fire_node'), ('px4_bridge', 'sim_vehicle'),
                    ('px4_bridge', 'bridge_node'), ('px4_bridge', 'px4_sim_node'),
                    ('uav_density_controller', 'controller_node'),
                    ('uav_density_controller', 'team_controller_node'),
                    ('charger_planner', 'planner_node'), ('firefleet', 'mission_monitor'),
                    ('ground_station', 'ground_station')]


@pytest.mark.parametrize('name', PACKAGES)
def test_package_manifest_is_format_3_ament_python(name):
    pkg = parse_package(str(SRC / name / 'package.xml'))
    assert pkg.name == name and pkg.package_format == 3
    assert [e.content for e in pkg.exports if e.tagname == 'build_type'] == ['ament_python']
    assert (SRC / name / 'resource' / name).is_file()
    cfg = (SRC / name / 'setup.cfg').read_text()
    assert f'install_scripts=$base/lib/{name}' in cfg and f'script_dir=$base/lib/{name}' in cfg


def test_packages_depend_on_the_packages_they_import():
    """Every workspace package a module imports is declared in its package.xml."""
    for name in PACKAGES:
        pkg = parse_package(str(SRC / name / 'package.xml'))
        declared = {d.name for d in pkg.exec_depends}
        sources = '\n'.join(p.read_text() for p in (SRC / name / name).rglob('*.py'))
        for other in PACKAGES:
            if other != name and (f'from {other}' in sources or f'import {other}' in sources):
                assert other in declared, f'{name} imports {other} without depending on it'


def test_colcon_builds_the_workspace_and_installs_runnable_executables(tmp_path):
    colcon = Path(sys.executable).parent / 'colcon'
    work = tmp_path / 'ws'
    shutil.copytree(SRC, work / 'src', ignore=shutil.ignore_patterns('*.egg-info',
                                                                     '__pycache__'))
    env = {**os.environ, 'COLCON_HOME': str(tmp_path / 'colcon_home')}
    result = subprocess.run([str(colcon), 'build', '--base-paths', 'src'], cwd=work, env=env,
                            capture_output=True, text=True, timeout=300)
    assert result.returncode == 0, result.stdout + result.stderr
    for name in PACKAGES:
        assert (work / 'install' / name / 'share' / name / 'package.xml').is_file()
        index = work / 'install' / name / 'share' / 'ament_index' / 'resource_index' / 'packages'
        assert (index / name).is_file()
    exe = work / 'install' / 'firefleet' / 'lib' / 'firefleet' / 'firefleet'
    assert exe.is_file()
    scenario = work / 'install' / 'firefleet' / 'share' / 'firefleet' / 'scenarios' / 'paper.yaml'
    assert scenario.is_file()
    assert (work / 'install' / 'firefleet' / 'share' / 'firefleet' / 'launch'
            / 'mission.launch.py').is_file()
    # What `ros2 run firefleet firefleet` executes, from the install space alone.
    run = subprocess.run(
        ['bash', '-c', f'. install/setup.bash && {exe} scenario --scenario {scenario} --json'],
        cwd=work, env=env, capture_output=True, text=True, timeout=120)
    assert run.returncode == 0, run.stderr
    assert '"grid.side_m"' in run.stdout
    # Every node executable is where `ros2 run <pkg> <exe>` looks, and starts: --help, and a
    # bad scenario value refused at start-up with the parameter's name.
    for pkg, exe_name in NODE_EXECUTABLES:
        node_exe = work / 'install' / pkg / 'lib' / pkg / exe_name
        assert node_exe.is_file(), node_exe
        shown = subprocess.run(['bash', '-c', f'. install/setup.bash && {node_exe} --help'],
                               cwd=work, env=env, capture_output=True, text=True, timeout=60)
        assert shown.returncode == 0 and '--ros-args' in shown.stdout, shown.stderr
    refused = subprocess.run(
        ['bash', '-c', '. install/setup.bash && ' + str(work / 'install' / 'uav_density_controller'
                                                       / 'lib' / 'uav_density_controller'
                                                       / 'controller_node')
         + ' --ros-args -p controller.max_speed_mps:=-1.0'],
        cwd=work, env={**env, 'ROS_DOMAIN_ID': '183'}, capture_output=True, text=True,
        timeout=60)
    assert refused.returncode == 2
    assert 'controller.max_speed_mps must be > 0' in refused.stderr, refused.stderr
    where = subprocess.run(
        ['bash', '-c', f'. install/setup.bash && {sys.executable} -c "import fire_env, '
                       'firefleet; print(fire_env.__file__, firefleet.__file__)"'],
        cwd=work, env=env, capture_output=True, text=True, timeout=60)
    assert where.stdout.count(str(work / 'install')) == 2, where.stdout + where.stderr


# The ROS adapters; every other module is plain Python (numpy, scipy, osqp, ompl) without ROS.
ROS_MODULES = {'fire_env/messages.py', 'fire_env/ros_node.py', 'fire_env/fire_node.py',
               'fire_env/ros_inputs.py', 'fire_env/wire.py', 'fire_env/lean_executor.py',
               'uav_density_controller/controller_node.py',
               'uav_density_controller/team_controller_node.py',
               'charger_planner/planner_node.py', 'px4_bridge/sim_vehicle.py',
               'px4_bridge/bridge_node.py', 'px4_bridge/px4_sim_node.py',
               'firefleet/mission_monitor.py', 'firefleet/bench_mission.py',
               'ground_station/node.py', 'firefleet/bench_bridge.py',
               'firefleet/fault_injector.py', 'firefleet/corruption.py',
               'firefleet/bench_messages.py'}


def test_the_maths_imports_no_ros():
    for name in PACKAGES:
        for path in (SRC / name / name).rglob('*.py'):
            rel = f'{name}/{path.relative_to(SRC / name / name)}'
            if rel in ROS_MODULES:
                continue
            imports = [line for line in path.read_text().splitlines()
                       if line.lstrip().startswith(('import ', 'from '))]
            ros = any('rclpy' in line or '_msgs' in line for line in imports)
            assert not ros, f'{rel} imports ROS; only the adapters may'


def test_the_launcher_offers_the_executors_the_nodes_have():
    from fire_env.ros_node import EXECUTORS as nodes
    from firefleet.mission_config import EXECUTORS as launcher
    assert launcher == nodes
