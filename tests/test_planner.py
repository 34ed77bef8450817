"""The charger planner: safe, complete paths to C, and the controller flying them home."""

import dataclasses
import math
import time

import numpy as np
import pytest

from charger_planner.planner import (BarrierField, ChargerPlanner, PlannerParams,
                                     distances_to_polyline, path_into_disc, path_length,
                                     plan_to_charger)
from fire_env.fire_model import FireField
from fire_env.regions import unsafe_region
from uav_density_controller.energy import VehicleEnergy, path_energy, step_energy
from uav_density_controller.local_map import LocalMap

from controller_kit import decentralized, state

SIGMA, EPS = 0.15, 0.01


def plan(paper, start, unsafe, neighbours=None, **changes):
    params = dataclasses.replace(PlannerParams(), **changes)
    return plan_to_charger(paper.grid, start, unsafe, paper.charger, params, SIGMA, EPS,
                           neighbours)


def samples(start, path, step=0.01):
    line = np.vstack([start, path])
    for a, b in zip(line[:-1], line[1:]):
        n = max(2, int(math.ceil(np.hypot(*(b - a)) / step)) + 1)
        yield from np.linspace(a, b, n)


def fire_at(paper, seconds):
    field = FireField(paper.grid, paper.fire)
    for _ in range(int(round(seconds / 0.05))):
        field.advance(0.05)
    return unsafe_region(field.temperature, paper.regions)


@pytest.mark.parametrize('seconds', [2.0, 6.0, 10.0])
@pytest.mark.parametrize('start', [(1.5, 1.5), (1.6, -1.5), (-1.7, 1.6), (0.9, 0.2)])
def test_paths_start_at_the_drone_end_in_c_and_stay_safe_everywhere(paper, seconds, start):
    unsafe = fire_at(paper, seconds)
    result = plan(paper, start, unsafe)
    field = BarrierField(paper.grid, unsafe, np.empty((0, 2)), SIGMA, EPS, 0.025)
    if result.status == 'start_unsafe':
        assert not field.is_valid(*start)
        return
    assert result.status == 'ok', result.reason
    assert paper.charger.contains(*result.path[-1])
    for x, y in samples(np.array(start), result.path):
        assert paper.grid.contains(x, y)
        assert field.is_safe(x, y), (x, y)


def wall(paper, gap=None):
    x, y = np.meshgrid(paper.grid.x_centres, paper.grid.y_centres)
    a = np.abs(x) < 0.15
    if gap is not None:
        a &= ~((y > gap[0]) & (y < gap[1]))
    return a


def two_gap_wall(paper):
    """``wall`` with a gap at y in (0.1, 1.1) and open south of y = -1.1."""
    _, y = np.meshgrid(paper.grid.x_centres, paper.grid.y_centres)
    return wall(paper, gap=(0.1, 1.1)) & (y > -1.1)


def test_a_wall_with_one_gap_is_crossed_through_the_gap(paper):
    unsafe = wall(paper, gap=(0.6, 1.6))
    result = plan(paper, (1.5, -0.5), unsafe)
    assert result.status == 'ok', result.reason
    line = np.vstack([(1.5, -0.5), result.path])
    crossings = [a + (b - a) * (a[0] / (a[0] - b[0])) for a, b in zip(line[:-1], line[1:])
                 if a[0] > 0 >= b[0]]
    assert crossings and all(0.6 < c[1] < 1.6 for c in crossings)


def test_a_sealed_charger_is_reported_and_the_last_path_kept(paper):
    planner = ChargerPlanner(paper.grid, paper.charger, PlannerParams(), SIGMA, EPS)
    clear = np.zeros(paper.grid.shape, dtype=bool)
    first = planner.update(0.0, (1.0, 1.0), clear)
    assert first.status == 'ok'
    kept = planner.path.copy()
    x, y = np.meshgrid(paper.grid.x_centres, paper.grid.y_centres)
    ring = np.abs(np.hypot(x + 1.2, y + 1.2) - 0.9) < 0.15          # seals C off
    sealed = planner.update(10.0, (1.0, 1.0), ring)
    assert sealed.status == 'no_path' and 'no safe path' in sealed.reason
    np.testing.assert_array_equal(planner.path, kept)


