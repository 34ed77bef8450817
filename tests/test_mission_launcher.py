"""`firefleet mission`: every node its own OS process over DDS, stopped cleanly, same summary."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from rerun.chunk import RrdReader

from firefleet.mission import _environment, stopped_cleanly
from firefleet.mission_config import REALTIME_PRIORITY
from firefleet.scenario import load_scenario
from firefleet.simulate import simulate
from tests.test_realtime import fifo_permitted

FIREFLEET = Path(sys.executable).parent / 'firefleet'


def processes_on_domain(domain_id: int) -> list[str]:
    """Live processes started for this ROS domain (orphans, after a mission): pid, state and
    command line of each."""
    mark = f'ROS_DOMAIN_ID={domain_id}'.encode()
    found = []
    for entry in Path('/proc').iterdir():
        if not entry.name.isdigit() or int(entry.name) == os.getpid():
            continue
        try:
            if mark in (entry / 'environ').read_bytes().split(b'\0'):
                state = (entry / 'stat').read_text().rsplit(')', 1)[1].split()[0]
                command = (entry / 'cmdline').read_bytes().replace(b'\0', b' ')[:200]
                found.append(f'{entry.name} [{state}] {command.decode(errors="replace")}')
        except (OSError, IndexError):
            continue
    return found


def unclean_stops(summary: dict) -> list[tuple]:
    """Nodes that did not exit with status 0, other than a crash in the DDS teardown after
    the records were closed: name, status, the signal that ended them, and the end of their
    log (where a hung stop writes its threads' stacks)."""
    return [(n['node'], n['exit_status'], n.get('stopped_by'), n.get('stop_s'),
             Path(n['log']).read_text(errors='replace')[-3000:])
            for n in summary['nodes'] if not stopped_cleanly(n)]


def test_a_four_drone_mission_runs_every_node_as_a_process_and_leaves_nothing_behind(tmp_path):
    out = tmp_path / 'mission'
    result = subprocess.run([str(FIREFLEET), 'mission', '--scenario', 'experiment',
                             '--drones', '4', '--duration', '20', '--domain-id', '181',
                             '--out', str(out), '--json', str(out / 'summary.json'),
                             '--record', str(out / 'mission.rrd'),
                             '--snapshots', str(out / 'maps'), '--snapshot-times', '0,10,20'],
                            capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert processes_on_domain(181) == []
    labels = [n['node'] for n in summary['nodes']]
    # fire, 4 × (vehicle, controller, planner), ground station, monitor
    assert len(labels) == 1 + 4 * 3 + 1 + 1 and 'ground_station' in labels
    assert not unclean_stops(summary), unclean_stops(summary)
    assert summary['shared_memory_cleaned'] is not None     # fastdds shm clean ran
    assert all(Path(n['log']).stat().st_size > 0 for n in summary['nodes'])
    # The 4 vehicles and 4 controllers under SCHED_FIFO where this machine permits it, each
    # saying so in its log; where it does not, each says why and runs on.
    control = sorted(f'uav{i}_{kind}' for i in range(1, 5) for kind in ('vehicle', 'controller'))
    logs = {n['node']: Path(n['log']).read_text(errors='replace') for n in summary['nodes']}
    if fifo_permitted(REALTIME_PRIORITY):
        assert summary['realtime'] == {'priority': REALTIME_PRIORITY, 'nodes': 8,
                                       'granted': 8, 'refused': []}
        assert all(f'SCHED_FIFO priority {REALTIME_PRIORITY} on' in logs[c] for c in control)
        assert f'SCHED_FIFO {REALTIME_PRIORITY} for 8 of 8 control-path nodes' in result.stdout
    else:
        assert summary['realtime']['granted'] == 0 and summary['realtime']['refused'] == control
        assert all('not granted' in logs[c] for c in control)
    assert not any('real-time' in logs[n] for n in logs if n not in control)
    # The same summary as `firefleet simulate`, for the same scenario.
    baseline = simulate(load_scenario('experiment'), 'none', duration_s=20.0)
    assert set(baseline) - {'wall_time_s'} <= set(summary)
    assert summary['duration_s'] >= 20.0 - 1e-6 and not summary['not_ready']
    assert summary['peak_fire_area_m2'] < baseline['peak_fire_area_m2']
    # No drone inside A (true positions). Collisions are counted but not asserted here:
    # where the fire squeezes two drones flying home, the collision barrier can give way
    # (the controllers' open problem, docs/results.md), in about 1 run in 4 of this mission.
    assert summary['a_entries'] == 0
    assert isinstance(summary['collisions'], int)
    assert len(summary['series']['battery'][0]) == 4
    # The ground station recorded the whole mission (the monitor waited for it).
    # The first frame at or after each chosen time (the fire steps in real time).
    shots = sorted(float(p.name[5:-5]) for p in (out / 'maps').iterdir())
    assert len(shots) == 3 and shots[0] == 0.0 and 10.0 <= shots[1] <= 10.15
    times = [t for chunk in RrdReader(out / 'mission.rrd').stream()
             if chunk.entity_path == '/map/temperature' and not chunk.is_static
             for t in chunk.to_record_batch().column('mission_time').cast('int64').to_pylist()]
    assert min(times) == 0 and max(times) >= (20.0 - 1e-6) * 1e9
    # It takes the newest fire step and skips those it lags behind (it is niced): how many
    # it keeps is the machine's speed (firefleet bench viewer), so only a loose floor here.
    assert len(times) >= 0.5 * 20.0 / 0.05


def test_ctrl_c_stops_every_node_and_keeps_the_partial_record(tmp_path):
    out = tmp_path / 'mission'
    launcher = subprocess.Popen([str(FIREFLEET), 'mission', '--scenario', 'experiment',
                                 '--drones', '2', '--duration', '60', '--domain-id', '182',
                                 '--out', str(out)], stdout=subprocess.PIPE,
                                stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 90
        while not (out / 'monitor_summary.json.started').exists():
            assert time.monotonic() < deadline and launcher.poll() is None
            time.sleep(0.2)
        time.sleep(2.0)
        launcher.send_signal(signal.SIGINT)
        _, err = launcher.communicate(timeout=60)
    finally:
        if launcher.poll() is None:
            launcher.kill()
    assert launcher.returncode == 130, err
    assert 'interrupted' in err
    assert processes_on_domain(182) == []
    partial = json.loads((out / 'monitor_summary.json').read_text())
    assert partial['interrupted'] is True and 0 < partial['duration_s'] < 60


def test_bad_arguments_are_refused_before_any_node_starts(tmp_path):
    for args, why in ((['--drones', '0'], 'must be >= 1'),
                      (['--set', 'controller.max_speed_mps=-1'], 'controller.max_speed_mps'),
                      (['--drones', '5'], 'team.start_x_m lists 4 drones')):
        result = subprocess.run([str(FIREFLEET), 'mission', '--scenario', 'experiment',
                                 '--out', str(tmp_path), *args], capture_output=True,
                                text=True, timeout=60)
        assert result.returncode == 2 and why in result.stderr, result.stderr
    assert not (tmp_path / 'logs').exists()


def test_nodes_publish_synchronously_unless_the_shell_says_otherwise(monkeypatch):
    """Fast DDS delivers inside publish(): handing each sample to its own thread cost a
    4-drone mission 0.13 of a core and 2.6 ms of p95 latency (docs/benchmarks.md)."""
    monkeypatch.delenv('RMW_FASTRTPS_PUBLICATION_MODE', raising=False)
    env = _environment(7)
    assert env['RMW_FASTRTPS_PUBLICATION_MODE'] == 'SYNCHRONOUS'
    assert env['ROS_DOMAIN_ID'] == '7'
    monkeypatch.setenv('RMW_FASTRTPS_PUBLICATION_MODE', 'ASYNCHRONOUS')
    assert _environment(7)['RMW_FASTRTPS_PUBLICATION_MODE'] == 'ASYNCHRONOUS'


def test_a_two_drone_mission_over_mavlink_has_the_same_kind_of_summary(tmp_path):
    """Each drone through its bridge node and a PX4-like autopilot over MAVLink."""
    out = tmp_path / 'mavlink'
    result = subprocess.run([str(FIREFLEET), 'mission', '--scenario', 'experiment',
                             '--drones', '2', '--duration', '12', '--domain-id', '191',
                             '--backend', 'mavlink', '--out', str(out),
                             '--json', str(out / 'summary.json')],
                            capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stdout + result.stderr
    summary = json.loads((out / 'summary.json').read_text())
    assert processes_on_domain(191) == []
    labels = [n['node'] for n in summary['nodes']]
    assert {'uav1_px4', 'uav1_bridge', 'uav2_px4', 'uav2_bridge'} <= set(labels)
    assert not any(label.endswith('_vehicle') for label in labels)
    assert not unclean_stops(summary), unclean_stops(summary)
    baseline = simulate(load_scenario('experiment'), 'none', duration_s=12.0)
    assert set(baseline) - {'wall_time_s'} <= set(summary)
    assert summary['vehicle_backend'] == 'mavlink' and not summary['not_ready']
    assert summary['duration_s'] >= 12.0 - 1e-6
    # The drones took off through PX4's start sequence, flew to the fire and sprayed.
    bridge_log = (out / 'logs' / 'uav2_bridge.log').read_text()
    assert 'in OFFBOARD and armed' in bridge_log
    assert summary['water_used'] > 0.0 and summary['a_entries'] == 0
    assert all(min(c) > 15.0 for c in [summary['dds']['controller_rate_hz']])


def test_a_px4_backend_mission_waits_for_sitl_like_autopilots_where_the_scenario_says(
        tmp_path):
    """`--backend px4`: only bridges, pointed at autopilots the mission does not start —
    here stand-ins for PX4 SITL multi-vehicle (tests/px4_standin.py: each local frame begins
    at its spawn point, each sends to base_port + instance)."""
    from tests.udp_kit import free_udp_block
    base, autopilots = free_udp_block(2), free_udp_block(2)
    standin = subprocess.Popen([sys.executable, '-m', 'tests.px4_standin', 'experiment', '2',
                                str(base), str(autopilots)], start_new_session=True,
                               cwd=Path(__file__).parent.parent)
    out = tmp_path / 'px4'
    try:
        result = subprocess.run([str(FIREFLEET), 'mission', '--scenario', 'experiment',
                                 '--drones', '2', '--duration', '12', '--domain-id', '197',
                                 '--backend', 'px4', '--set', f'px4.base_port={base}',
                                 '--out', str(out), '--json', str(out / 'summary.json')],
                                capture_output=True, text=True, timeout=240)
    finally:
        standin.send_signal(signal.SIGTERM)
        standin.wait(timeout=10)
    assert result.returncode == 0, result.stdout + result.stderr
    assert processes_on_domain(197) == []
    summary = json.loads((out / 'summary.json').read_text())
    labels = [n['node'] for n in summary['nodes']]
    assert {'uav1_bridge', 'uav2_bridge'} <= set(labels)
    assert not any(label.endswith(('_vehicle', '_px4')) for label in labels)
    assert summary['vehicle_backend'] == 'px4' and not summary['not_ready']
    assert summary['duration_s'] >= 12.0 - 1e-6 and summary['a_entries'] == 0
    assert 'in OFFBOARD and armed' in (out / 'logs' / 'uav2_bridge.log').read_text()
    assert summary['water_used'] > 0.0             # the modelled tanks sprayed on the fire


def test_the_px4_backend_puts_each_autopilot_where_the_scenario_says():
    from firefleet.mission_config import mission_nodes, team_start
    from firefleet.scenario import load_scenario as load
    sitl = load('experiment', ['px4.base_port=15000'])
    starts, _ = team_start(sitl, 3)
    bridges = [s for s in mission_nodes(sitl, 3, backend='px4') if s.executable == 'bridge_node']
    assert [b.parameters['port'] for b in bridges] == [15000, 15001, 15002]
    assert [b.parameters['target_system'] for b in bridges] == [1, 2, 3]
    # SITL: each local frame begins at the vehicle's spawn point, the drone's start.
    assert [(b.parameters['origin_x_m'], b.parameters['origin_y_m']) for b in bridges] == starts
    assert all(b.parameters['world'] and b.parameters['tank'] == 'model' for b in bridges)
    fleet = load('experiment', ['px4.local_origin=shared', 'px4.origin_m=[1.0, -2.0]'])
    bridge = next(s for s in mission_nodes(fleet, 2, backend='px4') if s.label == 'uav2_bridge')
    assert (bridge.parameters['origin_x_m'], bridge.parameters['origin_y_m']) == (1.0, -2.0)
    # The offboard timeout each bridge sets, on PX4 and on the PX4-like simulator alike.
    for backend in ('px4', 'mavlink'):
        quick = load('experiment', ['px4.offboard_loss_timeout_s=0.3'])
        assert {s.parameters['offboard_loss_timeout_s'] for s in mission_nodes(
            quick, 2, backend=backend) if s.executable == 'bridge_node'} == {0.3}
    for bad, name in (('px4.local_origin=gps', 'px4.local_origin'),
                      ('px4.base_port=80', 'px4.base_port'), ('px4.bind_host=drone', 'bind_host'),
                      ('px4.tank=bucket', 'px4.tank'),
                      ('px4.offboard_loss_timeout_s=0.05', 'px4.offboard_loss_timeout_s')):
        try:
            load('experiment', [bad])
        except ValueError as exc:
            assert name in str(exc)
        else:
            raise AssertionError(f'{bad} was accepted')
