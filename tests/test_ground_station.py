"""The ground station: rerun recordings of batch runs and live missions, PNG snapshots, viewers."""

import collections
import json
import math
import os
import signal
import socket
import subprocess
import sys
import time
import urllib.request

import numpy as np
import pytest
from geometry_msgs.msg import PoseStamped
from matplotlib.image import imread
from rclpy.node import Node
from rerun.chunk import RrdReader

from fire_env import messages as m
from firefleet import fault_report
from firefleet.cli import main
from firefleet.mission_config import GroundStationSpec, NodeSpec
from firefleet.record_run import RunRecording, map_scene
from firefleet.scenario import load_scenario
from firefleet.simulate import simulate
from ground_station.frame import DroneView, MapScene, MissionFrame
from ground_station.recorder import LOCAL_MAP_PERIOD_S, TIMELINE, Recorder, Sinks
from firefleet.view import rerun_command, viewer_environment
from tests.ros_kit import build, mission, ros_domain, spin

SERIES = {'/series/fire_area_m2', '/series/battery', '/series/water', '/series/h_s',
          '/series/controller_ms'}
MAP = {'/map/temperature', '/map/regions', '/map/drones', '/map/density', '/map/velocity',
       '/map/paths'}
STATIC = {'/map', '/map/charger'}


# The component that carries each logged row's data (styles are logged apart, see recorder).
DATA = (':positions', ':buffer', ':scalars', ':strips', ':vectors')


def rows_by_entity(path):
    """Data rows on the mission time line per entity, and the static entities."""
    rows, static = collections.Counter(), set()
    for chunk in RrdReader(path).stream():
        if chunk.is_static:
            static.add(chunk.entity_path)
        elif TIMELINE in chunk.timeline_names:
            batch = chunk.to_record_batch()
            data = [n for n in batch.schema.names if n.endswith(DATA)]
            if data:
                rows[chunk.entity_path] += len(batch) - batch.column(data[0]).null_count
    return rows, static


def static_value(path, entity, name):
    """The value of a static component of ``entity`` (e.g. an image's format)."""
    for chunk in RrdReader(path).stream():
        if chunk.entity_path == entity and chunk.is_static:
            batch = chunk.to_record_batch()
            if name in batch.schema.names:
                return batch.column(name).to_pylist()[-1]
    raise AssertionError(f'{entity} has no static {name}')


def column(path, entity, name):
    """(mission times [s], values) of one component of ``entity``, in time order (rows that
    do not log it left out)."""
    times, values = [], []
    for chunk in RrdReader(path).stream():
        if chunk.entity_path != entity or chunk.is_static:
            continue
        batch = chunk.to_record_batch()
        if name not in batch.schema.names:
            continue
        for t, v in zip(batch.column(TIMELINE), batch.column(name).to_pylist()):
            if v is not None:
                times.append(t.value / 1e9)
                values.append(v)
    order = np.argsort(times, kind='stable')
    return np.array(times)[order], [values[k] for k in order]


@pytest.fixture(scope='module')
def recorded_run(tmp_path_factory, paper):
    out = tmp_path_factory.mktemp('run')
    rec = RunRecording(paper, 2, 1.0, record=str(out / 'run.rrd'), snapshots=str(out / 'png'),
                       snapshot_times=(0.0, 1.0))
    frames = []
    summary = simulate(paper, 'decentralized', drones=2, seed=3, duration_s=1.0,
                       observers=[rec, lambda fire, *rest: frames.append(fire.temperature)])
    rec.close()
    return out, summary, frames, rec


