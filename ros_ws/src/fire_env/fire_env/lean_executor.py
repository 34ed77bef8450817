"""A single-threaded executor that pays for one wait per wake-up, not for rclpy's machinery.

Why: rclpy's ``SingleThreadedExecutor`` rebuilds its wait set in Python at every wait (lists
of every entity through filters, an ``ExitStack`` of their handles), wraps each callback in a
``Task``, and triggers its own guard condition twice per callback, so every callback costs a
second, empty wait. A noop node with a 20 Hz timer took 0.6–0.8 ms of CPU per tick under it
and 0.13 ms with a plain wait loop on this machine; a mission's 31 nodes wake 12–50 times a
second each (docs/ros.md, docs/benchmarks.md).

``LeanExecutor`` waits on the same rcl wait set for the same entities (subscriptions, raw
ones included, timers, services, waitables such as QoS-event handlers, the nodes' guard
conditions, its own guard and the SIGINT guard), then runs every callback that is ready, in
the calling thread, one after another: timers, subscriptions, guard conditions, services,
waitables, node by node, as rclpy orders them. It keeps rclpy's contract where this stack
relies on it: ``shutdown()`` wakes it and waits for the callback in progress, a callback's
exception propagates out of ``spin``, a context shut down (SIGINT) raises
``ExternalShutdownException``, entities created or destroyed while it spins are seen at the
next wait. A coroutine callback is run to its end if it never suspends (a waitable's
``execute`` is one); one that awaits, and a client (whose answers are futures), are refused
by name when they would be run, not run differently: no node of this stack has either.
Callback groups do not change anything in one thread, and are not consulted.

It is written against rclpy 7.1 (ROS 2 Jazzy): it uses the executor's own guard conditions
and work tracker and rclpy's ``WaitSet`` binding, as rclpy's executors do; on another rclpy,
``executor:=single`` (rclpy's own executor) is the way back (tests/test_lean_executor.py).
"""

from __future__ import annotations

import inspect
from typing import Any, Callable, Optional, Union

from rclpy.executors import Executor, ExternalShutdownException, TimeoutObject
from rclpy.exceptions import InvalidHandle
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.waitable import NumberOfEntities


class UnsupportedEntity(TypeError):
    """An entity this executor does not run (a client, a coroutine callback that awaits)."""


def _timeout_ns(timeout_sec: Optional[Union[float, TimeoutObject]]) -> int:
    if isinstance(timeout_sec, TimeoutObject):
        timeout_sec = timeout_sec.timeout
    if timeout_sec is None or timeout_sec < 0:
        return -1
    return int(timeout_sec * 1e9)


def _run(result: Any, what: str) -> Any:
    """A callback's result; a coroutine's, run here to its end if it never suspends."""
    if not inspect.iscoroutine(result):
        return result
    try:
        result.send(None)
    except StopIteration as done:
        return done.value
    result.close()
    raise UnsupportedEntity(f'{what}: a coroutine callback that awaits; LeanExecutor runs '
                            f'callbacks to their end')


