"""The deployed default (issue 15 §3): `eqtrack select-default` ranks every shipped policy of the candidate
variants on a plant set and writes policies/<system>/deployed.json; the tracker, `default_policy_path` and an
offline replay use it; a flight's policy is found again by its weights digest."""

from __future__ import annotations

import json
import math
import shutil
from pathlib import Path
from types import SimpleNamespace

import pytest

import eqtrack_ros.policy as policy_mod
from eqtrack_ros.cli import main as eqtrack
from eqtrack_ros.config import ConfigError
from eqtrack_ros.evaluation import deployment
from eqtrack_ros.policy import (DEPLOYED_FILE, SOURCE_POLICY_DIR, PolicyError, default_policy_path, load_policy,
                                read_deployed)
from eqtrack_ros.variants import full_reduction, get_variant

from registry_testing import SYSTEM_NAMES


def _row(policy, diverged, settled, full, variant="v"):
    return {"variant": variant, "policy": policy, "diverged": diverged, "rollouts": 20,
            "rms_position_cm": full, "rms_settled_position_cm": settled}


def test_selection_rule_divergence_then_settled_band_then_full_horizon():
    rows = [_row("a", 1, 0.1, 1.0), _row("b", 0, 2.0, 3.0), _row("c", 0, 1.0, 9.0), _row("d", 0, 1.0, 4.0),
            _row("e", 0, None, 0.5), _row("f", 0, math.nan, 0.1), _row("g", 0, 1.09, 3.5), _row("h", 0, 1.11, 2.0)]
    # a diverging policy never wins; within 10 % of the lowest settled RMS (1.0): c, d, g; of those the lowest
    # full-horizon RMS: g (h is 11 % off settled; e, f have no finite settled RMS)
    assert deployment.select(rows)["policy"] == "g"
    assert deployment.select([r for r in rows if r["policy"] != "g"])["policy"] == "d"
    assert deployment.select([_row("x", 2, 1.0, 1.0), _row("y", 1, 5.0, 9.0)])["policy"] == "y"
    assert deployment.select([_row("x", 3, None, None), _row("y", 3, None, 2.0)])["policy"] == "y"  # all diverged
    order = [r["policy"] for r in sorted(rows, key=deployment.rank_key)]
    assert order == ["d", "c", "g", "h", "b", "f", "e", "a"]  # display order: diverged, settled, full
    with pytest.raises(ConfigError):
        deployment.select([])


def test_a_robust_policy_worse_on_the_nominal_plant_is_not_admissible():
    """Rule step 0 (issue 15 §3: keep the nominal ones if the robust ones are worse on the nominal plant)."""
    full = full_reduction("quadrotor")
    nominal = [_row("n0", 0, 0.6, 3.3, full), _row("n1", 0, 0.8, 3.5, full),  # the bar: settled 0.7, full 3.4
               _row("r0", 0, 0.72, 3.55, "rob"),    # 2.9 % / 4.4 % over the bar: admissible
               _row("r1", 0, 0.01, 3.60, "rob"),    # precise, but 5.9 % over on the full horizon
               _row("r2", 0, 0.75, 3.40, "rob"),    # 7.1 % over settled
               _row("r3", 0, None, 3.0, "rob")]     # no finite settled RMS
    ref = deployment.nominal_reference("quadrotor", nominal)
    assert ref["variant"] == full and ref["seeds"] == 2 and ref["tolerance"] == deployment.NOMINAL_TOLERANCE
    assert ref["rms_settled_position_cm"] == pytest.approx(0.7) and ref["rms_position_cm"] == pytest.approx(3.4)
    realistic = [_row("n0", 9, 90.0, 99.0, full), _row("n1", 0, 5.0, 6.0, full), _row("r0", 0, 1.0, 4.0, "rob"),
                 _row("r1", 0, 0.2, 3.0, "rob"), _row("r2", 0, 0.3, 2.0, "rob"), _row("r3", 0, 0.1, 1.0, "rob")]
    rows = deployment.mark_admissible(realistic, nominal, ref)
    assert [r["admissible"] for r in rows] == [True, True, True, False, False, False]
    assert rows[3]["nominal_rms_settled_position_cm"] == 0.01 and rows[3]["nominal_rms_position_cm"] == 3.6
    assert "admissible" not in realistic[0]  # new rows, the inputs untouched
    # r1-r3 are better on `realistic` but are not admissible: r0 wins; the full reduction's own files always are
    assert deployment.select(rows)["policy"] == "r0"
    assert deployment.select(rows[:2] + rows[3:])["policy"] == "n1"
    assert [r["policy"] for r in sorted(rows, key=deployment.rank_key)][:3] == ["r0", "n1", "n0"]
    # without full-reduction files there is no bar: every row is admissible and the rule is steps 1-3
    assert deployment.nominal_reference("quadrotor", nominal[2:]) is None
    assert deployment.select(deployment.mark_admissible(realistic[2:], nominal[2:], None))["policy"] == "r3"
    with pytest.raises(ConfigError, match="admissible"):
        deployment.select(rows[3:])


