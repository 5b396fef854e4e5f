"""Robust symmetric training (robust.py, issue 15 §3): the randomised MDP's symmetry checks, the memory in the
policy file, the tracker core carrying and resetting it, and the training envelope."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqtrack_ros import config, robust, symmetry, tracking, variants
from eqtrack_ros.config import ConfigError
from eqtrack_ros.policy import SOURCE_POLICY_DIR, PolicyError, load_policy, save_policy
from eqtrack_ros.references import planned
from eqtrack_ros.systems import make_system
from eqtrack_ros.tracker import inputs
from eqtrack_ros.tracker.core import RuntimeConfig, TrackerCore
from eqtrack_ros.tracker.inputs import Odometry
from eqtrack_ros.variants import VARIANTS, get_variant, robust_variant

ROBUST = {"particle": "tr3_robust", "astrobee": "se3_robust", "quadrotor": "se2xr_robust"}
SAMPLES = 48


def _with_randomisation(system, **changes):
    """The system with its profile's robust.randomisation fields replaced."""
    sec = system.profile.robust
    sec = dataclasses.replace(sec, randomisation=dataclasses.replace(sec.randomisation, **changes))
    return type(system)(dataclasses.replace(system.profile, robust=sec))


# --- verify-symmetry on the randomised MDP ----------------------------------------------------------


@pytest.mark.parametrize("name", list(ROBUST))
def test_verify_passes_for_the_randomised_full_reductions(name):
    system = make_system(name)
    report = symmetry.verify_variant(system, get_variant(name, ROBUST[name]), samples=SAMPLES)
    assert report.passed, report.residuals
    # the memory is observed: dim S counts it, and p keeps exactly dim S - dim G directions
    plain = symmetry.verify_variant(system, get_variant(name, ROBUST[name].replace("_robust", "")), samples=8)
    assert report.state_dim == plain.state_dim + robust.memory_size(system)
    assert report.rank == (report.state_dim - report.group_dim,) * 2


