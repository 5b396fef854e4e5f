"""Evaluation: metrics on hand-made trajectories, Table I aggregation, seeds, the CLI's JSON schema."""

from __future__ import annotations

import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqtrack_ros import lie
from eqtrack_ros.evaluation import protocol
from eqtrack_ros import references as rf
from eqtrack_ros.cli import main
from eqtrack_ros.evaluation.metrics import sample_squared_errors
from eqtrack_ros.policy import load_policy, save_policy
from eqtrack_ros.variants import get_variant
from eqtrack_ros.systems import PointMassState, RigidBodyState, make_system
from eqtrack_ros.tracking import TrackingState

from registry_testing import RIGID_BODY_NAMES


def _rot(axis, angle):
    """Rotation matrix about a coordinate axis, built in numpy (independent of lie.py)."""
    c, s = np.cos(angle), np.sin(angle)
    i, j = [(1, 2), (2, 0), (0, 1)][axis]
    m = np.eye(3)
    m[i, i], m[i, j], m[j, i], m[j, j] = c, -s, s, c
    return m


def test_squared_errors_by_hand():
    p = make_system("particle")
    e = sample_squared_errors(p, PointMassState(jnp.array([0.03, 0.04, 0.0]), jnp.array([0.0, 0.0, 0.1])),
                                PointMassState(jnp.zeros(3), jnp.zeros(3)))
    assert set(e) == {"position_cm", "velocity_cm_s"}
    np.testing.assert_allclose([e["position_cm"], e["velocity_cm_s"]], [25.0, 100.0], rtol=1e-5)
    a = make_system("astrobee")
    R = lie.rotz(jnp.float32(0.3))
    x = RigidBodyState(R=R, r=jnp.zeros(3), w=jnp.array([0.0, 0.0, 0.2]), v=jnp.array([0.1, 0.0, 0.0]))
    x_d = RigidBodyState(R=jnp.eye(3), r=jnp.array([0.0, 0.0, 0.02]), w=jnp.zeros(3), v=jnp.zeros(3))
    e = sample_squared_errors(a, x, x_d)
    np.testing.assert_allclose(e["position_cm"], 4.0, rtol=1e-5)
    np.testing.assert_allclose(e["velocity_cm_s"], 100.0, rtol=1e-5)  # |R v| = 0.1 m/s in any frame
    np.testing.assert_allclose(e["rotation_rad"], 0.09, rtol=1e-4)
    np.testing.assert_allclose(e["angular_velocity_rad_s"], 0.04, rtol=1e-5)


def test_squared_errors_on_a_moving_rotated_reference():
    """evaluation/metrics.py's definitions where the frames matter: a moving, rotated and tilted reference and a state
    with another attitude. Velocity error in the world frame |R v - R_d v_d|, rotation angle |log(R^T R_d)|,
    angular-velocity error body minus body |w - w_d|; each alternative (body-frame velocity, world-frame rates)
    differs from the documented value by far more than the tolerance, so a frame mix-up fails."""
    R = _rot(2, 0.2) @ _rot(1, -0.3)
    R_d = _rot(2, 1.5) @ _rot(0, 0.4)  # yaw 1.5 rad and a 0.4 rad tilt
    r, r_d = np.array([0.5, -0.2, 1.0]), np.array([0.45, -0.1, 1.05])
    v, v_d = np.array([0.1, -0.05, 0.02]), np.array([0.2, 0.1, -0.05])  # body frames
    w, w_d = np.array([0.05, 0.1, -0.2]), np.array([0.3, -0.1, 0.15])
    f32 = lambda a: jnp.asarray(a, jnp.float32)  # noqa: E731
    x = RigidBodyState(R=f32(R), r=f32(r), w=f32(w), v=f32(v))
    x_d = RigidBodyState(R=f32(R_d), r=f32(r_d), w=f32(w_d), v=f32(v_d))
    want = {
        "position_cm": 1e4 * np.sum((r - r_d) ** 2),
        "velocity_cm_s": 1e4 * np.sum((R @ v - R_d @ v_d) ** 2),
        "rotation_rad": np.arccos((np.trace(R.T @ R_d) - 1.0) / 2.0) ** 2,
        "angular_velocity_rad_s": np.sum((w - w_d) ** 2),
    }
    # the alternatives a frame bug would give are far from the documented values (the test can tell them apart)
    assert abs(1e4 * np.sum((v - v_d) ** 2) - want["velocity_cm_s"]) > 0.5 * want["velocity_cm_s"]
    assert abs(np.sum((R @ w - R_d @ w_d) ** 2) - want["angular_velocity_rad_s"]) > 0.2 * want["angular_velocity_rad_s"]
    assert abs(np.arccos((np.trace(R @ R_d) - 1.0) / 2.0) ** 2 - want["rotation_rad"]) > 0.2 * want["rotation_rad"]
    for name in RIGID_BODY_NAMES:  # the rigid bodies share the definitions
        e = sample_squared_errors(make_system(name), x, x_d)
        assert set(e) == set(want)
        for k, value in want.items():
            np.testing.assert_allclose(e[k], value, rtol=1e-4, err_msg=f"{name}: {k}")


