"""Faults: their specs, the pieces that carry them out, and the suite's cases as missions.

The mission tests run the cases the reliability issue asks for (firefleet.fault_report) as
real DDS missions, each on its own ROS_DOMAIN_ID, and assert every check of the case held.
"""

import json
import math
import signal
import socket
import subprocess
import time
from pathlib import Path

import numpy as np
import pytest

from charger_planner.fallback import (LOOKAHEAD_S, MARGIN_M, clear_heading, distance_to_unsafe,
                                      fly_home_velocity)
from fire_env import messages as m
from fire_env.grid import Grid
from firefleet import fault_report
from firefleet.corruption import TYPES, corrupt_message
from firefleet.fault_runner import FaultPlan, link_outcome, neighbour_outcome
from firefleet.faults import (CORRUPTIONS, FaultError, check_faults, mission_topics,
                              parse_fault, publisher_remaps)
from firefleet.link_relay import LinkRelay
from firefleet.mission_config import mission_nodes
from firefleet.scenario import load_scenario
from tests.test_ground_station import sigint_default
from tests.test_mission_launcher import FIREFLEET, processes_on_domain
from uav_density_controller import checkpoint
from uav_density_controller.local_map import LocalMap
from uav_density_controller.params import ChargerParams, EnergyParams


@pytest.fixture(scope='module')
def experiment():
    return load_scenario('experiment')


# -- specs ------------------------------------------------------------------------------------

@pytest.mark.parametrize('text, kind, target, start, end, options', [
    ('kill:uav2_controller@10-20', 'kill', 'uav2_controller', 10.0, 20.0, {}),
    ('stop:fire_env@30', 'stop', 'fire_env', 30.0, None, {}),
    ('drop:pose@5-25,p=0.3', 'drop', 'pose', 5.0, 25.0, {'p': 0.3}),
    ('drop:/uav1/local_map@5', 'drop', '/uav1/local_map', 5.0, None, {'p': 0.3}),
    ('delay:pose@1-2,s=0.5', 'delay', 'pose', 1.0, 2.0, {'s': 0.5}),
    ('corrupt:all@2-20,hz=5,kinds=nan+frame', 'corrupt', 'all', 2.0, 20.0,
     {'hz': 5.0, 'kinds': 'nan+frame'}),
    ('cut:uav1@6-11', 'cut', 'uav1', 6.0, 11.0, {}),
])
def test_fault_specs_parse_with_their_defaults_and_print_back_the_same(
        text, kind, target, start, end, options):
    fault = parse_fault(text)
    assert (fault.kind, fault.target, fault.start_s, fault.end_s) == (kind, target, start, end)
    for key, value in options.items():
        assert fault.option(key) == value
    assert parse_fault(fault.spec) == fault


@pytest.mark.parametrize('text, names', [
    ('explode:uav1@3', 'kind'),
    ('kill:uav1_controller', 'KIND:TARGET@START'),
    ('kill:uav1_controller@20-10', 'end'),
    ('drop:pose@1-2,p=1.5', 'p must be'),
    ('drop:pose@1-2,q=0.5', "option 'q=0.5'"),
    ('delay:pose@1-2,s=nan', 's must be'),
    ('corrupt:all@1-2,kinds=nan+lies', 'lies'),
    ('cut:uav1@5', 'link returns'),
    ('kill:uav1_controller@-3', 'START'),
])
def test_bad_fault_specs_are_refused_with_what_is_wrong(text, names):
    with pytest.raises(FaultError, match=names.replace('(', r'\(').replace('+', r'\+')):
        parse_fault(text)


