"""The tracker's control path with a gap before each message: how much of the in-node callback time is cold caches.

    XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \
      .venv/bin/python bench/cold_step.py [--system quadrotor] [--steps 2000] [--gaps 0 0.001 0.003 0.01 -0.01] [--json F]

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


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--system", default="quadrotor")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--gaps", type=float, nargs="+", default=[0.0, 0.001, 0.003, 0.01, -0.01])
    ap.add_argument("--json", default="")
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
