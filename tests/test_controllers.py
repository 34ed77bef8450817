"""The controllers in closed loop (noise-free kinematics) and on bad input."""

import dataclasses
import math

import numpy as np
import pytest

from fire_env.grid import Grid
from fire_env.regions import unsafe_weight
from fire_env.sensing import ThermalScan, scan_disc
from uav_density_controller.coefficients import safety_share_terms, safety_terms
from uav_density_controller.controllers import DroneState
from uav_density_controller.densities import Region
from uav_density_controller.energy import (VehicleEnergy, path_energy, step_energy,
                                           straight_path)
from uav_density_controller.local_map import LocalMap

from controller_kit import (AMBIENT, centralized, decentralized, known_map, ring_fire, state,
                            unsafe_of)

DT = 0.05


def step_by_a_ring_fire(paper, own, path='straight'):
    """One decentralized step of ``own`` next to the ring fire, with the whole map known."""
    temperature = ring_fire(paper.grid)
    path = straight_path(paper.charger) if isinstance(path, str) else path
    return decentralized(paper).step(0.0, own, [], known_map(paper, temperature, 0.0),
                                     unsafe_of(paper, temperature), path)


def true_safety(paper, unsafe, positions):
    return safety_terms(Region.whole(paper.grid), unsafe, np.atleast_2d(positions),
                        paper.controller.sigma_localization_m,
                        paper.controller.safety_epsilon).value


def test_barrier_holds_for_1000_steps_and_the_drone_gets_as_close_as_it_allows(paper):
    """A burning disc lies between the drone and the band D it is drawn to."""
    temperature = ring_fire(paper.grid, centre=(0.3, 0.2))
    unsafe = unsafe_of(paper, temperature)
    ctl = decentralized(paper)
    path = straight_path(paper.charger)
    x = np.array([-1.0, 0.5])
    h_min, speeds = math.inf, []
    for k in range(1000):
        t = k * DT
        result = ctl.step(t, state(*x), [], known_map(paper, temperature, t), unsafe, path)
        assert result.status == 'ok', result.reason
        x = x + result.velocity_mps * DT
        h_min = min(h_min, true_safety(paper, unsafe, x))
        speeds.append(np.hypot(*result.velocity_mps))
    assert h_min >= 0.0
    # As close as the barrier allows: it ends with the barrier nearly active, near A's rim.
    eps = paper.controller.safety_epsilon
    assert true_safety(paper, unsafe, x) < 0.5 * eps
    distance_to_core = np.hypot(x[0] - 0.3, x[1] - 0.2) - 0.4
    assert 0.15 < distance_to_core < 0.45
    assert max(speeds) <= paper.controller.max_speed_mps + 1e-12


def fly_with_a_biased_estimate(paper, bias_m, **changes):
    """The drone of the test above, given an estimate ``bias_m`` farther from the fire than
    it truly is (the worst direction); returns the lowest h_s on its TRUE positions."""
    centre = np.array([0.3, 0.2])
    temperature = ring_fire(paper.grid, centre=tuple(centre))
    unsafe = unsafe_of(paper, temperature)
    ctl = decentralized(paper, **changes)
    path = straight_path(paper.charger)
    x, h_min = np.array([-1.0, 0.5]), math.inf
    for k in range(600):
        t = k * DT
        away = (x - centre) / np.linalg.norm(x - centre)
        result = ctl.step(t, state(*(x + bias_m * away)), [], known_map(paper, temperature, t),
                          unsafe, path)
        assert result.status == 'ok', result.reason
        x = x + result.velocity_mps * DT
        h_min = min(h_min, true_safety(paper, unsafe, x))
    return h_min


def test_the_safety_margin_keeps_the_true_position_safe_under_a_biased_estimate(paper):
    """Guarding A widened by δ (``safety_margin_m``) keeps h_s ≥ 0 at the truth while the
    estimate is off by less than δ; without it, the same bias breaks the barrier."""
    assert fly_with_a_biased_estimate(paper, 0.08) < 0.0
    assert fly_with_a_biased_estimate(paper, 0.08, safety_margin_m=0.15) >= 0.0


def test_a_drones_part_of_epsilon_follows_its_neighbourhood_not_the_team(paper):
    """ε_i (``controller.safety_share``): by neighbourhood, a drone alone in a team of 10 keeps
    all of ε, as a drone with no team does, and one with a neighbour within d keeps half; by
    team, every drone of 10 keeps ε/10 wherever its teammates are."""
    temperature = ring_fire(paper.grid)
    unsafe = unsafe_of(paper, temperature)
    known = known_map(paper, temperature, 0.0)
    path = straight_path(paper.charger)
    eps = paper.controller.safety_epsilon
    own, neighbour = state(0.72, 0.0), state(0.9, 0.9)           # 0.92 m apart, within d

    def barrier(ctl, neighbours):
        return ctl.step(0.0, own, neighbours, known, unsafe, path).safety_value

    alone = barrier(decentralized(paper, team_size=1), [])
    assert barrier(decentralized(paper, team_size=10), []) == pytest.approx(alone)
    assert barrier(decentralized(paper, team_size=10, safety_share='team'), []) == \
        pytest.approx(alone - 0.9 * eps)
    positions = np.array([own.position_m, neighbour.position_m])
    pair = safety_share_terms(Region.whole(paper.grid), unsafe, positions,
                              paper.controller.sigma_localization_m, eps / 2).value
    assert barrier(decentralized(paper, team_size=10), [neighbour]) == pytest.approx(pair)


