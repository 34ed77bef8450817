"""Mission frames to rerun (rerun-sdk 0.41): the one logging module of the batch simulator and
the ground-station node (SPEC §6).

Entities, all on the ``mission_time`` time line (seconds of mission time, the fire's clock):

=========================  ==============================================================
``map/temperature``        the temperature field T [K], a colour-mapped depth image with a
                           fixed range (ambient .. ignition temperature)
``map/regions``            D (cyan), F (pink), A (red) as a segmentation overlay, logged
                           when a cell changed region
``map/charger``            the charging disc C (static)
``map/drones``             each drone at its reported position, labelled with id, E_i, w_i
``map/density``            its density ρ_i = N(x̂_i, σ_l² I) as two translucent discs whose
                           edges are its 1σ and 2σ contours
``map/velocity``           its commanded velocity, drawn as one second of travel
``map/paths``              its planned path to the charger, from the drone through its
                           waypoints (a colour per drone)
``map/truth``              true positions (simulators only)
``local/temperature``      the selected drone's fused local map, alpha = certainty, every
                           ``LOCAL_MAP_PERIOD_S`` (the drones share maps at that rate)
``series/fire_area_m2``    A_f(t)
``series/battery``         E_i(t), one line per drone
``series/water``           w_i(t)
``series/h_s``             the team's h and each drone's h_s,i
``series/controller_ms``   each drone's controller step (or the team's program) [ms]
=========================  ==============================================================

Whatever changes from frame to frame is sent in columns (``rr.send_columns``), an entity's
rows of ``BATCH_FRAMES`` frames or more converted in one go, one entity a frame: one ``log``
call a frame and entity set the cost of a frame. A live viewer shows the mission up to 14
frames (a team's 14 entities: 0.7 s at 20 Hz) behind it; ``close`` sends the rest.

The map entities live in grid-cell units (x right, y down from the domain's top-left
corner: ``MapFrame``) because rerun's 2-D views place an image at pixel coordinates; labels
carry metres. A blueprint lays out the map big with the series beside it.

Sinks (``Sinks``): a .rrd file, a viewer or proxy to stream to (``rerun+http://…/proxy``,
e.g. one that ``firefleet view live`` started), or both.
"""

from __future__ import annotations

import dataclasses
import math
from typing import Any

import numpy as np
import rerun as rr
import rerun.blueprint as rrb
from matplotlib import colormaps

from fire_env.grid import Grid
from fire_env.regions import RegionThresholds, active_fire, deployment_band, unsafe_region
from ground_station.frame import DroneView, MapScene, MissionFrame, check_frame

APPLICATION_ID = 'firefleet'
TIMELINE = 'mission_time'
# Region classes of map/regions, drawn in this order of precedence (A over F over D).
REGION_CLASSES = ((1, 'D: deployment band', (0, 220, 255)),
                  (2, 'F: active fire', (255, 130, 200)),
                  (3, 'A: unsafe', (230, 20, 20)))
TEMPERATURE_COLORMAP = 'inferno'
# The selected drone's local map is logged at most this often [s]: controllers share their
# maps every 0.2 s, and logging the image every step took a fifth of a frame's cost.
LOCAL_MAP_PERIOD_S = 0.2
# An entity's rows go out once its oldest waiting row is this many frames old (and its
# turn has come, ``Recorder._send_due``): one send_columns call per entity per batch instead
# of a log call per frame and entity, each of which cost about as much as a batch's call.
BATCH_FRAMES = 10
# The velocity arrow shows where the drone would be after this long [s].
ARROW_SECONDS = 1.0


def drone_colours(n: int) -> np.ndarray:
    """One RGB colour per drone (tab10, repeating), uint8 (n, 3)."""
    table = colormaps['tab10'].colors
    return (np.array([table[i % len(table)] for i in range(n)]) * 255).astype(np.uint8)


@dataclasses.dataclass(frozen=True)
class MapFrame:
    """World metres to the map's cell units (rerun's 2-D image space)."""

    grid: Grid

    def points(self, xy: np.ndarray) -> np.ndarray:
        """(k, 2) metres to cells: one affine map (x east → right, y north → up)."""
        x_min, _, _, y_max = self.grid.bounds
        cell = self.grid.cell_m
        return (np.asarray(xy, dtype=float).reshape(-1, 2) - (x_min, y_max)) * (1 / cell,
                                                                                -1 / cell)

    def length(self, metres: float) -> float:
        return metres / self.grid.cell_m

    @staticmethod
    def image(field: np.ndarray) -> np.ndarray:
        """A field with row 0 = lowest y, as an image with row 0 at the top."""
        return np.ascontiguousarray(np.flipud(field))


