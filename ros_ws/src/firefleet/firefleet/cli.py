"""``firefleet``: the one command-line entry point (scenario, simulate, bench, ...).

Every subcommand that prints figures also takes ``--json [PATH]`` and writes the same figures
there as JSON (``-`` or no PATH: standard output instead of the table).
"""

from __future__ import annotations

import argparse
import json
import math
import sys
import time
from pathlib import Path
from typing import Any, Sequence

import numpy as np

from fire_env.params import ParameterError
from firefleet import bench, study
from firefleet.fault_report import fault_outcome_text
from fire_env.realtime import PRIORITY_MAX, check_priority
from firefleet.mission_config import BACKENDS, EXECUTORS, REALTIME_PRIORITY
from firefleet.scenario import DEFAULT_SCENARIO, dump_scenario, load_scenario
from firefleet.simulate import CONTROLLERS, simulate
from uav_density_controller.params import QP_SOLVERS


def _write_json(target: str, payload: Any) -> None:
    text = json.dumps(payload, indent=2, allow_nan=False)
    if target == '-':
        print(text)
        return
    path = Path(target)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(text + '\n')


def _add_json(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--json', nargs='?', const='-', metavar='PATH',
                        help='write the figures as JSON to PATH (standard output if omitted)')


def _add_scenario(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--scenario', default=DEFAULT_SCENARIO, metavar='NAME|PATH',
                        help=f'shipped scenario name or YAML file (default: {DEFAULT_SCENARIO})')
    parser.add_argument('--set', action='append', default=[], metavar='SECTION.KEY=VALUE',
                        dest='overrides',
                        help='override one scenario parameter (repeatable), e.g. grid.cell_m=0.05')


def _add_run(parser: argparse.ArgumentParser) -> None:
    """What a simulated run and a mission both take: team, seed, length, plot, JSON."""
    parser.add_argument('--drones', type=_positive_int, metavar='N',
                        help='team size (default: the scenario\'s team.size)')
    parser.add_argument('--seed', type=_non_negative_int, metavar='S',
                        help='noise seed (default: the scenario\'s run.seed)')
    parser.add_argument('--duration', type=_positive_float, metavar='S',
                        help='simulated time (default: the scenario\'s run.duration_s)')
    parser.add_argument('--plot', metavar='PNG',
                        help='write the run\'s plot to PNG (fire area; with a team also '
                             'batteries, tanks and safety)')
    _add_json(parser)


def _add_pictures(parser: argparse.ArgumentParser) -> None:
    """What a simulated run and a mission both record for viewing (ground_station)."""
    parser.add_argument('--record', metavar='RRD',
                        help='write a rerun recording of the run (.rrd; firefleet view RRD)')
    parser.add_argument('--snapshots', metavar='DIR',
                        help='write PNG maps of the run to DIR (at --snapshot-times)')
    parser.add_argument('--snapshot-times', type=_time_list, metavar='T,T,...',
                        help='mission times of the snapshots [s] (default: 4 from start to end)')
    parser.add_argument('--local-map-of', type=_non_negative_int, default=1, metavar='I',
                        help='drone whose fused local map is recorded (default 1; 0: none)')


def _fault(text: str):
    from firefleet.faults import FaultError, parse_fault
    try:
        return parse_fault(text)
    except FaultError as exc:
        raise argparse.ArgumentTypeError(str(exc)) from None


def _comma_list(text: str, kind: type, good, expected: str) -> tuple:
    """An argparse value like 40,400: every item a ``kind`` that ``good`` accepts."""
    try:
        values = tuple(kind(s) for s in text.split(','))
    except ValueError:
        values = ()
    if not values or not all(good(v) for v in values):
        raise argparse.ArgumentTypeError(f'expected {expected}, got {text!r}')
    return values


def _time_list(text: str) -> tuple[float, ...]:
    return _comma_list(text, float, lambda t: math.isfinite(t) and t >= 0,
                       'times >= 0 like 0,10,20')


def _check_pictures(args: argparse.Namespace, drones: int) -> None:
    """--record and --local-map-of, refused by name before anything starts."""
    if args.record and not args.record.endswith('.rrd'):
        raise ParameterError(f'--record {args.record!r} must end in .rrd')
    if drones and args.local_map_of > drones:
        raise ParameterError(f'--local-map-of {args.local_map_of}: the team has {drones} '
                             'drones')