def test_table_one_aggregation_by_hand():
    s = make_system("particle")
    times = np.arange(4) * 5.0  # 0, 5, 10, 15 s: the last two are "settled"
    e = np.array([[[1, 1, 1, 1], [3, 3, 1, 1]], [[2, 2, 2, 2], [2, 2, 4, 4]]], float)  # (seeds, traj, T)
    sq = {"position_cm": e**2, "velocity_cm_s": (2 * e) ** 2}
    ev = protocol.Evaluation(s, "hand", [0, 1], times, sq, np.zeros((2, 2)))
    traj = ev.trajectory_rms()["position_cm"]
    np.testing.assert_allclose(traj, [[1, np.sqrt(5)], [2, np.sqrt(10)]])
    seed = ev.seed_rms()["position_cm"]
    np.testing.assert_allclose(seed, [np.sqrt(24 / 8), np.sqrt(56 / 8)])
    agg = ev.aggregate()["position_cm"]
    np.testing.assert_allclose([agg["mean"], agg["std"]], [seed.mean(), abs(seed[0] - seed[1]) / 2])
    settled = ev.seed_rms(settled=True)["position_cm"]
    np.testing.assert_allclose(settled, [1.0, np.sqrt(40 / 4)])
    np.testing.assert_allclose(ev.aggregate()["velocity_cm_s"]["mean"], 2 * agg["mean"])
    assert ev.best_seed() == 0


def test_rollout_metrics_on_a_known_trajectory():
    """Reference at rest, zero force: the error is exactly |dr + dv t|, so its RMS is known in closed form."""
    s = make_system("particle")
    z = jnp.zeros(3)
    refs = rf.stack([rf.Reference(s, rf.LissajousCurve(z, z + 0.1, z, z))] * 2)  # A = 0: at rest
    dr = jnp.array([[0.1, 0.0, 0.0], [0.0, -0.2, 0.0]])
    dv = jnp.array([[0.0, 0.01, 0.0], [0.0, 0.0, 0.03]])
    x0 = PointMassState(r=dr, v=dv)
    steps = 400
    sq, max_err = protocol.rollout(s, lambda p, st: jnp.zeros(3), None, refs, x0, steps)
    t = np.arange(steps) * s.dt
    for i in range(2):
        err = np.linalg.norm(np.asarray(dr[i])[None] + np.asarray(dv[i])[None] * t[:, None], axis=1)
        np.testing.assert_allclose(np.sqrt(sq["position_cm"][0, i]), 100 * err, rtol=1e-4, atol=1e-4)
        np.testing.assert_allclose(sq["velocity_cm_s"][0, i], 1e4 * float(jnp.sum(dv[i] ** 2)), rtol=1e-4)
        np.testing.assert_allclose(max_err[0, i], err.max(), rtol=1e-4)


def _fake_policies(tmp_path, n=2):
    s = make_system("particle")
    v = get_variant("particle", "tr3xr3")
    rng = np.random.default_rng(0)
    out = tmp_path / "particle" / "tr3xr3"
    paths = []
    for k in range(n):
        layers = [(0.3 * rng.normal(size=(v.obs_size, 8)), 0.1 * rng.normal(size=8)),
                  (0.3 * rng.normal(size=(8, 3)), 0.1 * rng.normal(size=3))]
        paths.append(save_policy(out / f"seed_{k}", s, v, layers, np.zeros(3), rng.normal(size=v.obs_size),
                                 1.0 + rng.random(v.obs_size), hidden=(8,), training={"seed": k}))
    return out, paths


