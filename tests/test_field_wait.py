"""Waiting on the ground while the way home is closed: a drone committed to flying home whose
planner finds no safe path lands where it is, keeps its battery, and takes off again when a
path opens that its battery can fly, or A comes near (``energy.wait_when_cut_off``,
``controllers._Program.waits``)."""

import dataclasses
import math

import numpy as np
import pytest

from fire_env.params import ParameterError
from fire_env.regions import unsafe_region
from firefleet.scenario import load_scenario
from firefleet.simulate import TeamTimeline, record_field_waits
from firefleet.team import TeamRun
from uav_density_controller.controllers import (DESCENDING, WAITING, WAITING_SHORTER,
                                                DroneState)
from uav_density_controller.energy import VehicleEnergy, path_energy, step_energy
from uav_density_controller.home_status import HomeStatus, landed_outside
from uav_density_controller.layers import WORKING_ALTITUDE_M

from controller_kit import centralized, decentralized, known_map, ring_fire, unsafe_of

DT = 0.05
MOVING = np.array([0.4, 0.0])


def test_a_landed_drone_keeps_battery_and_tank_until_commanded_to_move(paper):
    e = paper.energy
    flying = VehicleEnergy(0.4, 0.6, False)
    down = step_energy(flying, np.zeros(2), 0.05, DT, False, e, land=True)
    assert down == VehicleEnergy(0.4, 0.6, False, landed=True)       # nothing drained
    # Down, the request withdrawn but nothing commanded (a silent controller): it stays.
    assert step_energy(down, np.zeros(2), 0.0, DT, False, e) == down
    up = step_energy(down, MOVING, 0.0, DT, False, e)
    assert not up.landed and up.energy == pytest.approx(
        0.4 - (e.motion_cost * 0.16 + e.hover_cost) * DT)
    # Over C the request is the docking rule's: it docks (idle there), it does not wait.
    over_c = step_energy(flying, np.zeros(2), 0.0, DT, True, e, land=True)
    assert over_c.docked and not over_c.landed
    # The battery failsafe's grounding is for good, a request changes nothing.
    grounded = VehicleEnergy(0.04, 1.0, False, grounded=True)
    assert step_energy(grounded, MOVING, 0.0, DT, False, e, land=True) == grounded


def wall_fire(scenario, inner_m=1.0, outer_m=1.2):
    """A band of A around C's centre, from wall to wall: every way home crosses it."""
    x, y = np.meshgrid(scenario.grid.x_centres, scenario.grid.y_centres)
    distance = np.hypot(x - scenario.charger.center_m[0], y - scenario.charger.center_m[1])
    temperature = np.full(scenario.grid.shape, scenario.fire.ambient_temperature_K)
    temperature[(distance >= inner_m) & (distance < outer_m)] = 900.0
    return temperature


def committed(paper, **changes):
    """A drone 1.7 m from C, 0.5 m beyond a band of A that cuts it off, h_E under the
    return margin."""
    temperature = wall_fire(paper)
    here = DroneState(np.array([0.0, 0.0]), 1.0, 0.25, **changes)
    return temperature, unsafe_of(paper, temperature), here, np.array([paper.charger.center_m])


def test_committed_home_with_no_path_the_decentralized_drone_lands_and_waits(paper):
    temperature, unsafe, here, path = committed(paper)
    ctl = decentralized(paper)
    flown = ctl.step(0.0, here, [], known_map(paper, temperature, 0.0), unsafe, path)
    assert ctl.returning and not flown.land and np.hypot(*flown.velocity_mps) > 0.1
    # The way closed: on the way down it holds its place within its barriers, asking to
    # land (h_E < 0 here: without the energy row, which budgets a path that is not there).
    closed = dataclasses.replace(here, plan_status='no_path')
    down = ctl.step(0.05, closed, [], known_map(paper, temperature, 0.0), unsafe, path)
    assert down.land and down.status == 'ok' and DESCENDING in down.reason
    assert down.energy_value < 0.0 and 'energy' not in down.relaxed
    assert np.hypot(*down.velocity_mps) < 1e-3 and down.flow_ps == 0.0
    # On the ground: the hover, motors off.
    landed = dataclasses.replace(closed, landed=True)
    waiting = ctl.step(0.1, landed, [], known_map(paper, temperature, 0.0), unsafe, path)
    assert waiting.status == 'waiting' and waiting.land and waiting.reason == WAITING
    assert waiting.velocity_mps.tolist() == [0.0, 0.0] and waiting.flow_ps == 0.0
    assert ctl.returning                       # still committed: it flies home once it can
    # A path again: it flies home at once.
    again = ctl.step(0.15, dataclasses.replace(here, landed=True), [],
                     known_map(paper, temperature, 0.0), unsafe, path)
    assert not again.land and np.hypot(*again.velocity_mps) > 0.1


