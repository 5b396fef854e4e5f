"""Position error over time windows, per seed, for a seeds dir (nominal plant)."""
import sys, json
import numpy as np
from pathlib import Path
from eqtrack_ros.evaluation.protocol import evaluate_policies, seed_policy_paths
from eqtrack_ros.systems import make_system
system = make_system(sys.argv[1])
paths = seed_policy_paths(sys.argv[2])
plant = sys.argv[3] if len(sys.argv) > 3 else "nominal"
ev = evaluate_policies(system, paths, n=int(sys.argv[4]) if len(sys.argv) > 4 else 10, plant=plant)
sq = ev.sq["position_cm"]  # (seeds, n, T)
t = ev.times
for lo, hi in [(0, 5), (5, 10), (10, 20), (20, 40), (40, 70), (70, 100)]:
    m = (t >= lo) & (t < hi)
    print(f"{lo:3d}-{hi:3d} s", " ".join(f"{np.sqrt(sq[k][:, m].mean()):7.3f}" for k in range(sq.shape[0])))