def test_faults_that_do_not_fit_the_mission_are_refused_by_name(experiment):
    labels = [s.label for s in mission_nodes(experiment, 2)]
    topics = mission_topics(2)
    for text, names in [('kill:uav3_controller@1', "no node 'uav3_controller'"),
                        ('kill:mission_monitor@1', 'referee'),
                        ('drop:odometry@1', "no topic 'odometry'"),
                        ('drop:/mission/start@1', 'mission monitor'),
                        ('drop:all@1', 'only corrupt'),
                        ('cut:uav1@1-2', 'backend mavlink')]:
        with pytest.raises(FaultError, match=names):
            check_faults([parse_fault(text)], labels, topics, 'sim')
    with pytest.raises(FaultError, match='already down'):
        check_faults([parse_fault('kill:uav1_controller@1-5'),
                      parse_fault('stop:uav1_controller@3')], labels, topics, 'sim')
    with pytest.raises(FaultError, match='simulated world'):
        FaultPlan([parse_fault('kill:uav1_vehicle@1-5')], mission_nodes(experiment, 2), 2,
                  'decentralized', 'sim', Path('unused.json'))


def test_dropped_topics_reach_the_injector_from_their_publishers_only(experiment, tmp_path):
    faults = [parse_fault('drop:pose@1-2'), parse_fault('delay:/fire/temperature@1-2')]
    remaps = publisher_remaps(faults, mission_topics(2, backend='mavlink'))
    assert remaps['uav1_bridge'] == ['/uav1/pose:=/faults/uav1/pose']
    assert remaps['fire_env'] == ['/fire/temperature:=/faults/fire/temperature']
    assert 'uav1_controller' not in remaps and 'mission_monitor' not in remaps
    plan = FaultPlan(faults, mission_nodes(experiment, 2), 2, 'decentralized', 'sim',
                     tmp_path / 'injector.json')
    labels = [s.label for s in plan.specs]
    assert labels[-1] == 'mission_monitor' and 'fault_injector' in labels
    vehicle = next(s for s in plan.specs if s.label == 'uav2_vehicle')
    assert '-r' in vehicle.ros_arguments(tmp_path / 'p.yaml')
    assert '/uav2/pose:=/faults/uav2/pose' in vehicle.ros_arguments(tmp_path / 'p.yaml')


# -- corrupt messages -------------------------------------------------------------------------

def _decoders(grid):
    return {
        'geometry_msgs/msg/PoseStamped': lambda x: m.pose_position(x)[1],
        'geometry_msgs/msg/TwistStamped': lambda x: m.twist_velocity(x, 'cmd_vel', 0.5),
        'std_msgs/msg/Float32': lambda x: m.fraction(x.data, 'water') if x.data <= 1.0
        else (_ for _ in ()).throw(m.MessageError('above a full tank')),
        'sensor_msgs/msg/PointCloud2': lambda x: m.cloud_scans(x, grid, 5.0, 'map'),
        'sensor_msgs/msg/BatteryState': m.battery_state,
        'nav_msgs/msg/Path': lambda x: m.path_waypoints(x, grid),
        'sensor_msgs/msg/Image': lambda x: m.image_temperature(x, grid),
        'nav_msgs/msg/OccupancyGrid': lambda x: m.grid_unsafe(x, grid),
        'std_msgs/msg/Header': m.start_stamp,
    }


@pytest.mark.parametrize('kind', CORRUPTIONS)
@pytest.mark.parametrize('type_name', sorted(set(TYPES) - {
    'diagnostic_msgs/msg/DiagnosticArray', 'std_msgs/msg/Bool'}))
def test_every_corrupt_message_is_refused_or_harmless_to_its_reader(type_name, kind):
    grid = Grid.square(4.0, 0.1)
    message = corrupt_message(type_name, kind, 100.0, grid, '/uav1/x')
    assert isinstance(message, TYPES[type_name])
    try:
        value = _decoders(grid)[type_name](message)
    except m.MessageError:
        return                                         # refused: the last good input stands
    # What a reader accepts is harmless: a pose far outside the domain (no neighbour, a
    # hover), a cloud whose points all lie outside it or are invalid, an absurd start stamp.
    if type_name == 'geometry_msgs/msg/PoseStamped':
        assert not grid.contains(*value)
    elif type_name == 'sensor_msgs/msg/PointCloud2':
        assert all(len(scan) == 0 for scan in value)
    else:
        assert type_name == 'std_msgs/msg/Header' and kind == 'absurd'


