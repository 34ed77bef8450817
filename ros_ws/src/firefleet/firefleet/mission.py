"""``firefleet mission``: the multi-drone mission over DDS, every node its own OS process.

What ``ros2 launch`` would do, for machines where only the pip packages are installed
(SPEC §7: ros2cli and launch are not on PyPI): start each node of ``mission_config.
mission_nodes`` as ``python -m <module> --ros-args ...`` in its own process group, on its own
ROS_DOMAIN_ID (unless one is given) with discovery kept on this host; keep each node's log;
wait for the mission monitor to finish (it gates the start until every node is up, records,
and writes the summary); then stop every process — SIGINT, then SIGTERM, then SIGKILL to its
whole group — so that nothing is left behind, on success, failure or Ctrl-C.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import re
import shutil
import signal
import subprocess
import sys
import time
from pathlib import Path
from typing import Any

from firefleet.faults import Fault
from firefleet.fault_runner import FaultPlan
from firefleet.mission_config import (PUBLICATION_MODE, REALTIME_PRIORITY, GroundStationSpec,
                                      NodeSpec, mission_nodes, backend_scenario,
                                      write_params_file)
from firefleet.scenario import Scenario
from fire_env.realtime import fifo_priority
from fire_env.ros_node import DIE_WITH_PARENT, RECORDS_CLOSED_LINE

# Seconds a node gets to stop after SIGINT, and after SIGTERM, before its group is killed.
STOP_GRACE_S = 5.0
# The monitor waits this long for every node, then starts without the missing ones.
READY_TIMEOUT_S = 60.0
# MAVLink backend: each mission's UDP ports start at base + per-domain block (20 drones),
# so concurrent missions on their own domains do not share ports, and none is PX4's 14540.
MAVLINK_PORT_BASE, MAVLINK_PORTS_PER_DOMAIN = 20000, 40
# A node that dies of one of these after its records were closed, as the launcher stops it,
# crashed in its DDS teardown and lost nothing: Fast DDS 2.14 can crash deleting a
# DataReader while the departures of the mission's other nodes are being processed
# (docs/reliability.md). The summary says so (``teardown_crash``); it is no failed stop.
TEARDOWN_CRASH_SIGNALS = (signal.SIGSEGV, signal.SIGABRT, signal.SIGBUS)
# Nor is a teardown that hung holding the interpreter's lock (Fast DDS 2.14's deadlock under
# rclpy's destroy call) and was ended by the node's backstop, faulthandler's timer
# (``fire_env.ros_node.TEARDOWN_BACKSTOP_S``): status 1, and faulthandler's first line,
# which starts so, after the records-closed line. The summary says ``hang``.
TEARDOWN_BACKSTOP_MARK = 'Timeout ('


class MissionError(RuntimeError):
    """The mission could not run to its end; the message says which node and why."""


def stopped_cleanly(node: dict) -> bool:
    """Whether a node entry of the summary exited with status 0, or crashed or hung only in
    its DDS teardown once its records were closed (``teardown_crash``)."""
    return node.get('exit_status') == 0 or bool(node.get('teardown_crash'))


def pick_domain_id() -> int:
    """A ROS_DOMAIN_ID for this mission: the environment's, or one from this process id.

    Fast DDS maps domain ids 0..232 to ports; 30..129 stays clear of the default 0 and of
    the ids the tests use (150 and up).
    """
    given = os.environ.get('ROS_DOMAIN_ID')
    if given:
        return int(given)
    return 30 + os.getpid() % 100


@dataclasses.dataclass
class Process:
    spec: NodeSpec
    popen: subprocess.Popen
    log: Path
    # How the launcher ended it: None (it ended by itself), or the last signal it was sent
    # (SIGINT, SIGTERM, SIGKILL) and the seconds from the first signal to its exit.
    stopped_by: str | None = None
    stop_s: float | None = None

    def cpu_s(self) -> float | None:
        """CPU time (user + system) the process has used so far, from /proc (Linux)."""
        try:
            fields = Path(f'/proc/{self.popen.pid}/stat').read_text().rsplit(')', 1)[1].split()
        except (OSError, IndexError):
            return None
        return (int(fields[11]) + int(fields[12])) / os.sysconf('SC_CLK_TCK')

    def teardown_crash(self) -> str | None:
        """How this node's DDS teardown failed, if the launcher stopped it and it failed only
        after writing that its records were closed (``fire_env.ros_node.run_node``): the
        crash signal's name, or ``hang`` for a teardown its backstop ended; else None.

        An exception of the node's own code after that line is a failure even where a crash
        follows it (its half-destroyed node, left to the interpreter's exit, crashed Fast DDS
        in a CI run): a Python traceback there, other than one Python ignored, says so."""
        code = self.popen.returncode
        hung = code == 1
        if self.stopped_by is None or code is None or \
                not (hung or -code in TEARDOWN_CRASH_SIGNALS):
            return None
        try:
            _, closed, after = self.log.read_text(errors='replace').partition(
                RECORDS_CLOSED_LINE)
        except OSError:
            return None
        if not closed or _raised(after):
            return None
        if hung:
            return 'hang' if TEARDOWN_BACKSTOP_MARK in after else None
        return signal.Signals(-code).name

    def tail(self, lines: int = 15) -> str:
        try:
            return '\n'.join(self.log.read_text(errors='replace').splitlines()[-lines:])
        except OSError:
            return ''


def _raised(log: str) -> bool:
    """Whether a log has the traceback of an exception that was not ignored (Python prints
    'Exception ignored in …' above those it ignores, e.g. in destructors at exit)."""
    lines = log.splitlines()
    return any(line.startswith('Traceback (most recent call last):')
               and not (k > 0 and lines[k - 1].startswith('Exception ignored'))
               for k, line in enumerate(lines))


def _environment(domain_id: int) -> dict[str, str]:
    env = dict(os.environ)
    env.update({'ROS_DOMAIN_ID': str(domain_id), 'ROS_AUTOMATIC_DISCOVERY_RANGE': 'LOCALHOST',
                'PYTHONUNBUFFERED': '1', 'RCUTILS_COLORIZED_OUTPUT': '0'})
    # A shell's setting still wins.
    env.setdefault('RMW_FASTRTPS_PUBLICATION_MODE', PUBLICATION_MODE)
    # Each node gets SIGTERM if the launcher dies, even by SIGKILL (fire_env.ros_node):
    # no node outlives its mission, and each closes its records.
    env[DIE_WITH_PARENT] = '1'
    return env


def realtime_report(processes: list[Process], priority: int) -> dict[str, Any]:
    """Which control-path nodes run under SCHED_FIFO at ``priority`` (each node moves
    itself at its start, ``fire_env.realtime``; one the machine refuses says why in its
    log and runs at normal priority). Read at the end, from the nodes still running."""
    found = {p.spec.label: fifo_priority(p.popen.pid) for p in processes
             if p.spec.parameters.get('realtime_priority')}
    alive = {label: got for label, got in found.items() if got is not None}   # not gone
    return {'priority': priority, 'nodes': len(alive),
            'granted': sum(got == priority for got in alive.values()),
            'refused': sorted(label for label, got in alive.items() if got != priority)}


def realtime_text(report: dict[str, Any]) -> str:
    """``realtime_report`` in words, for a mission's printout."""
    if not report['priority']:
        return 'off: every node under the normal scheduler'
    text = (f'SCHED_FIFO {report["priority"]} for {report["granted"]} of {report["nodes"]} '
            f'control-path nodes')
    if report['refused']:
        text += ' (refused by this machine: see the logs of ' + ', '.join(report['refused']) \
            + ')'
    return text


