"""How much of an `eqtrack evaluate` number is the closed loop amplifying rounding: the spread of the RMS metrics
when every initial state is moved by a float32-rounding-sized amount.

    XLA_FLAGS="--xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1" \
      .venv/bin/python bench/metric_spread.py --system astrobee [--seeds-dir DIR | --policy F | --controller C]
                                              [--plant realistic] [--draws 4] [--epsilon 1e-6] [--json F]

Draw 0 is the protocol itself (`eqtrack evaluate`'s numbers). Draw k >= 1 adds epsilon * N(0, 1) (key k;
protocol.initial_states' `jitter`) to every component of every initial state x_0 (positions in m, velocities,
attitude entries, rates): about ten float32 ulps of a unit quantity, far below anything physical. The references,
the plant's noise and gusts and everything else stay the same. A contracting closed loop gives the same RMS to
several digits. One that amplifies small differences does not (Astrobee's se3_robust_ri, shipped until
2026-12-25, in its saturated transient: docs/evaluation.md), and the spread over draws is then the resolution of
its RMS. Per seed: the protocol's value, every draw, and min / median / max over the draws.
Numbers for BENCHMARKS.md, never pass/fail.
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

sys.path.insert(0, str(Path(__file__).resolve().parents[1]))


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--system", required=True)
    who = ap.add_mutually_exclusive_group(required=True)
    who.add_argument("--seeds-dir")
    who.add_argument("--policy")
    who.add_argument("--controller")
    ap.add_argument("--plant", default="nominal")
    ap.add_argument("--draws", type=int, default=4, help="perturbed draws besides the protocol's own (default 4)")
    ap.add_argument("--epsilon", type=float, default=1e-6)
    ap.add_argument("--json", default="")
    args = ap.parse_args()

    from eqtrack_ros.controllers import make_controller
    from eqtrack_ros.evaluation import protocol
    from eqtrack_ros.systems import make_system

    system = make_system(args.system)
    if args.controller:
        controller = make_controller(system, args.controller)
        evaluate = lambda jitter: protocol.evaluate_controller(controller, plant=args.plant,  # noqa: E731
                                                               jitter=jitter)
    else:
        paths = protocol.seed_policy_paths(args.seeds_dir) if args.seeds_dir else [args.policy]
        evaluate = lambda jitter: protocol.evaluate_policies(system, paths, plant=args.plant,  # noqa: E731
                                                             jitter=jitter)
    rows = []
    for k in range(args.draws + 1):
        ev = evaluate(None if k == 0 else (args.epsilon, k))
        rows.append({"full": ev.seed_rms(False)["position_cm"], "settled": ev.seed_rms(True)["position_cm"]})
    out = {"system": args.system, "who": args.seeds_dir or args.policy or args.controller, "plant": args.plant,
           "epsilon": args.epsilon, "draws": args.draws, "per_seed": []}
    for i, seed in enumerate(str(s) for s in ev.seeds):
        rec = {"seed": seed}
        for key in ("settled", "full"):
            v = np.array([r[key][i] for r in rows[1:]])
            rec[key] = {"protocol": float(rows[0][key][i]), "min": float(v.min()), "median": float(np.median(v)),
                        "max": float(v.max()), "draws": v.tolist()}
        out["per_seed"].append(rec)
        s, f = rec["settled"], rec["full"]
        print(f"seed {seed}: settled {s['protocol']:.4f} cm, perturbed {s['min']:.4f} / {s['median']:.4f} / "
              f"{s['max']:.4f}; full {f['protocol']:.3f}, perturbed {f['min']:.3f} / {f['max']:.3f}", flush=True)
    for key in ("settled", "full"):
        means = [float(np.mean(r[key])) for r in rows]
        out[f"seed_mean_{key}"] = means
        print(f"mean over seeds, {key}: protocol {means[0]:.4f}, perturbed draws "
              + " ".join(f"{m:.4f}" for m in means[1:]))
    if args.json:
        Path(args.json).write_text(json.dumps(out, indent=1))


if __name__ == "__main__":
    main()
