"""The leg-home reader (tools/energy_legs.py) finds the flight that ended below E_min."""

import csv
import json
import subprocess
import sys

import pytest

from firefleet.cli import main
from firefleet.run_trace import COLUMNS
from tests.tool_kit import TOOLS, load_tool

TOOL = TOOLS / 'energy_legs.py'


def row(t, drone, x, energy, returning, planner='ok', cut=0, grounded=0, path=1.0, landed=0,
        h_energy=''):
    values = dict.fromkeys(COLUMNS, '')
    values.update(time_s=f'{t:.2f}', drone=drone, x_m=x, y_m=0.0, energy=energy,
                  grounded=grounded, returning=returning, planner=planner, home_cut=cut,
                  path_m=path, landed=landed, h_energy=h_energy)
    return {k: str(v) for k, v in values.items()}


def test_the_leg_runs_from_the_commitment_to_the_first_step_below_e_min():
    legs = load_tool('energy_legs')
    rows = []
    for k in range(30):
        t = 0.05 * k
        # Drone 1 works on; drone 2 commits at step 5 (path 2 m) and falls below E_min at
        # step 21, its start refused from step 10 and cut off from step 20 (two steps of the
        # leg). A grounded drone below E_min is the failsafe's, not the leg's end.
        rows.append(row(t, 1, 0.0, 0.5, 0, grounded=0))
        rows.append(row(t, 2, 0.1 * k, 0.305 - 0.01 * k, int(k >= 5),
                        'start_unsafe' if k >= 10 else 'ok', int(20 <= k < 25),
                        path=2.0 if k == 5 else 1.0))
        rows.append(row(t, 3, 0.0, 0.04, 0, grounded=1))
    leg = legs.leg_below(rows, 0.1)
    assert leg['drone'] == 2 and leg['committed_s'] == 0.25 and leg['committed_path_m'] == 2.0
    assert leg['below_s'] == pytest.approx(0.05 * 21)      # 0.305 - 0.01 k < 0.1 from k = 21
    assert leg['steps'] == 17 and leg['start_refused_steps'] == 12 and leg['cut_off_steps'] == 2
    assert leg['flown_m'] == pytest.approx(0.1 * 16)
    assert legs.leg_below([r for r in rows if r['drone'] != '2'], 0.1) is None


def test_it_lists_each_touchdown_of_the_leg_and_the_path_it_took_off_on():
    legs = load_tool('energy_legs')
    # Committed from the start; down from step 3 to step 6 (path 1.5 m before landing),
    # off again on a 3 m detour with h_E -0.12; down again at step 9 until the leg's end.
    rows = [row(0.05 * k, 1, 0.0, 0.2 - 0.01 * k, 1, landed=int(3 <= k < 6 or k >= 9),
                path={2: 1.5, 6: 3.0}.get(k, 2.0), h_energy='-0.12' if k == 6 else '',
                planner='no_path' if 2 <= k < 6 else 'ok')
            for k in range(12)]
    leg = legs.leg_below(rows, 0.1)
    assert leg['below_s'] == pytest.approx(0.55)
    assert leg['touchdowns'] == [
        {'landed_s': 0.15, 'path_before_m': 1.5, 'took_off_s': 0.3, 'path_m': 3.0,
         'h_energy': -0.12, 'planner': 'ok'},
        {'landed_s': 0.45, 'path_before_m': 2.0, 'took_off_s': None, 'path_m': None,
         'h_energy': None, 'planner': ''}]
    text = legs.describe('run', leg)
    assert ('landed at 0.15 s, path 1.50 m; took off at 0.30 s on a path of 3.00 m, '
            'h_E -0.120 (planner ok)') in text
    assert text.endswith('landed at 0.45 s, path 2.00 m; still down')


def test_it_reads_a_real_trace_and_refuses_what_is_not_one(tmp_path):
    trace = tmp_path / 'run.csv'
    assert main(['simulate', '--controller', 'decentralized', '--drones', '2', '--duration',
                 '2', '--trace', str(trace)]) == 0
    out = subprocess.run([sys.executable, str(TOOL), str(trace), '--json',
                          str(tmp_path / 'legs.json')], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    assert out.stdout == 'run: no drone below E_min\n'
    assert json.loads((tmp_path / 'legs.json').read_text()) == {'run': None}
    bad = tmp_path / 'bad.csv'
    with open(bad, 'w', newline='') as f:
        csv.writer(f).writerows([['time_s', 'energy'], ['0.0', '0.05']])
    out = subprocess.run([sys.executable, str(TOOL), str(bad)], capture_output=True, text=True)
    assert out.returncode == 2 and 'not a trace of firefleet simulate --trace' in out.stderr
