"""The training return (bounds.particle_reward_optimum's objective, 10 s, gamma 0.99) of the lr->0 particle
policies, as notes/particle_2026-12-25/objectives.py measured the earlier ones.
Run: PYTHONPATH=. .venv/bin/python notes/particle_2026-12-25b/objectives.py DIR_WITH_<variant>/seed_k.json"""
import json
import sys

import numpy as np

from eqtrack_ros.evaluation.bounds import particle_reward_optimum
from eqtrack_ros.evaluation.protocol import seed_policy_paths
from eqtrack_ros.policy import load_policy
from eqtrack_ros.systems import make_system

system = make_system("particle")
root = sys.argv[1] if len(sys.argv) > 1 else "policies/particle"
cmds = {}
for v in ("tr3xr3", "tr3"):
    for p in seed_policy_paths(f"{root}/{v}"):
        cmds[f"{v}:{p.stem}"] = load_policy(p, system).controller(system).command
r = particle_reward_optimum(horizon=10.0, commands=cmds, maxiter=1)
agg = {}
for k, c in r["controllers"].items():
    agg.setdefault(k.split(":")[0], []).append((c["objective"], c["position_cm"]))
for k, v in agg.items():
    a = np.array(v)
    print(f"{k:8s} objective mean {a[:, 0].mean():7.2f} (best {a[:, 0].min():7.2f})  position {a[:, 1].mean():.3f}")
json.dump(r["controllers"], open("notes/particle_2026-12-25b/objectives.json", "w"), indent=1)
