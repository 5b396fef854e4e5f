"""The tracking MDP (Def. 3): shapes, purity/vmappability, reward formula, auto-reset, clipping."""

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqtrack_ros import tracking
from eqtrack_ros.quotients import FULL_REDUCTION, all_variants, get_variant
from eqtrack_ros.systems import make_system
from eqtrack_ros.tracking import TrackingEnv

EXPECTED_SIZES = {
    ("particle", "baseline"): 15,
    ("particle", "r3"): 12,
    ("particle", "tr3"): 9,
    ("particle", "tr3xr3"): 6,
    ("astrobee", "baseline"): 42,
    ("astrobee", "se3"): 30,
    ("quadrotor", "baseline"): 40,
    ("quadrotor", "se2xr"): 31,
}


@pytest.mark.parametrize("variant", all_variants(), ids=lambda v: v.key)
def test_observation_size_matches_declared_layout(variant):
    env = TrackingEnv(variant.system, variant)
    obs, state = env.reset(jax.random.PRNGKey(0))
    assert obs.shape == (variant.obs_size,) == (EXPECTED_SIZES[(variant.system, variant.name)],)
    assert bool(jnp.all(jnp.isfinite(obs)))


def test_registry_has_exactly_the_eight_variants_and_rejects_unknown():
    assert sorted(EXPECTED_SIZES) == sorted((v.system, v.name) for v in all_variants())
    assert {s: get_variant(s).name for s in FULL_REDUCTION} == FULL_REDUCTION
    with pytest.raises(ValueError, match="unknown variant 'se3' for system 'particle'"):
        get_variant("particle", "se3")


@pytest.mark.parametrize("system", ["particle", "astrobee", "quadrotor"])
def test_batched_jitted_episode_auto_resets(system):
    env = TrackingEnv(system)
    n = 8
    obs, state = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(1), n))

    @jax.jit
    def run(state, key):
        def body(state, k):
            action = jnp.zeros((n, env.action_size))
            obs, state, r, done, info = jax.vmap(env.step)(jax.random.split(k, n), state, action)
            return state, (r, done, info["truncated"], state.t)

        return jax.lax.scan(body, state, jax.random.split(key, env.episode_steps + 5))

    state, (r, done, truncated, t) = run(state, jax.random.PRNGKey(2))
    assert bool(jnp.all(jnp.isfinite(r)))
    assert int(t.max()) <= env.episode_steps
    # Every env ends its first episode by the step limit (truncation) or earlier (termination),
    # and the counter restarts from 0 right after.
    assert bool(jnp.all(done.any(axis=0)))
    first_done = jnp.argmax(done, axis=0)
    assert bool(jnp.all(t[first_done, jnp.arange(n)] == 0))


def test_reward_is_paper_formula_for_particle():
    p = make_system("particle")
    c = p.profile.costs
    s = tracking.initial_state(p, jax.random.PRNGKey(3))
    u = jnp.array([0.2, -0.4, 0.1])
    e_r = np.asarray(s.x.r - s.x_d.r)
    e_v = np.asarray(s.x.v - s.x_d.v)
    n = np.linalg.norm(e_r)
    expected = -(c.c_r * n + np.tanh(c.a_r * n) - 1.0) - c.c_v * np.linalg.norm(e_v) - c.c_u * np.linalg.norm(
        np.asarray(u - s.u_d)
    )
    np.testing.assert_allclose(tracking.reward(p, s, u), expected, rtol=1e-5)


def test_rigid_body_reward_includes_rotation_weight():
    """The paper's code dropped c_R through a misspelt keyword; here rotating x_d lowers the reward."""
    a = make_system("astrobee")
    s = tracking.initial_state(a, jax.random.PRNGKey(4))
    s0 = tracking.TrackingState(x=s.x, x_d=s.x, u_d=s.u_d, t=s.t)  # perfect tracking
    from eqtrack_ros import lie

    rotated = type(s.x)(R=s.x.R @ lie.so3_exp(jnp.array([0.0, 0.0, 1.0])), r=s.x.r, w=s.x.w, v=s.x.v)
    s1 = tracking.TrackingState(x=s.x, x_d=rotated, u_d=s.u_d, t=s.t)
    u = s.u_d
    drop = float(tracking.reward(a, s0, u) - tracking.reward(a, s1, u))
    np.testing.assert_allclose(drop, a.profile.costs.c_R * 1.0, rtol=1e-4)


def test_command_lifts_then_clips_in_one_place():
    env = TrackingEnv("particle", "tr3xr3")
    _, s = env.reset(jax.random.PRNGKey(5))
    a = jnp.array([0.1, 5.0, -5.0])
    u = env.command(s, a)
    np.testing.assert_allclose(u[0], jnp.clip(s.u_d[0] + 0.1, -1, 1), rtol=1e-6)
    assert float(u[1]) == 1.0 and float(u[2]) == -1.0
    q = TrackingEnv("quadrotor", "se2xr")
    _, s = q.reset(jax.random.PRNGKey(6))
    np.testing.assert_allclose(q.command(s, jnp.zeros(4)), q.system.hover_thrust, rtol=1e-6)
    assert bool(jnp.all(q.command(s, -jnp.ones(4)) == 0.0))


def test_termination_penalty_is_applied():
    env = TrackingEnv("particle", "tr3xr3")
    _, s = env.reset(jax.random.PRNGKey(7))
    far = type(s.x)(r=s.x_d.r + jnp.array([100.0, 0.0, 0.0]), v=s.x_d.v)
    s = tracking.TrackingState(x=far, x_d=s.x_d, u_d=s.u_d, t=s.t)
    _, s_next, r, done, info = env.step(jax.random.PRNGKey(8), s, jnp.zeros(3))
    assert bool(done) and bool(info["terminated"]) and not bool(info["truncated"])
    assert float(r) < -env.system.profile.termination.penalty
    assert int(s_next.t) == 0
