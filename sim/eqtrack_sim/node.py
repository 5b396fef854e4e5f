"""`sim`: the simulator node. Publishes `odom` at the control rate and `/clock`; applies commands.

Lockstep (default): publish odometry for stamp k, wait for the command answering stamp k (cmd_wrench
header stamp == odom stamp; for a system with actuator commands, the quadrotor, the cmd_rotor_thrusts sent
with it, matched through the system's actuator-to-wrench map), step, repeat — deterministic and as fast as the nodes allow (`real_time_factor` > 0 throttles).
A missing answer is waited for `lockstep_timeout` s (wall), then the last command is held (warning).
Realtime (`lockstep: false`): a wall timer at dt / real_time_factor applies the latest command (ZOH);
the timer starts stepping once the first command has arrived (the vehicle is held until then).
Before the first step it waits (if `wait_for_reference`) for the reference, whose first point is the
default initial pose, for `min_subscribers` / `min_clock_subscribers` DDS-matched readers of `odom` and
`/clock`, for a publisher of the command topic and (if `wait_for_tracker`) for the tracker's diagnostics to
report the reference and `min_command_subscribers` matched readers of its commands.
A reference whose first point is not finite or not a unit quaternion (|‖q‖ − 1| > 0.05) is ignored with a
warning (the quaternion is normalised otherwise). Commands that are not finite, or rotor arrays of the wrong
size, are ignored (the last good command is held), warned once per kind and topic and counted in the stats
file's `ignored_commands`. Parameters are checked at start-up: a bad value exits with `sim: error: parameter
'NAME' ...` and code 2.
"""

from __future__ import annotations

import collections
import json
import math
import sys
import time
from pathlib import Path

import numpy as np
import rclpy
import rclpy.task
from diagnostic_msgs.msg import DiagnosticArray
from geometry_msgs.msg import WrenchStamped
from nav_msgs.msg import Odometry
from rclpy.clock import Clock, ClockType
from rclpy.node import Node
from rosgraph_msgs.msg import Clock as ClockMsg
from std_msgs.msg import Float64MultiArray
from trajectory_msgs.msg import MultiDOFJointTrajectory

from eqtrack_ros.interface import TOPICS
from eqtrack_ros.ros import params
from eqtrack_ros.ros.params import StartupError
from eqtrack_ros.bags import messages
from eqtrack_ros.outputs import check_output_file
from eqtrack_ros.ros import convert
from eqtrack_ros.ros.process import Registered, qos_profile, run_nodes
from eqtrack_ros.registry import FRAMES  # names only: no jax

PARAMETERS = params.SIM  # eqtrack_ros/ros/params.py
QUATERNION_TOLERANCE = 0.05  # the reference's first orientation: | |q| - 1 | at most this (the tracker's default)
LATENCY_SAMPLES = 100_000  # latency percentiles are over the last this many samples (memory stays bounded)
_STDS = ("noise_position_std", "noise_velocity_std", "noise_attitude_std", "noise_angular_std", "disturbance_std")


def check_parameters(p: dict):
    """StartupError (a ValueError) naming the first parameter whose value the sim cannot fly with (main: exit code 2)."""
    def fail(name, why):
        value = p[name]
        value = list(value) if not isinstance(value, (str, int, float, bool)) else value
        raise StartupError(f"parameter '{name}' {why}, got {value!r}")

    finite = lambda values: all(math.isfinite(v) for v in values)  # noqa: E731
    params.require_system(p["system"])
    if p["frame"] not in FRAMES:
        fail("frame", f"must be one of {list(FRAMES)} ('' = the profile's own rotor layout, 'x' = an X-frame quadrotor)")
    if len(p["initial_position"]) not in (1, 3):
        fail("initial_position", "must have 3 values (x, y, z), or 1 for the reference's first point")
    for name in ("initial_offset", "disturbance_force"):
        if len(p[name]) != 3:
            fail(name, "must have 3 values (x, y, z)")
    for name in ("initial_position", "initial_offset", "disturbance_force"):
        if not finite(p[name]):
            fail(name, "must be finite")
    if not p["lockstep_timeout"] > 0:
        fail("lockstep_timeout", "must be > 0")
    if not p["substep_factor"] >= 1:
        fail("substep_factor", "must be >= 1")
    for name in _STDS:
        if not (math.isfinite(p[name]) and p[name] >= 0):
            fail(name, "must be finite and >= 0")
    if not (math.isfinite(p["real_time_factor"]) and p["real_time_factor"] >= 0):
        fail("real_time_factor", "must be finite and >= 0")
    for name in ("duration", "start_delay", "min_subscribers", "min_clock_subscribers", "min_command_subscribers"):
        if not p[name] >= 0:
            fail(name, "must be >= 0")
    if not p["lockstep"] and not p["real_time_factor"] > 0:
        fail("real_time_factor", "must be > 0 without lockstep")
    if p["plant"] not in ("", "nominal"):  # a bad plant name, file or key stops the sim before it starts
        # lazy: imports jax (start-up time of this module)
        from eqtrack_ros.plants import load_plant
        from eqtrack_ros.systems import make_system

        try:
            load_plant(p["plant"], make_system(p["system"]))
        except ValueError as exc:
            raise StartupError(f"parameter 'plant': {exc}") from None
    if p["stats_file"]:  # written at exit: a path that cannot be written must stop the flight before it starts

        try:
            check_output_file("stats_file", p["stats_file"])
        except ValueError as exc:
            raise StartupError(f"parameter 'stats_file': {exc}") from None


