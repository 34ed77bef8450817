"""Benchmarks: commands that print figures (never timed assertions in tests).

``firefleet bench fire``: wall time of one 0.05 s step of the fire model on growing grids.

* 40×40: the paper's scenario itself (4 m at 0.1 m).
* 400×400 and 1000×1000: 4 km and 10 km squares at 10 m cells, with the paper's fire scaled
  to the domain (ignitions at the same relative places and sizes), a 3 m/s east, 1 m/s north
  wind, and η scaled with Δ² so that a step takes the paper's number of sub-steps. The model
  is dense, so the cost per cell does not depend on how much of the domain burns.

Each grid is timed twice in the same run: the fire alone, and with ``sprays`` drones' water in
every step (default 10, the paper's largest team) spread on a circle of a quarter of the side
around the centre, each spraying at 0.1 /s.
"""

from __future__ import annotations

import dataclasses
import math
import platform
import statistics
import time
from typing import Any

import numpy as np

from fire_env.fire_model import FireField
from fire_env.grid import GridParams
from fire_env.params import ParameterError
from firefleet.scenario import Scenario

FIRE_GRID_SIZES = (40, 400, 1000)
LARGE_CELL_M = 10.0
LARGE_WIND_MPS = (3.0, 1.0)
BENCH_SPRAYS = 10
BENCH_FLOW_PS = 0.1


def fire_bench_scenario(cells_per_side: int, base: Scenario) -> Scenario:
    """The benchmark scenario for an n×n grid (the base scenario itself when it is n×n)."""
    if base.grid.nx == cells_per_side:
        return base
    side = cells_per_side * LARGE_CELL_M
    scale = side / base.grid_params.side_m
    fire = dataclasses.replace(
        base.fire,
        diffusivity_m2ps=base.fire.diffusivity_m2ps * (LARGE_CELL_M / base.grid.cell_m) ** 2,
        wind_mps=LARGE_WIND_MPS,
        wind_field_file='',
        ignition_x_m=tuple(x * scale for x in base.fire.ignition_x_m),
        ignition_y_m=tuple(y * scale for y in base.fire.ignition_y_m),
        ignition_radius_m=base.fire.ignition_radius_m * scale)
    grid = GridParams(side_m=side, cell_m=LARGE_CELL_M)
    return dataclasses.replace(base, grid_params=grid, fire=fire, source='')


def machine() -> dict[str, Any]:
    """What the figures were measured on, with two speed references: the controller step is
    mostly Python around small numpy calls, so its time moves with these between machines
    (docs/benchmarks.md)."""
    return {'python': platform.python_version(), 'numpy': np.__version__,
            'processor': platform.machine(), 'cpu': cpu_model(),
            'python_loop_ns': _best_ns(_python_loop, 1_000_000),
            'numpy_call_ns': _best_ns(_numpy_calls, 100_000)}


def cpu_model() -> str:
    """The CPU's model name (Linux: /proc/cpuinfo), or the platform's processor string."""
    try:
        with open('/proc/cpuinfo', encoding='utf-8') as info:
            for line in info:
                if line.startswith('model name'):
                    return line.split(':', 1)[1].strip()
    except OSError:
        pass
    return platform.processor() or platform.machine()


def _python_loop(count: int) -> None:
    total = 0
    for k in range(count):
        total += k


def _numpy_calls(count: int) -> None:
    small = np.ones(4)
    for _ in range(count):
        small.sum()


def _best_ns(work, count: int, repeats: int = 3) -> float:
    """Nanoseconds per iteration of ``work(count)``, the best of ``repeats``."""
    best = math.inf
    for _ in range(repeats):
        started = time.perf_counter()
        work(count)
        best = min(best, time.perf_counter() - started)
    return round(best / count * 1e9, 1)


def machine_line(result: dict[str, Any]) -> str:
    m = result.get('machine', {})
    return (f'machine: {m.get("cpu", "?")}, Python {m.get("python", "?")}, numpy '
            f'{m.get("numpy", "?")}; a Python loop step {m.get("python_loop_ns", "?")} ns, '
            f'a small numpy call {m.get("numpy_call_ns", "?")} ns')


def percentile(values: list[float], q: float) -> float:
    return float(np.percentile(np.asarray(values), q))