@pytest.mark.parametrize('start,unsafe_kind,status', [
    ((0.0, 0.0), 'wall', 'start_unsafe'),
    ((5.0, 0.0), 'none', 'outside_domain'),
    ((math.nan, 0.0), 'none', 'outside_domain'),
    ((1.0, 1.0), 'bad', 'bad_unsafe'),
])
def test_bad_requests_give_a_status_not_an_exception(paper, start, unsafe_kind, status):
    unsafe = {'wall': wall(paper), 'none': np.zeros(paper.grid.shape, dtype=bool),
              'bad': np.zeros((3, 3), dtype=bool)}[unsafe_kind]
    result = plan(paper, start, unsafe)
    assert result.status == status and result.path is None and result.reason


def test_an_empty_unsafe_region_gives_the_direct_path(paper):
    result = plan(paper, (1.0, 1.0), np.zeros(paper.grid.shape, dtype=bool))
    assert result.status == 'ok'
    length = np.sum(np.hypot(*np.diff(np.vstack([(1.0, 1.0), result.path]), axis=0).T))
    # Straight towards C's centre, cut where it enters C less the goal margin.
    entry = math.hypot(2.2, 2.2) - (paper.charger.radius_m - paper.planner.goal_margin_m)
    assert length == pytest.approx(entry, rel=0.02)
    assert paper.charger.contains(*result.path[-1])


def test_paths_end_where_they_enter_the_charger():
    path = np.array([[2.0, 0.0], [0.0, 0.0]])
    cut = path_into_disc(path, (0.0, 0.0), 0.5)
    np.testing.assert_allclose(cut, [[2.0, 0.0], [0.5, 0.0]])
    inside = np.array([[0.2, 0.0], [0.0, 0.0]])
    np.testing.assert_array_equal(path_into_disc(inside, (0.0, 0.0), 0.5), inside)


def test_energy_to_follow_the_path_falls_at_the_rate_its_gradient_predicts(paper):
    result = plan(paper, (1.5, -0.5), wall(paper, gap=(0.6, 1.6)))
    x = np.array([1.5, -0.5])
    home = path_energy(x, result.path, paper.charger, paper.energy)
    step = 1e-3 * (result.path[0] - x) / np.hypot(*(result.path[0] - x))
    ahead = path_energy(x + step, result.path, paper.charger, paper.energy)
    assert ahead.energy - home.energy == pytest.approx(home.gradient @ step, rel=1e-6)
    assert ahead.energy - home.energy == pytest.approx(
        -paper.energy.energy_per_metre * 1e-3, rel=1e-6)


def test_neighbours_frozen_in_place_are_part_of_the_barrier(paper):
    unsafe = wall(paper, gap=(0.6, 1.6))
    alone = BarrierField(paper.grid, unsafe, np.empty((0, 2)), SIGMA, EPS, 0.025)
    crowded = BarrierField(paper.grid, unsafe, np.array([[0.25, 1.1]]), SIGMA, EPS, 0.025)
    assert np.all(crowded.h <= alone.h + 1e-12) and np.any(crowded.h < alone.h - 1e-4)


def test_distances_to_a_polyline():
    line = np.array([[0.0, 0.0], [1.0, 0.0], [1.0, 1.0]])
    d = distances_to_polyline(np.array([[0.5, 0.2], [2.0, 0.5], [-1.0, 0.0]]), line)
    np.testing.assert_allclose(d, [0.2, 1.0, 1.0])