@pytest.mark.parametrize("name,variant", [("astrobee", "se3_robust_ff"), ("quadrotor", "se2xr_robust_ff")])
def test_feedforward_lift_adds_u_d_and_keeps_the_reduction(name, variant):
    system = make_system(name)
    v, plain = get_variant(name, variant), get_variant(name, variant.replace("_ff", ""))
    assert v.robust and v.layout == plain.layout and v.group is plain.group
    s = tracking.initial_state(system, jax.random.PRNGKey(5), v)
    a = jnp.linspace(-0.5, 0.5, system.action_dim)
    u = v.lift(system, s, a)
    np.testing.assert_allclose(u, s.u_d + system.action_scale * a, rtol=1e-6)
    np.testing.assert_allclose(v.action_map(system, s, u), a, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(v.lift(system, s, jnp.zeros(system.action_dim)), s.u_d)  # a = 0: the feedforward
    assert not np.allclose(plain.lift(system, s, jnp.zeros(system.action_dim)), s.u_d)
    if name == "astrobee":  # the lift is the same function for both; its invariance checked once (compile time)
        report = symmetry.verify_variant(system, v, samples=8)
        assert report.passed, report.residuals


def test_residual_lift_adds_the_analytic_controller():
    """se3_robust_res: u = c(s) + scale * a with c the geometric controller (default gains), h its inverse; a = 0
    flies the geometric controller itself."""
    from eqtrack_ros.controllers import make_controller

    system = make_system("astrobee")
    v, plain = get_variant("astrobee", "se3_robust_res"), get_variant("astrobee", "se3_robust")
    assert v.robust and v.layout == plain.layout and v.group is plain.group
    s = tracking.initial_state(system, jax.random.PRNGKey(5), v)
    c = np.asarray(make_controller(system, "geometric").command(s))
    a = jnp.linspace(-0.5, 0.5, system.action_dim)
    u = v.lift(system, s, a)
    np.testing.assert_allclose(u, c + system.action_scale * a, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(v.action_map(system, s, u), a, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(v.command(system, s, jnp.zeros(system.action_dim)), c, rtol=1e-6, atol=1e-7)
    with pytest.raises(ValueError, match="one lift"):
        variants.robust_variant(get_variant("astrobee", "se3"), "both", feedforward=True, residual="geometric")


def test_residual_authority_scales_the_correction_only():
    """authority k: u = c(s) + k scale * a (h its inverse), a = 0 still flies c itself, the lift is named for k (the
    policy file records it: a k = 0.25 file cannot load as k = 1), and the lift stays equivariant (verify-symmetry);
    k outside (0, 1] and a k without a residual are refused."""
    from eqtrack_ros.controllers import make_controller

    system = make_system("astrobee")
    se3 = get_variant("astrobee", "se3")
    v = variants.robust_variant(se3, "res_k", residual="geometric", authority=0.25)
    full = get_variant("astrobee", "se3_robust_res")
    assert v.layout == full.layout and v.lift.__name__ == "lift_add_geometric_k0.25" != full.lift.__name__
    assert variants.residual_lift("geometric", 0.25)[0] is v.lift  # one function per (controller, k)
    s = tracking.initial_state(system, jax.random.PRNGKey(5), v)
    c = np.asarray(make_controller(system, "geometric").command(s))
    a = jnp.linspace(-0.5, 0.5, system.action_dim)
    np.testing.assert_allclose(v.lift(system, s, a), c + 0.25 * system.action_scale * a, rtol=1e-5, atol=1e-6)
    np.testing.assert_allclose(v.lift(system, s, a) - c, 0.25 * (full.lift(system, s, a) - c), rtol=1e-4,
                               atol=1e-6)
    np.testing.assert_allclose(v.action_map(system, s, v.lift(system, s, a)), a, rtol=1e-4, atol=1e-5)
    np.testing.assert_allclose(v.command(system, s, jnp.zeros(system.action_dim)), c, rtol=1e-6, atol=1e-7)
    for bad in (0.0, -0.5, 1.5, float("nan")):
        with pytest.raises(ValueError, match="authority must be in"):
            variants.residual_lift("geometric", bad)
    with pytest.raises(ValueError, match="authority applies to a residual lift"):
        variants.robust_variant(se3, "bad", authority=0.5)
    report = symmetry.verify_variant(system, v, samples=8)
    assert report.passed, report.residuals


def test_verify_fails_when_the_group_does_not_rotate_the_disturbance():
    system = make_system("astrobee")
    v = get_variant("astrobee", "se3_robust")

    def act(system, g, s):  # the pre-robust action: poses only, the world force W left where it was
        rotated = v.group.act_state(system, g, s)
        return dataclasses.replace(rotated, disturbance=s.disturbance)

    broken = dataclasses.replace(v, group=dataclasses.replace(v.group, act_state=act))
    report = symmetry.verify_variant(system, broken, samples=SAMPLES)
    assert not report.passed
    assert report.residuals["transition"] > 1e-3, report.residuals  # W pushes the body another way
    assert symmetry.verify_variant(system, v, samples=SAMPLES).passed  # the same draws, the correct action


def test_verify_fails_when_the_group_does_not_rotate_the_memory():
    system = make_system("quadrotor")
    v = get_variant("quadrotor", "se2xr_robust")

    def act(system, g, s):
        return dataclasses.replace(v.group.act_state(system, g, s), memory=s.memory)

    broken = dataclasses.replace(v, group=dataclasses.replace(v.group, act_state=act))
    report = symmetry.verify_variant(system, broken, samples=SAMPLES)
    assert not report.passed and report.residuals["invariance"] > 1e-3, report.residuals


@pytest.mark.parametrize("name, wind", [
    ("astrobee", {"mean": (0.5, 0.0, 0.0), "std": (0.0, 0.0, 0.0)}),  # a fixed world-x wind under SE(3)
    ("astrobee", {"mean": (0.0, 0.0, 0.0), "std": (0.3, 0.05, 0.05)}),  # anisotropic
    ("quadrotor", {"mean": (0.3, 0.0, 0.0), "std": (0.0, 0.0, 0.0)}),  # a fixed world-x wind under SE(2) x R
    ("quadrotor", {"mean": (0.0, 0.0, 0.0), "std": (0.3, 0.1, 0.0)}),  # x and y differ: not yaw-invariant
])
def test_verify_fails_for_a_disturbance_law_that_is_not_invariant(name, wind):
    system = _with_randomisation(make_system(name), wind_force=robust.WindForce(**wind))
    report = symmetry.verify_variant(system, get_variant(name, ROBUST[name]), samples=SAMPLES)
    assert not report.passed and report.residuals["distribution"] > 1e-2, report.residuals
    # the one-step checks still pass: only the law of W is wrong, which is what the distribution check sees
    assert report.residuals["transition"] <= symmetry.TOLERANCE


def test_a_vertical_mean_wind_is_invariant_for_the_quadrotor():
    system = _with_randomisation(make_system("quadrotor"),
                                 wind_force=robust.WindForce(mean=(0.0, 0.0, -0.2), std=(0.1, 0.1, 0.0)))
    assert symmetry.verify_variant(system, get_variant("quadrotor", "se2xr_robust"), samples=SAMPLES).passed


def test_particle_tr3xr3_is_not_a_symmetry_with_mass_or_gain_error():
    """Shifting u and u_d by the same force moves x and x_d differently when the plant's mass/gain differ from
    the model's: the TR^3 x R^3 reduction is broken by randomisation; with only W and a lag it holds."""
    system = make_system("particle")
    v = robust_variant(VARIANTS[("particle", "tr3xr3")], "tr3xr3_robust")
    report = symmetry.verify_variant(system, v, samples=SAMPLES)
    assert not report.passed and report.residuals["transition"] > 1e-3, report.residuals
    ok = _with_randomisation(system, mass_scale=(1.0, 1.0), actuator_gain=(1.0, 1.0))
    assert symmetry.verify_variant(ok, v, samples=SAMPLES).passed


# --- the typed section ---------------------------------------------------------------------------


def test_profile_section_rejects_unknown_keys_and_bad_ranges(tmp_path):
    import yaml

    from eqtrack_ros.systems import PROFILE_DIR

    data = yaml.safe_load((PROFILE_DIR / "quadrotor.yaml").read_text())
    bad = json.loads(json.dumps(data))
    bad["robust"]["randomisation"]["mass_scael"] = [0.9, 1.1]
    p = tmp_path / "q.yaml"
    p.write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match="mass_scael"):
        make_system("quadrotor", p)
    bad = json.loads(json.dumps(data))
    bad["robust"]["randomisation"]["mass_scale"] = [1.2, 0.9]
    p.write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match="mass_scale"):
        make_system("quadrotor", p)
    bad = json.loads(json.dumps(data))
    bad["robust"]["initial"]["reference_yaw_rat"] = 2.0
    p.write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match="reference_yaw_rat"):
        robust.training_system(make_system("quadrotor", p))


