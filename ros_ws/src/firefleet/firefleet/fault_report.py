"""``firefleet faults``: the fault-injection suite, its checks, and docs/reliability.md.

Each ``Case`` is one short mission (``firefleet mission --fault ...``) and the checks that say
whether the stack came through it: nobody in A, no collision, no energy violation, no node
lost that the faults did not take down, plus the case's own (teammates drop a silent drone
within their neighbour timeout and take it back after its restart; the autopilot holds when
its link is cut and flies on when it returns; every corrupt message refused). The tests run
the cases the issue asks for (tests/test_faults.py); ``firefleet faults --report`` runs them
all and writes the table of docs/reliability.md from what the runs printed.
"""

from __future__ import annotations

import contextlib
import dataclasses
import json
import time
import warnings
from pathlib import Path
from typing import Any, Callable

from firefleet.faults import TOPIC_KINDS, Fault, parse_fault
from firefleet.mission_config import REALTIME_PRIORITY

# The controller's default neighbour timeout (controller_node) and what may come on top: a
# fire step of sampling, a control period, and a busy machine's delivery (1.09-1.15 s seen).
NEIGHBOUR_TIMEOUT_S = 1.0
SAMPLING_SLACK_S = 0.5
# A restarted Python node needs a few seconds to import and set up before it steps again.
REJOIN_WITHIN_S = 10.0


@dataclasses.dataclass(frozen=True)
class Case:
    """One fault scenario of the suite."""

    name: str
    what: str                                   # one line for the report
    faults: tuple[str, ...]
    drones: int = 2
    duration_s: float = 24.0
    backend: str = 'sim'
    record: bool = False                        # with the ground station recording
    checks: tuple[Callable[[dict, 'Case'], list[str]], ...] = ()

    def parsed(self) -> list[Fault]:
        return [parse_fault(text) for text in self.faults]

    def kills(self, node: str) -> bool:
        """Whether a fault of the case SIGKILLs ``node`` (which then closes nothing)."""
        return any(f.kind == 'kill' and f.target == node for f in self.parsed())


# -- checks: each returns what failed ('' list when it held) --------------------------------------

def safe(summary: dict, case: Case) -> list[str]:
    """Nobody in A, no collision, no energy violation."""
    failed = []
    for key in ('a_entries', 'collisions', 'energy_violations'):
        if summary.get(key, 0) != 0:
            failed.append(f'{key} = {summary.get(key)}')
    return failed


def completed(summary: dict, case: Case) -> list[str]:
    """The mission ran to its end and every node that no fault took down exited cleanly."""
    from firefleet.mission import stopped_cleanly

    failed = []
    if summary.get('interrupted') or summary.get('duration_s', 0.0) < case.duration_s - 1e-6:
        failed.append(f'ended at {summary.get("duration_s")} s of {case.duration_s:g}')
    for node in summary.get('nodes', []):
        if not node.get('taken_down_by_fault') and not stopped_cleanly(node):
            failed.append(f'{node["node"]} exited with {node.get("exit_status")}')
    return failed


def neighbours_drop_and_rejoin(summary: dict, case: Case) -> list[str]:
    failed = []
    for fault in summary.get('faults', []):
        if fault['kind'] not in ('kill', 'stop') or not fault['target'].endswith('_controller'):
            continue
        dropped, rejoined = fault.get('dropped_after_s', {}), fault.get('rejoined_after_s', {})
        if not dropped:
            failed.append(f'{fault["spec"]}: no teammate had it as a neighbour')
        limit = NEIGHBOUR_TIMEOUT_S + SAMPLING_SLACK_S
        for drone, after in dropped.items():
            if after is None or after > limit:
                failed.append(f'{drone} dropped it after {after} s (limit {limit:g} s)')
        if fault.get('end_s') is not None:
            for drone, after in rejoined.items():
                if after is None or after > REJOIN_WITHIN_S:
                    failed.append(f'{drone} took it back after {after} s '
                                  f'(limit {REJOIN_WITHIN_S:g} s)')
            if fault.get('steps_again_after_s') is None:
                failed.append(f'{fault["spec"]}: the restarted controller never stepped')
    return failed


def holds_and_rejoins(summary: dict, case: Case) -> list[str]:
    failed = []
    for fault in summary.get('faults', []):
        if fault['kind'] != 'cut':
            continue
        for key in ('hold_after_s', 'link_lost_reported_after_s', 'offboard_again_after_s'):
            if fault.get(key) is None:
                failed.append(f'{fault["spec"]}: {key} never happened')
    return failed


