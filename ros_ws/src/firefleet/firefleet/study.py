"""The paper's simulation study (its Fig. 4), run as a resumable sweep on every core.

``run_study`` runs the no-drone baseline once (it has no noise) and every
(controller, team size, seed), each as one ``simulate`` call in a worker process. Each finished
run is written at once to ``OUT/runs/<controller>-n<N>-s<seed>.json`` (summary and a series
thinned to ``SERIES_EVERY`` steps), atomically, so an interrupted study resumes where it
stopped. The folder's ``scenario.yaml`` is the scenario its runs were made with, every
parameter resolved (``--set`` applied): a study resumes only on the same parameters, so a run
of one scenario is never reported beside runs of another (``check_scenario``); its first line
is a digest of the code that made them, and a study resumed by other code says so. ``report``
then reads the runs back (the command's own: those its sizes, seeds and controllers ask for,
whatever else the folder holds) and writes:

* ``runs.csv``: one row per run;
* ``summary.json``: per controller and team size, the means, spreads and extremes, and the
  seeds of the runs that broke E_min, entered A or collided, where the battery failsafe
  landed a drone, and where one waited on the ground (``seeds_by_event``: the runs to
  trace; the command prints them under its table);
* ``fig4_a_fire_area.png`` … ``fig4_e_controller_time.png``: the paper's five panels;
* ``claims.md``: the paper's claims (SPEC §3) and the issue's requirements beside what was
  measured, each marked "holds" or "does not hold", with the criterion used.

Seeds start at ``SEED_BASE`` by default: the defaults were tuned on seeds below it, never on
the seeds a study reports.
"""

from __future__ import annotations

import csv
import hashlib
import importlib.util
import json
import os
import re
import signal
import statistics
from concurrent.futures import ProcessPoolExecutor, as_completed
from pathlib import Path
from typing import Any, Collection, Sequence

import numpy as np
import yaml

from fire_env.params import ParameterError

SEED_BASE = 1000
SCENARIO_FILE = 'scenario.yaml'
# The packages whose code makes a run (``code_digest``).
CODE_PACKAGES = ('fire_env', 'uav_density_controller', 'charger_planner', 'px4_bridge',
                 'firefleet')
_CODE_LINE = re.compile(r'^# code: ([0-9a-f]+)', re.MULTILINE)
# Differences named in the refusal to resume on other parameters.
NAMED_DIFFERENCES = 3
SERIES_EVERY = 10
CONTROLLERS = ('decentralized', 'centralized', 'clustered')
# The paper's study compares these two; the clustered controller is ours (its suggestion).
DEFAULT_CONTROLLERS = ('decentralized', 'centralized')
CSV_FIELDS = ('controller', 'drones', 'seed', 'extinction_time_s', 'peak_fire_area_m2',
              'peak_time_s', 'burned_fraction', 'min_battery', 'energy_violations',
              'min_charge_visits', 'forced_landings', 'field_waits', 'field_wait_s',
              'safety_min_h_true', 'safety_violations',
              'safety_violations_measured', 'a_entries', 'collisions', 'water_used',
              'infeasible_share', 'infeasible_energy', 'infeasible_safety',
              'infeasible_collision', 'solved_steps', 'controller_ms_median',
              'controller_ms_p95', 'planner_timeouts', 'wall_time_s')


def run_name(controller: str, drones: int, seed: int) -> str:
    return f'{controller}-n{drones}-s{seed}'


def plan_runs(sizes: Sequence[int], seeds: int,
              controllers: Sequence[str] = DEFAULT_CONTROLLERS,
              seed_base: int = SEED_BASE) -> list[tuple[str, int, int]]:
    """Every run of the study: the baseline first, then (controller, size, seed)."""
    if not sizes or any(n < 1 for n in sizes):
        raise ParameterError(f'--sizes must list team sizes >= 1, got {list(sizes)}')
    if seeds < 1:
        raise ParameterError(f'--seeds must be >= 1, got {seeds}')
    unknown = [c for c in controllers if c not in CONTROLLERS]
    if unknown or not controllers:
        raise ParameterError(f'--controllers must be among {", ".join(CONTROLLERS)}, got '
                             f'{list(controllers)}')
    runs = [('none', 0, 0)]
    runs += [(c, n, seed_base + k) for c in controllers for n in sizes for k in range(seeds)]
    return runs


