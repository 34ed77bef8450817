"""``firefleet bench bridge``: the MAVLink bridges under load, each its own process.

Starts ``bridges`` bridge nodes (``px4_bridge bridge_node``, as ``firefleet mission`` starts
nodes) and as many PX4-like simulators in this process, on loopback; publishes every drone's
``cmd_vel`` at ``rate_hz`` for ``duration_s``, each command's east velocity a sequence number
(×1e-4 m/s) so that the simulator can tell which command a setpoint carries; and prints

* the latency from publishing a cmd_vel to its SET_POSITION_TARGET_LOCAL_NED arriving at the
  simulator's socket (p50 / p95; one clock: both ends are in this process, the bridge is
  not), and the share of commands that never arrived;
* setpoints per second each simulator received (stream and forwarded commands);
* CPU per bridge process while it ran (share of one core).
"""

from __future__ import annotations

import select
import statistics
import threading
import time
from pathlib import Path
from typing import Any

import numpy as np
import rclpy
from geometry_msgs.msg import TwistStamped
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from fire_env import messages as msg
from firefleet.mission import _environment, start, stop
from firefleet.mission_config import NodeSpec, write_params_file
from firefleet.scenario import Scenario
from px4_bridge.mavlink_link import free_udp_ports
from px4_bridge.px4_sim import Px4Sim, Px4SimParams

# East velocity step that numbers the commands [m/s]: small, far inside every limit.
CODE_MPS = 1e-4
WARMUP_S = 3.0


class Autopilots:
    """The simulators, stepped by one thread that wakes on any socket (arrivals timed)."""

    def __init__(self, sims: list[Px4Sim]) -> None:
        self.sims = sims
        self.arrivals: list[list[tuple[float, float]]] = [[] for _ in sims]   # (t, east)
        self.stop = threading.Event()
        for i, sim in enumerate(sims):
            original = sim.handle

            def handle(m, now, i=i, original=original):
                if m.get_type() == 'SET_POSITION_TARGET_LOCAL_NED':
                    self.arrivals[i].append((time.monotonic(), float(m.vy)))   # NED y: east
                original(m, now)
            sim.handle = handle
        self.thread = threading.Thread(target=self._run, daemon=True)

    def _run(self) -> None:
        socks = {sim.link.sock: sim for sim in self.sims}
        next_tick = time.monotonic()
        while not self.stop.is_set():
            ready, _, _ = select.select(list(socks), [], [], 0.005)
            for sock in ready:
                socks[sock].step()
            if time.monotonic() >= next_tick:           # telemetry at 50 Hz for all
                next_tick += 0.02
                for sim in self.sims:
                    sim.step()


class Commander(Node):
    """Publishes every drone's numbered cmd_vel at ``rate_hz``."""

    def __init__(self, n: int, rate_hz: float) -> None:
        super().__init__('bench_commander')
        self.pubs = [self.create_publisher(TwistStamped, f'/uav{i + 1}/cmd_vel', msg.STREAM_QOS)
                     for i in range(n)]
        self.sent: list[dict[int, float]] = [{} for _ in range(n)]
        self.seq = 0
        self.measuring = False
        self.create_timer(1.0 / rate_hz, self._send)

    def _send(self) -> None:
        self.seq += 1
        now = self.get_clock().now().nanoseconds * 1e-9
        for i, pub in enumerate(self.pubs):
            sent = time.monotonic()
            pub.publish(msg.twist_message(now, np.array([self.seq * CODE_MPS, 0.0]), 0.0))
            if self.measuring:
                self.sent[i][self.seq] = sent


