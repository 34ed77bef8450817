"""``firefleet bench bridge``: the MAVLink bridges under load, each its own process.

Starts ``bridges`` bridge nodes (``px4_bridge bridge_node``, as ``firefleet mission`` starts
nodes) and as many PX4-like simulators, in one niced process of their own, on loopback;
publishes every drone's ``cmd_vel`` at ``rate_hz``, each command's east velocity a sequence
number (×1e-4 m/s) so that the simulator can tell which command a setpoint carries: for
``duration_s`` with each drone at a phase of its own, then for ``duration_s`` with all in one
burst (``phase_cases``). It prints, for each of the two schedules,

* the latency from publishing a cmd_vel to the first SET_POSITION_TARGET_LOCAL_NED that
  carries it, or a newer command, arriving at the simulator's socket (p50 / p95), and how
  many commands only a newer one delivered, or nothing did. The arrival is the kernel's
  receive timestamp of the datagram (SO_TIMESTAMPNS), the publish time the wall clock just
  before ``publish``: one clock, the machine's. The time at which the niced simulators got
  to the setpoint is printed beside it: it adds their own waiting;
* setpoints per second each simulator received (stream and forwarded commands), and the
  longest gap between two;
* CPU per bridge process while it ran (share of one core).
"""

from __future__ import annotations

import contextlib
import math
import multiprocessing
import os
import select
import statistics
import time
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import TwistStamped
from rclpy.node import Node

from fire_env import messages as msg
from fire_env.ros_node import bounded_teardown
from firefleet.mission import _environment, realtime_report, realtime_text, start, stop
from firefleet.mission_config import (REALTIME_PRIORITY, NodeSpec, with_realtime,
                                      write_params_file)
from firefleet.scenario import Scenario
from px4_bridge.mavlink_link import free_udp_ports
from px4_bridge.px4_params import OFFBOARD_LOSS_TIMEOUT_S
from px4_bridge.px4_sim import Px4Sim, Px4SimParams

# East velocity step that numbers the commands [m/s]: small, far inside every limit.
CODE_MPS = 1e-4
# The measurement starts once every bridge has forwarded each command, the newest or the one
# before, for WARMUP_S; bridges still starting or discovering after WARMUP_LIMIT_S fail it.
WARMUP_S, WARMUP_LIMIT_S = 1.0, 60.0
# Niceness of the simulators' process (see run_autopilots).
SIMULATOR_NICE = 19
# Seed of the independent case's phases (phase_cases): the same schedule in every run.
PHASE_SEED = 0


class Autopilots:
    """The simulators, stepped by one loop that wakes on any socket. Each setpoint's arrival
    is recorded twice: the kernel's receive stamp, and when the loop handled it."""

    def __init__(self, sims: list[Px4Sim], latest) -> None:
        self.sims = sims
        # The newest command number each simulator got (an array shared with the
        # publisher's process).
        self.latest = latest
        # (kernel stamp, handled, east), wall clock [s]
        self.arrivals: list[list[tuple[float, float, float]]] = [[] for _ in sims]
        for i, sim in enumerate(sims):
            sim.link.stamp_arrivals()

            def receive(i=i, link=sim.link):
                # The simulator handles what this returns at once: "handled" is now.
                pairs, handled = link.receive_stamped(), time.time()
                for m, stamp in pairs:
                    if m.get_type() == 'SET_POSITION_TARGET_LOCAL_NED':
                        self.arrivals[i].append((stamp, handled, float(m.vy)))  # NED y: east
                        self.latest[i] = max(self.latest[i], int(round(m.vy / CODE_MPS)))
                return [m for m, _ in pairs]
            sim.link.receive = receive

    def run(self, stop) -> None:
        socks = {sim.link.sock: sim for sim in self.sims}
        next_tick = time.monotonic()
        while not stop.is_set():
            ready, _, _ = select.select(list(socks), [], [], 0.005)
            for sock in ready:
                socks[sock].step()
            if time.monotonic() >= next_tick:           # telemetry at 50 Hz for all
                next_tick += 0.02
                for sim in self.sims:
                    sim.step()


