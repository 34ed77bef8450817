"""How a node stops: a hung teardown after its records are closed is cut short and says
where it hung; a node still closing its records is never killed by its own watch; a crash
in the teardown after the records closed is told apart from a failed stop, and what it
left in shared memory is removed."""

import os
import signal
import subprocess
import sys
import textwrap
import time

import pytest

# A process with a StopWatch on a context that has already shut down; ``closed`` says
# whether its records were closed before it hangs (in a function named after the phase).
SCRIPT = textwrap.dedent('''
    import sys, time
    from fire_env.ros_node import StopWatch

    class ShutDown:
        def ok(self):
            return False

    watch = StopWatch(ShutDown(), dump_s=0.3, teardown_s=0.5, poll_s=0.01)

    def hung_in_teardown():
        time.sleep(30)

    def hung_closing_records():
        time.sleep(30)

    if sys.argv[1] == 'closed':
        watch.closed()
        hung_in_teardown()
    else:
        hung_closing_records()
''')


def run(phase: str):
    return subprocess.Popen([sys.executable, '-c', SCRIPT, phase], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True)


def test_a_teardown_that_hangs_after_the_records_are_closed_ends_with_status_0_and_its_stack():
    started = time.monotonic()
    proc = run('closed')
    _, err = proc.communicate(timeout=20)
    assert proc.returncode == 0, err
    assert time.monotonic() - started < 15          # not the 30 s sleep
    assert 'the teardown has not ended' in err
    assert 'hung_in_teardown' in err                # the stack says where it hung


def test_a_node_still_closing_its_records_is_dumped_but_not_killed():
    proc = run('open')
    try:
        time.sleep(3.0)
        assert proc.poll() is None               # still alive well past dump + teardown
    finally:
        proc.kill()
    _, err = proc.communicate(timeout=10)
    assert 'still closing' in err and 'hung_closing_records' in err
    assert 'exiting without it' not in err


class Context:
    """A context that shuts down ``after_s`` from now (never, for None)."""

    def __init__(self, after_s):
        self.at = None if after_s is None else time.monotonic() + after_s

    def ok(self):
        return self.at is None or time.monotonic() < self.at


def test_a_callback_failure_during_a_shutdown_in_progress_is_the_end_not_an_error():
    from fire_env.ros_node import shutting_down
    assert shutting_down(Context(0.0), 0.5)             # already shut down
    assert shutting_down(Context(0.1), 0.5)             # shutting down: a teardown failure
    started = time.monotonic()
    assert not shutting_down(Context(None), 0.2)        # still running: a real error
    assert 0.2 <= time.monotonic() - started < 2.0


# A node whose only callback never returns: it ignores SIGINT the way the hung bridge did.
STUCK_NODE = textwrap.dedent('''
    import os, sys, time
    from rclpy.node import Node
    from fire_env.ros_node import run_node

    def stuck_in_a_callback():
        print('stuck', flush=True)
        time.sleep(60)

    def make():
        node = Node('stuck')
        node.create_timer(0.05, stuck_in_a_callback)
        return node

    sys.exit(run_node(make, 'a node stuck in a callback', [sys.argv[0]]))
''')


def signal_the_stuck_node(signum: int, domain_id: int, settle_s: float = 1.0):
    """Start STUCK_NODE, send it ``signum`` once it is stuck, give it ``settle_s`` to end;
    (its exit status, its stderr) after that."""
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    proc = subprocess.Popen([sys.executable, '-c', STUCK_NODE], stdout=subprocess.PIPE,
                            stderr=subprocess.PIPE, text=True, env=env)
    try:
        assert proc.stdout.readline().strip() == 'stuck'
        proc.send_signal(signum)
        try:
            proc.wait(timeout=settle_s)
        except subprocess.TimeoutExpired:
            pass
    finally:
        proc.kill()                    # nothing to do for a process that has ended
        _, err = proc.communicate(timeout=10)
    return proc.returncode, err


def test_sigterm_to_a_node_stuck_at_its_stop_writes_every_threads_stack_to_its_log():
    _, err = signal_the_stuck_node(signal.SIGTERM, 179)
    # Where it hung, from C, although the interpreter's main thread never came back.
    assert 'most recent call first' in err and 'stuck_in_a_callback' in err, err


def test_a_node_that_dies_of_a_fatal_signal_writes_every_threads_stack_to_its_log():
    """A restarted controller once died of SIGSEGV at its SIGINT with nothing in its log:
    a fatal signal now leaves the Python stacks of the moment behind."""
    status, err = signal_the_stuck_node(signal.SIGSEGV, 178, settle_s=10.0)
    assert status == -signal.SIGSEGV
    assert 'Segmentation fault' in err and 'stuck_in_a_callback' in err, err