def bench_sprays(scenario: Scenario, count: int) -> np.ndarray:
    """``count`` sprays (x, y, flow) on a circle of radius side/4 around the domain centre."""
    angles = 2 * np.pi * np.arange(count) / max(count, 1)
    radius = scenario.grid_params.side_m / 4
    return np.column_stack([scenario.grid_params.center_x_m + radius * np.cos(angles),
                            scenario.grid_params.center_y_m + radius * np.sin(angles),
                            np.full(count, BENCH_FLOW_PS)])


def bench_fire(base: Scenario, sizes: tuple[int, ...] = FIRE_GRID_SIZES,
               simulated_s: float = 5.0, min_steps: int = 20,
               sprays: int = BENCH_SPRAYS) -> dict[str, Any]:
    """Time ``FireField.advance(dt)`` on each grid size, without and with sprays."""
    rows = []
    for n in sizes:
        sc = fire_bench_scenario(n, base)
        for count in sorted({0, sprays}):
            rows.append(_time_fire(sc, bench_sprays(sc, count), simulated_s, min_steps))
    return {
        'benchmark': 'fire',
        'dt_s': base.run.dt_s,
        'machine': machine(),
        'rows': rows,
    }


def _time_fire(sc: Scenario, water: np.ndarray, simulated_s: float,
               min_steps: int) -> dict[str, Any]:
    dt = sc.run.dt_s
    field = FireField(sc.grid, sc.fire, sc.wind())
    steps = max(min_steps, int(round(simulated_s / dt)))
    field.advance(dt, water)   # warm the weight cache and the allocator
    times_ms = []
    for _ in range(steps):
        started = time.perf_counter()
        field.advance(dt, water)
        times_ms.append((time.perf_counter() - started) * 1e3)
    n = sc.grid.nx
    median = statistics.median(times_ms)
    return {
        'grid': f'{n}x{n}',
        'cells': n * n,
        'cell_m': sc.grid.cell_m,
        'side_m': sc.grid_params.side_m,
        'sprays': len(water),
        'substeps_per_step': field.substeps(dt),
        'steps_timed': steps,
        'ms_per_step_median': median,
        'ms_per_step_p95': percentile(times_ms, 95),
        'ns_per_cell_substep': median * 1e6 / (n * n * field.substeps(dt)),
        'realtime_factor': dt * 1e3 / median,
    }


def format_fire_table(result: dict[str, Any]) -> str:
    header = (f'fire model: wall time per {result["dt_s"]} s of simulated time (one core)\n'
              f'{"grid":>10} {"cell m":>7} {"sprays":>6} {"substeps":>8} {"median ms":>10} '
              f'{"p95 ms":>9} {"ns/cell":>8} {"x realtime":>10}')
    lines = [header]
    for r in result['rows']:
        lines.append(f'{r["grid"]:>10} {r["cell_m"]:>7g} {r["sprays"]:>6d} '
                     f'{r["substeps_per_step"]:>8d} '
                     f'{r["ms_per_step_median"]:>10.3f} {r["ms_per_step_p95"]:>9.3f} '
                     f'{r["ns_per_cell_substep"]:>8.1f} {r["realtime_factor"]:>10.1f}')
    return '\n'.join(lines)


# -- controllers ------------------------------------------------------------------------------

CONTROLLER_GRIDS = (40, 101, 1000)
CENTRALIZED_SIZES = (2, 4, 6, 8, 10, 20, 50)
PLUS_CENTRE = (-1.0, -0.9)   # by the charger, clear of the ignitions


def plus_offsets(scenario: Scenario) -> np.ndarray:
    """Five drones in a plus, the centre one first: its four neighbours sit halfway between
    the collision barrier's distance (d_c + δ_c) and the detection radius, so that once the
    centre drone is in the air it has four neighbours and none of its collision rows has to
    give way for the estimates' error."""
    barrier, radius = scenario.controller.collision_barrier_m, scenario.sensing.detection_radius_m
    if barrier >= radius:
        raise ParameterError(f'the four-neighbour formation needs controller.collision_radius_m + '
                             f'controller.collision_margin_m ({barrier:g} m) below '
                             f'sensing.detection_radius_m ({radius:g} m)')
    arm = 0.5 * (barrier + radius)
    return arm * np.array([(0.0, 0.0), (1.0, 0.0), (-1.0, 0.0), (0.0, 1.0), (0.0, -1.0)])


