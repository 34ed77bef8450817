"""What every node of the stack shares: scenario parameters, FleetNode, aligned ticks, its main.

Nodes are created with ``automatically_declare_parameters_from_overrides``: the scenario YAML
given with ``--params-file`` (nested sections become dotted names, ``fire.diffusivity_m2ps``)
declares itself, and each node builds the validated sections it needs with the same
dataclasses the batch simulator uses. A bad value stops the node at start-up with the
parameter's name (exit status 2), never mid-mission.
"""

from __future__ import annotations

import argparse
import array
import contextlib
import ctypes
import faulthandler
import os
import signal
import sys
import threading
import time
from typing import Any, Callable, Mapping

import rclpy
from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                             SingleThreadedExecutor)
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter

from fire_env import realtime
from fire_env.lean_executor import LeanExecutor
from fire_env.params import ParameterError, section_from_mapping

# Executors a node may spin (parameter ``executor``, docs/ros.md), the default first:
# ``fire_env.lean_executor`` (one wait per wake-up), rclpy's SingleThreadedExecutor and its
# MultiThreadedExecutor. rclpy's experimental EventsExecutor is not offered: in one 10-drone
# mission here a controller under it never ran a callback, and its spin() ignores SIGINT.
EXECUTORS = ('lean', 'single', 'multi')
# A world tick advances at most this many periods (AlignedTimer.step_length).
MAX_STEPS_PER_TICK = 4
# Node keyword arguments: every override is a parameter, so scenario files need no schema.
NODE_OPTIONS = {'automatically_declare_parameters_from_overrides': True,
                'allow_undeclared_parameters': True}
# Set (to 1) by a launcher whose nodes must not outlive it (firefleet mission).
DIE_WITH_PARENT = 'FIREFLEET_DIE_WITH_PARENT'
_PR_SET_PDEATHSIG = 1


class FleetNode(Node):
    """A node whose subscriptions and publishers carry no QoS-event handlers.

    rclpy gives every subscription and publisher default event handlers (incompatible QoS,
    type); each one is added to the executor's wait set on every wake-up, which profiling
    showed to be the largest cost of a node that takes a few hundred messages a second.
    Every QoS in this stack is fixed in ``messages``, so the handlers have nothing to report.
    """

    def create_subscription(self, *args, **kwargs):
        kwargs.setdefault('event_callbacks',
                          SubscriptionEventCallbacks(use_default_callbacks=False))
        return super().create_subscription(*args, **kwargs)

    def __init__(self, *args, **kwargs) -> None:
        super().__init__(*args, **kwargs)
        self._companions: list[FleetNode] = []

    def now_s(self) -> float:
        """The node's clock [s]."""
        return self.get_clock().now().nanoseconds * 1e-9

    def companion(self, suffix: str) -> 'FleetNode':
        """A node in this one's namespace and context that no executor spins
        (``fire_env.ros_inputs`` takes its subscriptions' messages);
        destroyed with this node."""
        other = FleetNode(f'{self.get_name()}_{suffix}', namespace=self.get_namespace(),
                          context=self.context, start_parameter_services=False,
                          enable_rosout=False)
        self._companions.append(other)
        return other

    def destroy_node(self) -> None:
        while self._companions:
            self._companions.pop().destroy_node()
        super().destroy_node()

    def create_publisher(self, *args, **kwargs):
        kwargs.setdefault('event_callbacks', PublisherEventCallbacks(use_default_callbacks=False))
        return super().create_publisher(*args, **kwargs)


class AlignedTimer:
    """A periodic timer whose ticks fall on whole multiples of the period of the ROS clock,
    plus ``phase_s``: the world's nodes tick on a schedule known in advance, the same in
    every run, whenever each process started.

    The fire ticks at phase 0 and each simulated vehicle at a phase of its own, spread over
    the period (``vehicle_phase_s``), as the autopilots of a real team run on clocks of
    their own. All on the same instants, every drone's pose came at once and so every
    controller woke at once: on a shared machine the last of them waited for the others'
    steps (docs/benchmarks.md: the pose-to-command latency, vehicles aligned and spread).
    """

    def __init__(self, node: Node, period_s: float, callback: Callable[[], None],
                 callback_group=None, phase_s: float = 0.0) -> None:
        if not 0.0 <= phase_s < period_s:
            raise ValueError(f'phase_s ({phase_s:g}) must be in [0, period_s = {period_s:g})')
        self.node, self.period_s, self.phase_s, self.callback = node, period_s, phase_s, callback
        self.group = callback_group
        self.timer = None
        self._last_step_s: float | None = None
        delay_s = delay_to_tick_s(node.get_clock().now().nanoseconds, period_s, phase_s)
        self._first = node.create_timer(max(delay_s, 1e-4), self._start,
                                        callback_group=callback_group)

    def step_length(self, now_s: float) -> float:
        """Simulated time to advance at this tick: the time since the last call (one period
        the first time), at most ``MAX_STEPS_PER_TICK`` periods, so that a stalled process
        never makes its world jump."""
        last, self._last_step_s = self._last_step_s, now_s
        if last is None:
            return self.period_s
        return min(max(now_s - last, 0.0), MAX_STEPS_PER_TICK * self.period_s)

    def _start(self) -> None:
        self._first.cancel()
        if self.timer is None:
            self.timer = self.node.create_timer(self.period_s, self.callback,
                                                callback_group=self.group)
            self.callback()


