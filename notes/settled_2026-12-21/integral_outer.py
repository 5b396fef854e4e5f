"""Run from the repository root:
    .venv/bin/python notes/settled_2026-12-21/integral_outer.py 0,1,2,3 0,0.05,0.15 nominal OUT.json

Deploy-time integral outer loop around the shipped se3_robust seeds (no retraining): u = clip(π(s) + (0, -m k_i R^T z)),
z the memory's leaky integral (the policy observes it but ignores it). Prints nominal/realistic settled RMS per k_i."""
import sys, json, dataclasses
import jax.numpy as jnp, numpy as np
from eqtrack_ros.systems import make_system
from eqtrack_ros.policy import load_policy
from eqtrack_ros.controllers import Controller
from eqtrack_ros.evaluation import protocol as evaluate
system = make_system("astrobee")
seeds = [int(x) for x in sys.argv[1].split(",")]
gains = [float(x) for x in sys.argv[2].split(",")]
plants = sys.argv[3].split(",")
out = {}
for k_i in gains:
    for plant in plants:
        vals = []
        for sd in seeds:
            base = load_policy(f"policies/astrobee/se3_robust/seed_{sd}.json", system).controller(system)
            def command(s, base=base, k_i=k_i):
                u = base.command(s)
                f = -system.mass * k_i * (s.x.R.T @ s.memory.integral)
                return system.clip(u + jnp.concatenate([jnp.zeros(3, u.dtype), f.astype(u.dtype)]))
            ctrl = dataclasses.replace(base, command=command, name=f"se3_robust+i{k_i}")
            ev = evaluate.evaluate_controller(ctrl, plant=plant)
            sm = ev.summary(timings=False)
            vals.append((round(sm["rms_settled"]["position_cm"]["mean"], 4), round(sm["rms"]["position_cm"]["mean"], 4), sm["diverged"]))
        out[f"{k_i}/{plant}"] = vals
        print(k_i, plant, vals, flush=True)
json.dump(out, open(sys.argv[4], "w"), indent=1, default=str)