def _thin(summary: dict[str, Any]) -> dict[str, Any]:
    """The summary with a thinned series (what the figures need)."""
    series = summary.pop('series')
    keep = slice(None, None, SERIES_EVERY)
    thin = {'time_s': series['time_s'][keep], 'fire_area_m2': series['fire_area_m2'][keep]}
    if 'battery' in series:
        battery = np.array(series['battery'])
        thin['battery_mean'] = battery.mean(axis=1)[keep].round(5).tolist()
        thin['battery_min'] = battery.min(axis=1)[keep].round(5).tolist()
        # The minimum over each window, so a brief dip is not thinned away.
        h = np.array(series['h_true'])
        windows = [h[k:k + SERIES_EVERY].min() for k in range(0, len(h), SERIES_EVERY)]
        thin['h_true_min'] = [round(float(v), 7) for v in windows]
    summary['series'] = thin
    return summary


def _one_run(scenario_name: str, overrides: Sequence[str], controller: str, drones: int,
             seed: int, out: str) -> str:
    """Worker: simulate one run and write its file (atomically). Returns the run's name."""
    from firefleet.scenario import load_scenario
    from firefleet.simulate import simulate
    scenario = load_scenario(scenario_name, overrides)
    summary = _thin(simulate(scenario, controller, drones if drones else None, seed))
    name = run_name(controller, drones, seed)
    _write_whole(Path(out) / 'runs' / f'{name}.json', json.dumps(summary))
    return name


def _write_whole(path: Path, text: str) -> None:
    """Write ``text`` to ``path`` atomically: a reader, or a study resumed after a crash,
    finds the whole file or none (the text goes to a ``.part`` file first)."""
    partial = path.with_suffix('.part')
    partial.write_text(text)
    os.replace(partial, path)


def run_study(scenario_name: str, overrides: Sequence[str], sizes: Sequence[int], seeds: int,
              workers: int, out: str, controllers: Sequence[str] = DEFAULT_CONTROLLERS,
              seed_base: int = SEED_BASE, progress: bool = True) -> dict[str, int]:
    """Run what is not finished yet; returns how many runs were done and skipped, and
    whether those skipped were made by other code (``other_code``, 0 or 1)."""
    from firefleet.scenario import load_scenario
    scenario = load_scenario(scenario_name, overrides)   # refuse a bad one before any work
    if workers < 1:
        raise ParameterError(f'--workers must be >= 1, got {workers}')
    runs = plan_runs(sizes, seeds, controllers, seed_base)
    other_code = check_scenario(out, scenario)
    folder = Path(out) / 'runs'
    folder.mkdir(parents=True, exist_ok=True)
    finished = finished_names(out)
    todo = [r for r in runs if run_name(*r) not in finished]
    # Longest first (big teams), so the last workers are not left with the slowest runs.
    todo.sort(key=lambda r: (-r[1], r[0]))
    if todo:
        _execute(scenario_name, overrides, todo, workers, out, progress)
    return {'runs': len(runs), 'done': len(todo), 'skipped': len(runs) - len(todo),
            'other_code': int(other_code)}


def check_scenario(out: str, scenario) -> bool:
    """Record the scenario of the study in ``out`` (``SCENARIO_FILE``), or refuse to go on
    where the runs already there were made with other parameters. Returns whether they were
    made by other code (``code_digest``): a resumed study then reports runs of two versions
    side by side, which its caller should say.

    Finished runs are found by name alone (controller, size, seed), so without this a study
    resumed with another ``--set``, another scenario file or an edited one would keep the old
    runs and report them beside the new as one study. Raises ParameterError naming the
    parameters that differ; a folder with runs but no record (written before studies kept
    one) is refused too, since what made its runs cannot be told. Other code is not refused:
    any edit, a comment's included, changes the digest.
    """
    from firefleet.scenario import dump_scenario
    folder = Path(out)
    record = folder / SCENARIO_FILE
    now = dump_scenario(scenario)
    code = code_digest()
    if record.exists():
        text = record.read_text()
        differences = _differences(_parameters(text), _parameters(now))
        if differences:
            named = '; '.join(f'{key}: {there!r} there, {here!r} now'
                              for key, there, here in differences[:NAMED_DIFFERENCES])
            more = len(differences) - NAMED_DIFFERENCES
            raise ParameterError(
                f'--out {out} holds runs of other parameters ({named}'
                f'{f"; {more} more" if more > 0 else ""}): give a new --out, or remove '
                f'{folder}/runs and {record.name} to start again')
        made_by = _CODE_LINE.search(text)
        return made_by is None or made_by.group(1) != code
    if finished_names(out):
        raise ParameterError(f'--out {out} holds runs but no {record.name} saying what made '
                             f'them (a study from before studies kept one): give a new --out')
    folder.mkdir(parents=True, exist_ok=True)
    _write_whole(record, f'# code: {code} (firefleet.study.code_digest: the sources that made '
                         f'these runs)\n{now}')
    return False


