"""`firefleet bench mission`'s tap: a process of its own that counts what it hears and ends
without a DDS teardown (the launcher's process never destroys a DataWriter)."""

import multiprocessing
import time

import rclpy
from geometry_msgs.msg import PoseStamped
from rclpy.context import Context
from std_msgs.msg import Header

from fire_env import messages as msg
from firefleet.bench_mission import _run_tap, format_mission_table

DOMAIN_ID = 180


def test_the_tap_counts_drone_and_world_messages_from_the_start_and_sends_them_back():
    spawn = multiprocessing.get_context('spawn')
    stop = spawn.Event()
    results, sender = spawn.Pipe(duplex=False)
    tap = spawn.Process(target=_run_tap, args=(DOMAIN_ID, stop, sender), daemon=True)
    tap.start()
    context = Context()
    rclpy.init(context=context, domain_id=DOMAIN_ID)
    try:
        assert results.poll(60) and results.recv() == 'ready'
        node = rclpy.create_node('feeder', context=context)
        pose = node.create_publisher(PoseStamped, '/uav1/pose', msg.STREAM_QOS)
        start = node.create_publisher(Header, '/mission/start', msg.LATCHED_QOS)
        deadline = time.monotonic() + 20
        while pose.get_subscription_count() == 0 or start.get_subscription_count() == 0:
            assert time.monotonic() < deadline, 'the tap never subscribed'
            time.sleep(0.05)
        pose.publish(msg.pose_message(0.0, 1.0, 2.0, 2.0))     # before the start: not counted
        time.sleep(0.3)
        start.publish(msg.header(0.0))
        time.sleep(0.5)
        for k in range(5):
            pose.publish(msg.pose_message(0.05 * k, 1.0, 2.0, 2.0))
            time.sleep(0.02)
        time.sleep(0.5)
        stop.set()
        assert results.poll(10)
        tapped_bytes, tapped_count = results.recv()
        tap.join(10)
        assert tap.exitcode == 0            # it ended by itself, without a teardown to hang
        assert tapped_count == {'pose': 5}
        assert tapped_bytes['pose'] > 5 * 8            # serialized messages, header included
        node.destroy_node()
    finally:
        if tap.is_alive():
            tap.kill()
        rclpy.try_shutdown(context=context)


def test_the_table_prints_the_steps_tail_beside_the_latencys():
    """Where a command's p95 goes: the step's own p95 is printed under the latency's, and
    the scheduling that the control path got."""
    result = {'drones': 10, 'controller': 'decentralized', 'duration_s': 20.0,
              'scenario': 'paper', 'mission_wall_s': 20.3, 'cores': 2, 'executor': 'lean',
              'recording': False, 'controller_rate_hz': [19.9, 20.0, 20.1],
              'target_rate_hz': 20.0, 'latency_ms_p50': 6.3, 'latency_ms_p95': 15.68,
              'controller_ms_median': 2.76, 'controller_ms_p95': 9.38,
              'cpu_share_total': 1.49,
              'cpu_share_by_node': {'controller': {'nodes': 10, 'median': 0.087, 'max': 0.092,
                                                   'total': 0.87}},
              'dds_bytes_per_s_total': 1.4e6, 'dds_messages_published_per_s': 2015.0,
              'dds_bytes_per_s': {'thermal': 7.7e5, 'pose': 1.6e4},
              'realtime': {'priority': 10, 'nodes': 20, 'granted': 19,
                           'refused': ['uav3_vehicle']}}
    lines = format_mission_table(result).splitlines()
    assert ('  real-time              SCHED_FIFO 10 for 19 of 20 control-path nodes (refused '
            'by this machine: see the logs of uav3_vehicle)') in lines
    off = format_mission_table({**result, 'realtime': {'priority': 0, 'nodes': 0,
                                                       'granted': 0, 'refused': []}})
    assert '  real-time              off: every node under the normal scheduler' in off
    assert '  controller rate [Hz]   min 19.9  median 20.0  max 20.1  (target 20)' in lines
    assert '  pose -> command [ms]   p50 6.30  p95 15.68' in lines
    assert '  controller step [ms]   median 2.76  p95 9.38' in lines
    assert lines.index('    thermal                770.00') < lines.index(
        '    pose                    16.00')
