"""`eqtrack train` input checks: bad options and configs are refused (one `error:` line, exit 2) before anything
is written; damaged or inconsistent checkpoints are refused by name; options given with --resume must agree
with the checkpointed run; a rounded step budget is announced."""

from __future__ import annotations

import json
import pathlib
import shutil
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np
import pytest
import yaml

from eqtrack_ros import config as cfg
from eqtrack_ros import ppo
from eqtrack_ros.cli import main as eqtrack
from eqtrack_ros.commands import train as train_cmd

from test_ppo import tiny_config


def _write_config(path: Path, c, **override) -> Path:
    path.write_text(yaml.safe_dump(dict(cfg.to_dict(c), **override)))
    return path


def _refused(capsys, argv, message: str) -> str:
    """eqtrack(argv) exits 2 with exactly one stderr line `eqtrack train: error: ...` containing `message`."""
    capsys.readouterr()
    assert eqtrack(argv) == 2
    err = capsys.readouterr().err
    lines = [ln for ln in err.splitlines() if ln.strip()]
    assert len(lines) == 1 and lines[0].startswith("eqtrack train: error: "), err
    assert message in lines[0], lines[0]
    return lines[0]


@pytest.fixture()
def no_training(monkeypatch):
    """train_one replaced by a recorder: option handling is tested without compiling or training anything."""
    calls = []

    def fake(*args, **kw):
        calls.append((args, kw))
        return {"stopped_at": 0}

    monkeypatch.setattr(train_cmd, "train_one", fake)
    return calls


@pytest.mark.parametrize("extra, message", [
    (["--steps", "0"], "--steps must be >= 1, got 0"),
    (["--steps", "-5"], "--steps must be >= 1, got -5"),
    (["--seeds", "0"], "--seeds must be >= 1, got 0"),
    (["--seeds", "-1"], "--seeds must be >= 1, got -1"),
    (["--first-seed", "-1"], "--first-seed must be >= 0, got -1"),
    (["--first-seed", str(2**32 - 1), "--seeds", "2"], "seeds must be <= 4294967295"),
    (["--checkpoint-every", "0"], "--checkpoint-every must be >= 1, got 0"),
    (["--checkpoint-every", "-3"], "--checkpoint-every must be >= 1, got -3"),
    (["--check-envs", "-1"], "--check-envs must be >= 0, got -1"),
    (["--variant", "nope"], "unknown variant 'nope' for system 'particle'"),
    (["--variant", "nope", "--all-variants"], "unknown variant 'nope' for system 'particle'"),
    (["--variant", "tr3", "--all-variants"], "--variant tr3 and --all-variants conflict"),
    (["--skip-done"], "--skip-done only applies with --all-variants"),
])
def test_bad_options_refused_before_anything_is_written(tmp_path, capsys, no_training, extra, message):
    out = tmp_path / "run"
    _refused(capsys, ["train", "--system", "particle", "--out", str(out), "--quiet", *extra], message)
    assert not out.exists() and not no_training


def test_bad_ppo_config_refused_before_training(tmp_path, capsys, no_training):
    out = tmp_path / "run"
    for field, value, allowed in (("obs_clip", -1.0, "> 0 (finite)"), ("gamma", 1.5, "in (0, 1]"),
                                  ("lr", -1.0, "> 0 (finite)")):
        conf = _write_config(tmp_path / f"{field}.yaml", tiny_config(), **{field: value})
        _refused(capsys, ["train", "--system", "particle", "--config", str(conf), "--out", str(out)],
                 f"{conf}: {field} must be {allowed}, got {value}")
    assert not out.exists() and not no_training


def test_rounded_budget_is_announced(tmp_path, capsys, no_training):
    base = ["train", "--system", "particle", "--quiet", "--out", str(tmp_path / "run")]  # shipped config: 256 x 32
    assert eqtrack(base + ["--steps", "20000"]) == 0
    assert ("note: the budget of 20,000 env steps per seed (--steps) is rounded down to 16,384: 2 updates of 8,192 "
            "steps (num_envs 256 x num_steps 32)") in capsys.readouterr().out
    assert eqtrack(base + ["--steps", "100"]) == 0
    assert "rounded up (one update is the minimum) to 8,192: 1 update of 8,192 steps" in capsys.readouterr().out
    assert eqtrack(base + ["--steps", "16384"]) == 0
    assert "note:" not in capsys.readouterr().out
    assert eqtrack(base) == 0  # the config's own budget, 2 M: not a whole number of updates either
    assert "2,000,000 env steps per seed (the config's total_steps) is rounded down to 1,998,848" in capsys.readouterr().out
    assert [call[0][3] for call in no_training] == [20000, 100, 16384, 2000000]  # the budget itself is passed on


# --- checkpoints and --resume -------------------------------------------------------------------------