def code_digest() -> str:
    """12 hex digits of a SHA-256 over the Python sources of ``CODE_PACKAGES``, as imported."""
    digest = hashlib.sha256()
    for package in CODE_PACKAGES:
        root = Path(importlib.util.find_spec(package).origin).parent
        for path in sorted(root.rglob('*.py')):
            digest.update(f'{package}/{path.relative_to(root).as_posix()}\0'.encode())
            digest.update(path.read_bytes())
    return digest.hexdigest()[:12]


def _parameters(text: str) -> dict[str, Any]:
    """A scenario's YAML text as {'section.key': value}."""
    (body,) = yaml.safe_load(text).values()
    return {f'{section}.{key}': value
            for section, mapping in body['ros__parameters'].items()
            for key, value in mapping.items()}


def _differences(there: dict[str, Any], here: dict[str, Any]) -> list[tuple[str, Any, Any]]:
    return [(key, there.get(key), here.get(key)) for key in sorted(set(there) | set(here))
            if there.get(key) != here.get(key)]


def _execute(scenario_name, overrides, todo, workers, out, progress) -> None:
    from rich.progress import (BarColumn, MofNCompleteColumn, Progress, TextColumn,
                               TimeElapsedColumn, TimeRemainingColumn)
    columns = (TextColumn('study'), BarColumn(), MofNCompleteColumn(), TimeElapsedColumn(),
               TextColumn('eta'), TimeRemainingColumn())
    with Progress(*columns, disable=not progress) as bar:
        task = bar.add_task('runs', total=len(todo))
        if workers == 1:
            for run in todo:
                _one_run(scenario_name, list(overrides), *run, out)
                bar.advance(task)
            return
        with ProcessPoolExecutor(max_workers=workers, initializer=_leave_interrupts) as pool:
            futures = [pool.submit(_one_run, scenario_name, list(overrides), *run, out)
                       for run in todo]
            try:
                for future in as_completed(futures):
                    future.result()
                    bar.advance(task)
            except KeyboardInterrupt:
                # Ctrl-C: the runs under way finish and are kept (seconds), the rest are not
                # started; the same command resumes the study.
                pool.shutdown(wait=True, cancel_futures=True)
                raise


def _leave_interrupts() -> None:
    """Worker start-up: Ctrl-C (SIGINT to the whole process group) is the parent's to
    handle, so a worker finishes the run it has and writes it instead of dying mid-run."""
    signal.signal(signal.SIGINT, signal.SIG_IGN)


# -- report --------------------------------------------------------------------------------


def finished_names(out: str) -> set[str]:
    """The names (``run_name``) of the runs finished under ``out``."""
    return {p.stem for p in (Path(out) / 'runs').glob('*.json')}


def load_runs(out: str, names: Collection[str] | None = None) -> list[dict[str, Any]]:
    """The finished runs under ``out``: all of them, or those ``names`` lists (``run_name``)."""
    folder = Path(out) / 'runs'
    return [json.loads(p.read_text()) for p in sorted(folder.glob('*.json'))
            if names is None or p.stem in names]


