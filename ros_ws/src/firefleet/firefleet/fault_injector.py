"""The fault injector node: loses, delays and corrupts a mission's messages on schedule.

Started by ``firefleet mission --fault ...`` (``firefleet.faults`` says what each fault
means). A dropped or delayed topic's publishers are remapped to ``/faults<topic>``; this node
takes those messages serialized (no decoding: it never slows a stream by reading it) and
republishes each on ``<topic>`` with the topic's own QoS — at once, later, or never, as the
faults active at that mission time say. Corrupt faults send well-typed bad messages
(``firefleet.corruption``) on the topics themselves, beside the good ones.

Mission time runs from the stamp of ``/mission/start``; before it every message passes.
Every ``REPORT_PERIOD_S`` and at exit the node writes what it did to ``report_path``
(per topic: passed, dropped, delayed, injected), so that a killed run keeps its count.

Parameters: the scenario's ``grid`` and ``run`` sections; ``faults`` (the specs),
``team_size``, ``controller``, ``backend``, ``ground_station``, ``seed``, ``report_path``.
"""

from __future__ import annotations

import collections
import heapq
import json
import math
from pathlib import Path

import numpy as np
from std_msgs.msg import Header

from fire_env import messages as msg
from fire_env.grid import GridParams
from fire_env.params import ParameterError
from fire_env.ros_node import (NODE_OPTIONS, FleetNode, read_param, read_sections,
                               read_seed, read_team_size, run_node)
from fire_env.run import RunParams
from firefleet.corruption import corrupt_message, message_type
from firefleet.faults import (INTERPOSED_KINDS, RAW_PREFIX, TOPIC_KINDS, FaultError,
                              check_faults, interposed_topics, mission_topics, parse_fault,
                              resolve_topics)

QOS = {'stream': msg.STREAM_QOS, 'latched': msg.LATCHED_QOS, 'record': msg.RECORD_QOS}
# How often delayed messages are released and corrupt ones sent [s]: the delay's resolution.
TICK_S = 0.005
REPORT_PERIOD_S = 1.0


class FaultInjector(FleetNode):
    """Drop, delay and corrupt the mission's topics on the faults' schedule."""

    def __init__(self, **kwargs) -> None:
        super().__init__('fault_injector', **NODE_OPTIONS, **kwargs)
        s = read_sections(self, {'grid': GridParams, 'run': RunParams})
        self.grid = s['grid'].grid()
        n = read_team_size(self)
        specs = read_param(self, 'faults', [''], list, lambda v: all(isinstance(x, str)
                                                                     for x in v),
                           'a list of fault specs')
        controller = read_param(self, 'controller', 'decentralized', str)
        backend = read_param(self, 'backend', 'sim', str)
        station = read_param(self, 'ground_station', False, bool)
        self.report_path = read_param(self, 'report_path', '', str)
        self.rng = np.random.default_rng(read_seed(self, s['run'].seed))
        self.topics = mission_topics(n, controller, backend, station)
        try:
            self.faults = [parse_fault(text) for text in specs if text]
            check_faults([f for f in self.faults if f.kind in TOPIC_KINDS],
                         [], self.topics, backend)
        except FaultError as exc:
            raise ParameterError(f'faults: {exc}') from exc
        self.started_s: float | None = None
        self.counts: dict[str, collections.Counter] = collections.defaultdict(
            collections.Counter)
        self.pending: list[tuple[float, int, str, bytes]] = []     # (due, seq, topic, data)
        self.sequence = 0
        self.pubs = {}
        self.by_topic = {}       # topic -> its drop and delay faults
        for name in interposed_topics(self.faults, self.topics):
            info = self.topics[name]
            kind, qos = message_type(info.type), QOS[info.qos]
            self.pubs[name] = self.create_publisher(kind, name, qos)
            self.create_subscription(kind, RAW_PREFIX + name,
                                     lambda data, name=name: self._relay(name, data), qos,
                                     raw=True)
            self.by_topic[name] = [f for f in self.faults if f.kind in INTERPOSED_KINDS
                                   and name in resolve_topics(f, self.topics)]
        # Corrupt faults: (fault, its topics, next send time, which kind next).
        self.corrupt = [[f, resolve_topics(f, self.topics), f.start_s, 0]
                        for f in self.faults if f.kind == 'corrupt']
        for _, names, _, _ in self.corrupt:
            for name in names:
                if name not in self.pubs:
                    info = self.topics[name]
                    self.pubs[name] = self.create_publisher(message_type(info.type), name,
                                                            QOS[info.qos])
        self.create_subscription(Header, '/mission/start', self._on_start, msg.LATCHED_QOS)
        self.create_timer(TICK_S, self._tick)
        self.create_timer(REPORT_PERIOD_S, self.write_report)

    def _on_start(self, m: Header) -> None:
        if self.started_s is None and m.frame_id == msg.FRAME:
            stamp = msg.seconds(m.stamp)
            if math.isfinite(stamp) and abs(stamp - self.now_s()) < 60.0:
                self.started_s = stamp

    def mission_time(self) -> float | None:
        return None if self.started_s is None else self.now_s() - self.started_s

    def _relay(self, name: str, data: bytes) -> None:
        t, count = self.mission_time(), self.counts[name]
        delay = 0.0
        if t is not None:
            for fault in self.by_topic[name]:
                if not fault.active(t):
                    continue
                if fault.kind == 'drop' and self.rng.random() < fault.option('p'):
                    count['dropped'] += 1
                    return
                if fault.kind == 'delay':
                    delay = max(delay, fault.option('s'))
        if delay > 0.0:
            count['delayed'] += 1
            self.sequence += 1
            heapq.heappush(self.pending, (self.now_s() + delay, self.sequence, name, data))
            return
        count['passed'] += 1
        self.pubs[name].publish(data)

    def _tick(self) -> None:
        now = self.now_s()
        while self.pending and self.pending[0][0] <= now:
            _, _, name, data = heapq.heappop(self.pending)
            self.pubs[name].publish(data)
        t = self.mission_time()
        if t is None:
            return
        for entry in self.corrupt:
            fault, names, due, turn = entry
            if not fault.active(t) or t < due:
                continue
            kinds = str(fault.option('kinds')).split('+')
            kind = kinds[turn % len(kinds)]
            for name in names:
                message = corrupt_message(self.topics[name].type, kind, now, self.grid, name)
                self.pubs[name].publish(message)
                self.counts[name][f'injected_{kind}'] += 1
            entry[2] = max(due + 1.0 / fault.option('hz'), t)
            entry[3] = turn + 1

    def report(self) -> dict:
        return {'faults': [f.to_dict() for f in self.faults],
                'topics': {name: dict(c) for name, c in sorted(self.counts.items())},
                'still_delayed': len(self.pending)}

    def write_report(self) -> None:
        if not self.report_path:
            return
        path = Path(self.report_path)
        tmp = path.with_suffix(path.suffix + '.part')
        tmp.write_text(json.dumps(self.report(), indent=1))
        tmp.replace(path)

    def close(self) -> None:
        self.write_report()


def main(args: list[str] | None = None) -> int:
    return run_node(FaultInjector, 'Fault injector of a mission: drops, delays and corrupts '
                    'its messages on schedule (firefleet mission --fault).', args)


if __name__ == '__main__':
    raise SystemExit(main())
