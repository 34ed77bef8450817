"""The batch simulator with a team in the loop, and the study built on it."""

import csv
import dataclasses
import json
import math
import types

import numpy as np
import pytest

from fire_env.fire_model import FireField
from fire_env.params import ParameterError
from fire_env.regions import fire_area_m2
from firefleet import study
from firefleet.cli import main
from firefleet.run_trace import COLUMNS, home_cut
from firefleet.scenario import dump_scenario, load_scenario
from firefleet.simulate import TeamTimeline, _team_summary, airborne_collisions_3d, simulate

SHORT_S = 2.0


def without_timings(run):
    """The summary as JSON, less the wall times (which differ from run to run)."""
    for key in ('wall_time_s', 'controller_ms_median', 'controller_ms_p95',
                'planner_ms_median', 'planner_s_total'):
        run.pop(key)
    run['series'].pop('controller_ms')
    return json.dumps(run, sort_keys=True)


def test_the_same_seed_gives_the_same_summary_and_other_seeds_differ(paper):
    runs = [simulate(paper, 'decentralized', 2, seed, SHORT_S) for seed in (1, 1, 2)]
    assert without_timings(runs[0]) == without_timings(runs[1])
    assert runs[0]['series']['battery'] != runs[2]['series']['battery']


def test_a_run_is_the_same_whichever_runs_came_before_it_in_the_process(paper):
    # A study's worker runs many seeds in one process; each plan reseeds OMPL from the run's
    # seed, the drone and the plan's number, so rerunning one seed gives its row again.
    # (15 s: long enough for the plans to matter; before per-plan seeds, these two differed.)
    first = without_timings(simulate(paper, 'decentralized', 2, 3, 15.0))
    simulate(paper, 'decentralized', 2, 4, 15.0)
    assert without_timings(simulate(paper, 'decentralized', 2, 3, 15.0)) == first


def test_none_reproduces_the_fire_alone(paper):
    summary = simulate(paper, 'none', duration_s=SHORT_S)
    field = FireField(paper.grid, paper.fire, paper.wind())
    areas = [fire_area_m2(field.temperature, paper.regions, paper.grid)]
    for _ in range(int(round(SHORT_S / paper.run.dt_s))):
        field.advance(paper.run.dt_s)
        areas.append(fire_area_m2(field.temperature, paper.regions, paper.grid))
    assert summary['series']['fire_area_m2'] == areas
    assert summary['drones'] == 0


def test_a_short_two_drone_run_holds_the_fire_back_safely(paper):
    duration = 15.0
    team = simulate(paper, 'decentralized', 2, 1, duration)
    alone = simulate(paper, 'none', duration_s=duration)
    assert team['series']['fire_area_m2'][-1] < 0.8 * alone['series']['fire_area_m2'][-1]
    assert team['energy_violations'] == 0 and team['min_battery'] > paper.energy.min_energy
    assert team['a_entries'] == 0 and team['collisions'] == 0
    # The barrier is a continuous-time condition met at 20 Hz, with the front's rate known one
    # step late: on the positions the controllers had, h dips below 0 by less than ε here
    # (the study counts such steps; docs/results.md).
    assert min(team['series']['h_measured']) > -2.0 * paper.controller.safety_epsilon
    assert team['infeasible_steps']['share'] < 0.05
    assert len(team['series']['battery']) == len(team['series']['time_s'])


def test_collisions_are_counted_in_3d_among_drones_in_the_air(paper):
    xy = np.array([[1.0, 1.0], [1.0, 1.0], [1.3, 1.0], [-1.2, -1.2], [-1.1, -1.2]])
    z = np.array([2.0, 3.0, 2.1, 0.0, 0.0])
    pairs = airborne_collisions_3d(xy, z, [False] * 5, paper)
    # 0 and 1 are a layer apart; 0 and 2 are 0.32 m apart; 3 and 4 are over C.
    assert [(i, j) for i, j, _ in pairs] == [(0, 2)]
    assert pairs[0][2] == pytest.approx(np.hypot(0.3, 0.1))
    assert airborne_collisions_3d(xy, z, [False, False, True, False, False], paper) == []


def test_a_battery_not_heard_yet_neither_hides_the_lowest_nor_counts_as_a_violation(paper):
    """The mission monitor's rows hold NaN for a drone it has not heard from yet."""
    nan = float('nan')
    team = TeamTimeline(battery=[[nan, 0.65], [0.64, 0.05], [0.63, 0.5]], h_true=[0.1] * 3,
                        h_measured=[0.1] * 3, charge_visits=[0, 0])
    summary = _team_summary(team, paper)
    assert summary['min_battery'] == pytest.approx(0.05)
    assert summary['energy_violations'] == 1
    unheard = TeamTimeline(battery=[[nan, nan]], h_true=[0.1], h_measured=[0.1],
                           charge_visits=[0, 0])
    assert _team_summary(unheard, paper)['min_battery'] is None