def test_a_policy_that_diverges_where_the_analytic_controller_does_not_is_not_admissible():
    """Rule step 0b: a file that diverged at a sweep point inside the analytic controller's divergence-free range
    is not admissible; when no admissible file passes, the rule falls back to step 0a (and the rows still say
    where each diverged); without a sweep check (--no-sweeps) nothing changes."""
    rows = [dict(_row("a", 0, 0.1, 1.0), admissible=True), dict(_row("b", 0, 0.5, 2.0), admissible=True),
            dict(_row("c", 0, 0.01, 0.5), admissible=False)]
    failures = {("v", "a"): ["mass=0.7"], ("v", "b"): [], ("v", "c"): []}
    marked, none_passed = deployment.mark_sweeps(rows, failures)
    assert not none_passed
    assert [r["admissible"] for r in marked] == [False, True, False]  # c stays out (step 0a)
    assert marked[0]["sweep_diverged"] == ["mass=0.7"] and "sweep_diverged" not in rows[0]
    assert deployment.select(marked)["policy"] == "b"  # a settles lower, but diverged at mass 0.7
    fallback, none_passed = deployment.mark_sweeps(rows, {("v", "a"): ["delay=3"], ("v", "b"): ["wind=4"],
                                                          ("v", "c"): []})
    assert none_passed
    assert [r["admissible"] for r in fallback] == [True, True, False]
    assert deployment.select(fallback)["policy"] == "a"
    unchecked, none_passed = deployment.mark_sweeps(rows, None)
    assert not none_passed
    assert [r["sweep_diverged"] for r in unchecked] == [None] * 3
    assert deployment.select(unchecked)["policy"] == "a"


def test_sweep_points_lie_inside_the_analytic_range_and_failures_match_the_evaluation(monkeypatch):
    """sweep_points: the analytic controller's divergence-free range per axis and its non-nominal values;
    sweep_failures: per file, the points where evaluate's protocol saw a diverged rollout."""
    from eqtrack_ros.evaluation import protocol, robustness
    from eqtrack_ros.systems import make_system

    system = make_system("particle")
    monkeypatch.setattr(robustness, "axes_for", lambda _s: ("delay", "mass"))
    proto = dict(n=2, duration=12.0, seed=0)
    points = deployment.sweep_points(system, log=lambda m: None, **proto)
    assert points["controller"] == "pd" and set(points["axes"]) == {"delay", "mass"}
    for axis, pt in points["axes"].items():
        lo, hi = pt["range"]
        assert pt["values"] == [v for v in robustness.axis_values(system, axis)
                                if lo <= v <= hi and v != robustness.NOMINAL_VALUE.get(axis, 0.0)]
    # made-up points: a wind of 1.5 m/s^2, beyond the particle's whole force authority (|u_i| <= 1 N on 1 kg), so
    # every policy must drift away (a seed-specific failure would not survive retraining), and a mild mass error
    bad = {"controller": "pd", "axes": {"wind": {"range": [0, 0], "values": [1.5]},
                                        "mass": {"range": [1, 1], "values": [1.15]}}}
    failures = deployment.sweep_failures(system, ["tr3xr3"], bad, log=lambda m: None, **proto)
    files = deployment.candidate_files("particle", "tr3xr3")
    assert set(failures) == {("tr3xr3", f"tr3xr3/{f.name}") for f in files}
    assert all(f == ["wind=1.5"] for f in failures.values()), failures
    for f in (files[0], files[6]):
        for axis, v in (("wind", 1.5), ("mass", 1.15)):
            ev = protocol.evaluate_policies(system, [f], variant="tr3xr3",
                                            plant=robustness.axis_model(system, axis, v), **proto)
            diverged = bool(ev.diverged()[0] > 0)  # evaluate's one definition (test_evaluate tests it)
            assert (f"{axis}={v:g}" in failures[("tr3xr3", f"tr3xr3/{f.name}")]) == diverged


