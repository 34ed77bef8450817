"""A batch run's per-drone trace as CSV (``firefleet simulate --trace``).

One row per drone per sampled step: where the drone truly was and where its controller
believed it was, its battery, tank and layer, whether it was on the ground waiting
(``landed``: its way home closed) or committed to flying home, what
its controller decided (status, the constraints that gave way, h_E, h_s) and what its planner
said (the last plan's status, the length of the path home it kept). This is the table the
traces of docs/results.md are read from: why a drone fell below E_min, which path it budgeted,
how long its planner refused its start, and whether any way home was left at all
(``home_cut``: the unsafe region A separates the drone's true position from C's centre, in
4-connected cells, so no path can reach C without crossing A).

The observer reads the run after each step (``firefleet.simulate``'s ``StepObserver``) and
changes nothing in it. The row of step 0 (the launch) has no decision yet: those cells are
empty.
"""

from __future__ import annotations

import csv
import math
from pathlib import Path
from typing import Sequence

from charger_planner.planner import path_length
from fire_env.fire_model import FireField
from fire_env.params import ParameterError
from fire_env.regions import separated, unsafe_region

COLUMNS = ('time_s', 'drone', 'x_m', 'y_m', 'x_est_m', 'y_est_m', 'altitude_m', 'energy',
           'water', 'docked', 'grounded', 'landed', 'returning', 'status', 'relaxed',
           'h_energy',
           'h_safety', 'planner', 'path_m', 'home_cut', 'fire_area_m2', 'team_h_true')


class RunTrace:
    """Writes the trace of a run to ``path``, a row per drone every ``every_s`` of run time
    (rounded to whole control steps of ``dt_s``; at least every step)."""

    def __init__(self, path: str | Path, every_s: float, dt_s: float) -> None:
        if not (math.isfinite(every_s) and every_s > 0.0):
            raise ParameterError(f'--trace-every must be finite and > 0, got {every_s!r}')
        self.path = Path(path)
        self.every_steps = max(1, round(every_s / dt_s))
        self.rows = 0
        self._step = 0
        try:
            self.path.parent.mkdir(parents=True, exist_ok=True)
            self._file = open(self.path, 'w', newline='')
        except OSError as exc:
            raise ParameterError(f'--trace {str(path)!r}: cannot write it ({exc.strerror})') \
                from exc
        self._csv = csv.writer(self._file)
        self._csv.writerow(COLUMNS)

    def __call__(self, field: FireField, run, fire_area_m2: float, h_true: float,
                 call_s: Sequence[float] | None) -> None:
        step, self._step = self._step, self._step + 1
        if run is None or step % self.every_steps:
            return                    # the fire alone has no drones to trace
        decided = bool(run.last)
        cut = home_cut(run, field)
        for i in range(run.n):
            vehicle, planner = run.vehicles[i], run.planners[i]
            result = run.last[i] if decided else None
            self._csv.writerow((
                f'{run.time_s:.2f}', i + 1,
                _num(run.position[i, 0]), _num(run.position[i, 1]),
                _num(run.measured[i, 0]), _num(run.measured[i, 1]),
                _num(run.altitude[i]), _num(vehicle.energy), _num(vehicle.water),
                int(vehicle.docked), int(vehicle.grounded), int(vehicle.landed),
                int(bool(run.returning[i])),
                result.status if result else '', '+'.join(result.relaxed) if result else '',
                _num(result.energy_value) if result else '',
                _num(result.safety_value) if result else '',
                planner.last.status if planner.last is not None else '',
                _num(path_length(run.measured[i], run.paths[i])), int(cut[i]),
                _num(fire_area_m2), _num(h_true)))
            self.rows += 1

    def close(self) -> None:
        self._file.close()


def home_cut(run, field: FireField) -> list[bool]:
    """For each drone, whether A separates its true position from C's centre: the two lie
    in different 4-connected components of the cells outside A (a drone over A itself, or
    outside the domain, counts as cut)."""
    sc = run.scenario
    return separated(unsafe_region(field.temperature, sc.regions), sc.grid, run.position,
                     sc.charger.center_m)


def _num(value: float) -> str:
    """Six decimals, and an empty cell for NaN (h_E inside C, no value yet)."""
    value = float(value)
    return '' if math.isnan(value) else f'{value:.6f}'