def test_a_recorded_run_holds_every_entity_with_one_row_per_step(recorded_run, paper):
    out, summary, temperatures, _ = recorded_run
    steps = len(summary['series']['time_s'])            # the initial state and 20 steps
    assert steps == 21
    rows, static = rows_by_entity(out / 'run.rrd')
    assert STATIC <= static and SERIES <= static        # the lines' names and colours
    for entity in SERIES | {'/map/temperature', '/map/drones', '/map/density',
                            '/map/velocity', '/map/truth'}:
        assert rows[entity] == steps, entity
    assert rows['/map/paths'] == steps
    # Logged when a cell changes region, as the fire grows.
    assert 1 <= rows['/map/regions'] <= steps
    assert rows['/local/temperature'] == math.floor(1.0 / LOCAL_MAP_PERIOD_S + 1e-9) + 1
    times, areas = column(out / 'run.rrd', '/series/fire_area_m2', 'Scalars:scalars')
    np.testing.assert_allclose(times, summary['series']['time_s'], atol=1e-9)
    np.testing.assert_allclose([a[0] for a in areas], summary['series']['fire_area_m2'])
    _, batteries = column(out / 'run.rrd', '/series/battery', 'Scalars:scalars')
    np.testing.assert_allclose(batteries, summary['series']['battery'], atol=1e-6)
    # The last image decodes to the grid's shape, north up, in kelvin.
    fmt, = static_value(out / 'run.rrd', '/map/temperature', 'DepthImage:format')
    _, buffers = column(out / 'run.rrd', '/map/temperature', 'DepthImage:buffer')
    ny, nx = paper.grid.shape
    assert (fmt['width'], fmt['height']) == (nx, ny)
    image = np.frombuffer(bytes(buffers[-1][0]), dtype=np.float32).reshape(ny, nx)
    np.testing.assert_allclose(image, np.flipud(temperatures[-1]), rtol=1e-6)


def test_snapshots_are_pictures_of_the_expected_size_that_change_over_a_run(recorded_run):
    out, _, _, rec = recorded_run
    assert [p.name for p in rec.written] == ['map_t0000.00s.png', 'map_t0001.00s.png']
    first, last = (imread(p) for p in rec.written)
    assert first.shape[:2] == (600, 600) and last.shape == first.shape
    assert np.abs(first - last).mean() > 1e-3          # the fire grew, the drones moved


def test_a_fire_only_run_and_a_drone_with_no_path_or_no_pose_are_recorded(tmp_path, paper):
    rc = main(['simulate', '--duration', '0.5', '--record', str(tmp_path / 'fire.rrd'),
               '--json', str(tmp_path / 'fire.json')])
    assert rc == 0
    rows, static = rows_by_entity(tmp_path / 'fire.rrd')
    assert rows['/map/temperature'] == rows['/series/fire_area_m2'] == 11
    assert not any(e.startswith(('/map/drones', '/series/battery')) for e in rows)
    # uav1 never planned a path; uav2 was never heard from (no pose).
    scene = map_scene(paper)
    recorder = Recorder(scene, ['uav1', 'uav2'], Sinks(path=str(tmp_path / 'team.rrd')))
    t = np.full(paper.grid.shape, paper.fire.ambient_temperature_K)
    drones = (DroneView('uav1', np.array([0.5, 0.5]), battery=0.7, water=1.0),
              DroneView('uav2', np.full(2, np.nan)))
    for k in range(3):
        recorder.log(MissionFrame(0.05 * k, t, 0.0, drones))
    recorder.close()
    _, positions = column(tmp_path / 'team.rrd', '/map/drones', 'Points2D:positions')
    assert [len(p) for p in positions] == [1, 1, 1]      # only the drone that is known
    _, strips = column(tmp_path / 'team.rrd', '/map/paths', 'LineStrips2D:strips')
    assert strips == [[], [], []]                       # no path: nothing drawn
    _, labels = column(tmp_path / 'team.rrd', '/map/drones', 'Points2D:labels')
    assert labels[0] == ['uav1 E 0.70 w 1.00']


def test_a_recording_says_whether_its_recorder_closed_it(tmp_path, paper):
    """A recorder that flushed but never closed (as one killed by SIGKILL) leaves a file that
    reads whole but has no footer; the fault suite requires the footer of a ground station
    it did not kill."""
    path = tmp_path / 'open.rrd'
    recorder = Recorder(map_scene(paper), ['uav1'], Sinks(path=str(path)))
    t = np.full(paper.grid.shape, paper.fire.ambient_temperature_K)
    for k in range(3):
        recorder.log(MissionFrame(0.05 * k, t, 0.0, (DroneView('uav1', np.array([0.5, 0.5])),)))
    recorder.rec.flush()
    state = fault_report.recording_state(path)
    assert state['chunks'] > 0 and state['closed'] is False
    assert fault_report.recording_problems(state, must_close=False) == []
    assert fault_report.recording_problems(state) == [
        f'recording {path} was not closed (no footer)']
    recorder.close()
    state = fault_report.recording_state(path)
    assert state['closed'] is True and fault_report.recording_problems(state) == []
    missing = fault_report.recording_state(tmp_path / 'none.rrd')
    assert fault_report.recording_problems(missing)[0].startswith('recording ')
    assert 'unreadable' in fault_report.recording_problems(missing)[0]