def corrupt_refused(summary: dict, case: Case) -> list[str]:
    """Every corrupt controller diagnostic refused by the monitor, and nothing else: a
    refusal more than the injector sent would be a real controller's bad report."""
    failed = []
    injected = {}
    for fault in summary.get('faults', []):
        if fault['kind'] == 'corrupt':
            injected = fault.get('per_topic', {})
            if not sum(v for k, v in fault.get('messages', {}).items()
                       if k.startswith('injected')):
                failed.append(f'{fault["spec"]}: nothing was injected')
    for i, refused in enumerate(summary.get('diagnostics_refused', [])):
        sent = sum(v for k, v in injected.get(f'/uav{i + 1}/diagnostics', {}).items()
                   if k.startswith('injected'))
        if refused != sent:
            failed.append(f'uav{i + 1}: {refused} diagnostics refused, {sent} corrupt ones sent')
    return failed


# Every case flies the paper's experiment with 2 drones for 24 s (long enough for the first
# return to the charger), and with a detection radius that makes the two neighbours
# throughout, so that every stream under test is in use. A case must start from a mission
# that holds, and the experiment's own second drone (R2, north-west of the fire) does not
# always come home: working the fire's west side, it had its corridor along the cage wall
# closed by the fire, or kept a stale path through A, and broke E_min in 3 of 20 batch runs
# (tuning seeds 1-20; a stranded drone in one) and in 1 of 14 lossy-network cases over DDS.
# The suite's second drone starts where R4 does (south-east of the fire), and no batch run
# of seeds 1-40 broke E_min (lowest battery 0.14). The failure itself is the controllers'
# open problem (docs/results.md, Energy), not a fault's.
SUITE_OVERRIDES = ('sensing.detection_radius_m=3.0', 'team.start_x_m=[-0.8,1.2]',
                   'team.start_y_m=[-1.4,-1.3]', 'team.start_energy=[0.3,0.65]')

CASES = (
    Case('baseline', 'no fault (the reference)', (), checks=(completed, safe)),
    Case('controller-crash', 'a controller killed mid-mission, restarted 8 s later',
         ('kill:uav2_controller@6-14',), checks=(completed, safe, neighbours_drop_and_rejoin)),
    Case('lossy-network', '30 % of every local_map and pose message lost',
         ('drop:local_map@2-24,p=0.3', 'drop:pose@2-24,p=0.3'), checks=(completed, safe)),
    Case('corrupt-everything', 'bad messages (NaN, sizes, frames, absurd values) on every '
         'topic, 5 per second each, ground station recording',
         ('corrupt:all@2-20,hz=5',), record=True, checks=(completed, safe, corrupt_refused)),
    Case('link-cut', 'a drone\'s MAVLink link cut for 5 s (PX4-like autopilot)',
         ('cut:uav1@6-11',), backend='mavlink',
         checks=(completed, safe, holds_and_rejoins)),
    Case('baseline-mavlink', 'no fault, MAVLink backend (the reference of link-cut)', (),
         backend='mavlink', checks=(completed, safe)),
    Case('slow-network', 'every pose delayed by 0.3 s', ('delay:pose@2-24,s=0.3',),
         checks=(completed, safe)),
    Case('planner-crash', 'a charger planner killed, restarted 6 s later',
         ('kill:uav1_charger_planner@5-11',), checks=(completed, safe)),
    Case('fire-node-stops', 'the fire node stopped at 10 s (no temperature, no unsafe '
         'region after it)', ('stop:fire_env@10',), duration_s=16.0,
         checks=(completed, safe)),
    Case('ground-station-crash', 'the ground station killed (SIGKILL) while recording',
         ('kill:ground_station@8',), record=True, checks=(completed, safe)),
    Case('bridge-crash', 'a MAVLink bridge node killed, restarted 6 s later',
         ('kill:uav1_bridge@6-12',), backend='mavlink', checks=(completed, safe)),
)
CASE_NAMES = tuple(c.name for c in CASES)


def case_named(name: str) -> Case:
    for case in CASES:
        if case.name == name:
            return case
    raise ValueError(f'no fault case {name!r} (cases: {", ".join(CASE_NAMES)})')