def test_stacked_seeds_equal_each_policys_own_controller(tmp_path):
    s = make_system("particle")
    _, paths = _fake_policies(tmp_path, 2)
    pols = [load_policy(p, s) for p in paths]
    params, command_for = protocol.stack_policies(pols)
    cmd = command_for(s)
    key = jax.random.PRNGKey(3)
    st = TrackingState(x=PointMassState(jnp.array([0.3, -0.2, 0.1]), jnp.array([0.1, 0.0, -0.1])),
                       x_d=PointMassState(jnp.zeros(3), jnp.array([0.2, 0.1, 0.0])),
                       u_d=0.3 * jax.random.normal(key, (3,)), t=jnp.int32(0))
    stacked = jax.vmap(cmd, in_axes=(0, None))(params, st)
    for i, p in enumerate(pols):
        np.testing.assert_allclose(stacked[i], p.controller(s)(st), rtol=1e-5, atol=1e-6)


def test_a_seeds_numbers_do_not_depend_on_the_seeds_beside_it():
    """A policy file gives bit-identical errors evaluated alone (`--policy F`) and stacked with other seeds
    (`--seeds-dir`): vmapped over 3 seeds, XLA chose other kernels for Astrobee's policies than over 1, and the
    closed loop carried the rounding difference to a settled RMS 20 % apart on the realistic plant."""
    s = make_system("astrobee")
    seeds = sorted(protocol.SOURCE_POLICY_DIR.glob("astrobee/se3_robust_ra/seed_*.json"))[:3]
    assert len(seeds) == 3
    alone = protocol.evaluate_policies(s, seeds[-1:], n=2, duration=3.0, plant="realistic")
    stacked = protocol.evaluate_policies(s, seeds, n=2, duration=3.0, plant="realistic")
    for k, v in alone.sq.items():
        np.testing.assert_array_equal(stacked.sq[k][-1], v[0], err_msg=k)


def test_initial_jitter_moves_every_state_by_a_rounding_sized_amount():
    """initial_states' jitter (bench/metric_spread.py) moves every component by epsilon * N(0, 1), a different
    move for each draw k, and nothing without it; the JSON records it."""
    s = make_system("astrobee")
    refs, _, _ = protocol.make_references(s, 3, 0, 5.0)
    x_d0, _ = jax.vmap(lambda r: r.sample(0.0))(refs)
    base = jax.tree_util.tree_leaves(protocol.initial_states(s, x_d0, 0))
    same = jax.tree_util.tree_leaves(protocol.initial_states(s, x_d0, 0, jitter=None))
    one = jax.tree_util.tree_leaves(protocol.initial_states(s, x_d0, 0, jitter=(1e-6, 1)))
    two = jax.tree_util.tree_leaves(protocol.initial_states(s, x_d0, 0, jitter=(1e-6, 2)))
    for b, z, a, c in zip(base, same, one, two):
        np.testing.assert_array_equal(b, z)
        d = np.abs(np.asarray(a, np.float64) - np.asarray(b, np.float64))
        assert 0 < d.max() < 1e-5 and np.any(np.asarray(a) != np.asarray(c))
    from eqtrack_ros.controllers import make_controller

    ev = protocol.evaluate_controller(make_controller(make_system("particle"), "pd"), n=2, duration=1.0,
                                      jitter=(1e-6, 3))
    assert ev.summary()["protocol"]["initial_jitter"] == [1e-6, 3]


SCHEMA_FIELDS = {"mean", "std"}


def _strict_json(path):
    """Parse JSON, refusing the non-standard NaN / Infinity tokens."""
    def refuse(token):
        raise ValueError(f"{path}: non-standard JSON constant {token}")

    return json.loads(path.read_text(), parse_constant=refuse)


def _check_schema(out, system, seeds, n):
    assert {"system", "controller", "trajectories", "seeds", "rms", "rms_settled", "diverged"} <= set(out)
    assert out["system"] == system and out["trajectories"] == n and out["seeds"] == seeds
    assert isinstance(out["diverged"], int) and 0 <= out["diverged"] <= n * seeds
    want = {"position_cm", "velocity_cm_s"} | (set() if system == "particle" else {"rotation_rad", "angular_velocity_rad_s"})
    for key in ("rms", "rms_settled"):
        assert set(out[key]) == want
        for v in out[key].values():
            assert set(v) == SCHEMA_FIELDS and all(isinstance(v[f], float) and np.isfinite(v[f]) for f in v)


