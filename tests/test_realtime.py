"""SCHED_FIFO for the control path's nodes (fire_env.realtime): granted where the machine
permits, refused cleanly where it does not, bad priorities refused by name.

Every check that moves threads runs in a child process: the test runner itself must stay
under the normal scheduler.
"""

import json
import os
import subprocess
import sys
import textwrap

import pytest

from fire_env.realtime import check_priority, make_realtime
from firefleet.mission_config import CONTROL_PATH, REALTIME_PRIORITY, mission_nodes
from firefleet.scenario import load_scenario

FIREFLEET = os.path.join(os.path.dirname(sys.executable), 'firefleet')


def fifo_permitted(priority: int) -> bool:
    """Whether this machine lets a process take SCHED_FIFO at ``priority``: asked of the
    kernel directly, in a throwaway child."""
    probe = subprocess.run([sys.executable, '-c', 'import os; os.sched_setscheduler('
                            f'0, os.SCHED_FIFO, os.sched_param({priority}))'],
                           capture_output=True, timeout=30)
    return probe.returncode == 0


def run_child(body: str) -> dict:
    """Run ``body`` in a child with a few idle threads; it prints one JSON line."""
    code = textwrap.dedent('''
        import json, os, threading
        from fire_env import realtime
        gate = threading.Event()
        idle = [threading.Thread(target=gate.wait) for _ in range(3)]
        for t in idle:
            t.start()

        def policies():
            return {tid: (os.sched_getscheduler(tid), os.sched_getparam(tid).sched_priority)
                    for tid in realtime.thread_ids()}
    ''') + textwrap.dedent(body) + '\ngate.set()\n'
    done = subprocess.run([sys.executable, '-c', code], capture_output=True, text=True,
                          timeout=60)
    assert done.returncode == 0, done.stderr
    return json.loads(done.stdout.strip().splitlines()[-1])


def test_every_thread_runs_under_sched_fifo_where_the_machine_permits():
    found = run_child('''
        outcome = realtime.make_realtime(7)
        before = policies()
        later = threading.Thread(target=gate.wait)     # started after: inherits it
        later.start()
        after = policies()
        print(json.dumps({'granted': outcome.granted, 'threads': outcome.threads,
                          'error': outcome.error, 'before': list(before.values()),
                          'after': list(after.values()), 'fifo': os.SCHED_FIFO,
                          'other': os.SCHED_OTHER}))
    ''')
    fifo, other = found['fifo'], found['other']
    assert len(found['before']) == 4 and len(found['after']) == 5
    if fifo_permitted(7):
        assert found['granted'] and found['threads'] == 4 and not found['error']
        assert found['after'] == [[fifo, 7]] * 5
    else:
        assert not found['granted'] and 'ulimit -r 7' in found['error']
        assert found['after'] == [[other, 0]] * 5


def test_a_thread_refused_puts_the_threads_already_moved_back():
    found = run_child('''
        real = os.sched_setscheduler
        calls = []

        def refuse_the_second(tid, policy, param):
            calls.append(tid)
            if len(calls) == 2 and policy == os.SCHED_FIFO:
                raise PermissionError(1, 'Operation not permitted')
            real(tid, policy, param)

        os.sched_setscheduler = refuse_the_second
        outcome = realtime.make_realtime(7)
        print(json.dumps({'granted': outcome.granted, 'error': outcome.error,
                          'policies': list(policies().values()), 'other': os.SCHED_OTHER}))
    ''')
    assert not found['granted']
    assert 'Operation not permitted' in found['error'] and 'ulimit -r 7' in found['error']
    assert found['policies'] == [[found['other'], 0]] * 4     # nobody left half real-time


@pytest.mark.parametrize('bad', [-1, 100, True, 2.5, '10'])
def test_a_bad_priority_is_refused_by_name(bad):
    with pytest.raises(ValueError, match=r'realtime_priority must be an int from 0 \(off\) '
                                         r'to 99'):
        check_priority(bad)
    with pytest.raises(ValueError, match='realtime_priority'):
        make_realtime(bad)
    with pytest.raises(ValueError, match='realtime_priority'):
        mission_nodes(load_scenario('experiment'), 2, realtime_priority=bad)


def test_priority_zero_moves_nothing():
    outcome = make_realtime(0)
    assert not outcome.granted and outcome.threads == 0
    assert os.sched_getscheduler(0) == os.SCHED_OTHER


def test_only_the_control_path_asks_for_real_time():
    experiment = load_scenario('experiment')
    for controller, backend, asked in (
            ('decentralized', 'sim', {'vehicle', 'controller'}),
            ('decentralized', 'mavlink', {'px4', 'bridge', 'controller'}),
            ('centralized', 'sim', {'vehicle', 'team_controller'})):
        specs = mission_nodes(experiment, 2, controller, backend=backend)
        priorities = {s.label: s.parameters.get('realtime_priority') for s in specs}
        assert {label for label, p in priorities.items() if p} == \
            {label for label in priorities
             if (label.split('_', 1)[1] if label.startswith('uav') else label) in asked}
        assert set(priorities.values()) == {REALTIME_PRIORITY, None}
        assert all(s.executable in CONTROL_PATH for s in specs
                   if s.parameters.get('realtime_priority'))
    off = mission_nodes(experiment, 2, realtime_priority=0)
    assert not any('realtime_priority' in s.parameters for s in off)


def test_a_node_refuses_a_bad_priority_by_name_at_start():
    done = subprocess.run([sys.executable, '-m', 'uav_density_controller.controller_node',
                           '--ros-args', '-p', 'realtime_priority:=100'],
                          capture_output=True, text=True, timeout=60,
                          env={**os.environ, 'ROS_DOMAIN_ID': '184'})
    assert done.returncode == 2, done.stderr
    assert 'realtime_priority must be an int from 0 (off) to 99, got 100' in done.stderr


def test_the_launcher_refuses_a_bad_priority_before_any_node_starts(tmp_path):
    done = subprocess.run([FIREFLEET, 'mission', '--scenario', 'experiment',
                           '--realtime-priority', '100', '--out', str(tmp_path)],
                          capture_output=True, text=True, timeout=60)
    assert done.returncode == 2
    assert '--realtime-priority: expected an int from 0 (off) to 99' in done.stderr
    assert not (tmp_path / 'logs').exists()