def same_cells_bigger_domain(base: Scenario, cells_per_side: int) -> Scenario:
    """The base scenario on an n×n grid of the same cell size (the fire and charger unmoved)."""
    if base.grid.nx == cells_per_side:
        return base
    grid = GridParams(side_m=cells_per_side * base.grid.cell_m, cell_m=base.grid.cell_m,
                      center_x_m=base.grid_params.center_x_m,
                      center_y_m=base.grid_params.center_y_m)
    return dataclasses.replace(base, grid_params=grid, source='')


def _summarise(times_s: list[float], results: list) -> dict[str, Any]:
    ms = [t * 1e3 for t in times_s]
    count = max(len(results), 1)
    relaxed = sum(r.status == 'relaxed' for r in results)
    failed = sum(r.status == 'hover' for r in results)
    answered = [r for r in results if r.solver]
    # Steps the nominal pass-through answered (no solver call) are counted apart.
    solved = [r for r in answered if r.solver != 'nominal']
    # None where no step was timed (a formation whose centre drone has not taken off yet).
    return {'steps_timed': len(ms), 'ms_median': statistics.median(ms) if ms else None,
            'ms_p95': percentile(ms, 95) if ms else None, 'infeasible_share': relaxed / count,
            'hover_share': failed / count,
            'nominal_share': (len(answered) - len(solved)) / count,
            'osqp_share': sum(r.solver == 'osqp' for r in solved) / max(len(solved), 1),
            'iterations_median': statistics.median([r.iterations for r in solved] or [0]),
            'gave_way_share': {name: sum(name in r.relaxed for r in results) / count
                               for name in ('energy', 'safety', 'collision')}}


def with_solver(scenario: Scenario, solver: str) -> Scenario:
    return dataclasses.replace(scenario, controller=dataclasses.replace(scenario.controller,
                                                                        qp_solver=solver))


def bench_decentralized(base: Scenario, cells: int, steps: int, seed: int = 0) -> dict[str, Any]:
    """One drone's full step (map update, coefficients, solve) in a 5-drone closed loop."""
    from firefleet.team import TeamRun
    sc = same_cells_bigger_domain(base, cells)
    plus = plus_offsets(sc)
    run = TeamRun(sc, len(plus), 'decentralized', seed=seed, start=np.array(PLUS_CENTRE) + plus)
    times, results, battery = [], [], []
    for _ in range(steps):
        times.extend(run.step())
        results.extend(run.last)
        battery.append(min(v.energy for v in run.vehicles))
    return {'program': 'decentralized', 'solver': sc.controller.qp_solver,
            'grid': f'{cells}x{cells}', 'drones': len(plus),
            **_summarise(times, results), 'min_battery': min(battery),
            'mean_neighbours': float(np.mean([r.neighbours for r in results]))}


def bench_four_neighbours(base: Scenario, cells: int, steps: int, seed: int = 0,
                          centre_first: bool = False) -> dict[str, Any]:
    """The centre drone's full step, timed on the steps it has exactly 4 neighbours.

    The same closed loop of five, but after each step the four others are put back on the
    plus around the centre drone's true position, flying its velocity: a formation, so that
    once the centre drone has taken off every step of it is one with 4 neighbours (in the
    free closed loop the team spreads out within a second or two). The centre drone is
    stepped last of the five, as four of every five calls of the free loop follow another
    controller's call; stepped
    first (``centre_first``), it runs straight after the simulator's fire step, whose sweep
    over a 1000×1000 grid leaves every cache cold (``docs/benchmarks.md`` has both).
    """
    from firefleet.team import TeamRun
    sc = same_cells_bigger_domain(base, cells)
    plus = plus_offsets(sc)
    offsets = plus if centre_first else np.roll(plus, -1, axis=0)
    centre = 0 if centre_first else len(offsets) - 1
    others = [k for k in range(len(offsets)) if k != centre]
    run = TeamRun(sc, len(offsets), 'decentralized', seed=seed,
                  start=np.array(PLUS_CENTRE) + offsets)
    times, results, battery = [], [], []
    for _ in range(steps):
        step_times = run.step()
        result = run.last[centre]
        if result.neighbours == 4:
            times.append(step_times[centre])
        results.append(result)
        battery.append(run.vehicles[centre].energy)
        run.position[others] = run.position[centre] + offsets[others]
        run.velocity[others] = run.velocity[centre]
    return {'program': 'decentralized', 'solver': sc.controller.qp_solver,
            'grid': f'{cells}x{cells}', 'drones': len(offsets),
            **_summarise(times, results), 'min_battery': min(battery),
            'mean_neighbours': 4.0 if times else 0.0,
            'formation': 'centre first' if centre_first else 'centre last'}


