"""``firefleet view``: look at a recording, or at a live mission, in the rerun viewer.

* ``view FILE.rrd``: the native viewer on the file (needs a screen).
* ``view --serve FILE.rrd``: no window; a gRPC server and the web viewer over HTTP, so a
  laptop on the same network opens ``http://HOST:WEB_PORT`` (the command prints the URL).
* ``view live --domain-id ID --drones N``: a ground-station node joins the running mission on
  ROS_DOMAIN_ID ``ID`` and streams it to a native viewer (or, with ``--serve``, to the
  gRPC server and web viewer), optionally also saving it (``--record``).

Anonymous usage data: the viewer runs with its own configuration folder, in which rerun's
analytics are disabled (``rerun analytics disable`` there, once), unless ``--analytics``.
The user's own rerun configuration is left as it is.
"""

from __future__ import annotations

import contextlib
import os
import socket
import subprocess
import sys
import time
from pathlib import Path

from firefleet.mission import Process, _environment, start, stop
from firefleet.mission_config import GroundStationSpec, NodeSpec, write_params_file
from firefleet.scenario import Scenario

DEFAULT_GRPC_PORT = 9876
DEFAULT_WEB_PORT = 9090
# How long the viewer gets to open its gRPC port [s].
VIEWER_START_S = 20.0


def rerun_command() -> list[str]:
    """The rerun CLI of this environment (the rerun-sdk wheel ships it)."""
    return [sys.executable, '-m', 'rerun_cli']


def viewer_config_home() -> Path:
    base = Path(os.environ.get('XDG_CACHE_HOME') or Path.home() / '.cache')
    return base / 'firefleet' / 'rerun-config'


def viewer_environment(analytics: bool = False) -> dict[str, str]:
    """The viewer's environment: with ``analytics`` off, a configuration folder of its own in
    which rerun's anonymous usage data is disabled."""
    env = dict(os.environ)
    env['RERUN_TELEMETRY_ENABLED'] = 'false'
    if analytics:
        return env
    home = viewer_config_home()
    env['XDG_CONFIG_HOME'] = str(home)
    if not (home / 'rerun' / 'analytics.json').exists():
        home.mkdir(parents=True, exist_ok=True)
        subprocess.run([*rerun_command(), 'analytics', 'disable'], env=env, check=True,
                       stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, timeout=60)
    return env


def viewer_arguments(serve: bool, bind: str, grpc_port: int, web_port: int) -> list[str]:
    if serve:
        return ['--serve-web', '--bind', bind, '--port', str(grpc_port),
                '--web-viewer-port', str(web_port)]
    return ['--port', str(grpc_port)]


def wait_for_port(port: int, popen: subprocess.Popen, timeout_s: float) -> bool:
    deadline = time.monotonic() + timeout_s
    while time.monotonic() < deadline:
        if popen.poll() is not None:
            return False
        with contextlib.suppress(OSError), socket.create_connection(('127.0.0.1', port), 0.2):
            return True
        time.sleep(0.1)
    return False


def _announce(serve: bool, grpc_port: int, web_port: int) -> None:
    if serve:
        print(f'firefleet: web viewer at http://<this host>:{web_port} (here: '
              f'http://127.0.0.1:{web_port}); gRPC at rerun+http://<this host>:{grpc_port}/proxy; '
              'Ctrl-C stops', flush=True)


def view_file(path: Path, serve: bool = False, bind: str = '0.0.0.0',
              grpc_port: int = DEFAULT_GRPC_PORT, web_port: int = DEFAULT_WEB_PORT,
              analytics: bool = False) -> int:
    """Show ``path`` until the viewer closes (or Ctrl-C); returns the exit status."""
    if not path.is_file():
        raise ValueError(f'recording {str(path)!r} does not exist')
    if path.suffix != '.rrd':
        raise ValueError(f'{str(path)!r} is not a rerun recording (.rrd)')
    command = [*rerun_command(), *viewer_arguments(serve, bind, grpc_port, web_port), str(path)]
    popen = subprocess.Popen(command, env=viewer_environment(analytics),
                             start_new_session=True)
    _announce(serve, grpc_port, web_port)
    viewer = Process(None, popen, Path(os.devnull))
    try:
        return popen.wait()
    except KeyboardInterrupt:
        return 130
    finally:
        stop([viewer])


def view_live(scenario: Scenario, drones: int, domain_id: int, serve: bool = False,
              bind: str = '0.0.0.0', grpc_port: int = DEFAULT_GRPC_PORT,
              web_port: int = DEFAULT_WEB_PORT, analytics: bool = False,
              record: str = '', local_map_of: int = 1, out_dir: Path = Path('out/view'),
              duration_s: float | None = None) -> int:
    """Stream the mission on ``domain_id`` to a viewer until Ctrl-C (or ``duration_s`` of
    wall time)."""
    out_dir.mkdir(parents=True, exist_ok=True)
    log = out_dir / 'viewer.log'
    with open(log, 'w') as out:
        viewer = subprocess.Popen([*rerun_command(),
                                   *viewer_arguments(serve, bind, grpc_port, web_port)],
                                  env=viewer_environment(analytics), stdout=out,
                                  stderr=subprocess.STDOUT, start_new_session=True)
    processes = [Process(None, viewer, log)]
    try:
        if not wait_for_port(grpc_port, viewer, VIEWER_START_S):
            raise RuntimeError(f'the rerun viewer did not open port {grpc_port}; its log '
                               f'({log}) ends:\n{processes[0].tail()}')
        station = GroundStationSpec(recording_path=record, selected_drone=local_map_of,
                                    viewer_url=f'rerun+http://127.0.0.1:{grpc_port}/proxy')
        spec = NodeSpec('ground_station', 'ground_station', 'ground_station.node',
                        'ground_station', '',
                        station.parameters(drones, scenario.run.duration_s))
        params = write_params_file(scenario, out_dir / 'params.yaml')
        node = start(spec, params, out_dir, _environment(domain_id))
        processes.append(node)
        _announce(serve, grpc_port, web_port)
        print(f'firefleet: recording the mission on ROS_DOMAIN_ID {domain_id} '
              f'(ground station log: {node.log})', flush=True)
        deadline = time.monotonic() + duration_s if duration_s else None
        while all(p.popen.poll() is None for p in processes):
            if deadline is not None and time.monotonic() > deadline:
                break
            time.sleep(0.1)
        if node.popen.poll() not in (None, 0):
            raise RuntimeError(f'the ground station exited with status '
                               f'{node.popen.returncode}; its log ends:\n{node.tail()}')
        return 0
    except KeyboardInterrupt:
        return 130
    finally:
        # The node first, so that it flushes what it logged while the viewer still listens.
        stop(processes[1:])
        stop(processes[:1])

