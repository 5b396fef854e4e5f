"""verify-symmetry: all eight reductions are MDP homomorphisms; broken ones are caught."""

import dataclasses
import json
import subprocess
import sys

import jax.numpy as jnp
import pytest

from eqtrack_ros import symmetry, variants
from eqtrack_ros.cli import main as eqtrack
from eqtrack_ros.variants import SE3, all_variants, get_variant
from eqtrack_ros.systems import Particle, make_system
from eqtrack_ros.systems.base import alpha

# dim S of (x, x_d, u_d): particle 6 + 6 + 3; rigid bodies (SO(3) 3 + 9) x 2 + m
STATE_DIM = {"particle": 15, "astrobee": 30, "quadrotor": 28}
GROUP_DIM = {"baseline": 0, "r3": 3, "tr3": 6, "tr3xr3": 9, "se3": 6, "se2xr": 4}


@pytest.mark.parametrize("variant", all_variants(), ids=lambda v: v.key)
def test_every_variant_passes(variant):
    report = symmetry.verify_variant(make_system(variant.system), variant, samples=256)
    assert report.passed, report.residuals
    assert set(report.residuals) == set(symmetry.CHECKS)
    # p(s) is a chart of the orbit space: rank dp/ds = dim S - dim G at every sampled state
    expected = STATE_DIM[variant.system] - GROUP_DIM[variant.name]
    assert (report.state_dim, report.group_dim) == (STATE_DIM[variant.system], GROUP_DIM[variant.name])
    assert report.rank == (expected, expected)
    assert report.as_dict()["information"]["expected_rank"] == expected


def test_absolute_position_in_observation_is_rejected():
    """Keeping r in the particle's reduced observation breaks invariance under translations."""
    good = get_variant("particle", "tr3xr3")
    broken = dataclasses.replace(
        good,
        name="broken",
        layout=good.layout + (("r", 3),),
        observe=lambda system, s: jnp.concatenate([good.observe(system, s), s.x.r]),
    )
    report = symmetry.verify_variant(make_system("particle"), broken, samples=64)
    assert not report.passed
    assert report.residuals["invariance"] > 1.0 and report.residuals["transition"] > 1.0


def test_world_frame_velocity_in_observation_is_rejected():
    """The paper's public code kept world-frame velocities in the reduced Astrobee observation."""
    good = get_variant("astrobee", "se3")
    broken = dataclasses.replace(
        good, name="world_v", observe=lambda system, s: jnp.concatenate([good.observe(system, s), s.x.R @ s.x.v])
    )
    report = symmetry.verify_variant(make_system("astrobee"), broken, samples=64)
    assert not report.passed and report.residuals["invariance"] > 1e-2


def test_quadrotor_is_not_se3_symmetric():
    """Gravity breaks SE(3): claiming the full group fails (R^T e3 changes under tilting)."""
    good = get_variant("quadrotor", "se2xr")
    broken = dataclasses.replace(good, name="se3", group=SE3)
    report = symmetry.verify_variant(make_system("quadrotor"), broken, samples=64)
    assert not report.passed and report.residuals["invariance"] > 1e-2


def test_wrong_lift_is_rejected():
    good = get_variant("particle", "tr3xr3")
    broken = dataclasses.replace(good, name="nolift", lift=lambda system, s, a: system.to_actuator(a))
    report = symmetry.verify_variant(make_system("particle"), broken, samples=64)
    assert report.residuals["lift"] > 1e-2 and not report.passed


def test_lift_that_is_not_equivariant_is_rejected():
    """A residual lift on a controller that reads a world-frame quantity (here the world velocity R v, fed back
    as a body force) still inverts its h, but lift(Φ_g s, a) != Ψ_g lift(s, a): the lifted policy would act
    differently on two states of one orbit. The equivariant residual lift passes."""
    good = get_variant("astrobee", "se3_robust_res")

    def c(system, s):
        return variants.analytic_command(system, s, "geometric") + jnp.concatenate([jnp.zeros(3), 0.5 * (s.x.R @ s.x.v)])

    broken = dataclasses.replace(good, name="world_residual",
                                 lift=lambda system, s, a: c(system, s) + system.action_scale * a,
                                 action_map=lambda system, s, u: (u - c(system, s)) / system.action_scale)
    system = make_system("astrobee")
    report = symmetry.verify_variant(system, broken, samples=64)
    assert report.residuals["lift"] > 1e-2 and not report.passed
    assert symmetry.verify_variant(system, good, samples=64).passed