def test_the_robust_section_leaves_the_profile_hash_alone():
    for name, variant in (("particle", "tr3xr3"), ("astrobee", "se3"), ("quadrotor", "se2xr")):
        system = make_system(name)
        meta = json.loads(open(f"policies/{name}/{variant}.json").read())
        assert system.profile.robust is not None
        assert meta["profile"]["hash"] == system.hash()
        stripped = type(system)(dataclasses.replace(system.profile, robust=None))
        assert stripped.hash() == system.hash()


def test_quadrotor_training_distribution_covers_2_rad_s_heading_rates():
    system = make_system("quadrotor")
    train = robust.training_system(system)
    assert train.profile.initial.reference_yaw_rate >= 2.0 > system.profile.initial.reference_yaw_rate
    env = tracking.TrackingEnv(system, "se2xr_robust")
    _, s = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 4096))
    yaw_rate = np.abs(np.asarray(s.x_d.w[:, 2]))
    assert np.mean(yaw_rate > 1.9) > 0.05  # every heading rate up to 2 rad/s is drawn
    assert system.profile.robust.envelope.max_angular_rate >= 2.0
    # the plant parameters and the disturbance are drawn per episode, within their ranges
    r = system.profile.robust.randomisation
    m = np.asarray(s.plant.mass_scale)
    assert r.mass_scale[0] <= m.min() < m.max() <= r.mass_scale[1] and np.std(m) > 0.03
    w = np.asarray(s.disturbance)
    np.testing.assert_allclose(w.std(0), r.wind_force.std, rtol=0.1)


def test_nominal_env_is_unchanged_by_the_robust_fields():
    """The non-robust state has no extra leaves, so the nominal MDP (and the shipped policies) is untouched."""
    env = tracking.TrackingEnv("quadrotor", "se2xr")
    _, s = env.reset(jax.random.PRNGKey(3))
    assert s.plant is None and s.disturbance is None and s.lag is None and s.memory is None
    assert len(jax.tree_util.tree_leaves(s)) == 4 + 4 + 1 + 1


def test_disturbance_and_lag_act_on_the_plant_only():
    system = make_system("particle")
    v = get_variant("particle", "tr3_robust")
    s = tracking.initial_state(system, jax.random.PRNGKey(1), v)
    params = robust.nominal_params(system)
    s = dataclasses.replace(s, plant=params, disturbance=jnp.array([0.2, 0.0, 0.0]), lag=s.u_d)
    nxt = tracking.transition(system, s, s.u_d, s.u_d, v)
    ref = system.step(s.x, s.u_d)
    dt, m = system.dt, system.profile.physical.mass
    np.testing.assert_allclose(nxt.x.v - ref.v, [0.2 * dt / m, 0, 0], rtol=1e-4, atol=1e-7)
    np.testing.assert_allclose(nxt.x.r - ref.r, [0.2 * dt * dt / (2 * m), 0, 0], rtol=1e-3, atol=1e-7)
    # the lag: a step of the command reaches the actuators as 1 - tau/dt (1 - e^{-dt/tau}) in the first period
    tau = 0.05
    slow = dataclasses.replace(params, actuator_time_constant=jnp.float32(tau))
    applied, y = robust.actuator(system, slow, jnp.zeros(3), jnp.ones(3))
    e = np.exp(-dt / tau)
    np.testing.assert_allclose(applied, 1 - tau / dt * (1 - e), rtol=1e-5)
    np.testing.assert_allclose(y, 1 - e, rtol=1e-5)


def test_rotor_drag_is_a_body_force_proportional_to_thrust_and_body_velocity():
    """The quadrotor's randomised rotor drag: F_d = -(T / g) d (v_x, v_y, 0) in the body frame, applied as the
    world force R F_d over the period (robust.plant_step), on top of the nominal step; d = 0 is the nominal step."""
    system = make_system("quadrotor")
    assert robust.has_rotor_drag(system)
    v = get_variant("quadrotor", "se2xr_robust")
    s = tracking.initial_state(system, jax.random.PRNGKey(2), v)
    x = dataclasses.replace(s.x, v=jnp.array([0.8, -0.5, 0.3], jnp.float32))
    params = robust.nominal_params(system)
    hover = jnp.full(4, system.profile.physical.mass * system.gravity / 4, jnp.float32)
    zero = jnp.zeros(3, jnp.float32)
    x0, _ = robust.plant_step(system, params, zero, hover, x, hover)
    ref = system.step(x, hover)
    np.testing.assert_allclose(x0.v, ref.v, atol=1e-7)
    d = 0.45
    x1, _ = robust.plant_step(system, dataclasses.replace(params, rotor_drag=jnp.float32(d)), zero, hover, x, hover)
    dt, m = system.dt, system.profile.physical.mass
    F_body = -(m * system.gravity / system.gravity) * d * np.array([0.8, -0.5, 0.0])  # T = m g at hover
    F_world = np.asarray(x.R) @ F_body
    np.testing.assert_allclose(np.asarray(x1.r - ref.r), F_world * dt * dt / (2 * m), rtol=1e-3, atol=1e-7)  # float32 r
    np.testing.assert_allclose(np.asarray(x1.v - ref.v), np.asarray(ref.R).T @ F_world * dt / m, rtol=1e-3,
                               atol=1e-7)
    # the draw covers the profile's range; a section without the term draws (and hashes) as before it existed
    z = jax.random.normal(jax.random.PRNGKey(0), (512, robust.noise_size(system)))
    drag = np.asarray(jax.vmap(lambda n: robust.draw(system, n)[0].rotor_drag)(z))
    lo, hi = system.profile.robust.randomisation.rotor_drag
    assert lo <= drag.min() < lo + 0.1 * (hi - lo) and hi - 0.1 * (hi - lo) < drag.max() <= hi
    plain = _with_randomisation(system, rotor_drag=(0.0, 0.0))
    assert robust.noise_size(plain) == robust.noise_size(system) - 1
    # the quadrotor's section before rotor_drag existed (and before its wind law was widened on 2026-12-22)
    before = _with_randomisation(plain, wind_force=robust.WindForce(mean=(0.0, 0.0, 0.0), std=(0.15, 0.15, 0.05)))
    assert robust.section_hash(before) == "a95c855bd5af5396"


