"""Carrying out a mission's faults in the launcher, and reading back what they did.

``FaultPlan`` turns the parsed faults (``firefleet.faults``) into changes of the mission's
nodes before they start: remap rules that route dropped or delayed topics through the fault
injector node (added before the monitor), and a ``LinkRelay`` in front of each drone whose
MAVLink link will be cut. While the mission runs, ``tick`` kills, stops and restarts nodes
and cuts and restores links at their mission times; ``outcomes`` reads the monitor's summary
to say, per fault, what the mission did (when teammates dropped a silent drone and took it
back, when a vehicle fell back to Hold and flew on again).
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import os
import signal
from pathlib import Path
from typing import Any, Callable

from firefleet.faults import (NODE_KINDS, TOPIC_KINDS, Fault, FaultError, check_faults,
                              mission_topics, publisher_remaps, resolve_topics)
from firefleet.link_relay import LinkRelay
from firefleet.mission_config import NodeSpec

# Nodes that are the simulated world itself: killed, the drone (or the fire) is gone; a
# restart would put it back at its start, which no real failure does.
WORLD_EXECUTABLES = ('sim_vehicle', 'px4_sim_node', 'fire_node')
# A stopped node (SIGINT) that has not exited after this long is killed.
STOP_GRACE_S = 5.0


@dataclasses.dataclass
class Event:
    """Something the launcher did for a fault, at mission time ``t_s``."""

    t_s: float
    what: str


@dataclasses.dataclass
class Scheduled:
    fault: Fault
    events: list[Event] = dataclasses.field(default_factory=list)
    begun: bool = False
    ended: bool = False


class FaultPlan:
    """The faults of one mission, applied to its node list and carried out while it runs."""

    def __init__(self, faults: list[Fault], specs: list[NodeSpec], n: int, controller: str,
                 backend: str, report_path: Path) -> None:
        labels = [s.label for s in specs]
        station = 'ground_station' in labels
        self.topics = mission_topics(n, controller, backend, station)
        check_faults(faults, labels, self.topics, backend)
        by_label = {s.label: s for s in specs}
        for fault in faults:
            if fault.kind in NODE_KINDS and fault.end_s is not None \
                    and by_label[fault.target].executable in WORLD_EXECUTABLES:
                raise FaultError(f'{fault.spec}: {fault.target} is the simulated world (a '
                                 f'vehicle or the fire); it can be {fault.kind}ed, not '
                                 f'restarted')
        self.faults = [Scheduled(f) for f in faults]
        self.report_path = report_path
        self.relays: dict[str, LinkRelay] = {}
        self.down: set[str] = set()              # labels a fault has taken down
        self.stopping: dict[str, float] = {}     # label -> mission time of its SIGINT
        self.specs = self._apply(specs, n, controller, backend, station)

    def _apply(self, specs: list[NodeSpec], n: int, controller: str, backend: str,
               station: bool) -> list[NodeSpec]:
        remaps = publisher_remaps([s.fault for s in self.faults], self.topics)
        out = [dataclasses.replace(s, remaps=s.remaps + tuple(remaps.get(s.label, ())))
               for s in specs]
        for drone in sorted({s.fault.target for s in self.faults if s.fault.kind == 'cut'}):
            px4 = next(k for k, s in enumerate(out) if s.label == f'{drone}_px4')
            bridge = next(k for k, s in enumerate(out) if s.label == f'{drone}_bridge')
            relay = LinkRelay(('127.0.0.1', out[bridge].parameters['port']),
                              ('127.0.0.1', out[px4].parameters['port']))
            self.relays[drone] = relay
            out[px4] = dataclasses.replace(out[px4], parameters={
                **out[px4].parameters, 'client_port': relay.port})
            out[bridge] = dataclasses.replace(out[bridge], parameters={
                **out[bridge].parameters, 'peer_port': relay.port})
        if any(s.fault.kind in TOPIC_KINDS for s in self.faults):
            seed = next((s.parameters['seed'] for s in out if 'seed' in s.parameters), 0)
            injector = NodeSpec('firefleet', 'fault_injector', 'firefleet.fault_injector',
                                'fault_injector', '',
                                {'faults': [s.fault.spec for s in self.faults],
                                 'team_size': n, 'controller': controller,
                                 'backend': backend, 'ground_station': station,
                                 'seed': seed, 'report_path': str(self.report_path.resolve())})
            out.insert(len(out) - 1, injector)       # the monitor stays last
        return out

    # -- while the mission runs ------------------------------------------------------------------

    def tick(self, t_s: float, processes: list, restart: Callable[[int], None]) -> None:
        """Carry out what is due at mission time ``t_s``; ``restart(k)`` starts
        ``processes[k]``'s node again."""
        labels = [p.spec.label for p in processes]
        for label, since in list(self.stopping.items()):
            p = processes[labels.index(label)]
            if p.popen.poll() is not None:
                del self.stopping[label]
            elif t_s - since > STOP_GRACE_S:
                _signal(p, signal.SIGKILL)
                del self.stopping[label]
        for item in self.faults:
            f = item.fault
            if not item.begun and t_s >= f.start_s:
                item.begun = True
                process = processes[labels.index(f.target)] if f.kind in NODE_KINDS else None
                item.events.append(Event(t_s, self._begin(f, process, t_s)))
            if item.begun and not item.ended and f.end_s is not None and t_s >= f.end_s:
                k = labels.index(f.target) if f.kind in NODE_KINDS else -1
                if k >= 0 and processes[k].popen.poll() is None:
                    continue                  # a stopped node still exiting: restart after
                item.ended = True
                item.events.append(Event(t_s, self._end(f, k, processes, restart)))

    def _begin(self, f: Fault, process, t_s: float) -> str:
        """Start fault ``f`` at mission time ``t_s`` (``process``: its node's, for kill and
        stop); what was done."""
        if f.kind in NODE_KINDS:
            self.down.add(f.target)
            sig = signal.SIGKILL if f.kind == 'kill' else signal.SIGINT
            if f.kind == 'stop':
                self.stopping[f.target] = t_s     # killed if not gone in STOP_GRACE_S
            _signal(process, sig)
            return f'{sig.name} to {f.target} (pid {process.popen.pid})'
        if f.kind == 'cut':
            self.relays[f.target].cut = True
            return f'{f.target} MAVLink link cut'
        return f'{f.kind} begins (fault injector)'

    def _end(self, f: Fault, k: int, processes: list, restart: Callable[[int], None]) -> str:
        """End fault ``f``: restart its node (``processes[k]``) or restore its link."""
        if f.kind in NODE_KINDS:
            restart(k)
            self.down.discard(f.target)
            return f'{f.target} restarted (pid {processes[k].popen.pid})'
        if f.kind == 'cut':
            self.relays[f.target].cut = False
            return f'{f.target} MAVLink link restored'
        return f'{f.kind} ends'

    def expected_down(self, label: str) -> bool:
        return label in self.down

    def close(self) -> None:
        for relay in self.relays.values():
            relay.close()

    # -- afterwards ------------------------------------------------------------------------------

    def outcomes(self, summary: dict[str, Any]) -> list[dict[str, Any]]:
        """Per fault: its spec, what the launcher did, and what the mission did about it."""
        injected = _read_json(self.report_path).get('topics', {})
        out = []
        for item in self.faults:
            f = item.fault
            entry = {**f.to_dict(), 'events': [dataclasses.asdict(e) for e in item.events]}
            if f.kind in NODE_KINDS and f.target.endswith('_controller') \
                    and f.target.startswith('uav'):
                entry.update(neighbour_outcome(summary, f))
            elif f.kind == 'cut':
                entry.update(link_outcome(summary, f))
                entry['relay'] = dict(self.relays[f.target].counts)
            elif f.kind in TOPIC_KINDS:
                names = resolve_topics(f, self.topics)
                totals: dict[str, int] = {}
                for name in names:
                    for key, value in injected.get(name, {}).items():
                        totals[key] = totals.get(key, 0) + value
                entry['messages'] = totals
                entry['per_topic'] = {name: injected.get(name, {}) for name in names}
            out.append(entry)
        return out