@pytest.mark.parametrize('kind', CORRUPTIONS)
def test_every_corrupt_diagnostic_is_refused_by_the_monitor_and_the_fallback_pilot(kind):
    message = corrupt_message('diagnostic_msgs/msg/DiagnosticArray', kind, 1.0,
                              Grid.square(4.0, 0.1), '/uav1/diagnostics')
    _, statuses = m.diagnostics_values(message)
    assert not statuses or m.controller_step_problem(statuses[0][3], 0.5, 0.4, 2)
    good = {'step': '3', 'vx_mps': '0.1', 'vy_mps': '-0.2', 'flow_ps': '0.1',
            'step_ms': '2.0', 'neighbour_ids': '2'}
    assert m.controller_step_problem(good, 0.5, 0.4, 2) == ''
    assert 'neighbour_ids' in m.controller_step_problem({**good, 'neighbour_ids': '7'},
                                                        0.5, 0.4, 2)


def test_a_fire_step_may_not_go_back_or_run_ahead_of_the_clock():
    assert m.fire_step_problem(1.05, 1.0, 0.05) == ''
    assert 'not after' in m.fire_step_problem(1.0, 1.0, 0.05)
    assert 'ahead' in m.fire_step_problem(1e12, 1.0, 0.05)
    assert m.fire_step_problem(math.nan, 1.0, 0.05)
    assert m.fire_step_problem(0.0, -math.inf, 0.0) == ''


# -- the pieces that carry faults out ---------------------------------------------------------

def test_the_link_relay_forwards_both_ways_and_drops_everything_while_cut():
    a = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    b = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    for s in (a, b):
        s.bind(('127.0.0.1', 0))
        s.settimeout(1.0)
    relay = LinkRelay(a.getsockname(), b.getsockname())
    try:
        a.sendto(b'ping', ('127.0.0.1', relay.port))
        assert b.recvfrom(100)[0] == b'ping'
        b.sendto(b'pong', ('127.0.0.1', relay.port))
        assert a.recvfrom(100)[0] == b'pong'
        relay.cut = True
        a.sendto(b'lost', ('127.0.0.1', relay.port))
        b.settimeout(0.3)
        with pytest.raises(socket.timeout):
            b.recvfrom(100)
        relay.cut = False
        a.sendto(b'back', ('127.0.0.1', relay.port))
        b.settimeout(1.0)
        assert b.recvfrom(100)[0] == b'back'
        deadline = time.monotonic() + 1.0          # the relay counts after it sends
        while relay.counts['forwarded'] < 3 and time.monotonic() < deadline:
            time.sleep(0.01)
        assert relay.counts['forwarded'] == 3 and relay.counts['dropped'] == 1
    finally:
        relay.close()
        a.close()
        b.close()


def test_a_checkpoint_restores_the_map_and_refuses_what_is_not_this_drones(tmp_path):
    grid = Grid.square(2.0, 0.1)
    local = LocalMap(grid, 5.0)
    local.temperature[3, 4], local.stamp[3, 4] = 450.0, 99.0
    path = tmp_path / 'uav2_controller.npz'
    checkpoint.save(path, 2, 100.0, local, True, True)
    found, why = checkpoint.load(path, 2, grid.shape, 103.0)
    assert why == '' and found.returning and found.descending
    checkpoint.save(path, 2, 100.0, local, True, False)
    assert not checkpoint.load(path, 2, grid.shape, 103.0)[0].descending
    fresh = LocalMap(grid, 5.0)
    checkpoint.restore(fresh, found)
    assert fresh.temperature[3, 4] == 450.0 and fresh.stamp[3, 4] == 99.0
    assert np.isnan(fresh.temperature[0, 0]) and fresh.stamp[0, 0] == -np.inf
    assert 'drone 2' in checkpoint.load(path, 3, grid.shape, 103.0)[1]
    assert 'grid' in checkpoint.load(path, 2, (5, 5), 103.0)[1]
    assert 'old' in checkpoint.load(path, 2, grid.shape, 100.0 + 3600.0)[1]
    path.write_bytes(b'not a checkpoint')
    found, why = checkpoint.load(path, 2, grid.shape, 103.0)
    assert found is None and 'unreadable' in why
    assert checkpoint.load(tmp_path / 'none.npz', 2, grid.shape, 0.0) == (None, 'no checkpoint')