def _add_executor(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--executor', choices=EXECUTORS, default=None,
                        help='every node\'s executor (default: each node\'s own; docs/ros.md)')


def _priority(text: str) -> int:
    try:
        return check_priority(int(text), 'the priority')
    except ValueError:
        raise argparse.ArgumentTypeError(f'expected an int from 0 (off) to {PRIORITY_MAX}, '
                                         f'got {text!r}') from None


def _add_realtime(parser: argparse.ArgumentParser) -> None:
    parser.add_argument('--realtime-priority', type=_priority, default=REALTIME_PRIORITY,
                        metavar='P',
                        help=f'SCHED_FIFO priority (1-{PRIORITY_MAX}) of the nodes on each '
                             f'drone\'s control path where the machine permits, 0 for the '
                             f'normal scheduler (default {REALTIME_PRIORITY}; docs/ros.md)')


def _size_list(text: str) -> tuple[int, ...]:
    return _comma_list(text, int, lambda n: n >= 1, 'positive integers like 40,400')


def _positive_float(text: str) -> float:
    try:
        value = float(text)
    except ValueError:
        value = math.nan
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f'expected a finite number > 0, got {text!r}')
    return value


def _whole_number_at_least(low: int):
    """An argparse type: a whole number >= ``low``, refused with a clear message otherwise."""
    def parse(text: str) -> int:
        try:
            value = int(text)
        except ValueError:
            raise argparse.ArgumentTypeError(f'expected a whole number, got {text!r}') from None
        if value < low:
            raise argparse.ArgumentTypeError(f'must be >= {low}, got {value}')
        return value
    return parse


_positive_int = _whole_number_at_least(1)
_non_negative_int = _whole_number_at_least(0)
# Fast DDS maps ROS_DOMAIN_ID to UDP ports only up to 232; above it every node fails at start
# with an RTPS error about port numbers, far from the argument that caused it.
MAX_DOMAIN_ID = 232


def _domain_id(text: str) -> int:
    value = _non_negative_int(text)
    if value > MAX_DOMAIN_ID:
        raise argparse.ArgumentTypeError(f'must be <= {MAX_DOMAIN_ID} (the largest ROS domain '
                                         f'id DDS maps to ports), got {value}')
    return value


def _cmd_scenario(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario, args.overrides)
    if args.yaml:
        print(dump_scenario(scenario), end='')
        return 0
    rows = scenario.describe()
    if args.json is not None:
        _write_json(args.json, {'scenario': scenario.run.name, 'source': scenario.source,
                                'parameters': rows})
        if args.json == '-':
            return 0
    print(f'scenario {scenario.run.name} ({scenario.source})')
    width = max(len(r['name']) for r in rows)
    for r in rows:
        value = json.dumps(r['value'])
        print(f'  {r["name"]:<{width}}  {value:<22} {r["unit"]:<6} {r["doc"]}')
    return 0


def _print_summary(summary: dict[str, Any]) -> None:
    def fmt(value: Any) -> str:
        if value is None:
            return 'none'
        if isinstance(value, float):
            return f'{value:.4g}'
        if isinstance(value, dict):
            return ', '.join(f'{k} {fmt(v)}' for k, v in value.items())
        return str(value)

    def landing(d: dict[str, Any]) -> str:
        """Who came down where and when, with what battery (forced landings, waits)."""
        return (f'uav{d["drone"]} at {d["time_s"]:.2f} s, ({d["position_m"][0]:.2f}, '
                f'{d["position_m"][1]:.2f}) m, battery {d["battery"]:.3f}')

    def landings(value: list[dict[str, Any]]) -> str:
        return '; '.join(
            landing(d) + (', not reached by A' if d['engulfed_s'] is None
                          else f', reached by A at {d["engulfed_s"]:.2f} s')
            for d in value) or 'none'

    def waits(value: list[dict[str, Any]]) -> str:
        return '; '.join(
            landing(d) + f', down {d["waited_s"]:.2f} s'
            + (f', reached by A at {d["engulfed_s"]:.2f} s'
               if d.get('engulfed_s') is not None else '') for d in value) or 'none'
    keys = ('scenario', 'controller', 'drones', 'seed', 'duration_s', 'extinction_time_s',
            'peak_fire_area_m2', 'peak_time_s', 'burned_fraction', 'min_battery',
            'energy_violations', 'forced_landings', 'field_waits', 'charge_visits',
            'safety_min_h_true',
            'safety_violations',
            'safety_min_h_measured', 'safety_violations_measured', 'a_entries', 'collisions',
            'water_used', 'infeasible_steps', 'controller_ms_median', 'controller_ms_p95',
            'planner_plans', 'planner_timeouts', 'wall_time_s')
    for key in keys:
        if key in summary:
            text = fmt(summary[key])
            if key == 'extinction_time_s' and summary[key] is None:
                text = 'none (the fire outlived the run)'
            if key == 'forced_landings':
                text = landings(summary[key])
            if key == 'field_waits':
                text = waits(summary[key])
            print(f'  {key:<27} {text}')


