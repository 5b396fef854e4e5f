"""Lower bound on the particle's full-horizon position RMS under `eqtrack evaluate`'s protocol (issue 4), and
the optimum of the training objective itself (issue 15 §5).

  .venv/bin/python bench/particle_bound.py [--trajectories 20] [--seed 0] [--horizon 10 20] [--initial-scale 1]
  .venv/bin/python bench/particle_bound.py --reward-optimum [--gamma 0.99] [--maxiter 6000] [--horizon 10]
      [--policies policies/particle/tr3xr3]

The method is eqtrack_ros/evaluation/bounds.py: particle_position_bound (exact per-axis optimal control with the
force limit; one bound per horizon: once it stops growing with the horizon it is the bound for the whole
evaluation) and particle_reward_optimum (the discounted return of the training MDP maximised over the commands
with the whole reference known, from two starts, with the pd controller's and the policies' returns and
position RMS over the same horizon beside it).
"""

from __future__ import annotations

import argparse
import json
import time
from pathlib import Path

from eqtrack_ros.controllers import make_controller
from eqtrack_ros.evaluation.bounds import particle_position_bound, particle_reward_optimum
from eqtrack_ros.evaluation.protocol import seed_policy_paths
from eqtrack_ros.policy import load_policy
from eqtrack_ros.systems import make_system


def reward_optimum(args) -> list[dict]:
    system = make_system("particle")
    commands = {"pd": make_controller(system, "pd").command}
    for p in seed_policy_paths(args.policies) if args.policies else []:
        commands[f"{Path(args.policies).name}/{p.stem}"] = load_policy(p, system).controller(system).command
    out = []
    for h in args.horizon:
        for start in (None, "pd"):
            t0 = time.perf_counter()
            r = particle_reward_optimum(args.trajectories, args.seed, args.duration, h, args.gamma,
                                        args.initial_scale, commands, args.maxiter, start_from=start)
            r["start_from"], r["solve_s"] = start or "position-optimal", time.perf_counter() - t0
            out.append(r)
            o = r["optimum"]
            print(f"horizon {h:5.1f} s, start {r['start_from']}: objective {o['objective']:.3f}, position RMS "
                  f"{o['position_cm']:.3f} cm ({r['solver']['iterations']} iterations, {r['solve_s']:.0f} s)", flush=True)
    for name, c in out[0]["controllers"].items():
        print(f"  {name}: objective {c['objective']:.3f}, position RMS {c['position_cm']:.3f} cm")
    return out


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trajectories", type=int, default=20)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--duration", type=float, default=100.0, help="s, the evaluation horizon (RMS denominator)")
    ap.add_argument("--horizon", type=float, nargs="+", default=None, help="s optimised over (default 10 20; "
                    "10 with --reward-optimum)")
    ap.add_argument("--initial-scale", type=float, default=1.0)
    ap.add_argument("--reward-optimum", action="store_true", help="the training objective's optimum instead")
    ap.add_argument("--gamma", type=float, default=0.99, help="its discount (the particle recipe's)")
    ap.add_argument("--maxiter", type=int, default=6000, help="L-BFGS-B iterations per start")
    ap.add_argument("--policies", default="policies/particle/tr3xr3", help="seeds directory to compare ('' none)")
    ap.add_argument("--json", default="")
    args = ap.parse_args()
    if args.reward_optimum:
        args.horizon = args.horizon or [10.0]
        out = reward_optimum(args)
    else:
        args.horizon = args.horizon or [10.0, 20.0]
        out = []
        for h in args.horizon:
            t0 = time.perf_counter()
            b = particle_position_bound(args.trajectories, args.seed, args.duration, h, args.initial_scale)
            b["solve_s"] = time.perf_counter() - t0
            out.append(b)
            print(f"horizon {h:5.1f} s: position RMS >= {b['position_cm']:.3f} cm ({b['solve_s']:.1f} s)", flush=True)
        print(json.dumps(out, indent=2))
    if args.json:
        with open(args.json, "w") as fh:
            json.dump(out, fh, indent=2)


if __name__ == "__main__":
    main()