def test_rotor_drag_is_refused_for_a_system_without_rotors(tmp_path):
    import yaml

    from eqtrack_ros.systems import PROFILE_DIR

    data = yaml.safe_load((PROFILE_DIR / "astrobee.yaml").read_text())
    data["robust"]["randomisation"]["rotor_drag"] = [0.0, 0.5]
    p = tmp_path / "a.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="rotor_drag: rotor drag applies to the quadrotor only"):
        make_system("astrobee", p)


def _with_precision(system, weight, length=0.01):
    sec = dataclasses.replace(system.profile.robust, precision=robust.Precision(weight=weight, length=length))
    return type(system)(dataclasses.replace(system.profile, robust=sec))


@pytest.mark.parametrize("name", ["particle", "astrobee"])  # a point mass and a rigid body (|r - r_d| is generic)
def test_precision_term_adds_w_tanh_of_the_position_error_and_stays_invariant(name):
    base = make_system(name)
    system = _with_precision(base, 0.2, 0.01)
    v = get_variant(name, ROBUST[name])
    s = tracking.initial_state(system, jax.random.PRNGKey(3), v)
    u = s.u_d
    e = float(jnp.linalg.norm(system.position(s.x) - system.position(s.x_d)))
    r0, r1 = float(tracking.reward(base, s, u)), float(tracking.reward(system, s, u))
    np.testing.assert_allclose(r0 - r1, 0.2 * np.tanh(e / 0.01), rtol=1e-5)
    assert r0 - r1 > 0.01  # the draw has a position offset: the term is not vacuous here
    # the nominal (non-robust) state's reward is the paper's, whatever the section says
    plain = tracking.initial_state(system, jax.random.PRNGKey(3), get_variant(name, ROBUST[name].replace("_robust", "")))
    assert float(tracking.reward(system, plain, plain.u_d)) == float(tracking.reward(base, plain, plain.u_d))
    report = symmetry.verify_variant(system, v, samples=8)
    assert report.passed, report.residuals
    # a weight of 0 (the default) hashes as before the term existed; a weight changes the hash
    assert robust.section_hash(_with_precision(base, 0.0)) == robust.section_hash(base)
    assert robust.section_hash(system) != robust.section_hash(base)


def test_precision_term_rejects_bad_values(tmp_path):
    import yaml

    from eqtrack_ros.systems import PROFILE_DIR

    for bad in ({"weight": -0.1}, {"weight": 0.2, "length": 0.0}, {"weight": float("nan")}):
        data = yaml.safe_load((PROFILE_DIR / "astrobee.yaml").read_text())
        data["robust"]["precision"] = bad
        p = tmp_path / "a.yaml"
        p.write_text(yaml.safe_dump(data))
        with pytest.raises(ConfigError, match="precision: need weight >= 0 and length > 0"):
            make_system("astrobee", p)


def test_memory_update_rule():
    system = make_system("astrobee")
    v = get_variant("astrobee", "se3_robust")
    s = tracking.initial_state(system, jax.random.PRNGKey(2), v)
    mem = system.profile.robust.memory
    z = jnp.array([0.3, -0.1, 0.2])
    s = dataclasses.replace(s, memory=dataclasses.replace(s.memory, integral=z))
    u = jnp.linspace(-0.1, 0.1, 6)
    m1 = robust.memory_update(system, v, s, u)
    want = np.exp(-mem.integral_leak * system.dt) * z + system.dt * (s.x.r - s.x_d.r)
    np.testing.assert_allclose(m1.integral, want, rtol=1e-5, atol=1e-7)
    k = mem.action_history  # the newest command first, the older ones shifted by one
    np.testing.assert_allclose(m1.action[:6], system.to_normalised(u), rtol=1e-5)
    np.testing.assert_array_equal(m1.action[6:], s.memory.action[:6 * (k - 1)])
    big = dataclasses.replace(s, memory=dataclasses.replace(s.memory, integral=jnp.array([100.0, 0.0, 0.0])))
    assert abs(float(jnp.linalg.norm(robust.memory_update(system, v, big, u).integral)) - mem.integral_limit) < 1e-4


def _with_memory(system, **changes):
    sec = system.profile.robust
    sec = dataclasses.replace(sec, memory=dataclasses.replace(sec.memory, **changes))
    return type(system)(dataclasses.replace(system.profile, robust=sec))