def clean_shared_memory() -> dict[str, int] | None:
    """Remove the Fast DDS shared-memory files in /dev/shm that no live process holds.

    A node that does not finish its DDS teardown (killed by a fault or by the launcher, cut
    short by its stop-watch, crashed in the teardown) leaves its segment behind; Fast DDS's
    own ``fastdds shm clean``, installed beside this interpreter, tells them apart by their
    lock files, which the live owner of a segment or port holds. Returns how many segments
    and ports it removed, or None where the tool is missing or failed.
    """
    tool = Path(sys.executable).parent / 'fastdds'
    if not tool.exists():
        return None
    try:
        done = subprocess.run([str(tool), 'shm', 'clean'], capture_output=True, text=True,
                              timeout=30)
    except (OSError, subprocess.SubprocessError):
        return None
    counts = {kind: int(n) for n, kind in
              re.findall(r'(\d+) zombie (segments|ports) cleaned', done.stdout)}
    return counts if done.returncode == 0 and len(counts) == 2 else None


def start(spec: NodeSpec, params_file: Path, log_dir: Path, env: dict[str, str],
          log_name: str | None = None) -> Process:
    log = log_dir / (log_name or f'{spec.label}.log')
    command = [sys.executable, '-m', spec.module, *spec.ros_arguments(params_file)]
    with open(log, 'w') as out:
        out.write('$ ' + ' '.join(command) + '\n')
        out.flush()
        popen = subprocess.Popen(command, stdout=out, stderr=subprocess.STDOUT,
                                 stdin=subprocess.DEVNULL, env=env, start_new_session=True)
    if spec.nice:
        with contextlib.suppress(OSError):      # already gone: its exit status will say
            os.setpriority(os.PRIO_PROCESS, popen.pid, spec.nice)
    return Process(spec, popen, log)


