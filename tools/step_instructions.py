#!/usr/bin/env python3
"""Instructions per decentralized controller step, counted by valgrind's callgrind.

Wall time on a shared 2-core VM moves by ±30 % from run to run (docs/benchmarks.md), more than
most changes to the step are worth; an instruction count does not move. This takes the
centre drone of `firefleet bench controller`'s formation (four neighbours, the paper's
grid), keeps one step's inputs, and counts the instructions of K repeats of that step, with
callgrind counting only around the loop; a run with 0 repeats gives the switching's own cost,
which is taken off. The rest over K is one step's (map fusion excluded).

With ``--run SECONDS`` it counts a whole batch run instead: ``firefleet simulate``'s loop for
the first SECONDS of the paper scenario with ``--drones`` decentralized drones (seed 1000),
everything of the run included (the team's set-up, the fire, the sensing and map fusion, the
planners, the bookkeeping), the interpreter's start and imports not.

    python tools/step_instructions.py [--steps K] [--json PATH]
    python tools/step_instructions.py --run SECONDS [--drones N] [--json PATH]

Needs valgrind (Debian's package). Run it from the repository with the project's venv.
"""

from __future__ import annotations

import argparse
import copy
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile


RUN_SEED = 1000     # the seed of ``firefleet bench study``'s runs


def one_step_inputs():
    """(controller, step arguments) of the formation's centre drone with four neighbours."""
    from firefleet import bench
    from firefleet.scenario import load_scenario
    from uav_density_controller import controllers

    kept = []
    step = controllers.DecentralizedController.step

    def keep(self, *args):
        if len(args[2]) == 4:
            kept.append((self, copy.deepcopy(args)))
        return step(self, *args)

    controllers.DecentralizedController.step = keep
    try:
        bench.bench_four_neighbours(load_scenario('paper'), 40, 30)
    finally:
        controllers.DecentralizedController.step = step
    if not kept:
        raise SystemExit('the formation never gave its centre drone four neighbours')
    return kept[-1]


def instrument(state: str) -> None:
    """Switch callgrind's counting in this process on or off (it starts off)."""
    subprocess.run(['callgrind_control', '--instr=' + state, str(os.getpid())],
                   capture_output=True, check=True)


def count(*inner: str) -> int:
    """Instructions of a child process run with ``--inner`` and ``inner``."""
    with tempfile.TemporaryDirectory() as out:
        # The venv's interpreter re-executes itself at start (ros_wheels_bootstrapper):
        # follow the child, and sum what every process collected.
        done = subprocess.run(
            ['valgrind', '--tool=callgrind', '--trace-children=yes', '--instr-atstart=no',
             f'--callgrind-out-file={out}/cg.%p', sys.executable, __file__,
             '--inner', *inner], capture_output=True, text=True, check=False,
            env={**os.environ, 'PYTHONHASHSEED': '0'})    # the same dict layouts each time
    totals = re.findall(r'Collected : (\d+)', done.stderr)
    if done.returncode != 0 or not totals:
        raise SystemExit(f'valgrind failed (status {done.returncode}):\n{done.stderr[-2000:]}')
    return sum(int(t) for t in totals)


def main() -> int:
    parser = argparse.ArgumentParser(description=__doc__.split('\n\n')[0])
    parser.add_argument('--steps', type=int, default=200, help='repeats of the step (K)')
    parser.add_argument('--json', metavar='PATH', help='also write the figures as JSON to PATH')
    parser.add_argument('--run', type=float, metavar='SECONDS',
                        help='count a batch run of this many simulated seconds instead')
    parser.add_argument('--drones', type=int, default=10, help='team size of --run (10)')
    parser.add_argument('--inner', nargs='+', default=None, help=argparse.SUPPRESS)
    args = parser.parse_args()
    if args.inner is not None and args.inner[0] == 'run':
        from firefleet.scenario import load_scenario
        from firefleet.simulate import simulate
        scenario = load_scenario('paper')
        instrument('on')
        simulate(scenario, 'decentralized', int(args.inner[2]), RUN_SEED,
                 duration_s=float(args.inner[1]))
        instrument('off')
        return 0
    if args.inner is not None:
        controller, inputs = one_step_inputs()
        controller.step(*inputs)
        instrument('on')
        for _ in range(int(args.inner[0])):
            controller.step(*inputs)
        instrument('off')
        return 0
    if args.steps < 1:
        parser.error(f'--steps must be >= 1, got {args.steps}')
    if args.run is not None and not (args.run > 0 and args.drones >= 1):
        parser.error(f'--run must be > 0 s and --drones >= 1, got {args.run} and {args.drones}')
    if shutil.which('valgrind') is None:
        parser.error('valgrind is not installed (apt-get install valgrind)')
    if args.run is not None:
        total = count('run', repr(args.run), str(args.drones))
        print(f'decentralized batch run, {args.drones} drones, paper scenario, first '
              f'{args.run:g} s: {total / 1e6:.1f} M instructions (callgrind, seed {RUN_SEED})')
        if args.json:
            with open(args.json, 'w') as f:
                json.dump({'benchmark': 'run_instructions', 'simulated_s': args.run,
                           'drones': args.drones, 'seed': RUN_SEED,
                           'instructions': total}, f, indent=2)
        return 0
    base, repeated = count('0'), count(str(args.steps))
    per_step = (repeated - base) / args.steps
    print(f'decentralized step, 4 neighbours, paper grid: {per_step / 1e3:.1f} k instructions '
          f'per step (callgrind, {args.steps} steps)')
    if args.json:
        with open(args.json, 'w') as f:
            json.dump({'benchmark': 'step_instructions', 'steps': args.steps,
                       'instructions_per_step': per_step}, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