def test_a_low_drone_behind_a_fire_flies_around_it_and_reaches_c(paper):
    """Closed loop, noise-free: controller and planner together; E ≥ E_min throughout."""
    unsafe = wall(paper, gap=(0.6, 1.6))
    ctl = decentralized(paper)
    planner = ChargerPlanner(paper.grid, paper.charger, PlannerParams(), SIGMA, EPS)
    x = np.array([1.5, -0.5])
    planner.update(0.0, x, unsafe)
    need = path_energy(x, planner.path, paper.charger, paper.energy).energy
    vehicle = VehicleEnergy(energy=paper.energy.min_energy + need + 0.03, water=1.0,
                            docked=False)
    empty = LocalMap(paper.grid, paper.sensing.certainty_decay_s)
    lowest = vehicle.energy
    for k in range(1500):
        t = k * 0.05
        planner.update(t, x, unsafe)
        own = state(*x, water=vehicle.water, energy=vehicle.energy, docked=vehicle.docked)
        result = ctl.step(t, own, [], empty, unsafe, planner.path)
        assert result.status in ('ok', 'docked'), result.reason
        vehicle = step_energy(vehicle, result.velocity_mps, result.flow_ps, 0.05,
                              paper.charger.contains(*x), paper.energy)
        x = x + result.velocity_mps * 0.05
        lowest = min(lowest, vehicle.energy)
        if vehicle.docked:
            break
    assert vehicle.docked, f'did not reach the charger; at {x}'
    assert lowest >= paper.energy.min_energy


def test_with_the_controllers_guard_band_the_planner_keeps_the_same_margin_from_a(paper):
    """A path keeps out of A widened by controller.safety_margin_m, as the controller does."""
    from uav_density_controller.coefficients import guard_band
    unsafe = fire_at(paper, 6.0)
    margin = 0.2
    plain = BarrierField(paper.grid, unsafe, np.empty((0, 2)), SIGMA, EPS, 0.025)
    guarded = BarrierField(paper.grid, unsafe, np.empty((0, 2)), SIGMA, EPS, 0.025, margin)
    widened = BarrierField(paper.grid, guard_band(unsafe.astype(float), paper.grid.cell_m,
                                                  margin) > 0, np.empty((0, 2)), SIGMA, EPS,
                           0.025)
    assert np.array_equal(guarded.safe, widened.safe)
    assert guarded.safe.sum() < plain.safe.sum()
    planner = ChargerPlanner(paper.grid, paper.charger, PlannerParams(), SIGMA, EPS,
                             margin_m=margin)
    start = (1.5, 1.5)
    result = planner.update(0.0, start, unsafe)
    assert result.status == 'ok', result.reason
    for x, y in samples(np.array(start), result.path):
        assert guarded.is_safe(x, y), (x, y)


def edge_start(paper, unsafe, y=-0.5):
    """A point on the line y = const just past the valid set's edge, right of the wall."""
    field = BarrierField(paper.grid, unsafe, np.empty((0, 2)), SIGMA, EPS, 0.025)
    xs = np.arange(0.15, 1.5, 0.005)
    first_valid = next(x for x in xs if field.is_valid(x, y))
    return field, (first_valid - 0.03, y)


def test_a_start_at_the_edge_is_planned_from_the_nearest_valid_point(paper):
    unsafe = wall(paper, gap=(0.6, 1.6))
    field, start = edge_start(paper, unsafe)
    assert not field.is_valid(*start)
    assert plan(paper, start, unsafe).status == 'start_unsafe'      # escape_m = 0: off
    result = plan(paper, start, unsafe, escape_m=0.3)
    assert result.status == 'ok', result.reason
    assert 'nearest valid point' in result.reason
    first = result.path[0]
    assert field.is_valid(*first)
    assert result.escape_m == pytest.approx(math.hypot(*(first - start)))
    assert 0.0 < result.escape_m <= 0.05
    assert paper.charger.contains(*result.path[-1])
    for x, y in samples(first, result.path[1:]):
        assert field.is_safe(x, y), (x, y)


def test_a_start_deep_in_a_is_refused_with_the_escape_distance(paper):
    result = plan(paper, (0.0, 0.0), wall(paper), escape_m=0.1)
    assert result.status == 'start_unsafe' and '0.1 m' in result.reason


def test_a_kept_path_is_judged_beyond_the_way_out_of_the_edge(paper):
    from charger_planner.planner import path_is_safe
    unsafe = wall(paper, gap=(0.6, 1.6))
    field, start = edge_start(paper, unsafe)
    result = plan(paper, start, unsafe, escape_m=0.3)
    # From the edge the first stretch is not valid: a kept path is judged past the way out.
    assert not path_is_safe(field, np.array(start), result.path)
    assert path_is_safe(field, np.array(start), result.path,
                        leeway_m=result.escape_m + field.fine_cell)