def delay_to_tick_s(now_ns: int, period_s: float, phase_s: float) -> float:
    """Seconds from ``now_ns`` (ROS clock) to the next instant k · period + phase (0 if now
    is one)."""
    period_ns, phase_ns = int(round(period_s * 1e9)), int(round(phase_s * 1e9))
    return ((phase_ns - now_ns) % period_ns) / 1e9


def vehicle_phase_s(drone: int, team_size: int, period_s: float) -> float:
    """Drone ``drone``'s (1-based) tick phase: the team and the fire (phase 0) spread evenly
    over one period."""
    return drone / (team_size + 1) * period_s


def _plain(value: Any) -> Any:
    if isinstance(value, (array.array, list, tuple)):
        return list(value)
    return value


def read_sections(node: Node, sections: Mapping[str, type]) -> dict[str, Any]:
    """The validated dataclass of each scenario section, from the node's parameters."""
    built = {}
    for name, cls in sections.items():
        raw = node.get_parameters_by_prefix(name)
        built[name] = section_from_mapping(cls, name,
                                           {key: _plain(p.value) for key, p in raw.items()})
    return built


def read_param(node: Node, name: str, default: Any, kind: type,
               check: Callable[[Any], bool] = lambda v: True, need: str = '') -> Any:
    """A node parameter (not a scenario one): its value, or ``default`` when not given."""
    if not node.has_parameter(name):
        node.declare_parameter(name, default)
    value = _plain(node.get_parameter(name).value)
    if value is None:
        value = default
    if kind is float and isinstance(value, int) and not isinstance(value, bool):
        value = float(value)
    if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)) \
            or not check(value):
        raise ParameterError(f'{name} must be {need or kind.__name__}, got {value!r}')
    return value


def read_drone(node: Node) -> int:
    """``drone``: the drone's number, 1-based, as in its namespace uavI."""
    return read_param(node, 'drone', 1, int, lambda v: v >= 1, 'an int >= 1')


def read_team_size(node: Node, default: int = 1, drone: int | None = None) -> int:
    """``team_size``: how many drones fly (uav1 … uavN); with ``drone``, a team that has no
    drone of that number is refused."""
    size = read_param(node, 'team_size', default, int, lambda v: v >= 1, 'an int >= 1')
    if drone is not None and drone > size:
        raise ParameterError(f'drone ({drone}) must not exceed team_size ({size})')
    return size


def team_entry(node: Node, drone: int, name: str, default: float) -> float:
    """Drone ``drone``'s entry of the scenario's ``team.<name>`` list, if it lists one."""
    if not node.has_parameter(f'team.{name}'):
        return default
    values = node.get_parameter(f'team.{name}').value
    try:
        values = list(values or [])
        return float(values[drone - 1]) if len(values) >= drone else default
    except (TypeError, ValueError):
        raise ParameterError(f'team.{name} must be a list of numbers, got {values!r}') \
            from None


def start_signal(node: Node, message) -> bool:
    """Whether a ``/mission/start`` message is a start signal (frame ``map``, finite
    stamp); one that is not is logged and ignored."""
    from fire_env import messages
    try:
        messages.start_stamp(message)
    except messages.MessageError as exc:
        node.get_logger().warning(f'/mission/start: ignored: {exc}',
                                  throttle_duration_sec=5.0)
        return False
    return True


def read_seed(node: Node, default: int) -> int:
    """``seed``: the node's random numbers (default: the scenario's run.seed)."""
    return read_param(node, 'seed', default, int, lambda v: v >= 0, 'an int >= 0')


def parameter_list(flat: Mapping[str, Any]) -> list[Parameter]:
    """rclpy parameters from a flat {dotted name: value} mapping (in-process nodes, tests)."""
    return [Parameter(name, value=_plain(value)) for name, value in flat.items()
            if not (isinstance(value, (list, tuple)) and len(value) == 0)]