# A node that misbehaves at its stop, as argv[1] says. 'greedy': its teardown holds the
# interpreter's lock and never lets go, as rclpy's destroy call did while Fast DDS
# deadlocked underneath it (a regular expression that backtracks for ever runs in C without
# releasing the lock, so no Python thread can run meanwhile). 'crash-teardown': it dies of
# SIGSEGV in its teardown, after its records are closed, as Fast DDS once crashed deleting
# a DataReader. 'crash-closing': it dies of SIGSEGV while closing its records.
# 'raise-teardown': its teardown raises (status 1, as the backstop's, but a bug of ours).
MISBEHAVING_NODE = textwrap.dedent('''
    import os, re, signal, sys
    from rclpy.node import Node
    from fire_env.ros_node import run_node

    class Misbehaving(Node):
        def close(self):
            if sys.argv[1] == 'crash-closing':
                os.kill(os.getpid(), signal.SIGSEGV)

        def destroy_node(self):
            if sys.argv[1] == 'greedy':
                re.match(r'(a+)+$', 'a' * 64 + 'b')     # exponential, in C, lock held
            if sys.argv[1] == 'crash-teardown':
                os.kill(os.getpid(), signal.SIGSEGV)
            if sys.argv[1] == 'raise-teardown':
                raise RuntimeError('a bug in the teardown')
            super().destroy_node()

    def make():
        node = Misbehaving('misbehaving')
        node.create_timer(0.05, lambda: print('up', flush=True))
        return node

    sys.exit(run_node(make, 'a node that misbehaves at its stop', [sys.argv[0]]))
''')


# Tries of a 'greedy' stop: Fast DDS itself may crash (SIGSEGV) while the teardown hangs,
# after the records closed (1 run in 8 with the other core busy), which ends the process
# before the backstop does: a crash the launcher counts as one (``teardown_crash``), and
# nothing this test can see of the backstop, so it tries again.
GREEDY_TRIES = 4


def dds_crashed_first(returncode: int, log: str) -> bool:
    from fire_env.ros_node import RECORDS_CLOSED_LINE
    return returncode == -signal.SIGSEGV and RECORDS_CLOSED_LINE in log


