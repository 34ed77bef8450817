"""The lean executor runs what rclpy's single-threaded executor runs, and stops as it does."""

import os
import threading
import time

import pytest
import rclpy
from rcl_interfaces.srv import GetParameters
from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
from std_msgs.msg import Float32

from fire_env.lean_executor import LeanExecutor, UnsupportedEntity
from fire_env.ros_node import FleetNode

DOMAIN = 192


@pytest.fixture
def context():
    os.environ['ROS_AUTOMATIC_DISCOVERY_RANGE'] = 'LOCALHOST'
    context = rclpy.Context()
    rclpy.init(context=context, domain_id=DOMAIN)
    yield context
    rclpy.try_shutdown(context=context)


@pytest.fixture
def spun(context):
    """A node spun by a LeanExecutor, both torn down afterwards."""
    node = FleetNode('lean', context=context)
    executor = LeanExecutor(context=context)
    executor.add_node(node)
    yield node, executor
    executor.shutdown()
    node.destroy_node()


def _spin_until(executor, done, seconds=5.0):
    deadline = time.monotonic() + seconds
    while not done() and time.monotonic() < deadline:
        executor.spin_once(timeout_sec=0.1)
    return done()


def test_timers_subscriptions_raw_or_typed_and_services_run(context):
    node = FleetNode('lean', context=context)
    node.declare_parameter('answer', 42)
    peer = FleetNode('peer', context=context)
    executor = LeanExecutor(context=context)
    executor.add_node(node)
    got, raw, ticks = [], [], []
    node.create_subscription(Float32, 'level', lambda m: got.append(m.data), 10)
    node.create_subscription(Float32, 'level', raw.append, 10, raw=True)
    node.create_timer(0.02, lambda: ticks.append(time.monotonic()))
    pub = peer.create_publisher(Float32, 'level', 10)
    # A client on the peer, spun by rclpy's own executor in a thread, asks the lean node's
    # parameter service (what `ros2 param get` does).
    client = peer.create_client(GetParameters, '/lean/get_parameters')
    other = SingleThreadedExecutor(context=context)
    other.add_node(peer)
    threading.Thread(target=other.spin, daemon=True).start()
    try:
        assert _spin_until(executor, lambda: pub.get_subscription_count() == 2)
        for value in (0.25, 0.5):
            pub.publish(Float32(data=value))
        assert _spin_until(executor, lambda: len(got) == 2 and len(raw) == 2)
        assert got == [0.25, 0.5]
        assert all(isinstance(r, bytes) and len(r) == 8 for r in raw)     # CDR, 4 + 4
        assert client.wait_for_service(timeout_sec=5.0)
        future = client.call_async(GetParameters.Request(names=['answer']))
        assert _spin_until(executor, future.done)
        assert future.result().values[0].integer_value == 42
        assert _spin_until(executor, lambda: len(ticks) >= 3)
        assert min(b - a for a, b in zip(ticks, ticks[1:])) > 0.01      # its period, 20 ms
    finally:
        other.shutdown()
        executor.shutdown()
        peer.destroy_node()
        node.destroy_node()


def test_a_timer_made_while_spinning_runs_and_a_callbacks_error_propagates(spun):
    node, executor = spun
    later = []

    def first():
        made.cancel()
        node.create_timer(0.01, lambda: later.append(1))

    made = node.create_timer(0.01, first)
    assert _spin_until(executor, lambda: len(later) >= 2)
    node.create_timer(0.01, lambda: 1 / 0)
    with pytest.raises(ZeroDivisionError):
        _spin_until(executor, lambda: False, seconds=1.0)


def test_shutdown_from_another_thread_and_a_context_shut_down_end_spin(context):
    node = FleetNode('lean', context=context)
    executor = LeanExecutor(context=context)
    executor.add_node(node)
    threading.Timer(0.3, executor.shutdown).start()
    started = time.monotonic()
    executor.spin()                                   # nothing to run: waits forever unless
    assert time.monotonic() - started < 3.0           # shutdown wakes it
    executor = LeanExecutor(context=context)
    executor.add_node(node)
    threading.Timer(0.3, lambda: rclpy.shutdown(context=context)).start()
    with pytest.raises(ExternalShutdownException):   # as SIGINT does
        executor.spin()
    node.destroy_node()


def test_a_coroutine_that_never_waits_runs_and_what_it_does_not_run_is_refused(spun):
    node, executor = spun
    ran = []

    async def at_once():
        ran.append(1)

    async def waits():
        await rclpy.task.Future()

    timer = node.create_timer(0.01, at_once)
    assert _spin_until(executor, lambda: ran)
    node.destroy_timer(timer)
    node.create_timer(0.01, waits)
    with pytest.raises(UnsupportedEntity, match='a timer: a coroutine callback that awaits'):
        _spin_until(executor, lambda: False, seconds=1.0)
    node.create_client(GetParameters, 'somewhere')
    with pytest.raises(UnsupportedEntity, match='lean: a client'):
        executor.spin_once(timeout_sec=0.1)


def test_a_plain_nodes_event_handlers_are_waited_on(context):
    """rclpy's Node gives each publisher QoS-event handlers (waitables); FleetNode does not.
    A subscription offered an incompatible QoS hears of it through its handler."""
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy
    from rclpy.event_handler import SubscriptionEventCallbacks
    node = Node('plain', context=context)
    executor = LeanExecutor(context=context)
    executor.add_node(node)
    heard = []
    node.create_subscription(
        Float32, 'level', lambda m: None,
        QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE),
        event_callbacks=SubscriptionEventCallbacks(incompatible_qos=heard.append))
    node.create_publisher(Float32, 'level',
                          QoSProfile(depth=1, reliability=ReliabilityPolicy.BEST_EFFORT))
    try:
        assert _spin_until(executor, lambda: heard)
    finally:
        executor.shutdown()
        node.destroy_node()
