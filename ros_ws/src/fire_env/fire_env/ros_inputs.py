"""A node's inputs, taken when its loop needs them rather than delivered one callback at a time.

The subscriptions live on a companion node that no executor spins, so a message never wakes
the process: each control step (or planner tick, or world tick) takes the newest samples of
its streams from DDS — what rclcpp's ``Subscription::take`` does for wait-set based control
loops. rclpy spends ~0.4 ms of CPU on each message it dispatches to a callback; a drone
hears ~4 messages per teammate per step, so dispatching them made the message handling, not
the control, what a team of 10 on one 2-core machine could not afford (docs/ros.md). The
control loop itself never waits on a message callback: there are none left to wait on.

Streams of the messages ``fire_env.wire`` reads (poses, velocities, tank levels, batteries)
are taken as serialized bytes and read there, 7–10 times cheaper than rclpy's building of
the message (docs/ros.md).

Each input keeps the last good value with the time it was first taken (at most one loop
period after it arrived) and its header stamp. A message that fails its check is logged
(throttled), counted and dropped: the last good value stands and ages, and the step treats an
input older than its timeout as missing.
"""

from __future__ import annotations

import collections
import dataclasses
from typing import Any, Callable

from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Path
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import BatteryState, PointCloud2
from std_msgs.msg import Bool, Float32

from fire_env import messages as msg
from fire_env import wire
from fire_env.grid import Grid
from fire_env.ros_node import FleetNode
from fire_env.sensing import ThermalScan

# Scans are fused, not replaced: keep every one that arrives between two steps.
SCAN_QOS = QoSProfile(history=HistoryPolicy.KEEP_LAST, depth=8,
                      reliability=ReliabilityPolicy.BEST_EFFORT,
                      durability=DurabilityPolicy.VOLATILE)


@dataclasses.dataclass(frozen=True)
class Stamped:
    """A decoded input: when it was taken (node clock), its header stamp, its value."""

    received_s: float
    stamp_s: float
    value: Any

    def fresh(self, now_s: float, timeout_s: float) -> bool:
        return now_s - self.received_s <= timeout_s


