"""Faults a mission can be put through (``firefleet mission --fault SPEC``): what, where, when.

A fault is written ``KIND:TARGET@START[-END][,KEY=VALUE...]``, times in seconds of mission
time (from ``/mission/start``):

=======  ======================  ==========================================================
kind     target                  what happens between START and END
=======  ======================  ==========================================================
kill     a node (uav2_controller) SIGKILL at START (a crash); restarted at END, if given
stop     a node (fire_env)        SIGINT at START (a clean stop); restarted at END, if given
drop     a topic                  each message lost with probability ``p`` (default 0.3)
delay    a topic                  each message held back ``s`` seconds (default 0.2)
corrupt  a topic, or ``all``      bad messages (``kinds``: nan+size+frame+absurd) sent
                                  ``hz`` times a second (default 10) beside the good ones
cut      a drone (uav1)           its MAVLink link carries nothing (``--backend mavlink``)
=======  ======================  ==========================================================

A topic is a drone's relative name (``pose``: every drone's ``/uavI/pose``), one drone's
absolute name (``/uav1/pose``) or a global topic (``/fire/temperature``). Dropped and delayed
topics pass through the fault injector (``firefleet.fault_injector``): their publishers are
remapped to ``/faults<topic>``, so every reader, the monitor included, sees the faulty
stream. Corrupt messages are sent on the topics themselves. This module imports no ROS.
"""

from __future__ import annotations

import dataclasses
import math
import re
from typing import Any

KINDS = ('kill', 'stop', 'drop', 'delay', 'corrupt', 'cut')
NODE_KINDS = ('kill', 'stop')
TOPIC_KINDS = ('drop', 'delay', 'corrupt')
# Topic faults carried out by routing the topic through the injector (corrupt adds to it).
INTERPOSED_KINDS = ('drop', 'delay')
CORRUPTIONS = ('nan', 'size', 'frame', 'absurd')
# Faulty streams are published here by the injector's upstream side (the original publisher,
# remapped): /faults/uav1/pose carries what /uav1/pose would have carried.
RAW_PREFIX = '/faults'
# The referee cannot be faulted: it is what says what the faults did.
UNFAULTABLE_NODES = ('mission_monitor',)

# Options of each kind: name -> (default, check, what the check wants).
_OPTIONS: dict[str, dict[str, tuple[Any, Any, str]]] = {
    'kill': {}, 'stop': {}, 'cut': {},
    'drop': {'p': (0.3, lambda v: 0.0 < v <= 1.0, 'a probability in (0, 1]')},
    'delay': {'s': (0.2, lambda v: 0.0 < v <= 10.0, 'seconds in (0, 10]')},
    'corrupt': {'hz': (10.0, lambda v: 0.0 < v <= 100.0, 'a rate in (0, 100] Hz'),
                'kinds': ('+'.join(CORRUPTIONS), None, '')},
}
_SPEC = re.compile(r'^(?P<kind>[a-z]+):(?P<target>[^@]+)@(?P<start>[^,-]+)'
                   r'(?:-(?P<end>[^,]+))?(?P<options>(?:,[^,]+)*)$')


class FaultError(ValueError):
    """A fault that cannot be parsed or does not fit the mission; the message says why."""


@dataclasses.dataclass(frozen=True)
class TopicInfo:
    """One topic of a mission: its ROS type, QoS (stream | latched | record), publishers."""

    name: str
    type: str                       # e.g. geometry_msgs/msg/PoseStamped
    qos: str
    publishers: tuple[str, ...]     # node labels (NodeSpec.label)


@dataclasses.dataclass(frozen=True)
class Fault:
    """One fault of a mission, validated at construction.

    Attributes
    ----------
    kind : one of ``KINDS``.
    target : node label (kill, stop), topic or ``all`` (drop, delay, corrupt), drone
        namespace ``uavI`` (cut).
    start_s, end_s : mission time it begins [s], ends (kill, stop: restarts) [s]; end_s
        is None for a fault that lasts to the end (kill, stop: no restart).
    options : the kind's options (``p``, ``s``, ``hz``, ``kinds``), defaults filled in.
    """

    kind: str
    target: str
    start_s: float
    end_s: float | None = None
    options: tuple[tuple[str, Any], ...] = ()

    def __post_init__(self) -> None:
        if self.kind not in KINDS:
            raise FaultError(f'fault kind {self.kind!r} is not one of {", ".join(KINDS)}')
        if not (math.isfinite(self.start_s) and self.start_s >= 0.0):
            raise FaultError(f'{self.kind}: start must be a time >= 0 s, got {self.start_s}')
        if self.end_s is not None and not (math.isfinite(self.end_s)
                                           and self.end_s > self.start_s):
            raise FaultError(f'{self.kind}: end ({self.end_s}) must come after start '
                             f'({self.start_s})')
        if self.kind == 'cut' and self.end_s is None:
            raise FaultError('cut: give when the link returns (cut:uavI@START-END)')
        if self.kind == 'corrupt':
            kinds = str(self.option('kinds')).split('+')
            bad = [k for k in kinds if k not in CORRUPTIONS]
            if bad or not kinds:
                raise FaultError(f'corrupt: kinds {"+".join(bad)!r} not among '
                                 f'{"+".join(CORRUPTIONS)}')

    def option(self, name: str) -> Any:
        return dict(self.options)[name]

    def active(self, t_s: float) -> bool:
        """Whether a window fault (drop, delay, corrupt, cut) acts at mission time ``t_s``."""
        return t_s >= self.start_s and (self.end_s is None or t_s < self.end_s)

    @property
    def spec(self) -> str:
        """The fault written as it is parsed."""
        when = f'{self.start_s:g}' + (f'-{self.end_s:g}' if self.end_s is not None else '')
        options = ''.join(f',{k}={v:g}' if isinstance(v, float) else f',{k}={v}'
                          for k, v in self.options)
        return f'{self.kind}:{self.target}@{when}{options}'

    def to_dict(self) -> dict[str, Any]:
        return {'spec': self.spec, 'kind': self.kind, 'target': self.target,
                'start_s': self.start_s, 'end_s': self.end_s, **dict(self.options)}


