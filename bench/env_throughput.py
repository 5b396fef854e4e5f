"""Batched tracking-MDP step throughput per system (issue 2 benchmark; numbers go to BENCHMARKS.md).

Runs `envs` environments of each system's full-reduction variant (and optionally the baseline)
for `steps` jitted steps with a = 0, after a warm-up run that compiles; reports the median of
`repeats` timed runs in env-steps per second.

    .venv/bin/python bench/env_throughput.py [--envs 2048] [--steps 200] [--repeats 5]
"""

from __future__ import annotations

import argparse
import json
import os
import platform
import statistics
import time

import jax
import jax.numpy as jnp

from eqtrack_ros.quotients import FULL_REDUCTION
from eqtrack_ros.tracking import TrackingEnv


def measure(system: str, variant: str, envs: int, steps: int, repeats: int) -> dict:
    env = TrackingEnv(system, variant)

    @jax.jit
    def run(key):
        obs, state = jax.vmap(env.reset)(jax.random.split(key, envs))

        def body(carry, k):
            state, acc = carry
            action = jnp.zeros((envs, env.action_size))
            obs, state, r, done, _ = jax.vmap(env.step)(jax.random.split(k, envs), state, action)
            return (state, acc + r.sum()), None

        (state, acc), _ = jax.lax.scan(body, (state, 0.0), jax.random.split(key, steps))
        return acc

    t0 = time.perf_counter()
    run(jax.random.PRNGKey(0)).block_until_ready()
    compile_s = time.perf_counter() - t0
    times, cpu = [], []
    for i in range(repeats):
        t0, c0 = time.perf_counter(), time.process_time()
        run(jax.random.PRNGKey(i + 1)).block_until_ready()
        times.append(time.perf_counter() - t0)
        cpu.append(time.process_time() - c0)
    med = statistics.median(times)
    return {
        "system": system,
        "variant": variant,
        "envs": envs,
        "steps": steps,
        "compile_s": round(compile_s, 2),
        "median_s": round(med, 4),
        "env_steps_per_s": round(envs * steps / med),
        # CPU seconds over all threads: comparable across runs even when other work shares the cores
        "env_steps_per_cpu_s": round(envs * steps / statistics.median(cpu)),
        "load_avg_1min": round(os.getloadavg()[0], 2),
    }


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--envs", type=int, default=2048)
    ap.add_argument("--steps", type=int, default=200)
    ap.add_argument("--repeats", type=int, default=5)
    ap.add_argument("--baseline", action="store_true", help="also measure each system's baseline variant")
    args = ap.parse_args()
    print(f"machine: {platform.machine()}, {os.cpu_count()} cpus, jax {jax.__version__} on {jax.devices()[0].platform}")
    for system, variant in FULL_REDUCTION.items():
        for v in [variant] + (["baseline"] if args.baseline else []):
            print(json.dumps(measure(system, v, args.envs, args.steps, args.repeats)))


if __name__ == "__main__":
    main()
