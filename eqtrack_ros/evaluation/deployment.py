"""`eqtrack select-default`: which shipped policy a tracker flies by default (policies/<system>/deployed.json).

Issue 15 §3: "keep the nominal ones if the robust ones are worse on the nominal plant. The tracker's default for
each system is the best policy on the `realistic` plant." Every shipped policy file of the candidate variants
(default: the system's full reduction and its robust variants, every shipped training seed) is rolled out with
the `eqtrack evaluate` protocol on one plant set (default `realistic`) and on the `nominal` plant, and chosen by

    0. admissible only:
       a. a file of the full reduction (the nominal policy), or a robust file that is no worse on the `nominal`
          plant than the full reduction's seed mean there, by more than NOMINAL_TOLERANCE (5 %, the issue's
          "full-horizon no worse than 1.05x"), on both the settled and the full-horizon position RMS;
       b. and no diverged rollout at any point of `eqtrack robustness`'s one-axis sweeps (evaluation/robustness.py)
          where the system's analytic controller diverges on none (inside its divergence-free range): the issue's
          "the divergence-free range of each sweep at least as wide for the policy as for the analytic controller",
          per file (skipped with --no-sweeps; when no file passes b, the rule falls back to a alone and says so);
    1. the fewest diverged rollouts;
    2. among those, the policies within TOLERANCE (10 %) of the lowest settled (t >= 10 s) position RMS;
    3. of these, the lowest full-horizon position RMS

(non-finite RMS counts as infinite; the same shape of rule as bench/tune_controllers.py's). Settled precision
comes first (the full horizon is dominated by the initial-offset transient), but a policy a few per cent more
precise settled does not win over one that tracks the transient clearly better. Step 0 keeps a robust policy
that is better on `realistic` but has traded the nominal model's precision for it (the quadrotor's
`se2xr_robust` seed 3: 0.87 / 3.77 cm settled / full on `nominal`, against the full reduction's mean 0.67 /
3.36) from flying a vehicle whose model is right; it applies to every candidate variant other than the full
reduction (`--variant` may name non-robust ones too). The winner is written to policies/<system>/deployed.json
with every candidate's numbers on both plants, the nominal reference, the plant, the protocol and the command,
so that the choice can be checked and reproduced; the tracker's `policy_path` (variant and policy parameters
empty) and `default_policy_path(system)` read it. `Variant.full_reduction` stays what evaluation and Table I use.
"""

from __future__ import annotations

import json
import math
from pathlib import Path

import numpy as np

from ..config import ConfigError
from ..controllers import make_controller
from ..policy import DEPLOYED_FILE, DEPLOYED_FORMAT, SOURCE_POLICY_DIR, read_deployed
from ..variants import full_reduction, robust_variants
from . import protocol as evaluate
from . import robustness

TOLERANCE = 0.10
NOMINAL_PLANT = "nominal"
NOMINAL_TOLERANCE = 0.05
RULE = ("admissible policies only: the full reduction's, and robust ones no worse than 5 % over the full reduction's "
        "seed mean on the nominal plant (settled and full-horizon position RMS), and of these the ones that diverge at "
        "no sweep point where the analytic controller diverges at none (if any does); of those, the fewest diverged "
        "rollouts; among those, the policies within 10 % of the lowest settled (t >= 10 s) position RMS; of these, "
        "the lowest full-horizon position RMS (eqtrack evaluate protocol, on the plant set named here)")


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
    """Display order of the candidate rows: admissible first, then diverged, settled, full-horizon position RMS."""
    return (not row.get("admissible", True), row["diverged"], _finite(row["rms_settled_position_cm"]),
            _finite(row["rms_position_cm"]))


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
        diverged = ev.diverged()
        for i, f in enumerate(files):
            row = {"variant": name, "policy": Path(f).relative_to(base).as_posix(), "diverged": int(diverged[i]),
                   "rollouts": int(ev.n_trajectories), "rms_position_cm": _num(full[i]),
                   "rms_settled_position_cm": _num(settled[i])}
            rows.append(row)
            log(f"  {system.name} {plant} {row['policy']:32s} diverged {row['diverged']}/{row['rollouts']}, "
                f"rms {_fmt(row['rms_position_cm'])} cm, settled {_fmt(row['rms_settled_position_cm'])} cm")
    return rows, proto


def nominal_reference(system_name: str, nominal_rows: list[dict]) -> dict | None:
    """The bar a robust candidate must meet on the nominal plant: the full reduction's seed-mean position RMS there
    (full horizon and settled; a non-finite seed makes the mean infinite), or None without full-reduction rows."""
    name = full_reduction(system_name)
    own = [r for r in nominal_rows if r["variant"] == name]
    if not own:
        return None
    mean = lambda key: float(np.mean([_finite(r[key]) for r in own]))  # noqa: E731
    return {"plant": NOMINAL_PLANT, "variant": name, "seeds": len(own), "tolerance": NOMINAL_TOLERANCE,
            "rms_position_cm": _num(mean("rms_position_cm")),
            "rms_settled_position_cm": _num(mean("rms_settled_position_cm"))}