def test_cli_evaluate_json_schema(tmp_path):
    js = tmp_path / "pd.json"
    assert main(["evaluate", "--system", "particle", "--controller", "pd", "--trajectories", "3", "--duration", "12",
                 "--json", str(js), "--plots", str(tmp_path / "plots")]) == 0
    out = _strict_json(js)
    _check_schema(out, "particle", 1, 3)
    assert out["controller"] == "pd" and out["rms"]["position_cm"]["std"] == 0.0
    assert (tmp_path / "plots" / "particle_pd.png").stat().st_size > 1000
    # seeds: two (random-weight) policies evaluated together
    seeds_dir, _ = _fake_policies(tmp_path, 2)
    js2 = tmp_path / "seeds.json"
    assert main(["evaluate", "--system", "particle", "--variant", "tr3xr3", "--seeds-dir", str(seeds_dir),
                 "--trajectories", "3", "--duration", "12", "--json", str(js2)]) == 0
    out2 = json.loads(js2.read_text())
    _check_schema(out2, "particle", 2, 3)
    assert out2["controller"] == "policy:particle/tr3xr3"
    per = out2["per_seed"]["rms"]["position_cm"]
    np.testing.assert_allclose(out2["rms"]["position_cm"]["mean"], np.mean(per))
    np.testing.assert_allclose(out2["rms"]["position_cm"]["std"], np.std(per))
    # a wrong variant for the seeds is refused with the file named
    assert main(["evaluate", "--system", "particle", "--variant", "r3", "--seeds-dir", str(seeds_dir),
                 "--trajectories", "2", "--duration", "12"]) == 2


def test_cli_evaluate_json_schema_rigid_body(tmp_path):
    """A rigid body's JSON carries the rotation fields too (full horizon and settled, per seed)."""
    js = tmp_path / "astrobee.json"
    assert main(["evaluate", "--system", "astrobee", "--controller", "geometric", "--trajectories", "2",
                 "--duration", "12", "--json", str(js)]) == 0
    out = _strict_json(js)
    _check_schema(out, "astrobee", 1, 2)
    assert out["controller"] == "geometric" and out["diverged"] == 0
    assert set(out["per_seed"]["rms"]) == set(out["per_seed"]["rms_settled"]) == set(protocol.FIELDS)
    assert out["rms"]["rotation_rad"]["mean"] > out["rms_settled"]["rotation_rad"]["mean"] > 0  # offset corrected
    assert out["protocol"]["settled_samples"] == round(2.0 / make_system("astrobee").dt)


def _cli_error(capsys, argv):
    assert main(argv) == 2
    err = capsys.readouterr().err
    assert "Traceback" not in err
    return err


@pytest.mark.parametrize("case", ["malformed", "infeasible", "missing"])
def test_cli_evaluate_bad_reference_file(tmp_path, capsys, case):
    """A bad --reference-file is a one-line error naming the file (and line:column), exit status 2."""
    path = tmp_path / "f.csv"
    if case == "malformed":
        path.write_text("t,x,y,z\n0,0,0,0\n0.5,0,abc,0\n")
        want = f"eqtrack evaluate: error: {path}:3:3 (y): cannot parse 'abc' as a number"
    elif case == "infeasible":  # x = 2 sin(t): 2 N against the particle's 1 N
        path.write_text("t,x,y,z\n" + "\n".join(f"{t:.2f},{2 * np.sin(t):.9f},0,0" for t in np.arange(0, 6, 0.05)))
        want = f"eqtrack evaluate: error: {path}: infeasible for particle: at t = "
    else:
        want = f"eqtrack evaluate: error: {path}: reference file not found"
    err = _cli_error(capsys, ["evaluate", "--system", "particle", "--controller", "pd", "--trajectories", "1",
                              "--duration", "5", "--reference-file", str(path)])
    assert err.startswith(want), err


def _nan_controller(system):
    from eqtrack_ros.controllers import Controller

    return Controller(name="nan", system=system, command=lambda s: jnp.full((system.action_dim,), jnp.nan))