def test_a_teardown_that_holds_the_interpreter_is_ended_from_c_with_its_stack():
    env = {**os.environ, 'ROS_DOMAIN_ID': '177',
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST'}
    for _ in range(GREEDY_TRIES):
        proc = subprocess.Popen([sys.executable, '-c', MISBEHAVING_NODE, 'greedy'],
                                stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True,
                                env=env)
        try:
            assert proc.stdout.readline().strip() == 'up'
            started = time.monotonic()
            proc.send_signal(signal.SIGINT)
            proc.wait(timeout=20)
            took = time.monotonic() - started
        finally:
            proc.kill()
            _, err = proc.communicate(timeout=10)
        if not dds_crashed_first(proc.returncode, err):
            break
    assert proc.returncode == 1, err
    assert took < 15                               # not the regular expression's lifetime
    assert 'Timeout' in err and 'destroy_node' in err, err


# A bench's in-process teardown that holds the interpreter's lock (as Fast DDS's deadlock
# did under a tap node's destroy call), inside bounded_teardown; then, had it returned, a
# bounded teardown that ends in time must leave the process running past its bound.
BOUNDED_TEARDOWN = textwrap.dedent('''
    import re, sys, time
    from fire_env.ros_node import bounded_teardown

    def destroy_the_tap():
        re.match(r'(a+)+$', 'a' * 64 + 'b')         # exponential, in C, lock held

    with bounded_teardown(0.5):
        pass                                      # a teardown that ends: the bound is lifted
    time.sleep(1.0)
    print('past the first bound', flush=True)
    with bounded_teardown(0.5):
        destroy_the_tap()
''')


def test_a_benchs_teardown_that_holds_the_interpreter_ends_the_process_with_its_stack():
    started = time.monotonic()
    proc = subprocess.run([sys.executable, '-c', BOUNDED_TEARDOWN], capture_output=True,
                          text=True, timeout=30)
    assert proc.returncode == 1, proc.stderr
    assert time.monotonic() - started < 15
    assert proc.stdout.strip() == 'past the first bound'
    assert 'Timeout' in proc.stderr and 'destroy_the_tap' in proc.stderr, proc.stderr


def stop_the_misbehaving_node(phase: str, tmp_path, domain_id: int):
    """MISBEHAVING_NODE started as the launcher starts a node (log file), stopped by the
    launcher's ``stop`` once it is up; the launcher's record of it."""
    from firefleet.mission import Process, stop
    env = {**os.environ, 'ROS_DOMAIN_ID': str(domain_id),
           'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST', 'PYTHONUNBUFFERED': '1'}
    log = tmp_path / f'{phase}.log'
    with open(log, 'w') as out:
        popen = subprocess.Popen([sys.executable, '-c', MISBEHAVING_NODE, phase], stdout=out,
                                 stderr=subprocess.STDOUT, env=env, start_new_session=True)
    process = Process(spec=None, popen=popen, log=log)
    deadline = time.monotonic() + 30
    while 'up' not in log.read_text() and time.monotonic() < deadline:
        time.sleep(0.05)
    stop([process])
    return process


def test_a_crash_in_the_dds_teardown_after_the_records_closed_is_told_apart(tmp_path):
    """Such a crash lost nothing, and the mission's summary says which it was; a crash
    while the records were still being closed stays a failed stop."""
    from firefleet.mission import stopped_cleanly
    teardown = stop_the_misbehaving_node('crash-teardown', tmp_path, 170)
    assert teardown.popen.returncode == -signal.SIGSEGV, teardown.tail()
    assert teardown.teardown_crash() == 'SIGSEGV'
    closing = stop_the_misbehaving_node('crash-closing', tmp_path, 170)
    assert closing.popen.returncode == -signal.SIGSEGV, closing.tail()
    assert closing.teardown_crash() is None
    assert 'Segmentation fault' in closing.log.read_text()
    assert stopped_cleanly({'exit_status': -11, 'teardown_crash': 'SIGSEGV'})
    assert not stopped_cleanly({'exit_status': -11})


def test_a_teardown_hang_ended_by_the_backstop_is_told_apart_from_a_failing_teardown(
        tmp_path):
    """A fire node's teardown hung holding the interpreter (Fast DDS's deadlock) and its
    backstop ended it with status 1, after its records were closed: nothing was lost, and
    a fault case failed on it. An exception in the teardown also exits 1, and stays a failure."""
    from firefleet.mission import TEARDOWN_CRASH_SIGNALS, stopped_cleanly
    for _ in range(GREEDY_TRIES):
        hung = stop_the_misbehaving_node('greedy', tmp_path, 169)
        if not dds_crashed_first(hung.popen.returncode, hung.log.read_text()):
            break
        assert hung.teardown_crash() == 'SIGSEGV'    # counted as the crash it is
    assert hung.popen.returncode == 1, hung.tail()
    assert hung.teardown_crash() == 'hang'
    assert stopped_cleanly({'exit_status': 1, 'teardown_crash': 'hang'})
    failing = stop_the_misbehaving_node('raise-teardown', tmp_path, 169)
    # Status 1; or, where its half-destroyed node then crashes Fast DDS at the interpreter's
    # exit (it did in a CI run), that signal: a failure either way.
    code = failing.popen.returncode
    assert code == 1 or -code in TEARDOWN_CRASH_SIGNALS, failing.tail()
    assert 'a bug in the teardown' in failing.log.read_text()
    assert failing.teardown_crash() is None


@pytest.mark.parametrize('code', [1, -signal.SIGSEGV])
def test_an_exception_in_the_teardown_stays_a_failure_whatever_ends_the_process(
        tmp_path, code):
    """The log of the CI run where 'raise-teardown' ended in SIGSEGV, and the same with
    status 1; an exception Python ignored at exit is no failure of the node."""
    from types import SimpleNamespace
    from fire_env.ros_node import RECORDS_CLOSED_LINE
    from firefleet.mission import Process
    log = tmp_path / 'node.log'
    crash = ('Fatal Python error: Segmentation fault\n\n'
             'Thread 0x00007fe5c38884c0 (most recent call first):\n  <no Python frame>\n')
    raised = ('Traceback (most recent call last):\n  File "ros_node.py", line 417, in run_node\n'
              '    node.destroy_node()\nRuntimeError: a bug in the teardown\n')
    ignored = ('Exception ignored in: <function Node.__del__>\n'
               'Traceback (most recent call last):\n  File "node.py", line 1, in __del__\n'
               'RuntimeError: context invalid\n')
    process = Process(spec=None, popen=SimpleNamespace(returncode=code), log=log,
                      stopped_by='SIGINT', stop_s=0.05)
    log.write_text(f'up\n{RECORDS_CLOSED_LINE}\n{raised}{crash}')
    assert process.teardown_crash() is None
    log.write_text(f'up\n{RECORDS_CLOSED_LINE}\n{ignored}{crash}')
    assert process.teardown_crash() == ('SIGSEGV' if code < 0 else None)


def test_the_launcher_removes_shared_memory_no_live_process_holds():
    """A crashed or killed node leaves its Fast DDS segment in /dev/shm: after a mission the
    launcher removes the ones whose lock file no process holds, and only those."""
    import fcntl
    from pathlib import Path
    from firefleet.mission import clean_shared_memory
    shm = Path('/dev/shm')
    zombie, live = shm / 'fastrtps_00000000dead0001', shm / 'fastrtps_00000000a11e0001'
    for segment in (zombie, live):
        segment.write_bytes(b'\0' * 64)
        Path(f'{segment}_el').touch()
    with open(f'{live}_el', 'rb') as held:
        fcntl.flock(held, fcntl.LOCK_EX | fcntl.LOCK_NB)     # its owner is alive
        try:
            counts = clean_shared_memory()
            assert counts is not None and counts['segments'] >= 1
            assert not zombie.exists() and not Path(f'{zombie}_el').exists()
            assert live.exists() and Path(f'{live}_el').exists()
        finally:
            live.unlink(missing_ok=True)
            Path(f'{live}_el').unlink(missing_ok=True)
