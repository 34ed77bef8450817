"""The study's figures reader (tools/study_facts.py) reads what the runs say, by group."""

import json
import subprocess
import sys

import pytest

from firefleet import study
from tests.tool_kit import TOOLS, load_tool

TOOL = TOOLS / 'study_facts.py'


@pytest.fixture(scope='module')
def runs(tmp_path_factory):
    out = tmp_path_factory.mktemp('study')
    study.run_study('paper', ['run.duration_s=0.5'], (2,), 2, 1, str(out),
                    ('decentralized', 'centralized'), progress=False)
    return out


def test_each_group_has_its_lowest_safety_and_its_shares_of_steps(runs):
    facts = load_tool('study_facts')
    members = study.load_runs(str(runs))
    # One run made worse by hand: the figures must follow it.
    bad = next(r for r in members if r['controller'] == 'centralized' and r['seed'] == 1001)
    bad.update(safety_min_h_true=-0.5, safety_violations=5, energy_violations=2,
               extinction_time_s=None, charge_visits=[1, 0],
               field_waits=[{'waited_s': 1.25}, {'waited_s': 0.5}])
    rows = {(r['controller'], r['drones']): r for r in facts.facts(members)}
    assert set(rows) == {('centralized', 2), ('decentralized', 2)}
    central = rows['centralized', 2]
    assert central['h_true_min'] == -0.5 and central['h_true_min_seed'] == 1001
    other = next(r for r in members if r['controller'] == 'centralized' and r['seed'] == 1000)
    # Two runs of 10 steps: the median share is the mean of theirs.
    assert central['h_true_below_0_median_share'] == pytest.approx(
        (5 + other['safety_violations']) / 20)
    assert central['below_e_min_burning'] == 1 and central['below_e_min_out'] == 0
    assert central['wait_runs'] == 1 and central['wait_s'] == pytest.approx(1.75)
    assert central['charged_under_twice_runs'] == 2       # a 0.5 s run: nobody charged twice
    assert rows['decentralized', 2]['h_true_min'] == min(
        r['safety_min_h_true'] for r in members if r['controller'] == 'decentralized')


def test_the_command_prints_and_writes_the_figures_and_refuses_what_it_cannot_read(
        runs, tmp_path):
    out = subprocess.run([sys.executable, str(TOOL), str(runs), '--json',
                          str(tmp_path / 'facts.json')], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    written = json.loads((tmp_path / 'facts.json').read_text())
    assert [(r['controller'], r['drones']) for r in written] == [('centralized', 2),
                                                                 ('decentralized', 2)]
    assert out.stdout.splitlines()[1].split()[:2] == ['centralized', '2']
    empty = subprocess.run([sys.executable, str(TOOL), str(tmp_path)], capture_output=True,
                           text=True)
    assert empty.returncode == 1 and 'no run files' in empty.stderr
    old = tmp_path / 'old'
    (old / 'runs').mkdir(parents=True)
    run = json.loads(next((runs / 'runs').glob('centralized-*.json')).read_text())
    del run['safety_min_h_measured']
    (old / 'runs' / 'centralized-n2-s1000.json').write_text(json.dumps(run))
    stale = subprocess.run([sys.executable, str(TOOL), str(old)], capture_output=True,
                           text=True)
    assert stale.returncode == 1 and "no field 'safety_min_h_measured'" in stale.stderr