def test_integral_gate_integrates_only_near_the_reference_and_stays_invariant(tmp_path):
    """memory.integral_gate e_g: z integrates r - r_d only while |r - r_d| <= e_g (conditional integration, so the
    initial offset does not wind it up); off (0) it hashes and records as before the key existed; the file records
    it and the randomised MDP with it still passes verify-symmetry."""
    system = make_system("astrobee")
    v = get_variant("astrobee", "se3_robust")
    gated = _with_memory(system, integral_gate=0.02)
    s = tracking.initial_state(system, jax.random.PRNGKey(2), v)
    z = jnp.array([0.3, -0.1, 0.2])
    decay = np.exp(-system.profile.robust.memory.integral_leak * system.dt)
    for offset, integrates in [(jnp.array([0.01, -0.005, 0.0]), True), (jnp.array([0.03, 0.0, 0.0]), False)]:
        near = dataclasses.replace(s, x=dataclasses.replace(s.x_d, r=s.x_d.r + offset),
                                   memory=dataclasses.replace(s.memory, integral=z))
        m = robust.memory_update(gated, v, near, s.u_d)
        want = decay * z + (system.dt * offset if integrates else 0.0)
        np.testing.assert_allclose(m.integral, want, rtol=1e-5, atol=1e-7)
        ungated = robust.memory_update(system, v, near, s.u_d)  # the default integrates at any error
        np.testing.assert_allclose(ungated.integral, decay * z + system.dt * offset, rtol=1e-5, atol=1e-7)
    assert robust.section_hash(_with_memory(system, integral_gate=0.0)) == robust.section_hash(system)
    assert robust.section_hash(gated) != robust.section_hash(system)
    meta, plain = robust.memory_metadata(gated), robust.memory_metadata(system)
    assert meta["integral_gate"] == 0.02 and "integral_gate" not in plain
    assert "[|r - r_d| <= integral_gate]" in meta["rule"] and meta["rule"] != plain["rule"]
    assert symmetry.verify_variant(gated, variants.for_system(v, gated), samples=16).passed
    import yaml

    from eqtrack_ros.systems import PROFILE_DIR

    data = yaml.safe_load((PROFILE_DIR / "astrobee.yaml").read_text())
    data["robust"]["memory"]["integral_gate"] = -0.01
    (tmp_path / "a.yaml").write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="integral_gate must be >= 0"):
        make_system("astrobee", tmp_path / "a.yaml")


def test_action_history_shifts_the_last_k_commands_and_the_layout_follows_the_profile():
    """memory.action_history K: a_prev is the last K normalised commands, newest first (reset: K copies of
    h(s, u_d)); the variant's layout, the policy file's memory record and the section hash follow the profile,
    and K = 1 is the memory (and hash) of the files trained before the key existed."""
    from eqtrack_ros.variants import for_system

    base = make_system("quadrotor")
    for k in (1, 3):
        system = _with_memory(base, action_history=k)
        v = for_system(get_variant("quadrotor", "se2xr_robust_zm"), system)
        assert v.layout[-1] == ("ref.a_prev", 4 * k) and v.obs_size == 2 * (get_variant("quadrotor", "se2xr").obs_size
                                                                               + 3 + 4 * k)
        env = tracking.TrackingEnv(system, "se2xr_robust_zm")
        assert env.variant.layout == v.layout
        obs, s = env.reset(jax.random.PRNGKey(1))
        assert obs.shape == (v.obs_size,) and s.memory.action.shape == (4 * k,)
        h0 = v.action_map(system, s, s.u_d)
        np.testing.assert_allclose(s.memory.action, np.tile(h0, k), rtol=1e-6)
        cmds = [s.u_d + 0.1 * (j + 1) for j in range(k + 1)]
        for u in cmds:
            s = dataclasses.replace(s, memory=robust.memory_update(system, v, s, u))
        want = [v.action_map(system, s, u) for u in cmds[::-1][:k]]  # newest first (h = u - u_d: s's u_d)
        np.testing.assert_allclose(s.memory.action, np.concatenate(want), rtol=1e-5, atol=1e-6)
        meta = robust.memory_metadata(system)
        assert meta["fields"][-1] == ["a_prev", 4 * k] and ("action_history" in meta) == (k > 1)
    assert robust.section_hash(_with_memory(base, action_history=1)) == robust.section_hash(base)
    assert robust.section_hash(_with_memory(base, action_history=2)) != robust.section_hash(base)
    # the randomised MDP with a history is still G-invariant
    report = symmetry.verify_variant(_with_memory(base, action_history=3), get_variant("quadrotor", "se2xr_robust"),
                                     samples=16)
    assert report.passed, report.residuals


@pytest.mark.parametrize("bad,match", [(0, "integer in \\[1, 16\\]"), (2.5, "integer"), (True, "integer"),
                                       (17, "integer in")])
def test_action_history_must_be_a_small_positive_integer(tmp_path, bad, match):
    import yaml

    from eqtrack_ros.systems import PROFILE_DIR

    data = yaml.safe_load((PROFILE_DIR / "quadrotor.yaml").read_text())
    data["robust"]["memory"]["action_history"] = bad
    p = tmp_path / "q.yaml"
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match=match):
        make_system("quadrotor", p)
    data["robust"]["memory"].update(action_history=2, previous_action=False)
    p.write_text(yaml.safe_dump(data))
    with pytest.raises(ConfigError, match="need previous_action: true"):
        make_system("quadrotor", p)