@pytest.mark.parametrize('seed', range(5))
def test_worst_case_neighbour_term_covers_any_neighbour_motion(paper, seed):
    """δ_i: whatever velocities |u_j| ≤ u_max the neighbours pick, α_h h_i + ḣ_i ≥ 0 for the
    drone's share h_i of the barrier."""
    rng = np.random.default_rng(seed)
    temperature = ring_fire(paper.grid)
    unsafe = unsafe_of(paper, temperature)
    ctl = decentralized(paper)
    p = paper.controller
    own = state(0.72, 0.0)
    neighbours = [state(0.9, 0.9), state(1.5, -0.5), state(0.2, -0.9)]     # all within d
    result = ctl.step(0.0, own, neighbours, known_map(paper, temperature, 0.0), unsafe,
                      straight_path(paper.charger))
    assert result.status == 'ok' and result.neighbours == 3
    positions = np.array([own.position_m] + [n.position_m for n in neighbours])
    terms = safety_share_terms(Region.whole(paper.grid), unsafe, positions,
                               p.sigma_localization_m, ctl.epsilon_share(4))
    assert 'safety' in result.active            # the situation is tight
    for _ in range(200):
        angles = rng.uniform(0, 2 * np.pi, 3)
        speeds = p.max_speed_mps * np.sqrt(rng.uniform(0, 1, 3))
        u = np.vstack([result.velocity_mps,
                       np.column_stack([speeds * np.cos(angles), speeds * np.sin(angles)])])
        h_dot = np.sum(2 * np.einsum('jk,jk->j', terms.g, u)
                       - 2 * p.motion_diffusion_m2ps * terms.q)
        assert p.alpha_safety * terms.value + h_dot >= -1e-6


def test_energy_barrier_brings_a_low_drone_home_in_time_and_it_charges_to_full(paper):
    """Far from C, drawn to a fire the other way, with little battery: it turns back in time."""
    temperature = ring_fire(paper.grid, centre=(1.1, 1.1), core_m=0.25, band_m=0.3)
    unsafe = unsafe_of(paper, temperature)
    ctl = decentralized(paper)
    path = straight_path(paper.charger)
    x = np.array([0.4, 0.5])
    vehicle = VehicleEnergy(energy=0.45, water=1.0, docked=False)
    energy_log, docked_at, left_at = [], None, None
    for k in range(1200):
        t = k * DT
        own = state(*x, water=vehicle.water, energy=vehicle.energy, docked=vehicle.docked)
        result = ctl.step(t, own, [], known_map(paper, temperature, t), unsafe, path)
        assert result.status in ('ok', 'docked'), result.reason
        inside = paper.charger.contains(*x)
        vehicle = step_energy(vehicle, result.velocity_mps, result.flow_ps, DT, inside,
                              paper.energy)
        x = x + result.velocity_mps * DT
        energy_log.append(vehicle.energy)
        if vehicle.docked and docked_at is None:
            docked_at = k
        if docked_at is not None and not vehicle.docked and left_at is None:
            left_at = k
            assert vehicle.energy >= paper.energy.full_energy
    assert docked_at is not None, 'never reached the charger'
    assert min(energy_log) >= paper.energy.min_energy
    # The fire is beyond its view from C: charged and refilled, it stays parked on its pad.
    assert left_at is None and vehicle.docked
    assert vehicle.energy >= paper.energy.full_energy and vehicle.water == 1.0


def test_a_charged_drone_takes_off_when_there_is_work_and_parks_when_there_is_none(paper):
    """Ready on its pad, it leaves for a fire in view; with none in view it stays parked."""
    x = np.array(paper.charger.center_m)
    path = straight_path(paper.charger)
    near = ring_fire(paper.grid, centre=(-0.3, -0.3), core_m=0.2, band_m=0.3)
    for temperature, leaves in ((near, True), (np.full(paper.grid.shape, 300.0), False)):
        ctl = decentralized(paper)
        vehicle = VehicleEnergy(energy=paper.energy.full_energy, water=1.0, docked=True)
        own = state(*x, water=vehicle.water, energy=vehicle.energy, docked=True)
        result = ctl.step(0.0, own, [], known_map(paper, temperature, 0.0),
                          unsafe_of(paper, temperature), path)
        after = step_energy(vehicle, result.velocity_mps, result.flow_ps, DT, True, paper.energy)
        assert after.docked is not leaves, result.reason


def test_a_ready_drone_stays_on_its_pad_while_a_teammate_in_the_air_is_over_it(paper):
    """A teammate taking off, landing or at work within d_c keeps a ready drone on its pad
    (zero command, so the vehicle stays docked); one in the transit layer above, one docked
    beside it or one beyond d_c does not."""
    cx, cy = paper.charger.center_m
    path = straight_path(paper.charger)
    fire = ring_fire(paper.grid, centre=(-0.3, -0.3), core_m=0.2, band_m=0.3)
    full = paper.energy.full_energy
    own = state(cx + 0.3, cy, energy=full, docked=True)

    def leaves(neighbour):
        ctl = decentralized(paper)
        result = ctl.step(0.0, own, [neighbour], known_map(paper, fire, 0.0),
                          unsafe_of(paper, fire), path)
        after = step_energy(VehicleEnergy(full, 1.0, True), result.velocity_mps,
                            result.flow_ps, DT, True, paper.energy)
        assert not after.docked or result.status == 'docked', result.reason
        return not after.docked, result.reason

    assert leaves(state(cx + 0.5, cy - 0.2, docked=True))[0]            # on its own pad
    assert leaves(state(cx + 1.1, cy))[0]                               # beyond d_c
    assert leaves(state(cx + 0.5, cy - 0.2, returning=True))[0]         # in the transit layer
    for airborne in (state(cx + 0.5, cy - 0.2), state(cx + 0.1, cy + 0.2)):   # rising, at work
        went, reason = leaves(airborne)
        assert not went and 'over the pad' in reason
    beneath = dataclasses.replace(state(cx + 0.5, cy - 0.2, returning=True), in_transit=False)
    assert not leaves(beneath)[0]                                       # committed, still low
    # Two ready side by side on their pads: the lower number leaves first.
    own = dataclasses.replace(own, number=2)
    beside = dataclasses.replace(state(cx + 0.5, cy - 0.2, energy=full, docked=True), number=1)
    went, reason = leaves(beside)
    assert not went and 'over the pad' in reason
    assert leaves(dataclasses.replace(beside, number=3))[0]
    assert leaves(dataclasses.replace(beside, energy=0.5))[0]           # still charging
    assert leaves(dataclasses.replace(beside, energy=math.nan))[0]      # readiness unknown