def stop(processes: list[Process]) -> None:
    """Stop every process and its group: SIGINT, SIGTERM, SIGKILL, each after a grace time.

    Each process's ``stopped_by`` and ``stop_s`` say which signal ended it and how long it
    took (the summary lists them: a node that needed SIGTERM or SIGKILL hung at its stop).
    """
    first = time.monotonic()
    for sig in (signal.SIGINT, signal.SIGTERM, signal.SIGKILL):
        alive = [p for p in processes if p.popen.poll() is None]
        if not alive:
            break
        for p in alive:
            p.stopped_by = sig.name
            with contextlib.suppress(ProcessLookupError, PermissionError):
                os.killpg(p.popen.pid, sig)
        deadline = time.monotonic() + STOP_GRACE_S
        while alive and time.monotonic() < deadline:
            for p in [p for p in alive if p.popen.poll() is not None]:
                p.stop_s = round(time.monotonic() - first, 2)
                alive.remove(p)
            time.sleep(0.05)
    for p in processes:
        with contextlib.suppress(subprocess.TimeoutExpired):
            p.popen.wait(timeout=1.0)
        # Children a node may have started live in its group: make sure they are gone.
        with contextlib.suppress(ProcessLookupError, PermissionError):
            os.killpg(p.popen.pid, signal.SIGKILL)