def _signal(process, sig: int) -> None:
    with contextlib.suppress(ProcessLookupError, PermissionError):
        os.killpg(process.popen.pid, sig)


def _read_json(path: Path) -> dict:
    try:
        return json.loads(Path(path).read_text())
    except (OSError, ValueError):
        return {}


def _was_neighbour(times: list, sets: list, i: int, k: int, t0: float) -> bool:
    """Whether drone index ``i`` counted drone number ``k`` as a neighbour in any of the
    last 20 samples before ``t0``."""
    before = [k in s[i] for t, s in zip(times, sets) if t < t0]
    return any(before[-20:])


def neighbour_outcome(summary: dict[str, Any], fault: Fault) -> dict[str, Any]:
    """When each teammate stopped counting the silent drone as a cooperating neighbour,
    and when it took it back, from the monitor's per-step neighbour sets."""
    series = summary.get('series', {})
    times, sets = series.get('time_s', []), series.get('neighbours', [])
    k = int(fault.target[3:].split('_')[0])
    t0, t1 = fault.start_s, fault.end_s
    dropped: dict[str, float | None] = {}
    rejoined: dict[str, float | None] = {}
    for i in range(len(sets[0]) if sets else 0):
        if i + 1 == k:
            continue
        name = f'uav{i + 1}'
        if not _was_neighbour(times, sets, i, k, t0):
            continue                       # not a neighbour when it went silent
        after = [(t, k in s[i]) for t, s in zip(times, sets) if t >= t0]
        gone = next((t for t, has in after if not has), None)
        dropped[name] = None if gone is None else round(gone - t0, 3)
        if t1 is not None:
            back = next((t for t, has in after if t >= t1 and has), None)
            rejoined[name] = None if back is None else round(back - t1, 3)
    steps = series.get('controller_steps', [])
    resumed = None
    if t1 is not None and steps:
        at = [(t, s[k - 1]) for t, s in zip(times, steps)]
        base = next((n for t, n in at if t >= t1), None)
        resumed = next((round(t - t1, 3) for t, n in at if t >= t1 and base is not None
                        and n > base), None)
    return {'dropped_after_s': dropped, 'rejoined_after_s': rejoined,
            'steps_again_after_s': resumed}