def step_one(controller: str, paper, state: DroneState, temperature, unsafe, path):
    """One step of a committed drone alone, by the named program: (result, still committed)."""
    if controller == 'decentralized':
        ctl = decentralized(paper)
        ctl.returning = True
        result = ctl.step(0.0, state, [], known_map(paper, temperature, 0.0), unsafe, path)
        return result, ctl.returning
    ctl = centralized(paper, 1)
    ctl.returning = [True]
    result = ctl.step(0.0, [state], temperature, unsafe, [path]).drones[0]
    return result, ctl.returning[0]


@pytest.mark.parametrize('controller', ['decentralized', 'centralized'])
def test_landed_it_takes_off_only_on_a_way_home_its_battery_can_fly(controller, paper):
    temperature, unsafe, here, straight = committed(paper)
    here = dataclasses.replace(here, energy=0.3, landed=True, plan_status='ok')
    detour = np.array([[1.0, -1.6], paper.charger.center_m])      # round the fire: 4.1 m
    e = paper.energy
    for path, affordable in ((straight, True), (detour, False)):
        home = path_energy(here.position_m, path, paper.charger, e)
        assert (here.energy - e.min_energy - e.landing_reserve - home.energy >= 0) == affordable
    # The planner found a way again, but a detour it cannot fly with E_min left: it stays
    # down, battery kept, still committed home.
    result, committed_home = step_one(controller, paper, here, temperature, unsafe, detour)
    assert result.status == 'waiting' and result.land and result.reason == WAITING_SHORTER
    assert result.velocity_mps.tolist() == [0.0, 0.0] and committed_home
    # The short way open again: it takes off at once.
    result, _ = step_one(controller, paper, here, temperature, unsafe, straight)
    assert not result.land and np.hypot(*result.velocity_mps) > 0.1
    # Its planner refusing the start (A near: neither closed nor open), it takes off on
    # whatever path it has, to flee.
    fleeing = dataclasses.replace(here, plan_status='start_unsafe')
    result, _ = step_one(controller, paper, fleeing, temperature, unsafe, detour)
    assert not result.land and result.status != 'waiting'
    # In the air, a long way home is flown, not waited out: the rule is for drones down.
    flying = dataclasses.replace(here, landed=False)
    result, _ = step_one(controller, paper, flying, temperature, unsafe, detour)
    assert not result.land and np.hypot(*result.velocity_mps) > 0.1


def committed_program(controller: str, paper, temperature, unsafe):
    """A committed drone's program, kept from step to step: step(t, state, path) -> result."""
    if controller == 'decentralized':
        ctl = decentralized(paper)
        ctl.returning = True
        return lambda t, state, path: ctl.step(t, state, [], known_map(paper, temperature, 0.0),
                                               unsafe, path)
    ctl = centralized(paper, 1)
    ctl.returning = [True]
    return lambda t, state, path: ctl.step(t, [state], temperature, unsafe, [path]).drones[0]


