"""The clustered controller: joint programs for groups at the fire, decentralized elsewhere."""

import dataclasses

import numpy as np
import pytest

from firefleet.simulate import simulate
from uav_density_controller.clustered import (ClusteredController, detection_groups,
                                              pooled_map)
from uav_density_controller.local_map import LocalMap
from fire_env.sensing import ThermalScan
from uav_density_controller.controllers import DESCENDING
from uav_density_controller.energy import path_energy

from controller_kit import known_map, ring_fire, state, unsafe_of


def clustered(paper, n, **controller):
    return ClusteredController(n, paper.grid, paper.regions, paper.fire.ambient_temperature_K,
                               paper.fire.spray_sigma_m,
                               dataclasses.replace(paper.controller, **controller),
                               paper.energy, paper.charger, paper.sensing)


def test_groups_are_chains_of_teammates_in_reach():
    x = np.array([[0.0, 0.0], [1.0, 0.0], [2.0, 0.0], [5.0, 0.0], [0.5, 3.0]])
    # 0–1 and 1–2 are in reach (1.1 m), so 0, 1, 2 are one group though 0–2 are 2 m apart.
    assert detection_groups(x, 1.1) == [[0, 1, 2], [3], [4]]
    assert detection_groups(x, 0.5) == [[0], [1], [2], [3], [4]]


def test_a_pooled_map_holds_the_newest_measurement_of_each_cell(paper):
    a, b = (LocalMap(paper.grid, paper.sensing.certainty_decay_s) for _ in range(2))
    cells = np.array([0, 1, 2])
    a.fuse(ThermalScan(1.0, cells, cells, np.array([400.0, 500.0, 600.0])))
    b.fuse(ThermalScan(2.0, cells[1:], cells[1:], np.array([700.0, 800.0])))
    temperature, certainty = pooled_map([a, b], 2.0)
    assert list(temperature[cells, cells]) == [400.0, 700.0, 800.0]
    tau = paper.sensing.certainty_decay_s
    np.testing.assert_allclose(certainty[cells, cells], [1 - 1 / tau, 1.0, 1.0])
    assert np.isnan(temperature[5, 9]) and certainty[5, 9] == 0.0


def test_drones_in_reach_at_the_fire_share_one_program_and_a_lone_one_runs_its_own(paper):
    fire = ring_fire(paper.grid)
    unsafe = unsafe_of(paper, fire)
    ctl = clustered(paper, 3)
    states = [state(0.9, 0.0), state(0.9, 0.7), state(-1.6, 1.6)]
    maps = [known_map(paper, fire, 0.0) for _ in range(3)]
    paths = [np.array([[-1.2, -1.2]])] * 3
    results, calls = ctl.step(0.0, states, states, maps, unsafe, paths)
    assert ctl.last_groups == [[0, 1]]
    assert [group for group, _ in calls] == [[0, 1], [2]]
    assert results[0].neighbours == results[1].neighbours == 1
    assert all(np.isfinite(r.velocity_mps).all() for r in results)
    # The group is one neighbourhood: it guards all of ε, as a lone drone does.
    assert ctl.joint(2).safety_epsilon == pytest.approx(paper.controller.safety_epsilon)
    # With the team's shares, the group guards its members' parts of the team's ε: ε k / N.
    by_team = clustered(paper, 3, safety_share='team')
    assert by_team.joint(2).safety_epsilon == pytest.approx(
        paper.controller.safety_epsilon * 2 / 3)


def test_a_group_with_no_fire_in_its_maps_stays_decentralized(paper):
    cold = np.full(paper.grid.shape, 300.0)
    ctl = clustered(paper, 2)
    # Neighbours (within d = 1.1 m), outside each other's collision barrier (d_c + δ_c).
    states = [state(0.9, 0.0), state(0.9, 0.9)]
    assert paper.controller.collision_barrier_m < 0.9
    maps = [known_map(paper, cold, 0.0) for _ in range(2)]
    results, calls = ctl.step(0.0, states, states, maps, np.zeros(paper.grid.shape, bool),
                              [np.array([[-1.2, -1.2]])] * 2)
    assert ctl.last_groups == [] and [g for g, _ in calls] == [[0], [1]]
    # Nothing in view, no neighbour to avoid: both stay where they are (R3).
    assert all(np.allclose(r.velocity_mps, 0.0) for r in results)