def test_diverged_rollouts_give_strict_json_with_nulls(tmp_path):
    """A controller whose state blows up (NaN errors) on a reference shorter than the settling window: the JSON
    holds null for every non-finite value and for the empty settled window, counts the diverged rollouts,
    and parses strictly; no numpy warning is raised on the way."""
    import warnings

    s = make_system("particle")
    ev = protocol.evaluate_controller(_nan_controller(s), n=2, duration=2.0, seed=0)
    with warnings.catch_warnings():
        warnings.simplefilter("error")
        assert np.all(np.isnan(ev.seed_rms(settled=True)["position_cm"]))
        out = protocol.write_json(ev, tmp_path / "nan.json")
    back = _strict_json(tmp_path / "nan.json")
    assert back == out
    assert back["diverged"] == 2
    assert back["rms"]["position_cm"] == {"mean": None, "std": None}
    assert back["rms_settled"]["velocity_cm_s"] == {"mean": None, "std": None}
    assert back["per_seed"]["rms"]["position_cm"] == [None]
    assert back["protocol"]["settled_samples"] == 0
    # a finite controller on the same short reference: finite full-horizon RMS, null settled RMS
    from eqtrack_ros.controllers import make_controller

    with warnings.catch_warnings():
        warnings.simplefilter("error", RuntimeWarning)
        short = protocol.evaluate_controller(make_controller(s, "pd"), n=2, duration=2.0, seed=0).summary()
    assert short["diverged"] == 0 and short["rms"]["position_cm"]["mean"] > 0
    assert short["rms_settled"]["position_cm"] == {"mean": None, "std": None}


def _force_controller(system, force, name="force"):
    from eqtrack_ros.controllers import Controller

    return Controller(name=name, system=system, command=lambda s: jnp.asarray(force, jnp.float32))


def test_diverged_counts_finite_errors_beyond_the_termination_bound():
    """README: a rollout is diverged when its position error ever LEAVES the termination bound (not only when it
    becomes non-finite). Particle (1 kg, bound 10 m), reference at rest: a bang-bang push out and back with finite
    forces reaches 0.5 T^2 * 2 = T^2 m from the start and ends where it began; T = 4 s peaks at 16 m (diverged,
    though the final error is back near the initial offset), T = 3 s peaks at 9 m (not diverged)."""
    s = make_system("particle")
    bound = s.profile.termination.max_position_error
    assert bound == 10.0
    z = jnp.zeros(3)
    refs = rf.stack([rf.Reference(s, rf.LissajousCurve(z, z + 0.1, z, z))] * 2)  # A = 0: at rest
    x0 = PointMassState(r=jnp.array([[0.0, 0.0, 0.0], [0.0, 0.5, 0.0]]), v=jnp.zeros((2, 3)))

    def out_and_back(T):
        k = int(round(T / s.dt))

        def command(_p, st):
            sign = jnp.where(st.t < k, 1.0, jnp.where(st.t < 3 * k, -1.0, 1.0))
            return jnp.array([1.0, 0.0, 0.0]) * sign

        return command, 4 * k

    for T, peak, diverged in ((4.0, 16.0, 2), (3.0, 9.0, 0)):
        command, steps = out_and_back(T)
        sq, max_err = protocol.rollout(s, command, None, refs, x0, steps)
        np.testing.assert_allclose(max_err[0], [peak, np.hypot(peak, 0.5)], rtol=1e-3)  # finite, as computed
        final = np.sqrt(sq["position_cm"][0, :, -1]) / 100.0
        assert np.all(final < 1.0), final  # back at the start: only the peak left the bound
        ev = protocol.Evaluation(s, "bang-bang", ["-"], np.arange(steps) * s.dt, sq, max_err)
        out = ev.summary()
        assert out["diverged"] == diverged, (T, out["diverged"])
        assert all(protocol.finite(v["mean"]) for v in out["rms"].values())  # finite errors, still diverged
    # end to end: a constant 1 N push drifts ~50 m in 10 s, far past the bound (the Lissajous references stay
    # within 10 sqrt(3) m of their start), with finite errors; the PD baseline on the same protocol does not
    from eqtrack_ros.controllers import make_controller

    drift = protocol.evaluate_controller(_force_controller(s, [1.0, 0.0, 0.0]), n=2, duration=10.0, seed=0)
    assert np.all(np.isfinite(drift.max_position_error_m)) and np.all(drift.max_position_error_m > bound)
    out = drift.summary()
    assert out["diverged"] == 2 and protocol.finite(out["rms"]["position_cm"]["mean"])
    pd = protocol.evaluate_controller(make_controller(s, "pd"), n=2, duration=10.0, seed=0).summary()
    assert pd["diverged"] == 0