def test_frames_reach_the_sink_in_columns_one_entity_a_frame_and_none_is_lost(tmp_path,
                                                                              paper):
    """Rows wait for their entity's turn (one send a frame) but never more than 14 frames
    (a team's entities taking turns); closing sends the rest."""
    path = tmp_path / 'columns.rrd'
    recorder = Recorder(map_scene(paper), ['uav1', 'uav2'], Sinks(path=str(path)))
    sends = []
    send_columns = recorder.rec.send_columns
    recorder.rec.send_columns = lambda entity, **kw: (sends.append((recorder.frames, entity)),
                                                      send_columns(entity, **kw))
    t = np.full(paper.grid.shape, paper.fire.ambient_temperature_K)
    frames = 60
    for k in range(frames):
        drones = tuple(DroneView(f'uav{i}', np.array([0.5 + 0.01 * k, 0.5 * i]), battery=0.7,
                                 water=1.0, velocity=np.array([0.1, 0.0]),
                                 path=np.array([[0.2, 0.2]]), true_position=np.zeros(2))
                       for i in (1, 2))
        recorder.log(MissionFrame(0.05 * k, t, 0.0, drones))
    per_frame = collections.Counter(frame for frame, _ in sends)
    assert max(per_frame.values()) == 1
    recorder.rec.flush()                  # rerun's own buffers, not the recorder's
    rows, _ = rows_by_entity(path)
    every_frame = SERIES | {'/map/temperature', '/map/drones', '/map/density', '/map/velocity',
                            '/map/paths', '/map/truth'}
    for entity in every_frame:
        assert frames - 14 <= rows[entity] <= frames, entity
    assert any(rows[entity] < frames for entity in every_frame)      # some still wait
    recorder.close()
    rows, _ = rows_by_entity(path)
    for entity in every_frame:
        assert rows[entity] == frames, entity
    times, _ = column(path, '/map/drones', 'Points2D:positions')
    np.testing.assert_allclose(times, 0.05 * np.arange(frames), atol=1e-9)


def test_the_recorder_refuses_what_it_cannot_draw(tmp_path, paper):
    scene = map_scene(paper)
    with pytest.raises(ValueError, match='must end in .rrd'):
        Sinks(path=str(tmp_path / 'x.txt'))
    with pytest.raises(ValueError, match='rerun\\+http'):
        Sinks(connect='http://127.0.0.1:9876')
    with pytest.raises(ValueError, match='needs a sink'):
        Sinks()
    with pytest.raises(ValueError, match='temperature range'):
        MapScene(paper.grid, paper.regions, (900.0, 300.0), (0.0, 0.0), 0.5, 0.15)
    with pytest.raises(ValueError, match='not one of'):
        Recorder(scene, ['uav1'], Sinks(path=str(tmp_path / 'a.rrd')), selected='uav4')
    recorder = Recorder(scene, ['uav1'], Sinks(path=str(tmp_path / 'b.rrd')))
    with pytest.raises(ValueError, match='shape'):
        recorder.log(MissionFrame(0.0, np.zeros((3, 3)), 0.0, (DroneView('uav1', np.zeros(2)),)))
    with pytest.raises(ValueError, match='frame has 0 drones'):
        recorder.log(MissionFrame(0.0, np.full(paper.grid.shape, 300.0), 0.0, ()))
    recorder.close()
    with pytest.raises(RuntimeError, match='closed'):
        recorder.log(MissionFrame(0.0, np.full(paper.grid.shape, 300.0), 0.0,
                                  (DroneView('uav1', np.zeros(2)),)))


@pytest.mark.parametrize('args, message', [
    (['simulate', '--controller', 'decentralized', '--drones', '2', '--local-map-of', '3',
      '--record', 'x.rrd'], 'the team has 2 drones'),
    (['simulate', '--record', 'x.txt'], "--record 'x.txt' must end in .rrd"),
    (['mission', '--drones', '2', '--record', 'x.txt'], 'must end in .rrd'),
    (['view', 'missing.rrd'], 'does not exist'),
    (['view', 'live'], 'needs --domain-id'),
])
def test_bad_recording_arguments_are_refused_by_name(args, message, capsys, tmp_path,
                                                     monkeypatch):
    monkeypatch.chdir(tmp_path)
    assert main(args) == 2
    assert message in capsys.readouterr().err