def test_a_variants_changes_to_the_section_apply_to_it_alone(tmp_path):
    """robust.variants.NAME: the shipped quadrotor profile trains se2xr_robust_rm with a command delay and a
    4-command history, and se2xr_robust with the plain section, whose hash (that of its shipped files) is
    unchanged; everything that builds the variant's MDP, file or memory takes the merged section."""
    system = make_system("quadrotor")
    plain, rm = get_variant("quadrotor", "se2xr_robust"), get_variant("quadrotor", "se2xr_robust_rm")
    assert robust.for_variant(system, plain) is system
    assert robust.for_variant(system, get_variant("quadrotor", "se2xr")) is system  # not robust
    s_rm = robust.for_variant(system, rm)
    assert s_rm is robust.for_variant(system, rm) and robust.for_variant(s_rm, rm) is s_rm  # cached, idempotent
    assert s_rm.hash() == system.hash() and s_rm.profile.robust.variants == {}
    assert s_rm.profile.robust.randomisation.command_delay == (0.0, 1.5)
    assert system.profile.robust.randomisation.command_delay == (0.0, 0.0)
    assert s_rm.profile.robust.memory.action_history == 4 and system.profile.robust.memory.action_history == 1
    assert s_rm.profile.robust.randomisation.rotor_drag == system.profile.robust.randomisation.rotor_drag  # merged
    shipped = json.loads((SOURCE_POLICY_DIR / "quadrotor" / "se2xr_robust.json").read_text())
    assert robust.section_hash(system) == shipped["robust"]["hash"]
    assert robust.section_hash(s_rm) != robust.section_hash(system)
    env = tracking.TrackingEnv(system, "se2xr_robust_rm")
    assert env.system is s_rm and robust.delay_buffer(env.system) == 2
    assert env.variant.memory_fields == tuple(robust.memory_layout(s_rm))
    assert dict(env.variant.memory_fields)["a_prev"] == 4 * system.action_dim
    assert symmetry.verify_variant(system, rm, samples=SAMPLES).passed
    n = env.obs_size // 2  # a zero-offset actor: the network sees p(s) and p(s0) in turn
    path = save_policy(tmp_path / "rm", system, env.variant, [(np.zeros((n, 4)), np.zeros(4)),
                       (np.zeros((4, 4)), np.zeros(4))], np.zeros(4), np.zeros(2 * n), np.ones(2 * n), hidden=(4,))
    meta = json.loads(path.read_text())
    assert meta["robust"]["hash"] == robust.section_hash(s_rm) and "variants" not in meta["robust"]["section"]
    assert meta["memory"]["action_history"] == 4
    assert load_policy(path, system).controller(system).system is s_rm


def test_a_variants_changes_are_checked(tmp_path):
    import yaml

    from eqtrack_ros.systems import PROFILE_DIR

    data = yaml.safe_load((PROFILE_DIR / "quadrotor.yaml").read_text())
    p = tmp_path / "q.yaml"
    for change, match in (({"randomisation": {"command_delay": [1.5, 0.0]}},
                           "variants.se2xr_robust_rm.randomisation.command_delay: need"),
                          ({"memory": {"action_histroy": 4}}, "action_histroy"),
                          ({}, "non-empty mapping")):
        bad = json.loads(json.dumps(data))
        bad["robust"]["variants"]["se2xr_robust_rm"] = change
        p.write_text(yaml.safe_dump(bad))
        with pytest.raises(ConfigError, match=match):
            make_system("quadrotor", p)
    bad = json.loads(json.dumps(data))
    bad["robust"]["variants"]["se2xr_robust_mr"] = bad["robust"]["variants"].pop("se2xr_robust_rm")
    p.write_text(yaml.safe_dump(bad))
    with pytest.raises(ConfigError, match="se2xr_robust_mr.*not robust variants"):
        tracking.TrackingEnv(make_system("quadrotor", p), "se2xr_robust")


# --- the policy file and the tracker core ---------------------------------------------------------


def _robust_policy(tmp_path, name="astrobee", seed=0):
    system = make_system(name)
    v = get_variant(name, ROBUST[name])
    rng = np.random.default_rng(seed)
    sizes = [v.obs_size, 8, system.action_dim]
    layers = [(0.3 * rng.standard_normal((a, b)), 0.1 * rng.standard_normal(b)) for a, b in zip(sizes[:-1], sizes[1:])]
    path = save_policy(tmp_path / "robust", system, v, layers, np.zeros(system.action_dim), np.zeros(v.obs_size),
                       np.ones(v.obs_size), hidden=(8,))
    return system, path


def test_policy_file_records_the_memory_and_refuses_another(tmp_path):
    system, path = _robust_policy(tmp_path)
    meta = json.loads(path.read_text())
    k = system.profile.robust.memory.action_history  # Astrobee's profile: the last 4 commands
    assert k == 4 and meta["observation"]["layout"][-2:] == [["R^T z", 3], ["a_prev", 6 * k]]
    assert meta["memory"]["integral_leak"] == system.profile.robust.memory.integral_leak
    assert meta["memory"]["action_history"] == k
    assert meta["robust"]["hash"] == robust.section_hash(system)
    pol = load_policy(path, system)
    assert pol.controller(system).memory_init is not None
    meta["memory"]["integral_leak"] = 0.7
    path.write_text(json.dumps(meta))
    with pytest.raises(PolicyError, match="memory"):
        load_policy(path, system)
    meta = json.loads(path.read_text())
    meta["memory"]["integral_leak"] = system.profile.robust.memory.integral_leak
    meta["robust"]["hash"] = "0000"
    path.write_text(json.dumps(meta))
    with pytest.raises(PolicyError, match="robust section"):
        load_policy(path, system)
    # a file trained with one command in the memory (Astrobee's files before the history) is refused by name
    from eqtrack_ros.variants import for_system

    old = _with_memory(system, action_history=1)
    v1 = for_system(get_variant("astrobee", ROBUST["astrobee"]), old)
    assert v1.obs_size == get_variant("astrobee", ROBUST["astrobee"]).obs_size - 18
    layers = [(np.zeros((v1.obs_size, 8)), np.zeros(8)), (np.zeros((8, 6)), np.zeros(6))]
    one = save_policy(tmp_path / "k1", old, v1, layers, np.zeros(6), np.zeros(v1.obs_size), np.ones(v1.obs_size),
                      hidden=(8,))
    assert load_policy(one, old).obs_size == v1.obs_size
    with pytest.raises(PolicyError, match="observation size"):
        load_policy(one, system)