def link_outcome(summary: dict[str, Any], fault: Fault) -> dict[str, Any]:
    """When the cut drone's autopilot fell back to Hold and its bridge said the link was lost,
    when it was flying OFFBOARD again after the link returned, and when each teammate that
    had it as a neighbour began to keep it where it was last seen (its pose stopped)."""
    series = summary.get('series', {})
    times, states = series.get('time_s', []), series.get('vehicle', [])
    k = int(fault.target[3:]) - 1
    t0, t1 = fault.start_s, fault.end_s
    kept: dict[str, float | None] = {}
    sets, kept_sets = series.get('neighbours', []), series.get('lost', [])
    for i in range(len(sets[0]) if sets else 0):
        if i == k:
            continue
        if not _was_neighbour(times, sets, i, k + 1, t0):
            continue                       # not a neighbour when the link was cut
        first = next((t for t, s in zip(times, kept_sets) if t >= t0 and k + 1 in s[i]),
                     None)
        kept[f'uav{i + 1}'] = None if first is None else round(first - t0, 3)
    rows = [(t, s[k]) for t, s in zip(times, states) if s and s[k]]
    hold = next((t for t, s in rows if t >= t0 and s.get('mode') == 'AUTO.LOITER'), None)
    lost = next((t for t, s in rows if t >= t0 and s.get('link_up') is False), None)
    back = next((t for t, s in rows if t >= t1 and s.get('link_up')
                 and s.get('phase') == 'offboard' and s.get('mode') == 'OFFBOARD'), None)
    return {'hold_after_s': None if hold is None else round(hold - t0, 3),
            'link_lost_reported_after_s': None if lost is None else round(lost - t0, 3),
            'offboard_again_after_s': None if back is None else round(back - t1, 3),
            'kept_where_last_seen_after_s': kept}