@pytest.mark.parametrize('controller', ['decentralized', 'centralized'])
def test_on_its_way_down_it_lands_unless_the_new_way_home_is_one_its_battery_can_fly(
        controller, paper):
    temperature, unsafe, here, straight = committed(paper)
    here = dataclasses.replace(here, energy=0.3)
    detour = np.array([[1.0, -1.6], paper.charger.center_m])      # unaffordable, as above
    for path, lands in ((detour, True), (straight, False)):
        step = committed_program(controller, paper, temperature, unsafe)
        asked = step(0.0, dataclasses.replace(here, plan_status='no_path'), straight)
        assert asked.land and DESCENDING in asked.reason
        # Still in the air, its planner finds a way again: a detour its battery cannot fly
        # is no reason to climb away, it goes on down; the short way open, it flies home.
        result = step(0.05, dataclasses.replace(here, plan_status='ok'), path)
        assert result.land == lands
        assert (DESCENDING in result.reason) == lands
        assert (np.hypot(*result.velocity_mps) > 0.1) == (not lands)
        if lands:
            down = step(0.1, dataclasses.replace(here, plan_status='ok', landed=True), path)
            assert down.status == 'waiting' and down.reason == WAITING_SHORTER
    # Asked to land, then not (A near: its planner refuses the start), it forgets it asked:
    # the detour found next is flown, as by any drone in the air.
    step = committed_program(controller, paper, temperature, unsafe)
    assert step(0.0, dataclasses.replace(here, plan_status='no_path'), straight).land
    assert not step(0.05, here, detour).land
    assert not step(0.1, dataclasses.replace(here, plan_status='ok'), detour).land


def test_no_wait_at_work_over_c_or_with_the_rule_off(paper):
    temperature, unsafe, here, path = committed(paper, plan_status='no_path')
    at_work = dataclasses.replace(here, energy=0.9)
    ctl = decentralized(paper)
    result = ctl.step(0.0, at_work, [], known_map(paper, temperature, 0.0), unsafe, path)
    assert not ctl.returning and not result.land           # a closed way home it need not take
    over_c = dataclasses.replace(here, position_m=np.array(paper.charger.center_m) + 0.1)
    ctl.returning = True
    assert not ctl.step(0.0, over_c, [], known_map(paper, temperature, 0.0), unsafe,
                        path).land
    # Within the clearance of A it does not land: it could not arm and climb away in time.
    near = DroneState(np.array([-0.14, -0.14]), 1.0, 0.25, plan_status='no_path')
    for clearance, lands in ((0.1, True), (0.4, False)):    # A 0.3 m away
        ctl = decentralized(dataclasses.replace(paper, energy=dataclasses.replace(
            paper.energy, wait_clearance_m=clearance)))
        ctl.returning = True
        assert ctl.step(0.0, near, [], known_map(paper, temperature, 0.0), unsafe,
                        path).land == lands
    off = dataclasses.replace(paper, energy=dataclasses.replace(paper.energy,
                                                                wait_when_cut_off=False))
    ctl = decentralized(off)
    ctl.returning = True
    assert not ctl.step(0.0, here, [], known_map(paper, temperature, 0.0), unsafe, path).land


def test_the_team_program_holds_a_waiting_drone_and_flies_the_other(paper):
    temperature, unsafe, here, path = committed(paper, plan_status='no_path')
    worker = DroneState(np.array([0.2, 0.9]), 1.0, 0.9)
    ctl = centralized(paper, 2)
    ctl.returning = [True, False]
    descending = ctl.step(0.0, [here, worker], temperature, unsafe, [path, path])
    assert descending.drones[0].land and descending.drones[0].status == 'ok'
    assert np.hypot(*descending.drones[0].velocity_mps) < 1e-3     # holding, on the way down
    here = dataclasses.replace(here, landed=True)
    team = ctl.step(0.05, [here, worker], temperature, unsafe, [path, path])
    assert team.drones[0].status == 'waiting' and team.drones[0].land
    assert team.drones[0].velocity_mps.tolist() == [0.0, 0.0]
    assert ctl.returning == [True, False]
    assert team.drones[1].status == 'ok' and not team.drones[1].land