class Inputs:
    """Named inputs of ``node``, taken on demand (``get``, ``drain``)."""

    def __init__(self, node: FleetNode) -> None:
        self.node = node
        self.source: Node = node.companion('inputs')
        self.latest: dict[str, Stamped] = {}
        # key -> (subscription, decode, raw: taken as serialized bytes for fire_env.wire)
        self.streams: dict[str, tuple[Any, Callable, bool]] = {}
        # key -> (subscription, decode or None, raw), for topics whose every message counts
        self.queues: dict[str, tuple[Any, Callable | None, bool]] = {}
        self.rejected = collections.Counter()

    def now_s(self) -> float:
        return self.node.now_s()

    def _take_all(self, subscription, raw: bool = False) -> list[Any]:
        """Every message waiting in the subscription's history, oldest first (``raw``:
        serialized bytes, without building the Python message)."""
        out = []
        if not self.source.context.ok():      # shutting down: nothing more to take
            return out
        with subscription.handle:
            while True:
                taken = subscription.handle.take_message(subscription.msg_type, raw)
                if taken is None:
                    return out
                out.append(taken[0])

    def get(self, key: str, now_s: float, timeout_s: float | None = None) -> Stamped | None:
        """The newest good value of a stream, or None (never seen, or older than timeout)."""
        subscription, decode, raw = self.streams[key]
        for message in reversed(self._take_all(subscription, raw)):
            try:
                stamp, value = decode(message)
            except msg.MessageError as exc:
                self.reject(key, exc)
                continue
            self.latest[key] = Stamped(now_s, stamp, value)
            break
        item = self.latest.get(key)
        if item is None or (timeout_s is not None and not item.fresh(now_s, timeout_s)):
            return None
        return item

    def discard(self, key: str) -> int:
        """Drop what waits on a queued topic unread (a teammate's map while it is out of
        range must not be fused later); returns how many messages were dropped."""
        return len(self._take_all(self.queues[key][0], raw=True))

    def records(self, key: str, kind: type, topic: str, qos) -> None:
        """A topic whose every message matters (diagnostics): taken as bytes and read by
        ``fire_env.wire`` where it reads the type, else as rclpy builds it."""
        raw = wire.readable(kind)
        decode = (lambda b: wire.decode(b, kind)) if raw else None
        self.queues[key] = (self._subscribe(kind, topic, qos), decode, raw)

    def take(self, key: str) -> list[Any]:
        """Every message of a ``records`` topic since the last take, oldest first (bytes that
        do not decode are counted and logged as rejected, and left out)."""
        return self._decoded(key)

    def drain(self, key: str) -> list[ThermalScan]:
        """Every good scan that arrived on a cloud topic since the last drain."""
        return [scan for scans in self._decoded(key) for scan in scans]

    def _decoded(self, key: str) -> list[Any]:
        """What each message of a queued topic decodes to (the message itself without a
        decoder), oldest first; one that does not decode is rejected."""
        subscription, decode, raw = self.queues[key]
        out = []
        for message in self._take_all(subscription, raw):
            try:
                out.append(message if decode is None else decode(message))
            except msg.MessageError as exc:
                self.reject(key, exc)
        return out

    def reject(self, key: str, exc: Exception) -> None:
        """Count and log (throttled) a message of ``key`` that could not be used."""
        self.rejected[key] += 1
        self.node.get_logger().warning(f'{key}: ignored: {exc}', throttle_duration_sec=5.0)

    def _subscribe(self, kind: type, topic: str, qos):
        return self.source.create_subscription(kind, topic, _unused, qos)

    def subscribe(self, key: str, kind: type, topic: str, decode: Callable, qos) -> None:
        """A stream ``key`` on ``topic``; ``decode`` turns a message into (stamp, value)
        and raises ``MessageError`` for a bad one."""
        if wire.readable(kind):
            self.streams[key] = (self._subscribe(kind, topic, qos),
                                 lambda raw: decode(wire.decode(raw, kind)), True)
        else:
            self.streams[key] = (self._subscribe(kind, topic, qos), decode, False)

    # -- the topics of SPEC §4 -----------------------------------------------------------------

    def pose(self, key: str, topic: str, grid: Grid | None = None) -> None:
        """A pose: (x, y), z; with ``grid``, one outside the domain is refused (a true pose
        is always inside: the vehicles keep to it)."""
        def decode(m: PoseStamped):
            stamp, xy, z = msg.pose_position(m)
            if grid is not None and not grid.contains(*xy):
                raise msg.MessageError(f'{key}: ({xy[0]:.3g}, {xy[1]:.3g}) is outside the '
                                       f'domain')
            return stamp, (xy, z)
        self.subscribe(key, PoseStamped, topic, decode, msg.STREAM_QOS)

    def velocity(self, key: str, topic: str, vertical: bool = False,
                 max_speed_mps: float | None = None) -> None:
        """A velocity command: (u_x, u_y), or ((u_x, u_y), v_z) with ``vertical``; with
        ``max_speed_mps``, far faster ones are refused (``messages.twist_velocity``)."""
        def decode(m: TwistStamped):
            stamp, u, vz = msg.twist_velocity(m, key, max_speed_mps)
            return stamp, ((u, vz) if vertical else u)
        self.subscribe(key, TwistStamped, topic, decode, msg.STREAM_QOS)

    def water(self, key: str, topic: str) -> None:
        def decode(m: Float32):
            value = msg.fraction(m.data, 'water')
            if value > 1.0:
                raise msg.MessageError(f'water: {value} is above a full tank (1)')
            return self.now_s(), value
        self.subscribe(key, Float32, topic, decode, msg.STREAM_QOS)

    def rate(self, key: str, topic: str) -> None:
        """A flow rate (``flow_cmd``, ``spray``): finite and >= 0."""
        self.subscribe(key, Float32, topic,
                       lambda m: (self.now_s(), msg.fraction(m.data, key)), msg.STREAM_QOS)

    def flag(self, key: str, topic: str) -> None:
        """A std_msgs/Bool request (``land_cmd``), stamped on arrival."""
        self.subscribe(key, Bool, topic, lambda m: (self.now_s(), bool(m.data)),
                       msg.STREAM_QOS)

    def battery(self, key: str, topic: str) -> None:
        def decode(m: BatteryState):
            stamp, energy, docked, grounded = msg.battery_state(m)
            return stamp, (energy, docked, grounded)
        self.subscribe(key, BatteryState, topic, decode, msg.STREAM_QOS)

    def path(self, key: str, topic: str, grid: Grid | None = None) -> None:
        """A path to the charger (with ``grid``: every waypoint inside the domain)."""
        self.subscribe(key, Path, topic, lambda m: msg.path_waypoints(m, grid),
                       msg.LATCHED_QOS)

    def watch_drone(self, i: int, namespace: str, grid: Grid | None = None) -> None:
        """What a watcher of the team (monitor, ground station) reads of drone ``i``:
        ``pose{i}``, ``true_pose{i}``, ``battery{i}``, ``water{i}``, ``path{i}``."""
        self.pose(f'pose{i}', f'{namespace}/pose')
        self.pose(f'true_pose{i}', f'{namespace}/true_pose', grid)
        self.battery(f'battery{i}', f'{namespace}/battery')
        self.water(f'water{i}', f'{namespace}/water')
        self.path(f'path{i}', f'{namespace}/charge_path', grid)

    def unsafe(self, key: str, grid: Grid) -> None:
        self.subscribe(key, msg.OccupancyGrid, '/fire/unsafe_region',
                       lambda m: msg.grid_unsafe(m, grid), msg.LATCHED_QOS)

    def temperature(self, key: str, grid: Grid) -> None:
        self.subscribe(key, msg.Image, '/fire/temperature',
                       lambda m: msg.image_temperature(m, grid), msg.STREAM_QOS)

    def scans(self, key: str, topic: str, grid: Grid, certainty_decay_s: float | None) -> None:
        """A cloud topic whose every scan is kept (thermal, or a teammate's local_map), taken
        as bytes and read by ``fire_env.wire``."""
        self.queues[key] = (self._subscribe(PointCloud2, topic, SCAN_QOS),
                            lambda raw: msg.cloud_scans(wire.decode(raw, PointCloud2), grid,
                                                        certainty_decay_s, key), True)


def _unused(_message) -> None:
    """The companion node is never spun: its subscriptions are only taken from."""
