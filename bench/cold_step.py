"""The tracker's control path with a gap before each message: how much of the in-node callback time is cold caches.

    XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \
      .venv/bin/python bench/cold_step.py [--system quadrotor] [--steps 2000] [--gaps 0 0.001 0.003 0.01 -0.01] [--json F]
                                          [--stages]

Per step, in one process, no ROS graph: parse the odometry's CDR bytes (tracker.wire.parse_odometry), the control
step (TrackerCore.on_odometry), serialise the commands (convert.RotorCDR / WrenchStampedCDR) — what the tracker's
odometry callback runs — after sleeping `gap` s (a negative gap: busy-wait |gap| s instead). Also a trivial jitted
function (a * 2 on 20 floats) with the same gaps: the cost of any JAX call whose code is no longer in cache.
Numbers for BENCHMARKS.md ("the tracker's hot path against the rcl floor"), never pass/fail.
"""

from __future__ import annotations

import argparse
import json
import time

import numpy as np


def _wait(gap: float):
    if gap > 0:
        time.sleep(gap)
    elif gap < 0:
        end = time.perf_counter() - gap
        while time.perf_counter() < end:
            pass


def _stats(ms):
    ms = np.asarray(ms[len(ms) // 10:])  # after a warm-up tenth
    return {"p50": float(np.percentile(ms, 50)), "p99": float(np.percentile(ms, 99))}


STAGES = ("parse", "checks", "input", "mode", "window", "jit_step", "to_host", "result", "serialise")


def _stages(system, controller, traj, data, rotors, wrench, gap, steps):
    """The parts of the odometry callback, each timed (ms p50 / p99) after `gap`: what TrackerCore.on_odometry does
    while tracking, step by step, through its internals (a diagnosis, not the code path itself)."""
    from eqtrack_ros.tracker.core import TrackerCore
    from eqtrack_ros.tracker.inputs import Command
    from eqtrack_ros.tracker.wire import parse_odometry

    core = TrackerCore(system, controller)
    core.set_reference(traj)
    t = {k: [] for k in STAGES}
    pc, m = time.perf_counter, system.action_dim
    for k in range(steps):
        _wait(gap)
        t0 = pc()
        odom = parse_odometry(data[k])
        t1 = pc()
        core.odometry_problem(odom)
        t2 = pc()
        v = core._step_input(odom.position, odom.orientation, odom.angular, odom.linear)
        t3 = pc()
        core.desired_mode(odom.stamp)
        tau = np.float32(odom.stamp - core.trajectory.start)
        t4 = pc()
        window = core._packed.window(tau)
        t5 = pc()
        result = core._track_step(window, tau, v)
        t6 = pc()
        out = np.asarray(result, np.float64)
        t7 = pc()
        u = np.clip(out[:m], core.lower, core.upper)
        _ = out[m + 6] > 0.5 and np.isfinite(out).all()
        cmd = Command(odom.stamp, u, out[m:m + 3], out[m + 3:m + 6], "tracking", odom.stamp_ns)
        t8 = pc()
        if rotors is not None:  # both command messages, as TrackerNode.publish builds them
            rotors.serialize(cmd.u)
        wrench.serialize(cmd)
        t9 = pc()
        for key, a, b in zip(STAGES, (t0, t1, t2, t3, t4, t5, t6, t7, t8), (t1, t2, t3, t4, t5, t6, t7, t8, t9)):
            t[key].append((b - a) * 1e3)
    row = {"gap_s": gap, **{key: _stats(v) for key, v in t.items()}}
    print(f"gap {gap:+.3f} s: " + "  ".join(f"{key} {row[key]['p50']:.3f}/{row[key]['p99']:.3f}" for key in STAGES)
          + f"  sum of p50 {sum(row[key]['p50'] for key in STAGES):.3f} (ms p50/p99)", flush=True)
    return row


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--system", default="quadrotor")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--gaps", type=float, nargs="+", default=[0.0, 0.001, 0.003, 0.01, -0.01])
    ap.add_argument("--json", default="")
    ap.add_argument("--stages", action="store_true",
                    help="time the control step's parts instead (TrackerCore.on_odometry taken apart: input checks, "
                         "reference window, jitted step, result handling), at each gap")
    args = ap.parse_args()

    import jax
    from rclpy.serialization import serialize_message

    from eqtrack_ros.references.planned import planned_trajectory
    from eqtrack_ros.ros import convert
    from eqtrack_ros.ros.process import low_timer_slack, synchronous_dispatch
    from eqtrack_ros.tracker.core import TrackerCore, make_tracker_controller
    from eqtrack_ros.tracker.wire import parse_odometry

    synchronous_dispatch()
    low_timer_slack()  # as the node executables run
    system, controller = make_tracker_controller(args.system, "policy")
    traj = planned_trajectory(system, seed=0, duration=args.steps * system.dt + 5.0)
    data = [serialize_message(convert.odometry_msg(int(round(k * system.dt * 1e9)) + 1, traj.positions[k] + 0.05,
                                                   traj.orientations[k], traj.angular[k], traj.linear[k]))
            for k in range(args.steps)]
    wrench = convert.WrenchStampedCDR("base_link")
    rotors = convert.RotorCDR(system.action_dim, system.actuator_label) if not system.wrench_input else None
    trivial = jax.jit(lambda a: a * 2.0)
    a20 = np.zeros(20, np.float32)
    np.asarray(trivial(a20))
    res = {"system": args.system, "controller": controller.name, "steps": args.steps,
           "load_average_start": list(__import__("os").getloadavg()), "gaps": []}
    if args.stages:
        res["stages"] = [_stages(system, controller, traj, data, rotors, wrench, gap, args.steps) for gap in args.gaps]
        if args.json:
            with open(args.json, "w") as fh:
                json.dump(res, fh, indent=1)
        return
    for gap in args.gaps:
        core = TrackerCore(system, controller)
        core.set_reference(traj)
        t = {"parse": [], "step": [], "serialise": [], "callback": [], "trivial_jit": []}
        for k in range(args.steps):
            _wait(gap)
            t0 = time.perf_counter()
            odom = parse_odometry(data[k])
            t1 = time.perf_counter()
            cmd, _ = core.on_odometry(odom, k * system.dt)
            t2 = time.perf_counter()
            if rotors is not None:
                rotors.serialize(cmd.u)
            wrench.serialize(cmd)
            t3 = time.perf_counter()
            for key, x, y in (("parse", t0, t1), ("step", t1, t2), ("serialise", t2, t3), ("callback", t0, t3)):
                t[key].append((y - x) * 1e3)
        for k in range(args.steps):
            _wait(gap)
            t0 = time.perf_counter()
            np.asarray(trivial(a20))
            t["trivial_jit"].append((time.perf_counter() - t0) * 1e3)
        row = {"gap_s": gap, **{k: _stats(v) for k, v in t.items()}}
        res["gaps"].append(row)
        print(f"gap {gap:+.3f} s: " + "  ".join(f"{k} {v['p50']:.3f}/{v['p99']:.3f}" for k, v in row.items()
                                               if k != "gap_s") + "  (ms p50/p99)", flush=True)
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(res, fh, indent=1)


if __name__ == "__main__":
    main()
