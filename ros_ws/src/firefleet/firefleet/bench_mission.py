"""``firefleet bench mission``: the ROS 2 stack under load, every node its own process.

Runs ``firefleet mission`` (default: 10 drones, decentralized, 20 s of the paper's scenario)
and prints, from that one run:

* each controller's achieved rate (steps per second of mission time; the scenario asks for
  1 / run.dt_s, 20 Hz);
* p50 / p95 latency from a pose message's stamp to the command computed from it (as each
  controller reports it in its diagnostics);
* CPU per node while the mission ran (share of one core; start-up excluded), by kind;
* DDS payload bytes per second by topic while the mission ran, as received by one
  listener: a tap node in a process of its own with raw subscriptions (serialized CDR, no
  decoding) to the world's topics and to drone 1's; a drone's topics are scaled by the team
  size (every drone publishes the same streams), which keeps the tap's own load off the
  figures. The tap's process sends its counts and ends without a DDS teardown: destroyed
  in the launcher's process as the mission's nodes left, the tap hung it (Fast DDS 2.14's
  deadlock in deleting a DataWriter, eProsima/Fast-DDS#6502; docs/reliability.md).
"""

from __future__ import annotations

import collections
import multiprocessing
import os
import statistics
import time
from pathlib import Path
from typing import Any

import rclpy
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import OccupancyGrid, Path as PathMsg
from rclpy.executors import SingleThreadedExecutor
from sensor_msgs.msg import BatteryState, Image, PointCloud2
from std_msgs.msg import Float32, Header

from fire_env import messages as msg
from fire_env.ros_node import FleetNode
from firefleet.mission import realtime_text, run_mission
from firefleet.mission_config import REALTIME_PRIORITY, GroundStationSpec
from firefleet.scenario import Scenario

DRONE_TOPICS = {'pose': PoseStamped, 'true_pose': PoseStamped, 'cmd_vel': TwistStamped,
                'flow_cmd': Float32, 'water': Float32, 'spray': Float32,
                'battery': BatteryState, 'thermal': PointCloud2, 'local_map': PointCloud2,
                'charge_path': PathMsg, 'diagnostics': DiagnosticArray}
WORLD_TOPICS = {'/fire/temperature': Image, '/fire/unsafe_region': OccupancyGrid,
                '/fire/diagnostics': DiagnosticArray}


class Tap(FleetNode):
    """Counts the serialized bytes of every message of the mission's topics."""

    def __init__(self) -> None:
        super().__init__('bench_tap')
        self.bytes = collections.Counter()
        self.count = collections.Counter()
        topics = {f'/uav1/{name}': (name, kind) for name, kind in DRONE_TOPICS.items()}
        topics.update({topic: (topic, kind) for topic, kind in WORLD_TOPICS.items()})
        self.started_s: float | None = None       # counting starts with the mission
        self.create_subscription(Header, '/mission/start', self._on_start, msg.LATCHED_QOS)
        for topic, (label, kind) in topics.items():
            qos = (msg.LATCHED_QOS if label in ('charge_path', '/fire/unsafe_region')
                   else msg.STREAM_QOS)
            self.create_subscription(kind, topic, lambda data, key=label: self._count(key, data),
                                     qos, raw=True)

    def _on_start(self, _: Header) -> None:
        if self.started_s is None:
            self.started_s = time.monotonic()

    def _count(self, key: str, data: bytes) -> None:
        if self.started_s is None:
            return
        self.bytes[key] += len(data)
        self.count[key] += 1


# How long the tap's process may take to subscribe, and to send its counts at the end [s].
TAP_READY_S, TAP_RESULT_S = 60.0, 10.0


def _run_tap(domain_id: int, stop, results) -> None:
    """The tap's process: count until ``stop``, send (bytes, count) on ``results``, end."""
    rclpy.init(domain_id=domain_id)
    tap = Tap()
    executor = SingleThreadedExecutor()
    executor.add_node(tap)
    results.send('ready')
    while not stop.is_set():
        executor.spin_once(timeout_sec=0.05)
    results.send((dict(tap.bytes), dict(tap.count)))
    results.close()
    os._exit(0)            # no DDS teardown (see the module's docstring): nothing is left