def test_a_teammate_waiting_on_the_ground_is_nobody_to_avoid(paper):
    temperature = ring_fire(paper.grid, centre=(1.0, 0.0), core_m=0.25, band_m=0.3)
    unsafe = unsafe_of(paper, temperature)
    path = np.array([paper.charger.center_m])
    here = DroneState(np.array([0.0, 0.0]), 1.0, 0.9)
    beside = DroneState(np.array([0.3, 0.0]), 1.0, 0.3, returning=False, landed=True)
    alone = decentralized(paper).step(0.0, here, [], known_map(paper, temperature, 0.0),
                                      unsafe, path)
    with_it = decentralized(paper).step(0.0, here, [beside],
                                        known_map(paper, temperature, 0.0), unsafe, path)
    assert 'collision' not in with_it.active and with_it.status == 'ok'
    in_the_air = decentralized(paper).step(0.0, here, [dataclasses.replace(beside,
                                                                           landed=False)],
                                           known_map(paper, temperature, 0.0), unsafe, path)
    # In the air 0.3 m away (inside d_c) it would bind this drone's collision barrier.
    assert not np.allclose(in_the_air.velocity_mps, with_it.velocity_mps, atol=1e-3)
    assert abs(with_it.velocity_mps - alone.velocity_mps).max() < 0.05


def walled_off(controller: str, wait: bool = True, clearance: float = 0.0) -> TeamRun:
    """One drone at (0.6, 0.6), low on battery, cut off from C by a band of A 1.35 m away."""
    sc = load_scenario('paper', [f'energy.wait_when_cut_off={str(wait).lower()}',
                                 f'energy.wait_clearance_m={clearance}'])
    run = TeamRun(sc, 1, controller, seed=2, start=np.array([[0.6, 0.6]]), energy=[0.32])
    run.fire.set_temperature(wall_fire(sc))
    return run


@pytest.mark.parametrize('controller, clearance', [('decentralized', 0.0),
                                                   ('centralized', 0.0),
                                                   ('decentralized', 0.5)])
def test_cut_off_from_c_a_drone_waits_on_the_ground_and_flees_when_a_comes_near(controller,
                                                                               clearance):
    run = walled_off(controller, clearance=clearance)
    sc, grid = run.scenario, run.scenario.grid
    landed_at, took_off, down_energy = None, None, None
    for k in range(300):
        before = (run.vehicles[0], run.position[0].copy())
        run.step()
        vehicle = run.vehicles[0]
        inside_a = unsafe_region(run.fire.temperature, sc.regions)[
            grid.index_of(*run.position[0])]
        assert not inside_a, 'never in A, on the ground or in the air'
        if vehicle.landed:
            if landed_at is None:
                landed_at, down_energy = run.time_s, vehicle.energy
            assert run.altitude[0] == 0.0 and run.last[0].land
            if before[0].landed:        # down: battery, tank and place kept
                assert run.last[0].status == 'waiting'
                assert vehicle.energy == before[0].energy and vehicle.water == before[0].water
                assert np.array_equal(run.position[0], before[1])
        elif landed_at is not None and took_off is None:
            took_off = run.time_s
            # It left because A came near, not for a new path: within the clearance, or
            # (without one) so near that its planner refused the start.
            cells = unsafe_region(run.fire.temperature, sc.regions)
            x, y = np.meshgrid(grid.x_centres, grid.y_centres)
            gap = np.hypot(x[cells] - run.position[0][0], y[cells] - run.position[0][1])
            if clearance:
                assert run.planners[0].last.status != 'ok'
                assert gap.min() <= clearance + grid.cell_m
            else:
                assert run.planners[0].last.status == 'start_unsafe' and gap.min() < 0.5
    # It descends from the working altitude (2 m) at the climb limit (1 m/s), holding its
    # place on its battery, and touches down a step after it reaches the ground.
    assert landed_at is not None and 2.0 <= landed_at <= 2.3
    assert down_energy == pytest.approx(0.32 - sc.energy.hover_cost * landed_at, abs=0.01)
    assert took_off is not None and took_off - landed_at > 1.0
    # Hovering instead, the same drone has spent c_2 a second of the battery down there.
    hover = walled_off(controller, wait=False, clearance=clearance)
    for _ in range(round(took_off / sc.run.dt_s) - 1):
        hover.step()
    assert not any(v.landed for v in hover.vehicles)
    assert hover.vehicles[0].energy < down_energy - 0.9 * sc.energy.hover_cost * (
        took_off - landed_at)