def test_a_drone_flying_home_under_a_teammate_in_transit_flies_on_beneath_it(paper):
    """The batch team flies the layers as the vehicles over DDS do: a drone committing to fly
    home right under a teammate in the transit layer does not climb while that teammate is
    within d_c (the gate), is not pushed out from under it, and flies on home beneath it,
    a layer apart; the two never meet in 3-D and both reach C."""
    from firefleet.team import TeamRun
    from uav_density_controller.energy import VehicleEnergy
    from uav_density_controller.layers import TRANSIT_ALTITUDE_M, WORKING_ALTITUDE_M
    run = TeamRun(paper, 2, 'decentralized', seed=1,
                  start=np.array([[0.5, -1.5], [0.3, -1.3]]))
    run.vehicles = [VehicleEnergy(0.8, 0.0, False), VehicleEnergy(0.8, 0.0, False)]
    run.altitude[1] = TRANSIT_ALTITUDE_M       # already up there, flying home to refill
    radius = paper.controller.collision_radius_m
    centre = np.asarray(paper.charger.center_m)
    start_gap = float(np.hypot(*(run.position[0] - centre)))
    held_steps = 0
    for k in range(120):
        below = run.altitude[0]
        run.step()
        if all(v.docked for v in run.vehicles):
            break
        gap = np.hypot(*(run.measured[0] - run.measured[1]))   # as this step measured them
        if run.altitude[1] > TRANSIT_ALTITUDE_M - 0.5 and gap < radius:
            held_steps += 1
            assert run.altitude[0] <= max(below, WORKING_ALTITUDE_M) + 1e-9   # no climb
        assert not airborne_collisions_3d(run.position, run.altitude,
                                          [v.docked for v in run.vehicles], paper)
    assert held_steps > 5
    assert all(v.docked for v in run.vehicles), 'both drones reach C'
    # Flying on beneath the teammate at full speed, not pushed aside: the straight line to
    # C's rim, and half a second to spare (pushed out from under it, it took a second more).
    straight_s = (start_gap - paper.charger.radius_m) / paper.controller.max_speed_mps
    assert (k + 1) * paper.run.dt_s <= straight_s + 0.5


@pytest.mark.parametrize('controller', ['decentralized', 'centralized'])
def test_two_drones_docked_side_by_side_take_off_one_at_a_time(paper, controller):
    """Two drones that dock together (out of water, one flying home beneath the other) sit
    still on their pads, and leave them one at a time: the second waits until the first has
    flown d_c clear, so the two never meet rising out of C."""
    from firefleet.team import TeamRun
    from uav_density_controller.energy import VehicleEnergy
    from uav_density_controller.layers import TRANSIT_ALTITUDE_M
    run = TeamRun(paper, 2, controller, seed=1, start=np.array([[0.5, -1.5], [0.3, -1.3]]))
    run.vehicles = [VehicleEnergy(0.8, 0.0, False), VehicleEnergy(0.8, 0.0, False)]
    run.altitude[1] = TRANSIT_ALTITUDE_M
    radius = paper.controller.collision_radius_m
    was_docked, pads, left, gap_at_second = [False, False], [None, None], [None, None], None
    for k in range(400):
        run.step()
        docked = [v.docked for v in run.vehicles]
        assert not airborne_collisions_3d(run.position, run.altitude, docked, paper)
        for i in range(2):
            if docked[i] and was_docked[i]:
                assert np.array_equal(run.position[i], pads[i]), 'a drone on its pad is still'
            if docked[i] and not was_docked[i]:
                pads[i] = run.position[i].copy()
            if was_docked[i] and not docked[i]:
                left[i] = k
                if left[1 - i] is not None:
                    gap_at_second = float(np.hypot(*(run.measured[i] - run.measured[1 - i])))
        was_docked = docked
        if None not in left:
            break
    assert all(p is not None for p in pads), 'both drones docked'
    assert float(np.hypot(*(pads[0] - pads[1]))) < radius, 'side by side: the case tested'
    assert None not in left and left[0] != left[1], 'both left, not in the same step'
    assert gap_at_second >= radius * 0.9      # the first had flown clear (noisy estimates)


