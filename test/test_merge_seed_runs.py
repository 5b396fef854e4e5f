"""scripts/merge_seed_runs.py: separate-process seed runs of one system merge into one summary, one
learning-curve file per variant and one Fig. 1 panel; inconsistent runs are refused."""

import csv
import json
import subprocess
import sys
from pathlib import Path

import pytest

REPO = Path(__file__).resolve().parents[1]
SCRIPT = REPO / "scripts" / "merge_seed_runs.py"


def _run(d: Path, seed: int, steps=1000, threshold=200.0, stt=500):
    for v in ("se3", "baseline"):
        (d / v).mkdir(parents=True)
        with open(d / v / "curves.csv", "w", newline="") as fh:
            w = csv.writer(fh)
            w.writerow(["seed", "update", "env_steps", "episode_return", "episode_length", "episodes"])
            for u in range(1, 6):
                w.writerow([seed, u, 200 * u, 10.0 * u + seed, 50, 3])
    (d / "summary.json").write_text(json.dumps({
        "system": "astrobee", "threshold": threshold, "seeds": [seed],
        "variants": {v: {"steps_to_threshold": [stt if v == "se3" else None], "final_mean_episode_return": [50.0 + seed],
                         "train_seconds": 10.0, "env_steps_per_seed": steps} for v in ("se3", "baseline")}}))
    return d


def _merge(out, *runs):
    return subprocess.run([sys.executable, str(SCRIPT), str(out), *map(str, runs)], capture_output=True, text=True)


def test_merges_seeds_in_order(tmp_path):
    a, b = _run(tmp_path / "s1", 1, stt=700), _run(tmp_path / "s0", 0)
    proc = _merge(tmp_path / "out", a, b)
    assert proc.returncode == 0, proc.stderr
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["seeds"] == [0, 1]
    assert s["variants"]["se3"]["steps_to_threshold"] == [500, 700]
    assert s["variants"]["baseline"]["final_mean_episode_return"] == [50.0, 51.0]
    assert s["variants"]["se3"]["train_seconds"] == 20.0
    rows = list(csv.DictReader(open(tmp_path / "out" / "se3_curves.csv")))
    assert [r["seed"] for r in rows] == ["0"] * 5 + ["1"] * 5
    assert (tmp_path / "out" / "fig1_astrobee.png").stat().st_size > 1000


@pytest.mark.parametrize("bad, words", [(dict(seed=0), "seed 0 is in both"), (dict(seed=1, steps=999), "different number"),
                                        (dict(seed=1, threshold=100.0), "threshold")])
def test_refuses_inconsistent_runs(tmp_path, bad, words):
    a = _run(tmp_path / "a", 0)
    b = _run(tmp_path / "b", **bad)
    proc = _merge(tmp_path / "out", a, b)
    assert proc.returncode != 0 and words in proc.stderr, proc.stderr
    assert not (tmp_path / "out" / "summary.json").exists()


def test_ships_the_best_seed_over_all_runs(tmp_path):
    """The default <variant>.npz/.json is the policy of the seed with the highest final training return,
    whichever run holds it (the rule eqtrack train applies within one run)."""
    a, b = _run(tmp_path / "s0", 0), _run(tmp_path / "s1", 1)  # final returns 50 and 51: seed 1 is best
    for d, k in ((a, 0), (b, 1)):
        for v in ("se3", "baseline"):
            for stem in ("policy", f"seed_{k}"):
                (d / v / f"{stem}.json").write_text(json.dumps({"training": {"seed": k}, "from": stem}))
                (d / v / f"{stem}.npz").write_bytes(b"weights of seed %d" % k)
    proc = _merge(tmp_path / "out", a, b)
    assert proc.returncode == 0, proc.stderr
    s = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert s["variants"]["se3"]["best_seed"] == 1
    assert json.loads((tmp_path / "out" / "se3.json").read_text()) == {"training": {"seed": 1}, "from": "policy"}
    assert (tmp_path / "out" / "se3.npz").read_bytes() == b"weights of seed 1"
