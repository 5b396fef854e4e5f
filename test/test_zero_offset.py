"""Zero-offset actors (variants.zero_offset_variant, issue 15 §5): the observation is (p(s), p(s0)), the actor
N(p(s)) - N(p(s0)), so a robot on its reference with no integral gets exactly u_d, in training (PPO), in the policy
file, in evaluation and in the tracker core; the reduction stays exact."""

import dataclasses
import json

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqtrack_ros import ppo, robust, symmetry, tracking
from eqtrack_ros.policy import PolicyError, load_policy, save_policy
from eqtrack_ros.references import planned
from eqtrack_ros.systems import make_system
from eqtrack_ros.tracker.core import RuntimeConfig, TrackerCore
from eqtrack_ros.tracker.inputs import Odometry
from eqtrack_ros.training.recipe import load_config
from eqtrack_ros.variants import for_system, get_variant, reference_state, zero_offset_variant

ZO = {"astrobee": "se3_robust_zo", "quadrotor": "se2xr_robust_zo"}


def _policy(tmp_path, name, seed=0, tie=True, variant=None):
    """A random zero-offset policy file with non-trivial normalisation statistics."""
    v = get_variant(name, variant or ZO[name])
    system = robust.for_variant(make_system(name), v)  # the variant's own section (a delay for the quadrotor's _r*)
    v = for_system(v, system)
    rng = np.random.default_rng(seed)
    n = v.obs_size // 2
    sizes = [n, 16, system.action_dim]
    layers = [(0.5 * rng.standard_normal((a, b)), 0.2 * rng.standard_normal(b)) for a, b in zip(sizes[:-1], sizes[1:])]
    mean, var = 0.1 * rng.standard_normal(n), 0.5 + rng.random(n)
    mean2, var2 = (mean, var) if tie else (mean + 0.01, var)
    path = save_policy(tmp_path / f"{v.name}_{seed}", system, v, layers, np.zeros(system.action_dim),
                       np.concatenate([mean, mean2]), np.concatenate([var, var2]), hidden=(16,))
    return system, v, path


@pytest.mark.parametrize("name", list(ZO))
def test_the_pair_is_p_of_s_and_of_the_state_on_its_reference(name):
    system, v = make_system(name), get_variant(name, ZO[name])
    ff = get_variant(name, ZO[name].replace("_zo", "_ff"))
    assert v.zero_offset and v.robust and v.group is ff.group and v.lift is ff.lift
    assert v.obs_size == 2 * ff.obs_size and v.layout[len(ff.layout)][0] == "ref." + ff.layout[0][0]
    s = tracking.initial_state(system, jax.random.PRNGKey(3), v)
    s = dataclasses.replace(s, memory=dataclasses.replace(s.memory, integral=jnp.array([0.2, -0.1, 0.05])))
    o = np.asarray(v.observe(system, s))
    np.testing.assert_allclose(o[:ff.obs_size], ff.observe(system, s), rtol=1e-6)
    s0 = reference_state(system, ff, s)
    np.testing.assert_allclose(o[ff.obs_size:], ff.observe(system, s0), rtol=1e-6)
    assert np.all(np.asarray(s0.memory.integral) == 0) and np.allclose(s0.memory.action, 0.0, atol=1e-6)
    # on the reference the two halves agree
    on = dataclasses.replace(s, x=s.x_d, memory=s0.memory)
    o_on = np.asarray(v.observe(system, on))
    np.testing.assert_allclose(o_on[:ff.obs_size], o_on[ff.obs_size:], atol=1e-6)


def test_verify_symmetry_passes_for_the_pair():
    # the quadrotor's pair (gravity direction, SE(2) x R); every pair is built by the same zero_offset_variant
    name = "quadrotor"
    report = symmetry.verify_variant(make_system(name), get_variant(name, ZO[name]), samples=24)
    assert report.passed, report.residuals


def test_a_zero_offset_actor_needs_the_feedforward_lift():
    with pytest.raises(ValueError, match="feedforward lift"):
        zero_offset_variant(get_variant("astrobee", "se3_robust"), "bad")


def test_the_memory_kept_variant_keeps_the_memory_in_s0():
    system, v = make_system("astrobee"), get_variant("astrobee", "se3_robust_zm")
    ff = get_variant("astrobee", "se3_robust_ff")
    assert v.zero_offset and v.layout == get_variant("astrobee", ZO["astrobee"]).layout
    s = tracking.initial_state(system, jax.random.PRNGKey(4), v)
    s = dataclasses.replace(s, memory=dataclasses.replace(s.memory, integral=jnp.array([0.2, -0.1, 0.05])))
    o = np.asarray(v.observe(system, s))
    np.testing.assert_allclose(o[ff.obs_size:], ff.observe(system, dataclasses.replace(s, x=s.x_d)), rtol=1e-6)


def test_the_commands_kept_variant_zeroes_only_the_integral_in_s0():
    system = make_system("quadrotor")
    v = get_variant("quadrotor", "se2xr_robust_ri")
    system = robust.for_variant(system, v)
    v, res = for_system(v, system), get_variant("quadrotor", "se2xr_robust_res")
    assert v.zero_offset and "commands kept, no integral" in v.description
    s = tracking.initial_state(system, jax.random.PRNGKey(4), v)
    a = jnp.arange(s.memory.action.size, dtype=jnp.float32).reshape(s.memory.action.shape) / 10
    s = dataclasses.replace(s, memory=dataclasses.replace(s.memory, integral=jnp.array([0.2, -0.1, 0.05]), action=a))
    s0 = reference_state(system, res, s, keep_memory=True, zero_integral=True)
    assert np.all(np.asarray(s0.memory.integral) == 0) and np.array_equal(np.asarray(s0.memory.action), np.asarray(a))
    assert np.array_equal(np.asarray(s0.x), np.asarray(s.x_d))
    n = v.obs_size // 2
    o = np.asarray(v.observe(system, s))
    np.testing.assert_allclose(o[n:], for_system(res, system).observe(system, s0), rtol=1e-6)
    with pytest.raises(ValueError, match="zero_integral applies to a kept memory"):
        zero_offset_variant(res, "bad", zero_integral=True)
    assert symmetry.verify_variant(system, v, samples=24).passed