class LeanExecutor(Executor):
    """Runs callbacks in the thread that calls ``spin``; each wake-up runs every ready one."""

    def spin_once(self, timeout_sec: Optional[float] = None) -> None:
        self._spin_once_impl(timeout_sec)

    def spin_once_until_future_complete(self, future, timeout_sec=None) -> None:
        future.add_done_callback(lambda _: self.wake())
        self._spin_once_impl(timeout_sec, future.done)

    def _spin_once_impl(self, timeout_sec: Optional[Union[float, TimeoutObject]] = None,
                        wait_condition: Callable[[], bool] = lambda: False) -> None:
        if self._is_shutdown or wait_condition():
            return
        nodes = self.get_nodes()
        subscriptions, timers, services, guards, waitables = [], [], [], [], []
        for node in nodes:
            # A node's entity lists are generators (rclpy): looked into, not tested for truth.
            if next(iter(node.clients), None) is not None:
                raise UnsupportedEntity(f'{node.get_name()}: a client; LeanExecutor waits on '
                                        f'subscriptions, timers, services, waitables and '
                                        f'guard conditions only')
            subscriptions += node.subscriptions
            timers += node.timers
            services += node.services
            guards += node.guards
            waitables += node.waitables
        # Every handle is held for the wait and the takes after it, so that no entity is
        # destroyed under them (rclpy defers a destruction until its handle is released).
        held = []
        try:
            kept = {}
            for name, entities in (('subscription', subscriptions), ('timer', timers),
                                   ('service', services), ('guard', guards)):
                kept[name] = []
                for entity in entities:
                    try:
                        entity.handle.__enter__()
                    except InvalidHandle:          # destroyed since it was listed
                        continue
                    held.append(entity.handle)
                    kept[name].append(entity)
            count = NumberOfEntities(len(kept['subscription']), len(kept['guard']) + 2,
                                     len(kept['timer']), 0, len(kept['service']))
            kept['waitable'] = []
            for waitable in waitables:
                try:
                    waitable.__enter__()
                except InvalidHandle:
                    continue
                held.append(waitable)
                kept['waitable'].append(waitable)
                count += waitable.get_num_entities()
            own_guards = [self._guard, self._sigint_gc]
            for guard in own_guards:
                try:
                    guard.handle.__enter__()
                except (AttributeError, InvalidHandle):   # shut down from another thread
                    return                                 # since the check above
                held.append(guard.handle)
            self._context.handle.__enter__()
            held.append(self._context.handle)
            wait_set = _rclpy.WaitSet(count.num_subscriptions, count.num_guard_conditions,
                                      count.num_timers, count.num_clients, count.num_services,
                                      count.num_events, self._context.handle)
            wait_set.clear_entities()
            for sub in kept['subscription']:
                wait_set.add_subscription(sub.handle)
            for srv in kept['service']:
                wait_set.add_service(srv.handle)
            for tmr in kept['timer']:
                wait_set.add_timer(tmr.handle)
            for guard in kept['guard'] + own_guards:
                wait_set.add_guard_condition(guard.handle)
            for waitable in kept['waitable']:
                waitable.add_to_wait_set(wait_set)
            wait_set.wait(_timeout_ns(timeout_sec))
            if self._is_shutdown:
                return
            if not self._context.ok():
                raise ExternalShutdownException()
            ready = {kind: set(wait_set.get_ready_entities(kind))
                     for kind in ('subscription', 'timer', 'service', 'guard_condition')}
            # A waitable reads its readiness from the wait set, before the set is released.
            ready_waitables = [w for w in kept['waitable'] if w.is_ready(wait_set)]
            with self._work_tracker:
                self._run_ready(kept, ready)
                for waitable in ready_waitables:
                    _run(waitable.execute(waitable.take_data()), 'a waitable')
        finally:
            for entity in reversed(held):
                entity.__exit__(None, None, None)

    def _run_ready(self, kept: dict[str, list], ready: dict[str, set]) -> None:
        for tmr in kept['timer']:
            # is_timer_ready: rcl reports a cancelled timer as ready (as rclpy works around).
            if tmr.handle.pointer in ready['timer'] and tmr.handle.is_timer_ready():
                tmr.handle.call_timer()
                _run(tmr.callback(), 'a timer')
        for sub in kept['subscription']:
            if sub.handle.pointer in ready['subscription']:
                taken = sub.handle.take_message(sub.msg_type, sub.raw)
                if taken is None:
                    continue
                args = (taken[0],) if sub._callback_type is \
                    Subscription.CallbackType.MessageOnly else taken
                _run(sub.callback(*args), f'subscription {sub.topic_name}')
        for guard in kept['guard']:
            if guard.handle.pointer in ready['guard_condition'] and guard.callback:
                _run(guard.callback(), 'a guard condition')
        for srv in kept['service']:
            if srv.handle.pointer in ready['service']:
                request, header = srv.handle.service_take_request(srv.srv_type.Request)
                if header is None:
                    continue
                response = _run(srv.callback(request, srv.srv_type.Response()),
                                f'service {srv.srv_name}')
                srv.send_response(response, header)
