"""Which nodes make a mission, with which parameters: one source for launcher and launch file.

``mission_nodes`` lists every node as ``ros2 launch`` would start it (package, executable,
namespace, per-node parameters); both ``firefleet mission`` (``firefleet.mission``) and
``launch/mission.launch.py`` are built from it, so the two cannot drift apart. The scenario
reaches every node as one ``--params-file`` (``write_params_file``).
"""

from __future__ import annotations

import dataclasses
from pathlib import Path
from typing import Any

import yaml

from fire_env.realtime import check_priority
from fire_env.regions import unsafe_region
from fire_env.fire_model import FireField
from firefleet.scenario import Scenario
from firefleet.team_start import scenario_start_positions, start_energies

CONTROLLERS = ('decentralized', 'centralized')
# Each drone's vehicle: sim_vehicle (kinematics, in ROS); a PX4-like autopilot over MAVLink
# behind the bridge node that would fly a real PX4 (mavlink); or real PX4 / PX4 SITL, which
# the bridges wait for where the scenario's px4 section says (px4).
BACKENDS = ('sim', 'mavlink', 'px4')
# The ground station records and never commands: it yields the CPU to every other node.
GROUND_STATION_NICE = 10
# How Fast DDS publishes in every node (RMW_FASTRTPS_PUBLICATION_MODE), for the launcher and
# the launch file: inside publish(), rmw_fastrtps's own default, not from a thread of its own.
# The hand-over to that thread cost every publish a wake-up: with it a 4-drone mission took
# 0.69 of a core instead of 0.55 and its p95 from pose to command was 7.5 instead of 4.9 ms
# (docs/benchmarks.md).
PUBLICATION_MODE = 'SYNCHRONOUS'
# The executors a node can spin (fire_env.ros_node.EXECUTORS; this module imports no rclpy).
EXECUTORS = ('lean', 'single', 'multi')
# The nodes on a drone's control path, from its pose to the command it flies: each runs
# under SCHED_FIFO at REALTIME_PRIORITY where the machine permits (fire_env.realtime). On
# two cores a 10-drone mission's p95 from pose to command fell from 25-42 ms to 6-8 ms
# (docs/benchmarks.md). The world, the planners (off the control thread by design), the
# monitor and the ground station stay under the normal scheduler.
CONTROL_PATH = ('sim_vehicle', 'px4_sim_node', 'bridge_node', 'controller_node',
                'team_controller_node')
# Above every normal process (any SCHED_FIFO priority is), below the kernel's threaded
# interrupt handlers (50 on PREEMPT_RT) and ros2_control's default (50), so that a control
# loop never holds off the drivers that bring its inputs.
REALTIME_PRIORITY = 10


@dataclasses.dataclass(frozen=True)
class NodeSpec:
    """One node of a mission."""

    package: str
    executable: str                 # console script (ros2 run <package> <executable>)
    module: str                     # the same, as ``python -m <module>``
    name: str
    namespace: str                  # '' for the global nodes
    parameters: dict[str, Any]
    # Scheduling niceness: > 0 for nodes that only watch (the ground station), so that on a
    # busy machine they yield the CPU to the nodes that fly.
    nice: int = 0
    # Remap rules ('from:=to'), e.g. a faulty topic's publisher sent to the fault injector.
    remaps: tuple[str, ...] = ()

    @property
    def label(self) -> str:
        return f'{self.namespace}_{self.name}' if self.namespace else self.name

    def ros_arguments(self, params_file: Path) -> list[str]:
        """The ``--ros-args`` part of its command line."""
        args = ['--ros-args', '-r', f'__node:={self.name}']
        if self.namespace:
            args += ['-r', f'__ns:=/{self.namespace}']
        for rule in self.remaps:
            args += ['-r', rule]
        args += ['--params-file', str(params_file)]
        for key, value in self.parameters.items():
            args += ['-p', f'{key}:={yaml.safe_dump(value, default_flow_style=True).strip()}'
                     .replace('\n...', '')]
        return args


def team_start(scenario: Scenario, n: int) -> tuple[list[tuple[float, float]], list[float]]:
    """True start positions and batteries of the team, as the batch simulator places them."""
    sc = scenario
    unsafe0 = unsafe_region(FireField(sc.grid, sc.fire, sc.wind()).temperature, sc.regions)
    points = scenario_start_positions(sc, n, unsafe0)
    return ([(float(x), float(y)) for x, y in points],
            start_energies(sc.team, n, sc.energy.initial_energy))