def _plot_fire_area(summary: dict[str, Any], path: str) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    series = summary['series']
    if 'battery' in series:
        _plot_team_run(summary, path, plt)
        return
    fig, ax = plt.subplots(figsize=(6, 3.5), dpi=120)
    ax.plot(series['time_s'], series['fire_area_m2'], color='tab:red',
            label=f'controller: {summary["controller"]}')
    if summary['extinction_time_s'] is not None:
        ax.axvline(summary['extinction_time_s'], color='grey', ls='--', lw=0.8,
                   label=f'extinction {summary["extinction_time_s"]:.2f} s')
    ax.set_xlabel('time [s]')
    ax.set_ylabel('active fire area $A_f$ [m$^2$]')
    ax.set_title(f'scenario {summary["scenario"]}')
    ax.grid(alpha=0.3)
    ax.legend()
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def _plot_team_run(summary: dict[str, Any], path: str, plt) -> None:
    """Fire area, batteries, tanks and team safety of one run, one panel each."""
    series = summary['series']
    t = series['time_s']
    fig, axes = plt.subplots(4, 1, figsize=(7, 9), dpi=110, sharex=True)
    axes[0].plot(t, series['fire_area_m2'], color='tab:red')
    axes[0].set_ylabel('fire area [m$^2$]')
    battery, water = np.array(series['battery']), np.array(series['water'])
    for i in range(battery.shape[1]):
        axes[1].plot(t, battery[:, i], lw=0.8)
        axes[2].plot(t, water[:, i], lw=0.8)
    axes[1].axhline(0.1, color='k', ls='--', lw=0.8)
    axes[1].set_ylabel('battery $E_i$')
    axes[2].set_ylabel('tank $w_i$')
    axes[3].plot(t, series['h_true'], label='true positions', lw=0.8)
    axes[3].plot(t, series['h_measured'], label='given to the controllers', lw=0.8)
    axes[3].axhline(0.0, color='k', ls='--', lw=0.8)
    axes[3].set_ylabel('team safety $h$')
    axes[3].set_xlabel('time [s]')
    axes[3].legend(fontsize=8)
    for ax in axes:
        ax.grid(alpha=0.3)
    axes[0].set_title(f'{summary["scenario"]}: {summary["controller"]}, {summary["drones"]} '
                      f'drones, seed {summary["seed"]}')
    fig.tight_layout()
    Path(path).parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)


def _cmd_simulate(args: argparse.Namespace) -> int:
    scenario = load_scenario(args.scenario, args.overrides)
    recording = None
    if args.record or args.snapshots:
        from firefleet.record_run import RunRecording
        drones = 0 if args.controller == 'none' else (args.drones or scenario.team.size)
        _check_pictures(args, drones)
        # Only decentralized and clustered drones build local maps (the centralized program
        # sees the field).
        selected = (args.local_map_of - 1 if args.local_map_of and drones
                    and args.controller in ('decentralized', 'clustered') else None)
        try:
            recording = RunRecording(
                scenario, drones, args.duration or scenario.run.duration_s, args.record,
                args.snapshots, args.snapshot_times, selected=selected,
                title=f'{scenario.run.name}, {args.controller}')
        except ValueError as exc:
            raise ParameterError(str(exc)) from exc
    trace = None
    if args.trace:
        from firefleet.run_trace import RunTrace
        trace = RunTrace(args.trace, args.trace_every, scenario.run.dt_s)
    observers = [o for o in (recording, trace) if o is not None]
    try:
        summary = simulate(scenario, controller=args.controller, drones=args.drones,
                           seed=args.seed, duration_s=args.duration, observers=observers)
    except ValueError as exc:
        raise ParameterError(str(exc)) from exc
    finally:
        for observer in observers:
            observer.close()
    if recording is not None:
        summary['recording'] = {'rrd': args.record, 'frames': len(recording.log_s),
                                'snapshots': [str(p) for p in recording.written]}
    if trace is not None:
        summary['trace'] = {'csv': str(trace.path), 'rows': trace.rows}
    if _report_run(args, summary):
        if recording is not None:
            _print_recording(summary['recording'])
        if trace is not None:
            print(f'  trace                       {trace.path} ({trace.rows} rows)')
    return 0