def run_autopilots(ports: list[int], ready, stop, results, latest) -> None:
    """The simulators' process: binds them, says so, runs until ``stop``, then sends back
    their arrivals.

    On a vehicle the autopilot has its own processor; here ten MAVLink vehicles in Python
    take most of a core beside the bridges. Their own process, niced, yields the cores to
    the bridges (a niced thread of the publisher's process would hold the interpreter lock
    while descheduled, and stall the publisher: one run here had a p95 of 315 ms); the
    arrival stamps are the kernel's, so the simulators' own waiting does not count.
    """
    with contextlib.suppress(OSError):
        os.nice(SIMULATOR_NICE)
    n = len(ports) // 2
    sims = [Px4Sim(Px4SimParams(system_id=i + 1, port=ports[2 * i],
                                client_port=ports[2 * i + 1])) for i in range(n)]
    autopilots = Autopilots(sims, latest)
    ready.set()
    try:
        autopilots.run(stop)
    finally:
        for sim in sims:
            sim.close()
        results.put(autopilots.arrivals)


class Commander(Node):
    """Publishes every drone's numbered cmd_vel at ``rate_hz``, drone i at its own phase
    (``phases_s[i]`` into each period); each drone's commands numbered from 1."""

    def __init__(self, n: int, rate_hz: float) -> None:
        super().__init__('bench_commander')
        self.pubs = [self.create_publisher(TwistStamped, f'/uav{i + 1}/cmd_vel', msg.STREAM_QOS)
                     for i in range(n)]
        self.period_s = 1.0 / rate_hz
        self.seq = [0] * n
        self.sent: list[dict[int, float]] | None = None   # while measuring: seq -> wall time
        self.due = [time.monotonic()] * n
        self.set_phases([0.0] * n)

    def set_phases(self, phases_s: list[float]) -> None:
        """From the next period on, drone i publishes ``phases_s[i]`` into each period."""
        base = max(self.due)
        self.due = [base + self.period_s + phase for phase in phases_s]

    def publish_until(self, t_end: float) -> None:
        """Publish every command that falls due before monotonic time ``t_end``."""
        while True:
            i = min(range(len(self.due)), key=self.due.__getitem__)
            if self.due[i] >= t_end:
                time.sleep(max(0.0, t_end - time.monotonic()))
                return
            time.sleep(max(0.0, self.due[i] - time.monotonic()))
            self.due[i] += self.period_s
            self.seq[i] += 1
            now = self.get_clock().now().nanoseconds * 1e-9
            sent = time.time()
            self.pubs[i].publish(msg.twist_message(now, np.array([self.seq[i] * CODE_MPS, 0.0]),
                                                   0.0))
            if self.sent is not None:
                self.sent[i][self.seq[i]] = sent


def phase_cases(bridges: int, rate_hz: float) -> dict[str, list[float]]:
    """The two schedules measured: each drone at a phase of its own, drawn once (seeded) as
    independent clocks give them (in a mission each controller steps on its own vehicle's
    pose), and every drone in the same instant, the worst case for the shared cores."""
    rng = np.random.default_rng(PHASE_SEED)
    return {'independent': sorted(rng.uniform(0.0, 1.0 / rate_hz, bridges).tolist()),
            'burst': [0.0] * bridges}