class Killed(BaseException):
    pass


@pytest.fixture(scope="module")
def runs(tmp_path_factory):
    """A tiny run trained through (`full`), and the same run killed inside its second checkpoint save, between
    the two renames (`killed`: checkpoint.npz at update 4, checkpoint.json still at update 2)."""
    tmp = tmp_path_factory.mktemp("train_cli")
    conf = _write_config(tmp / "tiny.yaml", tiny_config(total_steps=16 * 8 * 6))
    common = ["train", "--system", "particle", "--variant", "tr3", "--seeds", "1", "--config", str(conf),
              "--checkpoint-every", "2", "--quiet", "--check-envs", "0"]
    assert eqtrack(common + ["--out", str(tmp / "full")]) == 0
    real, seen = pathlib.Path.replace, []

    def replace(self, target):
        if Path(target).name == "checkpoint.json":
            seen.append(target)
            if len(seen) == 2:
                raise Killed
        return real(self, target)

    with pytest.MonkeyPatch.context() as mp:
        mp.setattr(pathlib.Path, "replace", replace)
        with pytest.raises(Killed):
            eqtrack(common + ["--out", str(tmp / "killed")])
    return tmp, conf, common


def _copy(runs, name):
    tmp = runs[0]
    dst = tmp / name
    if dst.exists():
        shutil.rmtree(dst)
    shutil.copytree(tmp / "killed", dst)
    return dst


def _resume(d, *extra):
    return ["train", "--resume", str(d), "--quiet", "--check-envs", "0", *extra]


def test_killed_between_checkpoint_renames_resumes_to_the_uninterrupted_result(runs, capsys):
    tmp, conf, _ = runs
    d = _copy(runs, "recover")
    assert json.loads((d / "checkpoint.json").read_text())["done_updates"] == 2
    assert json.loads((d / "checkpoint.tmp.json").read_text())["done_updates"] == 4
    capsys.readouterr()
    # the options repeated with the run's own values are accepted
    assert eqtrack(_resume(d, "--system", "particle", "--variant", "tr3", "--seeds", "1", "--first-seed", "0",
                           "--config", str(conf), "--checkpoint-every", "2", "--out", str(d))) == 0
    assert "the last checkpoint save was interrupted; resuming from its complete state (update 4" in \
        capsys.readouterr().out
    for name in ("seed_0.npz", "policy.npz"):
        with np.load(tmp / "full" / name) as a, np.load(d / name) as b:
            assert a.files == b.files
            for k in a.files:
                np.testing.assert_array_equal(a[k], b[k], err_msg=f"{name}:{k}")
    assert (tmp / "full" / "curves.csv").read_text() == (d / "curves.csv").read_text()


def test_inconsistent_checkpoint_pair_is_refused(runs, capsys):
    d = _copy(runs, "mismatch")
    (d / "checkpoint.tmp.json").unlink()  # no complete json for the newer npz: nothing consistent to resume
    before = {p.name: p.read_bytes() for p in d.iterdir()}
    _refused(capsys, _resume(d), f"{d}/checkpoint.npz: does not match {d}/checkpoint.json (update 2)")
    # a checkpoint.json without the npz hash (older checkpoints): the state's own update count is checked
    meta = json.loads((d / "checkpoint.json").read_text())
    del meta["npz_sha256"]
    (d / "checkpoint.json").write_text(json.dumps(meta))
    _refused(capsys, _resume(d), "the training state is at update 4, but checkpoint.json says 2")
    assert {p.name for p in d.iterdir()} == set(before)  # nothing written
    assert (d / "checkpoint.npz").read_bytes() == before["checkpoint.npz"]


