"""A controller's state on disk, so that a controller that crashed resumes where it was.

What a drone's controller knows and cannot get back at once from its inputs: its fused
local map (the temperature and when each cell was measured; a teammate shares only its own
scans, so what this drone measured would be lost), whether it is committed to flying
home and whether it was asked to land to wait (``_Program.waits``). The vehicle, battery
and tank are re-read from their streams.

``save`` writes atomically (a temporary file, then a rename), so a crash while writing leaves
the previous checkpoint, and keeps only the cells ever measured: the write costs what the
drone has seen, not the grid's size (a dense 1000×1000 map would be 16 MB every second,
inside the control step); ``load`` refuses, with the reason, a checkpoint of another drone or
grid, a corrupt file, or one older than ``max_age_s`` (a left-over of an earlier flight).
Times are the node clock's (system time), which a restarted process shares.
"""

from __future__ import annotations

import dataclasses
import math
import os
import zipfile
from pathlib import Path

import numpy as np

from uav_density_controller.local_map import LocalMap

# A checkpoint older than this is a previous flight's, not this one's [s].
DEFAULT_MAX_AGE_S = 60.0


@dataclasses.dataclass(frozen=True)
class Checkpoint:
    """The part of drone ``drone``'s controller state that survives a restart."""

    drone: int
    saved_s: float                  # node clock when written [s]
    temperature: np.ndarray         # local map T̂ [K], NaN where unknown, shape (ny, nx)
    stamp: np.ndarray               # when each cell was measured [s], -inf where never
    returning: bool                 # committed to flying home
    descending: bool                # asked to land to wait, on its way down


def save(path: Path, drone: int, now_s: float, local_map: LocalMap, returning: bool,
         descending: bool) -> None:
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    tmp = path.with_name(path.name + '.part')
    rows, cols = np.nonzero(np.isfinite(local_map.stamp))
    with open(tmp, 'wb') as out:
        np.savez(out, drone=drone, saved_s=now_s, shape=np.array(local_map.stamp.shape),
                 rows=rows, cols=cols, temperature=local_map.temperature[rows, cols],
                 stamp=local_map.stamp[rows, cols], returning=returning,
                 descending=descending)
    os.replace(tmp, path)


def load(path: Path, drone: int, shape: tuple[int, int], now_s: float,
         max_age_s: float = DEFAULT_MAX_AGE_S) -> tuple[Checkpoint | None, str]:
    """(the checkpoint, '') or (None, why it cannot be used); never raises for a bad file."""
    path = Path(path)
    if not path.exists():
        return None, 'no checkpoint'
    try:
        with np.load(path, allow_pickle=False) as data:
            saved_shape = tuple(int(n) for n in data['shape'])
            if data['drone'] != drone:
                return None, f'checkpoint of drone {int(data["drone"])}, not {drone}'
            if saved_shape != tuple(shape):
                return None, f'checkpoint grid {saved_shape}, expected {tuple(shape)}'
            temperature = np.full(saved_shape, np.nan)
            stamp = np.full(saved_shape, -np.inf)
            cells = (data['rows'], data['cols'])
            temperature[cells] = data['temperature']
            stamp[cells] = data['stamp']
            # Written before the flag was kept: not on its way down.
            descending = bool(data['descending']) if 'descending' in data.files else False
            found = Checkpoint(drone, float(data['saved_s']), temperature, stamp,
                               bool(data['returning']), descending)
    except (OSError, ValueError, KeyError, IndexError, zipfile.BadZipFile, EOFError) as exc:
        return None, f'unreadable checkpoint {path}: {exc}'
    age = now_s - found.saved_s
    if not (math.isfinite(age) and 0.0 <= age <= max_age_s):
        return None, f'checkpoint is {age:.0f} s old (at most {max_age_s:g} s is resumed)'
    return found, ''


def restore(local_map: LocalMap, checkpoint: Checkpoint) -> None:
    """Put a checkpoint's map into ``local_map`` (cells with impossible values stay unknown)."""
    ok = np.isfinite(checkpoint.temperature) & (checkpoint.temperature > 0) \
        & (checkpoint.stamp <= checkpoint.saved_s)
    local_map.load(np.where(ok, checkpoint.temperature, np.nan),
                   np.where(ok, checkpoint.stamp, -np.inf))
