"""`tracker`: a thin rclpy Node around tracker.core.TrackerCore (odom + reference -> command).

    tracker --ros-args -p system:=quadrotor            # shipped full-reduction policy
    tracker --ros-args --params-file ros_params/quadrotor.yaml
Topics (relative, so a namespace runs several vehicles): sub `odom`, `reference` (transient local);
pub `cmd_wrench`, `cmd_rotor_thrusts` (quadrotor), `planned_path` (latched), `desired_pose`, and absolute
`/diagnostics` (docs/ros.md). Bad configuration (a missing or
wrongly-typed parameter, a value out of range, an existing `log_bag`, a bad policy) exits with code 2 and
`tracker: error: <what>`; every published command has passed TrackerCore's finite/limit checks.
"""

from __future__ import annotations

import collections
import sys
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from geometry_msgs.msg import PoseStamped, WrenchStamped
from nav_msgs.msg import Odometry
from nav_msgs.msg import Path as PathMsg
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.node import Node
from rclpy.serialization import deserialize_message
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from . import convert, params
from ..bags import messages
from ..interface import STREAM_BEST_EFFORT, TOPICS
from ..tracker.wire import parse_odometry
from .params import StartupError  # noqa: F401  (the one start-up error type)
from .process import Registered, qos_profile

BEST_EFFORT = qos_profile(STREAM_BEST_EFFORT)

from ..tracker.startup import check_tracker_parameters
from ..tracker.startup import check_values as check_parameters  # noqa: F401  (the value checks, by their old name)
from .process import run_nodes
from rclpy.qos import qos_policy_name_from_kind
from .recorder import Recorder
from ..interface import default_topics
from ..config import ConfigError

PARAMETERS = params.TRACKER  # name, default, type, description, read-only (ros/params.py)


def diagnostic_summary(status: dict) -> tuple[str, str]:
    """(level 'OK' / 'WARN' / 'ERROR', message) of the tracker's diagnostics for TrackerCore.status()."""
    failsafe = status["mode"] == "failsafe"
    rejected = sum(int(v) for k, v in status.items() if k.startswith("rejected."))
    notes = []
    if int(status.get("non_finite_outputs", 0)):
        notes.append(f"{status['non_finite_outputs']} non-finite controller outputs replaced by the failsafe")
    if rejected:
        notes.append(f"{rejected} inputs rejected")
    if int(status.get("reference_infeasible", 0)):
        notes.append(f"{status['reference_infeasible']} references beyond the actuator limits (clipped)")
    if int(status.get("time_resets", 0)):
        notes.append(f"{status['time_resets']} odometry time resets")
    level = "ERROR" if failsafe else ("WARN" if notes else "OK")
    return level, "; ".join(["failsafe: odometry stale" if failsafe else status["mode"]] + notes)