def _print_recording(recording: dict[str, Any]) -> None:
    if recording.get('rrd'):
        frames = f'{recording["frames"]} frames; ' if recording.get('frames') else ''
        print(f'  recording                   {recording["rrd"]} ({frames}'
              f'firefleet view {recording["rrd"]})')
    for path in recording.get('snapshots', []):
        print(f'  snapshot                    {path}')


def _report_run(args: argparse.Namespace, summary: dict[str, Any]) -> bool:
    """A run's summary to --json and --plot, and as a table unless the JSON went to standard
    output; returns whether the table was printed."""
    if args.json is not None:
        _write_json(args.json, summary)
    if args.plot:
        _plot_fire_area(summary, args.plot)
    if args.json == '-':
        return False
    _print_summary(summary)
    return True


def _cmd_mission(args: argparse.Namespace) -> int:
    from firefleet.mission import MissionError, realtime_text, run_mission, stopped_cleanly

    overrides = list(args.overrides)
    if args.rate is not None:
        overrides.append(f'run.dt_s={1.0 / args.rate!r}')
    scenario = load_scenario(args.scenario, overrides)
    drones = scenario.team.size if args.drones is None else args.drones
    scenario.team.check_size(drones)
    station = None
    if args.record or args.snapshots:
        from firefleet.mission_config import GroundStationSpec
        _check_pictures(args, drones)
        station = GroundStationSpec(recording_path=args.record or '',
                                    snapshots_dir=args.snapshots or '',
                                    snapshot_times_s=args.snapshot_times or (),
                                    selected_drone=args.local_map_of)
    started = time.time()
    try:
        summary = run_mission(scenario, drones, args.controller, args.duration, args.seed,
                              Path(args.out), args.domain_id, executor=args.executor,
                              ground_station=station, backend=args.backend,
                              faults=args.faults, realtime_priority=args.realtime_priority)
    except MissionError as exc:
        print(f'firefleet: mission failed: {exc}', file=sys.stderr)
        return 1
    except KeyboardInterrupt:
        # Every node has been stopped; the monitor kept what it had recorded.
        print(f'firefleet: mission interrupted; every node stopped, logs and the partial '
              f'summary in {args.out}', file=sys.stderr)
        return 130
    except ValueError as exc:
        raise ParameterError(str(exc)) from exc
    if _report_run(args, summary):
        dds = summary['dds']
        rates = ', '.join(f'{r:.1f}' for r in dds['controller_rate_hz'])
        print(f'  {"controller_rate_hz":<27} {rates}')
        print(f'  {"latency_ms p50 / p95":<27} {dds["latency_ms_median"]:.3g} / '
              f'{dds["latency_ms_p95"]:.3g}' if dds['latency_ms_median'] is not None else '')
        print(f'  {"realtime":<27} {realtime_text(summary["realtime"])}')
        for fault in summary.get('faults', []):
            print(f'  fault {fault["spec"]}: {fault_outcome_text(fault)}')
        for node in summary['nodes']:
            crash = node.get('teardown_crash')
            if crash:
                how = 'hung (ended by its backstop)' if crash == 'hang' else f'crashed ({crash})'
                print(f'  note: {node["node"]} {how} in its DDS teardown, after its records '
                      'were closed: nothing lost')
            elif not stopped_cleanly(node) and not node.get('taken_down_by_fault'):
                print(f'  warning: {node["node"]} exited with status {node["exit_status"]} '
                      f'(sent {node["stopped_by"]}); see its log')
        print(f'  logs in {Path(args.out) / "logs"}, ROS_DOMAIN_ID {summary["domain_id"]}')
        if station is not None:
            snaps = written_since(Path(args.snapshots), started) if args.snapshots else []
            _print_recording({'rrd': args.record, 'snapshots': [str(p) for p in snaps]})
    return 0


def written_since(folder: Path, started_s: float) -> list[Path]:
    """The snapshot maps in ``folder`` written at or after ``started_s`` (wall clock), by
    name: the station writes them in another process, and an earlier run's maps in the same
    folder are not this run's."""
    return sorted(p for p in folder.glob('map_t*.png') if p.stat().st_mtime >= started_s)


