"""verify-symmetry: all eight reductions are MDP homomorphisms; broken ones are caught."""

import dataclasses
import json
import subprocess
import sys

import jax.numpy as jnp
import pytest

from eqtrack_ros import verify
from eqtrack_ros.quotients import SE3, all_variants, get_variant
from eqtrack_ros.systems import make_system


@pytest.mark.parametrize("variant", all_variants(), ids=lambda v: v.key)
def test_every_variant_passes(variant):
    report = verify.verify_variant(make_system(variant.system), variant, samples=256)
    assert report.passed, report.residuals


def test_absolute_position_in_observation_is_rejected():
    """Keeping r in the particle's reduced observation breaks invariance under translations."""
    good = get_variant("particle", "tr3xr3")
    broken = dataclasses.replace(
        good,
        name="broken",
        layout=good.layout + (("r", 3),),
        observe=lambda system, s: jnp.concatenate([good.observe(system, s), s.x.r]),
    )
    report = verify.verify_variant(make_system("particle"), broken, samples=64)
    assert not report.passed
    assert report.residuals["invariance"] > 1.0 and report.residuals["transition"] > 1.0


def test_world_frame_velocity_in_observation_is_rejected():
    """The paper's public code kept world-frame velocities in the reduced Astrobee observation."""
    good = get_variant("astrobee", "se3")
    broken = dataclasses.replace(
        good, name="world_v", observe=lambda system, s: jnp.concatenate([good.observe(system, s), s.x.R @ s.x.v])
    )
    report = verify.verify_variant(make_system("astrobee"), broken, samples=64)
    assert not report.passed and report.residuals["invariance"] > 1e-2


def test_quadrotor_is_not_se3_symmetric():
    """Gravity breaks SE(3): claiming the full group fails (R^T e3 changes under tilting)."""
    good = get_variant("quadrotor", "se2xr")
    broken = dataclasses.replace(good, name="se3", group=SE3)
    report = verify.verify_variant(make_system("quadrotor"), broken, samples=64)
    assert not report.passed and report.residuals["invariance"] > 1e-2


def test_wrong_lift_is_rejected():
    good = get_variant("particle", "tr3xr3")
    broken = dataclasses.replace(good, name="nolift", lift=lambda system, s, a: system.to_actuator(a))
    report = verify.verify_variant(make_system("particle"), broken, samples=64)
    assert report.residuals["lift"] > 1e-2 and not report.passed


def test_cli_writes_json_and_fails_on_broken(tmp_path):
    out = tmp_path / "sym.json"
    proc = subprocess.run(
        [sys.executable, "-m", "eqtrack_ros.cli", "verify-symmetry", "--system", "particle", "--samples", "64",
         "--json", str(out)],
        capture_output=True, text=True, timeout=300,
    )
    assert proc.returncode == 0, proc.stderr
    rows = json.loads(out.read_text())
    assert [r["variant"] for r in rows] == ["baseline", "r3", "tr3", "tr3xr3"]
    assert all(r["passed"] and r["tolerance"] == verify.TOLERANCE for r in rows)
    assert "PASS" in proc.stdout
    proc = subprocess.run(
        [sys.executable, "-m", "eqtrack_ros.cli", "verify-symmetry", "--system", "particle", "--variant", "se3"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2 and "unknown variant 'se3'" in proc.stderr
