"""Grid-search the analytic controllers' gains on a tuning set of references (not the evaluation seed).

    .venv/bin/python bench/tune_controllers.py [--system S] [--trajectories 10] [--duration 100] [--seed 1000]
        [--plant NAME|FILE] [--grid-scale 0.25 0.5 ...]

--plant tunes on a model-mismatch plant (plants/; e.g. the `realistic` set, whose motor lag and command delay
make the nominally tuned quadrotor gains diverge): the fair analytic baseline there is a re-tuned one.
--grid-scale multiplies every grid's omega_p and omega_R values by each factor (a wider, lower-gain grid).

All gain combinations of a system run through one compiled rollout (the gains are the "seed" axis of
protocol.rollout, one call per gain set). Prints a markdown table per system sorted by full-horizon position
RMS and the winner; copy it into controllers.DEFAULT_GAINS. Selection rule: among gain sets that never
diverged, those within TOLERANCE (5 %) of the lowest full-horizon position RMS are candidates (position is
the Table I column the goals compare); of these the one with the lowest sum of the other full-horizon
RMS columns, each divided by its best value on the grid, wins. Results are recorded in BENCHMARKS.md, section "Evaluation".
"""

from __future__ import annotations

import argparse
import itertools
import time

import jax
import jax.numpy as jnp
import numpy as np

from eqtrack_ros import controllers
from eqtrack_ros.evaluation import protocol
from eqtrack_ros.systems import make_system

TOLERANCE = 0.05
GRIDS = {
    "particle": {"omega_p": [0.5, 1.0, 1.5, 2.0, 3.0, 4.0, 6.0], "zeta_p": [0.7, 1.0], "omega_R": [0.0], "zeta_R": [1.0]},
    "astrobee": {"omega_p": [0.5, 0.8, 1.2, 1.6, 2.4], "zeta_p": [0.7, 1.0], "omega_R": [0.5, 1.0, 2.0, 4.0], "zeta_R": [1.0]},
    "quadrotor": {"omega_p": [2.0, 3.0, 4.0, 6.0, 8.0], "zeta_p": [0.7, 1.0], "omega_R": [8.0, 12.0, 20.0, 30.0], "zeta_R": [1.0]},
}


def tune(system_name: str, n: int, duration: float, seed: int, plant=None, scales=(1.0,)):
    system = make_system(system_name)
    grid = dict(GRIDS[system_name])
    for k in ("omega_p", "omega_R"):
        grid[k] = sorted({round(v * f, 6) for v in grid[k] for f in scales})
    combos = list(itertools.product(*grid.values()))
    params = jnp.asarray(combos, jnp.float32)  # (configs, 4)
    name = controllers.controller_names(system)[0]
    build = controllers._REGISTRY[system_name][name]

    def command(p, s):
        return build(system, controllers.Gains(p[0], p[1], p[2], p[3])).command(s)

    t0 = time.perf_counter()
    ev = protocol.run(system, name, command, params, [str(c) for c in combos], n, duration, seed, plant=plant)
    elapsed = time.perf_counter() - t0
    full, settled = ev.seed_rms(False), ev.seed_rms(True)
    diverged = ev.diverged() > 0  # a NaN error counts too
    order = np.argsort(np.where(diverged, np.inf, full["position_cm"]))
    fields = protocol.fields_for(system)
    print(f"\n### {system_name} `{name}`: {len(combos)} gain sets x {n} references x {duration:.0f} s "
          f"(seed {seed}, plant {plant or 'nominal'}), {elapsed:.1f} s\n")
    print("| omega_p | zeta_p | omega_R | zeta_R | " + " | ".join(f"{protocol.LABELS[f]} full" for f in fields)
          + " | r [cm] settled | diverged |")
    print("|" + "---|" * (6 + len(fields)))
    for i in order:
        c = combos[i]
        cells = " | ".join(f"{full[f][i]:.3g}" for f in fields)
        print(f"| {c[0]:g} | {c[1]:g} | {c[2]:g} | {c[3]:g} | {cells} | {settled['position_cm'][i]:.3g} | {bool(diverged[i])} |")
    others = [f for f in fields if f != "position_cm"]
    if diverged.all():
        print("\nbest: none (every gain set diverged)")
        return None
    norm = sum(full[f] / np.min(full[f][~diverged]) for f in others)
    cand = (~diverged) & (full["position_cm"] <= (1 + TOLERANCE) * np.min(full["position_cm"][~diverged]))
    best = combos[int(np.argmin(np.where(cand, norm, np.inf)))]
    print(f"\nbest: Gains(omega_p={best[0]:g}, zeta_p={best[1]:g}, omega_R={best[2]:g}, zeta_R={best[3]:g})")
    return best


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--system", choices=list(GRIDS), help="default: all")
    ap.add_argument("--trajectories", type=int, default=10)
    ap.add_argument("--duration", type=float, default=100.0)
    ap.add_argument("--seed", type=int, default=1000, help="tuning references (evaluation uses seed 0)")
    ap.add_argument("--plant", help="plant set or YAML file (plants/) to tune on (default: the nominal model)")
    ap.add_argument("--grid-scale", type=float, nargs="+", default=[1.0],
                    help="factors applied to every grid's omega_p and omega_R values (default 1)")
    a = ap.parse_args()
    print(f"jax {jax.__version__}, devices {jax.devices()}")
    for s in [a.system] if a.system else list(GRIDS):
        tune(s, a.trajectories, a.duration, a.seed, a.plant, tuple(a.grid_scale))


if __name__ == "__main__":
    main()