def test_a_negative_escape_distance_is_refused_by_name():
    from fire_env.params import ParameterError
    with pytest.raises(ParameterError, match='planner.escape_m'):
        PlannerParams(escape_m=-0.1)


@pytest.mark.parametrize('changes,name', [({'attempts': 0}, 'planner.attempts'),
                                          ({'attempts': 2.5}, 'planner.attempts'),
                                          ({'straight_enough': 0.9}, 'planner.straight_enough'),
                                          ({'max_plan_iterations': 0},
                                           'planner.max_plan_iterations'),
                                          ({'max_plan_iterations': 100.0},
                                           'planner.max_plan_iterations'),
                                          ({'max_plan_iterations': True},
                                           'planner.max_plan_iterations'),
                                          ({'max_plan_time_s': 0.0},
                                           'planner.max_plan_time_s')])
def test_bad_attempt_settings_are_refused_by_name(changes, name):
    from fire_env.params import ParameterError
    with pytest.raises(ParameterError, match=name):
        PlannerParams(**changes)


def narrow_gap(paper):
    """``wall`` with a gap at y in (0.6, 1.4): RRT-Connect needs tens to hundreds of
    iterations to find it (a gap 0.05 m narrower: none in 4000)."""
    return wall(paper, gap=(0.6, 1.4))


def test_a_search_stops_after_its_iterations_and_says_so(paper):
    x, y = np.meshgrid(paper.grid.x_centres, paper.grid.y_centres)
    sealed = np.abs(np.hypot(x + 1.2, y + 1.2) - 0.9) < 0.15
    result = plan(paper, (1.0, 1.0), sealed, max_plan_iterations=700)
    assert result.status == 'no_path' and result.iterations == 700 and not result.timed_out
    assert result.searches == ((700, False),)
    assert 'in 700 iterations' in result.reason
    capped = plan(paper, (1.0, 1.0), sealed, max_plan_iterations=10 ** 9, max_plan_time_s=0.01)
    assert capped.status == 'no_path' and capped.timed_out and 'in 0.01 s' in capped.reason
    found = plan(paper, (1.5, -0.5), narrow_gap(paper), attempts=1)
    assert found.status == 'ok' and 0 < found.iterations < 700 and not found.timed_out
    assert found.searches == ((found.iterations, True),)


def test_a_plan_is_the_same_on_a_slower_machine(paper, monkeypatch):
    # The search's budget is counted in iterations, so a machine that checks states slower
    # finds the same path from the same seed: here each check costs 40 µs more. This seed's
    # search of the narrow gap takes 570 iterations, and slowed so it had found nothing in
    # the 0.02 s its budget once was (35 iterations). The wall-clock cap is lifted: the slowed
    # search takes about 0.15 s, and the cap is not what this is about.
    unsafe = narrow_gap(paper)
    paths = []
    for delay_s in (0.0, 40e-6):
        checker = BarrierField.validity_checker

        def slow(field, delay_s=delay_s, checker=checker):
            valid = checker(field)

            def check(state):
                until = time.perf_counter() + delay_s
                while time.perf_counter() < until:
                    pass
                return valid(state)
            return check
        monkeypatch.setattr(BarrierField, 'validity_checker', slow)
        planner = ChargerPlanner(paper.grid, paper.charger,
                                 PlannerParams(attempts=1, max_plan_time_s=60.0), SIGMA, EPS,
                                 seed=26)
        result = planner.update(0.0, (1.5, -0.5), unsafe)
        assert result.status == 'ok' and not result.timed_out
        paths.append((result.path.round(12).tolist(), result.iterations, result.plan_time_s))
        monkeypatch.undo()
    assert paths[0][:2] == paths[1][:2] and paths[0][1] > 300
    assert paths[1][2] > 0.02, 'the slow machine took longer than the old budget'