def test_cli_prints_diverged_and_short_runs(tmp_path, capsys, monkeypatch):
    """The CLI summary of a diverged controller says so instead of crashing on null."""
    from eqtrack_ros import controllers

    monkeypatch.setattr(controllers, "make_controller", lambda system, name: _nan_controller(system))
    assert main(["evaluate", "--system", "particle", "--controller", "nan", "--trajectories", "2", "--duration", "2",
                 "--json", str(tmp_path / "n.json")]) == 0
    text = capsys.readouterr().out
    assert "diverged 2" in text and "r [cm] diverged (non-finite)" in text and "none (the rollouts are shorter" in text


def test_report_table(tmp_path):
    from eqtrack_ros.policy import default_policy_path
    from eqtrack_ros.evaluation.report import build_report

    runs = tmp_path / "runs"
    _fake_policies(runs, 2)
    shipped = sorted(default_policy_path("particle", "tr3xr3").parent.rglob("*.json"))
    before = {p: p.read_bytes() for p in shipped}
    text = build_report(out=tmp_path / "RESULTS.md", figures=tmp_path / "fig", runs=runs, n=2, duration=12.0,
                        systems=["particle"], log=lambda m: None)
    assert "| particle | TR³×R³ |" in text and "298.3 ± 1.2" in text and "`pd` (analytic)" in text
    row = next(line for line in text.splitlines() if line.startswith("| particle | TR³×R³ |"))
    assert "2 × 2" in row
    assert (tmp_path / "fig" / "eval_particle_pd.png").is_file()
    rows = _strict_json(tmp_path / "fig" / "report.json")["particle"]  # strict JSON
    assert {r["name"] for r in rows} >= {"tr3xr3", "pd"}
    _strict_json(tmp_path / "fig" / "particle_pd.json")
    # a 2-reference, 12 s report (not the standard protocol) writes no policy file, and the fakes in `runs`
    # (seed numbers of the shipped ones, other weights) never reach the shipped default
    assert {p: p.read_bytes() for p in shipped} == before


def test_report_says_diverged_for_non_finite_errors():
    """A baseline whose rollouts blew up (NaN errors) is 'diverged' in the table, worse than any number in
    the goals and in the comparison with the paper."""
    from eqtrack_ros.evaluation import report
    from eqtrack_ros.systems import make_system

    nan, fields = float("nan"), ("position_cm", "velocity_cm_s", "rotation_rad", "angular_velocity_rad_s")

    def row(name, value, diverged):
        agg = {k: {"mean": value, "std": 0.0} for k in fields}
        return {"kind": "variant", "name": name, "source": "-", "wall_s": 1.0,
                "summary": {"rms": agg, "diverged": diverged, "trajectories": 20, "seeds": 3,
                            "protocol": {"duration_s": 100.0}}}

    rows = [row("baseline", nan, 60), row("se2xr", 3.5, 0)]
    results = {"quadrotor": (make_system("quadrotor"), rows)}
    assert report._cell(rows[0]["summary"]["rms"], "position_cm") == report.NON_FINITE
    goals = report._goals(results)
    assert any("beats `baseline` on every metric: **met**" in g for g in goals), goals
    rows[1]["summary"]["rms"]["position_cm"]["mean"] = nan  # a diverged full reduction is not better
    assert any("beats `baseline` on every metric: **NOT met" in g for g in report._goals(results))
    line = next(c for c in report._comparisons(results) if "Baseline" in c)
    assert f"r {report.NON_FINITE} vs 66.3 (worse)" in line and "60 of 60" in line
    # the same rows read back from strict JSON (NaN written as null) give the same words
    rows[:] = json.loads(json.dumps(protocol.json_safe(rows), allow_nan=False))
    assert rows[0]["summary"]["rms"]["position_cm"]["mean"] is None
    assert report._cell(rows[0]["summary"]["rms"], "position_cm") == report.NON_FINITE
    assert any("beats `baseline` on every metric: **NOT met" in g for g in report._goals(results))
    rows[1]["summary"]["rms"]["position_cm"]["mean"] = 3.5
    assert any("beats `baseline` on every metric: **met**" in g for g in report._goals(results))
    line = next(c for c in report._comparisons(results) if "Baseline" in c)
    assert f"r {report.NON_FINITE} vs 66.3 (worse)" in line and "60 of 60" in line


