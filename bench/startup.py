"""Start-up time of the node executables and of a whole flight (issue 16 §4): numbers, never pass/fail.

  .venv/bin/python bench/startup.py [--repeat 3] [--only tracker,nodes,closed_loop,demo] [--json OUT]
                                    [--system quadrotor]

Every figure is wall time from the process being started (Popen) to the line its node logs when it is ready,
read from its output as it comes:
  tracker      -> "tracking with ...": logged after the controller is built and its control step, tracking
                  step and feasibility check are compiled, i.e. the first command it could publish (an
                  odometry message arriving then is answered at once). Cold: a fresh, empty compile cache
                  ($EQTRACK_JAX_CACHE, see docs/startup.md) for each run; warm: a cache the previous run filled.
  reference    -> "published N points" (planned, converted, published)
  recorder     -> "recording the other topics once reference has a message" (bag open, first subscription)
  sim          -> "starting at": the sim waits for a publisher of its command topic, which this script
                  provides (one rclpy node), and for nothing else (no reference, no tracker, no readers)
  closed_loop  -> `closed_loop --system S --duration 5` end to end, and when each node's ready line appeared
                  (its log's ROS timestamp minus the start)
  demo         -> `make demo` end to end (30 s of flight and the plot), warm cache
Median of --repeat runs; the 1-minute load average is recorded before every run (a figure taken above ~3 on
the 2-core development machine is not representative: docs/startup.md). CPU seconds (user + sys of the
child) are recorded next to each wall figure: contention stretches wall time far more than CPU time.
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import re
import resource
import shutil
import signal
import statistics
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def load() -> float:
    return round(os.getloadavg()[0], 2)


def child_cpu() -> float:
    r = resource.getrusage(resource.RUSAGE_CHILDREN)
    return r.ru_utime + r.ru_stime


def until_line(cmd, pattern, env, timeout=300.0, stop=True):
    """Start cmd; seconds until a line of its output matches pattern (None on timeout/exit), its CPU seconds."""
    cpu0, t0 = child_cpu(), time.monotonic()
    proc = subprocess.Popen(cmd, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                            env=env, text=True, cwd=ROOT)
    found = threading.Event()
    hit = [None]
    tail = []

    def read():
        for line in proc.stdout:
            tail.append(line)
            del tail[:-20]
            if hit[0] is None and re.search(pattern, line):
                hit[0] = time.monotonic() - t0
                found.set()
        found.set()

    reader = threading.Thread(target=read, daemon=True)
    reader.start()
    found.wait(timeout)
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
        try:
            proc.wait(20)
        except subprocess.TimeoutExpired:
            proc.kill()
            proc.wait()
    reader.join(5)
    if hit[0] is None:
        print("".join(tail), file=sys.stderr)
    return hit[0], child_cpu() - cpu0


def env_with(cache: Path | None) -> dict:
    env = dict(os.environ)
    env["EQTRACK_JAX_CACHE"] = "" if cache is None else str(cache)
    env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    env.setdefault("XLA_FLAGS", "--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1")
    env["PYTHONUNBUFFERED"] = "1"
    return env


def summary(runs):
    walls = [r["wall_s"] for r in runs if r["wall_s"] is not None]
    return {"median_s": statistics.median(walls) if walls else None,
            "cpu_median_s": statistics.median(r["cpu_s"] for r in runs),
            "runs": runs}


def bench_tracker(system, repeat, work):
    cmd = [str(BIN / "tracker"), "--ros-args", "-p", f"system:={system}"]
    out = {}
    for label in ("cold", "warm"):
        runs = []
        for i in range(repeat):
            cache = work / f"tracker-cache-{i}"
            if label == "cold":
                shutil.rmtree(cache, ignore_errors=True)
            la = load()
            wall, cpu = until_line(cmd, r"tracking with ", env_with(cache))
            runs.append({"wall_s": wall, "cpu_s": round(cpu, 3), "load1": la})
            print(f"tracker {label}: {wall} s (cpu {cpu:.2f} s, load {la})", flush=True)
        out[label] = summary(runs)
    return out


def bench_nodes(system, repeat, work, cache):
    env = env_with(cache)
    out = {}
    specs = {
        "reference": ([str(BIN / "reference"), "--ros-args", "-p", f"system:={system}", "-p", "duration:=5.0",
                       "-p", "start_time:=0.0"], r"published \d+ points"),
        "recorder": (None, r"recording the other topics"),
        "sim": ([str(BIN / "sim"), "--ros-args", "-p", f"system:={system}", "-p", "wait_for_reference:=false",
                 "-p", "wait_for_tracker:=false", "-p", "min_subscribers:=0", "-p", "min_clock_subscribers:=0",
                 "-p", "min_command_subscribers:=0", "-p", "lockstep_timeout:=100.0"], r"starting at"),
    }
    helper = None
    if "sim" in specs:  # a publisher of the sim's command topic (it waits for one)
        helper = subprocess.Popen([sys.executable, "-c", HELPER, system], env=env, stdin=subprocess.DEVNULL)
    try:
        for name, (cmd, pattern) in specs.items():
            runs = []
            for i in range(repeat):
                if name == "recorder":
                    bag = work / f"rec-{time.monotonic_ns()}"
                    cmd = [sys.executable, "-m", "eqtrack_ros.ros.recorder", str(bag), "--system", system,
                           "--start-after", "reference"]  # as closed_loop starts it
                la = load()
                wall, cpu = until_line(cmd, pattern, env)
                runs.append({"wall_s": wall, "cpu_s": round(cpu, 3), "load1": la})
                print(f"{name} (warm): {wall} s (cpu {cpu:.2f} s, load {la})", flush=True)
            out[name] = summary(runs)
    finally:
        if helper is not None:
            helper.send_signal(signal.SIGINT)
            try:
                helper.wait(20)
            except subprocess.TimeoutExpired:
                helper.kill()
                helper.wait()
    return out


HELPER = r"""
import sys, rclpy
from std_msgs.msg import Float64MultiArray
from geometry_msgs.msg import WrenchStamped
rclpy.init()
node = rclpy.create_node("startup_bench_commands")
node.create_publisher(Float64MultiArray, "cmd_rotor_thrusts", 10)
node.create_publisher(WrenchStamped, "cmd_wrench", 10)
try:
    rclpy.spin(node)
