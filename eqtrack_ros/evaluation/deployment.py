"""`eqtrack select-default`: which shipped policy a tracker flies by default (policies/<system>/deployed.json).

Issue 15: the tracker's default for each system is the best policy on the `realistic` plant. Every shipped
policy file of the candidate variants (default: the system's full reduction and its robust variants, every
shipped training seed) is rolled out with the `eqtrack evaluate` protocol on one plant set, and chosen by

    1. the fewest diverged rollouts;
    2. among those, the policies within TOLERANCE (10 %) of the lowest settled (t >= 10 s) position RMS;
    3. of these, the lowest full-horizon position RMS

(non-finite RMS counts as infinite; the same shape of rule as bench/tune_controllers.py's). Settled precision
comes first (the full horizon is dominated by the initial-offset transient), but a policy a few per cent more
precise settled does not win over one that tracks the transient clearly better. The winner is written to policies/<system>/deployed.json with every candidate's
numbers, the plant, the protocol and the command, so that the choice can be checked and reproduced; the
tracker's `policy_path` (variant and policy parameters empty) and `default_policy_path(system)` read it.
`Variant.full_reduction` stays what evaluation and Table I use.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..config import ConfigError
from ..policy import DEPLOYED_FILE, DEPLOYED_FORMAT, SOURCE_POLICY_DIR, read_deployed
from ..variants import full_reduction, robust_variants
from . import protocol as evaluate

TOLERANCE = 0.10
RULE = ("fewest diverged rollouts; among those, the policies within 10 % of the lowest settled (t >= 10 s) position "
        "RMS; of these, the lowest full-horizon position RMS (eqtrack evaluate protocol, on the plant set named here)")


def default_candidates(system_name: str, policy_dir: Path = SOURCE_POLICY_DIR) -> list[str]:
    """The full reduction and every robust variant of the system that has shipped policy files."""
    names = [full_reduction(system_name)] + [v.name for v in robust_variants(system_name)]
    return [n for n in names if candidate_files(system_name, n, policy_dir)]


def candidate_files(system_name: str, variant: str, policy_dir: Path = SOURCE_POLICY_DIR) -> list[Path]:
    """A variant's shipped seeds (policies/<system>/<variant>/seed_*.json), else its best-seed file, else []."""
    seeds = evaluate.seed_policy_paths(policy_dir / system_name / variant) \
        if (policy_dir / system_name / variant).is_dir() else []
    if seeds:
        return list(seeds)
    best = policy_dir / system_name / f"{variant}.json"
    return [best] if best.is_file() else []


def _finite(v) -> float:
    return v if v is not None and math.isfinite(v) else math.inf


def rank_key(row: dict) -> tuple:
    """Display order of the candidate rows: diverged, then settled, then full-horizon position RMS."""
    return (row["diverged"], _finite(row["rms_settled_position_cm"]), _finite(row["rms_position_cm"]))


def evaluate_candidates(system, variants, plant: str, policy_dir: Path = SOURCE_POLICY_DIR, log=print,
                        **protocol) -> tuple[list[dict], dict]:
    """One row per policy file (variant, policy relative to policies/<system>/, diverged, rollouts, RMS), and the
    protocol of the evaluation. Each variant's files are rolled out together (evaluate_policies)."""
    rows, proto = [], {}
    base = policy_dir / system.name
    for name in variants:
        files = candidate_files(system.name, name, policy_dir)
        if not files:
            raise ConfigError(f"no shipped policy files for {system.name}/{name} under {base}")
        ev = evaluate.evaluate_policies(system, files, variant=name, plant=plant, **protocol)
        summary = ev.summary(timings=False)
        proto = proto or {k: v for k, v in summary["protocol"].items() if k not in ("policies",)}
        full = ev.seed_rms(False)["position_cm"]
        settled = ev.seed_rms(True)["position_cm"]
        bound = system.profile.termination.max_position_error
        diverged = np.sum(~(ev.max_position_error_m <= bound), axis=1)  # NaN counts as diverged
        for i, f in enumerate(files):
            row = {"variant": name, "policy": Path(f).relative_to(base).as_posix(), "diverged": int(diverged[i]),
                   "rollouts": int(ev.n_trajectories), "rms_position_cm": _num(full[i]),
                   "rms_settled_position_cm": _num(settled[i])}
            rows.append(row)
            log(f"  {system.name} {plant} {row['policy']:32s} diverged {row['diverged']}/{row['rollouts']}, "
                f"rms {_fmt(row['rms_position_cm'])} cm, settled {_fmt(row['rms_settled_position_cm'])} cm")
    return rows, proto


def select(rows: list[dict]) -> dict:
    """The row RULE chooses (ties: the first in candidate order, then seed order)."""
    if not rows:
        raise ConfigError("no candidate policies to select from")
    fewest = min(r["diverged"] for r in rows)
    pool = [r for r in rows if r["diverged"] == fewest]
    best_settled = min(_finite(r["rms_settled_position_cm"]) for r in pool)
    if math.isfinite(best_settled):
        pool = [r for r in pool if _finite(r["rms_settled_position_cm"]) <= (1 + TOLERANCE) * best_settled]
    return min(pool, key=lambda r: (_finite(r["rms_position_cm"]), _finite(r["rms_settled_position_cm"])))


def deployed_document(system_name: str, plant: str, rows: list[dict], proto: dict, command: str,
                      git_commit: str = "") -> dict:
    best = select(rows)
    return {"format_version": DEPLOYED_FORMAT, "system": system_name, "variant": best["variant"],
            "policy": best["policy"], "plant": plant, "rule": RULE, "selected": best,
            "candidates": sorted(rows, key=rank_key), "protocol": proto, "command": command,
            "git_commit": git_commit}


def write_deployed(doc: dict, policy_dir: Path = SOURCE_POLICY_DIR) -> Path:
    """policies/<system>/deployed.json (checked by reading it back: the named policy must exist)."""
    path = policy_dir / doc["system"] / DEPLOYED_FILE
    tmp = path.with_suffix(".json.tmp")
    tmp.write_text(json.dumps(evaluate.json_safe(doc), indent=2, allow_nan=False) + "\n")
    tmp.replace(path)
    read_deployed(path, doc["system"])
    return path


def _num(v) -> float | None:
    v = float(v)
    return v if math.isfinite(v) else None


def _fmt(v) -> str:
    return "nan" if v is None else f"{v:.3g}"
