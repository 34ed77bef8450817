"""What every node of the stack shares: scenario parameters from ROS, and the executable's main.

Nodes are created with ``automatically_declare_parameters_from_overrides``: the scenario YAML
given with ``--params-file`` (nested sections become dotted names, ``fire.diffusivity_m2ps``)
declares itself, and each node builds the validated sections it needs with the same
dataclasses the batch simulator uses. A bad value stops the node at start-up with the
parameter's name (exit status 2), never mid-mission.
"""

from __future__ import annotations

import argparse
import array
import sys
from typing import Any, Callable, Mapping

import rclpy
from rclpy.executors import (ExternalShutdownException, MultiThreadedExecutor,
                             SingleThreadedExecutor)
from rclpy.event_handler import PublisherEventCallbacks, SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.parameter import Parameter

from fire_env.params import ParameterError, section_from_mapping

# Executors a node may spin (parameter ``executor``): 'multi' runs the control callback
# group beside the message callbacks; 'single' costs less per message (docs/ros.md).
EXECUTORS = ('multi', 'single')
# Node keyword arguments: every override is a parameter, so scenario files need no schema.
NODE_OPTIONS = {'automatically_declare_parameters_from_overrides': True,
                'allow_undeclared_parameters': True}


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

    def create_publisher(self, *args, **kwargs):
        kwargs.setdefault('event_callbacks', PublisherEventCallbacks(use_default_callbacks=False))
        return super().create_publisher(*args, **kwargs)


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


def parameter_list(flat: Mapping[str, Any]) -> list[Parameter]:
    """rclpy parameters from a flat {dotted name: value} mapping (in-process nodes, tests)."""
    return [Parameter(name, value=_plain(value)) for name, value in flat.items()
            if not (isinstance(value, (list, tuple)) and len(value) == 0)]


def run_node(make_node: Callable[[], Node], description: str,
             argv: list[str] | None = None, threads: int = 2) -> int:
    """Main of an executable: ``--help``, start-up checks, spin until SIGINT/SIGTERM.

    ``threads`` > 1 makes a multi-threaded executor the node's default, so that its control
    callbacks (their own callback group) need not wait behind its message callbacks; the
    parameter ``executor`` (multi | single) overrides it.
    """
    argv = list(sys.argv if argv is None else argv)
    prog = argv[0].rsplit('/', 1)[-1] if argv else 'node'
    parser = argparse.ArgumentParser(
        prog=prog, description=description,
        epilog='ROS arguments follow --ros-args, e.g. --ros-args -r __ns:=/uav1 '
               '--params-file scenario.yaml -p drone:=1')
    parser.parse_args(rclpy.utilities.remove_ros_args(argv)[1:])
    rclpy.init(args=argv)
    node = None
    try:
        node = make_node()
        kind = read_param(node, 'executor', 'multi' if threads > 1 else 'single', str,
                          lambda v: v in EXECUTORS, ' or '.join(EXECUTORS))
    except ParameterError as exc:
        print(f'{prog}: error: {exc}', file=sys.stderr)
        if node is not None:
            node.destroy_node()
        rclpy.try_shutdown()
        return 2
    executor = (MultiThreadedExecutor(max(threads, 2)) if kind == 'multi'
                else SingleThreadedExecutor())
    executor.add_node(node)
    try:
        executor.spin()
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        close = getattr(node, 'close', None)
        if close is not None:
            close()
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        rclpy.try_shutdown()
    return 0