@dataclasses.dataclass(frozen=True)
class GroundStationSpec:
    """What the mission's ground-station node records (ground_station.node parameters)."""

    recording_path: str = ''
    snapshots_dir: str = ''
    snapshot_times_s: tuple[float, ...] = ()
    selected_drone: int = 1
    viewer_url: str = ''

    def parameters(self, n: int, duration_s: float) -> dict[str, Any]:
        out = {'team_size': n, 'duration_s': duration_s, 'selected_drone': self.selected_drone}
        for key in ('recording_path', 'snapshots_dir', 'viewer_url'):
            value = getattr(self, key)
            if value:
                out[key] = str(Path(value).resolve()) if key != 'viewer_url' else value
        if self.snapshot_times_s:
            out['snapshot_times_s'] = [float(t) for t in self.snapshot_times_s]
        return out


def mission_nodes(scenario: Scenario, n: int, controller: str = 'decentralized',
                  seed: int | None = None, duration_s: float | None = None,
                  summary_path: str = '', executor: str | None = None,
                  ground_station: GroundStationSpec | None = None, backend: str = 'sim',
                  port_base: int = 24540, state_dir: str = '',
                  realtime_priority: int = REALTIME_PRIORITY) -> list[NodeSpec]:
    """Every node of an ``n``-drone mission under ``controller``, the monitor last.

    ``executor`` (lean | single | multi) sets every node's executor; None leaves each
    node's own default. With ``ground_station``, a ground-station node records the mission
    and the monitor waits for it before the start. ``backend`` mavlink: each drone's vehicle
    is a PX4-like simulator (UDP ``port_base + 2 (i − 1)``) and its bridge node
    (``port_base + 2 (i − 1) + 1``); px4: only the bridge node, waiting for the autopilot
    where the scenario's ``px4`` section says, and standing for the world as well (its
    ``true_pose`` and ``spray``: a real flight has no other truth). With ``state_dir``,
    each controller keeps its
    checkpoint there and a restarted one resumes from it. ``realtime_priority`` (0: off) is
    the SCHED_FIFO priority of the ``CONTROL_PATH`` nodes (``with_realtime``).
    """
    if backend not in BACKENDS:
        raise ValueError(f'backend {backend!r} is not one of {", ".join(BACKENDS)}')
    if controller not in CONTROLLERS:
        raise ValueError(f'controller {controller!r} is not one of {", ".join(CONTROLLERS)}')
    if n < 1:
        raise ValueError(f'a team needs at least one drone, got {n}')
    seed = scenario.run.seed if seed is None else seed
    starts, energies = team_start(scenario, n)
    nodes = [NodeSpec('fire_env', 'fire_node', 'fire_env.fire_node', 'fire_env', '',
                      {'team_size': n})]
    for i in range(n):
        ns = f'uav{i + 1}'
        drone = {'drone': i + 1, 'team_size': n}
        start = {'start_x_m': starts[i][0], 'start_y_m': starts[i][1],
                 'start_energy': energies[i], 'seed': seed}
        if backend == 'sim':
            nodes.append(NodeSpec('px4_bridge', 'sim_vehicle', 'px4_bridge.sim_vehicle',
                                  'vehicle', ns, {**drone, **start}))
        elif backend == 'px4':
            px4 = scenario.px4
            ox, oy = px4.origin_of(starts[i])
            nodes.append(NodeSpec('px4_bridge', 'bridge_node', 'px4_bridge.bridge_node',
                                  'bridge', ns, {**drone, 'port': px4.base_port + i,
                                                 'bind_host': px4.bind_host,
                                                 'target_system': px4.system_id_base + i,
                                                 'origin_x_m': ox, 'origin_y_m': oy,
                                                 'world': True, 'tank': px4.tank,
                                                 'offboard_loss_timeout_s':
                                                     px4.offboard_loss_timeout_s}))
        else:
            autopilot, bridge = port_base + 2 * i, port_base + 2 * i + 1
            nodes.append(NodeSpec('px4_bridge', 'px4_sim_node', 'px4_bridge.px4_sim_node',
                                  'px4', ns, {**drone, **start, 'port': autopilot,
                                              'client_port': bridge}))
            nodes.append(NodeSpec('px4_bridge', 'bridge_node', 'px4_bridge.bridge_node',
                                  'bridge', ns, {**drone, 'port': bridge,
                                                 'bind_host': '127.0.0.1',
                                                 'peer_host': '127.0.0.1',
                                                 'peer_port': autopilot,
                                                 'offboard_loss_timeout_s':
                                                     scenario.px4.offboard_loss_timeout_s}))
        if controller == 'decentralized':
            nodes.append(NodeSpec('uav_density_controller', 'controller_node',
                                  'uav_density_controller.controller_node', 'controller', ns,
                                  {**drone, **({'state_dir': str(Path(state_dir).resolve())}
                                               if state_dir else {})}))
        nodes.append(NodeSpec('charger_planner', 'planner_node', 'charger_planner.planner_node',
                              'charger_planner', ns,
                              {**drone, 'seed': seed,
                               'centralized': controller == 'centralized'}))
    if controller == 'centralized':
        nodes.append(NodeSpec('uav_density_controller', 'team_controller_node',
                              'uav_density_controller.team_controller_node', 'team_controller',
                              '', {'team_size': n}))
    duration = float(duration_s or scenario.run.duration_s)
    if ground_station is not None:
        nodes.append(NodeSpec('ground_station', 'ground_station', 'ground_station.node',
                              'ground_station', '', ground_station.parameters(n, duration),
                              nice=GROUND_STATION_NICE))
    nodes.append(NodeSpec('firefleet', 'mission_monitor', 'firefleet.mission_monitor',
                          'mission_monitor', '',
                          {'team_size': n, 'controller': controller,
                           'duration_s': duration, 'summary_path': summary_path,
                           'ground_station': ground_station is not None}))
    if executor is not None:
        nodes = [dataclasses.replace(node, parameters={**node.parameters, 'executor': executor})
                 for node in nodes]
    return with_realtime(nodes, realtime_priority)