def bench_centralized(base: Scenario, cells: int, n: int, steps: int,
                      seed: int = 0) -> dict[str, Any]:
    """One team step of the centralized program for n drones (a lattice by the charger)."""
    from firefleet.team import TeamRun
    sc = same_cells_bigger_domain(base, cells)
    run = TeamRun(sc, n, 'centralized', seed=seed)
    times, results, battery = [], [], []
    for _ in range(steps):
        times.extend(run.step())
        results.extend(run.last)
        battery.append(min(v.energy for v in run.vehicles))
    return {'program': 'centralized', 'solver': sc.controller.qp_solver,
            'grid': f'{cells}x{cells}', 'drones': n,
            **_summarise(times, results), 'min_battery': min(battery)}


def bench_controller(base: Scenario, steps: int = 200,
                     sizes: tuple[int, ...] = CENTRALIZED_SIZES,
                     grids: tuple[int, ...] = CONTROLLER_GRIDS,
                     solvers: tuple[str, ...] = ('clarabel', 'osqp')) -> dict[str, Any]:
    """Decentralized per-drone step on every grid; centralized team step for each size on the
    grids up to 101×101 (the centralized program integrates over the whole grid); each with
    every solver, in the same run."""
    rows = []
    for solver in solvers:
        sc = with_solver(base, solver)
        rows.extend(bench_decentralized(sc, cells, steps) for cells in grids)
        rows.extend(bench_four_neighbours(sc, cells, steps) for cells in grids)
        for cells in grids:
            if cells <= 101:
                rows.extend(bench_centralized(sc, cells, n, steps) for n in sizes)
    return {'benchmark': 'controller', 'dt_s': base.run.dt_s, 'steps_per_row': steps,
            'machine': machine(),
            'rows': rows}


def format_controller_table(result: dict[str, Any]) -> str:
    lines = [f'controller step wall time, closed loop of {result["steps_per_row"]} steps of '
             f'{result["dt_s"]} s from ignition (one core)',
             f'{"program":>13} {"solver":>8} {"grid":>9} {"drones":>6} {"nbrs":>5} '
             f'{"median ms":>9} {"p95 ms":>8} '
             f'{"iters":>5} {"nominal":>7} {"infeasible":>10} {"E/S/C %":>9} {"hover":>6} '
             f'{"by OSQP":>7} {"min E":>6}',
             '(nbrs: neighbours per timed step, mean; "4 fm": the centre drone of a formation, '
             '4 at every step; iters: median solver iterations per solver call; nominal: steps '
             'whose nominal input met every constraint, answered without a solver call; '
             'infeasible: steps where a constraint gave way; E/S/C: energy, safety, collision; '
             'min E: lowest true battery)', machine_line(result)]
    for r in result['rows']:
        neighbours = ('4 fm' if r.get('formation') else
                      f'{r["mean_neighbours"]:.1f}' if 'mean_neighbours' in r else
                      f'{r["drones"] - 1}')
        lines.append(f'{r["program"]:>13} {r["solver"]:>8} {r["grid"]:>9} {r["drones"]:>6d} '
                     f'{neighbours:>5} '
                     f'{_ms(r["ms_median"]):>9} {_ms(r["ms_p95"]):>8} '
                     f'{r["iterations_median"]:>5.0f} '
                     f'{100 * r["nominal_share"]:>6.1f}% '
                     f'{100 * r["infeasible_share"]:>9.1f}% {_gave_way(r):>9} '
                     f'{100 * r["hover_share"]:>5.1f}% '
                     f'{100 * r["osqp_share"]:>6.1f}% {r["min_battery"]:>6.3f}')
    return '\n'.join(lines)