def test_observation_that_drops_information_is_rejected():
    """(r - r_d, 0): still invariant, rewarded and transported consistently, but it has lost v - v_d; the
    rank of dp/ds (3) is below dim S - dim G (6), so verification fails on the information check alone."""
    good = get_variant("particle", "tr3xr3")
    broken = dataclasses.replace(
        good, name="no_dv", observe=lambda system, s: jnp.concatenate([s.x.r - s.x_d.r, jnp.zeros(3)])
    )
    report = symmetry.verify_variant(make_system("particle"), broken, samples=64)
    assert not report.passed
    assert report.rank == (3, 3) and report.residuals["information"] == 3.0
    assert all(report.residuals[c] <= symmetry.TOLERANCE for c in symmetry.CHECKS if c != "information"), report.residuals


def test_every_group_states_its_dimension():
    """The information check needs dim G: every registered variant's group has one, and it is what the
    quotient drops (dim S - obs directions seen), so a wrong dim fails verification."""
    good = get_variant("particle", "tr3xr3")
    assert good.group.dim == 9
    wrong = dataclasses.replace(good, name="wrong_dim", group=dataclasses.replace(good.group, dim=6))
    report = symmetry.verify_variant(make_system("particle"), wrong, samples=16)
    assert not report.passed and report.residuals["information"] == 3


class AbsolutePositionCost(Particle):
    """J_X on the absolute position r instead of r - r_d: not invariant under translations."""

    def tracking_cost(self, x, x_d):
        c = self.profile.costs
        return alpha(x.r, c.c_r, c.a_r) + c.c_v * jnp.linalg.norm(x.v - x_d.v)


class AbsolutePositionTermination(Particle):
    """Terminates on |r| instead of |r - r_d|: an episode's end depends on where the pair is in the world."""

    def terminated(self, x, x_d):
        t = self.profile.termination
        return (jnp.linalg.norm(x.r) > t.max_position_error) | (jnp.linalg.norm(x.v - x_d.v) > t.max_velocity_error)


def test_reward_check_fires_on_absolute_position_cost():
    system = AbsolutePositionCost(make_system("particle").profile)
    report = symmetry.verify_variant(system, get_variant("particle", "tr3"), samples=64)
    assert not report.passed and report.residuals["reward"] > 1e-2, report.residuals
    # the observation and dynamics are untouched: only the reward check catches it
    assert all(report.residuals[c] <= symmetry.TOLERANCE for c in symmetry.CHECKS if c != "reward"), report.residuals


def test_termination_check_fires_on_absolute_position_rule():
    system = AbsolutePositionTermination(make_system("particle").profile)
    report = symmetry.verify_variant(system, get_variant("particle", "tr3"), samples=64)
    assert not report.passed and report.residuals["termination"] == 1.0, report.residuals
    assert all(report.residuals[c] <= symmetry.TOLERANCE for c in symmetry.CHECKS if c != "termination"), report.residuals


def test_cli_exits_1_and_prints_failed_for_a_broken_variant(monkeypatch, capsys, tmp_path):
    """A registered variant that fails makes `eqtrack verify-symmetry` print FAILED and exit 1 (in-process)."""
    good = get_variant("particle", "tr3xr3")
    broken = dataclasses.replace(
        good, name="broken", observe=lambda system, s: jnp.concatenate([good.observe(system, s), s.x.r])
    )
    # the registry of this test: one good particle variant and the broken one (registered as a user would)
    monkeypatch.setattr(variants, "VARIANTS", {("particle", "tr3xr3"): good})
    variants.register(broken)
    out = tmp_path / "sym.json"
    rc = eqtrack(["verify-symmetry", "--system", "particle", "--variant", "broken", "--samples", "16",
                  "--json", str(out)])
    captured = capsys.readouterr()
    assert rc == 1
    assert "FAILED: particle/broken exceed the tolerance" in captured.err
    assert "FAIL" in captured.out and "all 1 variants pass" not in captured.out
    (row,) = json.loads(out.read_text())
    assert row["variant"] == "broken" and row["passed"] is False
    # all of the system's variants: the good one passes, the failure names only the broken one
    rc = eqtrack(["verify-symmetry", "--system", "particle", "--samples", "16"])
    captured = capsys.readouterr()
    assert rc == 1
    assert captured.err.strip() == "FAILED: particle/broken exceed the tolerance"
    assert captured.out.count("PASS") == 1 and captured.out.count("FAIL") == 1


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
    assert all(r["passed"] and r["tolerance"] == symmetry.TOLERANCE for r in rows)
    assert "PASS" in proc.stdout
    proc = subprocess.run(
        [sys.executable, "-m", "eqtrack_ros.cli", "verify-symmetry", "--system", "particle", "--variant", "se3"],
        capture_output=True, text=True, timeout=120,
    )
    assert proc.returncode == 2 and "unknown variant 'se3'" in proc.stderr