def _row(run: dict[str, Any]) -> dict[str, Any]:
    row = {k: run.get(k) for k in CSV_FIELDS}
    infeasible = run.get('infeasible_steps') or {}
    row['infeasible_share'] = infeasible.get('share')
    for name in ('energy', 'safety', 'collision'):
        row[f'infeasible_{name}'] = infeasible.get(name)
    visits = run.get('charge_visits')
    row['min_charge_visits'] = min(visits) if visits else None
    row['forced_landings'] = len(run.get('forced_landings') or ())
    waits = run.get('field_waits') or ()
    row['field_waits'] = len(waits)
    row['field_wait_s'] = round(sum(w['waited_s'] for w in waits), 6)
    return row


def report(out: str, names: Collection[str] | None = None) -> dict[str, Any]:
    """Write runs.csv, summary.json, the Fig. 4 panels and claims.md from the finished runs:
    all of the folder's, or those ``names`` lists (the runs one command asked for, where the
    folder holds more from an earlier, larger study)."""
    runs = load_runs(out, names)
    if not runs:
        raise ParameterError(f'no finished runs under {Path(out) / "runs"}')
    folder = Path(out)
    with open(folder / 'runs.csv', 'w', newline='') as f:
        writer = csv.DictWriter(f, fieldnames=CSV_FIELDS)
        writer.writeheader()
        for run in sorted(runs, key=lambda r: (r['controller'], r['drones'], r['seed'])):
            writer.writerow(_row(run))
    summary = summarise(runs)
    (folder / 'summary.json').write_text(json.dumps(summary, indent=2))
    plot_fig4(runs, folder)
    (folder / 'claims.md').write_text(claims_table(summary))
    return summary


def _stats(values: list[float]) -> dict[str, float | None]:
    values = [v for v in values if v is not None]
    if not values:
        return {'mean': None, 'std': None, 'min': None, 'max': None, 'median': None}
    return {'mean': float(np.mean(values)), 'std': float(np.std(values)),
            'min': float(np.min(values)), 'max': float(np.max(values)),
            'median': float(np.median(values))}


Group = tuple[tuple[str, int], list[dict[str, Any]]]


def group_runs(runs: list[dict[str, Any]]) -> list[Group]:
    """The runs with drones by (controller, team size), in that order."""
    groups: dict[tuple[str, int], list[dict[str, Any]]] = {}
    for r in runs:
        if r['controller'] != 'none':
            groups.setdefault((r['controller'], r['drones']), []).append(r)
    return sorted(groups.items())


def infeasible_shares(members: list[dict[str, Any]]) -> dict[str, float]:
    """The share of the runs' solved steps where a constraint gave way: in all
    (``total``) and by constraint."""
    solved = sum(r['solved_steps'] for r in members)
    return {k: sum(r['infeasible_steps'][k] for r in members) / max(solved, 1)
            for k in ('total', 'energy', 'safety', 'collision')}


def summarise(runs: list[dict[str, Any]]) -> dict[str, Any]:
    baseline = next((r for r in runs if r['controller'] == 'none'), None)
    rows = []
    for (controller, n), members in group_runs(runs):
        duration = members[0]['duration_s']
        # A fire that outlives the run counts as burning to its end (a lower bound).
        extinction = [r['extinction_time_s'] if r['extinction_time_s'] is not None
                      else duration for r in members]
        gave_way = infeasible_shares(members)
        events = _seeds_by_event(members)
        rows.append({
            'controller': controller, 'drones': n, 'runs': len(members),
            'peak_fire_area_m2': _stats([r['peak_fire_area_m2'] for r in members]),
            'extinction_time_s': _stats(extinction),
            'extinguished_runs': sum(r['extinction_time_s'] is not None for r in members),
            'burned_fraction': _stats([r['burned_fraction'] for r in members]),
            'min_battery': min(r['min_battery'] for r in members),
            'energy_violation_runs': len(events.get('E < E_min', ())),
            'min_charge_visits': min(min(r['charge_visits']) for r in members),
            # Runs of a study made before the battery failsafe have no such key: none.
            'forced_landing_runs': len(events.get('forced landing', ())),
            'engulfed_landings': sum(landing['engulfed_s'] is not None for r in members
                                     for landing in r.get('forced_landings') or ()),
            # Runs made before waiting on the ground have no such key: none.
            'field_wait_runs': len(events.get('waited', ())),
            'engulfed_waits': sum(wait.get('engulfed_s') is not None for r in members
                                  for wait in r.get('field_waits') or ()),
            'safety_min_h_true': min(r['safety_min_h_true'] for r in members),
            'safety_violation_runs': sum(r['safety_violations'] > 0 for r in members),
            'safety_violation_runs_measured': sum(r['safety_violations_measured'] > 0
                                                  for r in members),
            'a_entry_runs': len(events.get('in A', ())),
            'collision_runs': len(events.get('collision', ())),
            'infeasible_share': gave_way['total'],
            'infeasible_by_constraint': {k: gave_way[k]
                                         for k in ('energy', 'safety', 'collision')},
            'controller_ms_median': statistics.median(r['controller_ms_median']
                                                      for r in members),
            'controller_ms_p95': statistics.median(r['controller_ms_p95'] for r in members),
            'wall_time_s': _stats([r['wall_time_s'] for r in members]),
            # Which runs to trace (``firefleet simulate ... --seed S --trace``).
            'seeds_by_event': events,
        })
    return {'baseline': None if baseline is None else {
                'peak_fire_area_m2': baseline['peak_fire_area_m2'],
                'extinction_time_s': baseline['extinction_time_s'],
                'burned_fraction': baseline['burned_fraction']},
            'groups': rows}


