"""Merge `eqtrack train --all-variants` runs of one system that trained different seeds in separate
processes (every system trains one seed per process, see make_policies.sh) into the shipped per-system files.

    python scripts/merge_seed_runs.py OUT_DIR RUN_DIR [RUN_DIR ...]

Writes OUT_DIR/summary.json (per-seed lists concatenated in seed order; train_seconds summed; per
variant the best seed), OUT_DIR/<variant>_curves.csv (every seed's rows), OUT_DIR/fig1_<system>.png
(mean ± std over all seeds) and, where the runs hold policies, OUT_DIR/<variant>.npz/.json = the policy of
the best seed over all runs — by the rule `eqtrack train` uses within a run: the highest final (smoothed)
mean training return. The runs must agree on system, threshold, variants and env steps per seed, and their seeds must
not overlap; anything else is an error naming the run.
"""

from __future__ import annotations

import csv
import json
import math
import shutil
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))


def concat_curves(sources: list[Path], path: Path) -> Path:
    """Every row of the runs' curves.csv files into one, sorted by (seed, update)."""
    rows, fields = [], None
    for src in sources:
        with open(src) as fh:
            reader = csv.DictReader(fh)
            fields = fields or reader.fieldnames
            rows += list(reader)
    rows.sort(key=lambda row: (int(row["seed"]), int(row["update"])))
    with open(path, "w", newline="") as fh:
        w = csv.DictWriter(fh, fieldnames=fields)
        w.writeheader()
        w.writerows(rows)
    return path


def merge(out: Path, runs: list[Path]) -> dict:
    from eqtrack_ros.training.curves import plot_curves, read_curves

    sums = []
    for r in runs:
        f = r / "summary.json"
        if not f.is_file():
            raise SystemExit(f"merge_seed_runs: {f}: not found")
        sums.append((r, json.loads(f.read_text())))
    first = sums[0][1]
    seen = {}
    for r, s in sums:
        for key in ("system", "threshold"):
            if s[key] != first[key]:
                raise SystemExit(f"merge_seed_runs: {r}: {key} {s[key]!r} differs from {first[key]!r}")
        if set(s["variants"]) != set(first["variants"]):
            raise SystemExit(f"merge_seed_runs: {r}: variants {sorted(s['variants'])} differ")
        for v, t in s["variants"].items():
            if t["env_steps_per_seed"] != first["variants"][v]["env_steps_per_seed"]:
                raise SystemExit(f"merge_seed_runs: {r}: {v} trained a different number of steps")
        for k in s["seeds"]:
            if k in seen:
                raise SystemExit(f"merge_seed_runs: seed {k} is in both {seen[k]} and {r}")
            seen[k] = r
    order = sorted(seen)
    merged = {"system": first["system"], "threshold": first["threshold"], "seeds": order, "variants": {}}
    for v in first["variants"]:
        per_seed = {}
        for _, s in sums:
            t = s["variants"][v]
            for i, k in enumerate(s["seeds"]):
                per_seed[k] = (t["steps_to_threshold"][i], t["final_mean_episode_return"][i])
        finals = [per_seed[k][1] for k in order]
        ranked = [f if f is not None and math.isfinite(f) else -math.inf for f in finals]
        merged["variants"][v] = {
            "steps_to_threshold": [per_seed[k][0] for k in order],
            "final_mean_episode_return": finals,
            "best_seed": order[max(range(len(order)), key=lambda i: ranked[i])],
            "train_seconds": round(sum(s["variants"][v]["train_seconds"] for _, s in sums), 1),
            "env_steps_per_seed": first["variants"][v]["env_steps_per_seed"],
        }
    out.mkdir(parents=True, exist_ok=True)
    system = first["system"]
    for v, t in merged["variants"].items():  # the best seed's policy becomes the shipped default
        k = t["best_seed"]
        src = seen[k] / v / "policy"  # the run's best, with its MDP check; else that seed's own file
        if not (src.with_suffix(".json").is_file()
                and json.loads(src.with_suffix(".json").read_text()).get("training", {}).get("seed") == k):
            src = seen[k] / v / f"seed_{k}"
        if src.with_suffix(".json").is_file() and src.with_suffix(".npz").is_file():
            for ext in (".npz", ".json"):
                shutil.copyfile(src.with_suffix(ext), out / f"{v}{ext}")
    curves = {}
    for v in first["variants"]:
        path = concat_curves([r / v / "curves.csv" for r, _ in sums], out / f"{v}_curves.csv")
        _, steps, ret = read_curves(path)
        curves[v] = (steps, ret)
    plot_curves(out / f"fig1_{system}.png", curves, f"{system}: mean ± std over {len(order)} seed(s)",
                first["threshold"])
    (out / "summary.json").write_text(json.dumps(merged, indent=2) + "\n")
    return merged


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    merged = merge(Path(args[0]), [Path(a) for a in args[1:]])
    print(f"merged seeds {merged['seeds']} of {merged['system']} into {args[0]}")
    return 0


if __name__ == "__main__":
    sys.exit(main())
