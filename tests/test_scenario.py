"""Scenario files: round trip, and every kind of bad input refused with the parameter's name."""

import copy

import numpy as np
import pytest
import yaml

from fire_env.params import ParameterError
from firefleet.scenario import (SCENARIO_DIR, dump_scenario, load_scenario,
                                scenario_from_document)


def paper_document():
    return yaml.safe_load((SCENARIO_DIR / 'paper.yaml').read_text())


def with_change(section, key, value):
    doc = copy.deepcopy(paper_document())
    doc['/**']['ros__parameters'].setdefault(section, {})[key] = value
    return doc


def test_paper_scenario_is_the_papers_setup(paper):
    assert paper.grid.shape == (40, 40)
    assert paper.grid.bounds == pytest.approx((-2, 2, -2, 2))
    assert paper.run.dt_s == 0.05 and paper.run.duration_s == 50.0 and paper.run.steps == 1000
    assert list(zip(paper.fire.ignition_x_m, paper.fire.ignition_y_m)) == [
        (-0.3, 0.4), (-0.1, 0.0), (0.5, -0.4)]


def test_round_trip_through_yaml(paper, tmp_path):
    path = tmp_path / 'copy.yaml'
    path.write_text(dump_scenario(paper))
    again = load_scenario(str(path))
    assert again.sections() == paper.sections()
    assert dump_scenario(again) == dump_scenario(paper)


def test_every_parameter_is_described_with_a_unit_or_none_needed(paper):
    rows = paper.describe()
    names = {r['name'] for r in rows}
    assert {'fire.diffusivity_m2ps', 'regions.unsafe_K', 'grid.cell_m', 'run.dt_s'} <= names
    assert all(r['doc'] for r in rows)
    numeric = [r for r in rows if isinstance(r['value'], float)]
    assert all(r['unit'] for r in numeric)


def test_missing_keys_take_defaults():
    doc = {'/**': {'ros__parameters': {'run': {'name': 'tiny'}}}}
    scenario = scenario_from_document(doc)
    assert scenario.run.name == 'tiny' and scenario.grid.shape == (40, 40)


BAD = [
    (('fire', 'diffusivity_m2ps', -0.01), r'fire\.diffusivity_m2ps must be >= 0'),
    (('fire', 'ignition_x_m', [-0.3, 3.5, 0.5]), r'fire\.ignition_x_m\[1\].*outside the domain'),
    (('grid', 'cell_m', 0.3), r'grid\.cell_m .* must divide grid\.side_m'),
    (('fire', 'difusivity_m2ps', 0.016), r'fire\.difusivity_m2ps is not a known parameter'),
    (('fire', 'heating_rate_Kps', 'fast'), r'fire\.heating_rate_Kps must be a number'),
    (('fire', 'heating_rate_Kps', True), r'fire\.heating_rate_Kps must be a number'),
    (('fire', 'heating_rate_Kps', float('nan')), r'fire\.heating_rate_Kps must be finite'),
    (('fire', 'wind_mps', [1.0]), r'fire\.wind_mps must have 2 entries'),
    (('fire', 'wind_mps', 'east'), r'fire\.wind_mps must be a list'),
    (('fire', 'ignition_y_m', [0.4]), r'fire\.ignition_x_m and fire\.ignition_y_m'),
    (('regions', 'unsafe_K', 320.0), r'regions\.deploy_low_K .* must be below regions\.unsafe_K'),
    (('regions', 'ignite_K', 250.0), r'regions\.ignite_K .* above fire\.ambient'),
    (('run', 'dt_s', 5.0), r'run\.dt_s must be in'),
    (('controller', 'collision_margin_m', -0.1), r'controller\.collision_margin_m must be >= 0'),
    (('px4', 'offboard_loss_timeout_s', 0.01), r'px4\.offboard_loss_timeout_s must be 0'),
    (('run', 'seed', 1.5), r'run\.seed must be an integer'),
    (('weather', 'rain', 1.0), r'weather is not a known scenario section'),
]


@pytest.mark.parametrize('change,message', BAD, ids=[m for _, m in BAD])
def test_bad_parameters_are_refused_by_name(change, message):
    with pytest.raises(ParameterError, match=message):
        scenario_from_document(with_change(*change))


@pytest.mark.parametrize('document', [
    None, [], {'/**': {'parameters': {}}}, {'a': {'ros__parameters': {}}, 'b': {}},
    {'/**': {'ros__parameters': ['grid']}}, {'/**': {'ros__parameters': {'grid': 4.0}}},
])
def test_malformed_layouts_are_refused(document):
    with pytest.raises(ParameterError):
        scenario_from_document(document)


def test_bad_yaml_and_missing_files(tmp_path):
    broken = tmp_path / 'broken.yaml'
    broken.write_text('/**:\n  ros__parameters:\n    grid: {side_m: 4.0\n')
    with pytest.raises(ParameterError, match='not valid YAML'):
        load_scenario(str(broken))
    with pytest.raises(ParameterError, match='cannot read scenario file'):
        load_scenario(str(tmp_path / 'absent.yaml'))
    with pytest.raises(ParameterError, match='neither a file nor a shipped scenario'):
        load_scenario('no_such_scenario')


def test_wind_field_file_is_loaded_relative_to_the_scenario(tmp_path):
    wind = np.zeros((2, 40, 40))
    wind[0] = 0.3
    np.save(tmp_path / 'wind.npy', wind)
    path = tmp_path / 'windy.yaml'
    path.write_text(yaml.safe_dump(with_change('fire', 'wind_field_file', 'wind.npy')))
    field = load_scenario(str(path)).wind()
    assert np.all(field.east_mps == 0.3) and np.all(field.north_mps == 0.0)

    np.save(tmp_path / 'wind.npy', np.zeros((2, 20, 20)))
    with pytest.raises(ParameterError, match=r'fire\.wind_field_file must have shape'):
        load_scenario(str(path))
    path.write_text(yaml.safe_dump(with_change('fire', 'wind_field_file', 'nowhere.npy')))
    with pytest.raises(ParameterError, match=r'fire\.wind_field_file: cannot read'):
        load_scenario(str(path))


def test_overrides_apply_on_top_of_the_file_and_are_validated():
    fine = load_scenario('paper', ['grid.cell_m=0.05', 'fire.wind_mps=[0.5, 0]'])
    assert fine.grid.shape == (80, 80) and fine.fire.wind_mps == (0.5, 0.0)
    assert fine.fire.ignition_x_m == load_scenario('paper').fire.ignition_x_m
    with pytest.raises(ParameterError, match=r'grid\.cell_m .* must divide'):
        load_scenario('paper', ['grid.cell_m=0.3'])
    with pytest.raises(ParameterError, match=r'fire\.heat is not a known parameter'):
        load_scenario('paper', ['fire.heat=1'])
    for bad in ('grid', 'grid.cell_m', '=3', 'cell_m=0.1'):
        with pytest.raises(ParameterError, match='SECTION.KEY=VALUE'):
            load_scenario('paper', [bad])