def test_a_drone_committed_to_flying_home_stays_committed_in_a_group(paper):
    fire = ring_fire(paper.grid)
    ctl = clustered(paper, 2)
    # Drone 0 has little battery left: its program sends it home, and the flag is its own.
    states = [state(0.9, 0.0, energy=0.2), state(0.9, 0.7)]
    maps = [known_map(paper, fire, 0.0) for _ in range(2)]
    paths = [np.array([[-1.2, -1.2]])] * 2
    ctl.step(0.0, states, states, maps, unsafe_of(paper, fire), paths)
    assert ctl.last_groups == [[0, 1]] and ctl.returning == [True, False]
    # Out of the group (alone at the next step), its own program keeps it flying home.
    far = [state(0.9, 0.0, energy=0.2, returning=True), state(-1.6, 1.6)]
    results, _ = ctl.step(0.05, far, far, maps, unsafe_of(paper, fire), paths)
    assert ctl.last_groups == [] and ctl.returning[0]
    assert 'returning' in results[0].reason


def test_a_short_clustered_run_holds_the_fire_back_safely(paper):
    duration = 15.0
    team = simulate(paper, 'clustered', 4, 1, duration)
    alone = simulate(paper, 'none', duration_s=duration)
    assert team['series']['fire_area_m2'][-1] < 0.5 * alone['series']['fire_area_m2'][-1]
    assert team['energy_violations'] == 0 and team['min_battery'] > paper.energy.min_energy
    assert team['a_entries'] == 0 and team['collisions'] == 0
    assert team['infeasible_steps']['share'] < 0.05


def group(controller, n, peak, extinction, energy_runs=0, down=0, engulfed=0, min_e=0.2):
    stat = lambda v: {'mean': v, 'median': v, 'std': 0.0, 'min': v, 'max': v}   # noqa: E731
    return {'controller': controller, 'drones': n, 'runs': 3, 'peak_fire_area_m2': stat(peak),
            'extinction_time_s': stat(extinction), 'min_battery': min_e,
            'energy_violation_runs': energy_runs, 'min_charge_visits': 2,
            'forced_landing_runs': down, 'engulfed_landings': engulfed,
            'safety_violation_runs': 0, 'safety_violation_runs_measured': 0,
            'a_entry_runs': 0, 'collision_runs': 0, 'infeasible_share': 0.0,
            'controller_ms_median': 1.0}


def test_the_claims_table_compares_the_clustered_controller_apart_from_the_papers():
    from firefleet.study import claims_table
    summary = {'baseline': {'peak_fire_area_m2': 14.0, 'extinction_time_s': 45.0},
               'groups': [group('decentralized', 2, 8.0, 50.0),
                          group('decentralized', 10, 3.0, 20.0), group('clustered', 2, 7.0, 50.0),
                          group('clustered', 10, 4.0, 10.0, energy_runs=2)]}
    rows = {line.split(' | ')[0].lstrip('| '): line for line in claims_table(summary).splitlines()}
    # The paper's energy claim counts its controllers only; the clustered runs have their own.
    assert 'does not hold' not in rows['min E_i stays above E_min in all runs']
    assert '2 runs E < E_min' in rows['(ours) the clustered controller keeps the barriers']
    assert rows['(ours) the clustered controller keeps the barriers'].endswith('does not hold |')
    comparison = next(v for k, v in rows.items() if k.startswith('(issue) coordination'))
    assert 'peak lower at N = [2]' in comparison and comparison.endswith('does not hold |')


def test_a_drone_asked_to_land_in_a_group_goes_on_down_when_its_own_program_takes_over(paper):
    fire = ring_fire(paper.grid)
    unsafe = unsafe_of(paper, fire)
    ctl = clustered(paper, 2)
    ctl.solo[0].returning = True
    # Committed home, its way closed: in the group at the fire, the joint program lands it.
    cut_off = dataclasses.replace(state(0.9, 0.0, energy=0.3, returning=True),
                                  plan_status='no_path')
    states = [cut_off, state(0.9, 0.7)]
    maps = [known_map(paper, fire, 0.0) for _ in range(2)]
    straight = np.array([paper.charger.center_m])
    results, _ = ctl.step(0.0, states, states, maps, unsafe, [straight] * 2)
    assert ctl.last_groups == [[0, 1]] and results[0].land
    # Alone the next step, on a detour its battery cannot fly: its own program knows it was
    # asked to land, and it goes on down.
    detour = np.array([[1.6, -1.6], paper.charger.center_m])
    e = paper.energy
    home = path_energy(cut_off.position_m, detour, paper.charger, e)
    assert cut_off.energy - e.min_energy - e.landing_reserve - home.energy < 0.0
    alone = [dataclasses.replace(cut_off, plan_status='ok'), state(-1.6, 1.6)]
    results, _ = ctl.step(0.05, alone, alone, maps, unsafe, [detour, straight])
    assert ctl.last_groups == [] and results[0].land and DESCENDING in results[0].reason
