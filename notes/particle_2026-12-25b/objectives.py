"""The training return (bounds.particle_reward_optimum's objective: 10 s, gamma 0.99) of particle policies, per
seeds directory: mean and best over its seeds, and the mean position RMS over the same horizon.
Run: PYTHONPATH=. .venv/bin/python notes/particle_2026-12-25b/objectives.py OUT.json DIR [DIR ...]
(each DIR holds seed_<k>.json; this stop: policies/particle/tr3xr3 policies/particle/tr3 -> objectives.json).
notes/particle_2026-12-25/objectives.json was measured the same way on that day's directories."""
import json
import sys

import numpy as np

from eqtrack_ros.evaluation.bounds import particle_reward_optimum
from eqtrack_ros.evaluation.protocol import seed_policy_paths
from eqtrack_ros.policy import load_policy
from eqtrack_ros.systems import make_system

system = make_system("particle")
out, dirs = sys.argv[1], sys.argv[2:]
cmds = {f"{d}:{p.stem}": load_policy(p, system).controller(system).command for d in dirs for p in seed_policy_paths(d)}
r = particle_reward_optimum(horizon=10.0, commands=cmds, maxiter=1)
agg = {}
for k, c in r["controllers"].items():
    agg.setdefault(k.rsplit(":", 1)[0], []).append((c["objective"], c["position_cm"]))
for k, v in agg.items():
    a = np.array(v)
    print(f"{k:30s} objective mean {a[:, 0].mean():7.2f} (best {a[:, 0].min():7.2f})  position {a[:, 1].mean():.3f}")
json.dump(r["controllers"], open(out, "w"), indent=1)