def circle(centre: np.ndarray, radius: float, segments: int = 32) -> np.ndarray:
    a = np.linspace(0.0, 2.0 * math.pi, segments + 1)
    return np.column_stack([centre[0] + radius * np.cos(a), centre[1] + radius * np.sin(a)])


def region_classes(temperature: np.ndarray, thresholds: RegionThresholds) -> np.ndarray:
    """0 outside every region, else the class id of the highest-precedence region."""
    out = np.zeros(temperature.shape, dtype=np.uint8)
    out[deployment_band(temperature, thresholds)] = 1
    out[active_fire(temperature, thresholds)] = 2
    out[unsafe_region(temperature, thresholds)] = 3
    return out


def drone_label(d: DroneView) -> str:
    def pct(v: float) -> str:
        return f'{v:.2f}' if math.isfinite(v) else '?'
    state = ' docked' if d.docked else (' home' if d.returning else '')
    return f'{d.name} E {pct(d.battery)} w {pct(d.water)}{state}'


@dataclasses.dataclass
class PendingRows:
    """The rows of one entity not sent yet: their mission times and, per component, one
    value a row (``instances``: a row holds a batch of them, e.g. positions, sent as one
    column partitioned by row; otherwise one value a row, e.g. an image's pixel buffer)."""

    archetype: type
    first_frame: int
    times: list[float] = dataclasses.field(default_factory=list)
    fields: dict[str, list] = dataclasses.field(default_factory=dict)
    instances: frozenset[str] = frozenset()

    def add(self, time_s: float, **values) -> None:
        self.times.append(float(time_s))
        for name, value in values.items():
            self.fields.setdefault(name, []).append(value)

    def columns(self) -> list:
        out = []
        for name, rows in self.fields.items():
            if name not in self.instances:
                out += self.archetype.columns(**{name: np.stack(rows)})
            else:
                out += self.archetype.columns(**{name: joined(name, rows)}).partition(
                    [len(r) for r in rows])
        return out


def joined(name: str, rows: list) -> Any:
    """Rows of instances as one batch: labels as one list of strings, routes padded to
    one array (``same_length``), other components concatenated."""
    if name == 'labels':
        return [label for row in rows for label in row]
    if name == 'strips':
        return np.concatenate(same_length(rows))
    return np.concatenate(rows)


def same_length(routes: list[np.ndarray]) -> list[np.ndarray]:
    """(n, k, 2) routes padded to the longest k by repeating their last waypoint (which
    draws nothing), so that rows of routes join into one array."""
    k = max(r.shape[1] for r in routes)
    return [r if r.shape[1] == k else
            np.concatenate([r, np.repeat(r[:, -1:], k - r.shape[1], axis=1)], axis=1)
            for r in routes]


@dataclasses.dataclass(frozen=True)
class Sinks:
    """Where a recording goes: a .rrd file, a viewer/proxy URL, or both (at least one)."""

    path: str | None = None
    connect: str | None = None

    def __post_init__(self) -> None:
        if not self.path and not self.connect:
            raise ValueError('a recording needs a sink: a .rrd path or a viewer URL')
        if self.path and not str(self.path).endswith('.rrd'):
            raise ValueError(f'recording path {self.path!r} must end in .rrd')
        if self.connect and not self.connect.startswith(('rerun://', 'rerun+http://',
                                                         'rerun+https://')):
            raise ValueError(f'viewer URL {self.connect!r} must start with rerun+http:// '
                             '(e.g. rerun+http://127.0.0.1:9876/proxy)')

    def log_sinks(self) -> list:
        out = []
        if self.path:
            out.append(rr.FileSink(str(self.path)))
        if self.connect:
            out.append(rr.GrpcSink(self.connect))
        return out


def blueprint(drones: int, selected: str | None) -> rrb.Blueprint:
    """The ground station's layout: the map big, the local map under it, series beside."""
    left = [rrb.Spatial2DView(origin='map', name='mission map')]
    if selected is not None:
        left.append(rrb.Spatial2DView(origin='local', name=f'local map of {selected}'))
    series = [rrb.TimeSeriesView(origin='series/fire_area_m2', name='fire area [m²]')]
    if drones:
        series += [rrb.TimeSeriesView(origin='series/battery', name='battery E_i'),
                   rrb.TimeSeriesView(origin='series/water', name='water w_i'),
                   rrb.TimeSeriesView(origin='series/h_s', name='spatial safety h'),
                   rrb.TimeSeriesView(origin='series/controller_ms',
                                      name='controller step [ms]')]
    return rrb.Blueprint(
        rrb.Horizontal(rrb.Vertical(*left, row_shares=[3, 1][:len(left)]),
                       rrb.Vertical(*series), column_shares=[3, 2]),
        collapse_panels=True)


