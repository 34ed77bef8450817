"""Still maps of a mission without a viewer: PNG pictures of frames at chosen times, in the
style of the paper's experiment figure (heatmap; A red, F pink, D cyan; the charger; each
drone with its path and its battery and water written above it).

``SnapshotWriter.offer(frame)`` draws the first frame at or after each chosen time, so the
same call serves the batch simulator (every step) and the ground-station node (every fire
step). Matplotlib with the Agg backend: no screen needed.
"""

from __future__ import annotations

import math
from pathlib import Path
from typing import Sequence

import matplotlib

matplotlib.use('Agg')
import matplotlib.pyplot as plt  # noqa: E402  (the backend must be chosen first)
import numpy as np  # noqa: E402
from matplotlib.colors import ListedColormap  # noqa: E402

from ground_station.frame import MapScene, MissionFrame, check_frame  # noqa: E402
from ground_station.recorder import (REGION_CLASSES, TEMPERATURE_COLORMAP,  # noqa: E402
                                     drone_colours, region_classes)

# 6 x 6 inches at 100 dpi: 600 x 600 pixels per picture.
FIGSIZE_IN = (6.0, 6.0)
DPI = 100


def snapshot_name(time_s: float) -> str:
    return f'map_t{time_s:07.2f}s.png'


class SnapshotWriter:
    """Writes ``directory/map_tTTTT.TTs.png`` for each of ``times_s`` a run reaches."""

    def __init__(self, directory: str | Path, times_s: Sequence[float], scene: MapScene,
                 title: str = '') -> None:
        times = sorted(float(t) for t in times_s)
        if not times or not all(math.isfinite(t) and t >= 0 for t in times):
            raise ValueError(f'snapshot times must be finite and >= 0, got {list(times_s)}')
        self.directory = Path(directory)
        self.pending = times
        self.scene = scene
        self.title = title
        self.written: list[Path] = []

    def offer(self, frame: MissionFrame) -> Path | None:
        """Draw ``frame`` if it is the first at or after the next chosen time."""
        if not self.pending or frame.time_s < self.pending[0] - 1e-6:
            return None
        while self.pending and self.pending[0] <= frame.time_s + 1e-6:
            self.pending.pop(0)
        path = self.directory / snapshot_name(frame.time_s)
        draw_map(frame, path, self.scene, self.title)
        self.written.append(path)
        return path


def draw_map(frame: MissionFrame, path: Path, scene: MapScene, title: str = '') -> None:
    """One picture of ``frame`` at ``path``."""
    grid, thresholds = scene.grid, scene.thresholds
    temperature_range_K = scene.temperature_range_K
    check_frame(frame, grid)
    x_min, x_max, y_min, y_max = grid.bounds
    extent = (x_min, x_max, y_min, y_max)
    fig, ax = plt.subplots(figsize=FIGSIZE_IN, dpi=DPI)
    try:
        ax.imshow(frame.temperature_K, origin='lower', extent=extent, cmap=TEMPERATURE_COLORMAP,
                  vmin=temperature_range_K[0], vmax=temperature_range_K[1],
                  interpolation='bilinear')
        classes = region_classes(frame.temperature_K, thresholds).astype(float)
        colours = [(0, 0, 0, 0)] + [(*np.array(c) / 255.0, 0.45) for _, _, c in REGION_CLASSES]
        ax.imshow(np.where(classes > 0, classes, np.nan), origin='lower', extent=extent,
                  cmap=ListedColormap(colours[1:]), vmin=0.5, vmax=len(REGION_CLASSES) + 0.5,
                  interpolation='nearest')
        (cx, cy), radius = scene.charger_centre_m, scene.charger_radius_m
        ax.add_patch(plt.Circle((cx, cy), radius, fill=False, color='limegreen', lw=2))
        ax.text(cx, cy, 'C', color='limegreen', ha='center', va='center', fontsize=12,
                weight='bold')
        palette = drone_colours(len(frame.drones)) / 255.0
        for d, colour in zip(frame.drones, palette):
            route = d.route()
            if route is not None:
                ax.plot(route[:, 0], route[:, 1], color=colour, lw=1.2, ls='--')
            if not d.known:
                continue
            x, y = d.position
            ax.plot(x, y, 'o', color=colour, ms=9, mec='white', mew=1.2)
            battery = f'{d.battery:.2f}' if math.isfinite(d.battery) else '?'
            water = f'{d.water:.2f}' if math.isfinite(d.water) else '?'
            ax.annotate(f'{d.name}\nE {battery} w {water}', (x, y), xytext=(0, 9),
                        textcoords='offset points', ha='center', va='bottom', fontsize=7,
                        color='white',
                        bbox={'boxstyle': 'round,pad=0.2', 'fc': colour, 'alpha': 0.8,
                              'lw': 0})
        ax.set_xlim(x_min, x_max)
        ax.set_ylim(y_min, y_max)
        ax.set_xlabel('x [m] (east)')
        ax.set_ylabel('y [m] (north)')
        ax.set_title(f'{title + ": " if title else ""}t = {frame.time_s:.1f} s, '
                     f'fire area {frame.fire_area_m2:.2f} m²', fontsize=10)
        handles = [plt.Rectangle((0, 0), 1, 1, fc=np.array(c) / 255.0, alpha=0.6)
                   for _, _, c in REGION_CLASSES]
        # Below the map, not on it: a drone near a corner was hidden behind it.
        ax.legend(handles, [label for _, label, _ in REGION_CLASSES], loc='upper center',
                  bbox_to_anchor=(0.5, -0.1), ncol=len(REGION_CLASSES), fontsize=7,
                  frameon=False)
        fig.tight_layout()
        path.parent.mkdir(parents=True, exist_ok=True)
        fig.savefig(path)
    finally:
        plt.close(fig)