def bench_bridge(scenario: Scenario, bridges: int = 10, duration_s: float = 10.0,
                 rate_hz: float = 20.0, domain_id: int = 141,
                 out_dir: Path = Path('out/bench/bridge'),
                 realtime_priority: int = REALTIME_PRIORITY) -> dict[str, Any]:
    """Both phase cases (``phase_cases``), ``duration_s`` each, one after the other on the
    same bridges; the figures of each under ``cases``. The bridges run under SCHED_FIFO at
    ``realtime_priority`` where the machine permits (0: off), as in a mission."""
    ports = free_udp_ports(2 * bridges)
    spawn = multiprocessing.get_context('spawn')
    ready, stop_sims, results = spawn.Event(), spawn.Event(), spawn.Queue()
    latest = spawn.Array('l', bridges, lock=False)
    simulators = spawn.Process(target=run_autopilots,
                               args=(ports, ready, stop_sims, results, latest),
                               daemon=True, name='autopilots')
    simulators.start()
    if not ready.wait(60.0):
        simulators.kill()
        raise RuntimeError('the PX4-like simulators did not start within 60 s')
    specs = with_realtime([NodeSpec('px4_bridge', 'bridge_node', 'px4_bridge.bridge_node',
                                    'bridge', f'uav{i + 1}',
                                    {'drone': i + 1, 'team_size': bridges,
                                     'port': ports[2 * i + 1], 'bind_host': '127.0.0.1',
                                     'peer_host': '127.0.0.1', 'peer_port': ports[2 * i],
                                     'autostart': False})
                           for i in range(bridges)], realtime_priority)
    out_dir.mkdir(parents=True, exist_ok=True)
    params = write_params_file(scenario, out_dir / 'params.yaml')
    processes = [start(spec, params, out_dir, _environment(domain_id)) for spec in specs]
    rclpy.init(domain_id=domain_id)
    commander = Commander(bridges, rate_hz)
    windows: dict[str, tuple[list[dict[int, float]], float, float, list[float]]] = {}
    try:
        warm_since, limit = None, time.monotonic() + WARMUP_LIMIT_S
        while warm_since is None or time.monotonic() - warm_since < WARMUP_S:
            commander.publish_until(time.monotonic() + 0.01)
            behind = [i + 1 for i in range(bridges)
                      if commander.seq[i] == 0 or latest[i] < commander.seq[i] - 1]
            if behind:
                warm_since = None
            elif warm_since is None:
                warm_since = time.monotonic()
            if time.monotonic() > limit:
                raise RuntimeError(f'bridges {behind} did not forward the commands within '
                                   f'{WARMUP_LIMIT_S:.0f} s (logs in {out_dir})')
        for case, phases in phase_cases(bridges, rate_hz).items():
            commander.set_phases(phases)
            commander.publish_until(max(commander.due))    # the new schedule under way
            cpu0 = [p.cpu_s() for p in processes]
            commander.sent = [{} for _ in range(bridges)]
            started, started_wall = time.monotonic(), time.time()
            commander.publish_until(started + duration_s)
            sent, commander.sent = commander.sent, None
            measured = time.monotonic() - started
            cpu1 = [p.cpu_s() for p in processes]
            windows[case] = (sent, started_wall, measured,
                             [(b - a) / measured for a, b in zip(cpu0, cpu1)
                              if a is not None and b is not None])
        commander.publish_until(time.monotonic() + 0.5)     # the last ones in flight
        scheduling = realtime_report(processes, realtime_priority)
    finally:
        with bounded_teardown():
            commander.destroy_node()
            rclpy.try_shutdown()
        stop(processes)
        stop_sims.set()
        try:
            arrivals = results.get(timeout=30.0)
        finally:
            simulators.join(timeout=5.0)
            if simulators.is_alive():
                simulators.kill()
    return {'bridges': bridges, 'cmd_rate_hz': rate_hz, 'realtime': scheduling,
            'cases': {case: {'duration_s': measured, **case_figures(arrivals, sent, started_wall,
                                                                     measured, cpu)}
                      for case, (sent, started_wall, measured, cpu) in windows.items()}}