def with_realtime(nodes: list[NodeSpec], priority: int) -> list[NodeSpec]:
    """``nodes`` with ``realtime_priority`` set on those of the ``CONTROL_PATH`` (none for
    0)."""
    check_priority(priority)
    if not priority:
        return list(nodes)
    return [dataclasses.replace(node, parameters={**node.parameters,
                                                  'realtime_priority': priority})
            if node.executable in CONTROL_PATH else node for node in nodes]


def with_landing_reserve(scenario: Scenario) -> Scenario:
    """The scenario for the MAVLink backend: with the energy the PX4-like autopilot's descent
    onto the pad costs (E_land = c_2 × transit altitude / AUTO.LAND speed), unless the
    scenario sets its own ``energy.landing_reserve``. The built-in vehicle docks where it
    arrives; PX4 lands at its landing speed, and without the reserve every drone dipped below
    E_min on the way down (docs/reliability.md)."""
    from px4_bridge.px4_sim import Px4SimParams
    from uav_density_controller.layers import TRANSIT_ALTITUDE_M

    energy = scenario.energy
    if energy.landing_reserve > 0.0:
        return scenario
    reserve = energy.hover_cost * TRANSIT_ALTITUDE_M / Px4SimParams().land_speed_mps
    return dataclasses.replace(scenario, energy=dataclasses.replace(
        energy, landing_reserve=round(reserve, 6)))


# A drone of the MAVLink backends waiting on the ground takes off through the bridge's start
# sequence (1.2 s of setpoints before OFFBOARD, then the mode and arming, about 2 s), while
# the paper's front (~0.12 m/s) advances some 0.25 m past where the planner refuses its start
# (~0.3 m from A): it waits only this far from A [m]. The built-in vehicles take off at once.
PX4_WAIT_CLEARANCE_M = 0.5


def with_wait_clearance(scenario: Scenario) -> Scenario:
    """The scenario for the MAVLink backends: ``energy.wait_clearance_m`` at least
    ``PX4_WAIT_CLEARANCE_M`` (docs/controller.md, Waiting on the ground)."""
    energy = scenario.energy
    if energy.wait_clearance_m >= PX4_WAIT_CLEARANCE_M:
        return scenario
    return dataclasses.replace(scenario, energy=dataclasses.replace(
        energy, wait_clearance_m=PX4_WAIT_CLEARANCE_M))


def backend_scenario(scenario: Scenario, backend: str) -> Scenario:
    """The scenario as the nodes of a ``backend`` mission read it: vehicles that land on
    the pad (mavlink, px4) get their descent budgeted (``with_landing_reserve``) and wait on
    the ground only where they have time to take off (``with_wait_clearance``)."""
    if backend not in ('mavlink', 'px4'):
        return scenario
    return with_wait_clearance(with_landing_reserve(scenario))


def parameters_document(scenario: Scenario) -> dict[str, Any]:
    """The scenario as a ROS parameter file for every node (``/**``).

    Empty lists are left out: ROS parameter files cannot type them, and an empty list is
    every such parameter's default. A relative wind-field file is made absolute.
    """
    doc = scenario.to_document()
    params = doc['/**']['ros__parameters']
    wind = params['fire'].get('wind_field_file')
    if wind and not Path(wind).is_absolute() and scenario.source:
        # Relative to the scenario file, as the batch simulator reads it.
        params['fire']['wind_field_file'] = str((Path(scenario.source).parent / wind).resolve())
    for section in params.values():
        for key in [k for k, v in section.items() if isinstance(v, list) and not v]:
            del section[key]
    return doc


def write_params_file(scenario: Scenario, path: Path) -> Path:
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text('# Written by firefleet mission: the resolved scenario, for every node.\n'
                    + yaml.safe_dump(parameters_document(scenario), sort_keys=False))
    return path