def test_of_two_ready_drones_side_by_side_the_centralized_team_sends_one_at_a_time(paper):
    """Both on their pads 0.2 m apart, charged, with a fire in view: the first leaves, the
    second stays docked; once the first is clear the second goes."""
    team = centralized(paper, 2)
    cx, cy = paper.charger.center_m
    fire = ring_fire(paper.grid, centre=(-0.3, -0.3), core_m=0.2, band_m=0.3)
    full = paper.energy.full_energy
    paths = [straight_path(paper.charger)] * 2
    pads = [state(cx + 0.3, cy, energy=full, docked=True),
            state(cx + 0.3, cy + 0.2, energy=full, docked=True)]
    first, second = team.step(0.0, pads, fire, unsafe_of(paper, fire), paths).drones
    assert np.hypot(*first.velocity_mps) > 0.1, first.reason
    assert second.status == 'docked' and 'over the pad' in second.reason
    gone = [state(cx + 1.2, cy + 0.4, energy=full), pads[1]]
    _, second = team.step(DT, gone, fire, unsafe_of(paper, fire), paths).drones
    assert np.hypot(*second.velocity_mps) > 0.1, second.reason


def test_a_low_drone_commits_to_flying_home_and_keeps_going(paper):
    """Once h_E falls to the return margin it flies home at the economical speed, even with a
    fire in view, and keeps flying home while h_E recovers above the margin."""
    temperature = ring_fire(paper.grid, centre=(1.0, 1.0), core_m=0.2, band_m=0.3)
    unsafe = unsafe_of(paper, temperature)
    ctl = decentralized(paper)
    path = straight_path(paper.charger)
    x = np.array([0.3, 0.3])
    home = path_energy(x, path, paper.charger, paper.energy)
    energy = paper.energy.min_energy + home.energy + paper.energy.return_margin * 0.5
    result = ctl.step(0.0, state(*x, energy=energy), [], known_map(paper, temperature, 0.0),
                      unsafe, path)
    assert 'returning to charge' in result.reason and ctl.returning
    towards = (np.array(paper.charger.center_m) - x) / np.hypot(*(paper.charger.center_m - x))
    speed = min(paper.controller.max_speed_mps,
                math.sqrt(paper.energy.hover_cost / paper.energy.motion_cost))
    np.testing.assert_allclose(result.velocity_mps, towards * speed, atol=1e-3)
    # Well above the margin again, still committed.
    result = ctl.step(0.05, state(*x, energy=energy + 0.3), [],
                      known_map(paper, temperature, 0.05), unsafe, path)
    assert 'returning to charge' in result.reason
    np.testing.assert_allclose(result.velocity_mps, towards * speed, atol=1e-3)


@pytest.mark.parametrize('margin', [0.0, 0.15])
@pytest.mark.parametrize('kind', ['decentralized', 'centralized'])
def test_two_drones_sent_at_each_other_never_come_closer_than_the_radius(paper, kind, margin):
    # A hot spot below T_high between them (no A): both are drawn to the same place.
    x, y = np.meshgrid(paper.grid.x_centres, paper.grid.y_centres)
    temperature = AMBIENT + 280.0 * np.exp(-(x ** 2 + y ** 2) / (2 * 0.3 ** 2))
    unsafe = unsafe_of(paper, temperature)
    assert not unsafe.any()
    # With the margin δ_c the barriers keep d_c + δ_c (controller.collision_margin_m).
    radius = paper.controller.collision_radius_m + margin
    path = straight_path(paper.charger)
    a, b = np.array([-1.0, 0.05]), np.array([1.0, -0.05])
    closest = math.inf
    if kind == 'decentralized':
        ca = decentralized(paper, collision_margin_m=margin)
        cb = decentralized(paper, collision_margin_m=margin)
        va, vb = np.zeros(2), np.zeros(2)
    else:
        team = centralized(paper, 2, collision_margin_m=margin)
    for k in range(400):
        t = k * DT
        m = known_map(paper, temperature, t)
        if kind == 'decentralized':
            ra = ca.step(t, state(*a, velocity=va), [state(*b, velocity=vb)], m, unsafe, path)
            rb = cb.step(t, state(*b, velocity=vb), [state(*a, velocity=va)], m, unsafe, path)
            va, vb = ra.velocity_mps, rb.velocity_mps
        else:
            result = team.step(t, [state(*a), state(*b)], temperature, unsafe, [path, path])
            va, vb = result.velocities
        a, b = a + va * DT, b + vb * DT
        closest = min(closest, float(np.hypot(*(a - b))))
    assert closest >= radius - 1e-3
    assert closest < radius + 0.1        # and they did come as close as allowed


def test_a_drone_with_no_fire_in_view_and_no_neighbours_stays_put(paper):
    ctl = decentralized(paper)
    empty = LocalMap(paper.grid, paper.sensing.certainty_decay_s)
    unsafe = np.zeros(paper.grid.shape, dtype=bool)
    result = ctl.step(0.0, state(1.0, 1.0), [], empty, unsafe, straight_path(paper.charger))
    assert result.status == 'ok'
    assert np.all(result.velocity_mps == 0.0) and result.flow_ps == 0.0
    assert 'no fire in view' in result.reason