def test_the_centralized_team_runs_and_reports_per_team_steps(paper):
    team = simulate(paper, 'centralized', 3, 1, SHORT_S)
    assert team['solved_steps'] == int(round(SHORT_S / paper.run.dt_s))
    assert team['controller_ms_median'] > 0


def test_the_summary_says_how_much_planning_the_run_did(paper):
    run = simulate(paper, 'decentralized', 2, 1, SHORT_S)
    # Every drone plans at the start, and again at least every replan period.
    assert run['planner_plans'] >= 2
    assert 0.0 < run['planner_s_total'] < run['wall_time_s']
    assert run['planner_ms_median'] > 0.0
    assert run['planner_timeouts'] == 0         # every search ran to its iterations or a path
    from firefleet.bench import bench_study, format_study_table
    short = dataclasses.replace(paper, run=dataclasses.replace(paper.run, duration_s=0.5))
    result = bench_study(short, sizes=(2,), seeds_per_size=1)
    printed = format_study_table(result)
    row = result['rows'][0]
    assert row['planner_plans'] >= 2 and 'plan s' in printed
    assert f'{row["planner_s_total"]:.2f}' in printed


def test_the_trace_has_a_row_per_drone_and_step_that_matches_the_summary(tmp_path, capsys):
    """``simulate --trace``: what each drone was, believed and decided, every step; the same
    run as without it (the observer reads, it does not act)."""
    trace, report = tmp_path / 'run.csv', tmp_path / 'run.json'
    args = ['simulate', '--controller', 'decentralized', '--drones', '2', '--seed', '5',
            '--duration', '3']
    assert main(args + ['--trace', str(trace), '--json', str(report)]) == 0
    assert f'{trace} (122 rows)' in capsys.readouterr().out
    with open(trace, newline='') as f:
        rows = list(csv.DictReader(f))
    summary = json.loads(report.read_text())
    assert tuple(rows[0]) == COLUMNS and len(rows) == 2 * 61 == summary['trace']['rows']
    assert [r['time_s'] for r in rows[:4]] == ['0.00', '0.00', '0.05', '0.05']
    assert rows[0]['status'] == '' and rows[2]['status'] != ''    # no decision at launch
    assert {r['home_cut'] for r in rows} == {'0'}                  # a small fire, far off
    energies = [float(r['energy']) for r in rows]
    assert min(energies) == pytest.approx(summary['min_battery'], abs=1e-6)
    # True and estimated positions differ by the localisation error, a few sigma at most.
    gaps = [math.hypot(float(r['x_m']) - float(r['x_est_m']),
                       float(r['y_m']) - float(r['y_est_m'])) for r in rows[2:]]
    assert 0.0 < max(gaps) < 5 * 0.15
    # Docked drones have no h_E (nan inside C): an empty cell, never the text 'nan'.
    assert all(r['h_energy'] == '' for r in rows if r['docked'] == '1')
    assert not any('nan' in value for r in rows for value in r.values())
    assert main(args + ['--json', str(tmp_path / 'plain.json')]) == 0
    plain = json.loads((tmp_path / 'plain.json').read_text())
    summary.pop('trace')
    assert without_timings(plain) == without_timings(summary)
    sampled = tmp_path / 'sampled.csv'
    assert main(args + ['--trace', str(sampled), '--trace-every', '0.5']) == 0
    with open(sampled, newline='') as f:
        times = sorted({r['time_s'] for r in csv.DictReader(f)}, key=float)
    assert times == ['0.00', '0.50', '1.00', '1.50', '2.00', '2.50', '3.00']
    assert main(args + ['--trace', str(sampled), '--trace-every', '0']) == 2
    assert '--trace-every must be finite and > 0' in capsys.readouterr().err
    assert main(args + ['--trace', str(report / 'run.csv')]) == 2     # a file, not a folder
    assert f"--trace '{report / 'run.csv'}': cannot write it" in capsys.readouterr().err


def test_the_trace_says_when_the_fire_has_cut_a_drone_off_from_the_charger(paper):
    """``home_cut``: A separates the drone from C's centre (a ring of fire round C), and
    nothing else does (a fire beside the way home, no fire)."""
    g, (cx, cy) = paper.grid, paper.charger.center_m
    xs, ys = np.meshgrid(g.x_centres, g.y_centres)
    r = np.hypot(xs - cx, ys - cy)
    temperature = np.full(g.shape, paper.fire.ambient_temperature_K)
    ring = temperature.copy()
    ring[(r > 0.9) & (r < 1.1)] = 1000.0
    run = types.SimpleNamespace(scenario=paper,
                                position=np.array([[cx + 0.3, cy], [cx + 1.5, cy + 0.2]]))
    assert home_cut(run, types.SimpleNamespace(temperature=ring)) == [False, True]
    assert home_cut(run, types.SimpleNamespace(temperature=temperature)) == [False, False]
    beside = temperature.copy()
    beside[(r > 0.9) & (r < 1.1) & (ys > cy + 0.5)] = 1000.0        # a quarter of the ring
    assert home_cut(run, types.SimpleNamespace(temperature=beside)) == [False, False]