# What a reader of the study traces, by name in ``seeds_by_event``: the barriers broken,
# the failsafe's landings, the waits on the ground (each event's one test of a run, which
# tools/study_facts.py uses too).
EVENTS = {
    'E < E_min': lambda r: r['energy_violations'] > 0,
    'in A': lambda r: r['a_entries'] > 0,
    'collision': lambda r: r['collisions'] > 0,
    'forced landing': lambda r: bool(r.get('forced_landings')),
    'waited': lambda r: bool(r.get('field_waits')),
    # A run whose planner's wall-clock cap stopped a search depends on the machine's speed.
    'planner timed out': lambda r: bool(r.get('planner_timeouts')),
}


def _seeds_by_event(members: list[dict[str, Any]]) -> dict[str, list[int]]:
    """The seeds of the runs with each event, where any had it."""
    seeds = {name: sorted(r['seed'] for r in members if had(r))
             for name, had in EVENTS.items()}
    return {name: found for name, found in seeds.items() if found}


def format_seeds_by_event(summary: dict[str, Any]) -> str:
    """The seeds of the runs with each event, by (controller, size): the runs to trace."""
    lines = []
    for g in summary['groups']:
        events = g.get('seeds_by_event') or {}
        if events:
            listed = '; '.join(f'{name}: {" ".join(map(str, seeds))}'
                               for name, seeds in events.items())
            lines.append(f'{g["controller"]:>13} {g["drones"]:>3}  {listed}')
    if not lines:
        return ('no run broke E_min, entered A, collided, landed by the failsafe, waited '
                'or had a plan stopped by its time cap')
    return '\n'.join(['the runs by seed (one rerun alone is the same run: firefleet simulate '
                      '--controller C --drones N --seed S --trace T.csv)', *lines])


def _group(summary, controller, n):
    return next((g for g in summary['groups']
                 if g['controller'] == controller and g['drones'] == n), None)