def _fault_cases() -> tuple[str, ...]:
    from firefleet.fault_report import CASE_NAMES
    return CASE_NAMES


def _case_list(text: str) -> tuple[str, ...]:
    names = tuple(s.strip() for s in text.split(',') if s.strip())
    unknown = [n for n in names if n not in _fault_cases()]
    if unknown or not names:
        raise argparse.ArgumentTypeError(f'unknown case(s) {", ".join(unknown) or text!r}; '
                                         f'cases: {", ".join(_fault_cases())}')
    return names


def _cmd_faults(args: argparse.Namespace) -> int:
    import datetime
    import subprocess

    from firefleet import fault_report

    names = args.cases or fault_report.CASE_NAMES
    cases = [fault_report.case_named(n) for n in names]
    if args.domain_id + len(cases) - 1 > MAX_DOMAIN_ID:
        raise ParameterError(f'--domain-id {args.domain_id}: its {len(cases)} cases would use '
                             f'domains up to {args.domain_id + len(cases) - 1}, above '
                             f'{MAX_DOMAIN_ID} (the largest ROS domain id DDS maps to ports)')
    quiet = args.json == '-'
    rows = fault_report.run_suite(cases, Path(args.out), args.domain_id,
                                  progress=(lambda _: None) if quiet else print,
                                  realtime_priority=args.realtime_priority)
    if not quiet:
        print(fault_report.format_table(rows))
    if args.json:
        _write_json(args.json, {'cases': rows})
    if args.report:
        commit = subprocess.run(['git', 'rev-parse', '--short', 'HEAD'], capture_output=True,
                                text=True).stdout.strip() or 'unknown'
        command = 'firefleet faults --report' + (f' --cases {",".join(names)}'
                                                 if args.cases else '') + \
            (f' --realtime-priority {args.realtime_priority}'
             if args.realtime_priority != REALTIME_PRIORITY else '')
        header = (f'Made by `{command}` at commit {commit} on '
                  f'{datetime.date.today().isoformat()} (2 cores; every case its own ROS '
                  f'domain, one after the other).')
        fault_report.write_report(rows, Path(args.report), header)
        if not quiet:
            print(f'report written to {args.report}')
    return 0 if all(r['came_through'] for r in rows) else 1


def _cmd_view(args: argparse.Namespace) -> int:
    from firefleet import view

    common = {'serve': args.serve, 'bind': args.bind, 'grpc_port': args.port,
              'web_port': args.web_port, 'analytics': args.analytics}
    try:
        if args.target != 'live':
            return view.view_file(Path(args.target), **common)
        if args.domain_id is None:
            raise ParameterError('view live needs --domain-id: the mission\'s ROS_DOMAIN_ID '
                                 '(firefleet mission prints it)')
        scenario = load_scenario(args.scenario, args.overrides)
        drones = scenario.team.size if args.drones is None else args.drones
        scenario.team.check_size(drones)
        _check_pictures(args, drones)
        return view.view_live(scenario, drones, args.domain_id, record=args.record or '',
                              local_map_of=args.local_map_of, out_dir=Path(args.out),
                              duration_s=args.seconds, **common)
    except ValueError as exc:
        raise ParameterError(str(exc)) from exc
    except RuntimeError as exc:
        print(f'firefleet: view failed: {exc}', file=sys.stderr)
        return 1


def _cmd_study(args: argparse.Namespace) -> int:
    # The report is of the runs this command asks for, whatever else the folder holds.
    asked = {study.run_name(*run) for run in study.plan_runs(
        args.sizes, args.seeds, tuple(args.controllers), args.seed_base)}
    try:
        counts = study.run_study(args.scenario, args.overrides, args.sizes, args.seeds,
                                 args.workers, args.out, tuple(args.controllers),
                                 args.seed_base, progress=not args.no_progress)
    except KeyboardInterrupt:
        kept = len(study.finished_names(args.out) & asked)
        print(f'firefleet: study interrupted; {kept} of its {len(asked)} runs are finished '
              f'and kept in {Path(args.out) / "runs"}: the same command resumes it',
              file=sys.stderr)
        return 130
    if counts['other_code'] and counts['skipped']:
        print(f'firefleet: warning: the runs already in {args.out} were made by other code '
              f'(the digest in its {study.SCENARIO_FILE} is not {study.code_digest()}, this '
              f'code\'s): the report puts them beside the runs made now; give a new --out to '
              f'keep them apart', file=sys.stderr)
    summary = study.report(args.out, asked)
    counts['other'] = len(study.finished_names(args.out) - asked)
    summary['runs'] = counts
    if args.json is not None:
        _write_json(args.json, summary)
    if args.json != '-':
        others = (f' ({counts["other"]} other runs there left out of this report)'
                  if counts['other'] else '')
        print(f'{counts["runs"]} runs: {counts["done"]} run now, {counts["skipped"]} already '
              f'finished; results in {args.out}{others}')
        print(study.format_summary_table(summary))
        print(study.format_seeds_by_event(summary))
        print(Path(args.out, 'claims.md').read_text())
    return 0