def parse_fault(text: str) -> Fault:
    """A fault from its ``KIND:TARGET@START[-END][,KEY=VALUE...]`` form."""
    match = _SPEC.match(text.strip())
    if not match:
        raise FaultError(f'fault {text!r}: expected KIND:TARGET@START[-END][,KEY=VALUE...], '
                         f'e.g. kill:uav2_controller@10-20 or drop:pose@5-25,p=0.3')
    kind = match['kind']
    if kind not in KINDS:
        raise FaultError(f'fault {text!r}: kind {kind!r} is not one of {", ".join(KINDS)}')
    start, end = _seconds(match['start'], text), None
    if match['end'] is not None:
        end = _seconds(match['end'], text)
    known = _OPTIONS[kind]
    given: dict[str, Any] = {}
    for item in filter(None, match['options'].split(',')):
        key, sep, value = item.partition('=')
        if not sep or key not in known:
            allowed = ', '.join(known) or 'none'
            raise FaultError(f'fault {text!r}: option {item!r} not understood (options of '
                             f'{kind}: {allowed})')
        default, check, need = known[key]
        if isinstance(default, float):
            try:
                number = float(value)
            except ValueError:
                number = math.nan
            if not (math.isfinite(number) and check(number)):
                raise FaultError(f'fault {text!r}: {key} must be {need}, got {value!r}')
            given[key] = number
        else:
            given[key] = value
    options = tuple((k, given.get(k, default)) for k, (default, _, _) in known.items())
    return Fault(kind, match['target'].strip(), start, end, options)


def _seconds(value: str, text: str) -> float:
    try:
        seconds = float(value.rstrip('s'))
    except ValueError:
        raise FaultError(f'fault {text!r}: {value!r} is not a time in seconds') from None
    if not math.isfinite(seconds) or seconds < 0.0:
        raise FaultError(f'fault {text!r}: times must be >= 0 s, got {value!r}')
    return seconds


# -- the mission's topics ----------------------------------------------------------------------

POSE, TWIST = 'geometry_msgs/msg/PoseStamped', 'geometry_msgs/msg/TwistStamped'
FLOAT, CLOUD = 'std_msgs/msg/Float32', 'sensor_msgs/msg/PointCloud2'
BATTERY, PATH = 'sensor_msgs/msg/BatteryState', 'nav_msgs/msg/Path'
IMAGE, OCCUPANCY = 'sensor_msgs/msg/Image', 'nav_msgs/msg/OccupancyGrid'
DIAGNOSTICS, HEADER = 'diagnostic_msgs/msg/DiagnosticArray', 'std_msgs/msg/Header'
BOOL = 'std_msgs/msg/Bool'