def die_with_parent() -> None:
    """Ask Linux for SIGTERM when the parent process dies, however it dies (even SIGKILL):
    the node then stops as on Ctrl-C and closes its records."""
    parent = os.getppid()
    with contextlib.suppress(OSError, AttributeError):
        ctypes.CDLL(None, use_errno=True).prctl(_PR_SET_PDEATHSIG, int(signal.SIGTERM))
    if os.getppid() != parent:              # it died before the request took effect
        os.kill(os.getpid(), signal.SIGTERM)
    # A backstop: a node whose clean stop hangs after SIGTERM (one controller was seen
    # spinning on after its launcher was SIGKILLed) exits ORPHAN_GRACE_S after its parent.
    threading.Thread(target=_exit_when_orphaned, args=(parent,), daemon=True,
                     name='orphan-watch').start()


# Seconds an orphaned node gets to stop cleanly (SIGTERM) before it exits regardless.
ORPHAN_GRACE_S = 10.0


def _exit_when_orphaned(parent: int) -> None:
    while os.getppid() == parent:
        time.sleep(0.5)
    time.sleep(ORPHAN_GRACE_S)
    os._exit(3)


# A node still closing its records this long after its context shut down (SIGINT, SIGTERM)
# writes every thread's stack to its log; one whose records are closed but whose teardown
# (executor, DDS, interpreter exit) has not ended TEARDOWN_EXIT_S later exits regardless.
STOP_DUMP_S, TEARDOWN_EXIT_S = 2.5, 2.0
# A teardown stuck with the interpreter's lock held (Fast DDS 2.14 deadlocked in deleting a
# DataWriter, under rclpy's destroy call: docs/reliability.md) starves the StopWatch's
# thread; faulthandler's C timer, which needs no lock, ends the process this much later
# (status 1, every thread's stack first).
TEARDOWN_BACKSTOP_S = 1.5
# Written to the node's log (stderr) once its records are closed, just before the DDS
# teardown: a launcher that finds it before a crash knows the crash lost nothing.
RECORDS_CLOSED_LINE = 'stop: records closed; the DDS teardown follows'


class StopWatch:
    """Bounds a node's stop: about once in twenty missions a node was seen not to end within
    the launcher's grace time after SIGINT, so that it was killed (status −9) and the run
    failed without a word on where it hung.

    A daemon thread waits for the context to shut down. A node whose records are not closed
    (``closed()``) ``STOP_DUMP_S`` later dumps every thread's stack to stderr (its log) and
    is left to the launcher: closing may be slow, and killing it would lose data. Once the
    records are closed nothing is left to lose: a teardown that has not ended
    ``TEARDOWN_EXIT_S`` later dumps the stacks and ends the process with status 0. It is
    meant for a node's own process (``run_node``): it stays armed through interpreter exit.
    """

    def __init__(self, context, dump_s: float = STOP_DUMP_S,
                 teardown_s: float = TEARDOWN_EXIT_S, poll_s: float = 0.1) -> None:
        self.context, self.dump_s, self.teardown_s = context, dump_s, teardown_s
        self.poll_s = poll_s
        self.records_closed = threading.Event()
        threading.Thread(target=self._watch, daemon=True, name='stop-watch').start()

    def closed(self) -> None:
        """The node's records are closed: a hang from here on loses nothing."""
        self.records_closed.set()

    def _dump(self, what: str) -> None:
        print(f'stop-watch: {what}; its threads:', file=sys.stderr, flush=True)
        faulthandler.dump_traceback(file=sys.stderr, all_threads=True)

    def _watch(self) -> None:
        while self.context.ok():
            time.sleep(self.poll_s)
        if not self.records_closed.wait(self.dump_s):
            self._dump(f'the node is still closing {self.dump_s:.1f} s after shutdown')
            self.records_closed.wait()
        time.sleep(self.teardown_s)
        self._dump(f'the teardown has not ended {self.teardown_s:.1f} s after the records '
                   'were closed; exiting without it')
        os._exit(0)


@contextlib.contextmanager
def bounded_teardown(limit_s: float = TEARDOWN_EXIT_S + TEARDOWN_BACKSTOP_S):
    """A DDS teardown in a process that is no node's own (a bench's in-process node): if it
    has not ended ``limit_s`` later — Fast DDS's deadlock in deleting a DataWriter holds the
    interpreter's lock, so no Python thread can help — faulthandler's C timer writes every
    thread's stack to stderr and ends the process with status 1, instead of a hang.
    The process's own stderr (``sys.__stderr__``): faulthandler writes to a file
    descriptor, which a captured ``sys.stderr`` (pytest's) need not have."""
    faulthandler.dump_traceback_later(limit_s, exit=True, file=sys.__stderr__)
    try:
        yield
    finally:
        faulthandler.cancel_dump_traceback_later()