def mark_admissible(rows: list[dict], nominal_rows: list[dict], reference: dict | None) -> list[dict]:
    """Each row with its file's nominal-plant RMS and `admissible` (rule step 0); new dicts, in the same order.
    Without a reference (no full-reduction files) every row is admissible."""
    nominal = {(r["variant"], r["policy"]): r for r in nominal_rows}
    out = []
    for row in rows:
        nom = nominal[(row["variant"], row["policy"])]
        row = dict(row, nominal_rms_position_cm=nom["rms_position_cm"],
                   nominal_rms_settled_position_cm=nom["rms_settled_position_cm"])
        if reference is None or row["variant"] == reference["variant"]:
            row["admissible"] = True
        else:
            bar = 1 + reference["tolerance"]
            row["admissible"] = bool(
                _finite(row["nominal_rms_position_cm"]) <= bar * _finite(reference["rms_position_cm"])
                and _finite(row["nominal_rms_settled_position_cm"])
                <= bar * _finite(reference["rms_settled_position_cm"]))
        out.append(row)
    return out


def sweep_points(system, log=print, **protocol) -> dict:
    """Rule step 0b's points: per sweep axis, the values other than the nominal one inside the divergence-free
    range of the system's analytic controller (its default, as `eqtrack robustness` compares), with that range."""
    ctrl = make_controller(system)
    points = {}
    for axis in robustness.axes_for(system):
        values = robustness.axis_values(system, axis)
        nominal = robustness.NOMINAL_VALUE.get(axis, 0.0)
        diverged = [evaluate.evaluate_controller(ctrl, plant=robustness.axis_model(system, axis, v),
                                                 **protocol).diverged()[0] > 0 for v in values]
        rng = robustness.divergence_free_range(values, diverged, nominal)
        points[axis] = {"range": rng, "values": [] if rng is None else
                        [v for v in values if rng[0] <= v <= rng[1] and v != nominal]}
        log(f"  {system.name} {ctrl.name}: {axis} divergence-free {rng}")
    return {"controller": ctrl.name, "axes": points}


def sweep_failures(system, variants, points: dict, policy_dir: Path = SOURCE_POLICY_DIR, log=print,
                   **protocol) -> dict:
    """(variant, policy) -> the sweep points ("axis=value") where that file diverged on at least one rollout;
    each variant's files evaluated at each point of sweep_points() (evaluate_candidates' rows)."""
    out = {}
    for name in variants:
        for axis, pt in points["axes"].items():
            for v in pt["values"]:
                rows, _ = evaluate_candidates(system, [name], robustness.axis_model(system, axis, v), policy_dir,
                                              log=lambda m: None, **protocol)
                for r in rows:
                    out.setdefault((name, r["policy"]), []).extend([f"{axis}={v:g}"] if r["diverged"] else [])
                log(f"  {system.name} {name} {axis}={v:g}: diverged on {sum(r['diverged'] > 0 for r in rows)} of "
                    f"{len(rows)} files")
        for f in candidate_files(system.name, name, policy_dir):  # a variant with no points to check
            out.setdefault((name, Path(f).relative_to(policy_dir / system.name).as_posix()), [])
    return out


def mark_sweeps(rows: list[dict], failures: dict | None) -> tuple[list[dict], bool]:
    """Each row with `sweep_diverged` (the sweep points where it diverged; None: not checked) and `admissible`
    narrowed to the files with none; new dicts. Also whether no admissible row passed: then the rows keep their
    `admissible` (rule step 0b falls back to 0a), each with its `sweep_diverged` all the same."""
    if failures is None:
        return [dict(r, sweep_diverged=None) for r in rows], False
    out = [dict(r, sweep_diverged=failures[(r["variant"], r["policy"])]) for r in rows]
    if not any(r.get("admissible", True) and not r["sweep_diverged"] for r in out):
        return out, True
    return [dict(r, admissible=bool(r.get("admissible", True) and not r["sweep_diverged"])) for r in out], False


def select(rows: list[dict]) -> dict:
    """The row RULE chooses (ties: the first in candidate order, then seed order). Rows without an `admissible`
    field count as admissible; when no row is, ConfigError (the full reduction's own files always are)."""
    if not rows:
        raise ConfigError("no candidate policies to select from")
    rows = [r for r in rows if r.get("admissible", True)]
    if not rows:
        raise ConfigError("no candidate policy is admissible: every one is worse on the nominal plant than the "
                          "full reduction; add the full reduction to the candidates")
    fewest = min(r["diverged"] for r in rows)
    pool = [r for r in rows if r["diverged"] == fewest]
    best_settled = min(_finite(r["rms_settled_position_cm"]) for r in pool)
    if math.isfinite(best_settled):
        pool = [r for r in pool if _finite(r["rms_settled_position_cm"]) <= (1 + TOLERANCE) * best_settled]
    return min(pool, key=lambda r: (_finite(r["rms_position_cm"]), _finite(r["rms_settled_position_cm"])))


def deployed_document(system_name: str, plant: str, rows: list[dict], proto: dict, command: str,
                      git_commit: str = "", nominal: dict | None = None, sweeps: dict | None = None) -> dict:
    best = select(rows)
    return {"format_version": DEPLOYED_FORMAT, "system": system_name, "variant": best["variant"],
            "policy": best["policy"], "plant": plant, "rule": RULE, "nominal_reference": nominal,
            "sweep_points": sweeps, "selected": best,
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