def test_report_goals_with_a_diverged_particle_policy():
    """_goals on null means read back from JSON: the particle goals and the controller ratio do not crash."""
    from eqtrack_ros.evaluation import report

    def row(kind, name, value):
        agg = {k: {"mean": value, "std": None if value is None else 0.0} for k in ("position_cm", "velocity_cm_s")}
        return {"kind": kind, "name": name, "source": "-", "wall_s": 1.0,
                "summary": {"rms": agg, "diverged": 2 if value is None else 0, "trajectories": 2, "seeds": 1,
                            "protocol": {"duration_s": 12.0, "reference_seed": 0, "initial_scale": 1.0}}}

    rows = [row("variant", "tr3xr3", None), row("variant", "baseline", 50.0), row("controller", "pd", 8.0)]
    goals = report._goals({"particle": (make_system("particle"), rows)})
    text = "\n".join(goals)
    assert f"`tr3xr3` position RMS {report.NON_FINITE} cm vs `pd` 8.00 cm (ratio undefined" in text
    assert "goal ≤ 2.8 cm, paper 8.3 cm): **NOT met**" in text and "not comparable" in text


def test_particle_lower_bound_is_below_every_controller():
    """evaluation/bounds.py: the optimal-control bound flies through system.step at its own cost (check=True) and lies
    below what the PD baseline and the shipped tr3xr3 policy achieve on the same references and x_0."""
    from eqtrack_ros.evaluation.bounds import particle_position_bound
    from eqtrack_ros.controllers import make_controller
    from eqtrack_ros.policy import default_policy_path

    n, duration = 3, 15.0
    bound = particle_position_bound(n, seed=0, duration=duration, horizon=8.0)["position_cm"]
    system = make_system("particle")
    pd = protocol.evaluate_controller(make_controller(system, "pd"), n, duration, 0).aggregate()["position_cm"]["mean"]
    assert 0.0 < bound < pd
    if default_policy_path("particle").is_file():
        ev = protocol.evaluate_policies(system, [default_policy_path("particle")], n, duration, 0)
        assert bound < ev.aggregate()["position_cm"]["mean"]
    # a longer horizon can only raise the bound, and the transient is over well before 8 s
    longer = particle_position_bound(n, seed=0, duration=duration, horizon=12.0, check=False)["position_cm"]
    assert bound <= longer <= bound * 1.001


def test_particle_reward_optimum_beats_every_controller_on_the_training_objective():
    """evaluation/bounds.py: the open-loop optimum of the training MDP's discounted return, started from the
    position-optimal commands or from the pd controller's, has a lower cost than pd and than its start; the pd
    controller flown there has evaluate's own position RMS (same references, x_0 and dynamics)."""
    import pytest
    from eqtrack_ros.evaluation.bounds import particle_reward_optimum
    from eqtrack_ros.controllers import make_controller

    n, horizon = 3, 5.0
    system = make_system("particle")
    pd = make_controller(system, "pd")
    flown = protocol.evaluate_controller(pd, n, horizon, 0).aggregate()["position_cm"]["mean"]
    for start in (None, "pd"):
        r = particle_reward_optimum(n, 0, horizon, horizon, commands={"pd": pd.command}, maxiter=60, start_from=start)
        assert r["optimum"]["objective"] < r["start"]["objective"]
        assert r["optimum"]["objective"] < r["controllers"]["pd"]["objective"]
        assert r["controllers"]["pd"]["position_cm"] == pytest.approx(flown, rel=1e-4)
    assert r["start"]["objective"] == pytest.approx(r["controllers"]["pd"]["objective"], rel=1e-6)
    with pytest.raises(ValueError, match="start_from"):
        particle_reward_optimum(n, 0, horizon, horizon, commands={"pd": pd.command}, maxiter=1, start_from="lqr")