# How long a callback's failure waits for a shutdown in progress (see run_node).
SHUTDOWN_RACE_S = 0.5


def shutting_down(context, within_s: float, poll_s: float = 0.01) -> bool:
    """Whether ``context`` is shut down, or shuts down within ``within_s``."""
    deadline = time.monotonic() + within_s
    while context.ok():
        if time.monotonic() >= deadline:
            return False
        time.sleep(poll_s)
    return True


def report_realtime(node: Node, outcome: realtime.Outcome) -> None:
    """Log what ``realtime_priority`` got: a node refused it runs on at normal priority."""
    if outcome.granted:
        node.get_logger().info(f'real-time: SCHED_FIFO priority {outcome.priority} on '
                               f'{outcome.threads} threads')
    else:
        node.get_logger().warning(f'real-time: realtime_priority {outcome.priority} not '
                                  f'granted: {outcome.error}; running at normal priority')


def run_node(make_node: Callable[[], Node], description: str,
             argv: list[str] | None = None) -> int:
    """Main of an executable: ``--help``, start-up checks, spin until SIGINT/SIGTERM.

    The parameter ``executor`` (lean | single | multi) picks the executor; lean by default:
    one thread is enough, as no node dispatches messages to callbacks that could hold up its
    loop (``ros_inputs``), and rclpy's own single-threaded executor costs several times the
    CPU per wake-up (``fire_env.lean_executor``). ``realtime_priority`` P > 0 runs the
    process under SCHED_FIFO at P where the machine permits (``fire_env.realtime``; the
    launcher sets it for the control path's nodes).
    """
    argv = list(sys.argv if argv is None else argv)
    if os.environ.get(DIE_WITH_PARENT) == '1':
        die_with_parent()
    prog = argv[0].rsplit('/', 1)[-1] if argv else 'node'
    parser = argparse.ArgumentParser(
        prog=prog, description=description,
        epilog='ROS arguments follow --ros-args, e.g. --ros-args -r __ns:=/uav1 '
               '--params-file scenario.yaml -p drone:=1')
    parser.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    # The launcher sends SIGTERM only to a node still alive 5 s after its SIGINT (or when it
    # died itself). A bridge node was once killed after both with nothing in its log: the
    # stop-watch thread never ran. faulthandler writes every thread's stack from C, without
    # the interpreter, then hands the signal on to rclpy's handler.
    faulthandler.register(signal.SIGTERM, file=sys.stderr, all_threads=True, chain=True)
    # And a fatal signal (SIGSEGV, SIGABRT, …) writes them too before the process dies: a
    # restarted controller once died of SIGSEGV at its SIGINT with nothing in its log.
    faulthandler.enable(file=sys.stderr, all_threads=True)
    node = None
    try:
        node = make_node()
        kind = read_param(node, 'executor', EXECUTORS[0], str, lambda v: v in EXECUTORS,
                          ' or '.join(EXECUTORS))
        priority = read_param(node, 'realtime_priority', 0, int, realtime.is_priority,
                              realtime.PRIORITY_NEED)
    except ParameterError as exc:
        print(f'{prog}: error: {exc}', file=sys.stderr)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        return 2
    if priority:
        report_realtime(node, realtime.make_realtime(priority))
    executor = {'lean': LeanExecutor, 'single': SingleThreadedExecutor,
                'multi': lambda: MultiThreadedExecutor(2)}[kind]()
    executor.add_node(node)
    watch = StopWatch(node.context)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    except Exception:
        # A callback that was running when SIGINT/SIGTERM shut the context down may fail on
        # handles being torn down: that is the end of the node, not an error of it. The
        # shutdown may still be under way when the failure arrives (a planner's take raised
        # while its context still read ok, and the node exited with status 1), so give it
        # a moment before calling the failure an error.
        if not shutting_down(node.context, SHUTDOWN_RACE_S):
            raise
        print(f'{prog}: a callback failed while shutting down (ignored)', file=sys.stderr)
    finally:
        close = getattr(node, 'close', None)
        if close is not None:
            close()
        watch.closed()
        print(RECORDS_CLOSED_LINE, file=sys.stderr, flush=True)
        faulthandler.dump_traceback_later(TEARDOWN_EXIT_S + TEARDOWN_BACKSTOP_S, exit=True,
                                          file=sys.stderr)
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    # The watch stays armed through the interpreter's exit (atexit handlers, DDS destructors).
    return 0