@pytest.fixture(scope="module")
def core(tmp_path_factory):
    system, path = _robust_policy(tmp_path_factory.mktemp("pol"))
    controller = load_policy(path, system).controller(system)
    return system, controller, TrackerCore(system, controller, RuntimeConfig(stale_timeout=0.2))


def _odom(traj, k, stamp, offset=0.0):
    return Odometry(stamp=stamp, position=traj.positions[k] + offset, orientation=traj.orientations[k],
                    angular=traj.angular[k], linear=traj.linear[k], frame_id="world", child_frame_id="base_link")


def test_tracker_carries_the_memory_and_resets_it_on_a_new_reference_and_after_a_failsafe(core):
    system, controller, c = core
    c.reset()
    traj = planned.planned_trajectory(system, seed=1, duration=4.0)
    assert c.set_reference(traj)[0]
    dt = system.dt
    off = np.array([0.05, -0.02, 0.03])
    zs = []
    for k in range(5):
        cmd, _ = c.on_odometry(_odom(traj, k, traj.start + k * dt, off), now=k * dt)
        assert cmd is not None and cmd.mode == "tracking"
        zs.append(np.asarray(c.memory.integral))
    # carried: the integral grows by dt (r - r_d) per step (the leak aside), never reset in between
    decay = np.exp(-system.profile.robust.memory.integral_leak * dt)
    for k in range(1, 5):
        np.testing.assert_allclose(zs[k], decay * zs[k - 1] + dt * off, rtol=2e-3, atol=1e-6)
    assert c.counters.memory_resets == 0
    # the command depends on the memory: the same state with a fresh memory commands something else
    fresh_cmd = TrackerCore(system, controller, RuntimeConfig(stale_timeout=0.2))
    fresh_cmd.set_reference(traj)
    k = 5
    a = fresh_cmd.on_odometry(_odom(traj, k, traj.start + k * dt, off), now=0.0)[0].u
    b = c.on_odometry(_odom(traj, k, traj.start + k * dt, off), now=k * dt)[0].u
    assert np.max(np.abs(a - b)) > 1e-6

    # a new reference: the next step starts from a fresh memory (z = dt (r - r_d) after it)
    assert c.set_reference(planned.planned_trajectory(system, seed=1, duration=4.0))[0]
    assert c.counters.memory_resets == 1
    c.on_odometry(_odom(traj, 6, traj.start + 6 * dt, off), now=6 * dt)
    np.testing.assert_allclose(np.asarray(c.memory.integral), dt * off, rtol=2e-3, atol=1e-6)

    # a failsafe (stale odometry) resets it too
    c.on_odometry(_odom(traj, 7, traj.start + 7 * dt, off), now=7 * dt)
    assert np.linalg.norm(np.asarray(c.memory.integral) - dt * off) > 1e-4
    assert c.tick(now=7 * dt + 1.0) is not None and c.mode == "failsafe"
    assert c.counters.memory_resets == 2
    c.on_odometry(_odom(traj, 8, traj.start + 8 * dt, off), now=7 * dt + 1.1)
    np.testing.assert_allclose(np.asarray(c.memory.integral), dt * off, rtol=2e-3, atol=1e-6)
    assert c.compile_count() == 2


def test_tracker_warns_beyond_the_envelope(core):
    system, _, c = core
    c.reset()
    traj = planned.planned_trajectory(system, seed=1, duration=4.0)
    ok, kind = c.set_reference(traj)
    assert ok and kind is None and c.counters.outside_envelope == 0
    fast = inputs.ReferenceTrajectory(**{**traj.__dict__, "linear": traj.linear * 0.0 + [0.5, 0.0, 0.0]})  # > 0.4 m/s
    ok, kind = c.set_reference(fast)
    # warned once (an infeasible reference's warning comes first; this one is counted and detailed all the same)
    assert ok and kind in ("reference_outside_envelope", "reference_infeasible") and c.counters.outside_envelope == 1
    assert "speed 0.5 m/s > 0.4 m/s" in c.detail("reference_outside_envelope")
    assert c.status()["reference_outside_envelope"] == 1


def test_evaluation_carries_the_memory_like_the_tracker(core):
    """The evaluation rollout (memory in the scan carry) and the tracker core give the same commands."""
    from eqtrack_ros.evaluation import protocol

    system, controller, _ = core
    seen = []
    ev = protocol.evaluate_controller(controller, n=1, duration=3 * system.dt)
    assert np.all(np.isfinite(ev.sq["position_cm"]))
    # a manual loop with the same memory rule
    refs, _, _ = protocol.make_references(system, 1, 0, 3 * system.dt)
    ref = jax.tree_util.tree_map(lambda a: a[0], refs)
    x_d0, _ = ref.sample(0.0)
    x = jax.tree_util.tree_map(lambda a: a[0], protocol.initial_states(
        system, jax.tree_util.tree_map(lambda a: a[None], x_d0), 0))
    m = None
    for k in range(3):
        x_d, u_d = ref.sample(jnp.float32(k * system.dt))
        s = tracking.TrackingState(x=x, x_d=x_d, u_d=u_d, t=jnp.int32(k))
        m = controller.memory_init(s) if m is None else m
        s = dataclasses.replace(s, memory=m)
        u = controller(s)
        m = controller.memory_update(s, u)
        seen.append(float(jnp.sum((system.position(x) - system.position(x_d)) ** 2)) * 1e4)
        x = system.step(x, u)
    np.testing.assert_allclose(ev.sq["position_cm"][0, 0], seen, rtol=1e-3, atol=1e-6)