def claims_table(summary: dict[str, Any]) -> str:
    """The paper's claims and the issue's requirements beside the measurements."""
    base = summary['baseline']
    # The paper's claims are about its two controllers; the clustered one has its own rows.
    groups = [g for g in summary['groups'] if g['controller'] in DEFAULT_CONTROLLERS]
    sizes = sorted({g['drones'] for g in summary['groups']})
    lines = ['| claim | criterion | measured | verdict |', '|---|---|---|---|']

    def add(claim, criterion, measured, ok):
        lines.append(f'| {claim} | {criterion} | {measured} | '
                     f'{"holds" if ok else "does not hold"} |')

    if base is not None:
        worse = [f'{g["controller"][:4]}. {g["drones"]}' for g in groups
                 if not g['peak_fire_area_m2']['mean'] < base['peak_fire_area_m2']]
        add('every team size reduces the fire area against the baseline',
            'mean peak A_f of every (controller, size) below the baseline\'s',
            f'baseline {base["peak_fire_area_m2"]:.2f} m²; not below: '
            f'{", ".join(worse) or "none"}', not worse)
    pairs = [(n, _group(summary, 'decentralized', n), _group(summary, 'centralized', n))
             for n in sizes]
    pairs = [(n, d, c) for n, d, c in pairs if d and c]
    if pairs:
        wins = [n for n, d, c in pairs
                if d['peak_fire_area_m2']['mean'] < c['peak_fire_area_m2']['mean']]
        add('decentralized beats centralized on peak fire area in nearly all team sizes',
            'mean peak lower in all sizes but at most one',
            f'lower at N = {wins} of {[n for n, _, _ in pairs]}',
            len(wins) >= len(pairs) - 1)
    dec = [g for g in groups if g['controller'] == 'decentralized']
    if len(dec) >= 2:
        first, last = dec[0], dec[-1]
        e0, e1 = first['extinction_time_s']['median'], last['extinction_time_s']['median']
        add('decentralized extinction time improves markedly with team size',
            f'median extinction at N = {last["drones"]} at least 25 % below N = '
            f'{first["drones"]} (unextinguished runs count as the run length)',
            f'{e0:.1f} s → {e1:.1f} s', e1 <= 0.75 * e0)
    bad_energy = sum(g['energy_violation_runs'] for g in groups)
    add('min E_i stays above E_min in all runs', 'no step with some E_i < E_min',
        f'{bad_energy} runs with a violation; lowest battery '
        f'{min(g["min_battery"] for g in groups):.3f}', bad_energy == 0)
    visits = min(g['min_charge_visits'] for g in groups)
    add('over several charge cycles (every drone charges at least twice in 50 s)',
        'fewest charging visits of any drone in any run ≥ 2', f'{visits}', visits >= 2)
    bad_safety = sum(g['safety_violation_runs'] for g in groups)
    bad_measured = sum(g['safety_violation_runs_measured'] for g in groups)
    entries = sum(g['a_entry_runs'] for g in groups)
    add('the spatial safety value stays ≥ 0 for the whole team in all runs',
        'no step with h < 0 on the TRUE positions',
        f'{bad_safety} runs with h < 0 (true), {bad_measured} on the positions the '
        f'controllers were given; {entries} runs with a drone truly inside A',
        bad_safety == 0)
    cen = [g for g in groups if g['controller'] == 'centralized']
    if len(cen) >= 2 and len(dec) >= 2:
        grow = cen[-1]['controller_ms_median'] / cen[0]['controller_ms_median']
        flat = dec[-1]['controller_ms_median'] / dec[0]['controller_ms_median']
        add('centralized time per step grows with N; decentralized stays flat',
            f'median ms ratio N = {cen[-1]["drones"]} / N = {cen[0]["drones"]}: centralized '
            f'> 1.5, decentralized < 1.5',
            f'centralized ×{grow:.2f}, decentralized ×{flat:.2f}', grow > 1.5 and flat < 1.5)
    ten = _group(summary, 'decentralized', 10)
    if ten is not None and base is not None:
        peak, ext = ten['peak_fire_area_m2']['mean'], ten['extinction_time_s']['median']
        add('(issue) decentralized, 10 drones: at least halves the peak and puts the fire out '
            'before the uncontrolled burn-down',
            f'mean peak ≤ half the baseline\'s; median extinction < {base["extinction_time_s"]} s',
            f'peak {peak:.2f} m², extinction {ext:.1f} s',
            peak <= 0.5 * base['peak_fire_area_m2'] and ext < base['extinction_time_s'])
    share = max(g['infeasible_share'] for g in groups)
    add('(issue) fewer than 1 % of controller steps infeasible',
        'share of solved steps where a constraint gave way, worst (controller, size)',
        f'{100 * share:.2f} %', share < 0.01)
    coll = sum(g['collision_runs'] for g in groups)
    add('(ours) no collisions', 'no step with two drones in the air closer than 0.5 m',
        f'{coll} runs with a collision', coll == 0)
    everyone = summary['groups']           # every controller's vehicles have the failsafe
    down = sum(g['forced_landing_runs'] for g in everyone)
    engulfed = sum(g['engulfed_landings'] for g in everyone)
    lowest = min(g['min_battery'] for g in everyone)
    add('(ours) where the energy barrier fails, the drone lands outside the fire before its '
        'battery runs out', 'no battery at 0; no drone grounded by the battery failsafe '
        'later reached by A', f'{down} runs with a forced landing, {engulfed} of the '
        f'grounded drones reached by A; lowest battery {lowest:.3f}',
        lowest > 0.0 and engulfed == 0)
    waits = sum(g.get('field_wait_runs', 0) for g in everyone)
    reached = sum(g.get('engulfed_waits', 0) for g in everyone)
    add('(ours) a drone waiting on the ground while its way home is closed is never reached '
        'by A', 'no drone landed to wait (energy.wait_when_cut_off) in A while down',
        f'{waits} runs with a wait, {reached} waiting drones reached by A', reached == 0)
    _clustered_claims(summary, sizes, add)
    return '\n'.join(lines) + '\n'


