"""The recorder node: rosbag2 MCAP bags (metadata.yaml version 9) written through bags.writer.BagWriter.

`Recorder` is a node that subscribes to topics with raw (serialized) callbacks and writes every message
as received, stamped with the node's clock (sim time under use_sim_time, as `ros2 bag record
--use-sim-time`). `record_main` is the stand-alone recorder; SIGINT/SIGTERM close the bag cleanly.
Reading is in bags/ (reader.open_bag, read_messages, read_raw; flight.read_flight), ROS-free.
"""

from __future__ import annotations

import sys
import argparse
import importlib

from ..bags.writer import BagWriter
from ..interface import LATCHED_TOPICS, default_topics
from .process import Registered, run_nodes


def get_message(msgtype: str):
    """'pkg/msg/Name' -> the generated Python message class (rosidl_runtime_py is not a dependency)."""
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


def Recorder(path, topics, node_name: str = "recorder", best_effort=(), start_after: str = "", **node_kwargs):
    """A node recording `topics` [(name, msgtype)] into a new bag at `path` (call .close() at the end).

    Topics named in `best_effort` are subscribed best-effort (matching best-effort and reliable writers
    alike; the tracker passes `odom` under odom_best_effort), the others reliable. The bag's metadata offers
    every topic as reliable, so a replay matches reliable and best-effort readers. `path` must not exist.

    With `start_after` (a topic name in `topics`, e.g. the latched "reference"), only that topic is subscribed
    at first; the other topics are subscribed once its first message is in the bag. A publisher that waits for
    its subscribers (the sim waits for odom's) therefore cannot start a flight before the recorder holds the
    reference: DDS discovery between the recorder and the reference publisher is its own race, and under load
    it has lost to a whole 5 s lockstep flight (a bag with no reference).
    """
    # lazy: keeps this module importable without ROS
    from rclpy.node import Node
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy

    class _Recorder(Registered, Node):
        def __init__(self):
            super().__init__(node_name, **node_kwargs)
            names = [name for name, _ in topics]
            if start_after and start_after not in names:
                raise ValueError(f"start_after topic {start_after!r} is not recorded (topics: {names})")
            self.writer = BagWriter(path)
            try:
                self._setup(names)
            except BaseException:  # also a SIGINT (KeyboardInterrupt) during start-up: no unfinished .mcap left
                self.writer.close()
                raise

        def _setup(self, names):
            first, self._pending = [], []  # _pending: subscribed once start_after has a message
            for name, msgtype in topics:
                latched = name in LATCHED_TOPICS
                resolved = self.resolve_topic_name(name)
                self.writer.add_topic(resolved, msgtype, latched)
                (self._pending if start_after and name != start_after else first).append(
                    (name, msgtype, latched, resolved))
            self._subs = [self._subscribe(*t) for t in first]
            # what a SIGKILL can lose is bounded in time: the pending chunk goes to disk at least every
            # flush_period_s + this timer's period, also when no message arrives (BagWriter)
            # lazy: rclpy only once a node starts (ROS-free callers, --help)
            from rclpy.clock import Clock, ClockType

            self._flush_timer = self.create_timer(self.writer.flush_period_s / 2, self.writer.flush_if_due,
                                                  clock=Clock(clock_type=ClockType.STEADY_TIME))
            if start_after:
                self.get_logger().info(f"recording the other topics once {start_after} has a message")

        def _subscribe(self, name, msgtype, latched, resolved):
            # deep reader queues: callbacks of a node sharing the executor (the tracker) may be busy
            reliability = ReliabilityPolicy.BEST_EFFORT if name in best_effort else ReliabilityPolicy.RELIABLE
            qos = QoSProfile(depth=10 if latched else 1000, reliability=reliability,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL if latched else DurabilityPolicy.VOLATILE)
            return self.create_subscription(get_message(msgtype), name, self._callback(resolved), qos, raw=True)

        def _callback(self, topic):
            def cb(data):
                self.writer.write(topic, self.get_clock().now().nanoseconds, data)
                if self._pending:  # start_after's first message: subscribe the rest
                    self._subs += [self._subscribe(*t) for t in self._pending]
                    self._pending = []
            return cb

        @property
        def started(self) -> bool:
            """Every topic is subscribed (at once without start_after; after its first message with it)."""
            return not self._pending

        def close(self):
            self.writer.close()

    return _Recorder()


def record_main(argv=None):
    """`python -m eqtrack_ros.ros.recorder BAG --system S [--ros-args ...]`: record one vehicle's topics."""
    # lazy: keeps this module importable without ROS
    import rclpy

    args_ros = rclpy.utilities.remove_ros_args(sys.argv if argv is None else argv)[1:]
    parser = argparse.ArgumentParser(prog="recorder")
    parser.add_argument("bag")
    parser.add_argument("--system", required=True)
    parser.add_argument("--start-after", default="", metavar="TOPIC",
                        help="subscribe to the other topics only once TOPIC (e.g. reference) has a message")
    args = parser.parse_args(args_ros)

    # the topics of --system (with cmd_rotor_thrusts if it takes actuator commands): registry.py, no jax
    return run_nodes("recorder", lambda: Recorder(args.bag, default_topics(args.system),
                                                  start_after=args.start_after),
                     sys.argv if argv is None else argv, finish=lambda nodes: nodes[0].close(),
                     uses_jax=False)  # it only copies serialized messages: no jax (docs/startup.md)


if __name__ == "__main__":
    sys.exit(record_main())
