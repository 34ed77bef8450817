"""The firefleet command line, run as a user runs it (the installed console script)."""

import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

FIREFLEET = str(Path(sys.executable).parent / 'firefleet')


def firefleet(*args, check=True):
    result = subprocess.run([FIREFLEET, *args], capture_output=True, text=True, timeout=120)
    if check and result.returncode != 0:
        raise AssertionError(f'firefleet {" ".join(args)} failed:\n{result.stderr}')
    return result


def test_scenario_prints_every_parameter_with_units():
    out = firefleet('scenario').stdout
    assert 'fire.diffusivity_m2ps' in out and 'm^2/s' in out
    assert 'regions.unsafe_K' in out and 'grid.cell_m' in out


def test_scenario_json_and_yaml_agree(tmp_path):
    rows = json.loads(firefleet('scenario', '--json').stdout)['parameters']
    values = {r['name']: r['value'] for r in rows}
    assert values['grid.side_m'] == 4.0 and values['fire.ignition_x_m'] == [-0.3, -0.1, 0.5]
    yaml_file = tmp_path / 'resolved.yaml'
    yaml_file.write_text(firefleet('scenario', '--yaml').stdout)
    again = json.loads(firefleet('scenario', '--scenario', str(yaml_file), '--json').stdout)
    assert {r['name']: r['value'] for r in again['parameters']} == values


def test_simulate_writes_the_summary_and_the_fire_area_series(tmp_path):
    out = tmp_path / 'run.json'
    plot = tmp_path / 'area.png'
    printed = firefleet('simulate', '--controller', 'none', '--duration', '10',
                        '--json', str(out), '--plot', str(plot)).stdout
    summary = json.loads(out.read_text())
    for key in ('extinction_time_s', 'peak_fire_area_m2', 'peak_time_s', 'burned_fraction'):
        assert key in summary and key in printed
    assert summary['extinction_time_s'] is None          # 10 s is too short for this fire
    series = summary['series']
    assert len(series['time_s']) == len(series['fire_area_m2']) == 201
    assert series['time_s'][-1] == pytest.approx(10.0)
    assert max(series['fire_area_m2']) == summary['peak_fire_area_m2']
    assert plot.read_bytes()[:8] == b'\x89PNG\r\n\x1a\n'


def test_bench_fire_prints_and_writes_the_same_figures(tmp_path):
    out = tmp_path / 'bench.json'
    printed = firefleet('bench', 'fire', '--sizes', '40,60', '--simulated-s', '0.5',
                        '--json', str(out)).stdout
    result = json.loads(out.read_text())
    assert [(r['grid'], r['sprays']) for r in result['rows']] == [
        ('40x40', 0), ('40x40', 10), ('60x60', 0), ('60x60', 10)]
    for row in result['rows']:
        assert row['grid'] in printed
        assert row['ms_per_step_median'] > 0 and row['substeps_per_step'] >= 1
        assert f'{row["ms_per_step_median"]:.3f}' in printed


@pytest.mark.parametrize('args,message', [
    (('scenario', '--scenario', 'no_such'), 'neither a file nor a shipped scenario'),
    (('simulate', '--controller', 'magic'), "invalid choice: 'magic'"),
    (('simulate', '--duration', 'nan'), 'expected a finite number > 0'),
    (('bench', 'fire', '--sizes', '40,x'), 'expected positive integers'),
    (('simulate', '--set', 'fire.diffusivity_m2ps=-1'), 'fire.diffusivity_m2ps must be >= 0'),
    (('mission', '--domain-id', '233'), 'must be <= 232'),
    (('faults', '--domain-id', '230'), '--domain-id 230: its 11 cases would use domains up to '
                                       '240'),
    (('faults', '--realtime-priority', '-1'), 'expected an int from 0 (off) to 99'),
    (('bench', 'mission', '--realtime-priority', '1.5'), 'expected an int from 0 (off) to 99'),
])
def test_bad_arguments_fail_cleanly(args, message):
    result = firefleet(*args, check=False)
    assert result.returncode == 2
    assert message in result.stderr
    assert 'Traceback' not in result.stderr


def test_a_bad_scenario_file_is_reported_by_parameter_name(tmp_path):
    bad = tmp_path / 'bad.yaml'
    bad.write_text('/**:\n  ros__parameters:\n    fire:\n      diffusivity_m2ps: -1.0\n')
    result = firefleet('simulate', '--scenario', str(bad), check=False)
    assert result.returncode == 2
    assert 'fire.diffusivity_m2ps must be >= 0' in result.stderr


def test_bench_controller_prints_and_writes_both_solvers(tmp_path):
    # 15 steps: the formation's centre drone has its four neighbours once it has taken off.
    out = tmp_path / 'controller.json'
    printed = firefleet('bench', 'controller', '--steps', '15', '--grids', '40',
                        '--team-sizes', '2', '--json', str(out)).stdout
    rows = json.loads(out.read_text())['rows']
    assert {(r['program'], r['solver']) for r in rows} == {
        ('decentralized', 'clarabel'), ('centralized', 'clarabel'),
        ('decentralized', 'osqp'), ('centralized', 'osqp')}
    formation = [r for r in rows if r.get('formation')]
    assert len(formation) == 2
    # The formation times the paper's step, not a relaxed one: its neighbours sit outside
    # the collision barrier (with the 0.8 m arm of before, d_c + δ_c itself, one step of
    # these 15 had its collision row give way).
    assert all(r['gave_way_share']['collision'] == 0.0 for r in formation)
    for r in rows:
        assert r['steps_timed'] > 0
        assert r['ms_median'] > 0 and 0.0 <= r['infeasible_share'] <= 1.0
        assert f'{r["ms_median"]:.3f}' in printed