def _clustered_claims(summary: dict[str, Any], sizes: list[int], add) -> None:
    """The issue's optional item: the paper's suggested improvement against the
    decentralized controller, and its own safety record."""
    pairs = [(n, _group(summary, 'clustered', n), _group(summary, 'decentralized', n))
             for n in sizes]
    pairs = [(n, k, d) for n, k, d in pairs if k and d]
    if not pairs:
        return
    lower = [n for n, k, d in pairs
             if k['peak_fire_area_m2']['mean'] < d['peak_fire_area_m2']['mean']]
    faster = [n for n, k, d in pairs
              if k['extinction_time_s']['median'] <= d['extinction_time_s']['median']]
    add('(issue) coordination in the suppression phase (clustered, the paper\'s suggestion) '
        'improves on the decentralized controller',
        'mean peak lower and median extinction no later at every size',
        f'peak lower at N = {lower}, extinction no later at N = {faster}, of '
        f'{[n for n, _, _ in pairs]}', len(lower) == len(faster) == len(pairs))
    mine = [g for g in summary['groups'] if g['controller'] == 'clustered']
    energy = sum(g['energy_violation_runs'] for g in mine)
    safety = sum(g['safety_violation_runs'] for g in mine)
    coll = sum(g['collision_runs'] for g in mine)
    share = max(g['infeasible_share'] for g in mine)
    add('(ours) the clustered controller keeps the barriers',
        'no run with E < E_min, h < 0 (true) or a collision; < 1 % of steps infeasible',
        f'{energy} runs E < E_min, {safety} runs h < 0, {coll} runs with a collision; '
        f'worst {100 * share:.2f} % infeasible',
        energy == safety == coll == 0 and share < 0.01)