class Recorder:
    """Logs mission frames of a team of ``names`` in ``scene`` to ``sinks``.

    ``names`` are the drones' ids ('uav1', ...) in frame order (empty: a fire-only run);
    ``selected`` the drone whose local map is logged (None: none).
    """

    def __init__(self, scene: MapScene, names: list[str], sinks: Sinks,
                 selected: str | None = None, recording_id: str | None = None) -> None:
        if selected is not None and selected not in names:
            raise ValueError(f'selected drone {selected!r} is not one of {names}')
        self.scene = scene
        self.grid, self.thresholds = scene.grid, scene.thresholds
        self.range = tuple(float(v) for v in scene.temperature_range_K)
        self.map = MapFrame(scene.grid)
        self.names = list(names)
        self.selected = selected
        self.sigma = scene.sigma_localization_m
        self.colours = drone_colours(len(names))
        self.rec = rr.RecordingStream(APPLICATION_ID, recording_id=recording_id)
        self.rec.set_sinks(*sinks.log_sinks(),
                           default_blueprint=blueprint(len(names), selected))
        self.closed = False
        self.frames = 0
        # Per entity, the rows not sent yet (``_add``, ``_send_due``).
        self.pending: dict[str, PendingRows] = {}
        self.drawn: tuple | None = None       # which drones the colours were logged for
        self.waypoints: dict[int, tuple[bytes, np.ndarray]] = {}
        self.logged_regions: np.ndarray | None = None
        self.local_logged_s = -math.inf
        # The colour map as a lookup table, built once: indexing it beats calling matplotlib.
        self.lut = (colormaps[TEMPERATURE_COLORMAP](np.linspace(0, 1, 256)) * 255
                    ).astype(np.uint8)
        self._log_static(scene.charger_centre_m, scene.charger_radius_m)

    def _log_static(self, centre: tuple[float, float], radius: float) -> None:
        """What never changes, once: the charger, the legends, and every entity's style.

        Rerun joins an entity's components at each time (latest-at), so a frame logs only
        what moves — positions, labels, pixels — and the radii, draw orders, colour maps
        and opacities logged here apply to every frame: a third of the cost per frame.
        """
        log, m = self.rec.log, self.map
        # Class 0 (no region) must be transparent: an id without a colour gets a random one.
        log('map', rr.AnnotationContext([(0, 'none', (0, 0, 0, 0))]
                                        + [(cid, label, colour)
                                           for cid, label, colour in REGION_CLASSES]),
            static=True)
        ring = m.points(circle(np.asarray(centre, float), radius))
        log('map/charger', rr.LineStrips2D([ring], colors=[(60, 220, 60)], radii=0.15,
                                           labels=['C: charger'], draw_order=5.0), static=True)
        # The images' formats too (the grid's size never changes): a frame sends only pixels,
        # and building an image archetype from an array cost more than logging it.
        ny, nx = self.grid.shape
        log('map/temperature', rr.DepthImage.from_fields(
            format=rr.components.ImageFormat(nx, ny, channel_datatype=rr.ChannelDatatype.F32),
            meter=1.0, colormap=TEMPERATURE_COLORMAP, depth_range=self.range, draw_order=0.0),
            static=True)
        log('map/regions', rr.SegmentationImage.from_fields(
            format=rr.components.ImageFormat(nx, ny, channel_datatype=rr.ChannelDatatype.U8),
            opacity=0.35, draw_order=1.0), static=True)
        log('series/fire_area_m2', rr.SeriesLines(names=['A_f'], colors=[(230, 80, 20)]),
            static=True)
        if not self.names:
            return
        log('map/drones', rr.Points2D.from_fields(radii=m.length(0.08), show_labels=True,
                                                  draw_order=10.0), static=True)
        log('map/density', rr.Points2D.from_fields(draw_order=8.0), static=True)
        log('map/velocity', rr.Arrows2D.from_fields(radii=0.06, draw_order=9.0), static=True)
        log('map/paths', rr.LineStrips2D.from_fields(radii=0.06, draw_order=7.0), static=True)
        log('map/truth', rr.Points2D.from_fields(radii=m.length(0.03), colors=[(255, 255, 255)],
                                                 draw_order=11.0), static=True)
        if self.selected is not None:
            k = self.names.index(self.selected)
            log('local/temperature', rr.Image.from_fields(
                format=rr.components.ImageFormat(nx, ny, color_model='RGBA',
                                                 channel_datatype=rr.ChannelDatatype.U8),
                draw_order=0.0), static=True)
            log('local/drone', rr.Points2D.from_fields(
                radii=m.length(0.08), colors=self.colours[k], labels=[self.selected],
                draw_order=10.0), static=True)
        colours = [tuple(int(v) for v in c) for c in self.colours]
        for entity in ('battery', 'water', 'controller_ms'):
            log(f'series/{entity}', rr.SeriesLines(names=self.names, colors=colours),
                static=True)
        log('series/h_s', rr.SeriesLines(names=['team'] + self.names,
                                          colors=[(0, 0, 0)] + colours), static=True)

    def log(self, frame: MissionFrame) -> None:
        """Log one frame at its mission time."""
        if self.closed:
            raise RuntimeError('the recording is closed')
        check_frame(frame, self.grid)
        if len(frame.drones) != len(self.names):
            raise ValueError(f'frame has {len(frame.drones)} drones; the recording has '
                             f'{len(self.names)}')
        rec, m = self.rec, self.map
        rec.set_time(TIMELINE, duration=float(frame.time_s))
        t = frame.temperature_K
        time_s = frame.time_s
        self._add('map/temperature', rr.DepthImage, time_s,
                  buffer=m.image(t).astype(np.float32).view(np.uint8).ravel())
        classes = m.image(region_classes(t, self.thresholds))
        if self.logged_regions is None or not np.array_equal(classes, self.logged_regions):
            self.logged_regions = classes
            self._add('map/regions', rr.SegmentationImage, time_s, buffer=classes.ravel())
        self._add_series('fire_area_m2', time_s, [frame.fire_area_m2])
        if self.names:
            self._log_team(frame)
        self.frames += 1
        self._send_due()

    def _add(self, entity: str, archetype: type, time_s: float,
             instances: tuple[str, ...] = (), **values) -> None:
        """One row of ``entity`` at ``time_s``, sent later with the entity's other rows."""
        pending = self.pending.get(entity)
        if pending is None:
            pending = self.pending[entity] = PendingRows(archetype, self.frames,
                                                         instances=frozenset(instances))
        pending.add(time_s, **values)

    def _add_series(self, name: str, time_s: float, values: list[float]) -> None:
        self._add(f'series/{name}', rr.Scalars, time_s, ('scalars',),
                  scalars=np.asarray(values, dtype=float))

    def _send_due(self) -> None:
        """The columns of the entity that has waited longest, once its oldest row is a
        batch old: one entity a frame, so that no frame pays for several. Each send empties
        its entity, so with more entities than frames in a batch (a team's 14 against 10) each
        goes out every 14 frames: the lag is the larger of the two."""
        due = min(((p.first_frame, entity) for entity, p in self.pending.items()),
                  default=None)
        if due is not None and self.frames - due[0] >= BATCH_FRAMES:
            self._send(due[1])

    def _send(self, entity: str) -> None:
        pending = self.pending.pop(entity)
        self.rec.send_columns(entity, indexes=[rr.TimeColumn(TIMELINE,
                                                             duration=pending.times)],
                              columns=pending.columns())

    def _log_team(self, frame: MissionFrame) -> None:
        rec, m = self.rec, self.map
        drones = frame.drones
        known = [i for i, d in enumerate(drones) if d.known]
        moving = [i for i in known if drones[i].velocity is not None]
        routed = [i for i in known if drones[i].path is not None and len(drones[i].path)]
        # Colours follow the drones drawn: logged again only when that set changes.
        drawn = (tuple(known), tuple(moving), tuple(routed))
        if drawn != self.drawn:
            self.drawn = drawn
            c = self.colours
            rec.log('map/drones', rr.Points2D.from_fields(colors=c[known]))
            rec.log('map/density', rr.Points2D.from_fields(
                radii=np.tile([m.length(self.sigma), m.length(2 * self.sigma)], len(known)),
                colors=np.column_stack([np.repeat(c[known], 2, axis=0),
                                        np.tile([70, 35], len(known))]).astype(np.uint8)))
            rec.log('map/velocity', rr.Arrows2D.from_fields(colors=c[moving]))
            rec.log('map/paths', rr.LineStrips2D.from_fields(colors=c[routed]))
        centre = dict(zip(known, m.points(np.array([drones[i].position for i in known])
                                          .reshape(-1, 2))))
        centres = np.array([centre[i] for i in known]).reshape(-1, 2)
        t = frame.time_s
        # The labels with the positions: with ten drones one of them changes nearly every
        # frame, and a column converts them all at once.
        self._add('map/drones', rr.Points2D, t, ('positions', 'labels'), positions=centres,
                  labels=[drone_label(drones[i]) for i in known])
        # Discs, not contour lines: one batch of points costs a tenth of 2n line strips; the
        # discs' edges are the density's 1σ and 2σ contours.
        self._add('map/density', rr.Points2D, t, ('positions',),
                  positions=np.repeat(centres, 2, axis=0))
        vectors = np.array([drones[i].velocity for i in moving]).reshape(-1, 2)
        self._add('map/velocity', rr.Arrows2D, t, ('origins', 'vectors'),
                  origins=np.array([centre[i] for i in moving]).reshape(-1, 2),
                  vectors=np.column_stack([vectors[:, 0], -vectors[:, 1]])
                  * m.length(ARROW_SECONDS))
        self._add('map/paths', rr.LineStrips2D, t, ('strips',),
                  strips=self._routes(routed, centre, drones))
        truth = [d.true_position for d in drones if d.true_position is not None
                 and np.isfinite(d.true_position).all()]
        if truth:
            self._add('map/truth', rr.Points2D, t, ('positions',),
                      positions=m.points(np.array(truth)))
        self._add_series('battery', t, [d.battery for d in drones])
        self._add_series('water', t, [d.water for d in drones])
        self._add_series('h_s', t, [frame.h_team] + [d.h_s for d in drones])
        ms = [d.controller_ms for d in drones]
        if math.isfinite(frame.team_ms):           # one program for the team
            ms = [frame.team_ms] * len(drones)
        self._add_series('controller_ms', t, ms)
        if (frame.local_map is not None and frame.local_map.drone == self.selected
                and frame.time_s - self.local_logged_s >= LOCAL_MAP_PERIOD_S - 1e-9):
            self.local_logged_s = frame.time_s
            self._log_local_map(frame, drones[self.names.index(self.selected)])

    def _routes(self, routed: list[int], centre: dict[int, np.ndarray],
                drones: tuple[DroneView, ...]) -> np.ndarray:
        """Each routed drone's route, from it through its waypoints, in one (n, k, 2) array
        of map units: a shorter route repeats its last waypoint, which draws nothing, so
        that rerun converts one array (strip by strip, the routes were the costliest of the
        drone entities with ten drones)."""
        waypoints = [self._waypoints(i, drones[i].path) for i in routed]
        routes = np.empty((len(routed), 1 + max(map(len, waypoints), default=0), 2))
        for row, (i, points) in enumerate(zip(routed, waypoints)):
            routes[row, 0] = centre[i]
            routes[row, 1:1 + len(points)] = points
            routes[row, 1 + len(points):] = points[-1]
        return routes

    def _waypoints(self, i: int, path: np.ndarray) -> np.ndarray:
        """Drone ``i``'s waypoints in map units, converted again only after a replan."""
        key = path.tobytes()
        cached = self.waypoints.get(i)
        if cached is None or cached[0] != key:
            cached = self.waypoints[i] = (key, self.map.points(path))
        return cached[1]

    def _log_local_map(self, frame: MissionFrame, drone: DroneView) -> None:
        lm, m = frame.local_map, self.map
        low, high = self.range
        scaled = np.clip((np.nan_to_num(lm.temperature_K, nan=low) - low) / (high - low), 0, 1)
        rgba = self.lut[m.image((scaled * 255).astype(np.uint8))]
        rgba[..., 3] = (m.image(np.where(np.isfinite(lm.temperature_K), lm.certainty, 0.0))
                        * 255).astype(np.uint8)
        self._add('local/temperature', rr.Image, frame.time_s, buffer=rgba.ravel())
        if drone.known:
            self._add('local/drone', rr.Points2D, frame.time_s, ('positions',),
                      positions=m.points(drone.position))

    def close(self) -> None:
        """Flush every sink and close the file (its footer written); idempotent."""
        if self.closed:
            return
        self.closed = True
        for entity in list(self.pending):
            self._send(entity)
        self.rec.flush()
        self.rec.disconnect()
