"""ROS runtime benchmarks (issue 5, section 8): numbers for BENCHMARKS.md, never pass/fail.

  .venv/bin/python bench/ros_latency.py [--duration 60] [--systems particle astrobee quadrotor] [--echo] [--json OUT]
                                       [--rounds N] [--tracker-param NAME:=VALUE ...]
                                       [--log-bag] [--rates HZ ...] [--skip step latency rtf] [--pin PROBE:FAR]
                                       [--rt-priority PRIO]

1. per-step control-step time in-process (TrackerCore.on_odometry: validation, reference sample, p(s),
   policy, lift, clip), after warm-up, per system;
2. odometry->command latency over real DDS: a real `tracker` process and this process publishing odometry
   on a wall timer (at the control rate and at 100 Hz) for `duration` s; latency = cmd_wrench received minus
   odometry published (same clock); a missed period = a command that did not arrive before the next
   odometry was due. This side is bench/rcl_floor.py's probe (`--probes rcl`, the default: the floor's
   round-trip code, raw rcl wait set), and the floor (`rcl_floor.py`, echo on raw rcl) is measured in the same
   invocation with the ratio p99 / floor p99; `--probes executor` is the earlier probe (an executor thread);
3. lockstep real-time factor per system: `closed_loop` flights (30 s sim time), as reported by the sim.
Uses the shipped policy where there is one, else the analytic baseline (said in the output).
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import random
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

BIN = Path(sys.executable).parent
BASELINE = {"particle": "pd", "astrobee": "geometric", "quadrotor": "geometric"}


def controller_for(system):
    from eqtrack_ros.policy import default_policy_path

    return "policy" if default_policy_path(system).is_file() else BASELINE[system]


def stats(ms):
    ms = np.asarray(ms, np.float64)
    return {"p50": float(np.percentile(ms, 50)), "p99": float(np.percentile(ms, 99)), "max": float(ms.max()),
            "n": int(ms.size)}


def bench_step(system_name, n=3000):
    from eqtrack_ros.references.planned import planned_trajectory
    from eqtrack_ros.tracker.core import TrackerCore, make_tracker_controller
    from eqtrack_ros.tracker.inputs import Odometry

    ctrl = controller_for(system_name)
    system, controller = make_tracker_controller(system_name, ctrl)
    core = TrackerCore(system, controller)
    traj = planned_trajectory(system, seed=0, duration=n * system.dt + 1.0)
    core.set_reference(traj)
    times = []
    for k in range(n):
        o = Odometry(k * system.dt, traj.positions[k] + 0.05, traj.orientations[k], traj.angular[k], traj.linear[k],
                     "world", "base_link")
        t0 = time.perf_counter()
        core.on_odometry(o, 0.0)
        times.append((time.perf_counter() - t0) * 1e3)
    return {"controller": controller.name, "step_ms": stats(times[200:]), "compiles": core.compile_count()}


def echo_node_main():
    """`ros_latency.py --echo-node`: answer each odometry with a WrenchStamped carrying its stamp, nothing
    else - the floor that rclpy + Fast DDS between two Python processes set for any tracker."""
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.node import Node
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from eqtrack_ros.ros.process import run_nodes

    def build():
        node = Node("echo")
        qos = QoSProfile(depth=20, reliability=ReliabilityPolicy.RELIABLE)
        pub = node.create_publisher(WrenchStamped, "cmd_wrench", qos)

        def on_odom(msg):
            out = WrenchStamped()
            out.header.stamp = msg.header.stamp
            pub.publish(out)

        node.create_subscription(Odometry, "odom", on_odom, qos)
        return node

    return run_nodes("echo", build)


def rcl_floor(rate_hz, duration, far_cpu=None, rt_priority=0):
    """bench/rcl_floor.py's periodic round trip at rate_hz for `duration` s (a child process: it owns its rclpy);
    with far_cpu its echo runs on that CPU (the probe keeps this process's affinity, as the tracker's probe does),
    with rt_priority under SCHED_FIFO (as the tracker then)."""
    with tempfile.TemporaryDirectory() as tmp:
        out = Path(tmp) / "floor.json"
        subprocess.run([sys.executable, str(Path(__file__).with_name("rcl_floor.py")), "--steps",
                        str(int(duration * rate_hz)), "--rate", str(rate_hz), "--periodic-only", "--json", str(out)]
                       + ([] if far_cpu is None else ["--pin-echo", str(far_cpu)])
                       + (["--rt-echo", str(rt_priority)] if rt_priority else []),
                       check=True, stdout=subprocess.DEVNULL, env={**os.environ, "ROS_DOMAIN_ID": str(
                           random.SystemRandom().randint(1, 200))})
        return json.loads(out.read_text())


def bench_latency(system_name, rate_hz, duration, echo=False, log_bag="", tracker_executor="", probe="rcl",
                  tracker_params=(), far_cpu=None, rt_priority=0):
    """Odometry -> cmd_wrench round trips through a `tracker` process (or the echo node) at rate_hz.

    probe "rcl" (the default): this side is bench/rcl_floor.py's own probe (round_trips: raw rcl wait set, no
    executor), so the only difference from the floor is the tracker on the other side. probe "executor": the
    earlier measurement, this side's subscription on an rclpy executor thread beside the publishing thread (its
    wake-ups and GIL hand-overs are counted against the tracker)."""
    import rclpy
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    from diagnostic_msgs.msg import DiagnosticArray

    from eqtrack_ros.ros import convert
    from eqtrack_ros.bags import messages
    from eqtrack_ros.references.planned import planned_trajectory
    from eqtrack_ros.systems import make_system

    sys.path.insert(0, str(Path(__file__).parent))
    from rcl_floor import far_side, round_trips

    system = make_system(system_name)
    ctrl = controller_for(system_name)
    cmd = ([sys.executable, __file__, "--echo-node"] if echo else
           [str(BIN / "tracker"), "--ros-args", "-p", f"system:={system_name}", "-p", f"controller:={ctrl}"]
           + (["-p", f"log_bag:={log_bag}"] if log_bag else [])
           + [a for p in tracker_params for a in ("-p", p)])
    env = {**os.environ, **({"EQTRACK_EXECUTOR": tracker_executor} if tracker_executor else {})}
    tracker = subprocess.Popen(cmd, stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL, stdin=subprocess.DEVNULL,
                               env=env, preexec_fn=far_side(far_cpu, rt_priority))
    node = rclpy.create_node(f"latency_bench_{system_name}")
    reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    period = 1.0 / rate_hz
    n = int(duration * rate_hz)
    traj = planned_trajectory(system, seed=0, duration=duration + 5.0, sample_rate=1.0 / system.dt)
    stamps = [int(round(k * period * 1e9)) + 1 for k in range(n)]
    msgs = []
    for k in range(n):
        i = min(int(k * period / system.dt), len(traj.times) - 1)
        msgs.append(convert.odometry_msg(stamps[k], traj.positions[i], traj.orientations[i], traj.angular[i],
                                         traj.linear[i]))
    pub = node.create_publisher(Odometry, "odom", reliable)
    ref_pub = node.create_publisher(MultiDOFJointTrajectory, "reference", latched)
    diag_sub = node.create_subscription(DiagnosticArray, "diagnostics", lambda m: None, reliable)
    executor = None
    try:
        if probe == "rcl":
            sub = node.create_subscription(WrenchStamped, "cmd_wrench", lambda m: None, reliable)
            while node.count_subscribers("odom") == 0 or node.count_publishers("cmd_wrench") == 0:
                time.sleep(0.1)
            ref_pub.publish(convert.reference_msg(traj))
            time.sleep(10.0)  # let the tracker compile its control step for this reference
            index = {s: k for k, s in enumerate(stamps)}
            wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)
            rtt = round_trips(pub, sub, wait_set, msgs, lambda m: index.get(messages.time_ns(m.header.stamp)),
                              rate_hz, timeout=1.0)
            lat = [r * 1e3 for r in rtt if r is not None]
            missed = sum(1 for r in rtt if r is None or r > period)
            # which messages made the p99: periodic work in the tracker (diagnostics) shows as a period in these
            slow = sorted(int(i) for i in np.argsort([np.inf if r is None else r for r in rtt])[-max(1, n // 100):])
            answered = len(lat)
            diags = _take_all(diag_sub, node, _rclpy, wait_s=2.5)
        else:
            sent, got, diags = {}, {}, []
            node.destroy_subscription(diag_sub)
            node.create_subscription(DiagnosticArray, "diagnostics", lambda m: diags.append(m), reliable)
            node.create_subscription(WrenchStamped, "cmd_wrench", lambda m: got.setdefault(
                messages.time_ns(m.header.stamp), time.perf_counter()), reliable)
            # the subscription callbacks run on an executor thread, so receipt times are taken as messages arrive
            import threading

            from eqtrack_ros.ros.process import make_executor

            # rclpy's own executor on this side: a LeanExecutor spun in a thread beside this publishing thread
            # aborted once with heap corruption (malloc_consolidate) in this process
            executor = make_executor(default="single") if "EQTRACK_EXECUTOR" not in os.environ else make_executor()
            executor.add_node(node)
            threading.Thread(target=executor.spin, daemon=True).start()
            while node.count_subscribers("odom") == 0 or node.count_publishers("cmd_wrench") == 0:
                time.sleep(0.1)
            ref_pub.publish(convert.reference_msg(traj))
            time.sleep(10.0)
            t_start = time.perf_counter()
            for k in range(n):
                delay = t_start + k * period - time.perf_counter()
                if delay > 0:
                    time.sleep(delay)
                sent[stamps[k]] = time.perf_counter()
                pub.publish(msgs[k])
            time.sleep(1.0)
            lat = [(got[s] - t) * 1e3 for s, t in sent.items() if s in got]
            missed = sum(1 for s in sent if s not in got or (got[s] - sent[s]) > period)
            slow = []
            answered = len(lat)
    finally:
        tracker.send_signal(signal.SIGINT)
        tracker.wait(30)
        if executor is not None:
            executor.shutdown()
        node.destroy_node()
    last = {kv.key: kv.value for kv in diags[-1].status[0].values} if diags else {}
    inside = {k: float(last[k]) for k in ("latency_ms.p50", "latency_ms.p99", "latency_ms.max")
              if last.get(k)}  # the tracker's own on_odom time (its last 1000 answers)
    return {"rate_hz": rate_hz, "duration_s": duration, "controller": "echo" if echo else ctrl,
            "executor": tracker_executor or "default", "probe": probe, "tracker_params": list(tracker_params),
            "tracker_cpus": None if far_cpu is None else [far_cpu],
            "tracker_callback_ms": inside,
            "tracker_log_bag": bool(log_bag), "latency_ms": stats(lat),
            "missed_periods": missed, "odometry_sent": n, "answered": answered, "slowest_1pct": slow}


def _label(system, run):
    return f"{system}/{run['executor']}/{run['probe']} probe"


def _take_all(sub, node, _rclpy, wait_s):
    """Every message waiting on `sub`, after waiting up to wait_s for at least one more (no executor)."""
    from rcl_floor import take

    out, end = [], time.perf_counter() + wait_s
    wait_set = _rclpy.WaitSet(1, 0, 0, 0, 0, 0, node.context.handle)
    while time.perf_counter() < end:
        msg = take(wait_set, sub, 100_000_000)
        if msg is not None:
            out.append(msg)
    return out


def bench_rtf(system_name, tmp):
    out = Path(tmp) / f"{system_name}.json"
    ctrl = controller_for(system_name)
    cmd = [str(BIN / "closed_loop"), "--system", system_name, "--duration", "30", "--bag",
           str(Path(tmp) / f"{system_name}-bag"), "--json", str(out)] + ([] if ctrl == "policy" else ["--controller", ctrl])
    subprocess.run(cmd, check=True, stdout=subprocess.DEVNULL, cwd=tmp)
    s = json.loads(out.read_text())
    return {k: s[k] for k in ("controller", "real_time_factor", "wall_s", "steps", "latency_ms", "rms", "rms_settled",
                              "process_wall_s")}


def main():
    ap = argparse.ArgumentParser()
    ap.add_argument("--duration", type=float, default=60.0)
    ap.add_argument("--systems", nargs="+", default=["particle", "astrobee", "quadrotor"])
    ap.add_argument("--latency-systems", nargs="+", default=["quadrotor"])
    ap.add_argument("--skip", nargs="*", default=[], choices=["step", "latency", "rtf"])
    ap.add_argument("--echo", action="store_true",
                    help="also measure an rclpy echo node at 100 Hz (the transport + executor floor)")
    ap.add_argument("--echo-node", action="store_true", help=argparse.SUPPRESS)
    ap.add_argument("--json", default="")
    ap.add_argument("--executors", nargs="+", default=[""], choices=["", "lean", "single"],
                    help="latency: the tracker's $EQTRACK_EXECUTOR per run ('' = its default)")
    ap.add_argument("--probes", nargs="+", default=["rcl"], choices=["rcl", "executor"],
                    help="latency: this side of the round trip (bench_latency): the floor's own raw-rcl probe (default), "
                         "or the earlier executor-thread probe")
    ap.add_argument("--rounds", type=int, default=1,
                    help="latency: repeat (floor, every tracker run) this many times; ratios are per round, "
                         "p99_over_floor is their median")
    ap.add_argument("--tracker-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="latency: a tracker parameter for every run (repeatable), e.g. diagnostics_period:=1000.0")
    ap.add_argument("--pin", default="", metavar="PROBE:FAR",
                    help="latency: run this process (the probe) on CPU PROBE and the far side (the floor's echo, the "
                         "tracker) on CPU FAR, e.g. 0:1 (taskset-style pinning, the same for floor and tracker)")
    ap.add_argument("--rt-priority", type=int, default=0, metavar="PRIO",
                    help="latency: run the far side (the floor's echo and the tracker alike) under SCHED_FIFO at this "
                         "priority (1-99; needs CAP_SYS_NICE or an rtprio limit; 0: the default scheduler), as "
                         "`chrt -f PRIO ros2 run eqtrack_ros tracker` would (no gain: BENCHMARKS.md)")
    ap.add_argument("--no-floor", action="store_true", help="latency: skip the raw rcl floor (bench/rcl_floor.py)")
    ap.add_argument("--log-bag", action="store_true", help="latency: the tracker also records its bag (log_bag)")
    ap.add_argument("--rates", nargs="+", type=float, default=None,
                    help="latency: odometry rates [Hz] (default: the control rate and 100)")
    args = ap.parse_args()
    if args.echo_node:
        sys.exit(echo_node_main())
    os.environ["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 200))
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    far_cpu = None
    if args.pin:  # before any thread starts: rclpy's and jax's threads inherit it
        try:
            probe_cpu, far_cpu = (int(c) for c in args.pin.split(":"))
        except ValueError:
            ap.error(f"--pin takes PROBE:FAR CPU numbers, e.g. 0:1; got {args.pin!r}")
        os.sched_setaffinity(0, {probe_cpu})
    from eqtrack_ros.ros.process import enable_compile_cache, low_timer_slack, synchronous_dispatch

    enable_compile_cache()
    synchronous_dispatch()  # what every node executable runs with (run_nodes): the step is timed as the tracker runs it
    low_timer_slack()  # likewise: this process stands in for the sim (odometry out, commands in)
    res = {"machine": f"{platform.node()} {platform.machine()}, {os.cpu_count()} cores", "pin": args.pin or None,
           "rt_priority": args.rt_priority or None,
           "load_average_start": os.getloadavg(), "started": time.strftime("%Y-%m-%d %H:%M:%S UTC", time.gmtime())}
    if "step" not in args.skip:
        res["step"] = {s: bench_step(s) for s in args.systems}
        print(json.dumps(res["step"], indent=1), flush=True)
    if "latency" not in args.skip:
        import rclpy

        from eqtrack_ros.systems import make_system

        rclpy.init()
        try:
            # rounds: the floor, then every tracker configuration, then the floor's ratio for that round. On a
            # shared VM the tails drift between minutes (floor p99 1.7-3.2 ms across one session), so the ratio is
            # taken against the floor measured next to it, and the median over rounds is reported
            res["latency"], res["rounds"] = {}, []
            for r_i in range(args.rounds):
                floor = None if args.no_floor else rcl_floor(100.0, args.duration, far_cpu, args.rt_priority)
                runs = {}
                for s in args.latency_systems:
                    control_rate = 1.0 / make_system(s).dt
                    rates = sorted(set(args.rates) if args.rates else {control_rate, 100.0})
                    with tempfile.TemporaryDirectory() as tmp:
                        runs[s] = [bench_latency(s, r, args.duration, tracker_executor=e, probe=pr,
                                                 log_bag=str(Path(tmp) / f"{s}-{r:g}-{e}-{pr}")
                                                 if args.log_bag else "", tracker_params=args.tracker_param,
                                                 far_cpu=far_cpu, rt_priority=args.rt_priority)
                                   for r in rates for e in args.executors for pr in args.probes]
                    res["latency"].setdefault(s, []).extend(runs[s])
                    print(json.dumps(runs[s], indent=1), flush=True)
                if floor is not None:  # the transport floor at 100 Hz, and each run's p99 over it
                    fp99 = floor["runs"][-1]["round_trip_ms"]["p99"]
                    ratios = {_label(s, r): r["latency_ms"]["p99"] / fp99
                              for s, rs in runs.items() for r in rs if r["rate_hz"] == 100.0}
                    res["rounds"].append({"rcl_floor_100hz": floor, "p99_over_floor": ratios})
                    print(json.dumps(res["rounds"][-1], indent=1), flush=True)
            if res["rounds"]:
                labels = res["rounds"][0]["p99_over_floor"]
                res["p99_over_floor"] = {k: float(np.median([r["p99_over_floor"][k] for r in res["rounds"]]))
                                         for k in labels}
                res["p99_over_floor_rounds"] = {k: [r["p99_over_floor"][k] for r in res["rounds"]] for k in labels}
                print(json.dumps({"p99_over_floor (median over rounds)": res["p99_over_floor"]}, indent=1), flush=True)
            if args.echo:
                res["latency_echo"] = bench_latency(args.latency_systems[0], 100.0, args.duration, echo=True)
                print(json.dumps(res["latency_echo"], indent=1), flush=True)
        finally:
            rclpy.shutdown()
    if "rtf" not in args.skip:
        with tempfile.TemporaryDirectory() as tmp:
            res["lockstep"] = {s: bench_rtf(s, tmp) for s in args.systems}
        print(json.dumps(res["lockstep"], indent=1), flush=True)
    res["load_average_end"] = os.getloadavg()
    text = json.dumps(res, indent=2)
    if args.json:
        Path(args.json).write_text(text + "\n")
    print(text)


if __name__ == "__main__":
    main()
