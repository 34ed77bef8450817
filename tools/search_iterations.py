"""How many RRT-Connect iterations the planner's searches take in the batch simulator's runs.

    python tools/search_iterations.py [--seeds 10] [--sizes 2,4,10] [--budget 20000]
                                      [--controllers decentralized centralized]
                                      [--duration S] [--json PATH]

Runs the paper's scenario for each controller, team size and seed (seeds from 1, the tuning
range) with every search given ``--budget`` iterations (``planner.max_plan_iterations``) and
no effective time cap, and prints how many iterations the searches that found a path took
(percentiles, the longest) and how many found none: the figures behind the default budget
(docs/planner.md, The search's budget).
"""

from __future__ import annotations

import argparse
import json
import sys

import numpy as np

from firefleet.scenario import load_scenario
from firefleet.simulate import simulate


class SearchLog:
    """A step observer that keeps every search of every plan the drones' planners made."""

    def __init__(self) -> None:
        self.searches: list[tuple[int, bool]] = []
        self._seen: dict[int, int] = {}

    def __call__(self, field, run, time_s, dt, call_s) -> None:
        for i, planner in enumerate(getattr(run, 'planners', ())):
            # A drone's planner plans once a step at most (TeamRun.plan): a new plan raises
            # its count by one, and ``last`` is that plan.
            made = planner.plans - self._seen.get(i, 0)
            if made > 1:
                raise RuntimeError(f'drone {i} planned {made} times in one step')
            if made and planner.last is not None:
                self.searches.extend(planner.last.searches)
            self._seen[i] = planner.plans

    def new_run(self) -> None:
        self._seen = {}


def measure(seeds: int, sizes: list[int], budget: int, controllers: list[str],
            duration_s: float | None = None) -> dict:
    scenario = load_scenario('paper', [f'planner.max_plan_iterations={budget}',
                                       'planner.max_plan_time_s=60'])
    log = SearchLog()
    for controller in controllers:
        for n in sizes:
            for seed in range(1, seeds + 1):
                log.new_run()
                simulate(scenario, controller, n, seed, duration_s, observers=[log])
    found = np.array([k for k, ok in log.searches if ok])
    quantiles = (50, 90, 99, 99.9)
    return {'runs': seeds * len(sizes) * len(controllers), 'budget': budget,
            'searches': len(log.searches), 'found': int(len(found)),
            'found_none': len(log.searches) - int(len(found)),
            'found_iterations_percentiles': dict(zip(
                map(str, quantiles), np.percentile(found, quantiles).tolist()))
            if len(found) else {},
            'found_iterations_longest': int(found.max()) if len(found) else None}


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--seeds', type=int, default=10)
    parser.add_argument('--sizes', default='2,4,10')
    parser.add_argument('--budget', type=int, default=20000)
    parser.add_argument('--controllers', nargs='+', default=['decentralized', 'centralized'])
    parser.add_argument('--duration', type=float, help="seconds a run (the scenario's 50)")
    parser.add_argument('--json', metavar='PATH')
    args = parser.parse_args(argv)
    sizes = [int(v) for v in args.sizes.split(',')]
    result = measure(args.seeds, sizes, args.budget, args.controllers, args.duration)
    p = result['found_iterations_percentiles']
    print(f'{result["runs"]} runs, {result["searches"]} searches with a budget of '
          f'{result["budget"]} iterations: {result["found"]} found a path, '
          f'{result["found_none"]} found none')
    print('iterations of the searches that found one: ' +
          ', '.join(f'{q} % within {v:.0f}' for q, v in p.items()) +
          f'; the longest {result["found_iterations_longest"]}')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(result, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