def bench_mission(scenario: Scenario, drones: int = 10, duration_s: float = 20.0,
                  controller: str = 'decentralized', out_dir: Path = Path('out/bench/mission'),
                  domain_id: int = 140, executor: str | None = None,
                  record: bool = False, realtime_priority: int = REALTIME_PRIORITY
                  ) -> dict[str, Any]:
    """``record``: with the ground-station node recording the mission to a .rrd file;
    ``realtime_priority``: the control path's SCHED_FIFO priority (0: off)."""
    station = (GroundStationSpec(recording_path=str(Path(out_dir) / 'mission.rrd'))
               if record else None)
    spawn = multiprocessing.get_context('spawn')
    stop = spawn.Event()
    results, sender = spawn.Pipe(duplex=False)
    tap = spawn.Process(target=_run_tap, args=(domain_id, stop, sender), daemon=True,
                        name='bench-tap')
    tap.start()
    try:
        if not results.poll(TAP_READY_S) or results.recv() != 'ready':
            raise RuntimeError(f'the bench tap did not start within {TAP_READY_S:.0f} s')
        summary = run_mission(scenario, drones, controller, duration_s, out_dir=out_dir,
                              domain_id=domain_id, executor=executor,
                              ground_station=station, realtime_priority=realtime_priority)
        # The mission's wall time as the monitor saw it (the tap counted from its start).
        tapped_s = summary['dds']['wall_time_s']
        stop.set()
        if not results.poll(TAP_RESULT_S):
            raise RuntimeError(f'the bench tap sent no counts within {TAP_RESULT_S:.0f} s')
        tapped_bytes, tapped_count = results.recv()
    finally:
        stop.set()
        tap.join(TAP_RESULT_S)
        if tap.is_alive():
            tap.kill()
            tap.join()
    dds = summary['dds']
    mission_s = dds['wall_time_s']
    cpu = collections.defaultdict(list)
    for node in summary['nodes']:
        if node.get('cpu_share') is not None:
            cpu[node['node'].split('_', 1)[-1] if node['node'].startswith('uav')
                else node['node']].append(node['cpu_share'])
    per_s = {k: v / tapped_s * (drones if k in DRONE_TOPICS else 1)
             for k, v in tapped_bytes.items()}
    messages = sum(c * (drones if k in DRONE_TOPICS else 1) for k, c in tapped_count.items())
    return {
        'scenario': scenario.run.name, 'drones': drones, 'controller': controller,
        'executor': executor or 'each node\'s default', 'recording': record,
        'duration_s': summary['duration_s'], 'mission_wall_s': mission_s,
        'target_rate_hz': 1.0 / scenario.run.dt_s,
        'controller_rate_hz': dds['controller_rate_hz'],
        'latency_ms_p50': dds['latency_ms_median'], 'latency_ms_p95': dds['latency_ms_p95'],
        'controller_ms_median': summary['controller_ms_median'],
        # The step's own tail beside the latency's: on a busy machine both stretch, waiting
        # for a core (docs/benchmarks.md).
        'controller_ms_p95': summary['controller_ms_p95'],
        'cpu_share_by_node': {k: {'nodes': len(v), 'median': statistics.median(v),
                                  'max': max(v), 'total': sum(v)} for k, v in cpu.items()},
        'cpu_share_total': sum(sum(v) for v in cpu.values()),
        # Bytes over the whole run (start-up included) per second of the launcher's run.
        'dds_bytes_per_s': dict(sorted(per_s.items())),
        'dds_bytes_per_s_total': sum(per_s.values()),
        'dds_messages_published_per_s': messages / tapped_s,
        'infeasible_share': summary['infeasible_steps']['share'],
        'realtime': summary['realtime'],
        'cores': _cores(),
    }


def _cores() -> int:
    return len(os.sched_getaffinity(0))


def format_mission_table(r: dict[str, Any]) -> str:
    rates = r['controller_rate_hz']
    lines = [f'mission: {r["drones"]} drones, {r["controller"]}, {r["duration_s"]:.1f} s of '
             f'{r["scenario"]} in {r["mission_wall_s"]:.1f} s, {r["cores"]} cores, executor: '
             f'{r["executor"]}' + (', recorded by the ground station' if r.get('recording')
                                   else ''),
             f'  controller rate [Hz]   min {min(rates):.1f}  median '
             f'{statistics.median(rates):.1f}  max {max(rates):.1f}  '
             f'(target {r["target_rate_hz"]:.0f})',
             f'  pose -> command [ms]   p50 {r["latency_ms_p50"]:.2f}  p95 '
             f'{r["latency_ms_p95"]:.2f}',
             f'  controller step [ms]   median {r["controller_ms_median"]:.2f}  p95 '
             f'{r["controller_ms_p95"]:.2f}',
             f'  real-time              {realtime_text(r["realtime"])}',
             f'  CPU [share of a core]  total {r["cpu_share_total"]:.2f}']
    for kind, c in sorted(r['cpu_share_by_node'].items()):
        lines.append(f'    {kind:<20} {c["nodes"]:>2} × median {c["median"]:.3f}, max '
                     f'{c["max"]:.3f}')
    lines.append(f'  DDS [kB/s]             total {r["dds_bytes_per_s_total"] / 1e3:.1f} '
                 f'({r["dds_messages_published_per_s"]:.0f} messages published/s)')
    for topic, b in sorted(r['dds_bytes_per_s'].items(), key=lambda kv: -kv[1]):
        lines.append(f'    {topic:<20} {b / 1e3:8.2f}')
    return '\n'.join(lines)