@pytest.mark.parametrize("name,variant", [("astrobee", "se3_robust_zo"), ("quadrotor", "se2xr_robust_zo"),
                                          ("astrobee", "se3_robust_zm"), ("astrobee", "se3_robust_rm"),
                                          ("quadrotor", "se2xr_robust_rm"), ("quadrotor", "se2xr_robust_ri"),
                                          ("astrobee", "se3_robust_ri"), ("astrobee", "se3_robust_ra"),
                                          ("quadrotor", "se2xr_robust_rh")])
def test_policy_commands_u_d_on_the_reference_and_feedback_off_it(tmp_path, name, variant):
    system, v, path = _policy(tmp_path, name, variant=variant)
    pol = load_policy(path, system)
    assert pol.zero_offset and pol.layers[0][0].shape[0] == v.obs_size // 2
    ctrl = pol.controller(system)
    command = jax.jit(ctrl.command)
    s = tracking.initial_state(system, jax.random.PRNGKey(7), v)
    u_d = np.asarray(system.clip(s.u_d))
    fresh = robust.memory_init(system, v, dataclasses.replace(s, x=s.x_d))
    on = dataclasses.replace(s, x=s.x_d, memory=fresh)
    np.testing.assert_allclose(np.asarray(command(on)), u_d, rtol=1e-5, atol=1e-5)
    assert not np.allclose(np.asarray(command(s)), u_d, atol=1e-3)
    # on the reference with an integral: u_d when s0 keeps the memory (_zm, _rm), the integral acts when s0 has none
    # (_zo, _ri)
    wound = dataclasses.replace(on, memory=dataclasses.replace(fresh, integral=jnp.array([0.3, -0.2, 0.1])))
    if v.name.endswith(("_zm", "_rm")):
        np.testing.assert_allclose(np.asarray(command(wound)), u_d, rtol=1e-5, atol=1e-5)
    else:
        assert not np.allclose(np.asarray(command(wound)), u_d, atol=1e-3)
    # numpy and jax forward passes agree on the pair
    obs = np.asarray(jax.vmap(lambda k: v.observe(system, tracking.initial_state(system, k, v)))(
        jax.random.split(jax.random.PRNGKey(1), 64)))
    np.testing.assert_allclose(pol.act_numpy(obs), np.asarray(jax.vmap(pol.mean_action)(obs)), rtol=1e-4, atol=1e-5)


def test_a_file_whose_halves_are_normalised_differently_is_refused(tmp_path):
    system, _, path = _policy(tmp_path, "astrobee", tie=False)
    with pytest.raises(PolicyError, match="same statistics"):
        load_policy(path, system)


@pytest.mark.parametrize("name,variant", [("astrobee", None), ("quadrotor", "se2xr_robust_ri")])
def test_the_tracker_core_commands_u_d_when_the_vehicle_is_on_its_reference(tmp_path, name, variant):
    _, v, path = _policy(tmp_path, name, variant=variant)
    system = make_system(name)  # as the tracker node builds it: the policy brings its variant's section
    ctrl = load_policy(path, system).controller(system)
    core = TrackerCore(system, ctrl, RuntimeConfig(stale_timeout=0.2))
    # the memory the core carries is the variant's (the quadrotor's _ri: the last 4 commands)
    assert core._memory_template.action.size == dict(v.memory_fields)["a_prev"]
    traj = planned.planned_trajectory(system, seed=2, duration=3.0)
    assert core.set_reference(traj)[0]
    k = 10
    odom = Odometry(stamp=traj.start + traj.times[k], position=traj.positions[k], orientation=traj.orientations[k],
                    angular=traj.angular[k], linear=traj.linear[k], frame_id="world", child_frame_id="base_link")
    cmd, _ = core.on_odometry(odom, now=0.0)
    _, u_d, _ = core.desired(odom.stamp)
    np.testing.assert_allclose(cmd.u, np.asarray(system.clip(u_d)), rtol=1e-4, atol=1e-4)


def test_ppo_trains_a_zero_offset_actor_on_one_half_with_tied_statistics():
    system = make_system("astrobee")
    env = tracking.TrackingEnv(system, get_variant("astrobee", ZO["astrobee"]))
    c = dataclasses.replace(load_config("astrobee"), num_envs=8, num_steps=8, num_minibatches=2, update_epochs=1,
                            actor_hidden=(8,), critic_hidden=(8,))
    t = ppo.make_trainer(c, env, total_steps=128)
    rs = t.init(jax.random.PRNGKey(0))
    rs, _ = t.update(rs)
    layers, _, mean, var = ppo.actor_of(jax.tree_util.tree_map(lambda a: a[None], rs), 0)
    n = env.obs_size // 2
    assert layers[0][0].shape == (n, 8) and rs.params["critic"][0][0].shape[0] == env.obs_size
    np.testing.assert_array_equal(mean[:n], mean[n:])
    np.testing.assert_array_equal(var[:n], var[n:])
    assert not np.allclose(var[:n], 1.0)  # the statistics moved (they are p(s)'s, repeated)
