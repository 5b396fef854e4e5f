"""`LeanExecutor`: a single-threaded rclpy executor with less Python per wake-up than SingleThreadedExecutor.

rclpy's SingleThreadedExecutor (Jazzy 7.1) rebuilds its wait set through a generator on every wake-up:
callback-group checks, an ExitStack of handle contexts, a new WaitSet, and a Task per ready entity. For
a node woken by every message of a 400 Hz lockstep flight that was most of its CPU (py-spy: 82 % of the
recorder's time in `_wait_for_ready_callbacks`; BENCHMARKS.md, ROS runtime). This executor keeps its
entity lists and one WaitSet until an entity is created or destroyed, adds the handles directly and calls
every ready callback in place.

Supported, as rclpy's executors run them: subscriptions (plain and raw, with or without MessageInfo),
timers, guard conditions, services, waitables (QoS event handlers: their execute() coroutine is run to
completion), tasks of `create_task`, and `spin`, `spin_once` and `spin_until_future_complete`. Not supported: clients and
coroutine callbacks (a callback that returns an awaitable) — a node with a client is refused in add_node
and an awaitable callback raises, so nothing is silently dropped. Callback groups are ignored (one
thread runs everything in order, which is what a MutuallyExclusive group guarantees anyway).
It uses rclpy 7.x internals (the executor's guard conditions and task list, `_rclpy.WaitSet`); setup.py pins
ros-jazzy-rclpy to >=7.1,<8, and test/test_ros_executor.py exercises each kind of entity.
"""

from __future__ import annotations

import inspect
import weakref

from rclpy.exceptions import InvalidHandle
from rclpy.executors import Executor, ExternalShutdownException, ShutdownException, TimeoutObject
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.subscription import Subscription
from rclpy.utilities import timeout_sec_to_nsec


