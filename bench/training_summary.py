"""Tables for BENCHMARKS.md / README from the shipped policies (policies/<system>/).

    .venv/bin/python bench/training_summary.py [--runs runs/policies]

Per variant: env steps to the system's return threshold (mean ± std over seeds, from the shipped
learning curves with the same smoothing as `eqtrack train`), final mean episode return per seed,
wall-clock of the run, and the deterministic tracking check of the shipped policy (mean episode
return and mean position error |r - r_d| on fresh tracking-MDP episodes).
"""

from __future__ import annotations

import argparse
import json
import sys
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))

from eqtrack_ros import ppo  # noqa: E402
from eqtrack_ros.commands.train import read_curves, steps_to_threshold  # noqa: E402
from eqtrack_ros.quotients import FULL_REDUCTION, variant_names  # noqa: E402


def fmt_steps(x: np.ndarray) -> str:
    hit = x[np.isfinite(x)]
    if hit.size == 0:
        return "not reached"
    s = f"{hit.mean() / 1e6:.2f} ± {hit.std() / 1e6:.2f} M"
    return s if hit.size == x.size else f"{s} ({hit.size}/{x.size} seeds)"


def main() -> int:
    ap = argparse.ArgumentParser()
    ap.add_argument("--runs", default=str(ROOT / "runs" / "policies"), help="training runs (for wall-clock)")
    args = ap.parse_args()
    print("| system / variant | threshold | env steps to threshold (mean ± std over seeds) | final return per seed | "
          "train wall-clock (all seeds) | shipped policy: MDP return, mean ‖r − r_d‖ |")
    print("| --- | ---: | --- | --- | ---: | --- |")
    for system in ("particle", "astrobee", "quadrotor"):
        thr = ppo.load_config(system).return_threshold
        order = sorted(variant_names(system), key=lambda v: v == FULL_REDUCTION[system])
        for v in order:
            d = ROOT / "policies" / system
            if not (d / f"{v}_curves.csv").is_file():
                print(f"| {system} / {v} | {thr:g} | (not shipped) | | | |")
                continue
            seeds, steps, ret = read_curves(d / f"{v}_curves.csv")
            hit = steps_to_threshold(steps, ret, thr)
            meta = json.loads((d / f"{v}.json").read_text())
            tr = meta["training"]
            run = Path(args.runs) / system / v / "run.json"
            finals, wall = "", ""
            if run.is_file():
                r = json.loads(run.read_text())
                finals = ", ".join("–" if f is None else f"{f:.0f}" for f in r["final_mean_episode_return"])
                wall = f"{r['train_seconds']:.0f} s"
            chk = tr.get("mdp_check") or {}
            check = f"{chk.get('mean_episode_return', '?')}, {100 * chk['mean_position_error_m']:.1f} cm" if chk else ""
            print(f"| {system} / {v} | {thr:g} | {fmt_steps(hit)} | {finals} | {wall} | {check} |")
    return 0


if __name__ == "__main__":
    sys.exit(main())