def test_bad_simulate_arguments_are_refused(paper, capsys):
    with pytest.raises(ValueError, match='controller'):
        simulate(paper, 'swarm')
    with pytest.raises(SystemExit):
        main(['simulate', '--controller', 'decentralized', '--drones', '0'])
    assert 'must be >= 1' in capsys.readouterr().err


def test_the_study_resumes_without_redoing_finished_runs(tmp_path):
    out = str(tmp_path / 'study')
    overrides = ['run.duration_s=0.5']
    first = study.run_study('paper', overrides, (1, 2), 2, 1, out, progress=False)
    assert first == {'runs': 9, 'done': 9, 'skipped': 0, 'other_code': 0}
    stamps = {p.name: p.stat().st_mtime_ns for p in (tmp_path / 'study' / 'runs').iterdir()}
    (tmp_path / 'study' / 'runs' / 'centralized-n2-s1001.json').unlink()
    again = study.run_study('paper', overrides, (1, 2), 2, 1, out, progress=False)
    assert again == {'runs': 9, 'done': 1, 'skipped': 8, 'other_code': 0}
    for p in (tmp_path / 'study' / 'runs').iterdir():
        if p.name != 'centralized-n2-s1001.json':
            assert p.stat().st_mtime_ns == stamps[p.name]
    summary = study.report(out)
    assert {(g['controller'], g['drones']) for g in summary['groups']} == {
        ('centralized', 1), ('centralized', 2), ('decentralized', 1), ('decentralized', 2)}
    rows = (tmp_path / 'study' / 'runs.csv').read_text().splitlines()
    assert len(rows) == 1 + 9
    for name in ('fig4_a_fire_area.png', 'fig4_b_mean_battery.png', 'fig4_c_min_battery.png',
                 'fig4_d_min_safety.png', 'fig4_e_controller_time.png', 'claims.md',
                 'summary.json'):
        assert (tmp_path / 'study' / name).stat().st_size > 0
    claims = (tmp_path / 'study' / 'claims.md').read_text()
    assert 'holds' in claims and 'baseline' in claims


def test_the_study_resumes_only_on_the_parameters_its_runs_were_made_with(tmp_path):
    out = tmp_path / 'study'
    short = ['run.duration_s=0.5']
    study.run_study('paper', short, (1,), 1, 1, str(out), ('decentralized',), progress=False)
    # The record is the scenario itself, every parameter resolved.
    recorded = load_scenario(str(out / study.SCENARIO_FILE))
    assert dump_scenario(recorded) == dump_scenario(load_scenario('paper', short))
    stamps = {p.name: p.stat().st_mtime_ns for p in (out / 'runs').iterdir()}
    with pytest.raises(ParameterError, match=r'fire\.spray_cooling_K: 4800\.0 there, 9600\.0 now'):
        study.run_study('paper', [*short, 'fire.spray_cooling_K=9600'], (1,), 1, 1, str(out),
                        ('decentralized',), progress=False)
    with pytest.raises(ParameterError, match=r'run\.duration_s: 0\.5 there, 50\.0 now'):
        study.run_study('paper', [], (1,), 1, 1, str(out), ('decentralized',), progress=False)
    assert {p.name: p.stat().st_mtime_ns for p in (out / 'runs').iterdir()} == stamps
    # The same parameters spelt out are the same study: nothing is redone.
    same = study.run_study('paper', [*short, 'fire.spray_cooling_K=4800'], (1,), 1, 1,
                           str(out), ('decentralized',), progress=False)
    assert same == {'runs': 2, 'done': 0, 'skipped': 2, 'other_code': 0}
    # Runs of other code (the record's digest not this code's) are resumed, and said to be.
    record = out / study.SCENARIO_FILE
    assert record.read_text().startswith(f'# code: {study.code_digest()} ')
    record.write_text(record.read_text().replace(study.code_digest(), '0' * 12, 1))
    assert study.run_study('paper', short, (1,), 1, 1, str(out), ('decentralized',),
                           progress=False)['other_code'] == 1
    (out / study.SCENARIO_FILE).unlink()
    with pytest.raises(ParameterError, match='holds runs but no scenario.yaml'):
        study.run_study('paper', short, (1,), 1, 1, str(out), ('decentralized',),
                        progress=False)