def case_figures(arrivals: list[list[tuple[float, float, float]]],
                 sent: list[dict[int, float]], started_wall: float, measured: float,
                 cpu: list[float]) -> dict[str, Any]:
    """Latency, losses, rates and gaps of one measurement window (wall clock)."""
    latencies, handled, lost, superseded, sent_total = [], [], 0, 0, 0
    rates, gaps = [], []
    for i, sent_i in enumerate(sent):
        # A command reaches the vehicle with the first setpoint that carries it or a newer one
        # (the bridge forwards the newest command: one that a newer one overtook in its
        # queue is delivered by that one, late, and counts so).
        delivered: dict[int, tuple[float, float]] = {}
        for stamp, took, east in sorted(arrivals[i]):
            seq = int(round(east / CODE_MPS))
            delivered.setdefault(seq, (stamp, took))
        newest: tuple[float, float] | None = None
        for seq in sorted(sent_i, reverse=True):
            if seq in delivered and (newest is None or delivered[seq][0] < newest[0]):
                newest = delivered[seq]
            sent_total += 1
            t_sent = sent_i[seq]
            if newest is None or newest[0] < t_sent:
                lost += 1
                continue
            latencies.append((newest[0] - t_sent) * 1e3)
            handled.append((newest[1] - t_sent) * 1e3)
            superseded += seq not in delivered
        in_window = sorted(t for t, _, _ in arrivals[i]
                           if started_wall <= t <= started_wall + measured)
        # Intervals per second between the first and the last setpoint of the window (a
        # count over the window would be off by one at its ends: 19.9 for a steady 20 Hz).
        span = in_window[-1] - in_window[0] if len(in_window) > 1 else 0.0
        rates.append((len(in_window) - 1) / span if span > 0 else 0.0)
        gaps.append(float(np.diff(in_window).max()) * 1e3 if len(in_window) > 1 else math.inf)
    return {
        'latency_ms_p50': float(np.percentile(latencies, 50)) if latencies else None,
        'latency_ms_p95': float(np.percentile(latencies, 95)) if latencies else None,
        'latency_ms_p99': float(np.percentile(latencies, 99)) if latencies else None,
        'latency_ms_max': float(max(latencies)) if latencies else None,
        'handled_ms_p50': float(np.percentile(handled, 50)) if handled else None,
        'handled_ms_p95': float(np.percentile(handled, 95)) if handled else None,
        'commands': sent_total, 'commands_lost': lost, 'commands_superseded': superseded,
        'setpoint_rate_hz': rates, 'longest_gap_ms': gaps,
        'cpu_share_per_bridge': cpu,
        'cpu_share_median': statistics.median(cpu) if cpu else None,
    }


CASE_TITLES = {
    'independent': 'each drone\'s commands at a phase of its own (independent clocks, as in a '
                   'mission)',
    'burst': 'every drone\'s command in the same instant (the worst case for the shared cores)',
}


def format_bridge_table(r: dict[str, Any]) -> str:
    lines = [f'bridge: {r["bridges"]} bridges (one process each), cmd_vel at '
             f'{r["cmd_rate_hz"]:.0f} Hz; real-time: {realtime_text(r["realtime"])}']
    for case, c in r['cases'].items():
        rates = c['setpoint_rate_hz']
        lines += [
            f'{CASE_TITLES[case]}, {c["duration_s"]:.1f} s',
            f'  cmd_vel -> setpoint on the wire [ms]  p50 {c["latency_ms_p50"]:.2f}  p95 '
            f'{c["latency_ms_p95"]:.2f}  p99 {c["latency_ms_p99"]:.2f}  max '
            f'{c["latency_ms_max"]:.1f}  (target p95 <= 5); of {c["commands"]} commands '
            f'{c["commands_superseded"]} delivered by a newer one, {c["commands_lost"]} never',
            f'  ... handled by the simulator [ms]   p50 {c["handled_ms_p50"]:.2f}  p95 '
            f'{c["handled_ms_p95"]:.2f}  (adds the harness\'s own waiting)',
            f'  setpoints per second per bridge     min {min(rates):.1f}  median '
            f'{statistics.median(rates):.1f}  max {max(rates):.1f}  (target >= 20)',
            f'  longest gap between setpoints [ms]  max {max(c["longest_gap_ms"]):.1f}  (PX4 '
            f'holds after COM_OF_LOSS_T, which the bridges set to '
            f'{1e3 * OFFBOARD_LOSS_TIMEOUT_S:.0f})',
            f'  CPU per bridge [share of a core]    median {c["cpu_share_median"]:.3f}  max '
            f'{max(c["cpu_share_per_bridge"]):.3f}']
    return '\n'.join(lines)