def mission_topics(n: int, controller: str = 'decentralized', backend: str = 'sim',
                   ground_station: bool = False) -> dict[str, TopicInfo]:
    """Every topic of an ``n``-drone mission (SPEC §4, docs/ros.md), by name."""
    topics: dict[str, TopicInfo] = {}

    def add(name: str, kind: str, qos: str, *publishers: str) -> None:
        topics[name] = TopicInfo(name, kind, qos, publishers)

    decentralized = controller == 'decentralized'
    for i in range(1, n + 1):
        ns = f'uav{i}'
        vehicle = f'{ns}_vehicle' if backend == 'sim' else f'{ns}_bridge'
        world = {'sim': f'{ns}_vehicle', 'mavlink': f'{ns}_px4', 'px4': f'{ns}_bridge'}[backend]
        command = f'{ns}_controller' if decentralized else 'team_controller'
        add(f'/{ns}/pose', POSE, 'stream', vehicle)
        add(f'/{ns}/battery', BATTERY, 'stream', vehicle)
        add(f'/{ns}/water', FLOAT, 'stream', vehicle)
        add(f'/{ns}/true_pose', POSE, 'stream', world)
        add(f'/{ns}/spray', FLOAT, 'stream', world)
        planner = f'{ns}_charger_planner'
        add(f'/{ns}/cmd_vel', TWIST, 'stream', command)
        add(f'/{ns}/flow_cmd', FLOAT, 'stream', command)
        add(f'/{ns}/land_cmd', BOOL, 'stream', command)
        # The planner flies the drone home when its controller falls silent (fallback pilot).
        add(f'/{ns}/fallback_cmd_vel', TWIST, 'stream', planner)
        add(f'/{ns}/thermal', CLOUD, 'stream', 'fire_env')
        add(f'/{ns}/charge_path', PATH, 'latched', planner)
        add(f'/{ns}/planner_diagnostics', DIAGNOSTICS, 'record', planner)
        diagnostics = [command] + {'sim': [], 'mavlink': [f'{ns}_bridge', f'{ns}_px4'],
                                   'px4': [f'{ns}_bridge']}[backend]
        add(f'/{ns}/diagnostics', DIAGNOSTICS, 'record', *diagnostics)
        if decentralized:
            add(f'/{ns}/local_map', CLOUD, 'stream', f'{ns}_controller')
    add('/fire/temperature', IMAGE, 'stream', 'fire_env')
    add('/fire/unsafe_region', OCCUPANCY, 'latched', 'fire_env')
    add('/fire/diagnostics', DIAGNOSTICS, 'record', 'fire_env')
    add('/mission/start', HEADER, 'latched', 'mission_monitor')
    if ground_station:
        add('/ground_station/ready', HEADER, 'latched', 'ground_station')
    return topics


def resolve_topics(fault: Fault, topics: dict[str, TopicInfo]) -> list[str]:
    """The topics a drop, delay or corrupt fault acts on (``all``: every one, for corrupt)."""
    target = fault.target
    if target == 'all':
        if fault.kind != 'corrupt':
            raise FaultError(f'{fault.spec}: only corrupt takes the target all')
        return list(topics)
    if target.startswith('/'):
        names = [target] if target in topics else []
    else:
        names = [name for name in topics if re.fullmatch(rf'/uav\d+/{re.escape(target)}', name)]
    if not names:
        known = sorted({name.split('/')[-1] for name in topics if name.startswith('/uav')})
        raise FaultError(f'{fault.spec}: no topic {target!r} in this mission (a drone\'s '
                         f'{", ".join(known)}; or an absolute name like /uav1/pose or '
                         f'/fire/temperature)')
    if fault.kind in INTERPOSED_KINDS:
        for name in names:
            if 'mission_monitor' in topics[name].publishers:
                raise FaultError(f'{fault.spec}: {name} comes from the mission monitor, '
                                 f'which is not faulted')
    return names


def check_faults(faults: list[Fault], node_labels: list[str], topics: dict[str, TopicInfo],
                 backend: str) -> None:
    """Refuse, by name, faults that do not fit the mission (unknown node, topic, drone)."""
    for fault in faults:
        if fault.kind in NODE_KINDS:
            if fault.target in UNFAULTABLE_NODES:
                raise FaultError(f'{fault.spec}: the mission monitor is the referee of the '
                                 f'run and cannot be {fault.kind}ed')
            if fault.target not in node_labels:
                raise FaultError(f'{fault.spec}: no node {fault.target!r} in this mission '
                                 f'(nodes: {", ".join(node_labels)})')
        elif fault.kind == 'cut':
            if backend != 'mavlink':
                raise FaultError(f'{fault.spec}: a MAVLink link exists only with '
                                 f'--backend mavlink')
            if f'{fault.target}_bridge' not in node_labels:
                raise FaultError(f'{fault.spec}: no drone {fault.target!r} (uav1 ... uavN)')
        else:
            resolve_topics(fault, topics)
    windows: dict[str, list[Fault]] = {}
    for fault in faults:
        if fault.kind in NODE_KINDS:
            windows.setdefault(fault.target, []).append(fault)
    for label, group in windows.items():
        group.sort(key=lambda f: f.start_s)
        for a, b in zip(group, group[1:]):
            if a.end_s is None or b.start_s < a.end_s:
                raise FaultError(f'{a.spec} and {b.spec}: {label} is already down then')


def interposed_topics(faults: list[Fault], topics: dict[str, TopicInfo]) -> list[str]:
    """Topics that pass through the injector (dropped or delayed at some time)."""
    names: list[str] = []
    for fault in faults:
        if fault.kind in INTERPOSED_KINDS:
            names += [n for n in resolve_topics(fault, topics) if n not in names]
    return names


def publisher_remaps(faults: list[Fault], topics: dict[str, TopicInfo]) -> dict[str, list[str]]:
    """Per node label, the remap rules that send its faulty topics to the injector."""
    remaps: dict[str, list[str]] = {}
    for name in interposed_topics(faults, topics):
        for label in topics[name].publishers:
            remaps.setdefault(label, []).append(f'{name}:={RAW_PREFIX}{name}')
    return remaps