def test_the_fallback_pilot_flies_home_along_the_path_and_stops_over_the_charger():
    charger, energy = ChargerParams(), EnergyParams()
    home = np.asarray(charger.center_m, dtype=float)
    start = home + np.array([1.5, 1.0])
    waypoint = home + np.array([1.5, 0.0])
    v = fly_home_velocity(start, np.array([waypoint, home]), charger, energy, 0.5)
    assert np.hypot(*v) == pytest.approx(0.5)
    assert np.allclose(v / 0.5, (waypoint - start) / np.hypot(*(waypoint - start)))
    assert np.allclose(fly_home_velocity(home, None, charger, energy, 0.5), 0.0)
    assert np.allclose(fly_home_velocity(np.array([math.nan, 0.0]), None, charger, energy,
                                         0.5), 0.0)


def test_the_fallback_pilots_heading_turns_away_from_a_fire_on_its_way():
    grid = Grid.square(4.0, 0.05)
    unsafe = np.zeros(grid.shape, dtype=bool)
    unsafe[:, (grid.x_centres > 0.3) & (grid.x_centres < 0.8)] = True     # a wall at x ≈ 0.5
    distance = distance_to_unsafe(grid, unsafe)
    x = np.array([0.0, 0.0])
    wanted = np.array([0.5, 0.0])                                         # straight into it
    v = clear_heading(x, wanted, grid, distance)
    assert np.hypot(*v) == pytest.approx(0.5)
    ahead = [x + s * LOOKAHEAD_S * v for s in np.linspace(0.2, 1.0, 5)]
    assert min(distance[grid.index_of(*p)] for p in ahead) >= MARGIN_M
    assert np.dot(v, wanted) >= 0.0                   # it turns, it does not turn back
    clear = np.array([-0.5, 0.0])                     # away from the wall: unchanged
    assert np.allclose(clear_heading(x, clear, grid, distance), clear)


class _Node:
    """A stand-in for a launched node: a real process in its own group."""

    def __init__(self, spec):
        self.spec = spec
        self.popen = subprocess.Popen(['sleep', '60'], start_new_session=True,
                                      preexec_fn=sigint_default)


def test_the_plan_kills_stops_restarts_and_cuts_at_their_mission_times(experiment, tmp_path):
    specs = mission_nodes(experiment, 2, backend='mavlink')
    faults = [parse_fault('kill:uav1_controller@1-3'), parse_fault('stop:uav2_controller@2'),
              parse_fault('cut:uav1@1-2')]
    plan = FaultPlan(faults, specs, 2, 'decentralized', 'mavlink', tmp_path / 'i.json')
    bridge = next(s for s in plan.specs if s.label == 'uav1_bridge')
    px4 = next(s for s in plan.specs if s.label == 'uav1_px4')
    relay = plan.relays['uav1']
    assert bridge.parameters['peer_port'] == relay.port == px4.parameters['client_port']
    processes = [_Node(s) for s in plan.specs]
    labels = [p.spec.label for p in processes]
    restarted = []

    def restart(k):
        restarted.append(labels[k])
        processes[k] = _Node(processes[k].spec)
    try:
        plan.tick(0.5, processes, restart)
        assert not plan.down and not relay.cut
        plan.tick(1.0, processes, restart)
        victim = processes[labels.index('uav1_controller')]
        assert victim.popen.wait(timeout=5) == -signal.SIGKILL
        assert plan.expected_down('uav1_controller') and relay.cut
        plan.tick(2.0, processes, restart)
        stopped = processes[labels.index('uav2_controller')]
        assert stopped.popen.wait(timeout=5) == -signal.SIGINT and not relay.cut
        plan.tick(3.0, processes, restart)
        assert restarted == ['uav1_controller'] and not plan.expected_down('uav1_controller')
        assert plan.expected_down('uav2_controller')          # no END: it stays down
        events = [e.what for item in plan.faults for e in item.events]
        assert events[0].startswith('SIGKILL to uav1_controller')
        assert 'uav1_controller restarted' in events[1] and events[2].startswith('SIGINT')
        assert events[3:] == ['uav1 MAVLink link cut', 'uav1 MAVLink link restored']
    finally:
        plan.close()
        for p in processes:
            p.popen.kill()
            p.popen.wait()


