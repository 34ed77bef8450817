"""``firefleet bench viewer``: what recording a mission to rerun costs.

Runs the same batch simulation in this process (default: 10 drones, decentralized, 20 s of
the paper's scenario, one seed) ``repeats`` times each way, alternating: plain, and
recording every step to a .rrd file through the ground station's recorder
(``firefleet.record_run``); it prints

* the wall time of logging one frame (building it from the run and logging it), median,
  p95 and max over every recorded step;
* the CPU time the recording adds per step, measured inside each recorded run: the
  logging's own CPU time on the simulation's thread (each frame's and the closing flush),
  plus what the process's other threads (rerun encodes and writes from threads of its own)
  spent beyond what they spent in the plain run; the median over the runs. (The difference
  of whole runs' CPU times, printed before, moved by more than a millisecond a step between
  pairs of runs on a shared machine: a 4 s run's noise over 401 steps.)
* the median wall times of the two kinds of run and their ratio;
* the .rrd size, and per simulated minute.

Pairs, medians and alternation because a shared machine's speed drifts by tens of per cent
from run to run (docs/benchmarks.md).
"""

from __future__ import annotations

import statistics
import tempfile
import time
from pathlib import Path
from typing import Any

import numpy as np

from firefleet.record_run import RunRecording
from firefleet.scenario import Scenario
from firefleet.simulate import simulate


def bench_viewer(scenario: Scenario, drones: int = 10, duration_s: float = 20.0,
                 seed: int = 1, controller: str = 'decentralized',
                 repeats: int = 3) -> dict[str, Any]:
    if repeats < 1:
        raise ValueError(f'repeats must be >= 1, got {repeats}')
    plain_wall, rec_wall, log_ms, added_s = [], [], [], []
    with tempfile.TemporaryDirectory(prefix='firefleet-bench-viewer-') as tmp:
        for k in range(repeats):
            wall, threads = time.perf_counter(), _other_threads_cpu()
            summary = simulate(scenario, controller, drones=drones, seed=seed,
                               duration_s=duration_s)
            plain_wall.append(time.perf_counter() - wall)
            plain_threads = threads()
            path = Path(tmp) / f'bench{k}.rrd'
            recording = RunRecording(scenario, drones, duration_s, record=str(path),
                                     selected=0 if controller == 'decentralized' else None)
            wall, threads = time.perf_counter(), _other_threads_cpu()
            simulate(scenario, controller, drones=drones, seed=seed, duration_s=duration_s,
                     observers=[recording])
            cpu = time.thread_time()
            recording.close()        # flushing the last chunks is part of the cost
            closing = time.thread_time() - cpu
            rec_wall.append(time.perf_counter() - wall)
            added_s.append(sum(recording.log_cpu_s) + closing + threads() - plain_threads)
            log_ms += [t * 1e3 for t in recording.log_s]
            size = path.stat().st_size
    steps = len(summary['series']['time_s'])
    simulated = summary['duration_s']
    added = [a / steps * 1e3 for a in added_s]
    plain, recorded = statistics.median(plain_wall), statistics.median(rec_wall)
    return {
        'scenario': scenario.run.name, 'drones': drones, 'controller': controller,
        'simulated_s': simulated, 'frames': steps, 'repeats': repeats,
        'grid': list(scenario.grid.shape),
        'log_ms_median': statistics.median(log_ms),
        'log_ms_p95': float(np.percentile(log_ms, 95)), 'log_ms_max': max(log_ms),
        'cpu_ms_per_step_added': statistics.median(added),
        'cpu_ms_per_step_added_runs': added,
        'wall_s_plain': plain, 'wall_s_recording': recorded, 'wall_ratio': recorded / plain,
        'rrd_bytes': size, 'rrd_mb_per_simulated_min': size / 1e6 / simulated * 60.0,
    }


def _other_threads_cpu():
    """A clock of the CPU time this process's threads other than the calling one spend
    from now on [s] (process CPU time less the calling thread's)."""
    process, thread = time.process_time(), time.thread_time()
    return lambda: (time.process_time() - process) - (time.thread_time() - thread)


def format_viewer_table(r: dict[str, Any]) -> str:
    ny, nx = r['grid']
    return '\n'.join([
        f'viewer: {r["drones"]} drones, {r["controller"]}, {r["simulated_s"]:.1f} s of '
        f'{r["scenario"]} ({nx}x{ny} grid), {r["frames"]} frames, {r["repeats"]} runs '
        f'each way',
        f'  log one frame [ms]      median {r["log_ms_median"]:.2f}  p95 '
        f'{r["log_ms_p95"]:.2f}  max {r["log_ms_max"]:.2f}  (target <= 2)',
        f'  CPU added per step [ms] median {r["cpu_ms_per_step_added"]:.2f} (runs: '
        + ', '.join(f'{a:.2f}' for a in r['cpu_ms_per_step_added_runs'])
        + '; logging, flush and rerun\'s threads)',
        f'  run wall time [s]       plain {r["wall_s_plain"]:.2f}  recording '
        f'{r["wall_s_recording"]:.2f}  ratio {r["wall_ratio"]:.3f} (medians)',
        f'  .rrd size               {r["rrd_bytes"] / 1e6:.2f} MB, '
        f'{r["rrd_mb_per_simulated_min"]:.2f} MB per simulated minute'])
