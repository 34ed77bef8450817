"""The figures docs/results.md quotes beside a study's table, read from its run files.

    python tools/study_facts.py out/study [--json PATH]

For each (controller, team size): the spatial safety's lowest value on the true and on the
given positions, each with its run's seed, the median share of a run's steps with
h < 0 on each, the runs below E_min with the fire still burning and with it out, the share
of solved steps where each constraint gave way, the runs and seconds a drone waited on the
ground, the runs with a drone that charged fewer than twice, and the runs' wall time.
"""

from __future__ import annotations

import argparse
import json
import statistics
import sys

from firefleet.study import EVENTS, group_runs, infeasible_shares, load_runs


def facts(runs: list[dict]) -> list[dict]:
    rows = []
    for (controller, drones), members in group_runs(runs):
        steps = [round(r['duration_s'] / r['dt_s']) for r in members]
        lowest = min(members, key=lambda r: r['safety_min_h_true'])
        given = min(members, key=lambda r: r['safety_min_h_measured'])
        gave_way = infeasible_shares(members)
        below = [r for r in members if EVENTS['E < E_min'](r)]
        waits = [w for r in members for w in r.get('field_waits') or ()]
        rows.append({
            'controller': controller, 'drones': drones, 'runs': len(members),
            'h_true_min': lowest['safety_min_h_true'], 'h_true_min_seed': lowest['seed'],
            'h_measured_min': given['safety_min_h_measured'],
            'h_measured_min_seed': given['seed'],
            'h_true_below_0_median_share': statistics.median(
                r['safety_violations'] / n for r, n in zip(members, steps)),
            'h_measured_below_0_median_share': statistics.median(
                r['safety_violations_measured'] / n for r, n in zip(members, steps)),
            'below_e_min_burning': sum(r['extinction_time_s'] is None for r in below),
            'below_e_min_out': sum(r['extinction_time_s'] is not None for r in below),
            'infeasible_share_by_constraint': {k: gave_way[k]
                                               for k in ('energy', 'safety', 'collision')},
            'wait_runs': sum(EVENTS['waited'](r) for r in members),
            'wait_s': sum(w['waited_s'] for w in waits),
            'charged_under_twice_runs': sum(min(r['charge_visits']) < 2 for r in members),
            'wall_time_s_total': sum(r['wall_time_s'] for r in members),
        })
    return rows


def format_facts(rows: list[dict]) -> str:
    lines = [f'{"controller":>13} {"N":>3} {"h true min (seed)":>18} {"h given (seed)":>15} '
             f'{"h<0 true %":>10} {"given %":>7} {"E burning/out":>13} '
             f'{"infeas % E/S/C":>18} {"waits (s)":>10} {"<2 visits":>9}']
    for r in rows:
        by = r['infeasible_share_by_constraint']
        lines.append(
            f'{r["controller"]:>13} {r["drones"]:>3} '
            f'{r["h_true_min"]:>10.3f} ({r["h_true_min_seed"]}) '
            f'{r["h_measured_min"]:>8.3f} ({r["h_measured_min_seed"]}) '
            f'{100 * r["h_true_below_0_median_share"]:>10.1f} '
            f'{100 * r["h_measured_below_0_median_share"]:>7.1f} '
            f'{r["below_e_min_burning"]:>6}/{r["below_e_min_out"]:<6} '
            f'{100 * by["energy"]:>6.2f}/{100 * by["safety"]:.2f}/{100 * by["collision"]:.2f} '
            f'{r["wait_runs"]:>3} ({r["wait_s"]:>4.1f}) {r["charged_under_twice_runs"]:>9}')
    totals: dict[str, float] = {}
    for r in rows:
        totals[r['controller']] = totals.get(r['controller'], 0.0) + r['wall_time_s_total']
    lines.append('run time, the runs\' wall times summed: ' + ', '.join(
        f'{controller} {seconds / 60:.1f} min' for controller, seconds in totals.items()))
    lines.append('(h: the team spatial safety; h<0 %: median share of a run\'s steps; E: runs '
                 'below E_min with the fire burning at the end / out; infeas: share of solved '
                 'steps where energy / safety / collision gave way; waits: runs with a drone '
                 'waiting on the ground and its seconds down; <2 visits: runs with a drone '
                 'that charged fewer than twice)')
    return '\n'.join(lines)


def main(argv: list[str] | None = None) -> int:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument('out', help="a study's --out folder")
    parser.add_argument('--json', help='also write the figures here')
    args = parser.parse_args(argv)
    runs = load_runs(args.out)
    if not runs:
        print(f'no run files under {args.out}/runs', file=sys.stderr)
        return 1
    try:
        rows = facts(runs)
    except KeyError as missing:
        # Run files of a study made before the summary had this field.
        print(f'a run file under {args.out}/runs has no field {missing}', file=sys.stderr)
        return 1
    print(format_facts(rows))
    if args.json:
        with open(args.json, 'w') as f:
            json.dump(rows, f, indent=2)
    return 0


if __name__ == '__main__':
    sys.exit(main())
