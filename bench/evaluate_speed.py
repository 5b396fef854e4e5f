"""Evaluation speed: 20 references x S seeds x 100 s per system (one compiled program, called once per seed).

    .venv/bin/python bench/evaluate_speed.py [--seeds 10] [--trajectories 20] [--duration 100] [--repeats 3]

For each system: the analytic controller (S = 1) and a policy with S seeds. The policy is the shipped
full-reduction policy (policies/<system>/<variant>.json) replicated S times when it exists, else an
untrained policy of the shipped architecture (64, 64, 64) -- a seed costs the same whatever its weights.
Reports the wall time of the whole `evaluate` call (reference generation + feasibility screening +
compile + rollout, what `eqtrack evaluate` costs) and, separately, compile and rollout time; the rollout
time is the median of --repeats runs of the compiled program. Numbers go to BENCHMARKS.md "## Evaluation".
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import tempfile
import time
from pathlib import Path

import jax
import numpy as np

from eqtrack_ros.evaluation import protocol
from eqtrack_ros.controllers import make_controller
from eqtrack_ros.policy import default_policy_path, load_policy, save_policy
from eqtrack_ros.variants import full_reduction, get_variant
from eqtrack_ros.systems import make_system


def policy_paths(system, seeds: int, tmp: Path):
    variant = full_reduction(system.name)
    shipped = default_policy_path(system.name, variant)
    if shipped.is_file():
        load_policy(shipped, system)
        return [shipped] * seeds, f"shipped {shipped.name} x {seeds}"
    v = get_variant(system.name, variant)
    rng = np.random.default_rng(0)
    sizes = [v.obs_size, 64, 64, 64, system.action_dim]
    layers = [(0.1 * rng.normal(size=(a, b)), np.zeros(b)) for a, b in zip(sizes[:-1], sizes[1:])]
    p = save_policy(tmp / f"{system.name}_untrained", system, v, layers, np.zeros(system.action_dim),
                    np.zeros(v.obs_size), np.ones(v.obs_size), hidden=(64, 64, 64))
    return [p] * seeds, f"untrained (64,64,64) x {seeds}"


def timed(fn, repeats):
    """Whole-call wall time of the first call, and the median rollout time over `repeats` calls."""
    t0 = time.perf_counter()
    ev = fn()
    first = time.perf_counter() - t0
    runs = [ev.info["run_s"]] + [fn().info["run_s"] for _ in range(repeats - 1)]
    return ev, first, statistics.median(runs)


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=int, default=10)
    ap.add_argument("--trajectories", type=int, default=20)
    ap.add_argument("--duration", type=float, default=100.0)
    ap.add_argument("--repeats", type=int, default=3)
    ap.add_argument("--system", action="append")
    a = ap.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} CPUs, jax {jax.__version__} {jax.devices()[0].platform}")
    print(f"{a.trajectories} references x {a.duration:.0f} s; rollout = median of {a.repeats}\n")
    print("| system | controller | seeds | steps | evaluate call [s] | compile [s] | rollout [s] | env-steps/s |")
    print("|---|---|---|---|---|---|---|---|")
    with tempfile.TemporaryDirectory() as tmp:
        for name in a.system or ["particle", "astrobee", "quadrotor"]:
            s = make_system(name)
            steps = int(round(a.duration / s.dt))
            ctrl = make_controller(s)
            paths, what = policy_paths(s, a.seeds, Path(tmp))
            cases = [
                (ctrl.name, 1, lambda: protocol.evaluate_controller(ctrl, a.trajectories, a.duration)),
                (f"policy ({what})", a.seeds,
                 lambda: protocol.evaluate_policies(s, paths, a.trajectories, a.duration)),
            ]
            for label, seeds, fn in cases:
                ev, first, run = timed(fn, a.repeats)
                rate = seeds * a.trajectories * steps / run
                print(f"| {name} | {label} | {seeds} | {steps} | {first:.1f} | {ev.info['compile_s']:.1f} | "
                      f"{run:.2f} | {rate / 1e6:.2f} M |", flush=True)


if __name__ == "__main__":
    main()