def test_command_delay_holds_the_pending_commands_and_matches_the_plant_model():
    """A randomised command delay D = d + phi: the state carries the last B = ceil(high) commands, the period's
    input is u_{k-d-1} on [0, phi dt) and u_{k-d} after it; an integer delay without lag is the plant model's
    (plants.PlantDynamics) step exactly, and a section without the term draws and hashes as before it existed."""
    from eqtrack_ros.plants import model as plants

    base = make_system("astrobee")
    system, plain = (_with_randomisation(base, command_delay=r) for r in ((0.0, 1.5), (0.0, 0.0)))
    assert robust.delay_buffer(system) == 2 and robust.delay_buffer(plain) == 0
    v = get_variant("astrobee", "se3_robust")
    s = tracking.initial_state(system, jax.random.PRNGKey(3), v)
    assert s.lag.shape == (3, 6)
    np.testing.assert_array_equal(s.lag, np.broadcast_to(s.u_d, (3, 6)))
    params = robust.nominal_params(system)
    cmds = [jnp.linspace(-0.5, 0.5, 6) * system.action_scale * (k + 1) for k in range(4)]
    for D in (1.0, 2.0):
        p = dataclasses.replace(params, command_delay=jnp.float32(D))
        dyn = plants.PlantDynamics(plants.PlantModel(command_delay=D), system)
        ps, lag, x_a, x_b = dyn.init(jax.random.PRNGKey(0), s.x, s.u_d), robust.initial_lag(system, s.u_d), s.x, s.x
        for u in cmds:
            x_a, lag = robust.plant_step(system, p, jnp.zeros(3), lag, x_a, u)
            ps, x_b = dyn.step(ps, x_b, u)
            np.testing.assert_allclose(x_a.r, x_b.r, atol=1e-6)
            np.testing.assert_allclose(x_a.w, x_b.w, atol=1e-6)
        np.testing.assert_array_equal(lag[1:], jnp.stack(cmds[-2:]))
    # a fractional delay: the period's mean input is phi u_{k-1} + (1 - phi) u_k (no lag) ...
    y0, u_prev, u = jnp.zeros(6), jnp.ones(6), 3.0 * jnp.ones(6)
    lag = jnp.stack([y0, jnp.zeros(6), u_prev])
    applied, nxt = robust.actuator(system, dataclasses.replace(params, command_delay=jnp.float32(0.25)), lag, u)
    np.testing.assert_allclose(applied, 0.25 * 1.0 + 0.75 * 3.0, rtol=1e-6)
    np.testing.assert_array_equal(nxt[1:], jnp.stack([u_prev, u]))
    # ... and with a lag tau the output is solved exactly over both pieces: y(t) from y0 = 0
    tau, dt, phi = 0.1, system.dt, 0.25
    slow = dataclasses.replace(params, command_delay=jnp.float32(phi), actuator_time_constant=jnp.float32(tau))
    applied, nxt = robust.actuator(system, slow, lag, u)
    h1, h2 = phi * dt, (1 - phi) * dt
    y1 = 1.0 * (1 - np.exp(-h1 / tau))
    i1 = 1.0 * h1 - 1.0 * tau * (1 - np.exp(-h1 / tau))
    y2 = 3.0 + (y1 - 3.0) * np.exp(-h2 / tau)
    i2 = 3.0 * h2 + (y1 - 3.0) * tau * (1 - np.exp(-h2 / tau))
    np.testing.assert_allclose(applied, (i1 + i2) / dt, rtol=1e-5)
    np.testing.assert_allclose(nxt[0], y2, rtol=1e-5)
    # D = 0 is the undelayed actuator
    a0, _ = robust.actuator(system, dataclasses.replace(slow, command_delay=jnp.float32(0.0)), lag, u)
    a1, _ = robust.actuator(plain, slow, y0, u)
    np.testing.assert_allclose(a0, a1, rtol=1e-5)
    # the draw covers the range; without the term: one draw fewer, the state's lag is y alone, the hash as before
    z = jax.random.normal(jax.random.PRNGKey(0), (512, robust.noise_size(system)))
    D = np.asarray(jax.vmap(lambda n: robust.draw(system, n)[0].command_delay)(z))
    assert 0.0 <= D.min() < 0.15 and 1.35 < D.max() <= 1.5
    assert robust.noise_size(plain) == robust.noise_size(system) - 1
    assert tracking.initial_state(plain, jax.random.PRNGKey(3), v).lag.shape == (6,)
    # Astrobee's section before the delay and the command history (the hash its se3_robust files recorded)
    assert robust.section_hash(_with_memory(plain, action_history=1)) == "3adad27da8d09944" != robust.section_hash(system)
    # the randomised MDP with the pending commands in its state is still G-invariant (verify-symmetry)
    report = symmetry.verify_variant(system, v, samples=16)
    assert report.passed, report.residuals