@pytest.fixture
def policy_dir(tmp_path, monkeypatch):
    """A private policies/ tree (source dir patched, no share dir) holding two seeds of particle tr3xr3 and r3."""
    root = tmp_path / "policies"
    for variant in ("tr3xr3", "r3"):
        d = root / "particle" / variant
        d.mkdir(parents=True)
        for k in (0, 1):
            for ext in (".json", ".npz"):
                shutil.copyfile(SOURCE_POLICY_DIR / "particle" / variant / f"seed_{k}{ext}", d / f"seed_{k}{ext}")
        for ext in (".json", ".npz"):
            shutil.copyfile(SOURCE_POLICY_DIR / "particle" / f"{variant}{ext}", root / "particle" / f"{variant}{ext}")
    monkeypatch.setattr(policy_mod, "SOURCE_POLICY_DIR", root)
    monkeypatch.setattr(policy_mod, "_share_policy_dir", lambda: None)
    return root


def test_select_default_writes_the_best_candidate_and_the_tracker_flies_it(policy_dir, capsys):
    from eqtrack_ros.tracker.core import make_tracker_controller

    # without deployed.json the default is the full reduction's best-seed file
    assert default_policy_path("particle") == policy_dir / "particle" / "tr3xr3.json"
    rc = eqtrack(["select-default", "--system", "particle", "--variant", "tr3xr3", "--variant", "r3",
                  "--policies", str(policy_dir), "--plant", "realistic", "--trajectories", "2", "--duration", "12",
                  "--quiet", "--no-sweeps"])
    assert rc == 0
    doc = json.loads((policy_dir / "particle" / DEPLOYED_FILE).read_text())
    assert len(doc["candidates"]) == 4 and doc["plant"] == "realistic"
    assert {c["policy"] for c in doc["candidates"]} == {f"{v}/seed_{k}.json" for v in ("tr3xr3", "r3") for k in (0, 1)}
    best = deployment.select(doc["candidates"])
    assert doc["policy"] == best["policy"] and doc["variant"] == best["variant"] == doc["selected"]["variant"]
    assert all(c["rollouts"] == 2 and c["rms_position_cm"] > 0 for c in doc["candidates"])
    # rule step 0: every candidate's nominal-plant numbers, the bar the full reduction's seed mean there
    ref = doc["nominal_reference"]
    assert ref["variant"] == "tr3xr3" and ref["seeds"] == 2 and ref["plant"] == "nominal"
    mine = [c for c in doc["candidates"] if c["variant"] == "tr3xr3"]
    assert ref["rms_position_cm"] == pytest.approx(sum(c["nominal_rms_position_cm"] for c in mine) / 2)
    for c in doc["candidates"]:
        expect = c["variant"] == "tr3xr3" or (
            c["nominal_rms_position_cm"] <= 1.05 * ref["rms_position_cm"]
            and c["nominal_rms_settled_position_cm"] <= 1.05 * ref["rms_settled_position_cm"])
        assert c["admissible"] == expect
    assert doc["command"].startswith("eqtrack select-default --system particle --variant tr3xr3 --variant r3")
    assert doc["command"].endswith("--no-sweeps") and doc["sweep_points"] is None
    assert all(c["sweep_diverged"] is None for c in doc["candidates"])
    # the candidates' numbers are those of `eqtrack evaluate`'s protocol for that one file
    from eqtrack_ros.evaluation import protocol
    from eqtrack_ros.systems import make_system
    ev = protocol.evaluate_policies(make_system("particle"), [policy_dir / "particle" / best["policy"]], 2, 12.0,
                                    plant="realistic")
    assert ev.seed_rms(True)["position_cm"][0] == pytest.approx(best["rms_settled_position_cm"], rel=1e-6)

    deployed = policy_dir / "particle" / best["policy"]
    assert default_policy_path("particle") == deployed
    _, ctrl = make_tracker_controller("particle")  # no variant, no policy: the deployed default
    assert ctrl.digest == load_policy(deployed).digest and ctrl.name == f"policy:particle/{best['variant']}"
    _, ctrl = make_tracker_controller("particle", variant="r3")  # a named variant: its best-seed file
    assert ctrl.digest == load_policy(policy_dir / "particle" / "r3.json").digest
    assert f"best on 'realistic': {best['policy']}" in capsys.readouterr().out