except BaseException:
    pass
"""

STAMP = re.compile(r"\[(\d+\.\d+)\] \[(\w+)\]: (.*)")
READY = {"tracker": "tracking with ", "reference": "published ", "recorder": "recording the other topics",
         "sim": "starting at"}


def bench_closed_loop(system, repeat, work, cache):
    runs = []
    for i in range(repeat):
        bag = work / f"cl-{i}-{time.monotonic_ns()}"
        la = load()
        cpu0, t_start = child_cpu(), time.time()
        t0 = time.monotonic()
        proc = subprocess.run([str(BIN / "closed_loop"), "--system", system, "--duration", "5", "--bag", str(bag),
                               "--json", str(bag) + ".json"], env=env_with(cache), cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        wall = time.monotonic() - t0
        if proc.returncode != 0:
            print(proc.stdout[-3000:], file=sys.stderr)
        ready = {}
        for name in READY:
            log = Path(str(bag) + ".logs") / f"{name}.log"
            if log.is_file():
                for line in log.read_text(errors="replace").splitlines():
                    m = STAMP.search(line)
                    if m and READY[name] in m.group(3):
                        ready[name] = round(float(m.group(1)) - t_start, 2)
                        break
        flight = json.loads(Path(str(bag) + ".json").read_text()) if proc.returncode == 0 else {}
        runs.append({"wall_s": round(wall, 2), "cpu_s": round(child_cpu() - cpu0, 2), "load1": la, "ready_s": ready,
                     "rc": proc.returncode, "steps": flight.get("steps")})
        print(f"closed_loop 5 s: {wall:.1f} s (ready {ready}, load {la})", flush=True)
    return summary(runs)


def bench_demo(repeat, cache):
    runs = []
    for i in range(repeat):
        la = load()
        cpu0, t0 = child_cpu(), time.monotonic()
        proc = subprocess.run(["make", "demo", f"VENV={BIN.parent}", "-o", f"{BIN.parent}/.stamp"], env=env_with(cache), cwd=ROOT,
                              stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        wall = time.monotonic() - t0
        if proc.returncode != 0:
            print(proc.stdout[-3000:], file=sys.stderr)
        runs.append({"wall_s": round(wall, 2), "cpu_s": round(child_cpu() - cpu0, 2), "load1": la,
                     "rc": proc.returncode})
        print(f"make demo: {wall:.1f} s (load {la})", flush=True)
    return summary(runs)


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--system", default="quadrotor")
    ap.add_argument("--repeat", type=int, default=3)
    ap.add_argument("--only", default="tracker,nodes,closed_loop,demo")
    ap.add_argument("--json", default="")
    ap.add_argument("--demo-repeat", type=int, default=0, help="make demo runs (default: --repeat)")
    args = ap.parse_args()
    only = set(args.only.split(","))
    work = Path(tempfile.mkdtemp(prefix="eqtrack-startup-"))
    cache = work / "cache"  # warm runs: filled by a first, unrecorded closed_loop flight
    out = {"machine": f"{platform.node()} {platform.machine()} {os.cpu_count()} cpus", "python": platform.python_version(),
           "repeat": args.repeat, "system": args.system, "load1_start": load()}
    try:
        if "tracker" in only:
            out["tracker"] = bench_tracker(args.system, args.repeat, work)
        if only & {"nodes", "closed_loop", "demo"}:
            print("warming the cache with one 1 s closed_loop flight ...", flush=True)
            subprocess.run([str(BIN / "closed_loop"), "--system", args.system, "--duration", "1", "--bag",
                            str(work / "warmup")], env=env_with(cache), cwd=ROOT, stdout=subprocess.DEVNULL,
                           stderr=subprocess.DEVNULL)
        if "nodes" in only:
            out["nodes"] = bench_nodes(args.system, args.repeat, work, cache)
        if "closed_loop" in only:
            out["closed_loop_5s"] = bench_closed_loop(args.system, args.repeat, work, cache)
        if "demo" in only:
            out["make_demo"] = bench_demo(args.demo_repeat or args.repeat, cache)
    finally:
        out["load1_end"] = load()
        shutil.rmtree(work, ignore_errors=True)
    text = json.dumps(out, indent=1)
    if args.json:
        Path(args.json).write_text(text + "\n")
    print(json.dumps({k: (v if not isinstance(v, dict) else
                          {kk: vv.get("median_s") if isinstance(vv, dict) else vv for kk, vv in v.items()})
                      for k, v in out.items()}, indent=1))


if __name__ == "__main__":
    main()
