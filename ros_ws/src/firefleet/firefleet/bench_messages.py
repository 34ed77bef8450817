"""``firefleet bench messages``: what reading a taken stream message costs, both ways.

For each message type that ``fire_env.wire`` reads, the serialized bytes of a typical
message (built by ``fire_env.messages``, as the nodes publish it) are read ``count`` times by
rclpy's deserializer (the Python message a typed take builds: ``deserialize_message``) and by
``wire.decode``; the best of ``repeats`` rounds, per read. One process, no DDS: the bytes
are the same that a raw take hands over.
"""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float32

from fire_env import messages as msg
from fire_env import wire
from firefleet.bench import machine, machine_line

SAMPLES: tuple[Callable[[], Any], ...] = (
    lambda: msg.pose_message(12.35, 1.25, -0.5, 2.0),
    lambda: msg.twist_message(12.35, np.array([0.3, -0.1]), 0.0),
    lambda: msg.battery_message(12.35, 0.62, False, False),
    lambda: Float32(data=0.8),
)


def _best_us(read: Callable[[], Any], count: int, repeats: int) -> float:
    best = float('inf')
    for _ in range(repeats):
        started = time.perf_counter()
        for _ in range(count):
            read()
        best = min(best, time.perf_counter() - started)
    return best / count * 1e6


def bench_messages(count: int = 10_000, repeats: int = 3) -> dict[str, Any]:
    rows = []
    for make in SAMPLES:
        message = make()
        kind, raw = type(message), serialize_message(message)
        name = kind.__name__
        rclpy_us = _best_us(lambda: deserialize_message(raw, kind), count, repeats)
        wire_us = _best_us(lambda: wire.decode(raw, kind), count, repeats)
        rows.append({'message': name, 'bytes': len(raw), 'rclpy_us': rclpy_us,
                     'wire_us': wire_us, 'ratio': rclpy_us / wire_us})
    return {'count': count, 'repeats': repeats, 'rows': rows, 'machine': machine()}


def format_messages_table(result: dict[str, Any]) -> str:
    lines = [f'reading a taken message from its serialized bytes, best of {result["repeats"]} '
             f'rounds of {result["count"]} reads (one core)',
             f'{"message":>13} {"bytes":>6} {"rclpy us":>9} {"wire us":>8} {"ratio":>6}',
             machine_line(result)]
    for r in result['rows']:
        lines.insert(-1, f'{r["message"]:>13} {r["bytes"]:>6} {r["rclpy_us"]:>9.2f} '
                         f'{r["wire_us"]:>8.2f} {r["ratio"]:>6.1f}')
    return '\n'.join(lines)
