"""``firefleet bench viewer``: what recording a mission to rerun costs.

Runs the same batch simulation twice in this process (default: 10 drones, decentralized,
20 s of the paper's scenario, one seed): once plain, once recording every step to a .rrd
file through the ground station's recorder (``firefleet.record_run``), and prints

* the wall time of logging one frame (building it from the run and logging it), median,
  p95 and max over the steps;
* the CPU time the recording added per step, this process's threads included (rerun
  encodes and writes from a thread of its own), from the two runs' process CPU times;
* the wall times of the two runs and their ratio;
* the .rrd size, and per simulated minute.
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
                 seed: int = 1, controller: str = 'decentralized') -> dict[str, Any]:
    plain_wall, plain_cpu = time.perf_counter(), time.process_time()
    summary = simulate(scenario, controller, drones=drones, seed=seed, duration_s=duration_s)
    plain_wall = time.perf_counter() - plain_wall
    plain_cpu = time.process_time() - plain_cpu
    with tempfile.TemporaryDirectory(prefix='firefleet-bench-viewer-') as tmp:
        path = Path(tmp) / 'bench.rrd'
        recording = RunRecording(scenario, drones, duration_s, record=str(path),
                                 selected=0 if controller == 'decentralized' else None)
        started_wall, started_cpu = time.perf_counter(), time.process_time()
        simulate(scenario, controller, drones=drones, seed=seed, duration_s=duration_s,
                 observers=[recording])
        recording.close()        # flushing the last chunks is part of the cost
        rec_wall = time.perf_counter() - started_wall
        rec_cpu = time.process_time() - started_cpu
        size = path.stat().st_size
    log_ms = [t * 1e3 for t in recording.log_s]
    steps = len(summary['series']['time_s'])
    simulated = summary['duration_s']
    return {
        'scenario': scenario.run.name, 'drones': drones, 'controller': controller,
        'simulated_s': simulated, 'frames': len(log_ms), 'grid': list(scenario.grid.shape),
        'log_ms_median': statistics.median(log_ms),
        'log_ms_p95': float(np.percentile(log_ms, 95)), 'log_ms_max': max(log_ms),
        'cpu_ms_per_step_added': (rec_cpu - plain_cpu) / steps * 1e3,
        'wall_s_plain': plain_wall, 'wall_s_recording': rec_wall,
        'wall_ratio': rec_wall / plain_wall,
        'rrd_bytes': size, 'rrd_mb_per_simulated_min': size / 1e6 / simulated * 60.0,
    }


def format_viewer_table(r: dict[str, Any]) -> str:
    ny, nx = r['grid']
    return '\n'.join([
        f'viewer: {r["drones"]} drones, {r["controller"]}, {r["simulated_s"]:.1f} s of '
        f'{r["scenario"]} ({nx}x{ny} grid), {r["frames"]} frames',
        f'  log one frame [ms]      median {r["log_ms_median"]:.2f}  p95 '
        f'{r["log_ms_p95"]:.2f}  max {r["log_ms_max"]:.2f}  (target <= 2)',
        f'  CPU added per step [ms] {r["cpu_ms_per_step_added"]:.2f} (rerun\'s writer '
        f'thread included)',
        f'  run wall time [s]       plain {r["wall_s_plain"]:.2f}  recording '
        f'{r["wall_s_recording"]:.2f}  ratio {r["wall_ratio"]:.3f}',
        f'  .rrd size               {r["rrd_bytes"] / 1e6:.2f} MB, '
        f'{r["rrd_mb_per_simulated_min"]:.2f} MB per simulated minute'])