def test_certainty_decays_linearly_to_zero(paper):
    m = LocalMap(paper.grid, 4.0)
    m.measure(scan_disc(paper.grid, np.full(paper.grid.shape, 500.0), 0.0, 0.0, 0.5, 10.0))
    row, col = paper.grid.index_of(0.0, 0.0)
    for t, expected in [(10.0, 1.0), (11.0, 0.75), (12.0, 0.5), (13.0, 0.25), (14.0, 0.0),
                        (20.0, 0.0)]:
        assert m.certainty(t)[row, col] == pytest.approx(expected)
    far = paper.grid.index_of(1.5, 1.5)
    assert m.certainty(10.0)[far] == 0.0


def test_maps_travel_one_hop_only(paper):
    """A – B – C in a line, A and C out of range: A's measurements reach B, never C."""
    grid, d = paper.grid, paper.sensing.detection_radius_m
    temperature = ring_fire(grid, centre=(-1.5, 0.0), core_m=0.2, band_m=0.3)
    positions = {'A': (-1.0, 0.0), 'B': (0.0, 0.0), 'C': (1.0, 0.0)}
    maps = {k: LocalMap(grid, paper.sensing.certainty_decay_s) for k in positions}
    for step in range(20):
        t = step * DT
        for name, (x, y) in positions.items():
            maps[name].measure(scan_disc(grid, temperature, x, y, d, t))
        for sender, (sx, sy) in positions.items():
            for receiver, (rx, ry) in positions.items():
                if receiver != sender and math.hypot(sx - rx, sy - ry) <= d:
                    maps[receiver].fuse(maps[sender].own_scan)
    seen_by_a_only = (np.isfinite(maps['A'].stamp) & ~np.isfinite(
        LocalMap(grid, 1.0).stamp))
    x_cells, _ = np.meshgrid(grid.x_centres, grid.y_centres)
    a_only = seen_by_a_only & (x_cells < -1.05)          # beyond B's own sensing disc
    assert a_only.any()
    assert np.all(np.isfinite(maps['B'].stamp[a_only]))
    assert not np.any(np.isfinite(maps['C'].stamp[a_only]))
    hot = a_only & (temperature > 400)
    assert np.all(maps['B'].temperature[hot] == temperature[hot])


BAD_OWN = [
    (state(math.nan, 0.0), 'not a finite'),
    (state(5.0, 0.0), 'outside the domain'),
    (state(0.0, 0.0, energy=math.nan), 'not finite'),
]


@pytest.mark.parametrize('own,reason', BAD_OWN, ids=[r for _, r in BAD_OWN])
def test_bad_own_state_gives_the_safe_command(paper, own, reason):
    result = step_by_a_ring_fire(paper, own)
    assert result.status == 'hover' and reason in result.reason
    assert np.all(result.velocity_mps == 0.0) and result.flow_ps == 0.0


@pytest.mark.parametrize('path,reason', [
    (None, 'no path'), (np.zeros((0, 2)), 'non-empty'), (np.array([[math.nan, 0.0]]),
                                                         'non-finite'),
    (np.array([[1.0, 1.0]]), 'outside the charger'),
])
def test_bad_paths_give_the_safe_command(paper, path, reason):
    result = step_by_a_ring_fire(paper, state(1.0, 1.0), path)
    assert result.status == 'hover' and 'path' in result.reason and reason in result.reason
    assert np.all(result.velocity_mps == 0.0) and result.flow_ps == 0.0


def test_empty_tank_sprays_nothing_and_says_so(paper):
    result = step_by_a_ring_fire(paper, state(0.8, 0.0, water=0.0))
    assert result.flow_ps == 0.0 and 'tank empty' in result.reason
    assert np.all(np.isfinite(result.velocity_mps))


def test_one_scan_fused_into_several_maps_takes_only_their_older_cells(paper):
    """A neighbour's scan is fused by every teammate that hears it (its usable cells are
    worked out once): each map takes the cells it knows less recently, keeps the rest."""
    grid = paper.grid
    scan = scan_disc(grid, np.full(grid.shape, 500.0), 0.0, 0.0, 0.5, 2.0)
    fresh, partly, newer = (LocalMap(grid, 5.0) for _ in range(3))
    partly.fuse(ThermalScan(3.0, scan.rows[:5], scan.cols[:5], np.full(5, 700.0)))
    newer.fuse(ThermalScan(3.0, scan.rows, scan.cols, np.full(len(scan), 700.0)))
    assert fresh.fuse(scan) == len(scan)
    assert partly.fuse(scan) == len(scan) - 5
    assert newer.fuse(scan) == 0
    cells = (scan.rows, scan.cols)
    assert np.all(fresh.temperature[cells] == 500.0) and np.all(fresh.stamp[cells] == 2.0)
    assert np.all(partly.temperature[cells][:5] == 700.0)
    assert np.all(partly.temperature[cells][5:] == 500.0)
    assert np.all(newer.temperature[cells] == 700.0) and np.all(newer.stamp[cells] == 3.0)
    # The same scan on a smaller grid: only the cells inside it.
    small = LocalMap(Grid(grid.origin_x_m, grid.origin_y_m, grid.cell_m, 20, 20), 5.0)
    inside = (scan.rows < 20) & (scan.cols < 20)
    assert 0 < inside.sum() < len(scan)
    assert small.fuse(scan) == inside.sum()


