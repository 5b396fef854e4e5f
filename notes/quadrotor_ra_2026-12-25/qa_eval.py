"""Trial evaluation: quadrotor policy files on nominal, realistic and mass 0.7 (evaluate protocol, 20 x 100 s)."""
import sys, json, numpy as np
from eqtrack_ros.systems import make_system
from eqtrack_ros.evaluation.protocol import evaluate_policies
from eqtrack_ros.evaluation.robustness import axis_model
system = make_system(sys.argv[1])
files = sys.argv[2:]
out = {}
for name, plant in [("nominal", "nominal"), ("realistic", "realistic"), ("mass0.7", axis_model(system, "mass", 0.7)),
                    ("lag0.1", axis_model(system, "lag", 0.1))]:
    ev = evaluate_policies(system, files, plant=plant)
    t = ev.times; sq = ev.sq["position_cm"]
    for i, f in enumerate(files):
        full = float(np.sqrt(np.nanmean(sq[i]))); st = float(np.sqrt(np.nanmean(sq[i][:, t >= 10])))
        div = int(ev.diverged()[i])
        print(f"{name:9s} {f}: full {full:.3f} settled {st:.4f} diverged {div}", flush=True)