def test_what_a_fault_did_is_read_from_the_monitors_timelines():
    times = [0.5 * k for k in range(40)]             # 0 .. 19.5 s
    # uav1 counts uav2 as a neighbour until 7 s, and again from 16 s.
    sets = [[[2] if t < 7.0 or t >= 16.0 else [], [1]] for t in times]
    steps = [[int(20 * t), int(20 * min(t, 6.0)) + (int(20 * (t - 15.0)) if t > 15.0 else 0)]
             for t in times]
    fault = parse_fault('kill:uav2_controller@6-14')
    outcome = neighbour_outcome({'series': {'time_s': times, 'neighbours': sets,
                                            'controller_steps': steps}}, fault)
    assert outcome['dropped_after_s'] == {'uav1': 1.0}
    assert outcome['rejoined_after_s'] == {'uav1': 2.0}
    assert outcome['steps_again_after_s'] == 1.5
    states = [[{'mode': 'AUTO.LOITER' if 7.5 <= t < 12.0 else 'OFFBOARD',
                'link_up': not 8.5 <= t < 12.0,
                'phase': 'offboard' if t < 8.5 or t >= 13.0 else 'streaming'}]
              for t in times]
    # uav2 had uav1 as a neighbour; from 7 s on it keeps it where it was last seen.
    mates = [[[2], [1] if t < 7.0 or t >= 12.0 else []] for t in times]
    lost = [[[], [1] if 7.0 <= t < 12.0 else []] for t in times]
    cut = link_outcome({'series': {'time_s': times, 'vehicle': states, 'neighbours': mates,
                                   'lost': lost}}, parse_fault('cut:uav1@6-11'))
    assert cut == {'hold_after_s': 1.5, 'link_lost_reported_after_s': 2.5,
                   'offboard_again_after_s': 2.0,
                   'kept_where_last_seen_after_s': {'uav2': 1.0}}
    assert "kept where last seen by uav2 1.00 s" in fault_report.fault_outcome_text(
        {'kind': 'cut', **cut})


def test_the_mavlink_backend_budgets_the_descent_onto_the_pad(experiment):
    from firefleet.mission_config import with_landing_reserve
    from px4_bridge.px4_sim import Px4SimParams
    from uav_density_controller.energy import energy_disc, path_energy
    from uav_density_controller.layers import TRANSIT_ALTITUDE_M

    e = experiment.energy
    landing = with_landing_reserve(experiment).energy
    descent_s = TRANSIT_ALTITUDE_M / Px4SimParams().land_speed_mps
    # What hovering down from the transit layer costs, on top of E_min.
    assert landing.landing_reserve == pytest.approx(e.hover_cost * descent_s)
    assert with_landing_reserve(with_landing_reserve(experiment)) == \
        with_landing_reserve(experiment)
    home = path_energy(np.array([0.5, 0.5]), np.array([experiment.charger.center_m]),
                       experiment.charger, e)
    plain, reserved = (energy_disc(0.6, home, params, 0.5).barrier for params in (e, landing))
    assert plain - reserved == pytest.approx(landing.landing_reserve)
    with pytest.raises(ValueError, match='energy.landing_reserve'):
        EnergyParams(landing_reserve=0.75)