def bench_bridge(scenario: Scenario, bridges: int = 10, duration_s: float = 10.0,
                 rate_hz: float = 20.0, domain_id: int = 141,
                 out_dir: Path = Path('out/bench/bridge')) -> dict[str, Any]:
    ports = free_udp_ports(2 * bridges)
    sims = [Px4Sim(Px4SimParams(system_id=i + 1, port=ports[2 * i],
                                client_port=ports[2 * i + 1])) for i in range(bridges)]
    specs = [NodeSpec('px4_bridge', 'bridge_node', 'px4_bridge.bridge_node', 'bridge',
                      f'uav{i + 1}', {'drone': i + 1, 'team_size': bridges,
                                      'port': ports[2 * i + 1], 'bind_host': '127.0.0.1',
                                      'peer_host': '127.0.0.1', 'peer_port': ports[2 * i],
                                      'autostart': False})
             for i in range(bridges)]
    out_dir.mkdir(parents=True, exist_ok=True)
    params = write_params_file(scenario, out_dir / 'params.yaml')
    autopilots = Autopilots(sims)
    autopilots.thread.start()
    processes = [start(spec, params, out_dir, _environment(domain_id)) for spec in specs]
    rclpy.init(domain_id=domain_id)
    commander = Commander(bridges, rate_hz)
    executor = SingleThreadedExecutor()
    executor.add_node(commander)
    try:
        end = time.monotonic() + WARMUP_S
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
        for a in autopilots.arrivals:
            a.clear()
        cpu0 = [p.cpu_s() for p in processes]
        started = time.monotonic()
        commander.measuring = True
        while time.monotonic() - started < duration_s:
            executor.spin_once(timeout_sec=0.01)
        commander.measuring = False
        measured = time.monotonic() - started
        cpu1 = [p.cpu_s() for p in processes]
        end = time.monotonic() + 0.5                     # the last ones in flight
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
    finally:
        executor.remove_node(commander)
        commander.destroy_node()
        executor.shutdown()
        rclpy.try_shutdown()
        stop(processes)
        autopilots.stop.set()
        autopilots.thread.join(timeout=5)
        for sim in sims:
            sim.close()
    latencies, lost, sent_total, rates = [], 0, 0, []
    for i in range(bridges):
        first: dict[int, float] = {}
        for t, east in autopilots.arrivals[i]:
            first.setdefault(int(round(east / CODE_MPS)), t)
        for seq, t_sent in commander.sent[i].items():
            sent_total += 1
            if seq in first and first[seq] >= t_sent:
                latencies.append((first[seq] - t_sent) * 1e3)
            else:
                lost += 1
        in_window = [t for t, _ in autopilots.arrivals[i] if started <= t <= started + measured]
        rates.append(len(in_window) / measured)
    cpu = [(b - a) / measured for a, b in zip(cpu0, cpu1) if a is not None and b is not None]
    return {
        'bridges': bridges, 'duration_s': measured, 'cmd_rate_hz': rate_hz,
        'latency_ms_p50': float(np.percentile(latencies, 50)) if latencies else None,
        'latency_ms_p95': float(np.percentile(latencies, 95)) if latencies else None,
        'commands': sent_total, 'commands_lost': lost,
        'setpoint_rate_hz': rates,
        'cpu_share_per_bridge': cpu,
        'cpu_share_median': statistics.median(cpu) if cpu else None,
    }


def format_bridge_table(r: dict[str, Any]) -> str:
    rates = r['setpoint_rate_hz']
    return '\n'.join([
        f'bridge: {r["bridges"]} bridges (one process each), cmd_vel at '
        f'{r["cmd_rate_hz"]:.0f} Hz for {r["duration_s"]:.1f} s',
        f'  cmd_vel -> setpoint on the wire [ms]  p50 {r["latency_ms_p50"]:.2f}  p95 '
        f'{r["latency_ms_p95"]:.2f}  (target p95 <= 5); {r["commands_lost"]} of '
        f'{r["commands"]} commands never arrived',
        f'  setpoints per second per bridge     min {min(rates):.1f}  median '
        f'{statistics.median(rates):.1f}  max {max(rates):.1f}  (target >= 20)',
        f'  CPU per bridge [share of a core]    median {r["cpu_share_median"]:.3f}  max '
        f'{max(r["cpu_share_per_bridge"]):.3f}'])