def run_mission(scenario: Scenario, drones: int, controller: str = 'decentralized',
                duration_s: float | None = None, seed: int | None = None,
                out_dir: Path = Path('out/mission'), domain_id: int | None = None,
                time_limit_s: float | None = None, executor: str | None = None,
                ground_station: GroundStationSpec | None = None,
                backend: str = 'sim', faults: list[Fault] = (),
                realtime_priority: int = REALTIME_PRIORITY) -> dict[str, Any]:
    """Run one mission and return its summary (the keys of ``firefleet simulate`` and more).

    ``realtime_priority`` (0: off): the SCHED_FIFO priority of the control path's nodes
    (``mission_config.CONTROL_PATH``) where the machine permits; the summary's ``realtime``
    says which got it.

    With ``ground_station``, a ground-station node records it (rerun, PNG maps).
    ``backend`` mavlink flies each drone through a bridge node and a PX4-like simulator.
    ``faults`` (``firefleet.faults``) are carried out on schedule; the summary's ``faults``
    says what each did. Raises FaultError (a ValueError) for a fault that does not fit.

    Raises MissionError when a node dies before the end or the mission overruns
    ``time_limit_s`` (default: ready timeout + 3 × duration + 30 s of wall time).
    """
    duration = float(duration_s or scenario.run.duration_s)
    out_dir = Path(out_dir)
    log_dir = out_dir / 'logs'
    log_dir.mkdir(parents=True, exist_ok=True)
    summary_path = out_dir / 'monitor_summary.json'
    started_flag = Path(str(summary_path.resolve()) + '.started')
    for stale in (summary_path, started_flag):
        stale.unlink(missing_ok=True)
    # Controllers' checkpoints are this mission's only: a restarted node resumes from them,
    # a new mission must not.
    shutil.rmtree(out_dir / 'state', ignore_errors=True)
    scenario = backend_scenario(scenario, backend)
    params_file = write_params_file(scenario, out_dir / 'params.yaml')
    domain = pick_domain_id() if domain_id is None else domain_id
    specs = mission_nodes(scenario, drones, controller, seed, duration,
                          str(summary_path.resolve()), executor, ground_station, backend,
                          MAVLINK_PORT_BASE + MAVLINK_PORTS_PER_DOMAIN * domain,
                          state_dir=str(out_dir / 'state'),
                          realtime_priority=realtime_priority)
    plan = None
    if faults:
        plan = FaultPlan(list(faults), specs, drones, controller, backend,
                         out_dir / 'fault_injector.json')
        specs = plan.specs
    env = _environment(domain)
    limit = time_limit_s or (READY_TIMEOUT_S + 3.0 * duration + 30.0)
    processes: list[Process] = []
    started = time.monotonic()
    failure = ''
    cpu_at_start: list[float | None] | None = None
    latest_cpu: dict[int, float] = {}      # last reading, kept after a process ends
    mission_started = None
    started_at_s: float | None = None          # the monitor's start stamp (its clock)
    retired: list[Process] = []                # processes a fault killed and replaced

    def restart(k: int) -> None:
        old = processes[k]
        retired.append(old)
        count = sum(p.spec.label == old.spec.label for p in retired)
        processes[k] = start(old.spec, params_file, log_dir, env,
                             f'{old.spec.label}.restart{count}.log')
        latest_cpu.pop(k, None)
        if cpu_at_start is not None:
            cpu_at_start[k] = None         # a new process: no CPU share over the mission

    try:
        for spec in specs:
            processes.append(start(spec, params_file, log_dir, env))
        monitor = processes[-1]
        while monitor.popen.poll() is None:
            for k, p in enumerate(processes):
                reading = p.cpu_s()
                if reading is not None:
                    latest_cpu[k] = reading
            if plan is not None and started_at_s is not None:
                plan.tick(time.time() - started_at_s, processes, restart)
            dead = [p for p in processes[:-1] if p.popen.poll() is not None
                    and not (plan is not None and plan.expected_down(p.spec.label))]
            if dead:
                p = dead[0]
                failure = (f'{p.spec.label} exited with status {p.popen.returncode} before '
                           f'the end of the mission; its log ({p.log}) ends:\n{p.tail()}')
                break
            if cpu_at_start is None and started_flag.exists():
                cpu_at_start = [p.cpu_s() for p in processes]
                mission_started = time.monotonic()
            if started_at_s is None and cpu_at_start is not None:
                # Read until it parses: a stamp lost here would leave the fault plan unrun.
                with contextlib.suppress(OSError, ValueError):
                    started_at_s = float(started_flag.read_text())
            if time.monotonic() - started > limit:
                failure = f'the mission overran its time limit of {limit:.0f} s'
                break
            time.sleep(0.1)
        if not failure and monitor.popen.returncode != 0:
            failure = (f'the mission monitor exited with status {monitor.popen.returncode}; '
                       f'its log ends:\n{monitor.tail()}')
    finally:
        cpu = [p.cpu_s() or latest_cpu.get(k) for k, p in enumerate(processes)]
        mission_wall = time.monotonic() - mission_started if mission_started else None
        scheduling = realtime_report(processes, realtime_priority)
        stop(processes + retired)
        shared_memory = clean_shared_memory()
        if plan is not None:
            plan.close()
    wall = time.monotonic() - started
    nodes = []
    for k, p in enumerate(processes):
        entry = {'node': p.spec.label, 'pid': p.popen.pid, 'exit_status': p.popen.returncode,
                 'log': str(p.log), 'stopped_by': p.stopped_by, 'stop_s': p.stop_s}
        crash = p.teardown_crash()
        if crash:
            entry['teardown_crash'] = crash
        if plan is not None and plan.expected_down(p.spec.label):
            entry['taken_down_by_fault'] = True
        before = cpu_at_start[k] if cpu_at_start else None
        if before is not None and cpu[k] is not None and mission_wall:
            # CPU while the mission ran (start-up imports excluded), as a share of one core.
            entry['cpu_share'] = (cpu[k] - before) / mission_wall
        nodes.append(entry)
    if failure:
        raise MissionError(failure)
    try:
        summary = json.loads(summary_path.read_text())
    except (OSError, ValueError) as exc:
        raise MissionError(f'the mission monitor wrote no summary ({summary_path}): {exc}')
    for p in retired:       # a fault's victim, before it was restarted
        nodes.append({'node': p.spec.label, 'pid': p.popen.pid,
                      'exit_status': p.popen.returncode, 'log': str(p.log),
                      'stopped_by': p.stopped_by, 'stop_s': p.stop_s,
                      'taken_down_by_fault': True})
    summary.update({'domain_id': domain, 'launcher_wall_time_s': wall, 'nodes': nodes,
                    'params_file': str(params_file), 'vehicle_backend': backend,
                    'shared_memory_cleaned': shared_memory,
                    'landing_reserve': scenario.energy.landing_reserve,
                    'realtime': scheduling})
    if plan is not None:
        summary['faults'] = plan.outcomes(summary)
    return summary