class SimNode(Registered, Node):
    def __init__(self, **kwargs):
        super().__init__("sim", **kwargs)
        self.p = p = params.declare(self, PARAMETERS)  # StartupError for a wrongly-typed value
        check_parameters(p)  # StartupError -> main prints it, exit 2
        # lazy: imports jax (start-up time of this module)
        from eqtrack_ros.systems import make_system

        # lazy: imports jax (start-up time of this module)
        from eqtrack_ros.systems.mounting import system_with_frame

        # ConfigError -> main prints it; `frame` (an X-frame quadrotor...) replaces the profile's rotor geometry
        self.system = system_with_frame(make_system(p["system"]), p["frame"])
        self.dt_ns = int(round(self.system.dt * 1e9))
        self.steady = Clock(clock_type=ClockType.STEADY_TIME)
        self.started = False  # the first odometry is published (_start)
        self.k = 0
        self.pending = None  # stamp ns awaiting its command (lockstep)
        self.published_at = {}  # stamp ns -> wall time of publication
        self.latency_ms = collections.deque(maxlen=LATENCY_SAMPLES)  # the last LATENCY_SAMPLES samples
        self.latency_count = 0  # all samples
        self.ignored = collections.Counter()  # "<topic>.<kind>" -> commands ignored
        self.timeouts = 0
        self.started_wall = self.ready_since = None
        self.reference_pose = None
        self.tracker_has_reference = False
        self.tracker_command_subscribers = 0
        self.wrench_answer = None  # (stamp, torque, force) for the pending stamp
        self.rotor_buffer: list[np.ndarray] = []
        self.done = False
        self.finished = rclpy.task.Future()
        self.warned = set()

        self.pub_clock = self.create_publisher(ClockMsg, TOPICS["/clock"].name, qos_profile(TOPICS["/clock"].qos))
        self.pub_odom = self.create_publisher(Odometry, TOPICS["odom"].name, qos_profile(TOPICS["odom"].qos))
        self.create_subscription(MultiDOFJointTrajectory, TOPICS["reference"].name, self.on_reference,
                                 qos_profile(TOPICS["reference"].qos))
        self.create_subscription(WrenchStamped, TOPICS["cmd_wrench"].name, self.on_wrench,
                                 qos_profile(TOPICS["cmd_wrench"].qos))
        if p["wait_for_tracker"]:
            # absolute /diagnostics (every vehicle's): only the statuses of a tracker in this namespace count
            self._tracker_ns = self.get_namespace().rstrip("/")
            self.create_subscription(DiagnosticArray, TOPICS["/diagnostics"].name, self.on_diagnostics,
                                     qos_profile(TOPICS["/diagnostics"].qos))
        self.cmd_topic = "cmd_wrench"
        if not self.system.wrench_input:  # actuator commands; the wrench sent with them carries the stamp
            self.wrench_of = actuator_wrench_map(self.system)
            self.cmd_topic = "cmd_rotor_thrusts"
            self.create_subscription(Float64MultiArray, TOPICS["cmd_rotor_thrusts"].name, self.on_rotors,
                                     qos_profile(TOPICS["cmd_rotor_thrusts"].qos))
        rtf = p["real_time_factor"]
        period = 0.01 if p["lockstep"] else self.system.dt / rtf  # rtf > 0 without lockstep: checked
        self.create_timer(period, self.on_timer, clock=self.steady)
        # the plant (its step compiled) is built now, while the sim waits for the reference and the tracker, and
        # reset to the start pose in _start: compiling it there put seconds on every flight's critical path
        # lazy: imports jax (start-up time of this module)
        from eqtrack_sim.plant import Plant, initial_state

        self.plant = Plant(self.system, initial_state(self.system, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])),
                           substep_factor=p["substep_factor"], saturate=p["saturate"],
                           seed=p["seed"], disturbance_force=p["disturbance_force"],
                           disturbance_std=p["disturbance_std"], noise_position_std=p["noise_position_std"],
                           noise_velocity_std=p["noise_velocity_std"], noise_attitude_std=p["noise_attitude_std"],
                           noise_angular_std=p["noise_angular_std"], plant=p["plant"] or None)
        self.get_logger().info(f"{self.system.name}: plant ready; waiting for the reference, the tracker and readers")

    # -- helpers -----------------------------------------------------------------------------------
    def _wall(self) -> float:
        return time.monotonic()

    def _warn_once(self, kind, text):
        if kind not in self.warned:
            self.warned.add(kind)
            self.get_logger().warning(text + " (warned once)")

    def _ready(self) -> bool:
        if self.p["wait_for_reference"] and self.reference_pose is None:
            return False
        if self.p["wait_for_tracker"] and not (
                self.tracker_has_reference
                and self.tracker_command_subscribers >= self.p["min_command_subscribers"]):
            return False
        # matched (not merely discovered) readers: a reliable writer delivers only to those
        return (self.pub_odom.get_subscription_count() >= self.p["min_subscribers"]
                and self.pub_clock.get_subscription_count() >= self.p["min_clock_subscribers"]
                and self.count_publishers(self.resolve_topic_name(self.cmd_topic)) > 0)

    def _start(self):
        # lazy: imports jax (start-up time of this module)
        from eqtrack_sim.plant import initial_state

        p = self.p
        pos, quat = (self.reference_pose if self.reference_pose is not None
                     else (np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0])))
        if len(p["initial_position"]) == 3:
            pos = np.asarray(p["initial_position"], np.float64)
        self.plant.reset(initial_state(self.system, pos, quat, p["initial_offset"]))  # built (compiled) in __init__
        self.started = True
        self.started_wall = self._wall()
        # the position the plant starts at: the reference's (or initial_position) plus initial_offset, as
        # initial_state applies it (logging `pos` alone said [0.5, 0, 1] while the first odometry was at
        # [0.7, -0.2, 1.1])
        start = np.asarray(pos, np.float64) + np.asarray(p["initial_offset"], np.float64)
        offset = "" if not np.any(p["initial_offset"]) else f" (initial_offset {list(p['initial_offset'])})"
        self.get_logger().info(f"{self.system.name}: starting at {np.round(start, 3).tolist()}{offset} "
                               f"({'lockstep' if p['lockstep'] else 'realtime'})")
        self.publish_odom()

    def publish_odom(self):

        stamp = self.k * self.dt_ns
        self.pub_clock.publish(convert.clock_msg(stamp))
        pos, quat, w, v = self.plant.measurement()
        self.pending = stamp
        self.wrench_answer = None
        now = self._wall()
        self.pending_since = now  # for the lockstep timeout (published_at is consumed by latency)
        self.published_at[stamp] = now
        if len(self.published_at) > 200:
            for s in sorted(self.published_at)[:100]:
                del self.published_at[s]
        self.pub_odom.publish(convert.odometry_msg(stamp, pos, quat, w, v, self.p["world_frame"],
                                                  self.p["body_frame"]))

    def advance(self):
        """Step one period with the held command, then publish the next odometry (or finish)."""
        self.plant.step()
        self.k += 1
        if not self.plant.finite():  # cannot happen with finite, saturated commands; never publish NaN
            raise RuntimeError("simulated state became non-finite")
        if self.p["duration"] > 0 and self.k * self.system.dt >= self.p["duration"] - 1e-9:
            self.finish()
            return
        rtf = self.p["real_time_factor"]
        if self.p["lockstep"] and rtf > 0 and self._wall() < self.started_wall + self.k * self.system.dt / rtf:
            self.pending = None  # the timer publishes when due
            return
        self.publish_odom()

    def finish(self):
        self.done = True
        self.pending = None
        self.wall_s = self._wall() - self.started_wall
        self.finished.set_result(True)
        self.get_logger().info(f"done: {self.k} steps, {self.k * self.system.dt:.2f} s sim in {self.wall_s:.2f} s")

    def stats(self) -> dict:
        """The stats file's content; JSON-safe: null (never NaN) where there is no sample."""
        lat = np.asarray(self.latency_ms, np.float64)
        pick = (lambda f: float(f(lat))) if lat.size else (lambda f: None)  # noqa: E731
        sim_s = self.k * self.system.dt
        wall = getattr(self, "wall_s", (self._wall() - self.started_wall) if self.started_wall else 0.0)
        return {"steps": self.k, "sim_s": sim_s, "wall_s": wall,
                "real_time_factor": sim_s / wall if wall > 0 else None,
                "lockstep_timeouts": self.timeouts,
                "ignored_commands": sum(self.ignored.values()) + self.plant.ignored,
                "ignored_by_kind": dict(self.ignored),
                # percentiles over the last LATENCY_SAMPLES samples; count = all samples
                "latency_ms": {"p50": pick(lambda a: np.percentile(a, 50)), "p99": pick(lambda a: np.percentile(a, 99)),
                               "max": pick(np.max), "count": self.latency_count}}

    # -- callbacks ---------------------------------------------------------------------------------
    def on_diagnostics(self, msg):
        for status in msg.status:
            node, _, what = status.name.partition(": ")
            if what != "eqtrack tracker" or node.rsplit("/", 1)[0] != self._tracker_ns:
                continue
            values = {kv.key: kv.value for kv in status.values}
            if values.get("reference", "none") != "none":
                self.tracker_has_reference = True
            if "command_subscribers" in values:
                self.tracker_command_subscribers = int(values["command_subscribers"])

    def on_reference(self, msg):
        """Before the first step: the reference's first point is the default initial pose (validated)."""
        if self.started:
            return
        if not (msg.points and msg.points[0].transforms):
            self._warn_once("reference_empty", "ignored a reference without points; waiting for another")
            return
        tf = msg.points[0].transforms[0]
        pos = np.array([tf.translation.x, tf.translation.y, tf.translation.z])
        quat = np.array([tf.rotation.x, tf.rotation.y, tf.rotation.z, tf.rotation.w])
        if not (np.all(np.isfinite(pos)) and np.all(np.isfinite(quat))):
            self._warn_once("reference_non_finite", "ignored a reference whose first point is not finite; "
                            "waiting for another")
            return
        norm = float(np.linalg.norm(quat))
        if abs(norm - 1.0) > QUATERNION_TOLERANCE:
            self._warn_once("reference_quaternion", f"ignored a reference whose first orientation has norm "
                            f"{norm:.3g} (not a unit quaternion); waiting for another")
            return
        self.reference_pose = (pos, quat / norm)

    def _latency(self, stamp):
        """One sample: odometry `stamp` published -> the first good command answering it received (wall)."""
        t = self.published_at.pop(stamp, None)
        if t is not None:
            self.latency_ms.append((self._wall() - t) * 1e3)
            self.latency_count += 1

    def _reject(self, topic, kind, text):
        self.ignored[f"{topic}.{kind}"] += 1
        self._warn_once((topic, kind), f"ignored {text} on {topic}; holding the last good one")

    def _valid(self, u, topic) -> bool:
        """u can be a command (finite, action_dim values); else counted, warned once per kind and topic."""
        kind = self.plant.rejection(u)
        if kind == "wrong_size":
            self._reject(topic, kind, f"a command with {np.size(u)} values (expected {self.system.action_dim})")
        elif kind is not None:
            self._reject(topic, kind, "a non-finite command")
        return kind is None

    def on_wrench(self, msg):
        # lazy: imports jax (start-up time of this module)
        from eqtrack_ros.systems.odometry import wrench_command

        if not self.started or self.done:
            return
        stamp, torque, force = messages.wrench_from_msg(msg)
        if not self.system.wrench_input:
            # the actuator commands are the command; this wrench, sent with them, carries the stamp they answer
            if not (np.all(np.isfinite(torque)) and np.all(np.isfinite(force))):
                self._reject("cmd_wrench", "non_finite", "a non-finite command")
            elif not self.p["lockstep"]:
                self._latency(stamp)  # realtime: the thrusts are applied as they arrive (on_rotors)
            elif stamp == self.pending:
                self.wrench_answer = (stamp, torque, force)
                self._try_quadrotor()
            return
        u = wrench_command(self.system, torque, force)
        if not self._valid(u, "cmd_wrench"):
            return
        self._latency(stamp)
        if not self.p["lockstep"]:
            self._apply(u)
        elif stamp == self.pending:
            if self._apply(u):
                self.advance()

    def on_rotors(self, msg):
        if not self.started or self.done:
            return
        u = np.asarray(msg.data, np.float64)
        if not self._valid(u, "cmd_rotor_thrusts"):
            return
        if not self.p["lockstep"]:
            self._apply(u)
            return
        self.rotor_buffer.append(u)
        del self.rotor_buffer[:-10]
        self._try_quadrotor()

    def _try_quadrotor(self):
        """Lockstep pairing: the actuator message whose wrench equals the answering cmd_wrench."""
        if self.wrench_answer is None:
            return
        stamp, torque, force = self.wrench_answer
        target = np.concatenate([torque, force])
        for i, u in enumerate(self.rotor_buffer):
            if np.allclose(self.wrench_of(u), target, atol=1e-4, rtol=1e-4):  # buffered commands are valid (on_rotors)
                del self.rotor_buffer[: i + 1]
                self.wrench_answer = None  # answered: a later matching rotor message must not step again
                self._latency(stamp)
                if self._apply(u):
                    self.advance()
                return

    def _apply(self, u) -> bool:
        """Adopt a command that passed _valid (the plant checks it again and counts what it refuses)."""
        ok = self.plant.command(u)
        self.plant.commands_received += ok
        if not ok:
            self._warn_once("plant_rejected", "the plant ignored a command; holding the last good one")
        return ok

    def on_timer(self):
        if self.done:
            return
        now = self._wall()
        if not self.started:
            if not self._ready():
                self.ready_since = None
            elif self.ready_since is None:
                self.ready_since = now
            elif now - self.ready_since >= self.p["start_delay"]:
                self._start()
            return
        if not self.p["lockstep"]:
            if self.plant.commands_received:  # the clock starts once the controller has answered
                self.advance()
            return
        if self.pending is None:  # throttled: publish when due
            if now >= self.started_wall + self.k * self.system.dt / self.p["real_time_factor"]:
                self.publish_odom()
            return
        if now - self.pending_since > self.p["lockstep_timeout"]:
            self.timeouts += 1
            self.get_logger().warning(f"no command for stamp {self.pending * 1e-9:.3f} s within "
                                      f"{self.p['lockstep_timeout']} s; holding the last command")
            self.published_at.pop(self.pending, None)
            self.advance()


def actuator_wrench_map(system):
    """u -> (mu, f) concatenated, in numpy: System.wrench itself, jitted once (≈ 9 µs a call; lockstep pairing
    makes one per buffered actuator message)."""
    # lazy: imports jax (start-up time of this module)
    import jax
    import jax.numpy as jnp

    exact = jax.jit(lambda u: jnp.concatenate(system.wrench(u)))
    return lambda u: np.asarray(exact(np.asarray(u, np.float32)), np.float64)


def main(args=None):

    def finish(nodes):
        if nodes[0].p["stats_file"]:
            Path(nodes[0].p["stats_file"]).parent.mkdir(parents=True, exist_ok=True)
            with open(nodes[0].p["stats_file"], "w") as fh:
                json.dump(nodes[0].stats(), fh, indent=2, allow_nan=False)  # valid JSON: null, never NaN

    # any error while building is bad configuration (unknown system, bad parameter): message, exit 2
    return run_nodes("sim", SimNode, args, until=lambda node: node.finished, finish=finish, parameters=PARAMETERS)


if __name__ == "__main__":
    sys.exit(main())