class LeanExecutor(Executor):
    def __init__(self, *, context=None):
        super().__init__(context=context)
        self._woken_by = weakref.WeakSet()  # futures whose completion wakes this executor
        self._entities = None  # _collect()'s result, until wake(), add_node or remove_node

    def spin_once(self, timeout_sec=None) -> None:
        self._spin_once_impl(timeout_sec)

    def spin_once_until_future_complete(self, future, timeout_sec=None) -> None:
        if future not in self._woken_by:  # once per future (SingleThreadedExecutor adds one per call)
            self._woken_by.add(future)
            future.add_done_callback(lambda _: self.wake())
        self._spin_once_impl(timeout_sec, future.done)

    def add_node(self, node) -> bool:
        if list(node.clients):
            raise ValueError(f"LeanExecutor runs no service clients; node {node.get_name()!r} has "
                             f"{len(list(node.clients))} (use rclpy's SingleThreadedExecutor for it)")
        self._entities = None
        return super().add_node(node)

    def remove_node(self, node) -> None:
        self._entities = None
        super().remove_node(node)

    def wake(self) -> None:
        """rclpy's Node calls this whenever it creates or destroys an entity: collect them again."""
        self._entities = None
        super().wake()

    @staticmethod
    def _run(result):
        if inspect.isawaitable(result):
            if inspect.iscoroutine(result):
                result.close()
            raise TypeError("LeanExecutor calls callbacks synchronously; a coroutine callback needs rclpy's "
                            "SingleThreadedExecutor")

    def _spin_once_impl(self, timeout_sec=None, wait_condition=lambda: False):
        try:
            self._wait_and_run(timeout_sec.timeout if isinstance(timeout_sec, TimeoutObject) else timeout_sec,
                               wait_condition)
        except ShutdownException:  # as SingleThreadedExecutor: spin() ends on is_shutdown
            pass

    def _run_tasks(self) -> bool:
        """Run the tasks of create_task (and futures' done callbacks scheduled on this executor); any ran?"""
        with self._tasks_lock:
            tasks = list(self._tasks)
        if not tasks:
            return False
        failed = None
        for task, _, _ in reversed(tasks):
            if not task.executing() and not task.done():
                task()
                if failed is None and task.done() and task.exception() is not None:
                    failed = task.exception()
        with self._tasks_lock:
            self._tasks = [t for t in self._tasks if not (t[0].done() or t[0].cancelled())]
        if failed is not None:
            raise failed
        return True

    def _collect(self):
        """The nodes' entities and a wait set sized for them, kept until wake(), add_node or remove_node (a
        Node wakes its executor on every entity it creates or destroys)."""
        subs, timers, services, waitables = [], [], [], []
        guards = [self._guard, self._sigint_gc]
        for node in self.get_nodes():
            subs.extend(node.subscriptions)
            timers.extend(node.timers)
            services.extend(node.services)
            waitables.extend(node.waitables)
            guards.extend(node.guards)
        n_events = n_subs = n_guards = n_timers = n_clients = n_services = 0
        for w in waitables:
            counts = w.get_num_entities()
            n_subs += counts.num_subscriptions
            n_guards += counts.num_guard_conditions
            n_timers += counts.num_timers
            n_clients += counts.num_clients
            n_services += counts.num_services
            n_events += counts.num_events
        wait_set = _rclpy.WaitSet(len(subs) + n_subs, len(guards) + n_guards, len(timers) + n_timers, n_clients,
                                  len(services) + n_services, n_events, self._context.handle)
        return subs, timers, services, waitables, guards, wait_set

    def _wait_and_run(self, timeout_sec, wait_condition):
        if self._is_shutdown:
            raise ShutdownException()
        if wait_condition() or self._run_tasks():
            return
        if self._entities is None:
            self._entities = self._collect()
        subs, timers, services, waitables, guards, wait_set = self._entities
        wait_set.clear_entities()
        for s in subs:
            wait_set.add_subscription(s.handle)
        for t in timers:
            wait_set.add_timer(t.handle)
        for g in guards:
            wait_set.add_guard_condition(g.handle)
        for s in services:
            wait_set.add_service(s.handle)
        for w in waitables:
            w.add_to_wait_set(wait_set)
        wait_set.wait(timeout_sec_to_nsec(timeout_sec))
        if self._is_shutdown:
            raise ShutdownException()
        if not self._context.ok():
            raise ExternalShutdownException()

        ready_timers = wait_set.get_ready_entities("timer")
        ready_subs = wait_set.get_ready_entities("subscription")
        ready_guards = wait_set.get_ready_entities("guard_condition")
        ready_services = wait_set.get_ready_entities("service")
        ready_waitables = [w for w in waitables if w.is_ready(wait_set)]  # asked before the next wait
        for t in _ready(timers, ready_timers):
            if t.handle.is_timer_ready():
                t.handle.call_timer()
                self._run(t.callback())
        for s in _ready(subs, ready_subs):
            info = s.handle.take_message(s.msg_type, s.raw)
            if info is not None:
                if s._callback_type is Subscription.CallbackType.MessageOnly:
                    self._run(s.callback(info[0]))
                else:
                    self._run(s.callback(*info))
        for g in _ready(guards[2:], ready_guards):
            if g.callback is not None:
                self._run(g.callback())
        for s in _ready(services, ready_services):
            request, header = s.handle.service_take_request(s.srv_type.Request)
            if header is not None:
                response = s.callback(request, s.srv_type.Response())
                self._run(response)
                s.send_response(response, header)
        for w in ready_waitables:
            coroutine = w.execute(w.take_data())
            try:
                coroutine.send(None)
            except StopIteration:
                continue
            coroutine.close()
            raise TypeError(f"LeanExecutor: {type(w).__name__}.execute awaited something; it needs rclpy's "
                            f"SingleThreadedExecutor")


def _ready(entities, ready_pointers):
    """The entities whose handle is among the wait set's ready pointers, checked as they are reached: an
    earlier callback of the same pass may have destroyed one (skipped). Nothing to check when none is ready."""
    if not ready_pointers:
        return
    for e in entities:
        try:
            ready = e.handle.pointer in ready_pointers
        except InvalidHandle:
            continue
        if ready:
            yield e