@pytest.mark.parametrize("content, words", [
    ("{not json", "cannot read"),
    ('{"format_version": 1, "system": "particle", "variant": "tr3xr3", "plant": "realistic"}', "'policy'"),
    ('{"format_version": 1, "system": "astrobee", "variant": "se3", "policy": "tr3xr3.json", "plant": "r"}',
     "expected 'particle'"),
    ('{"format_version": 1, "system": "particle", "variant": "tr3xr3", "policy": "../x.json", "plant": "r"}',
     "inside"),
    ('{"format_version": 1, "system": "particle", "variant": "tr3xr3", "policy": "nope.json", "plant": "r"}',
     "does not exist"),
    ('{"format_version": 7, "system": "particle", "variant": "tr3xr3", "policy": "tr3xr3.json", "plant": "r"}',
     "format_version"),
])
def test_a_broken_deployed_file_is_an_error_never_a_silent_fallback(policy_dir, content, words):
    from eqtrack_ros.tracker.core import make_tracker_controller

    (policy_dir / "particle" / DEPLOYED_FILE).write_text(content)
    with pytest.raises(PolicyError, match=words):
        default_policy_path("particle")
    with pytest.raises(ConfigError, match=words):
        make_tracker_controller("particle")


def test_select_default_refuses_unknown_plants_and_variants(policy_dir, capsys):
    assert eqtrack(["select-default", "--system", "particle", "--plant", "nosuchplant", "--policies",
                    str(policy_dir)]) == 2
    assert "unknown plant set 'nosuchplant'" in capsys.readouterr().err
    assert eqtrack(["select-default", "--system", "particle", "--variant", "se3", "--policies",
                    str(policy_dir), "--trajectories", "1", "--duration", "1"]) == 2
    assert "no shipped policy files for particle/se3" in capsys.readouterr().err
    assert not (policy_dir / "particle" / DEPLOYED_FILE).exists()


