"""The vehicles' battery failsafe: a drone that cannot get home lands outside C before its
battery runs out, stays down, and is out of its teammates' programs and of the summary's air."""

import dataclasses
import json
import math

import numpy as np
import pytest

from fire_env.params import ParameterError
from firefleet.scenario import load_scenario
from firefleet.simulate import TeamTimeline, record_forced_landings, simulate
from uav_density_controller.controllers import GROUNDED, DroneState
from uav_density_controller.energy import VehicleEnergy, step_energy
from uav_density_controller.params import EnergyParams

from controller_kit import centralized, decentralized, known_map, ring_fire, unsafe_of

DT = 0.05
MOVING = np.array([0.5, 0.0])


def test_outside_c_the_battery_failsafe_grounds_a_drone_for_good(paper):
    e = paper.energy
    assert 0.0 < e.emergency_energy < e.min_energy
    flying = VehicleEnergy(e.emergency_energy + 0.0005, 1.0, False)
    down = step_energy(flying, MOVING, 0.05, DT, False, e)
    assert down.grounded and not down.docked
    assert e.emergency_energy - (e.motion_cost * 0.25 + e.hover_cost) * DT <= down.energy
    assert down.energy <= e.emergency_energy
    # Down, motors off: nothing drains, nothing charges, the tank keeps what it holds,
    # whatever it is commanded, and being in C afterwards changes nothing either.
    for inside in (False, True):
        assert step_energy(down, MOVING, 0.05, DT, inside, e) == down
    # Above E_em it flies on; in C a drone this low docks instead of being grounded.
    assert not step_energy(VehicleEnergy(e.min_energy, 1.0, False), MOVING, 0.0, DT, False,
                           e).grounded
    docked = step_energy(flying, MOVING, 0.0, DT, True, e)
    assert docked.docked and not docked.grounded


def test_without_the_failsafe_a_drone_comes_down_only_when_its_battery_is_empty(paper):
    e = dataclasses.replace(paper.energy, emergency_energy=0.0)
    v = VehicleEnergy(0.002, 1.0, False)
    v = step_energy(v, MOVING, 0.0, DT, False, e)
    assert v.energy == 0.0 and v.grounded
    assert not step_energy(VehicleEnergy(0.004, 1.0, False), MOVING, 0.0, DT, False,
                           e).grounded


@pytest.mark.parametrize('value', [0.1, 0.2, -0.01, math.nan])
def test_an_emergency_level_not_under_e_min_is_refused_by_name(value):
    with pytest.raises(ParameterError, match=r'energy\.emergency_energy .* must lie in \[0, '
                                             r'energy\.min_energy = 0\.1\)'):
        EnergyParams(emergency_energy=value)


def test_a_grounded_drone_is_commanded_nothing_and_is_no_neighbour(paper):
    temperature = ring_fire(paper.grid, centre=(1.0, 0.0), core_m=0.25, band_m=0.3)
    unsafe = unsafe_of(paper, temperature)
    path = np.array([paper.charger.center_m])
    here = DroneState(np.array([0.0, 0.0]), 1.0, 0.6)
    grounded = DroneState(np.array([0.0, 0.0]), 1.0, 0.04, grounded=True)
    ctl = decentralized(paper)
    result = ctl.step(0.0, grounded, [], known_map(paper, temperature, 0.0), unsafe, path)
    assert result.status == 'grounded' and result.reason == GROUNDED
    assert result.velocity_mps.tolist() == [0.0, 0.0] and result.flow_ps == 0.0
    # A grounded teammate 0.3 m away (inside d_c) holds no one back: on the ground it has no
    # collision row and no water to spray, as if it were not there.
    beside = dataclasses.replace(grounded, position_m=np.array([0.3, 0.0]))
    alone = decentralized(paper).step(0.0, here, [], known_map(paper, temperature, 0.0),
                                      unsafe, path)
    with_it = decentralized(paper).step(0.0, here, [beside],
                                        known_map(paper, temperature, 0.0), unsafe, path)
    assert with_it.neighbours == 0 and with_it.status == alone.status == 'ok'
    np.testing.assert_allclose(with_it.velocity_mps, alone.velocity_mps, atol=1e-9)
    # The team program holds the grounded drone and flies the other one as it would alone.
    team = centralized(paper, 2).step(0.0, [here, beside], temperature, unsafe, [path, path])
    assert team.drones[1].status == 'grounded'
    assert team.drones[1].velocity_mps.tolist() == [0.0, 0.0]
    assert team.drones[0].status == 'ok'


def test_a_drone_that_cannot_get_home_lands_where_it_is_and_stays_down():
    # One drone far from C with a battery under E_min: the energy barrier cannot hold, and
    # the failsafe lands it on its way home instead of letting the battery run out in the air.
    sc = load_scenario('paper', ['team.start_x_m=[1.5]', 'team.start_y_m=[1.5]',
                                 'team.start_energy=[0.07]'])
    run = simulate(sc, 'decentralized', 1, seed=3, duration_s=3.0)
    (landing,) = run['forced_landings']
    e = sc.energy
    assert landing['drone'] == 1 and 0.0 < landing['time_s'] < 3.0
    assert e.emergency_energy - 0.002 <= landing['battery'] <= e.emergency_energy
    assert run['min_battery'] == pytest.approx(landing['battery'])
    assert landing['engulfed_s'] is None and run['a_entries'] == 0
    battery = np.array(run['series']['battery'])[:, 0]
    at = round(landing['time_s'] / sc.run.dt_s)
    assert np.all(battery[at:] == landing['battery'])         # down: nothing drains
    assert math.dist(landing['position_m'], sc.charger.center_m) > sc.charger.radius_m
    assert run['energy_violations'] > 0                        # E_min was broken: still said


def test_a_grounded_drone_the_fire_reaches_is_reported_engulfed():
    team = TeamTimeline()
    flying, down = VehicleEnergy(0.051, 1.0, False), VehicleEnergy(0.049, 1.0, False, True)
    positions = np.array([[0.5, 0.5], [1.0, 1.0]])
    record_forced_landings(team, 4.0, positions, [flying, flying], [down, flying],
                           [False, False])
    record_forced_landings(team, 4.05, positions, [down, flying], [down, flying],
                           [False, True])      # the other drone, in the air, is no landing
    assert team.forced_landings == [{'drone': 1, 'time_s': 4.0, 'position_m': [0.5, 0.5],
                                     'battery': 0.049, 'engulfed_s': None}]
    record_forced_landings(team, 6.5, positions, [down, flying], [down, flying],
                           [True, False])
    record_forced_landings(team, 7.0, positions, [down, flying], [down, flying],
                           [True, False])
    assert team.forced_landings[0]['engulfed_s'] == 6.5


def test_firefleet_simulate_says_where_the_failsafe_landed_a_drone(tmp_path, capsys):
    from firefleet.cli import main
    out = tmp_path / 'run.json'
    assert main(['simulate', '--controller', 'decentralized', '--drones', '1', '--seed', '3',
                 '--duration', '2', '--set', 'team.start_x_m=[1.5]',
                 '--set', 'team.start_y_m=[1.5]', '--set', 'team.start_energy=[0.07]',
                 '--json', str(out)]) == 0
    line = next(text for text in capsys.readouterr().out.splitlines()
                if text.strip().startswith('forced_landings'))
    (landing,) = json.loads(out.read_text())['forced_landings']
    assert f'uav1 at {landing["time_s"]:.2f} s' in line and 'not reached by A' in line