# -- the suite's cases, as missions -------------------------------------------------------------

@pytest.mark.parametrize('name, domain', [('controller-crash', 192), ('lossy-network', 193),
                                          ('corrupt-everything', 194)])
def test_the_stack_comes_through_each_fault_case(name, domain, tmp_path):
    case = fault_report.case_named(name)
    summary = fault_report.run_case(case, tmp_path / name, domain)
    assert processes_on_domain(domain) == []
    assert summary['checks_failed'] == [], json.dumps(
        {k: summary.get(k) for k in ('checks_failed', 'faults', 'a_entries_by_drone',
                                     'diagnostics_refused', 'nodes')}, indent=1)
    # Every fault of the case acted, and the summary says what it did.
    assert len(summary['faults']) == len(case.faults)
    assert all(f['events'] for f in summary['faults'])


def test_firefleet_faults_runs_a_case_and_writes_the_same_figures_to_json_and_the_report(
        tmp_path):
    report = tmp_path / 'reliability.md'
    report.write_text('# Reliability\n\nprose kept\n\n<!-- faults-report:begin -->\nold\n'
                      '<!-- faults-report:end -->\n\nafter\n')
    result = subprocess.run([str(FIREFLEET), 'faults', '--cases', 'link-cut', '--domain-id',
                             '195', '--out', str(tmp_path / 'suite'), '--json',
                             str(tmp_path / 'faults.json'), '--report', str(report)],
                            capture_output=True, text=True, timeout=240)
    assert result.returncode == 0, result.stdout + result.stderr
    assert processes_on_domain(195) == []
    (row,) = json.loads((tmp_path / 'faults.json').read_text())['cases']
    assert row['case'] == 'link-cut' and row['came_through'] and row['checks_failed'] == []
    assert row['a_entries'] == 0 and row['collisions'] == 0
    # The autopilot held when the link was cut, and flew OFFBOARD again after it returned.
    assert 'Hold after' in row['outcomes'][0] and 'never' not in row['outcomes'][0]
    text = report.read_text()
    assert 'prose kept' in text and 'after' in text and '\nold\n' not in text
    table_row = next(line for line in text.splitlines() if line.startswith('| link-cut'))
    assert row['outcomes'][0] in table_row and row['lost'] in table_row
    assert table_row in result.stdout


def test_a_killed_launcher_takes_every_node_with_it_and_the_records_close(tmp_path):
    out = tmp_path / 'killed'
    launcher = subprocess.Popen([str(FIREFLEET), 'mission', '--scenario', 'experiment',
                                 '--drones', '2', '--duration', '60', '--domain-id', '196',
                                 '--out', str(out), '--record', str(out / 'mission.rrd')],
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                start_new_session=True)
    started = out / 'monitor_summary.json.started'
    deadline = time.monotonic() + 90
    while not started.exists() and time.monotonic() < deadline:
        time.sleep(0.2)
    assert started.exists(), 'the mission never started'
    time.sleep(3.0)
    launcher.send_signal(signal.SIGKILL)             # no clean-up code of its own runs
    launcher.wait(timeout=10)
    deadline = time.monotonic() + 20
    while processes_on_domain(196) and time.monotonic() < deadline:
        time.sleep(0.2)
    assert processes_on_domain(196) == []
    partial = json.loads((out / 'monitor_summary.json').read_text())
    assert partial['interrupted'] is True and partial['duration_s'] > 1.0
    # Closed, not just readable: the ground station, sent SIGTERM, wrote rerun's footer.
    state = fault_report.recording_state(out / 'mission.rrd')
    assert state['closed'] and state['chunks'] > 0, state
    assert fault_report.recording_problems(state) == []