@pytest.mark.parametrize("system", SYSTEM_NAMES)
def test_shipped_deployed_defaults_are_consistent(system):
    """Each system's shipped deployed.json names an existing policy of its variant, chosen by the rule from the
    candidates it records (every shipped seed of the full reduction and of any shipped robust variant)."""
    path = SOURCE_POLICY_DIR / system / DEPLOYED_FILE
    assert path.is_file(), f"{path}: run `eqtrack select-default --system {system}`"
    d = read_deployed(path, system)
    doc = json.loads(path.read_text())
    assert doc["plant"] == "realistic" and doc["protocol"]["duration_s"] == 100.0
    assert doc["selected"] == deployment.select(doc["candidates"])
    assert doc["policy"] == doc["selected"]["policy"]
    assert load_policy(d.policy_path).variant.name == d.variant
    candidates = {c["policy"] for c in doc["candidates"]}
    for variant in deployment.default_candidates(system):
        for f in deployment.candidate_files(system, variant):
            assert f.relative_to(SOURCE_POLICY_DIR / system).as_posix() in candidates
    assert all(c["rollouts"] == 20 for c in doc["candidates"])
    assert default_policy_path(system) == d.policy_path
    # rule step 0 recomputed from the recorded nominal-plant numbers: the bar and every admissible flag
    nominal = [dict(c, rms_position_cm=c["nominal_rms_position_cm"],
                    rms_settled_position_cm=c["nominal_rms_settled_position_cm"]) for c in doc["candidates"]]
    ref = deployment.nominal_reference(system, nominal)  # the same mean in another order: equal to rounding
    for key, value in ref.items():
        assert doc["nominal_reference"][key] == (pytest.approx(value, rel=1e-12) if key.startswith("rms") else value)
    assert doc["nominal_reference"]["variant"] == full_reduction(system)
    again = deployment.mark_admissible(doc["candidates"], nominal, doc["nominal_reference"])  # step 0a alone
    assert doc["selected"]["admissible"]
    # rule step 0b: checked for every shipped default; admissible = step 0a and no sweep divergence (unless none
    # passes), and the analytic controller's points lie in its range
    sweeps = doc["sweep_points"]
    assert sweeps is not None and not sweeps["met_by_none"] and "--no-sweeps" not in doc["command"]
    for pt in sweeps["axes"].values():
        assert all(pt["range"][0] <= v <= pt["range"][1] for v in pt["values"])
    for c, c0 in zip(doc["candidates"], again):
        assert isinstance(c["sweep_diverged"], list)
        assert c["admissible"] == (c0["admissible"] and not c["sweep_diverged"])


def test_quadrotor_default_is_the_robust_policy_and_evaluation_keeps_the_full_reduction():
    from eqtrack_ros.tracker.core import TrackerCore, make_tracker_controller

    system, ctrl = make_tracker_controller("quadrotor")
    assert ctrl.name == "policy:quadrotor/se2xr_robust_ri" and ctrl.memory_init is not None
    core = TrackerCore(system, ctrl, warm_feasibility=False)
    assert core.status()["policy_digest"] == load_policy(default_policy_path("quadrotor")).digest
    assert full_reduction("quadrotor") == "se2xr" and get_variant("quadrotor").name == "se2xr"  # Table I's
    assert default_policy_path("quadrotor", "se2xr") == SOURCE_POLICY_DIR / "quadrotor" / "se2xr.json"


def test_offline_replay_finds_the_file_that_flew_by_its_digest():
    from eqtrack_ros.bags.reader import BagError
    from eqtrack_ros.offline_replay import flight_controller, shipped_policy_with_digest

    seed = SOURCE_POLICY_DIR / "quadrotor" / "se2xr_robust" / "seed_3.json"
    digest = load_policy(seed).digest
    assert digest != load_policy(SOURCE_POLICY_DIR / "quadrotor" / "se2xr_robust.json").digest
    assert shipped_policy_with_digest("quadrotor", "se2xr_robust", digest) == seed
    assert shipped_policy_with_digest("quadrotor", "se2xr_robust", "0" * 16) is None
    flight = SimpleNamespace(system_name="quadrotor", controller_name="policy:quadrotor/se2xr_robust",
                             policy_digest=digest, bag=SimpleNamespace(path=Path("x.mcap")))
    _, ctrl, text = flight_controller(flight)
    assert ctrl.digest == digest and "seed_3.json" in text
    flight.policy_digest = "f" * 16
    with pytest.raises(BagError, match="none of the shipped policies"):
        flight_controller(flight)
    flight.policy_digest = ""  # an older bag: the variant's shipped best-seed file, as before
    _, ctrl, _ = flight_controller(flight)
    assert ctrl.digest == load_policy(SOURCE_POLICY_DIR / "quadrotor" / "se2xr_robust.json").digest