def test_nan_maps_and_bad_scans_are_ignored(paper):
    m = LocalMap(paper.grid, paper.sensing.certainty_decay_s)
    rows = np.array([10, 11, 12])
    assert m.fuse(ThermalScan(0.0, rows, rows, np.full(3, math.nan))) == 0
    assert m.fuse(ThermalScan(math.nan, rows, rows, np.full(3, 500.0))) == 0
    assert m.fuse(ThermalScan(0.0, rows, rows[:2], np.full(3, 500.0))) == 0
    # Indices must be integers: not floats, not a mask.
    assert m.fuse(ThermalScan(0.0, rows.astype(float), rows, np.full(3, 500.0))) == 0
    assert m.fuse(ThermalScan(0.0, rows, rows > 10, np.full(3, 500.0))) == 0
    assert m.fuse(ThermalScan(0.0, np.array([-1, 99, 5]), rows, np.full(3, 500.0))) == 1
    result = decentralized(paper).step(0.0, state(-1.0, 1.0), [], m,
                                       np.zeros(paper.grid.shape, dtype=bool),
                                       straight_path(paper.charger))
    assert np.all(np.isfinite(result.velocity_mps)) and math.isfinite(result.flow_ps)


def test_a_malformed_unsafe_region_and_bad_neighbours(paper):
    temperature = ring_fire(paper.grid)
    m = known_map(paper, temperature, 0.0)
    ctl = decentralized(paper)
    result = ctl.step(0.0, state(1.0, 1.0), [], m, np.zeros((3, 3), dtype=bool),
                      straight_path(paper.charger))
    assert result.status == 'hover' and 'unsafe region' in result.reason
    junk = [state(math.nan, 1.0), state(1.2, 1.1, water=math.nan),
            state(1.1, 1.0, velocity=(math.inf, 0.0))]
    result = ctl.step(0.0, state(1.0, 1.0), junk, m, unsafe_of(paper, temperature),
                      straight_path(paper.charger))
    assert result.status == 'ok' and result.neighbours == 0
    # Entries of the wrong shape or type are dropped; the good neighbour beside them counts.
    shapeless = [DroneState(np.array([1.1, 1.0, 0.0]), 1.0, 0.5),
                 DroneState(('a', 'b'), 1.0, 0.5),
                 DroneState(np.array([1.1, 1.0]), 1.0, 0.5, velocity_mps=None),
                 DroneState(np.array([1.1, 1.0]), 'full', 0.5),
                 state(1.3, 1.0)]
    result = ctl.step(0.05, state(1.0, 1.0), shapeless, m, unsafe_of(paper, temperature),
                      straight_path(paper.charger))
    assert result.status == 'ok' and result.neighbours == 1


def test_centralized_team_with_one_broken_drone(paper):
    temperature = ring_fire(paper.grid)
    unsafe = unsafe_of(paper, temperature)
    team = centralized(paper, 3)
    path = straight_path(paper.charger)
    result = team.step(0.0, [state(1.2, 0.0), state(math.nan, 0.0), state(-1.2, 0.3)],
                       temperature, unsafe, [path, path, None])
    assert result.drones[1].status == 'hover' and 'finite' in result.drones[1].reason
    assert result.drones[2].status == 'hover' and 'path' in result.drones[2].reason
    assert result.drones[0].status == 'ok'
    assert np.hypot(*result.drones[0].velocity_mps) > 0.05     # the healthy one still works
    assert np.all(result.velocities[1:] == 0.0)


def test_a_drone_with_an_empty_tank_flies_home_to_refill(paper):
    result = step_by_a_ring_fire(paper, state(1.0, 0.9, water=0.0))
    home = np.array(paper.charger.center_m) - np.array([1.0, 0.9])
    direction = result.velocity_mps / np.hypot(*result.velocity_mps)
    assert direction @ (home / np.hypot(*home)) > 0.99
    # At the most economical speed (least battery per metre).
    economical = min(paper.controller.max_speed_mps,
                     math.sqrt(paper.energy.hover_cost / paper.energy.motion_cost))
    assert np.hypot(*result.velocity_mps) == pytest.approx(economical, rel=0.02)
    assert result.flow_ps == 0.0 and 'returning to refill' in result.reason


def test_drones_docked_or_over_the_charger_are_below_the_collision_layer(paper):
    """Over C drones descend to their pads: no collision pair involves one of them."""
    ctl = decentralized(paper)
    empty = LocalMap(paper.grid, paper.sensing.certainty_decay_s)
    unsafe = np.zeros(paper.grid.shape, dtype=bool)
    path = straight_path(paper.charger)
    own = state(-0.45, -1.2)                       # 0.75 m from C's centre: outside C
    assert not paper.charger.contains(-0.45, -1.2)
    flying = ctl.step(0.0, own, [state(-0.05, -1.2)], empty, unsafe, path)
    landed = ctl.step(0.0, own, [state(-0.05, -1.2, docked=True)], empty, unsafe, path)
    over_c = ctl.step(0.0, own, [state(-0.9, -1.2)], empty, unsafe, path)
    assert 'collision' in flying.active and np.hypot(*flying.velocity_mps) > 0.05
    for result in (landed, over_c):
        assert 'collision' not in result.active and np.all(result.velocity_mps == 0.0)


def test_drones_flying_home_travel_in_their_own_layer(paper):
    """A drone flying home and one at work do not avoid each other (different altitudes);
    two flying home do (here without their queue: ``transit_queue_m`` 0)."""
    ctl = decentralized(paper, transit_queue_m=0.0)
    own = state(0.0, 0.0)
    coming = state(0.6, 0.0, velocity=np.array([-0.5, 0.0]), returning=True)
    _, rhs = ctl.collision_rows(own, [coming], returning=False)
    assert np.isinf(rhs).all()
    _, rhs = ctl.collision_rows(coming, [own], returning=True)
    assert np.isinf(rhs).all()
    d, rhs = ctl.collision_rows(own, [coming], returning=True)
    h = 0.6 ** 2 - paper.controller.collision_radius_m ** 2
    assert rhs[0] == pytest.approx(0.5 * paper.controller.alpha_collision * h)
    np.testing.assert_allclose(d[0], [-1.2, 0.0])


