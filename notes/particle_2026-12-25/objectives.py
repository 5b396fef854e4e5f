import json, numpy as np
from eqtrack_ros.evaluation.bounds import particle_reward_optimum
from eqtrack_ros.evaluation.protocol import seed_policy_paths
from eqtrack_ros.systems import make_system
from eqtrack_ros.policy import load_policy
system = make_system("particle")
cmds = {}
for v in ("r3", "tr3", "tr3xr3", "/work/runs/p8m", "/work/runs/pg", "/work/wt2/policies/particle/tr3xr3", "/work/wt2/policies/particle/tr3", "/work/wt2/policies/particle/r3"):
    d = f"policies/particle/{v}" if "/" not in v else v
    v = v if "/work/wt2" not in v else "new-" + v.split("/")[-1]
    for p in seed_policy_paths(d):
        cmds[f"{v}:{p.stem}"] = load_policy(p, system).controller(system).command
r = particle_reward_optimum(horizon=10.0, commands=cmds, maxiter=1)
agg = {}
for k, c in r["controllers"].items():
    agg.setdefault(k.split(":")[0], []).append((c["objective"], c["position_cm"]))
for k, v in agg.items():
    a = np.array(v); print(f"{k:18s} objective mean {a[:,0].mean():7.2f} (best {a[:,0].min():7.2f})  position {a[:,1].mean():.3f}")
json.dump(r, open("/tmp/objs.json", "w"), indent=1)