def sigint_default() -> None:
    """In a child: SIGINT back to its default (a suite started in the background, as
    `cmd &`, hands its children an ignored SIGINT, and the test stops them with SIGINT)."""
    signal.signal(signal.SIGINT, signal.SIG_DFL)


def free_port() -> int:
    with socket.socket() as s:
        s.bind(('127.0.0.1', 0))
        return s.getsockname()[1]


def wait_for(check, seconds):
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if check():
            return True
        time.sleep(0.1)
    return False


@pytest.fixture
def viewer_home(tmp_path, monkeypatch):
    """Keep the viewer's configuration (analytics off) inside the test's folder."""
    monkeypatch.setenv('XDG_CACHE_HOME', str(tmp_path / 'cache'))
    return tmp_path / 'cache'


def test_the_ground_station_records_a_live_mission_to_a_file_and_a_viewer(tmp_path,
                                                                           viewer_home):
    experiment = load_scenario('experiment')
    # A headless rerun server that saves what it is sent: the stand-in for a viewer.
    port = free_port()
    receiver = subprocess.Popen([*rerun_command(), '--serve-grpc', '--bind', '127.0.0.1',
                                 '--port', str(port), '--save', str(tmp_path / 'live.rrd')],
                                env=viewer_environment(), start_new_session=True,
                                stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL,
                                preexec_fn=sigint_default)
    try:
        assert wait_for(lambda: socket.socket().connect_ex(('127.0.0.1', port)) == 0, 20)
        station = GroundStationSpec(recording_path=str(tmp_path / 'mission.rrd'),
                                    snapshots_dir=str(tmp_path / 'png'),
                                    snapshot_times_s=(0.0, 2.0),
                                    viewer_url=f'rerun+http://127.0.0.1:{port}/proxy')
        with ros_domain(184) as executor:
            nodes = mission(executor, experiment, 2, duration_s=2.0, ground_station=station)
            monitor = nodes['mission_monitor']
            spin(executor, 60.0, until=lambda: monitor.done)
            assert monitor.done, monitor.missing()
            assert not monitor.summary(False)['not_ready']     # it waited for the station
            spin(executor, 0.5)                 # the station's turn at the last fire step
            nodes['ground_station'].close()
            frames = nodes['ground_station'].frames
    finally:
        time.sleep(1.0)
        os.killpg(receiver.pid, signal.SIGINT)
        receiver.wait(timeout=20)
    rows, static = rows_by_entity(tmp_path / 'mission.rrd')
    assert STATIC <= static
    # The same entities as a batch run's, true positions included (the vehicles publish
    # them); one row per fire step from the start (t = 0) to the end of the mission.
    for entity in SERIES | {'/map/temperature', '/map/drones', '/map/truth'}:
        assert rows[entity] == frames, entity
    assert frames >= 0.8 * 2.0 / experiment.run.dt_s      # the newest step, skips allowed
    assert rows['/map/paths'] >= 1 and rows['/local/temperature'] >= 5
    times, _ = column(tmp_path / 'mission.rrd', '/series/fire_area_m2', 'Scalars:scalars')
    assert times[0] == 0.0 and times[-1] >= 2.0 - 1e-6 and np.all(np.diff(times) >= 0)
    _, positions = column(tmp_path / 'mission.rrd', '/map/drones', 'Points2D:positions')
    assert len(positions[-1]) == 2
    assert sorted(p.name for p in (tmp_path / 'png').iterdir())[0] == 'map_t0000.00s.png'
    assert len(list((tmp_path / 'png').iterdir())) == 2
    live, _ = rows_by_entity(tmp_path / 'live.rrd')
    assert live['/map/temperature'] == frames         # the viewer got every frame too


def test_view_serves_a_recording_to_browsers_and_stops_cleanly(recorded_run, viewer_home):
    out = recorded_run[0]
    grpc, web = free_port(), free_port()
    cmd = [sys.executable, '-m', 'firefleet.cli', 'view', '--serve', '--bind', '127.0.0.1',
           '--port', str(grpc), '--web-port', str(web), str(out / 'run.rrd')]
    view = subprocess.Popen(cmd, start_new_session=True, stdout=subprocess.PIPE,
                            stderr=subprocess.STDOUT, text=True)
    try:
        def page():
            try:
                with urllib.request.urlopen(f'http://127.0.0.1:{web}/', timeout=1) as r:
                    return r.status == 200 and b'<html' in r.read(4096).lower()
            except OSError:
                return False
        assert wait_for(page, 30), 'the web viewer never answered'
    finally:
        os.killpg(view.pid, signal.SIGINT)
        output, _ = view.communicate(timeout=30)
    assert f'http://127.0.0.1:{web}' in output
    # The viewer ran with analytics disabled, in its own configuration folder.
    config = viewer_home / 'firefleet' / 'rerun-config' / 'rerun' / 'analytics.json'
    assert json.loads(config.read_text())['analytics_enabled'] is False
    # Nothing left behind: no rerun process on the test's port.
    assert wait_for(lambda: not viewers_on(grpc), 10), 'the viewer outlived the command'


