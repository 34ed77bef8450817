"""``firefleet bench messages``: what reading a taken stream message costs, both ways.

For each message type that ``fire_env.wire`` reads, the serialized bytes of a typical
message (built by ``fire_env.messages``, as the nodes publish it) are read ``count`` times by
rclpy's deserializer (the Python message a typed take builds: ``deserialize_message``) and by
``wire.decode``; the best of ``repeats`` rounds, per read. One process, no DDS: the bytes
are the same that a raw take hands over. The grids are the paper's 40 × 40 (the unsafe
region, the temperature field). The clouds are a thermal image of the paper's
detection radius and a local map shared after four such images (the controller's default
share period at 20 Hz), each also read to the end, to the scans a map fuses
(``messages.cloud_scans``).
"""

from __future__ import annotations

import time
from typing import Any, Callable

import numpy as np
from rclpy.serialization import deserialize_message, serialize_message
from std_msgs.msg import Float32

from fire_env import messages as msg
from fire_env import wire
from fire_env.grid import Grid
from fire_env.sensing import scan_disc
from firefleet.bench import machine, machine_line
from uav_density_controller.local_map import merge_own_scans

# The paper's grid, detection radius and certainty decay; a drone flying at 0.5 m/s, 20 Hz.
GRID = Grid.square(4.0, 0.1)
DETECTION_M, DECAY_S, SHARE_EVERY = 1.1, 10.0, 4


def _field():
    return 300.0 + np.arange(GRID.nx * GRID.ny, dtype=float).reshape(GRID.shape) % 500.0


def _unsafe():
    weight = np.zeros(GRID.shape)
    weight[10:20, 12:25] = 1.0
    return weight


def _controller_diagnostics():
    """A controller's status of one step, with the figures a step of ``step_figures`` has."""
    from uav_density_controller.controller_node import step_figures
    from uav_density_controller.controllers import hover
    values = step_figures(hover('no fire in view'), returning=False, step=1234,
                          neighbour_ids=[2, 3], silent_ids=[], lost_ids=[], latency_ms=4.2,
                          step_ms=1.8)
    return msg.diagnostics_message(12.35, 'uav1/controller', 0, 'ok', values)


def _images(count: int) -> list:
    field = _field()
    return [scan_disc(GRID, field, 0.5 + 0.025 * k, -0.4, DETECTION_M, 10.0 + 0.05 * k)
            for k in range(count)]


def _local_map():
    images = _images(SHARE_EVERY)
    now = images[-1].stamp_s
    rows, cols, temperature, certainty = merge_own_scans(images, now, DECAY_S)
    return msg.make_cloud(now, {'x': GRID.x_centres[cols], 'y': GRID.y_centres[rows],
                                'temperature': temperature, 'certainty': certainty})


# (row name, message, the certainty decay its scans are read with: 0 for an image, which
# carries none; None for a message that is no cloud)
SAMPLES: tuple[tuple[str, Callable[[], Any], float | None], ...] = (
    ('PoseStamped', lambda: msg.pose_message(12.35, 1.25, -0.5, 2.0), None),
    ('TwistStamped', lambda: msg.twist_message(12.35, np.array([0.3, -0.1]), 0.0), None),
    ('BatteryState', lambda: msg.battery_message(12.35, 0.62, False, False), None),
    ('Float32', lambda: Float32(data=0.8), None),
    ('OccupancyGrid', lambda: msg.unsafe_grid(GRID, _unsafe(), 12.35), None),
    ('Image', lambda: msg.temperature_image(GRID, _field(), 12.35), None),
    ('DiagnosticArray', _controller_diagnostics, None),
    ('thermal image', lambda: msg.scan_cloud(GRID, _images(1)[0]), 0.0),
    ('local_map', _local_map, DECAY_S),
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
    rows, scans = [], []
    for name, make, decay_s in SAMPLES:
        message = make()
        kind, raw = type(message), serialize_message(message)
        rclpy_us = _best_us(lambda: deserialize_message(raw, kind), count, repeats)
        wire_us = _best_us(lambda: wire.decode(raw, kind), count, repeats)
        rows.append({'message': name, 'type': kind.__name__, 'bytes': len(raw),
                     'rclpy_us': rclpy_us, 'wire_us': wire_us, 'ratio': rclpy_us / wire_us})
        if decay_s is None:
            continue
        rclpy_us = _best_us(lambda: msg.cloud_scans(deserialize_message(raw, kind), GRID,
                                                    decay_s), count // 10, repeats)
        wire_us = _best_us(lambda: msg.cloud_scans(wire.decode(raw, kind), GRID, decay_s),
                           count // 10, repeats)
        scans.append({'cloud': name, 'points': message.width,
                      'scans': len(msg.cloud_scans(message, GRID, decay_s)),
                      'rclpy_us': rclpy_us, 'wire_us': wire_us, 'ratio': rclpy_us / wire_us})
    return {'count': count, 'repeats': repeats, 'rows': rows, 'scans': scans,
            'machine': machine()}


def format_messages_table(result: dict[str, Any]) -> str:
    lines = [f'reading a taken message from its serialized bytes, best of {result["repeats"]} '
             f'rounds of {result["count"]} reads (one core)',
             f'{"message":>13} {"bytes":>6} {"rclpy us":>9} {"wire us":>8} {"ratio":>6}',
             machine_line(result)]
    for r in result['rows']:
        lines.insert(-1, f'{r["message"]:>13} {r["bytes"]:>6} {r["rclpy_us"]:>9.2f} '
                         f'{r["wire_us"]:>8.2f} {r["ratio"]:>6.1f}')
    lines.insert(-1, f'a cloud read to the scans it fuses (messages.cloud_scans), best of '
                     f'{result["repeats"]} rounds of {result["count"] // 10}')
    lines.insert(-1, f'{"cloud":>13} {"points":>6} {"scans":>5} {"rclpy us":>9} '
                     f'{"wire us":>8} {"ratio":>6}')
    for r in result['scans']:
        lines.insert(-1, f'{r["cloud"]:>13} {r["points"]:>6} {r["scans"]:>5} '
                         f'{r["rclpy_us"]:>9.2f} {r["wire_us"]:>8.2f} {r["ratio"]:>6.1f}')
    return '\n'.join(lines)