def test_the_summary_lists_each_wait_with_its_time_on_the_ground():
    team = TeamTimeline()
    air, down = VehicleEnergy(0.3, 1.0, False), VehicleEnergy(0.3, 1.0, False, landed=True)
    where = np.array([[0.5, 0.5], [1.0, 1.0]])
    clear, reached = [False, False], [True, True]
    record_field_waits(team, 2.0, DT, where, [air, air], [down, air], clear)
    for k in range(3):
        record_field_waits(team, 2.05 + k * DT, DT, where, [down, air], [down, air],
                           reached if k == 1 else clear)
    record_field_waits(team, 2.2, DT, where, [down, air], [air, air], reached)
    assert team.field_waits == [{'drone': 1, 'time_s': 2.0, 'position_m': [0.5, 0.5],
                                 'battery': 0.3, 'waited_s': pytest.approx(0.15),
                                 'engulfed_s': 2.1}]


def test_the_planner_s_word_closes_the_way_home_only_while_fresh(paper):
    home = HomeStatus(2, timeout_s=3.0)
    planner = 'uav2/charger_planner'
    home.take(10.0, [('uav1/charger_planner', 1, 'x', {'status': 'no_path'})])
    assert home.current(10.0) == ''                      # another drone's planner
    home.take(10.0, [(planner, 1, 'no safe path', {'status': 'no_path', 'plan_ms': '3'})])
    assert home.current(12.9) == 'no_path' and home.current(13.1) == ''
    home.take(11.0, [(planner, 1, 'start unsafe', {'status': 'start_unsafe'})])
    assert home.current(11.0) == 'start_unsafe'
    home.take(12.0, [(planner, 1, 'ok', {'status': 'ok'})])
    assert home.current(14.9) == 'ok' and home.current(15.1) == ''
    # What the controller reads of it: closed on no_path only, open on ok only.
    here = DroneState(np.zeros(2), 1.0, 0.5)
    assert dataclasses.replace(here, plan_status='no_path').home_closed
    assert not dataclasses.replace(here, plan_status='start_unsafe').home_closed
    assert dataclasses.replace(here, plan_status='ok').home_open
    assert not (here.home_open or here.home_closed)
    with pytest.raises(ValueError, match='timeout'):
        HomeStatus(1, timeout_s=0.0)
    # On the ground outside C: a waiting drone; on a pad or in the air: none.
    cx, cy = paper.charger.center_m
    assert landed_outside(paper.charger, (0.5, 0.5), 0.0, False)
    assert not landed_outside(paper.charger, (cx, cy), 0.0, False)
    assert not landed_outside(paper.charger, (0.5, 0.5), WORKING_ALTITUDE_M, False)
    assert not landed_outside(paper.charger, (0.5, 0.5), 0.0, True)
    assert math.isclose(paper.charger.radius_m, 0.5)


def test_the_mavlink_backends_wait_only_where_a_vehicle_has_time_to_take_off(paper):
    from firefleet.mission_config import PX4_WAIT_CLEARANCE_M, backend_scenario
    assert paper.energy.wait_clearance_m == 0.0           # built-in vehicles: at once
    assert backend_scenario(paper, 'sim') is paper
    for backend in ('mavlink', 'px4'):
        assert backend_scenario(paper, backend).energy.wait_clearance_m == PX4_WAIT_CLEARANCE_M
    wide = dataclasses.replace(paper, energy=dataclasses.replace(paper.energy,
                                                                 wait_clearance_m=0.8))
    assert backend_scenario(wide, 'px4').energy.wait_clearance_m == 0.8
    with pytest.raises(ParameterError, match='energy.wait_clearance_m'):
        dataclasses.replace(paper.energy, wait_clearance_m=-0.1)