def test_damaged_checkpoint_files_are_refused_by_name(runs, capsys):
    d = _copy(runs, "damaged")
    (d / "checkpoint.tmp.json").replace(d / "checkpoint.json")  # a consistent pair at update 4 ...
    good_json, good_npz = (d / "checkpoint.json").read_text(), (d / "checkpoint.npz").read_bytes()

    (d / "checkpoint.json").write_text(good_json[:40])  # ... then damaged one way at a time
    _refused(capsys, _resume(d), f"{d}/checkpoint.json: damaged checkpoint, not valid JSON")
    (d / "checkpoint.json").write_text("[1, 2]")
    _refused(capsys, _resume(d), f"{d}/checkpoint.json: damaged checkpoint, expected a JSON object")
    (d / "checkpoint.json").write_text(json.dumps(dict(json.loads(good_json), seeds="0")))
    _refused(capsys, _resume(d), f"{d}/checkpoint.json: damaged checkpoint, 'seeds' is '0'")
    (d / "checkpoint.json").write_text(good_json)

    (d / "checkpoint.npz").unlink()
    _refused(capsys, _resume(d), f"{d}/checkpoint.npz: not found")
    (d / "checkpoint.npz").write_bytes(good_npz[: len(good_npz) // 2])
    _refused(capsys, _resume(d), f"{d}/checkpoint.npz: does not match")
    meta = json.loads(good_json)
    del meta["npz_sha256"]  # without the hash the truncated zip itself is reported
    (d / "checkpoint.json").write_text(json.dumps(meta))
    _refused(capsys, _resume(d), f"{d}/checkpoint.npz: damaged checkpoint, not a readable .npz file")
    _refused(capsys, _resume(d / "nothing"), f"{d / 'nothing'}: no checkpoint.json to resume from")


@pytest.mark.parametrize("extra, message", [
    (["--steps", "1000"], "--steps 1000 conflicts with the run being resumed"),
    (["--seeds", "2"], "--seeds 2 conflicts with the run being resumed"),
    (["--first-seed", "3"], "--first-seed 3 conflicts"),
    (["--system", "astrobee"], "--system astrobee conflicts"),
    (["--variant", "tr3xr3"], "--variant tr3xr3 conflicts"),
    (["--variant", "nope"], "unknown variant 'nope'"),
    (["--checkpoint-every", "3"], "--checkpoint-every 3 conflicts"),
    (["--out", "elsewhere"], "--out elsewhere conflicts"),
    (["--all-variants"], "--all-variants cannot be combined with --resume"),
    (["--overwrite"], "--overwrite cannot be combined with --resume"),
    (["--skip-done"], "--skip-done cannot be combined with --resume"),
])
def test_resume_refuses_options_that_conflict_with_the_run(runs, capsys, extra, message):
    d = runs[0] / "killed"  # read only: every case is refused before anything is written
    before = {p.name: p.stat().st_mtime_ns for p in d.iterdir()}
    _refused(capsys, _resume(d, *extra), message)
    assert {p.name: p.stat().st_mtime_ns for p in d.iterdir()} == before


def test_resume_refuses_another_config(runs, capsys):
    tmp, _, _ = runs
    other = _write_config(tmp / "other.yaml", tiny_config(total_steps=16 * 8 * 6, lr=0.002))
    _refused(capsys, _resume(tmp / "killed", "--config", str(other)), f"--config {other} conflicts")


# --- moved from test_ppo.py: training runs through the CLI ----------------------------------------


def _run_cli(args):
    assert eqtrack(args) == 0


def test_resume_reproduces_uninterrupted_run(tmp_path):
    conf = _write_config(tmp_path / "tiny.yaml", tiny_config(total_steps=16 * 8 * 6))
    common = ["train", "--system", "particle", "--variant", "tr3", "--seeds", "2", "--config", str(conf),
              "--checkpoint-every", "2", "--quiet", "--check-envs", "0"]
    _run_cli(common + ["--out", str(tmp_path / "full")])
    _run_cli(common + ["--out", str(tmp_path / "cut"), "--stop-after", "2"])
    assert json.loads((tmp_path / "cut" / "checkpoint.json").read_text())["done_updates"] == 2
    assert not (tmp_path / "cut" / "policy.json").exists()
    _run_cli(["train", "--resume", str(tmp_path / "cut"), "--quiet", "--check-envs", "0"])
    for name in ("seed_0.npz", "seed_1.npz", "policy.npz"):
        with np.load(tmp_path / "full" / name) as a, np.load(tmp_path / "cut" / name) as b:
            assert a.files == b.files
            for k in a.files:
                np.testing.assert_array_equal(a[k], b[k], err_msg=f"{name}:{k}")
    assert (tmp_path / "full" / "curves.csv").read_text() == (tmp_path / "cut" / "curves.csv").read_text()
    for f in ("config.yaml", "run.json", "curve.png", "git_commit.txt"):
        assert (tmp_path / "cut" / f).is_file()
    from eqtrack_ros.policy import load_policy

    p = load_policy(tmp_path / "cut" / "policy.json")
    assert p.metadata["training"]["env_steps"] == 16 * 8 * 6
    # a checkpoint from another profile is refused (exit status 2, nothing trained)
    meta = json.loads((tmp_path / "cut" / "checkpoint.json").read_text())
    meta["profile_hash"] = "ffffffffffffffff"
    (tmp_path / "cut" / "checkpoint.json").write_text(json.dumps(meta))
    assert eqtrack(["train", "--resume", str(tmp_path / "cut"), "--quiet", "--check-envs", "0"]) == 2


def test_train_refuses_to_overwrite_a_previous_run(tmp_path, capsys):
    conf = _write_config(tmp_path / "tiny.yaml", tiny_config(total_steps=16 * 8 * 2))
    common = ["train", "--system", "particle", "--variant", "tr3", "--seeds", "2", "--config", str(conf),
              "--quiet", "--check-envs", "0", "--out", str(tmp_path / "run")]
    _run_cli(common)
    before = (tmp_path / "run" / "seed_1.npz").read_bytes()
    assert eqtrack(common) == 2  # refused: nothing of the first run is touched
    assert "holds a previous run" in capsys.readouterr().err
    assert (tmp_path / "run" / "seed_1.npz").read_bytes() == before
    # --overwrite replaces it, and leaves no stale file of the old run (seed_1 of 2 seeds, now 1 seed)
    one = [a if a != "2" else "1" for a in common]
    _run_cli(one + ["--overwrite"])
    assert (tmp_path / "run" / "seed_0.npz").is_file() and not (tmp_path / "run" / "seed_1.npz").exists()
    assert json.loads((tmp_path / "run" / "run.json").read_text())["seeds"] == [0]
    # --all-variants refuses before training any variant when one of them holds a previous run
    out = tmp_path / "all"
    (out / "tr3").mkdir(parents=True)
    (out / "tr3" / "run.json").write_text("{}")
    allv = ["train", "--system", "particle", "--all-variants", "--seeds", "1", "--config", str(conf), "--quiet",
            "--check-envs", "0", "--out", str(out)]
    assert eqtrack(allv) == 2
    assert "holds a previous run" in capsys.readouterr().err
    assert sorted(p.name for p in out.iterdir()) == ["tr3"]  # tr3xr3 (trained first) was not started


def test_unnormalised_training_exports_raw_observation_policy(tmp_path, monkeypatch):
    """normalize_observations: false trains on raw, unclipped observations; the exported file says
    normalisation "none" and gives the training-time actor's actions, also far outside ±obs_clip."""
    from eqtrack_ros.policy import load_policy, mlp

    captured = {}
    real = ppo.train_seeds

    def spy(*args, **kw):
        rs, m = real(*args, **kw)
        captured["rs"] = rs
        return rs, m

    monkeypatch.setattr(ppo, "train_seeds", spy)
    c = tiny_config(normalize_observations=False, total_steps=16 * 8 * 2)
    conf = _write_config(tmp_path / "raw.yaml", c)
    _run_cli(["train", "--system", "particle", "--variant", "tr3xr3", "--seeds", "1", "--config", str(conf),
              "--quiet", "--check-envs", "0", "--out", str(tmp_path / "run")])
    p = load_policy(tmp_path / "run" / "seed_0.json")
    assert p.metadata["observation"]["normalisation"] == {"kind": "none"}
    assert p.obs_normalisation == "none" and p.obs_clip is None
    actor = [(np.asarray(w[0]), np.asarray(b[0])) for w, b in captured["rs"].params["actor"]]  # seed 0's
    obs = np.random.default_rng(0).normal(scale=5.0 * c.obs_clip, size=(128, p.obs_size)).astype(np.float32)
    assert np.abs(obs).max() > 2 * c.obs_clip
    trained = np.asarray(mlp(jnp, actor, jnp.asarray(obs), c.activation))  # training's norm() is the identity
    np.testing.assert_allclose(p.act_numpy(obs), trained, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(np.asarray(jax.vmap(p.mean_action)(obs)), trained, rtol=1e-5, atol=1e-6)
    # with normalisation on (Astrobee and quadrotor recipes; the particle trains on raw observations), the export
    # is running_mean_std with the config's clip
    assert ppo.policy_normalisation(tiny_config(normalize_observations=True)) == {"normalisation": "running_mean_std",
                                                                            "obs_clip": 10.0}


def test_skip_done_resumes_an_interrupted_variant(tmp_path, capsys):
    """`--all-variants --skip-done` continues a variant's interrupted identical run from its checkpoint
    (even with --overwrite, as make_policies passes) — the same policy as an uninterrupted run."""
    conf = _write_config(tmp_path / "tiny.yaml", tiny_config(total_steps=16 * 8 * 6))
    one = ["train", "--system", "particle", "--variant", "tr3", "--seeds", "1", "--config", str(conf),
           "--checkpoint-every", "2", "--quiet", "--check-envs", "0"]
    _run_cli(one + ["--out", str(tmp_path / "full")])
    _run_cli(one + ["--out", str(tmp_path / "all" / "tr3"), "--stop-after", "2"])
    capsys.readouterr()
    _run_cli(["train", "--system", "particle", "--all-variants", "--seeds", "1", "--config", str(conf), "--quiet",
              "--check-envs", "0", "--out", str(tmp_path / "all"), "--skip-done", "--overwrite"])
    assert "particle/tr3: resuming the interrupted identical run" in capsys.readouterr().out
    with np.load(tmp_path / "full" / "policy.npz") as a, np.load(tmp_path / "all" / "tr3" / "policy.npz") as b:
        for k in a.files:
            np.testing.assert_array_equal(a[k], b[k], err_msg=k)