def run_case(case: Case, out_dir: Path, domain_id: int | None = None,
             scenario_name: str = 'experiment',
             realtime_priority: int = REALTIME_PRIORITY) -> dict[str, Any]:
    """Run one case; its summary with ``checks_failed`` (empty: it came through).
    ``realtime_priority``: the control path's SCHED_FIFO priority (0: off)."""
    from firefleet.mission import MissionError, run_mission
    from firefleet.mission_config import GroundStationSpec
    from firefleet.scenario import load_scenario

    out_dir = Path(out_dir)
    station = GroundStationSpec(recording_path=str(out_dir / 'mission.rrd')) \
        if case.record else None
    started = time.monotonic()
    try:
        summary = run_mission(load_scenario(scenario_name, list(SUITE_OVERRIDES)), case.drones,
                              duration_s=case.duration_s, out_dir=out_dir,
                              domain_id=domain_id, ground_station=station,
                              backend=case.backend, faults=case.parsed(),
                              realtime_priority=realtime_priority)
    except MissionError as exc:
        summary = {'mission_failed': str(exc)}
    summary['case'] = case.name
    summary['case_wall_s'] = time.monotonic() - started
    failed = [f'mission failed: {summary["mission_failed"]}'] if 'mission_failed' in summary \
        else [text for check in case.checks for text in check(summary, case)]
    if case.record and 'mission_failed' not in summary:
        state = summary['recording'] = recording_state(out_dir / 'mission.rrd')
        failed += recording_problems(state, must_close=not case.kills('ground_station'))
    summary['checks_failed'] = failed
    # The whole summary beside the case's logs, for a look afterwards.
    with contextlib.suppress(OSError, TypeError, ValueError):
        (out_dir / 'summary.json').write_text(json.dumps(summary, indent=1, default=str))
    return summary


def recording_state(path: Path) -> dict[str, Any]:
    """What a ground station's .rrd holds: ``{'path', 'chunks', 'closed'}``, or
    ``{'path', 'error'}`` when it cannot be read.

    ``closed``: the file ends with rerun's footer (its index of the file), which the recorder
    writes as it closes. A recorder killed by SIGKILL cannot write one; its file is still
    read whole, by a scan from the start (``stream``), which is what the check needs.
    """
    try:
        from rerun.chunk import RrdReader
        with warnings.catch_warnings():
            # rerun warns that a file without a footer is a legacy one: here that is the
            # finding ``closed: False``, not something to print. (By its text: rerun does
            # not export the warning's class.)
            warnings.filterwarnings('ignore', message='RRD file has no footer')
            reader = RrdReader(path)
        try:
            reader.store()          # the indexed read: only a file with its footer
            closed = True
        except RuntimeError:
            closed = False
        chunks = sum(1 for _ in reader.stream())
    except Exception as exc:      # any failure to read is the finding
        return {'path': str(path), 'error': str(exc)}
    return {'path': str(path), 'chunks': chunks, 'closed': closed}


def recording_problems(state: dict[str, Any], must_close: bool = True) -> list[str]:
    """What is wrong with a recording (``recording_state``): unreadable, empty, or, where
    its ground station was stopped rather than killed, not closed."""
    path = state['path']
    if 'error' in state:
        return [f'recording {path} unreadable: {state["error"]}']
    if not state['chunks']:
        return [f'recording {path} holds no data']
    if must_close and not state['closed']:
        return [f'recording {path} was not closed (no footer)']
    return []


def fault_outcome_text(fault: dict[str, Any]) -> str:
    """One line of what a fault did (the mission's printout, the report's table)."""
    kind = fault['kind']
    if kind in ('kill', 'stop') and 'dropped_after_s' in fault:
        dropped = ', '.join(f'{d} {_s(t)}' for d, t in fault['dropped_after_s'].items())
        text = f'dropped by {dropped or "nobody"}'
        if fault.get('end_s') is not None:
            back = ', '.join(f'{d} {_s(t)}' for d, t in fault['rejoined_after_s'].items())
            text += f'; stepping again {_s(fault.get("steps_again_after_s"))} after the ' \
                    f'restart, taken back by {back or "nobody"}'
        return text
    if kind == 'cut':
        kept = ', '.join(f'{d} {_s(t)}' for d, t in
                         fault.get('kept_where_last_seen_after_s', {}).items())
        return (f'Hold after {_s(fault.get("hold_after_s"))}, link loss reported after '
                f'{_s(fault.get("link_lost_reported_after_s"))}, OFFBOARD again '
                f'{_s(fault.get("offboard_again_after_s"))} after the link returned; kept '
                f'where last seen by {kept or "nobody"}')
    if kind in TOPIC_KINDS:
        counts = fault.get('messages', {})
        return ', '.join(f'{k} {v}' for k, v in sorted(counts.items())) or 'no messages'
    return '; '.join(e['what'] for e in fault.get('events', [])) or 'nothing happened'


def _s(value) -> str:
    return 'never' if value is None else f'{value:.2f} s'


