"""The latest good inputs of a controller node, each with the time it arrived.

Subscription callbacks only decode, check and store (a tuple swap, atomic under the GIL), so
the control callback, in its own callback group, reads a consistent snapshot without locks
and never waits on a message. A message that fails its check is logged (throttled) and
dropped: the last good value stands and ages, and the control step treats an input older
than its timeout as missing.
"""

from __future__ import annotations

import collections
import dataclasses
from typing import Any, Callable

import numpy as np
from geometry_msgs.msg import PoseStamped, TwistStamped
from nav_msgs.msg import Path
from rclpy.callback_groups import CallbackGroup
from rclpy.node import Node
from sensor_msgs.msg import BatteryState, PointCloud2
from std_msgs.msg import Float32

from fire_env import messages as msg
from fire_env.grid import Grid
from fire_env.sensing import ThermalScan


@dataclasses.dataclass(frozen=True)
class Stamped:
    """A decoded input: when it arrived (node clock), its header stamp, its value."""

    received_s: float
    stamp_s: float
    value: Any

    def fresh(self, now_s: float, timeout_s: float) -> bool:
        return now_s - self.received_s <= timeout_s


class Inputs:
    """Named latest inputs plus queues of scans, filled by subscriptions of one node."""

    def __init__(self, node: Node, group: CallbackGroup) -> None:
        self.node = node
        self.group = group
        self.latest: dict[str, Stamped] = {}
        self.queues: dict[str, collections.deque] = {}
        self.rejected = collections.Counter()

    def now_s(self) -> float:
        return self.node.get_clock().now().nanoseconds * 1e-9

    def get(self, key: str, now_s: float, timeout_s: float | None = None) -> Stamped | None:
        item = self.latest.get(key)
        if item is None or (timeout_s is not None and not item.fresh(now_s, timeout_s)):
            return None
        return item

    def _store(self, key: str, decode: Callable[[Any], tuple[float, Any]]) -> Callable:
        def callback(message: Any) -> None:
            try:
                stamp, value = decode(message)
            except msg.MessageError as exc:
                self._reject(key, exc)
                return
            self.latest[key] = Stamped(self.now_s(), stamp, value)
        return callback

    def _reject(self, key: str, exc: Exception) -> None:
        self.rejected[key] += 1
        self.node.get_logger().warning(f'{key}: ignored: {exc}', throttle_duration_sec=5.0)

    def subscribe(self, key: str, kind: type, topic: str, decode: Callable, qos) -> None:
        self.node.create_subscription(kind, topic, self._store(key, decode), qos,
                                      callback_group=self.group)

    # -- the topics of SPEC §4 -----------------------------------------------------------------

    def pose(self, key: str, topic: str) -> None:
        def decode(m: PoseStamped):
            stamp, xy, z = msg.pose_position(m)
            return stamp, (xy, z)
        self.subscribe(key, PoseStamped, topic, decode, msg.STREAM_QOS)

    def velocity(self, key: str, topic: str) -> None:
        def decode(m: TwistStamped):
            stamp, u, _ = msg.twist_velocity(m)
            return stamp, u
        self.subscribe(key, TwistStamped, topic, decode, msg.STREAM_QOS)

    def water(self, key: str, topic: str) -> None:
        def decode(m: Float32):
            value = msg.fraction(m.data, 'water')
            if value > 1.0:
                raise msg.MessageError(f'water: {value} is above a full tank (1)')
            return self.now_s(), value
        self.subscribe(key, Float32, topic, decode, msg.STREAM_QOS)

    def battery(self, key: str, topic: str) -> None:
        def decode(m: BatteryState):
            stamp, energy, docked = msg.battery_state(m)
            return stamp, (energy, docked)
        self.subscribe(key, BatteryState, topic, decode, msg.STREAM_QOS)

    def path(self, key: str, topic: str) -> None:
        self.subscribe(key, Path, topic, msg.path_waypoints, msg.LATCHED_QOS)

    def unsafe(self, key: str, grid: Grid) -> None:
        self.subscribe(key, msg.OccupancyGrid, '/fire/unsafe_region',
                       lambda m: msg.grid_unsafe(m, grid), msg.LATCHED_QOS)

    def temperature(self, key: str, grid: Grid) -> None:
        self.subscribe(key, msg.Image, '/fire/temperature',
                       lambda m: msg.image_temperature(m, grid), msg.STREAM_QOS)

    def scans(self, key: str, topic: str, grid: Grid, certainty_decay_s: float | None,
              depth: int = 8) -> None:
        """Queue every good scan of a cloud topic (thermal, or a teammate's local_map)."""
        queue = self.queues[key] = collections.deque(maxlen=depth)

        def callback(m: PointCloud2) -> None:
            try:
                queue.extend(msg.cloud_scans(m, grid, certainty_decay_s, key))
            except msg.MessageError as exc:
                self._reject(key, exc)
        self.node.create_subscription(PointCloud2, topic, callback, msg.STREAM_QOS,
                                      callback_group=self.group)

    def drain(self, key: str) -> list[ThermalScan]:
        queue = self.queues[key]
        out = []
        while queue:
            out.append(queue.popleft())
        return out


def position_of(item: Stamped | None) -> np.ndarray | None:
    return None if item is None else item.value[0]