def test_report_records_each_seeds_evaluation_in_its_policy_file(tmp_path):
    """eqtrack report writes every evaluated seed's own RMS values (and the protocol) into its policy file's
    `evaluation` field, the default copy of a seed included; the files still load."""
    import shutil

    from eqtrack_ros.evaluation.report import record_evaluation

    s = make_system("particle")
    out, paths = _fake_policies(tmp_path, 2)
    default = out.parent / "tr3xr3.json"  # the shipped default: a copy of seed 1's files
    shutil.copyfile(paths[1], default)
    shutil.copyfile(paths[1].with_suffix(".npz"), default.with_suffix(".npz"))
    other = out.parent / "other.json"  # seed 1's number and metadata, seed 0's weights: a copy of seed 0
    shutil.copyfile(paths[1], other)
    shutil.copyfile(paths[0].with_suffix(".npz"), other.with_suffix(".npz"))
    stranger = out.parent / "stranger.json"  # seed 1's metadata, weights of neither
    shutil.copyfile(paths[1], stranger)
    np.savez(stranger.with_suffix(".npz"), **{k: v + 1.0 for k, v in np.load(paths[1].with_suffix(".npz")).items()})
    untouched = stranger.read_bytes()
    ev = protocol.evaluate_policies(s, paths, 2, 3.0, 0)
    written = record_evaluation(ev, paths, copies=[default, other, stranger])
    assert written == [p.with_suffix(".json") for p in paths] + [default, other]
    assert stranger.read_bytes() == untouched
    assert json.loads(other.read_text())["evaluation"]["rms"] == json.loads(paths[0].read_text())["evaluation"]["rms"]
    per = ev.summary()["per_seed"]
    for path, i in ((paths[0], 0), (paths[1], 1), (default, 1)):
        e = load_policy(path, s).metadata["evaluation"]
        assert e["command"] == "eqtrack report" and e["trajectories"] == 2
        assert e["rms"]["position_cm"] == per["rms"]["position_cm"][i]
        assert e["rms_settled"]["position_cm"] == per["rms_settled"]["position_cm"][i]  # None: < 10 s
        assert e["protocol"]["duration_s"] == pytest.approx(3.0)
        # no timings in shipped files: regenerating the report changes them only where results change
        assert not set(protocol.TIMING_KEYS) & set(e["protocol"]), e["protocol"]
    assert per["rms"]["position_cm"][0] != per["rms"]["position_cm"][1]
    assert set(protocol.TIMING_KEYS) & set(ev.summary()["protocol"])  # measured, and kept by `eqtrack evaluate`
    kept = protocol.write_json(ev, tmp_path / "kept.json")
    dropped = protocol.write_json(ev, tmp_path / "dropped.json", timings=False)
    assert {"compile_s", "run_s"} <= set(kept["protocol"]) and not set(protocol.TIMING_KEYS) & set(dropped["protocol"])
    assert json.loads((tmp_path / "dropped.json").read_text())["protocol"] == dropped["protocol"]


def test_cli_report_links_resolve_from_the_reports_folder(tmp_path, capsys):
    """`eqtrack report --out A/rep/R.md --figures B/figs` (neither inside the other, folders not yet there)
    writes the report, and every image link resolves from the report's folder; a --runs root lacking some
    variants says on stderr which rows come from the shipped policies."""
    import re

    runs = tmp_path / "runs"
    _fake_policies(runs, 2)  # particle/tr3xr3 only
    out, figs = tmp_path / "a" / "rep" / "R.md", tmp_path / "b" / "figs"
    assert main(["report", "--out", str(out), "--figures", str(figs), "--runs", str(runs), "--system", "particle",
                 "--trajectories", "1", "--duration", "2"]) == 0
    err = capsys.readouterr().err
    warning = next(line for line in err.splitlines() if line.startswith("warning: runs root"))
    assert "particle/baseline, particle/r3, particle/tr3:" in warning and "tr3xr3" not in warning
    text = out.read_text()
    links = re.findall(r"!\[[^\]]*\]\(([^)]+)\)", text)
    assert len(links) >= 5 and all(link.startswith("../../b/figs/") for link in links), links
    for link in links:
        assert (out.parent / link).is_file(), link
    row = next(line for line in text.splitlines() if line.startswith("| particle | tr3xr3 |"))
    assert f"2 seeds in {runs / 'particle' / 'tr3xr3'}" in row
    assert "policies/particle/r3" in next(line for line in text.splitlines() if line.startswith("| particle | r3 |"))


def test_protocol_checked_before_any_rollout():
    """Library callers get a ConfigError (a ValueError) for a protocol that cannot be rolled out."""
    import re

    from eqtrack_ros.config import ConfigError
    from eqtrack_ros.controllers import make_controller

    c = make_controller(make_system("particle"), "pd")
    for kw, words in (({"n": 0}, "references must be an integer >= 1, got 0"),
                      ({"n": -3}, "got -3"),
                      ({"duration": 0.0}, "the duration must be finite and at least one control period (0.05 s), got 0 s"),
                      ({"duration": float("nan")}, "finite"),
                      ({"initial_scale": float("nan")}, "initial-offset scale must be finite and >= 0, got nan"),
                      ({"initial_scale": -0.5}, "got -0.5")):
        with pytest.raises(ConfigError, match=re.escape(words)):
            protocol.evaluate_controller(c, **{"n": 1, "duration": 2.0, **kw})