def _ms(value: float | None) -> str:
    return '-' if value is None else f'{value:.3f}'


def _gave_way(row: dict[str, Any]) -> str:
    shares = row['gave_way_share']
    return '/'.join(f'{100 * shares[k]:.0f}' for k in ('energy', 'safety', 'collision'))


# -- planner ----------------------------------------------------------------------------------

PLANNER_STAGES_S = (0.0, 5.0, 10.0, 15.0, 20.0)
PLANNER_STARTS = 20
# Plans per start and planner; a path longer than LONG_WAY times the shortest found from the
# same start (by either planner) went the long way round.
PLANNER_REPEATS = 5
LONG_WAY = 1.2


def bench_planner(base: Scenario, stages_s: tuple[float, ...] = PLANNER_STAGES_S,
                  starts: int = PLANNER_STARTS, seed: int = 0,
                  repeats: int = PLANNER_REPEATS) -> dict[str, Any]:
    """Planning time from random safe starts to C on the uncontrolled fire at several times,
    and how often a path goes the long way round: the scenario's planner against one
    RRT-Connect plan per request (``planner.attempts`` = 1), ``repeats`` plans each per
    start."""
    from charger_planner.planner import BarrierField, path_length, plan_to_charger, seed_ompl
    from fire_env.regions import unsafe_region

    seed_ompl(seed)
    rng = np.random.default_rng(seed)
    field = FireField(base.grid, base.fire, base.wind())
    x_min, x_max, y_min, y_max = base.grid.bounds
    planners = {'single': dataclasses.replace(base.planner, attempts=1),
                'scenario': base.planner}
    rows, elapsed = [], 0.0
    for stage in sorted(stages_s):
        while elapsed < stage - 1e-9:
            field.advance(base.run.dt_s)
            elapsed += base.run.dt_s
        unsafe = unsafe_region(field.temperature, base.regions)
        barrier = BarrierField(base.grid, unsafe, np.empty((0, 2)),
                               base.controller.sigma_localization_m,
                               base.controller.safety_epsilon, base.planner.check_resolution_m)
        candidates = np.column_stack([rng.uniform(x_min + 0.2, x_max - 0.2, 50 * starts),
                                      rng.uniform(y_min + 0.2, y_max - 0.2, 50 * starts)])
        safe = [c for c in candidates if barrier.is_valid(*c)][:starts]
        times, statuses = [], {}
        long_ways = {name: 0 for name in planners}
        paths = {name: 0 for name in planners}
        for start in safe:
            lengths = {name: [] for name in planners}
            for name, params in planners.items():
                for _ in range(repeats):
                    result = plan_to_charger(base.grid, start, unsafe, base.charger, params,
                                             base.controller.sigma_localization_m,
                                             base.controller.safety_epsilon)
                    if result.status == 'ok':
                        lengths[name].append(path_length(start, result.path))
                    if name == 'scenario':
                        statuses[result.status] = statuses.get(result.status, 0) + 1
                        if result.status in ('ok', 'no_path'):
                            times.append(result.plan_time_s * 1e3)
            shortest = min((v for found in lengths.values() for v in found), default=None)
            for name, found in lengths.items():
                paths[name] += len(found)
                long_ways[name] += sum(v > LONG_WAY * shortest for v in found)
        rows.append({'fire_time_s': stage, 'unsafe_area_m2':
                     float(unsafe.sum()) * base.grid.cell_area_m2,
                     'plans_timed': len(times),
                     'ms_median': statistics.median(times) if times else None,
                     'ms_p95': percentile(times, 95) if times else None,
                     'statuses': statuses,
                     'long_way_share': {name: long_ways[name] / paths[name] if paths[name]
                                        else None for name in planners}})
    return {'benchmark': 'planner', 'starts_per_stage': starts, 'repeats': repeats,
            'max_plan_iterations': base.planner.max_plan_iterations,
            'max_plan_time_s': base.planner.max_plan_time_s,
            'attempts': base.planner.attempts, 'long_way_factor': LONG_WAY,
            'machine': machine(),
            'rows': rows}