def _cmd_bench(args: argparse.Namespace) -> int:
    if args.target == 'fire':
        result = bench.bench_fire(load_scenario(args.scenario, args.overrides),
                                  sizes=args.sizes, simulated_s=args.simulated_s,
                                  sprays=args.sprays)
        table = bench.format_fire_table(result)
    elif args.target == 'study':
        result = bench.bench_study(load_scenario(args.scenario, args.overrides),
                                   sizes=args.team_sizes if args.team_sizes !=
                                   bench.CENTRALIZED_SIZES else bench.STUDY_SIZES,
                                   cores=study.default_workers())
        table = bench.format_study_table(result)
    elif args.target == 'mission':
        from firefleet import bench_mission
        scenario = load_scenario(args.scenario, args.overrides)
        result = bench_mission.bench_mission(scenario, drones=args.drones,
                                             duration_s=args.duration,
                                             controller=args.controller,
                                             executor=args.executor, record=args.record,
                                             realtime_priority=args.realtime_priority)
        table = bench_mission.format_mission_table(result)
    elif args.target == 'bridge':
        from firefleet import bench_bridge
        result = bench_bridge.bench_bridge(load_scenario(args.scenario, args.overrides),
                                           bridges=args.drones, duration_s=args.duration,
                                           realtime_priority=args.realtime_priority)
        table = bench_bridge.format_bridge_table(result)
    elif args.target == 'viewer':
        from firefleet import bench_viewer
        scenario = load_scenario(args.scenario, args.overrides)
        result = bench_viewer.bench_viewer(scenario, drones=args.drones,
                                           duration_s=args.duration,
                                           controller=args.controller, repeats=args.repeats)
        table = bench_viewer.format_viewer_table(result)
    elif args.target == 'messages':
        from firefleet import bench_messages
        result = bench_messages.bench_messages()
        table = bench_messages.format_messages_table(result)
    elif args.target == 'planner':
        result = bench.bench_planner(load_scenario(args.scenario, args.overrides))
        table = bench.format_planner_table(result)
    else:   # argparse restricts the choices to the targets above and controller
        result = bench.bench_controller(load_scenario(args.scenario, args.overrides),
                                        steps=args.steps, sizes=args.team_sizes,
                                        grids=args.grids, solvers=tuple(args.solvers))
        table = bench.format_controller_table(result)
    if args.json is not None:
        _write_json(args.json, result)
    if args.json != '-':
        print(table)
    return 0