def test_the_study_lists_the_seeds_of_the_runs_that_broke_a_barrier(tmp_path):
    out = tmp_path / 'study'
    study.run_study('paper', ['run.duration_s=0.5'], (2,), 2, 1, str(out), ('decentralized',),
                    progress=False)
    assert study.format_seeds_by_event(study.report(str(out))).startswith('no run broke')
    run = out / 'runs' / 'decentralized-n2-s1001.json'
    broken = json.loads(run.read_text())
    assert broken['planner_timeouts'] == 0
    broken.update(energy_violations=4, collisions=1, planner_timeouts=2)
    run.write_text(json.dumps(broken))
    summary = study.report(str(out))
    assert summary['groups'][0]['seeds_by_event'] == {'E < E_min': [1001], 'collision': [1001],
                                                      'planner timed out': [1001]}
    assert ('decentralized   2  E < E_min: 1001; collision: 1001; planner timed out: 1001'
            in study.format_seeds_by_event(summary))
    with open(out / 'runs.csv', newline='') as f:
        column = {(row['controller'], row['seed']): row['planner_timeouts']
                  for row in csv.DictReader(f)}
    assert column == {('decentralized', '1000'): '0', ('decentralized', '1001'): '2',
                      ('none', '0'): ''}


def test_the_study_command_prints_the_seeds_under_its_table_and_writes_them(tmp_path, capsys):
    out, written = tmp_path / 'study', tmp_path / 'study.json'
    assert main(['study', '--sizes', '2', '--seeds', '1', '--controllers', 'decentralized',
                 '--set', 'run.duration_s=0.5', '--workers', '1', '--no-progress',
                 '--out', str(out), '--json', str(written)]) == 0
    printed = capsys.readouterr().out
    table_end = printed.index('(ext s: median extinction')
    assert printed.index('no run broke E_min', table_end) < printed.index('| claim |')
    assert json.loads(written.read_text())['groups'][0]['seeds_by_event'] == {}


def test_the_study_command_reports_the_runs_it_asked_for(tmp_path, capsys):
    out, written = tmp_path / 'study', tmp_path / 'study.json'
    common = ['study', '--seeds', '1', '--controllers', 'decentralized', '--set',
              'run.duration_s=0.5', '--workers', '1', '--no-progress', '--out', str(out)]
    assert main([*common, '--sizes', '1,2']) == 0
    capsys.readouterr()
    assert main([*common, '--sizes', '2', '--json', str(written)]) == 0
    printed, said = capsys.readouterr()
    assert ('2 runs: 0 run now, 2 already finished; results in '
            f'{out} (1 other runs there left out of this report)') in printed
    summary = json.loads(written.read_text())
    assert [(g['controller'], g['drones']) for g in summary['groups']] == [('decentralized', 2)]
    assert summary['runs'] == {'runs': 2, 'done': 0, 'skipped': 2, 'other_code': 0,
                               'other': 1}
    assert 'other code' not in said
    record = out / study.SCENARIO_FILE
    record.write_text(record.read_text().replace(study.code_digest(), '0' * 12, 1))
    assert main([*common, '--sizes', '2']) == 0
    assert (f'warning: the runs already in {out} were made by other code'
            in capsys.readouterr().err)
    with open(out / 'runs.csv', newline='') as f:
        assert sorted(row['drones'] for row in csv.DictReader(f)) == ['0', '2']


@pytest.mark.parametrize('args, message', [
    (['--seeds', '0'], 'must be >= 1'),
    (['--sizes', '0'], 'expected positive integers'),
    (['--workers', '0'], 'must be >= 1'),
    (['--controllers', 'swarm'], 'invalid choice'),
])
def test_bad_study_arguments_give_clear_errors(tmp_path, capsys, args, message):
    with pytest.raises(SystemExit):
        main(['study', '--out', str(tmp_path), *args])
    assert message in capsys.readouterr().err


def test_the_plan_has_the_baseline_once_and_every_combination():
    runs = study.plan_runs((2, 4), 3, ('decentralized', 'centralized'), 1000)
    assert runs[0] == ('none', 0, 0) and len(runs) == 1 + 2 * 2 * 3
    assert ('centralized', 4, 1002) in runs
    with pytest.raises(ParameterError, match='--seeds'):
        study.plan_runs((2,), 0)