class TrackerNode(Registered, Node):
    def __init__(self, **kwargs):
        super().__init__("tracker", **kwargs)
        values = params.declare(self, PARAMETERS)  # StartupError for a wrongly-typed value
        # the one start-up check (tracker/startup.py, ROS-free), also run by closed_loop before it starts any process
        setup = check_tracker_parameters(values)
        p, system, controller, source = setup.values, setup.system, setup.controller, setup.source

        # lazy: imports jax (start-up time of this module)
        from ..tracker.core import RuntimeConfig, TrackerCore

        self.system = system
        try:  # ConfigError: a frame for a system without rotors, or one the profile's rotors cannot be mounted as
            self.core = TrackerCore(system, controller, RuntimeConfig(
                stale_timeout=p["stale_timeout"], world_frame=p["world_frame"], body_frame=p["body_frame"],
                quaternion_tolerance=p["quaternion_tolerance"], frame=p["frame"],
                max_reference_span=p["max_reference_span"], max_reference_points=p["max_reference_points"]),
                warm_feasibility=False)  # compiled by the adoption worker, off the start-up path
        except ConfigError as exc:
            raise StartupError(str(exc)) from None
        self.body_frame = p["body_frame"] or "base_link"
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.latency_ms: list[float] = []
        # references are parsed, converted and checked in a worker thread (ReferenceAdopter), off the control
        # path; the control thread only swaps a prepared one in (TrackerCore.adopt: constant time)
        # the worker wakes the control thread through a guard condition when a reference is ready: adopted at once
        # even while no odometry flows (the watchdog below does not poll)
        self._ready_gc = self.create_guard_condition(self.adopt_pending)
        self.adopter = ReferenceAdopter(self.core, max_points=p["max_reference_points"], on_ready=self._ready_gc.trigger)
        self.adopt_ms = self.adopt_ms_max = None  # worker time per reference message: the last one's, the worst
        self.blocked_ms_max = None  # control-thread time spent adopting (TrackerCore.adopt), the worst

        # the bag's subscriptions first, so they are matched no later than the tracker's own
        self.recorder = None
        if p["log_bag"]:

            try:  # odom with the tracker's own QoS: a reliable reader matches no best-effort writer
                self.recorder = Recorder(p["log_bag"], default_topics(system.name), node_name="tracker_recorder",
                                         best_effort=("odom",) if p["odom_best_effort"] else (),
                                         namespace=self.get_namespace(), context=self.context)
            except Exception as exc:  # rosbags' WriterError (exists already), OSError (permissions, ...)
                raise StartupError(f"parameter 'log_bag': cannot create the bag {p['log_bag']}: {exc}") from None
        # reference first, odom last: a sim that waits for our odom subscription also finds the reference here
        # latched: a reference published before the tracker started still arrives. A volatile publisher (plain
        # `ros2 topic pub`) cannot match it: logged once (use --qos-durability transient_local).
        # raw: the CDR bytes, parsed in the worker (rclpy's own deserialisation holds the GIL: 14 s for 100 000 points)
        self._qos_warned = False
        self.sub_ref = self.create_subscription(
            MultiDOFJointTrajectory, TOPICS["reference"].name, self.adopter.submit, qos_profile(TOPICS["reference"].qos),
            raw=True, event_callbacks=SubscriptionEventCallbacks(incompatible_qos=self.on_incompatible_reference))
        self.pub_wrench = self.create_publisher(WrenchStamped, TOPICS["cmd_wrench"].name,
                                                qos_profile(TOPICS["cmd_wrench"].qos))
        self.pub_rotors = (self.create_publisher(Float64MultiArray, TOPICS["cmd_rotor_thrusts"].name,
                                                  qos_profile(TOPICS["cmd_rotor_thrusts"].qos))
                           if not system.wrench_input else None)
        # absolute /diagnostics (interface.py): the aggregator and every ROS tool listen there; the status name
        # carries the namespace
        self.pub_diag = self.create_publisher(DiagnosticArray, TOPICS["/diagnostics"].name,
                                              qos_profile(TOPICS["/diagnostics"].qos))
        # for visualisers: the plan (latched, once per adopted reference) and the desired pose at each step
        self.frame = p["world_frame"] or "world"
        self.pub_path = self.pub_pose = None
        if p["publish_desired_pose"]:
            self.pub_path = self.create_publisher(PathMsg, TOPICS["planned_path"].name,
                                                  qos_profile(TOPICS["planned_path"].qos))
            self.pub_pose = self.create_publisher(PoseStamped, TOPICS["desired_pose"].name,
                                                  qos_profile(TOPICS["desired_pose"].qos))
            self._pose_cdr = convert.PoseStampedCDR(self.frame)  # one reused buffer: a few µs a step
        qos = BEST_EFFORT if p["odom_best_effort"] else qos_profile(TOPICS["odom"].qos)
        # raw, parsed by tracker.wire.parse_odometry, and commands published as CDR built from templates: rclpy's
        # message conversion each way was 0.2 ms of a 0.5 ms callback (docs/reliability.md, latency)
        self._wrench_cdr = convert.WrenchStampedCDR(self.body_frame)
        self._rotor_cdr = convert.RotorCDR(system.action_dim, system.actuator_label) if self.pub_rotors else None
        self.sub_odom = self.create_subscription(Odometry, TOPICS["odom"].name, self.on_odom, qos, raw=True)
        # the staleness watchdog: a timer that fires when the last accepted odometry would go stale; finding it
        # fresh, it re-arms itself for that time (about once per stale_timeout while odometry flows), finding it
        # stale, it publishes the failsafe at the control rate until odometry returns. (A free-running tick at the
        # control rate ran, at a phase fixed for a whole flight, just before the odometry it then delayed; this one
        # costs an odometry message nothing but a bool test.)
        self._watchdog = self.create_timer(p["stale_timeout"], self.on_tick, clock=self.steady)
        self._watchdog.cancel()  # armed by the first accepted odometry (no failsafe before any: TrackerCore.tick)
        self._watching = True  # no fresh odometry (none yet, or stale): the next accepted one arms stale_timeout
        self.create_timer(p["diagnostics_period"], self.publish_diagnostics, clock=self.steady)
        mounted = "" if self.core.mounting is None else f"; {p['frame']} frame through the mounting transform"
        self.get_logger().info(f"tracking with {controller.name} on {system.name} (dt {system.dt} s; {source}{mounted})")

    def destroy_node(self):
        self.adopter.close()
        return super().destroy_node()

    def _now(self) -> float:
        return self.steady.now().nanoseconds * 1e-9

    def _warn(self, kind):
        if not kind:
            return
        detail = self.core.detail(kind)
        detail = f": {detail}" if detail else ""
        if kind == "time_reset":  # every time (throttled): the stream restarted
            self.get_logger().warning(f"odometry time reset{detail} (counted in diagnostics)", throttle_duration_sec=1.0)
        elif kind == "reference_infeasible":
            self.get_logger().warning(f"reference accepted but infeasible{detail} (warned once; counted in diagnostics)")
        elif kind == "reference_outside_envelope":
            self.get_logger().warning(f"reference accepted{detail} (warned once; counted in diagnostics)")
        else:
            self.get_logger().warning(f"rejected input: {kind}{detail} (warned once; counted in diagnostics)")

    def on_incompatible_reference(self, info):
        if not self._qos_warned:
            self._qos_warned = True

            self.get_logger().warning(
                f"a publisher of {self.sub_ref.topic_name} offers an incompatible QoS "
                f"({qos_policy_name_from_kind(info.last_policy_kind)}); the tracker subscribes reliable, "
                f"transient local: publish with --qos-durability transient_local --qos-reliability reliable "
                f"(warned once)")

    def adopt_pending(self):
        """Swap in the references the worker has prepared (control thread: before each step and each tick)."""
        for prepared, worker_s in self.adopter.ready():
            t0 = time.perf_counter()
            ok, kind = self.core.adopt(prepared)
            blocked = (time.perf_counter() - t0) * 1e3
            self.blocked_ms_max = max(blocked, self.blocked_ms_max or 0.0)
            self.adopt_ms = worker_s * 1e3
            self.adopt_ms_max = max(self.adopt_ms, self.adopt_ms_max or 0.0)
            self._warn(kind)
            if ok:
                if self.pub_path is not None:  # the plan for visualisers, once per adopted reference (< 1 ms)
                    self.pub_path.publish(convert.path_cdr(self.core.trajectory, self.frame))
                self.get_logger().info(f"reference: {len(prepared.trajectory.times)} points, "
                                       f"{self.core.trajectory.duration:.1f} s (prepared in {self.adopt_ms:.1f} ms)")
                # at once, not at the next period: a lockstep sim starts on the status saying a reference is held
                self.publish_diagnostics()
            elif kind is None:  # a repeated rejection: the one-time warning was given; say it at info level
                self.get_logger().info(f"reference rejected: {prepared.kind}: {prepared.detail}")

    def on_odom(self, data: bytes):
        t0 = time.perf_counter()
        if self.adopter.pending:
            self.adopt_pending()
        try:
            odom = parse_odometry(data)
        except ValueError:  # WireError: not the layout the reader knows; rclpy's deserialiser decides (raises if bad)
            odom = messages.odometry_from_msg(deserialize_message(data, Odometry))
        cmd, kind = self.core.on_odometry(odom, self._now())
        self._warn(kind)
        if cmd is not None:
            self.publish(cmd)
            self.latency_ms.append((time.perf_counter() - t0) * 1e3)
            if self._watching:  # odometry is back (or first): stale_timeout from now
                self._watching = False
                self._arm(self.core.config.stale_timeout)
            if len(self.latency_ms) > 5000:
                del self.latency_ms[:2500]
            if self.pub_pose is not None and self.core.trajectory is not None:  # after the command: costs it nothing
                position, orientation = convert.desired_pose(self.core.trajectory, cmd.stamp)
                stamp_ns = cmd.stamp_ns if cmd.stamp_ns is not None else int(round(cmd.stamp * 1e9))
                self.pub_pose.publish(self._pose_cdr.serialize(stamp_ns, position, orientation))

    def _arm(self, seconds: float) -> None:
        self._watchdog.timer_period_ns = max(1, int(round(seconds * 1e9)))
        self._watchdog.reset()  # (also un-cancels it)

    def on_tick(self):
        if not self._watching:
            left = self.core.stale_in(self._now())
            if left is not None and left >= 0:  # odometry came meanwhile: fire again just after that one goes stale
                self._arm(left + 1e-4)
                return
            self._watching = True  # stale: from now on at the control rate
            self._arm(self.system.dt)
        # stamped with the node clock (sim time under use_sim_time), unless that clock stands still at the last
        # odometry (a paused sim): then never an odometry stamp (TrackerCore.failsafe_stamp_ns). (References are
        # adopted by the worker's guard condition and before each odometry, not here.)
        cmd = self.core.tick(self._now(), stamp_ns=self.get_clock().now().nanoseconds)
        if cmd is not None:
            if self.core.counters.failsafe_commands == 1 or cmd.mode != getattr(self, "_last_mode", None):
                self.get_logger().warning("odometry stale: publishing the failsafe command")
            self.publish(cmd)
        self._last_mode = self.core.mode

    def publish(self, cmd):
        assert self.core.within_limits(cmd.u), cmd  # TrackerCore guarantees it; never publish otherwise
        if self.pub_rotors is not None:  # the quadrotor's actuator command first: what its sim applies
            self.pub_rotors.publish(self._rotor_cdr.serialize(cmd.u))
        self.pub_wrench.publish(self._wrench_cdr.serialize(cmd))

    def publish_diagnostics(self):
        # DDS-matched readers of every command topic (the least of them): a lockstep sim waits for its own
        # and the recorder's subscription here, where delivery is decided, before its first step
        pubs = [self.pub_wrench] + ([self.pub_rotors] if self.pub_rotors is not None else [])
        subscribers = min(pub.get_subscription_count() for pub in pubs)
        status = diagnostic_values(self.core, self.latency_ms, self.adopt_ms, self.adopt_ms_max, subscribers,
                                   self.blocked_ms_max, self.adopter.pending, self.adopter.superseded)
        level, message = diagnostic_summary(status)
        msg = DiagnosticArray()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.status = [DiagnosticStatus(
            level=getattr(DiagnosticStatus, level),
            name=status_name(self.get_fully_qualified_name()),
            message=message,
            hardware_id=self.system.name,
            values=[KeyValue(key=k, value=str(v)) for k, v in status.items()])]
        self.pub_diag.publish(msg)