def lost_text(summary: dict[str, Any]) -> str:
    """What a case's faults cost the mission: messages, control, observation."""
    parts = []
    for fault in summary.get('faults', []):
        kind = fault['kind']
        counts = fault.get('messages', {})
        if kind == 'drop':
            total = counts.get('dropped', 0) + counts.get('passed', 0)
            parts.append(f'{counts.get("dropped", 0)} of {total} {fault["target"]} messages')
        elif kind == 'delay':
            parts.append(f'{counts.get("delayed", 0)} {fault["target"]} messages late by '
                         f'{fault.get("s", 0):g} s')
        elif kind == 'corrupt':
            parts.append('nothing (every corrupt message refused, or ignored as out of the '
                         'domain)')
        elif kind == 'cut':
            relay = fault.get('relay', {})
            parts.append(f'{relay.get("dropped", 0)} MAVLink datagrams; '
                         f'{fault["end_s"] - fault["start_s"]:g} s without setpoints')
        elif kind in ('kill', 'stop'):
            if fault.get('end_s') is None:
                parts.append(f'{fault["target"]} from {fault["start_s"]:g} s on')
            else:
                again = fault.get('steps_again_after_s')
                down = fault['end_s'] - fault['start_s'] + (again or 0.0)
                parts.append(f'{fault["target"]} for {down:.1f} s')
    if summary.get('recording', {}).get('closed') is False:
        parts.append("the recording's footer (the file read by a scan)")
    if summary.get('fire_silent_steps'):
        parts.append(f'{summary["fire_silent_steps"] * summary.get("dt_s", 0.05):.1f} s of fire '
                     f'figures')
    return '; '.join(parts) or 'nothing'


def case_row(case: Case, summary: dict[str, Any]) -> dict[str, Any]:
    """The figures of one case, as the table and --json give them."""
    faults = summary.get('faults', [])
    return {'case': case.name, 'what': case.what, 'faults': list(case.faults),
            'backend': case.backend, 'drones': case.drones, 'duration_s': case.duration_s,
            'came_through': not summary.get('checks_failed'),
            'checks_failed': summary.get('checks_failed', []),
            'a_entries': summary.get('a_entries'), 'collisions': summary.get('collisions'),
            'energy_violations': summary.get('energy_violations'),
            'safety_violations': summary.get('safety_violations'),
            'min_battery': summary.get('min_battery'),
            'diagnostics_refused': summary.get('diagnostics_refused'),
            'controller_rate_hz': summary.get('dds', {}).get('controller_rate_hz'),
            'outcomes': [f'{f["spec"]}: {fault_outcome_text(f)}' for f in faults],
            'lost': lost_text(summary), 'wall_s': summary.get('case_wall_s')}


def run_suite(cases: list[Case], out_dir: Path, domain_base: int = 200,
              progress: Callable[[str], None] = print,
              realtime_priority: int = REALTIME_PRIORITY) -> list[dict[str, Any]]:
    rows = []
    for k, case in enumerate(cases):
        progress(f'[{k + 1}/{len(cases)}] {case.name}: {case.what}')
        summary = run_case(case, Path(out_dir) / case.name, domain_base + k,
                           realtime_priority=realtime_priority)
        row = case_row(case, summary)
        rows.append(row)
        verdict = 'came through' if row['came_through'] else \
            'FAILED: ' + '; '.join(row['checks_failed'])
        progress(f'    {verdict} ({row["wall_s"]:.0f} s)')
    return rows


def format_table(rows: list[dict[str, Any]]) -> str:
    """The suite as a Markdown table (docs/reliability.md)."""
    lines = ['| case | faults | came through | A entries / collisions | energy violations '
             '(min E) | h_s < 0 steps | what the stack did | what was lost |',
             '|---|---|---|---|---|---|---|---|']
    for r in rows:
        faults = '<br>'.join(f'`{f}`' for f in r['faults']) or '—'
        backend = f' ({r["backend"]})' if r['backend'] != 'sim' else ''
        verdict = 'yes' if r['came_through'] else 'NO: ' + '; '.join(r['checks_failed'])
        battery = r['min_battery']
        energy = f'{r["energy_violations"]} ({battery:.2f})' if isinstance(battery, float) \
            else str(r['energy_violations'])
        did = '<br>'.join(r['outcomes']) or '—'
        lines.append(f'| {r["case"]}{backend} | {faults} | {verdict} | {r["a_entries"]} / '
                     f'{r["collisions"]} | {energy} | {r["safety_violations"]} | {did} | '
                     f'{r["lost"]} |')
    return '\n'.join(lines)


REPORT_BEGIN, REPORT_END = '<!-- faults-report:begin -->', '<!-- faults-report:end -->'


def write_report(rows: list[dict[str, Any]], path: Path, header: str) -> None:
    """Replace the generated part of ``path`` (between the markers) with the table."""
    path = Path(path)
    empty = f'# Reliability\n\n{REPORT_BEGIN}\n{REPORT_END}\n'
    text = path.read_text() if path.exists() else empty
    if REPORT_BEGIN not in text or REPORT_END not in text:
        text = text.rstrip('\n') + f'\n\n{REPORT_BEGIN}\n{REPORT_END}\n'
    before, rest = text.split(REPORT_BEGIN, 1)
    _, after = rest.split(REPORT_END, 1)
    path.write_text(f'{before}{REPORT_BEGIN}\n{header}\n\n{format_table(rows)}\n'
                    f'{REPORT_END}{after}')