def build_parser() -> argparse.ArgumentParser:
    parser = argparse.ArgumentParser(
        prog='firefleet',
        description='Safe, energy-aware decentralized firefighting quadcopter teams '
                    '(Niu & Notomista, DARS 2026).')
    sub = parser.add_subparsers(dest='command', required=True)

    p = sub.add_parser('scenario', help='print the fully resolved scenario with units')
    _add_scenario(p)
    _add_json(p)
    p.add_argument('--yaml', action='store_true',
                   help='print the resolved scenario as a YAML parameter file instead')
    p.set_defaults(func=_cmd_scenario)

    p = sub.add_parser('simulate', help='run a scenario in the batch simulator')
    _add_scenario(p)
    p.add_argument('--controller', choices=CONTROLLERS, default='none',
                   help='team controller (none: the fire alone, the no-drone baseline)')
    _add_run(p)
    _add_pictures(p)
    p.add_argument('--trace', metavar='CSV',
                   help='write each drone\'s state, decision and path home as CSV rows '
                        '(firefleet.run_trace; what docs/results.md traces are read from)')
    p.add_argument('--trace-every', type=float, default=0.05, metavar='S',
                   help='run time between two traced steps [s] (default 0.05: every step)')
    p.set_defaults(func=_cmd_simulate)

    p = sub.add_parser('mission', help='run a mission over DDS: every node its own process '
                                       '(the ROS 2 stack, built-in simulator)')
    _add_scenario(p)
    p.add_argument('--controller', choices=('decentralized', 'centralized'),
                   default='decentralized', help='one controller node per drone, or one for '
                                                 'the team')
    _add_run(p)
    p.add_argument('--rate', type=_positive_float, metavar='HZ',
                   help='control and simulation rate (default: 1 / run.dt_s, 20 Hz)')
    p.add_argument('--domain-id', type=_domain_id, metavar='ID',
                   help='ROS_DOMAIN_ID (default: $ROS_DOMAIN_ID, else one for this mission)')
    p.add_argument('--backend', choices=BACKENDS, default='sim',
                   help='each drone\'s vehicle: sim (sim_vehicle), mavlink (bridge node and '
                        'a PX4-like simulator over MAVLink) or px4 (bridge nodes to real PX4 '
                        'or PX4 SITL where the scenario\'s px4 section says; '
                        'docs/px4_bridge.md)')
    _add_executor(p)
    _add_realtime(p)
    _add_pictures(p)
    p.add_argument('--fault', action='append', default=[], type=_fault, dest='faults',
                   metavar='SPEC',
                   help='a fault to put the mission through (repeatable), KIND:TARGET@START'
                        '[-END][,KEY=VALUE]: kill:uav2_controller@10-20, stop:fire_env@30, '
                        'drop:pose@5-25,p=0.3, delay:local_map@5-25,s=0.5, '
                        'corrupt:all@5-25,hz=5, cut:uav1@10-14 (docs/reliability.md)')
    p.add_argument('--out', default='out/mission', metavar='DIR',
                   help='folder for the parameter file, each node\'s log and the summary')
    p.set_defaults(func=_cmd_mission)

    p = sub.add_parser('faults', help='run the fault-injection suite: short missions under '
                                      'faults, each checked (docs/reliability.md)')
    p.add_argument('--cases', type=_case_list, metavar='NAME,...',
                   help='the cases to run (default: all): ' + ', '.join(_fault_cases()))
    p.add_argument('--out', default='out/faults', metavar='DIR',
                   help='folder for each case\'s mission (logs, summary)')
    p.add_argument('--domain-id', type=_domain_id, default=200, metavar='ID',
                   help='ROS_DOMAIN_ID of the first case; the others follow (default 200)')
    p.add_argument('--report', nargs='?', const='docs/reliability.md', metavar='MD',
                   help='write the table into MD (default docs/reliability.md), between its '
                        'faults-report markers')
    _add_realtime(p)
    _add_json(p)
    p.set_defaults(func=_cmd_faults)

    p = sub.add_parser('view', help='show a recording (.rrd) or a live mission in the rerun '
                                    'viewer, natively or served to a web browser')
    p.add_argument('target', metavar='FILE|live',
                   help='a .rrd recording, or "live": the mission running on --domain-id')
    p.add_argument('--serve', action='store_true',
                   help='no window: serve gRPC and the web viewer for browsers on the network')
    p.add_argument('--bind', default='0.0.0.0', metavar='IP',
                   help='address the served ports listen on (default 0.0.0.0: every '
                        'interface; 127.0.0.1: this machine only)')
    p.add_argument('--port', type=_whole_number_at_least(1), default=9876, metavar='PORT',
                   help='gRPC port of the viewer (default 9876)')
    p.add_argument('--web-port', type=_whole_number_at_least(1), default=9090, metavar='PORT',
                   help='HTTP port of the web viewer with --serve (default 9090)')
    p.add_argument('--analytics', action='store_true',
                   help='let rerun collect anonymous usage data (off by default)')
    _add_scenario(p)
    p.add_argument('--drones', type=_positive_int, metavar='N',
                   help='live: team size of the mission (default: the scenario\'s team.size)')
    p.add_argument('--domain-id', type=_domain_id, metavar='ID',
                   help='live: the mission\'s ROS_DOMAIN_ID')
    p.add_argument('--record', metavar='RRD', help='live: also save the stream to RRD')
    p.add_argument('--local-map-of', type=_non_negative_int, default=1, metavar='I',
                   help='live: drone whose fused local map is shown (default 1; 0: none)')
    p.add_argument('--seconds', type=_positive_float, metavar='S',
                   help='live: stop after S seconds (default: at Ctrl-C)')
    p.add_argument('--out', default='out/view', metavar='DIR',
                   help='live: folder for the logs and the parameter file')
    p.set_defaults(func=_cmd_view)

    p = sub.add_parser('study', help='the paper\'s simulation study (Fig. 4): a resumable '
                                     'sweep of team sizes, seeds and controllers')
    _add_scenario(p)
    p.add_argument('--sizes', type=_size_list, default=(2, 4, 6, 8, 10), metavar='N,N,...',
                   help='team sizes')
    p.add_argument('--seeds', type=_positive_int, default=100, metavar='K',
                   help='noise seeds per team size and controller')
    p.add_argument('--seed-base', type=_non_negative_int, default=study.SEED_BASE,
                   metavar='S', help='first seed (the defaults were tuned below it)')
    p.add_argument('--controllers', nargs='+', choices=study.CONTROLLERS,
                   default=list(study.DEFAULT_CONTROLLERS),
                   help='controllers to compare (clustered: ours, not in the paper\'s study)')
    p.add_argument('--workers', type=_positive_int, default=study.default_workers(),
                   metavar='W', help='worker processes (default: every core)')
    p.add_argument('--out', default='out/study', metavar='DIR',
                   help='folder for the runs, the CSV, the figures and the claims table')
    p.add_argument('--no-progress', action='store_true', help='no progress bar')
    _add_json(p)
    p.set_defaults(func=_cmd_study)

    p = sub.add_parser('bench', help='print performance figures')
    p.add_argument('target', choices=('fire', 'controller', 'planner', 'study', 'mission',
                                      'viewer', 'bridge', 'messages'),
                   help='what to benchmark')
    _add_scenario(p)
    p.add_argument('--sizes', type=_size_list, default=bench.FIRE_GRID_SIZES, metavar='N,N,...',
                   help='grid sizes (cells per side) for the fire benchmark')
    p.add_argument('--simulated-s', type=_positive_float, default=5.0, metavar='S',
                   help='simulated seconds timed per grid (at least 20 steps)')
    p.add_argument('--solvers', nargs='+', choices=QP_SOLVERS, default=list(QP_SOLVERS),
                   help='QP solvers to compare (controller benchmark)')
    p.add_argument('--steps', type=int, default=200, metavar='N',
                   help='closed-loop steps timed per controller row')
    p.add_argument('--team-sizes', type=_size_list, default=bench.CENTRALIZED_SIZES,
                   metavar='N,N,...', help='team sizes (controller: centralized; study: '
                                           'both, default 2,4,6,8,10)')
    p.add_argument('--grids', type=_size_list, default=bench.CONTROLLER_GRIDS,
                   metavar='N,N,...', help='grid sizes (cells per side) for the controllers')
    p.add_argument('--sprays', type=int, default=bench.BENCH_SPRAYS, metavar='N',
                   help='drones spraying water in every step')
    p.add_argument('--drones', type=_positive_int, default=10, metavar='N',
                   help='team size of the mission and viewer benchmarks; bridges of the '
                        'bridge benchmark')
    p.add_argument('--duration', type=_positive_float, default=20.0, metavar='S',
                   help='mission time of the mission and viewer benchmarks; measured time of '
                        'each schedule of the bridge benchmark')
    p.add_argument('--controller', choices=('decentralized', 'centralized'),
                   default='decentralized', help='controller of the mission and viewer '
                                                 'benchmarks')
    p.add_argument('--repeats', type=_positive_int, default=3, metavar='K',
                   help='runs each way (plain, recording) of the viewer benchmark')
    p.add_argument('--record', action='store_true',
                   help='mission benchmark: with the ground station recording to rerun')
    _add_executor(p)
    _add_realtime(p)
    _add_json(p)
    p.set_defaults(func=_cmd_bench)
    return parser


def main(argv: Sequence[str] | None = None) -> int:
    parser = build_parser()
    args = parser.parse_args(argv)
    try:
        return args.func(args)
    except ParameterError as exc:
        print(f'firefleet: error: {exc}', file=sys.stderr)
        return 2
    except BrokenPipeError:
        # The reader of our output went away (`firefleet … | head`): nothing left to say.
        sys.stderr.close()
        return 0


if __name__ == '__main__':
    sys.exit(main())