def status_name(fully_qualified_name: str) -> str:
    """The diagnostics status name: '/uav1/tracker: eqtrack tracker', one per vehicle on the shared /diagnostics."""
    return f"{fully_qualified_name}: eqtrack tracker"


def diagnostic_values(core, latency_ms, adopt_ms=None, adopt_ms_max=None, command_subscribers=0, blocked_ms_max=None,
                      pending=0, superseded=0) -> dict:
    """The key/values of the tracker's diagnostics status (what bags record; test_diagnostics_format pins them)."""
    status = core.status()
    status["command_subscribers"] = command_subscribers
    lat = np.asarray(latency_ms[-1000:]) if len(latency_ms) else np.zeros(1)
    status.update({"latency_ms.p50": f"{np.percentile(lat, 50):.3f}",
                   "latency_ms.p99": f"{np.percentile(lat, 99):.3f}",
                   "latency_ms.max": f"{lat.max():.3f}",
                   # worker-thread time per reference message (parse, convert, check: last, worst so far)
                   "reference_adopt_ms": "" if adopt_ms is None else f"{adopt_ms:.1f}",
                   "reference_adopt_ms.max": "" if adopt_ms_max is None else f"{adopt_ms_max:.1f}",
                   # control-thread time spent swapping a prepared reference in (worst so far)
                   "reference_blocked_ms.max": "" if blocked_ms_max is None else f"{blocked_ms_max:.3f}",
                   "references_pending": pending,
                   "references_superseded": superseded})
    return status