def viewers_on(port: int) -> list[int]:
    """Process ids of rerun CLIs started with ``--port <port>``."""
    found = []
    for entry in os.listdir('/proc'):
        if not entry.isdigit():
            continue
        try:
            args = open(f'/proc/{entry}/cmdline', 'rb').read().split(b'\0')
        except OSError:
            continue
        if b'rerun_cli' in args and str(port).encode() in args:
            found.append(int(entry))
    return found


def test_without_a_fire_node_the_station_records_the_team_on_its_own_clock(tmp_path):
    """A field mission with no simulated fire: the map is unknown (NaN), the team drawn."""
    experiment = load_scenario('experiment')
    station = GroundStationSpec(recording_path=str(tmp_path / 'field.rrd'))
    spec = NodeSpec('ground_station', 'ground_station', 'ground_station.node',
                    'ground_station', '', station.parameters(2, 10.0))
    with ros_domain(185) as executor:
        node = build(spec, experiment, clock='own')
        executor.add_node(node)
        talker = Node('uav1_talker')
        executor.add_node(talker)
        pub = talker.create_publisher(PoseStamped, '/uav1/pose', m.STREAM_QOS)
        talker.create_timer(0.05, lambda: pub.publish(m.pose_message(
            talker.get_clock().now().nanoseconds * 1e-9, 0.3, -0.2, 2.0)))
        spin(executor, 2.0)
        node.close()
    times, positions = column(tmp_path / 'field.rrd', '/map/drones', 'Points2D:positions')
    assert len(times) >= 10 and times[0] >= 0.0 and np.all(np.diff(times) > 0)
    assert all(len(p) == 1 for p in positions[5:])          # uav1 only: uav2 is silent
    _, buffers = column(tmp_path / 'field.rrd', '/map/temperature', 'DepthImage:buffer')
    assert np.isnan(np.frombuffer(bytes(buffers[-1][0]), dtype=np.float32)).all()


def test_bench_viewer_prints_and_writes_the_same_figures(tmp_path, capsys):
    out = tmp_path / 'viewer.json'
    assert main(['bench', 'viewer', '--drones', '2', '--duration', '0.5', '--repeats', '2',
                 '--json', str(out)]) == 0
    printed = capsys.readouterr().out
    result = json.loads(out.read_text())
    assert result['frames'] == 11 and result['repeats'] == 2
    assert len(result['cpu_ms_per_step_added_runs']) == 2
    assert 0 < result['log_ms_median'] <= result['log_ms_p95'] <= result['log_ms_max']
    assert result['rrd_bytes'] > 0 and result['wall_ratio'] > 0
    assert f'median {result["log_ms_median"]:.2f}' in printed
    assert f'{result["rrd_mb_per_simulated_min"]:.2f} MB per simulated minute' in printed


def test_view_live_starts_a_served_viewer_and_a_station_and_stops_both(tmp_path, viewer_home):
    grpc, web = free_port(), free_port()
    result = subprocess.run(
        [sys.executable, '-m', 'firefleet.cli', 'view', 'live', '--domain-id', '187',
         '--drones', '2', '--scenario', 'experiment', '--serve', '--bind', '127.0.0.1',
         '--port', str(grpc), '--web-port', str(web), '--seconds', '4',
         '--out', str(tmp_path / 'view')],
        capture_output=True, text=True, timeout=120)
    assert result.returncode == 0, result.stdout + result.stderr
    assert 'ROS_DOMAIN_ID 187' in result.stdout
    log = (tmp_path / 'view' / 'ground_station.log').read_text()
    assert 'viewer_url:=rerun+http://127.0.0.1:' in log      # it streamed to the viewer
    assert wait_for(lambda: not viewers_on(grpc), 10)