def test_docking_hysteresis_and_idle_landing(paper):
    e = paper.energy
    low = VehicleEnergy(energy=0.3, water=0.2, docked=False)
    moving, still = np.array([0.2, 0.0]), np.zeros(2)
    assert step_energy(low, moving, 0.0, DT, True, e).docked          # low in C: docks
    assert not step_energy(low, moving, 0.0, DT, False, e).docked     # outside C: flies
    busy = VehicleEnergy(energy=0.85, water=1.0, docked=False)
    assert not step_energy(busy, moving, 0.0, DT, True, e).docked     # passing through C
    assert step_energy(busy, still, 0.0, DT, True, e).docked          # idle in C: lands
    v = VehicleEnergy(energy=0.3, water=0.0, docked=True)
    for _ in range(int(10 / DT)):                                     # charges and refills
        v = step_energy(v, moving, 0.0, DT, True, e)                  # (wants to leave)
        if not v.docked:
            break
    assert not v.docked and v.energy >= e.full_energy and v.water == 1.0
    parked = VehicleEnergy(energy=e.full_energy, water=1.0, docked=True)
    assert step_energy(parked, still, 0.0, DT, True, e).docked        # nothing to do: parked
    dry = VehicleEnergy(energy=0.85, water=0.0, docked=False)
    assert step_energy(dry, moving, 0.0, DT, True, e).docked          # out of water: lands


def test_an_advancing_front_tightens_the_barrier_by_its_rate(paper):
    """The time-varying part of h_s: the no-fly weight growing around the drone since the last
    step lowers the right-hand side; a receding one is not counted; the first step has none."""
    from uav_density_controller.densities import Region
    ctl = decentralized(paper)
    region = Region.whole(paper.grid)
    positions = np.array([[0.6, 0.0]])
    small = ring_fire(paper.grid, core_m=0.25)
    large = ring_fire(paper.grid, core_m=0.35)
    w_small = unsafe_weight(small, paper.regions)
    w_large = unsafe_weight(large, paper.regions)

    def terms(w, before=None):
        return safety_share_terms(region, w, positions, paper.controller.sigma_localization_m,
                                  ctl.epsilon_share(1), before)

    assert ctl.previous_weight(0.0, region, w_small) == (None, pytest.approx(math.nan,
                                                                             nan_ok=True))
    before, elapsed = ctl.previous_weight(0.05, region, w_large)
    assert np.array_equal(before, w_small) and elapsed == pytest.approx(0.05)
    assert ctl.safety_drift(terms(w_small), math.nan) == 0.0
    drift = ctl.safety_drift(terms(w_large, before), elapsed)
    assert drift == pytest.approx((terms(w_large).value - terms(w_small).value) / 0.05)
    assert drift < 0
    assert ctl.safety_drift(terms(w_small, w_large), 0.05) == 0.0


def test_with_altitudes_a_drone_climbing_to_the_transit_layer_avoids_both_layers(paper):
    ctl = decentralized(paper)
    here = np.array([1.0, 1.0])

    def drone(in_transit=None, returning=False):
        return DroneState(here, 1.0, 0.5, returning=returning, in_transit=in_transit)
    working, transit = drone(returning=False), drone(returning=True)
    # Climbing (committed, still below the transit layer): both layers.
    assert ctl.shares_airspace(drone(in_transit=False), True, working)
    assert ctl.shares_airspace(drone(in_transit=False), True, transit)
    # In the transit layer: only the transit layer; at work: only the working layer.
    assert ctl.shares_airspace(drone(in_transit=True), True, transit)
    assert not ctl.shares_airspace(drone(in_transit=True), True, working)
    assert ctl.shares_airspace(drone(in_transit=False), False, working)
    assert not ctl.shares_airspace(drone(in_transit=False), False, transit)
    # Without altitudes (the batch simulator) the commitment is the layer, as before.
    assert not ctl.shares_airspace(drone(), True, working)
    assert ctl.shares_airspace(drone(), True, transit)