def plot_fig4(runs: list[dict[str, Any]], folder: Path) -> None:
    import matplotlib
    matplotlib.use('Agg')
    import matplotlib.pyplot as plt

    baseline = next((r for r in runs if r['controller'] == 'none'), None)
    teams = [r for r in runs if r['controller'] != 'none']
    sizes = sorted({r['drones'] for r in teams})
    controllers = [c for c in CONTROLLERS if any(r['controller'] == c for r in teams)]
    colours = plt.cm.viridis(np.linspace(0.0, 0.9, max(len(sizes), 1)))
    styles = {'decentralized': '-', 'centralized': '--', 'clustered': ':'}

    def panel(key, name, ylabel, reduce, title):
        fig, axes = plt.subplots(1, len(controllers), figsize=(5.5 * len(controllers), 3.8),
                                 dpi=110, sharey=True, squeeze=False)
        for ax, controller in zip(axes[0], controllers):
            for colour, n in zip(colours, sizes):
                members = [r for r in teams if r['controller'] == controller and
                           r['drones'] == n]
                if not members:
                    continue
                t = np.array(members[0]['series']['time_s'])
                data = np.array([r['series'][key] for r in members])
                centre, low, high = reduce(data)
                ax.plot(t, centre, color=colour, ls=styles[controller], label=f'N = {n}')
                if low is not None:
                    ax.fill_between(t, low, high, color=colour, alpha=0.15, lw=0)
            if key == 'fire_area_m2' and baseline is not None:
                ax.plot(baseline['series']['time_s'], baseline['series']['fire_area_m2'],
                        color='tab:red', lw=1.2, label='no drones')
            if key.startswith('battery'):
                ax.axhline(0.1, color='k', ls=':', lw=0.8)
            if key == 'h_true_min':
                ax.axhline(0.0, color='k', ls=':', lw=0.8)
            ax.set_title(f'{controller}')
            ax.set_xlabel('time [s]')
            ax.grid(alpha=0.3)
        axes[0][0].set_ylabel(ylabel)
        axes[0][-1].legend(fontsize=8)
        fig.suptitle(title, fontsize=10)
        fig.tight_layout()
        fig.savefig(folder / name)
        plt.close(fig)

    mean_std = lambda d: (d.mean(0), d.mean(0) - d.std(0), d.mean(0) + d.std(0))
    lowest = lambda d: (d.min(0), None, None)
    panel('fire_area_m2', 'fig4_a_fire_area.png', 'active fire area $A_f$ [m$^2$]',
          mean_std, '(a) fire area, mean ± std over seeds')
    panel('battery_mean', 'fig4_b_mean_battery.png', 'mean battery', mean_std,
          '(b) team-mean battery, mean ± std over seeds')
    panel('battery_min', 'fig4_c_min_battery.png', 'min battery', lowest,
          '(c) lowest battery of the team, lowest over seeds')
    panel('h_true_min', 'fig4_d_min_safety.png', 'spatial safety $h$ (true positions)',
          lowest, '(d) team spatial safety on the true positions, lowest over seeds')

    fig, ax = plt.subplots(figsize=(5.5, 3.8), dpi=110)
    for controller in controllers:
        med, p95 = [], []
        for n in sizes:
            members = [r for r in teams if r['controller'] == controller and r['drones'] == n]
            med.append(statistics.median(r['controller_ms_median'] for r in members))
            p95.append(statistics.median(r['controller_ms_p95'] for r in members))
        ax.errorbar(sizes, med, yerr=[np.zeros(len(sizes)), np.array(p95) - np.array(med)],
                    marker='o', capsize=3, ls=styles[controller], label=controller)
    ax.set_xlabel('team size N')
    ax.set_ylabel('controller time per step [ms]')
    ax.set_title('(e) median per call (bar: to the p95); decentralized: per drone',
                 fontsize=9)
    ax.grid(alpha=0.3)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(folder / 'fig4_e_controller_time.png')
    plt.close(fig)


def format_summary_table(summary: dict[str, Any]) -> str:
    lines = []
    base = summary['baseline']
    if base is not None:
        lines.append(f'baseline (no drones): peak {base["peak_fire_area_m2"]:.2f} m², '
                     f'extinction {base["extinction_time_s"]} s')
    lines.append(f'{"controller":>13} {"N":>3} {"runs":>4} {"peak m2":>8} {"ext s":>6} '
                 f'{"out":>4} {"min E":>6} {"E-runs":>6} {"down":>4} {"wait":>4} '
                 f'{"visits":>6} '
                 f'{"h<0 runs":>8} {"coll":>4} {"infeas %":>8} {"ms":>6} {"sim s":>6}')
    for g in summary['groups']:
        lines.append(
            f'{g["controller"]:>13} {g["drones"]:>3} {g["runs"]:>4} '
            f'{g["peak_fire_area_m2"]["mean"]:>8.2f} {g["extinction_time_s"]["median"]:>6.1f} '
            f'{g["extinguished_runs"]:>4} {g["min_battery"]:>6.3f} '
            f'{g["energy_violation_runs"]:>6} {g["forced_landing_runs"]:>4} '
            f'{g.get("field_wait_runs", 0):>4} {g["min_charge_visits"]:>6} '
            f'{g["safety_violation_runs"]:>8} {g["collision_runs"]:>4} '
            f'{100 * g["infeasible_share"]:>8.2f} {g["controller_ms_median"]:>6.2f} '
            f'{g["wall_time_s"]["mean"]:>6.1f}')
    lines.append('(ext s: median extinction, unextinguished runs count as the run length; '
                 'out: runs extinguished; E-runs: runs with E < E_min; down: runs with a '
                 'landing by the battery failsafe; wait: runs where a drone waited on the '
                 'ground, its way home closed; visits: fewest charging '
                 'visits of a drone; h<0 runs: true positions; coll: runs with a collision)')
    return '\n'.join(lines)


def default_workers() -> int:
    return max(1, os.cpu_count() or 1)

