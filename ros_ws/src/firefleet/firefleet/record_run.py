"""Pictures of a batch run: the simulator's steps as ground-station frames, to rerun and PNG.

``RunRecording`` is what ``firefleet simulate --record … --snapshots …`` hands the
simulator as an observer (``firefleet.simulate``): after every step it describes the run as a
``ground_station.frame.MissionFrame`` (drones at the positions their controllers were given,
with their true positions beside them) and passes it to the same recorder and snapshot writer
the ground-station node uses, so a study's run looks exactly like a live mission.
"""

from __future__ import annotations

import math
import time
from pathlib import Path
from typing import Sequence

import numpy as np

from fire_env.fire_model import FireField
from firefleet.scenario import Scenario
from ground_station.frame import DroneView, LocalMapView, MapScene, MissionFrame
from ground_station.recorder import Recorder, Sinks
from ground_station.snapshots import SnapshotWriter


def map_scene(scenario: Scenario) -> MapScene:
    sc = scenario
    return MapScene.of(sc.grid, sc.fire, sc.regions, sc.charger, sc.controller)


def drone_names(n: int) -> list[str]:
    return [f'uav{i + 1}' for i in range(n)]


def default_snapshot_times(duration_s: float, count: int = 4) -> list[float]:
    """``count`` times spread over the run, its start and its end included."""
    return [round(duration_s * k / (count - 1), 6) for k in range(count)]


def run_frame(fire: FireField, run, fire_area_m2: float, h_true: float,
              call_s: Sequence[float] | None, selected: int | None) -> MissionFrame:
    """The frame of a TeamRun (``run``; None for a fire-only run) after its last step."""
    if run is None:
        return MissionFrame(fire.time_s, fire.temperature, fire_area_m2, ())
    results = run.last or [None] * run.n
    decentralized = run.mode == 'decentralized'
    returning = run.returning
    drones = []
    for i, v in enumerate(run.vehicles):
        result = results[i] if i < len(results) else None
        ms = (call_s[i] * 1e3 if decentralized and call_s and i < len(call_s) else math.nan)
        drones.append(DroneView(
            name=f'uav{i + 1}', position=np.array(run.measured[i], dtype=float),
            battery=float(v.energy), water=float(v.water),
            velocity=np.array(run.velocity[i], dtype=float),
            path=np.asarray(run.paths[i], dtype=float), docked=v.docked,
            returning=bool(returning[i]),
            h_s=(float(result.safety_value) if decentralized and result is not None
                 else math.nan),
            controller_ms=ms, true_position=np.array(run.position[i], dtype=float)))
    # The clustered controller's calls are per group: neither per drone nor per team.
    team_ms = (call_s[0] * 1e3 if run.mode == 'centralized' and call_s else math.nan)
    local = None
    if run.mode != 'centralized' and selected is not None:
        m = run.maps[selected]
        local = LocalMapView(f'uav{selected + 1}', m.temperature.copy(),
                             m.certainty(fire.time_s))
    return MissionFrame(fire.time_s, fire.temperature, fire_area_m2, tuple(drones),
                        h_team=h_true, team_ms=team_ms, local_map=local)


class RunRecording:
    """Records a batch run to a .rrd file and/or PNG snapshots, one frame per step.

    Parameters
    ----------
    scenario : Scenario
    drones : int
        Team size (0 for a fire-only run).
    record : str, optional
        Path of the .rrd file.
    snapshots : str, optional
        Directory of the PNG maps, drawn at ``snapshot_times`` (default: 4 spread over
        ``duration_s``).
    selected : int, optional
        0-based drone whose local map is recorded (default the first; decentralized only).
    """

    def __init__(self, scenario: Scenario, drones: int, duration_s: float,
                 record: str | None = None, snapshots: str | None = None,
                 snapshot_times: Sequence[float] | None = None,
                 selected: int | None = 0, title: str = '') -> None:
        scene = map_scene(scenario)
        names = drone_names(drones)
        self.selected = selected if drones and selected is not None else None
        if self.selected is not None and not 0 <= self.selected < drones:
            raise ValueError(f'selected drone {self.selected + 1} is not in a team of {drones}')
        self.recorder = (Recorder(scene, names, Sinks(path=str(record)),
                                  selected=names[self.selected]
                                  if self.selected is not None else None)
                         if record else None)
        self.snapshots = (SnapshotWriter(snapshots, snapshot_times
                                         or default_snapshot_times(duration_s), scene, title)
                          if snapshots else None)
        if record:
            Path(record).parent.mkdir(parents=True, exist_ok=True)
        self.log_s: list[float] = []          # wall time of each frame's logging [s]
        self.log_cpu_s: list[float] = []      # its CPU time, on the calling thread [s]

    def __call__(self, fire: FireField, run, fire_area_m2: float, h_true: float,
                 call_s: Sequence[float] | None) -> None:
        started, cpu = time.perf_counter(), time.thread_time()
        frame = run_frame(fire, run, fire_area_m2, h_true, call_s, self.selected)
        if self.recorder is not None:
            self.recorder.log(frame)
        self.log_s.append(time.perf_counter() - started)
        self.log_cpu_s.append(time.thread_time() - cpu)
        if self.snapshots is not None:
            self.snapshots.offer(frame)

    def close(self) -> None:
        if self.recorder is not None:
            self.recorder.close()

    @property
    def written(self) -> list[Path]:
        return list(self.snapshots.written) if self.snapshots is not None else []