def test_a_climbing_drone_takes_the_whole_barrier_with_a_teammate_that_does_not_count_it(paper):
    """Climbing to the transit layer, a drone avoids the drones already there, which still
    see it in the working layer: no half from them, so it takes all of the barrier, with the
    teammate's last command as its motion. Inside d_c its climb is held: it waits below, a
    layer apart, in the working layer only, so the teammate above gets no row (it would push
    the drone out from under it) while a teammate at work keeps its reciprocal one."""
    ctl = decentralized(paper)
    alpha, d_c = paper.controller.alpha_collision, paper.controller.collision_radius_m
    climbing = DroneState(np.array([0.0, 0.0]), 0.0, 0.5, returning=True, in_transit=False)
    u_j = np.array([-0.4, 0.1])
    above = state(0.9, 0.0, velocity=u_j, returning=True)      # over DDS: read from altitude
    at_work = state(0.9, 0.0, velocity=u_j, returning=False)
    assert not ctl.counted_back(climbing, True, above) and ctl.counted_back(climbing, True,
                                                                            at_work)
    h = 0.9 ** 2 - d_c ** 2
    d, rhs = ctl.collision_rows(climbing, [above], returning=True)
    np.testing.assert_allclose(d[0], [-1.8, 0.0])
    assert rhs[0] == pytest.approx(alpha * h - float(d[0] @ u_j))
    _, rhs = ctl.collision_rows(climbing, [at_work], returning=True)
    assert rhs[0] == pytest.approx(0.5 * alpha * h)
    close = state(0.3, 0.0, velocity=u_j, returning=True)
    assert ctl.climb_held(climbing, True, [[0.3, 0.0]], [(False, True)])
    assert not ctl.climb_held(climbing, True, [[0.9, 0.0]], [(False, True)])
    assert not ctl.climb_held(climbing, True, [[0.3, 0.0]], [(True, False)])
    # The batch simulator's altitudes give numpy's bools.
    from_numpy = DroneState(climbing.position_m, 0.0, 0.5, returning=True,
                            in_transit=np.float64(2.0) > 2.5)
    assert ctl.climb_held(from_numpy, True, [[0.3, 0.0]], [(False, True)])
    d, rhs = ctl.collision_rows(climbing, [close], returning=True)
    assert d.shape == (0, 2) and rhs.shape == (0,)
    # Held by the drone above, it still avoids the one at work beside it, reciprocally,
    # and no longer the far one of the transit layer.
    beside = state(0.0, 0.5, velocity=u_j, returning=False)
    d, rhs = ctl.collision_rows(climbing, [close, beside, above], returning=True)
    np.testing.assert_allclose(d, [[0.0, -1.0]])
    assert rhs[0] == pytest.approx(0.5 * alpha * (0.5 ** 2 - d_c ** 2))
    # Without altitudes the commitment is the layer and every pair is reciprocal.
    flat = state(0.0, 0.0, returning=True)
    assert ctl.counted_back(flat, True, above)


def test_two_drones_of_the_transit_layer_queue_by_distance_to_the_charger(paper):
    """With ``transit_queue_m`` q: the drone nearer C by more than q has no row for the
    other; the farther (by more than q/2) takes the whole barrier with the other's last
    command; nearer ties, a pair within d_c, a drone at work or one climbing: both take
    half."""
    q = 0.2
    ctl = decentralized(paper, transit_queue_m=q)
    alpha, d_c = paper.controller.alpha_collision, paper.controller.collision_radius_m
    cx, cy = paper.charger.center_m
    u_near, u_far = np.array([-0.4, 0.0]), np.array([-0.5, 0.0])
    near = DroneState(np.array([cx + 1.0, cy]), 1.0, 0.3, u_near, returning=True,
                      in_transit=True)
    far = DroneState(np.array([cx + 1.9, cy]), 1.0, 0.3, u_far, returning=True,
                     in_transit=True)
    h = 0.9 ** 2 - d_c ** 2
    d, rhs = ctl.collision_rows(near, [far], returning=True)
    assert d.shape == (0, 2) and rhs.shape == (0,)                # flies on
    d, rhs = ctl.collision_rows(far, [near], returning=True)
    np.testing.assert_allclose(d[0], [1.8, 0.0])
    assert rhs[0] == pytest.approx(alpha * h - float(d[0] @ u_near))   # yields: all of it
    # The two never leave each other with less than the whole barrier: for any gap, the
    # shares the two take (0, 1/2 or 1) add up to at least one.
    def share(a, b):
        rows = ctl.collision_rows(a, [b], returning=True)[1]
        if not rows.size:
            return 0.0
        return 1.0 if rows[0] != pytest.approx(0.5 * alpha * ((a.position_m - b.position_m)
                                                               @ (a.position_m - b.position_m)
                                                               - d_c ** 2)) else 0.5
    for gap in (0.0, 0.05, 0.1, 0.15, 0.25, 0.5):
        b = DroneState(np.array([cx + 1.0 + gap, cy + 0.75]), 1.0, 0.3, u_far,
                       returning=True, in_transit=True)
        assert share(near, b) + share(b, near) >= 1.0, gap
    # Within d_c of each other the pair does not queue: the one ahead takes its half again,
    # as the one behind does (it keeps only the reciprocal row where h_ij < 0).
    inside = DroneState(np.array([cx + 1.3, cy + 0.5]), 1.0, 0.3, u_far, returning=True,
                        in_transit=True)
    gap_sq = float((inside.position_m - near.position_m) @ (inside.position_m - near.position_m))
    assert gap_sq < d_c ** 2
    for a, b in ((near, inside), (inside, near)):
        d, rhs = ctl.collision_rows(a, [b], returning=True)
        np.testing.assert_allclose(d[0], 2.0 * (a.position_m - b.position_m))
        assert rhs[0] == pytest.approx(0.5 * alpha * (gap_sq - d_c ** 2))
    # Off: reciprocal halves.
    off = decentralized(paper, transit_queue_m=0.0)
    _, rhs = off.collision_rows(near, [far], returning=True)
    assert rhs[0] == pytest.approx(0.5 * alpha * h)
    # A drone still climbing to the transit layer keeps its rule, queue or not.
    climbing = DroneState(near.position_m, 1.0, 0.3, u_near, returning=True, in_transit=False)
    np.testing.assert_allclose(ctl.collision_rows(climbing, [far], returning=True)[1],
                               off.collision_rows(climbing, [far], returning=True)[1])