class ReferenceAdopter:
    """The tracker's adoption worker: raw `reference` bytes -> tracker.wire.parse_reference ->
    TrackerCore.prepare_reference, in its own thread, so that odometry keeps being answered (on the old plan)
    and the failsafe timer keeps firing meanwhile. The control thread collects the results with ready() and
    adopts them (TrackerCore.adopt, constant time): the core's state is only ever changed there.

    submit() runs in the executor (any executor: it only queues the bytes); references are adopted in the
    order they arrived; when more than `depth` wait, the oldest waiting is dropped (counted: superseded)."""

    def __init__(self, core, max_points: int, depth: int = 4, on_ready=None):
        self.core, self.max_points, self.depth = core, max_points, depth
        self.on_ready = on_ready  # called in the worker after each prepared reference (the node's guard condition)
        self._todo = collections.deque()
        self._done = collections.deque()  # (PreparedReference, worker seconds); deque appends/pops are atomic
        self._wake = threading.Condition()
        self.superseded = 0
        self.pending = 0  # submitted, not yet adopted (read by the control thread to skip ready() cheaply)
        self._stop = False
        self.warmed = threading.Event()  # set once the feasibility check is compiled (before any reference)
        self.thread = threading.Thread(target=self._run, name="reference-adopter", daemon=True)
        self.thread.start()

    def submit(self, data: bytes) -> None:
        with self._wake:
            if len(self._todo) >= self.depth:
                self._todo.popleft()
                self.superseded += 1
                self.pending -= 1
            self._todo.append(data)
            self.pending += 1
            self._wake.notify()

    def ready(self):
        while self._done:
            item = self._done.popleft()
            with self._wake:
                self.pending -= 1
            yield item

    def close(self, timeout: float = 5.0) -> None:
        with self._wake:
            self._stop = True
            self._wake.notify()
        self.thread.join(timeout)

    def prepare(self, data: bytes):
        """bytes -> PreparedReference (never raises: a problem is a rejection with its reason)."""
        # lazy: imports jax (start-up time of this module)
        from ..tracker.core import PreparedReference
        from ..tracker.inputs import ReferenceTrajectory
        from ..tracker.wire import TooManyPoints, parse_reference

        empty = ReferenceTrajectory(0.0, *(np.zeros((0, k)) if k else np.zeros(0) for k in (0, 3, 4, 3, 3, 3, 3)))
        try:
            traj = parse_reference(data, max_points=self.max_points)
        except TooManyPoints as exc:
            return PreparedReference(empty, kind="reference_too_large",
                                     detail=f"{exc} (send a shorter plan, or raise the parameter)")
        except Exception as exc:  # WireError, or anything unforeseen in the bytes: a rejection, never a crash
            return PreparedReference(empty, kind="reference_invalid", detail=f"undecodable reference message: {exc}")
        try:
            return self.core.prepare_reference(traj)
        except Exception as exc:  # a bug: say so, keep the old plan, keep the worker alive
            return PreparedReference(traj, kind="reference_invalid", detail=f"{type(exc).__name__}: {exc}")

    def _run(self):
        # first the feasibility check's compile (≈ 0.25 s, not needed by the control step): references that
        # arrive meanwhile wait in the queue, odometry is answered on the control thread
        try:
            self.core.warm_up_feasibility()
        except Exception:  # noqa: BLE001 - the same failure is then each reference's rejection (prepare)
            pass
        self.warmed.set()
        while True:
            with self._wake:
                while not self._todo and not self._stop:
                    self._wake.wait()
                if self._stop:
                    return
                data = self._todo.popleft()
            t0 = time.perf_counter()
            prepared = self.prepare(data)
            self._done.append((prepared, time.perf_counter() - t0))
            if self.on_ready is not None:
                try:
                    self.on_ready()
                except Exception:  # noqa: BLE001 - the node is going (its guard condition destroyed): nothing to wake
                    pass


def main(args=None):

    # the adoption worker and the control thread share the GIL: hand it over within 1 ms, not 5
    sys.setswitchinterval(0.001)

    def build():
        node = TrackerNode()
        return [node] + ([node.recorder] if node.recorder is not None else [])

    def finish(nodes):
        nodes[0].adopter.close()
        if nodes[0].recorder is not None:
            nodes[0].recorder.close()  # the bag is final before the process goes

    # rclpy's SingleThreadedExecutor when deployed (public API, callback groups honoured); closed_loop's lockstep
    # flights set EQTRACK_EXECUTOR=lean, where the LeanExecutor measurably pays (docs/reliability.md)
    return run_nodes("tracker", build, args, finish=finish, startup_errors=(StartupError,), parameters=PARAMETERS,
                     executor="single")


if __name__ == "__main__":
    sys.exit(main())
