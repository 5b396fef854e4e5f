"""Run from the repository root:
    .venv/bin/python notes/integral_2026-12-22/deploy_gated.py SEEDS_DIR 0,2 0,0.05,0.1 nominal,realistic OUT.json [gate_m] [a_max]

Deploy-time gated integral around trained se3_robust_zm seeds (no retraining): a second integral
    w+ = w + dt e exp(-(|e|/gate)^2),  |w| <= a_max / k_i     (e = r - r_d, world frame, no leak)
and u = clip(pi(s) + (0, -m k_i R^T w)). The gate keeps the initial offset from winding it up; zm's own memory is
untouched. Prints settled / full position RMS [cm] and diverged per (k_i, plant, seed)."""
import sys, json, dataclasses
import jax.numpy as jnp
from eqtrack_ros.systems import make_system
from eqtrack_ros.policy import load_policy
from eqtrack_ros.evaluation import protocol as evaluate

system = make_system("astrobee")
root, seeds = sys.argv[1], [int(x) for x in sys.argv[2].split(",")]
gains = [float(x) for x in sys.argv[3].split(",")]
plants = sys.argv[4].split(",")
gate = float(sys.argv[6]) if len(sys.argv) > 6 else 0.02
a_max = float(sys.argv[7]) if len(sys.argv) > 7 else 0.01
out = {"gate_m": gate, "a_max": a_max}
for k_i in gains:
    for plant in plants:
        vals = []
        for sd in seeds:
            base = load_policy(f"{root}/seed_{sd}.json", system).controller(system)
            lim = a_max / max(k_i, 1e-9)

            def command(s, base=base, k_i=k_i):
                u = base.command(dataclasses.replace(s, memory=s.memory[0]))
                f = -system.mass * k_i * (s.x.R.T @ s.memory[1])
                return system.clip(u + jnp.concatenate([jnp.zeros(3, u.dtype), f.astype(u.dtype)]))

            def init(s, base=base):
                return (base.memory_init(s), jnp.zeros(3, jnp.float32))

            def update(s, u, base=base, lim=lim):
                m0 = base.memory_update(dataclasses.replace(s, memory=s.memory[0]), u)
                e = system.position(s.x) - system.position(s.x_d)
                w = s.memory[1] + system.dt * e * jnp.exp(-(jnp.linalg.norm(e) / gate) ** 2)
                w = w * jnp.minimum(1.0, lim / jnp.maximum(jnp.linalg.norm(w), 1e-12))
                return (m0, w.astype(jnp.float32))

            ctrl = dataclasses.replace(base, command=command, memory_init=init, memory_update=update,
                                       name=f"zm+gi{k_i}")
            sm = evaluate.evaluate_controller(ctrl, plant=plant).summary(timings=False)
            vals.append((round(sm["rms_settled"]["position_cm"]["mean"], 4), round(sm["rms"]["position_cm"]["mean"], 4),
                         sm["diverged"]))
        out[f"{k_i}/{plant}"] = vals
        print(k_i, plant, vals, flush=True)
json.dump(out, open(sys.argv[5], "w"), indent=1, default=str)