def test_drones_queued_in_the_transit_layer_keep_apart_and_both_reach_the_charger(paper):
    """Closed loop, noise-free: two drones flying home side by side in the transit layer,
    the farther a little behind; with the queue the nearer one leads, neither comes within
    d_c of the other, and both reach C."""
    from uav_density_controller.energy import straight_path
    ctl = [decentralized(paper, 2, transit_queue_m=0.1) for _ in range(2)]
    empty = LocalMap(paper.grid, paper.sensing.certainty_decay_s)
    unsafe = np.zeros(paper.grid.shape, dtype=bool)
    path = straight_path(paper.charger)
    cx, cy = paper.charger.center_m
    x = [np.array([cx + 1.4, cy + 0.45]), np.array([cx + 1.6, cy - 0.45])]
    v = [np.zeros(2), np.zeros(2)]
    d_c = paper.controller.collision_radius_m
    closest, arrived = math.inf, [None, None]
    for k in range(400):
        out = []
        for i in range(2):
            own = DroneState(x[i], 0.0, 0.2, v[i], returning=True, in_transit=True)
            other = DroneState(x[1 - i], 0.0, 0.2, v[1 - i], returning=True,
                               in_transit=True)
            out.append(ctl[i].step(k * DT, own, [other], empty, unsafe, path).velocity_mps)
        for i in range(2):
            v[i] = np.asarray(out[i], dtype=float)
            x[i] = x[i] + DT * v[i]
            if arrived[i] is None and paper.charger.contains(*x[i]):
                arrived[i] = k * DT
        if all(a is not None for a in arrived):
            break
        if not any(paper.charger.contains(*p) for p in x):
            closest = min(closest, float(np.hypot(*(x[0] - x[1]))))
    assert closest >= d_c - 1e-3
    assert arrived[0] is not None and arrived[1] is not None and arrived[0] < arrived[1]


def test_the_centralized_program_puts_a_climbing_drone_in_both_layers(paper):
    team = centralized(paper, 3)
    here = np.array([1.0, 1.0])

    def drone(in_transit=None):
        return DroneState(here, 1.0, 0.5, in_transit=in_transit)
    assert team.same_layer(drone(False), True, drone(False), False)      # climbing, at work
    assert team.same_layer(drone(False), True, drone(True), True)        # climbing, in transit
    assert not team.same_layer(drone(True), True, drone(False), False)   # a layer apart
    assert not team.same_layer(drone(), True, drone(), False)            # no altitudes


def test_the_centralized_collision_rows_are_the_pairs_in_one_layer(paper, monkeypatch):
    """Each pair of drones in one layer gets the row 2 (x_i − x_j)·(u_i − u_j) ≥ −α_c h_ij,
    with d_c + δ_c between two drones at work; a pair with a docked drone gets none."""
    from uav_density_controller.controllers import pair_radius
    team = centralized(paper, 4)
    cx, cy = paper.charger.center_m
    drones = [state(0.0, 0.0), state(0.5, 0.2), state(-0.4, 0.6),
              state(cx + 0.1, cy, docked=True, energy=0.2)]
    seen = {}
    solve = team.qp.solve

    def keep(data, first_stage='none'):
        seen['data'] = data
        return solve(data, first_stage)
    monkeypatch.setattr(team.qp, 'solve', keep)
    paths = [np.array([paper.charger.center_m])] * 4
    team.step(0.0, drones, np.full(paper.grid.shape, AMBIENT), np.zeros(paper.grid.shape),
              paths)
    data, p = seen['data'], paper.controller
    at_work = pair_radius(p, True, True)
    for k, (i, j) in enumerate(team.pairs):
        if 3 in (i, j):
            assert data.collision_rhs[k] == math.inf and np.all(data.collision_d[k] == 0.0)
            continue
        gap = drones[i].position_m - drones[j].position_m
        assert np.array_equal(data.collision_d[k], 2.0 * gap)
        assert data.collision_rhs[k] == pytest.approx(
            p.alpha_collision * (gap @ gap - at_work ** 2), rel=1e-12)


def test_a_drone_taking_off_from_the_charger_avoids_the_drones_outside_it(paper):
    """Over C a drone flying home descends to its pad and avoids no one; one that is not
    flying home is taking off into the traffic outside C, which takes it to be on the pads,
    so it takes the whole barrier; the centralized program pairs it as well."""
    ctl = decentralized(paper)
    # Both at work (neither flying home, the working layer): d_c + δ_c (paper.yaml's 0.1 m).
    alpha, d_c = paper.controller.alpha_collision, paper.controller.collision_barrier_m
    assert d_c == pytest.approx(paper.controller.collision_radius_m + 0.1)
    cx, cy = paper.charger.center_m
    over_c = state(cx + 0.3, cy)
    assert paper.charger.contains(*over_c.position_m)
    u_j = np.array([-0.2, 0.0])
    outside = state(cx + 1.1, cy, velocity=u_j)
    assert not paper.charger.contains(*outside.position_m)
    d, rhs = ctl.collision_rows(over_c, [outside], returning=False)
    assert rhs[0] == pytest.approx(alpha * (0.8 ** 2 - d_c ** 2) - float(d[0] @ u_j))
    d, rhs = ctl.collision_rows(over_c, [outside], returning=True)      # down to its pad
    assert len(rhs) == 0
    docked = state(cx + 0.3, cy, docked=True)
    assert len(ctl.collision_rows(docked, [outside], returning=False)[1]) == 0
    # The drone outside still takes the one over C to be on the pads.
    assert len(ctl.collision_rows(outside, [over_c], returning=False)[1]) == 0
    team = centralized(paper, 2)
    assert team.same_layer(over_c, False, outside, False)
    assert not team.same_layer(over_c, True, outside, False)


def test_the_collision_margin_widens_only_the_pairs_of_drones_at_work(paper):
    from uav_density_controller.controllers import pair_radius
    from uav_density_controller.layers import air_layers, at_work
    p = dataclasses.replace(paper.controller, collision_margin_m=0.15)
    working, transit = air_layers(False, False), air_layers(True, True)
    assert at_work(False, working) and not at_work(True, transit)
    assert not at_work(True, air_layers(True, False, held=True))     # held, but flying home
    assert pair_radius(p, True, True) == pytest.approx(0.85)
    assert pair_radius(p, True, False) == pair_radius(p, False, False) == 0.7
