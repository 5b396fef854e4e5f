"""The transport floor under the ROS runtime: an Odometry -> WrenchStamped round trip between two processes
on raw rcl wait sets (no executor, no node logic, no jax), lockstep and periodic.

    .venv/bin/python bench/rcl_floor.py [--steps 3000] [--rate 100] [--json F]

A child process echoes each Odometry stamp as a WrenchStamped. The parent publishes, either the next
message as soon as the answer is in (lockstep: round trips per second, what bounds a lockstep flight) or at
`--rate` Hz (periodic: what bounds the odometry -> command latency at that rate). Both processes apply the
node executables' timer slack (eqtrack_ros.ros.low_timer_slack). Numbers in BENCHMARKS.md, ROS runtime.
"""

from __future__ import annotations

import argparse
import json
import os
import random
import subprocess
import sys
import time


def _rclpy_setup(name):
    import rclpy
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from eqtrack_ros.ros.process import low_timer_slack

    low_timer_slack()
    rclpy.init()
    node = rclpy.create_node(name, start_parameter_services=False)
    return rclpy, _rclpy, node, QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE)


def take(wait_set, sub, timeout_ns: int):
    """One message of `sub` through the raw rcl wait set (no executor), or None if none came within timeout_ns."""
    wait_set.clear_entities()
    wait_set.add_subscription(sub.handle)
    wait_set.wait(timeout_ns)
    info = sub.handle.take_message(sub.msg_type, False) if wait_set.get_ready_entities("subscription") else None
    return None if info is None else info[0]


def echo_main():
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry

    rclpy, _rclpy, node, qos = _rclpy_setup("floor_echo")
    pub = node.create_publisher(WrenchStamped, "floor_cmd", qos)
    sub = node.create_subscription(Odometry, "floor_odom", lambda m: None, qos)
    wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)
    deadline = time.monotonic() + 600
    while time.monotonic() < deadline:
        msg = take(wait_set, sub, 100_000_000)
        if msg is not None:
            if msg.header.frame_id == "stop":
                return 0
            out = WrenchStamped()
            out.header.stamp = msg.header.stamp
            pub.publish(out)
    return 1


def round_trips(pub, sub, wait_set, msgs, answer_index, rate: float | None = None, timeout: float = 5.0) -> list:
    """The probe, shared by the floor and bench/ros_latency.py's tracker measurement (the same code on this side of
    both round trips): publish msgs[k], at `rate` Hz or as soon as the previous answer is in (rate None), and wait
    on the raw rcl wait set (one subscription, no executor) until the answer with answer_index(answer) == k is
    taken. Returns the round trip [s] per message, None where no answer came within `timeout`."""
    out, t0 = [], time.perf_counter()
    for k, msg in enumerate(msgs):
        if rate:
            due = t0 + k / rate
            while (left := due - time.perf_counter()) > 0:
                time.sleep(left)
        sent = time.perf_counter()
        pub.publish(msg)
        got = None
        while got is None:
            answer = take(wait_set, sub, 1_000_000_000)
            if answer is not None and answer_index(answer) == k:
                got = time.perf_counter() - sent
            elif time.perf_counter() - sent > timeout:
                break  # lost
        out.append(got)
    return out


def measure(steps: int, rate: float | None) -> dict:
    import numpy as np
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry

    rclpy, _rclpy, node, qos = _rclpy_setup("floor_driver")
    pub = node.create_publisher(Odometry, "floor_odom", qos)
    sub = node.create_subscription(WrenchStamped, "floor_cmd", lambda m: None, qos)
    wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)
    end = time.monotonic() + 60
    while (pub.get_subscription_count() < 1 or sub.get_publisher_count() < 1) and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(1.0)
    msgs = []
    for k in range(steps):
        msg = Odometry()
        msg.header.stamp.sec = k
        msgs.append(msg)
    t0 = time.perf_counter()
    rtt = [r for r in round_trips(pub, sub, wait_set, msgs, lambda m: m.header.stamp.sec, rate) if r is not None]
    wall = time.perf_counter() - t0
    stop = Odometry()
    stop.header.frame_id = "stop"
    pub.publish(stop)
    time.sleep(0.2)
    a = np.asarray(rtt) * 1e3
    rclpy.shutdown()
    return {"mode": f"periodic {rate:g} Hz" if rate else "lockstep", "steps": steps, "answered": int(a.size),
            "round_trip_ms": {"p50": float(np.percentile(a, 50)), "p99": float(np.percentile(a, 99)),
                              "max": float(a.max())},
            "round_trips_per_s": steps / wall if not rate else None}


def far_side(cpu=None, rt_priority=0):
    """preexec_fn for the far side of a round trip (the echo; ros_latency.py's tracker): on `cpu` only (None: this
    process's affinity), under SCHED_FIFO at `rt_priority` (0: the default scheduler). Every thread the child
    starts (rclpy's, Fast DDS's, XLA's) inherits both. None when there is nothing to set."""
    if cpu is None and not rt_priority:
        return None

    def setup():
        if cpu is not None:
            os.sched_setaffinity(0, {cpu})
        if rt_priority:
            os.sched_setscheduler(0, os.SCHED_FIFO, os.sched_param(rt_priority))

    return setup


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--rate", type=float, default=100.0, help="periodic mode's rate [Hz]")
    ap.add_argument("--json", default="")
    ap.add_argument("--periodic-only", action="store_true", help="skip the lockstep run (bench/ros_latency.py)")
    ap.add_argument("--echo", action="store_true", help=argparse.SUPPRESS)  # the child
    ap.add_argument("--pin-echo", type=int, default=None, metavar="CPU",
                    help="run the echo child on this CPU only (bench/ros_latency.py --pin; this process keeps its own "
                         "affinity)")
    ap.add_argument("--rt-echo", type=int, default=0, metavar="PRIO",
                    help="run the echo child under SCHED_FIFO at this priority (bench/ros_latency.py --rt-priority; "
                         "0: the default scheduler)")
    args = ap.parse_args()
    if args.echo:
        sys.exit(echo_main())
    os.environ["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 200))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    res = {"started": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime()), "load_average_start": os.getloadavg(),
           "cpus": sorted(os.sched_getaffinity(0)), "echo_cpus": None if args.pin_echo is None else [args.pin_echo],
           "echo_rt_priority": args.rt_echo, "runs": []}
    for rate in ((args.rate,) if args.periodic_only else (None, args.rate)):
        child = subprocess.Popen([sys.executable, __file__, "--echo"], stdin=subprocess.DEVNULL,
                                 preexec_fn=far_side(args.pin_echo, args.rt_echo))
        try:
            res["runs"].append(measure(args.steps, rate))
        finally:
            try:
                child.wait(30)
            except subprocess.TimeoutExpired:
                child.kill()
    text = json.dumps(res, indent=1)
    if args.json:
        with open(args.json, "w") as fh:
            fh.write(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
