#!/usr/bin/env python3
"""The flight home that ended below E_min, read from run traces (``firefleet simulate --trace``).

For each trace: the first step where a drone in the air was below E_min, and the leg that led
there, from the step it committed to flying home (``returning`` since then without a break):
when it committed, its battery and the length of the path home it budgeted then, how far it
truly flew on the leg (its true positions every half second, so that the motion noise of
single steps does not add up), on how many of the leg's steps its planner refused its start
(``start_unsafe``: the path kept was older) and on how many the fire had cut it off from C
(``home_cut``), and each touchdown to wait on the leg (``energy.wait_when_cut_off``): when it
landed and the length of the path home it had then, and when it took off again, on what
path, with what h_E and what its planner said. A trace with no drone below E_min says so.

    python tools/energy_legs.py TRACE.csv [...] [--min-energy 0.1] [--json PATH]

docs/results.md (The runs below E_min, leg by leg, and Waiting for a way home the battery can
fly) was printed by it.
"""

from __future__ import annotations

import argparse
import csv
import json
import math
import sys
from pathlib import Path

SAMPLE_STEPS = 10       # the trace's rows of one drone per distance sample: 0.5 s at 20 Hz


def touchdowns(leg: list[dict[str, str]]) -> list[dict]:
    """Each wait on the ground of one drone's leg: landed and took off again (None: it was
    still down when the leg ended), the path home before it landed and when it took off.

    Traces written before drones waited have no ``landed`` column: no touchdowns.
    """
    out = []
    for before, now in zip(leg, leg[1:]):
        down, was_down = now.get('landed') == '1', before.get('landed') == '1'
        if down and not was_down:
            out.append({'landed_s': float(now['time_s']),
                        'path_before_m': _number(before['path_m']),
                        'took_off_s': None, 'path_m': None, 'h_energy': None, 'planner': ''})
        elif was_down and not down and out:
            out[-1].update(took_off_s=float(now['time_s']), path_m=_number(now['path_m']),
                           h_energy=_number(now['h_energy']), planner=now['planner'])
    return out


def _number(text: str) -> float | None:
    return float(text) if text else None


def leg_below(rows: list[dict[str, str]], min_energy: float) -> dict | None:
    """The leg home of the first drone in the air to fall below ``min_energy``, or None."""
    low = next((r for r in rows if r['energy'] and float(r['energy']) < min_energy
                and r['grounded'] == '0'), None)
    if low is None:
        return None
    mine = [r for r in rows if r['drone'] == low['drone']]
    end = mine.index(low)
    start = end
    while start > 0 and mine[start - 1]['returning'] == '1':
        start -= 1
    leg = mine[start:end + 1]
    points = [(float(r['x_m']), float(r['y_m'])) for r in leg[::SAMPLE_STEPS]]
    points.append((float(low['x_m']), float(low['y_m'])))
    first = leg[0]
    return {'drone': int(low['drone']),
            'committed_s': float(first['time_s']), 'committed_energy': float(first['energy']),
            'committed_path_m': float(first['path_m']),
            'below_s': float(low['time_s']),
            'flown_m': sum(math.dist(a, b) for a, b in zip(points, points[1:])),
            'steps': len(leg),
            'start_refused_steps': sum(r['planner'] == 'start_unsafe' for r in leg),
            'cut_off_steps': sum(r['home_cut'] == '1' for r in leg),
            'touchdowns': touchdowns(leg)}


def describe(name: str, leg: dict | None) -> str:
    if leg is None:
        return f'{name}: no drone below E_min'
    text = (f'{name}: drone {leg["drone"]} committed at {leg["committed_s"]:.2f} s, '
            f'E {leg["committed_energy"]:.3f}, path {leg["committed_path_m"]:.2f} m; below '
            f'E_min at {leg["below_s"]:.2f} s after {leg["flown_m"]:.2f} m; start refused '
            f'{leg["start_refused_steps"]}/{leg["steps"]} steps, cut off '
            f'{leg["cut_off_steps"]}')
    for wait in leg['touchdowns']:
        text += f'\n  landed at {wait["landed_s"]:.2f} s, path {_metres(wait["path_before_m"])}'
        if wait['took_off_s'] is None:
            text += '; still down'
        else:
            h = wait['h_energy']
            text += (f'; took off at {wait["took_off_s"]:.2f} s on a path of '
                     f'{_metres(wait["path_m"])}, h_E {"-" if h is None else f"{h:.3f}"} '
                     f'(planner {wait["planner"] or "-"})')
    return text


def _metres(value: float | None) -> str:
    return '-' if value is None else f'{value:.2f} m'


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('traces', nargs='+', type=Path, metavar='TRACE.csv')
    parser.add_argument('--min-energy', type=float, default=0.1, metavar='E',
                        help='E_min (default 0.1, the shipped scenarios\')')
    parser.add_argument('--json', metavar='PATH', help='write the legs as JSON to PATH')
    args = parser.parse_args(argv)
    if not (math.isfinite(args.min_energy) and 0.0 < args.min_energy < 1.0):
        parser.error(f'--min-energy must be in (0, 1), got {args.min_energy}')
    legs = {}
    for path in args.traces:
        try:
            with open(path, newline='') as f:
                rows = list(csv.DictReader(f))
            legs[path.stem] = leg_below(rows, args.min_energy)
        except (OSError, KeyError, ValueError) as exc:
            parser.error(f'{path}: not a trace of firefleet simulate --trace ({exc})')
        print(describe(path.stem, legs[path.stem]))
    if args.json:
        Path(args.json).write_text(json.dumps(legs, indent=1))
    return 0


if __name__ == '__main__':
    sys.exit(main())
