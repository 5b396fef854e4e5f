"""Merge single-variant `eqtrack train --variant V` runs of one system that trained different seeds (the robust
variants: see make_policies.sh) into the shipped files of that variant.

    python scripts/merge_variant_runs.py POLICY_SYSTEM_DIR RUN_DIR [RUN_DIR ...]

Writes POLICY_SYSTEM_DIR/<variant>/seed_<k>.{json,npz} (every seed; stale seeds removed),
POLICY_SYSTEM_DIR/<variant>.{json,npz} (the seed with the highest final smoothed mean training return over all
runs, the rule `eqtrack train` uses within a run and merge_seed_runs.py across runs),
POLICY_SYSTEM_DIR/<variant>_curves.csv (every seed's rows) and <variant>_summary.json (per-seed final returns,
steps to threshold, train seconds, the runs' commits). The runs must agree on system, variant, config hash,
profile hash and env steps per seed, and their seeds must not overlap; anything else is an error naming the run.
"""

from __future__ import annotations

import json
import math
import shutil
import sys
from pathlib import Path

sys.path.insert(0, str(Path(__file__).resolve().parent))
from merge_seed_runs import concat_curves  # noqa: E402  (one curve format, one writer)

AGREE = ("system", "variant", "config_hash", "profile_hash", "env_steps_per_seed", "return_threshold")


def merge(out: Path, runs: list[Path]) -> dict:
    infos = []
    for r in runs:
        f = r / "run.json"
        if not f.is_file():
            raise SystemExit(f"merge_variant_runs: {f}: not found (not a finished `eqtrack train` run)")
        infos.append((r, json.loads(f.read_text())))
    first = infos[0][1]
    owner, per_seed = {}, {}
    for r, info in infos:
        for key in AGREE:
            if info.get(key) != first.get(key):
                raise SystemExit(f"merge_variant_runs: {r}: {key} {info.get(key)!r} differs from {first.get(key)!r}")
        for i, k in enumerate(info["seeds"]):
            if k in owner:
                raise SystemExit(f"merge_variant_runs: seed {k} is in both {owner[k]} and {r}")
            if not (r / f"seed_{k}.json").is_file() or not (r / f"seed_{k}.npz").is_file():
                raise SystemExit(f"merge_variant_runs: {r}: seed_{k}.json/.npz missing")
            owner[k] = r
            per_seed[k] = (info["final_mean_episode_return"][i], info["steps_to_threshold"][i])
    order = sorted(owner)
    variant = first["variant"]
    ranked = {k: (v if v is not None and math.isfinite(v) else -math.inf) for k, (v, _) in per_seed.items()}
    best = max(order, key=lambda k: ranked[k])
    seeds_dir = out / variant
    seeds_dir.mkdir(parents=True, exist_ok=True)
    for stale in seeds_dir.glob("seed_*"):
        stale.unlink()
    for k in order:
        for ext in (".json", ".npz"):
            shutil.copyfile(owner[k] / f"seed_{k}{ext}", seeds_dir / f"seed_{k}{ext}")
    for ext in (".json", ".npz"):
        shutil.copyfile(owner[best] / f"seed_{best}{ext}", out / f"{variant}{ext}")
    concat_curves([r / "curves.csv" for r, _ in infos], out / f"{variant}_curves.csv")
    summary = {"system": first["system"], "variant": variant, "seeds": order, "best_seed": best,
               "final_mean_episode_return": [per_seed[k][0] for k in order],
               "steps_to_threshold": [per_seed[k][1] for k in order],
               "return_threshold": first.get("return_threshold"),
               "env_steps_per_seed": first["env_steps_per_seed"], "config_hash": first["config_hash"],
               "profile_hash": first["profile_hash"],
               "runs": [{"seeds": info["seeds"], "train_seconds": info.get("train_seconds"),
                         "env_steps_per_second": info.get("env_steps_per_second"),
                         "git_commit": info.get("git_commit")} for _, info in infos]}
    (out / f"{variant}_summary.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def main(argv=None) -> int:
    args = sys.argv[1:] if argv is None else argv
    if len(args) < 2:
        print(__doc__, file=sys.stderr)
        return 2
    s = merge(Path(args[0]), [Path(a) for a in args[1:]])
    print(f"merged seeds {s['seeds']} of {s['system']}/{s['variant']} into {args[0]} (best seed {s['best_seed']})")
    return 0


if __name__ == "__main__":
    sys.exit(main())