def test_the_validity_callback_is_is_valid(paper):
    field = BarrierField(paper.grid, fire_at(paper, 6.0), np.empty((0, 2)), SIGMA, EPS, 0.025)
    valid = field.validity_checker()
    x_min, x_max, y_min, y_max = paper.grid.bounds
    rng = np.random.default_rng(11)
    points = list(rng.uniform(x_min - 0.2, x_max + 0.2, size=(4000, 2)))
    # The domain's corners and edges, and just outside them.
    points += [(x, y) for x in (x_min, x_max, x_max + 1e-9, 0.0)
               for y in (y_min, y_max, y_min - 1e-9, 0.0)]
    assert any(field.is_valid(*p) for p in points) and not all(field.is_valid(*p)
                                                               for p in points)
    for x, y in points:
        assert valid((float(x), float(y))) == field.is_valid(x, y), (x, y)


def test_a_path_the_long_way_round_is_planned_again(paper):
    # A wall between the drone and C with two gaps: through the near one the way is 3.3 m,
    # through the far one, at the south wall, 4.2 m or more. RRT-Connect alone goes the long
    # way about one plan in four; keeping the shortest of six, hardly ever.
    unsafe = two_gap_wall(paper)
    start = np.array([1.2, 1.4])

    def long_ways(attempts):
        lengths = [path_length(start, plan(paper, start, unsafe, attempts=attempts).path)
                   for _ in range(40)]
        assert min(lengths) > 3.2
        return sum(length > 3.8 for length in lengths)

    assert long_ways(1) >= 3
    assert long_ways(6) <= 1


def test_a_planners_paths_do_not_depend_on_what_was_planned_before(paper):
    # The same drone's planner in a run of the same seed plans the same paths, whatever other
    # plans the process made first, and another drone's planner draws other random numbers.
    unsafe = two_gap_wall(paper)

    def paths(drone, seed=7):
        planner = ChargerPlanner(paper.grid, paper.charger, PlannerParams(attempts=1), SIGMA,
                                 EPS, seed=seed, drone=drone)
        found = []
        for k in range(6):        # every update replans: each one a quarter period later
            planner.path = None
            planner.update(0.5 * k, (1.2, 1.4), unsafe)
            found.append(planner.path.round(9).tolist())
        return found

    first = paths(drone=1)
    for _ in range(5):            # plans in between draw from OMPL's generator
        plan(paper, (1.2, 1.4), unsafe)
    assert paths(drone=1) == first
    assert len({str(p) for p in first}) > 1, 'the plans of one planner differ'
    assert paths(drone=2) != first and paths(drone=1, seed=8) != first


def test_plan_seeds_are_a_function_of_seed_drone_and_count():
    from charger_planner.planner import plan_seed
    seeds = {plan_seed(s, d, k) for s in (0, 1) for d in (0, 1, 2) for k in range(50)}
    assert len(seeds) == 300 and 0 not in seeds
    assert plan_seed(3, 1, 4) == plan_seed(3, 1, 4) and 0 < plan_seed(-1, 0, 0) < 2 ** 32


@pytest.mark.parametrize('shape,factor', [((40, 40), 4), ((13, 29), 3), ((6, 5), 1)])
def test_the_fine_mask_is_ndimage_zoom_and_erosion(shape, factor):
    from scipy import ndimage
    from charger_planner.planner import erode_3x3, upsample_linear
    h = np.random.default_rng(3).normal(scale=0.01, size=shape)
    zoomed = ndimage.zoom(h, factor, order=1, mode='nearest', grid_mode=True)
    fine = upsample_linear(h, factor)
    np.testing.assert_allclose(fine, zoomed, rtol=0, atol=1e-15)
    safe = zoomed >= 0.0
    np.testing.assert_array_equal(erode_3x3(safe), ndimage.binary_erosion(
        safe, np.ones((3, 3), dtype=bool), border_value=1))