def format_planner_table(result: dict[str, Any]) -> str:
    lines = [f'planner: time per plan to the charger from up to {result["starts_per_stage"]} '
             f'random safe starts, {result["repeats"]} plans each (budget '
             f'{result["max_plan_iterations"]} iterations or {result["max_plan_time_s"]} s '
             f'a search, up to {result["attempts"]} attempts)',
             f'{"fire t s":>8} {"A m2":>6} {"timed":>5} {"median ms":>9} {"p95 ms":>8} '
             f'{"long 1":>7} {"long":>6}  statuses']

    def share(value):
        return '' if value is None else f'{100 * value:.1f}%'

    for r in result['rows']:
        median = '' if r['ms_median'] is None else f'{r["ms_median"]:.2f}'
        p95 = '' if r['ms_p95'] is None else f'{r["ms_p95"]:.2f}'
        statuses = ', '.join(f'{k} {v}' for k, v in sorted(r['statuses'].items()))
        lines.append(f'{r["fire_time_s"]:>8.1f} {r["unsafe_area_m2"]:>6.2f} '
                     f'{r["plans_timed"]:>5d} {median:>9} {p95:>8} '
                     f'{share(r["long_way_share"]["single"]):>7} '
                     f'{share(r["long_way_share"]["scenario"]):>6}  {statuses}')
    lines.append(f'(long: paths longer than {result["long_way_factor"]} x the shortest found '
                 'from the same start; long 1: with one RRT-Connect plan per request)')
    return '\n'.join(lines)


# -- study ------------------------------------------------------------------------------------

STUDY_SIZES = (2, 4, 6, 8, 10)


def bench_study(base: Scenario, sizes: tuple[int, ...] = STUDY_SIZES, seed: int = 1000,
                seeds_per_size: int = 100, cores: int = 2) -> dict[str, Any]:
    """Seconds per full simulation (``run.duration_s``) by controller and team size, one core,
    and what the paper's whole study would take from them."""
    from firefleet.simulate import simulate
    rows = []
    for controller in ('decentralized', 'centralized'):
        for n in sizes:
            summary = simulate(base, controller, n, seed)
            rows.append({'controller': controller, 'drones': n,
                         'simulated_s': summary['duration_s'],
                         'wall_s': summary['wall_time_s'],
                         'controller_ms_median': summary['controller_ms_median'],
                         'planner_plans': summary['planner_plans'],
                         'planner_s_total': summary['planner_s_total']})
    baseline = simulate(base, 'none')['wall_time_s']
    total = seeds_per_size * sum(r['wall_s'] for r in rows) + baseline
    return {'benchmark': 'study', 'machine': machine(), 'seed': seed, 'rows': rows,
            'baseline_wall_s': baseline, 'seeds_per_size': seeds_per_size, 'cores': cores,
            'study_estimate_s': total / cores}


def format_study_table(result: dict[str, Any]) -> str:
    lines = [f'one simulation of {result["rows"][0]["simulated_s"]:g} s (seed {result["seed"]}, '
             f'one core), wall time',
             f'{"controller":>13} {"drones":>6} {"wall s":>7} {"x real time":>11} '
             f'{"ctl ms":>7} {"plans":>5} {"plan s":>6}', machine_line(result)]
    for r in result['rows']:
        lines.append(f'{r["controller"]:>13} {r["drones"]:>6} {r["wall_s"]:>7.2f} '
                     f'{r["simulated_s"] / r["wall_s"]:>11.1f} {r["controller_ms_median"]:>7.3f} '
                     f'{r["planner_plans"]:>5d} {r["planner_s_total"]:>6.2f}')
    lines.append('(plans: plans to C made by the drones\' planners; plan s: their wall time '
                 'together)')
    lines.append(f'baseline (no drones): {result["baseline_wall_s"]:.2f} s')
    lines.append(f'the paper\'s study ({result["seeds_per_size"]} seeds x {len(result["rows"])} '
                 f'(controller, size) + baseline) on {result["cores"]} cores: about '
                 f'{result["study_estimate_s"] / 60:.0f} min')
    return '\n'.join(lines)
