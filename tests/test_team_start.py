"""Where a team starts: the layouts, explicit starts, and the shipped experiment scenario."""

import numpy as np
import pytest

from fire_env.params import ParameterError
from fire_env.regions import unsafe_region
from firefleet.scenario import load_scenario
from firefleet.team import TeamRun
from firefleet.team_start import TeamParams, spread_positions, start_positions


def test_the_charger_layout_packs_the_team_by_c_outside_a_and_apart(paper):
    avoid = unsafe_region(TeamRun(paper, 1, 'decentralized').fire.temperature, paper.regions)
    points = start_positions(TeamParams(layout='charger'), 10, paper.grid,
                             paper.charger.center_m, 0.8, 0.2, avoid)
    gaps = np.hypot(*(points[:, None] - points[None, :]).transpose(2, 0, 1))
    assert gaps[np.triu_indices(10, 1)].min() >= 0.8 * 0.9 ** 3 - 1e-9
    near = np.hypot(*(points - paper.charger.center_m).T)
    assert np.median(near) < 1.5
    for x, y in points:
        r, c = paper.grid.index_of(x, y)
        assert not avoid[r, c]


def test_the_spread_layout_tiles_the_domain(paper):
    points = spread_positions(4, paper.grid, 0.2)
    np.testing.assert_allclose(sorted(points[:, 0]), [-1, -1, 1, 1])
    np.testing.assert_allclose(sorted(points[:, 1]), [-1, -1, 1, 1])


def test_the_experiment_scenario_starts_as_the_paper_says():
    sc = load_scenario('experiment')
    assert sc.grid.bounds == (-1.75, 1.75, -1.75, 1.75)
    assert sc.run.duration_s == 110.0 and sc.team.size == 4
    assert sc.sensing.detection_radius_m == 1.1 and sc.controller.collision_radius_m == 0.7
    run = TeamRun(sc, sc.team.size, 'decentralized', seed=0)
    energies = [v.energy for v in run.vehicles]
    assert energies[0] < min(energies[1:])                  # R1 starts low on battery
    ignitions = np.column_stack([sc.fire.ignition_x_m, sc.fire.ignition_y_m])
    isolated = np.hypot(*(ignitions - run.position[2]).T).min()
    assert isolated > sc.sensing.detection_radius_m         # R3 sees no fire at first


@pytest.mark.parametrize('overrides, message', [
    (['team.layout=ring'], 'team.layout must be one of'),
    (['team.start_x_m=[0.0]'], 'team.start_x_m and team.start_y_m must have the same length'),
    (['team.start_energy=[1.5]'], 'team.start_energy must lie in'),
    (['team.size=0'], 'team.size must be >= 1'),
])
def test_bad_team_parameters_are_refused_by_name(overrides, message):
    with pytest.raises(ParameterError, match=message):
        load_scenario('paper', overrides)


def test_explicit_starts_must_cover_the_team_and_lie_in_the_domain(paper):
    params = TeamParams(start_x_m=(0.0,), start_y_m=(0.0,))
    with pytest.raises(ParameterError, match='lists 1 drones, the team has 2'):
        start_positions(params, 2, paper.grid, paper.charger.center_m, 0.8, 0.2,
                        np.zeros(paper.grid.shape, dtype=bool))
    params = TeamParams(start_x_m=(9.0,), start_y_m=(0.0,))
    with pytest.raises(ParameterError, match='outside the domain'):
        start_positions(params, 1, paper.grid, paper.charger.center_m, 0.8, 0.2,
                        np.zeros(paper.grid.shape, dtype=bool))