def test_a_gap_the_growing_fire_will_have_closed_is_no_way_home(paper):
    # A wall of fire from the south wall to y = 1.4 with a 1 m gap straight ahead, between
    # the drone and C, whose edges are growing; the long way round is north of the wall.
    x, y = np.meshgrid(paper.grid.x_centres, paper.grid.y_centres)
    unsafe = wall(paper, gap=(-1.7, -0.7)) & (y < 1.4)
    growth = unsafe & (np.abs(y + 1.2) < 0.9)
    start = (1.5, -1.2)

    def crossings(result):
        line = np.vstack([start, result.path])
        return [a[1] + (b[1] - a[1]) * (a[0] / (a[0] - b[0]))
                for a, b in zip(line[:-1], line[1:]) if a[0] > 0 >= b[0]]
    today = plan(paper, start, unsafe)
    assert today.status == 'ok' and crossings(today)
    assert all(-1.7 < c < -0.7 for c in crossings(today))
    # Its edges advance 0.4 m per metre flown, up to 0.5 m from each side: the gap is closed
    # by the time the drone gets there, 1.5 m on, and the way home is round the wall's end.
    ahead = plan_to_charger(paper.grid, start, unsafe, paper.charger,
                            PlannerParams(front_reach=0.4, front_horizon_m=0.5), SIGMA, EPS,
                            growth=growth)
    assert ahead.status == 'ok', ahead.reason
    assert crossings(ahead) and all(c > 1.4 for c in crossings(ahead))
    # A fire that has stopped growing is planned around as it is.
    still = plan_to_charger(paper.grid, start, unsafe, paper.charger,
                            PlannerParams(front_reach=0.4), SIGMA, EPS,
                            growth=np.zeros_like(unsafe))
    assert all(-1.7 < c < -0.7 for c in crossings(still))


def test_the_growing_edge_is_what_turned_unsafe_within_the_window(paper):
    planner = ChargerPlanner(paper.grid, paper.charger, PlannerParams(front_reach=0.4), SIGMA,
                             EPS)
    before = np.zeros(paper.grid.shape, dtype=bool)
    before[5:10, 5:10] = True
    after = before.copy()
    after[10, 5:10] = True
    assert planner._growth(0.0, before) is None           # nothing a window old yet
    assert planner._growth(0.5, before) is None
    growth = planner._growth(1.2, after)
    assert growth.sum() == 5 and growth[10, 5:10].all()
    assert not planner._growth(2.6, after).any()          # it stopped growing
    assert planner._growth(2.7, np.zeros((3, 3), dtype=bool)) is None


def test_a_negative_front_reach_is_refused_by_name():
    with pytest.raises(ValueError, match='planner.front_reach'):
        PlannerParams(front_reach=-0.1)


@pytest.mark.parametrize('share, team_size, part', [('neighbourhood', 10, EPS / 2),
                                                     ('team', 10, EPS / 10),
                                                     ('team', 1, EPS)])
def test_a_plan_checks_the_part_of_epsilon_the_drones_controller_keeps(paper, share,
                                                                       team_size, part):
    """By neighbourhood, the drone and the neighbour it is given share ε; by team, ε / N;
    a centralized team ('team' of 1) the whole ε."""
    unsafe = fire_at(paper, 6.0)
    neighbour = np.array([[1.5, 0.8]])
    planner = ChargerPlanner(paper.grid, paper.charger, PlannerParams(), SIGMA, EPS,
                             share=share, team_size=team_size)
    result = planner.update(0.0, (1.5, 1.5), unsafe, neighbour)
    expected = BarrierField(paper.grid, unsafe, neighbour, SIGMA, part, 0.025)
    np.testing.assert_allclose(result.field.h, expected.h, rtol=0, atol=1e-15)
    with pytest.raises(ValueError, match='neighbourhood or team'):
        ChargerPlanner(paper.grid, paper.charger, PlannerParams(), SIGMA, EPS, share='all')


@pytest.mark.parametrize('centralized, share, team_size', [(False, 'neighbourhood', 10),
                                                           (True, 'team', 1)])
def test_a_drones_planner_takes_its_controllers_part_of_epsilon(paper, centralized, share,
                                                                team_size):
    """The batch loop and the planner node build it alike: a centralized team's planner
    checks the whole ε; a decentralized drone's, ``controller.safety_share`` in its team."""
    planner = ChargerPlanner.for_controller(paper.grid, paper.charger, paper.planner,
                                            paper.controller, 3, centralized, 10)
    assert (planner.share, planner.team_size) == (share, team_size)
    assert planner.epsilon == paper.controller.safety_epsilon
    assert planner.sigma_m == paper.controller.sigma_localization_m
    assert planner.margin_m == paper.controller.safety_margin_m