def test_the_formation_benchmark_refuses_a_collision_barrier_beyond_the_detection_radius():
    # No arm puts four neighbours in range and outside the barrier: refused by name, not
    # benchmarked as a formation that never forms.
    from fire_env.params import ParameterError
    from firefleet.bench import bench_controller
    from firefleet.scenario import load_scenario
    scenario = load_scenario('paper', ['controller.collision_radius_m=1.2'])
    with pytest.raises(ParameterError, match='sensing.detection_radius_m'):
        bench_controller(scenario, steps=2, sizes=(2,), grids=(40,), solvers=('clarabel',))


def test_a_controller_row_with_no_step_timed_says_so_instead_of_failing():
    from firefleet.bench import _summarise, format_controller_table
    row = {'program': 'decentralized', 'solver': 'clarabel', 'grid': '40x40', 'drones': 5,
           'formation': 'centre last', 'min_battery': 0.5, **_summarise([], [])}
    assert row['steps_timed'] == 0 and row['ms_median'] is None and row['ms_p95'] is None
    printed = format_controller_table({'dt_s': 0.05, 'steps_per_row': 5, 'rows': [row]})
    assert ' 4 fm         -        - ' in printed


def test_bench_planner_prints_and_writes_the_stages(tmp_path):
    out = tmp_path / 'planner.json'
    printed = firefleet('bench', 'planner', '--json', str(out)).stdout
    rows = json.loads(out.read_text())['rows']
    assert [r['fire_time_s'] for r in rows] == [0.0, 5.0, 10.0, 15.0, 20.0]
    early = rows[0]
    assert early['statuses'].get('ok', 0) == early['plans_timed'] > 0
    assert f'{early["ms_median"]:.2f}' in printed
    # How often each planner went the long way round, as a share of its paths.
    for row in rows:
        assert set(row['long_way_share']) == {'single', 'scenario'}
        assert all(v is None or 0.0 <= v <= 1.0 for v in row['long_way_share'].values())
    assert 'long 1' in printed


def test_bench_messages_prints_and_writes_both_readings(tmp_path):
    out = tmp_path / 'messages.json'
    printed = firefleet('bench', 'messages', '--json', str(out)).stdout
    result = json.loads(out.read_text())
    rows, scans = result['rows'], result['scans']
    assert [r['message'] for r in rows] == [
        'PoseStamped', 'TwistStamped', 'BatteryState', 'Float32', 'OccupancyGrid', 'Image',
        'DiagnosticArray', 'thermal image', 'local_map']
    assert [r['cloud'] for r in scans] == ['thermal image', 'local_map']
    assert scans[0]['scans'] == 1 and scans[1]['scans'] > 1     # a map: one scan per age
    for row in rows + scans:
        assert row['rclpy_us'] > 0 and row['wire_us'] > 0
        assert f'{row["wire_us"]:.2f}' in printed


def test_a_mission_lists_only_the_maps_it_wrote(tmp_path):
    """An earlier run's maps in the same folder are not listed as this run's."""
    import os
    import time
    from firefleet.cli import written_since
    old, new = tmp_path / 'map_t0060.04s.png', tmp_path / 'map_t0005.02s.png'
    old.write_bytes(b'png')
    os.utime(old, (time.time() - 3600, time.time() - 3600))
    started = time.time() - 1.0
    new.write_bytes(b'png')
    (tmp_path / 'notes.txt').write_text('not a map')
    assert written_since(tmp_path, started) == [new]


def test_a_study_stopped_with_ctrl_c_keeps_its_finished_runs_and_resumes(tmp_path):
    out = tmp_path / 'study'
    command = [FIREFLEET, 'study', '--sizes', '2', '--seeds', '60', '--controllers',
               'decentralized', '--set', 'run.duration_s=1', '--workers', '2',
               '--no-progress', '--out', str(out)]
    study = subprocess.Popen(command, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                             text=True, start_new_session=True)
    waited = time.monotonic()
    while not list((out / 'runs').glob('decentralized-*.json')):
        assert time.monotonic() - waited < 60, 'no run finished in 60 s'
        time.sleep(0.02)
    os.killpg(study.pid, signal.SIGINT)      # what Ctrl-C sends: the whole process group
    _, err = study.communicate(timeout=60)
    assert study.returncode == 130, err
    assert 'Traceback' not in err
    kept = sorted(p.name for p in (out / 'runs').glob('*.json'))
    assert f'study interrupted; {len(kept)} of its 61 runs are finished' in err
    assert 0 < len(kept) < 61 and not list((out / 'runs').glob('*.part'))
    for name in kept:
        json.loads((out / 'runs' / name).read_text())       # each whole
    resumed = firefleet(*command[1:]).stdout
    assert (f'61 runs: {61 - len(kept)} run now, {len(kept)} already finished'
            in resumed)
