"""PPO for the tracking MDP, PureJaxRL style: the whole training loop is one jitted program.

`make_train(config, env)` returns `train(key)`; inside it nested `lax.scan`s run env steps, GAE,
epochs and minibatches, and `jax.jit(jax.vmap(train))(keys)` trains several seeds at once.
`train_seeds` does the same in chunks of updates (for a progress bar and checkpoints; chunking
does not change the result) and shards the seed axis over devices with `jax.sharding` when more
than one is present.

Details that matter for short budgets (all identical for every variant of a system):
  * observations normalised by running mean/variance statistics, exported with the policy
    (`normalize_observations: false`: raw, unclipped observations, exported as normalisation "none");
  * rewards multiplied by a constant `reward_scale`;
  * truncation (episode time limit) bootstraps from V(obs_final) instead of treating it as terminal;
  * separate actor/critic MLPs, Gaussian with state-independent log-std, Adam + global-norm
    clipping + linearly decaying learning rate, advantage normalisation per minibatch.
"""

from __future__ import annotations

import dataclasses
import warnings
from dataclasses import dataclass
from typing import Any, Callable, NamedTuple

import jax
import jax.numpy as jnp
import numpy as np
import optax

from .policy import actor_input, mlp, structured_actor
from .training.recipe import PPOConfig, validate_config


# --- networks ---------------------------------------------------------------------------------


def _init_mlp(key, sizes, out_scale):
    """Orthogonal init (gain √2 hidden, `out_scale` output), zero biases (PureJaxRL)."""
    layers = []
    keys = jax.random.split(key, len(sizes) - 1)
    for i, k in enumerate(keys):
        gain = out_scale if i == len(sizes) - 2 else np.sqrt(2.0)
        w = jax.nn.initializers.orthogonal(gain)(k, (sizes[i], sizes[i + 1]), jnp.float32)
        layers.append((w, jnp.zeros((sizes[i + 1],), jnp.float32)))
    return layers


def init_params(key, c: PPOConfig, obs_size: int, action_size: int, actor_input_size: int | None = None):
    """actor_input_size: the actor network's input when it is not the observation (a zero-offset actor sees one
    half of the pair (p(s), p(s0)) at a time); the critic sees the whole observation."""
    ka, kc = jax.random.split(key)
    return {
        "actor": _init_mlp(ka, [actor_input_size or obs_size, *c.actor_hidden, action_size], 0.01),
        "log_std": jnp.full((action_size,), c.init_log_std, jnp.float32),
        "critic": _init_mlp(kc, [obs_size, *c.critic_hidden, 1], 1.0),
    }


# --- observation normalisation ------------------------------------------------------------------


class ObsNorm(NamedTuple):
    count: jax.Array
    mean: jax.Array
    var: jax.Array


def obs_norm_init(n: int) -> ObsNorm:
    return ObsNorm(jnp.float32(1e-4), jnp.zeros((n,), jnp.float32), jnp.ones((n,), jnp.float32))


def obs_norm_update(s: ObsNorm, batch) -> ObsNorm:
    """Parallel (Chan et al.) update of running mean/variance with a batch of observations."""
    batch = batch.reshape(-1, batch.shape[-1])
    b_mean, b_var, b_n = batch.mean(0), batch.var(0), jnp.float32(batch.shape[0])
    delta = b_mean - s.mean
    tot = s.count + b_n
    mean = s.mean + delta * b_n / tot
    m2 = s.var * s.count + b_var * b_n + delta**2 * s.count * b_n / tot
    return ObsNorm(tot, mean, m2 / tot)


# --- GAE ------------------------------------------------------------------------------------------


def gae(rewards, values, next_values, dones, gamma: float, lam: float):
    """Generalised advantage estimation over time axis 0.

    rewards[t], dones[t] (episode ended at t: no bootstrap across it), values[t] = V(s_t),
    next_values[t] = V(s_{t+1}) (the last one from the bootstrap state). Returns (advantages, targets).
    """

    def body(adv_next, x):
        r, v, nv, d = x
        delta = r + gamma * nv * (1.0 - d) - v
        adv = delta + gamma * lam * (1.0 - d) * adv_next
        return adv, adv

    _, adv = jax.lax.scan(body, jnp.zeros_like(values[0]), (rewards, values, next_values, dones), reverse=True)
    return adv, adv + values


# --- the training program -------------------------------------------------------------------------


class RunnerState(NamedTuple):
    params: Any
    opt_state: Any
    obs_norm: ObsNorm
    env_state: Any
    obs: jax.Array
    ep_return: jax.Array  # running unscaled return of each env's current episode
    ep_length: jax.Array
    key: jax.Array
    update: jax.Array  # number of updates done


@dataclass(frozen=True)
class Trainer:
    """The pieces of one seed's training run; `train_seeds` jits and vmaps them."""

    config: PPOConfig
    env: Any
    num_updates: int
    init: Callable  # key -> RunnerState
    update: Callable  # RunnerState -> (RunnerState, metrics)

    def scan_updates(self, rs: RunnerState, n: int):
        return jax.lax.scan(lambda r, _: self.update(r), rs, None, length=n)


def make_trainer(c: PPOConfig, env, total_steps: int | None = None) -> Trainer:
    validate_config(c)
    num_updates = c.num_updates(total_steps)
    obs_size, act_size = env.obs_size, env.action_size
    minibatch = c.batch_size // c.num_minibatches
    schedule = optax.linear_schedule(
        c.lr, c.lr * c.lr_final_fraction, num_updates * c.update_epochs * c.num_minibatches
    )
    tx = optax.chain(optax.clip_by_global_norm(c.max_grad_norm), optax.adam(schedule, eps=c.adam_eps))
    v_reset = jax.vmap(env.reset)
    v_step = jax.vmap(env.step)

    obs_kind = policy_normalisation(c)["normalisation"]  # what the policy file exports, so what the actor sees
    # a zero-offset variant (variants.zero_offset_variant): obs = (p(s), p(s0)), actor N(x[:n]) - N(x[n:]), both
    # halves normalised with p(s)'s statistics (so that the action is exactly 0 when the halves agree)
    zero_offset = bool(getattr(getattr(env, "variant", None), "zero_offset", False))
    half = obs_size // 2

    def norm(on: ObsNorm, obs):
        return actor_input(jnp, obs, on.mean, on.var, c.obs_clip, obs_kind)

    def norm_update(on: ObsNorm, batch) -> ObsNorm:
        if not zero_offset:
            return obs_norm_update(on, batch)
        h = obs_norm_update(ObsNorm(on.count, on.mean[:half], on.var[:half]), batch[..., :half])
        return ObsNorm(h.count, jnp.concatenate([h.mean, h.mean]), jnp.concatenate([h.var, h.var]))

    def actor(params, x):
        return structured_actor(jnp, params["actor"], x, c.activation, zero_offset)

    def critic(params, x):
        return mlp(jnp, params["critic"], x, c.activation)[..., 0]

    def log_prob(mu, log_std, a):
        return jnp.sum(-0.5 * ((a - mu) / jnp.exp(log_std)) ** 2 - log_std - 0.5 * jnp.log(2 * jnp.pi), -1)

    def init(key) -> RunnerState:
        k_params, k_env, k_run = jax.random.split(key, 3)
        params = init_params(k_params, c, obs_size, act_size, half if zero_offset else None)
        obs, env_state = v_reset(jax.random.split(k_env, c.num_envs))
        on = norm_update(obs_norm_init(obs_size), obs) if c.normalize_observations else obs_norm_init(obs_size)
        z = jnp.zeros((c.num_envs,), jnp.float32)
        return RunnerState(params, tx.init(params), on, env_state, obs, z, z, k_run, jnp.int32(0))

    def env_step(carry, key):
        rs, stats = carry
        k_act, k_env = jax.random.split(key)
        raw_obs = rs.obs
        x = norm(rs.obs_norm, raw_obs)
        mu = actor(rs.params, x)
        value = critic(rs.params, x)
        a = mu + jnp.exp(rs.params["log_std"]) * jax.random.normal(k_act, mu.shape)
        lp = log_prob(mu, rs.params["log_std"], a)
        obs, env_state, r, done, info = v_step(jax.random.split(k_env, c.num_envs), rs.env_state, a)
        r_train = r * c.reward_scale
        if c.bootstrap_truncation:
            # A time-limit end is not terminal: fold γ V(s_final) into the reward, then cut the trace.
            v_final = critic(rs.params, norm(rs.obs_norm, info["obs_final"]))
            r_train = r_train + c.gamma * v_final * info["truncated"].astype(jnp.float32)
        ep_ret = rs.ep_return + r
        ep_len = rs.ep_length + 1
        d = done.astype(jnp.float32)
        stats = (stats[0] + jnp.sum(ep_ret * d), stats[1] + jnp.sum(ep_len * d), stats[2] + jnp.sum(d))
        rs = rs._replace(
            env_state=env_state, obs=obs, ep_return=ep_ret * (1 - d), ep_length=ep_len * (1 - d)
        )
        return (rs, stats), (raw_obs, a, lp, value, r_train, d)

    def smoothness(params, mu, extra):
        """CAPS terms (see PPOConfig) from the arrays `smoothing_inputs` put in the batch for the enabled terms."""
        loss = jnp.float32(0.0)
        if "x_next" in extra:
            d2 = jnp.sum((mu - actor(params, extra["x_next"])) ** 2, -1)
            same = extra["same_episode"]
            loss = loss + c.smooth_temporal * jnp.sum(same * d2) / jnp.maximum(jnp.sum(same), 1.0)
        if "x_noisy" in extra:
            loss = loss + c.smooth_spatial * jnp.mean(jnp.sum((mu - actor(params, extra["x_noisy"])) ** 2, -1))
        return loss

    def smoothing_inputs(x, d, last_x, key):
        """Per-sample inputs of the enabled CAPS terms only (nothing is built or shuffled for a term that is off)."""
        extra = {}
        if c.smooth_temporal > 0:
            # o_t+1 of the same episode (the obs after a done is a fresh episode's: masked out)
            extra["x_next"] = jnp.concatenate([x[1:], last_x[None]], 0)
            extra["same_episode"] = 1.0 - d
        if c.smooth_spatial > 0:
            extra["x_noisy"] = x + c.smooth_spatial_std * jax.random.normal(key, x.shape)
        return extra

    def loss_fn(params, batch):
        x, a, old_lp, old_v, adv, target, extra = batch
        mu = actor(params, x)
        lp = log_prob(mu, params["log_std"], a)
        ratio = jnp.exp(lp - old_lp)
        adv = (adv - adv.mean()) / (adv.std() + 1e-8)
        pg = -jnp.minimum(ratio * adv, jnp.clip(ratio, 1 - c.clip_eps, 1 + c.clip_eps) * adv).mean()
        v = critic(params, x)
        vf = 0.5 * ((v - target) ** 2).mean()
        if c.clip_value:
            v_clipped = old_v + jnp.clip(v - old_v, -c.clip_eps, c.clip_eps)
            vf = 0.5 * jnp.maximum((v - target) ** 2, (v_clipped - target) ** 2).mean()
        entropy = jnp.sum(params["log_std"] + 0.5 * jnp.log(2 * jnp.pi * jnp.e))
        loss = pg + c.vf_coef * vf - c.ent_coef * entropy
        if extra:
            loss = loss + smoothness(params, mu, extra)
        return loss, (pg, vf)

    grad_fn = jax.value_and_grad(loss_fn, has_aux=True)

    def update(rs: RunnerState):
        if c.smooth_spatial > 0:  # one more key only when needed: otherwise the random stream is unchanged
            key, k_roll, k_epochs, k_noise = jax.random.split(rs.key, 4)
        else:
            key, k_roll, k_epochs = jax.random.split(rs.key, 3)
            k_noise = None
        rs = rs._replace(key=key)
        zero = jnp.float32(0.0)
        (rs, stats), traj = jax.lax.scan(env_step, (rs, (zero, zero, zero)), jax.random.split(k_roll, c.num_steps))
        raw_obs, a, lp, value, r, d = traj
        x = norm(rs.obs_norm, raw_obs)
        last_x = norm(rs.obs_norm, rs.obs)  # the observation after the rollout's last step
        last_v = critic(rs.params, last_x)
        next_v = jnp.concatenate([value[1:], last_v[None]], 0)
        adv, target = gae(r, value, next_v, d, c.gamma, c.gae_lambda)
        extra = smoothing_inputs(x, d, last_x, k_noise)
        data = (x, a, lp, value, adv, target, extra)
        data = jax.tree_util.tree_map(lambda z: z.reshape((c.batch_size,) + z.shape[2:]), data)

        def epoch(carry, k):
            params, opt_state = carry
            perm = jax.random.permutation(k, c.batch_size)
            shuffled = jax.tree_util.tree_map(
                lambda z: z[perm].reshape((c.num_minibatches, minibatch) + z.shape[1:]), data
            )

            def minibatch_step(carry, mb):
                params, opt_state = carry
                (loss, (pg, vf)), grads = grad_fn(params, mb)
                updates, opt_state = tx.update(grads, opt_state, params)
                return (optax.apply_updates(params, updates), opt_state), (pg, vf)

            return jax.lax.scan(minibatch_step, (params, opt_state), shuffled)

        (params, opt_state), (pg, vf) = jax.lax.scan(
            epoch, (rs.params, rs.opt_state), jax.random.split(k_epochs, c.update_epochs)
        )
        # Statistics move after the update, so the update saw the normalisation the rollout used.
        on = norm_update(rs.obs_norm, raw_obs) if c.normalize_observations else rs.obs_norm
        rs = rs._replace(params=params, opt_state=opt_state, obs_norm=on, update=rs.update + 1)
        n = jnp.maximum(stats[2], 1.0)
        nan = jnp.float32(jnp.nan)
        metrics = {
            "episode_return": jnp.where(stats[2] > 0, stats[0] / n, nan),
            "episode_length": jnp.where(stats[2] > 0, stats[1] / n, nan),
            "episodes": stats[2],
            "step_reward": r.mean() / c.reward_scale,
            "policy_loss": pg.mean(),
            "value_loss": vf.mean(),
            "log_std": params["log_std"].mean(),
        }
        return rs, metrics

    return Trainer(config=c, env=env, num_updates=num_updates, init=init, update=update)


def make_train(c: PPOConfig, env, total_steps: int | None = None):
    """PureJaxRL interface: train(key) -> {"runner_state", "metrics"} for one seed; vmap it for many."""
    t = make_trainer(c, env, total_steps)

    def train(key):
        rs = t.init(key)
        rs, metrics = t.scan_updates(rs, t.num_updates)
        return {"runner_state": rs, "metrics": metrics}

    return train


# --- several seeds, several devices -----------------------------------------------------------------


def seed_sharding(num_seeds: int):
    """NamedSharding of the leading (seed) axis over all devices, or None with one device / no fit
    (with a warning when several devices are present but the seeds do not divide over them)."""
    devices = jax.devices()
    if len(devices) < 2:
        return None
    if num_seeds % len(devices):
        warnings.warn(
            f"{num_seeds} seed(s) do not divide evenly over the {len(devices)} {devices[0].platform} devices: the "
            f"seeds are not sharded and all run on {devices[0]}; use a multiple of {len(devices)} seeds to use "
            "every device", RuntimeWarning, stacklevel=2)
        return None
    mesh = jax.sharding.Mesh(np.array(devices), ("seeds",))
    return jax.sharding.NamedSharding(mesh, jax.sharding.PartitionSpec("seeds"))


def seed_keys(seeds) -> jax.Array:
    return jnp.stack([jax.random.PRNGKey(int(s)) for s in seeds])


class SeedRunner:
    """Jitted, vmapped (and, with >1 device, seed-sharded) init and chunk-of-updates programs."""

    def __init__(self, trainer: Trainer, num_seeds: int):
        self.trainer = trainer
        self.sharding = seed_sharding(num_seeds)
        # Seeds initialise one after another (lax.map), not vmapped: the orthogonal init's batched QR runs
        # jaxlib's LAPACK kernels with ParallelBatchMap on XLA:CPU's intra-op pool, and two of them at once
        # on a 2-thread pool each waited for the other's sub-tasks forever (5 particle, 2 Astrobee or 3
        # quadrotor seeds deadlocked; gdb: both pool threads in QrFactorization/OrthogonalQr). The values
        # equal each seed's unbatched init (test_ppo); only the init is sequential, training stays vmapped.
        self._init = jax.jit(lambda keys: jax.lax.map(trainer.init, keys))
        self._chunks: dict[int, Callable] = {}

    def _shard(self, tree):
        if self.sharding is None:
            return tree
        return jax.device_put(tree, self.sharding)

    def init(self, keys) -> RunnerState:
        # on one device, then sharded: the same initial state whatever the device count (a sequential map
        # over a sharded seed axis rounded differently)
        return self._shard(self._init(keys))

    def run(self, rs: RunnerState, n: int):
        if n not in self._chunks:
            self._chunks[n] = jax.jit(jax.vmap(lambda r: self.trainer.scan_updates(r, n)), donate_argnums=0)
        return self._chunks[n](self._shard(rs))


def train_seeds(c: PPOConfig, env, seeds, total_steps: int | None = None, chunk_updates: int | None = None,
                callback: Callable | None = None, state: RunnerState | None = None, start_update: int = 0):
    """Train len(seeds) seeds; returns (final RunnerState, metrics dict of arrays [seed, update]).

    Runs `chunk_updates` updates per compiled call (fixed boundaries from update 0, so a resumed run
    sees the same programs); `callback(done_updates, rs, chunk_metrics)` after each chunk may save a
    checkpoint or draw progress.
    """
    trainer = make_trainer(c, env, total_steps)
    runner = SeedRunner(trainer, len(seeds))
    rs = runner.init(seed_keys(seeds)) if state is None else runner._shard(state)
    chunk = chunk_updates or trainer.num_updates
    done = start_update
    collected = []
    while done < trainer.num_updates:
        n = min(chunk - done % chunk, trainer.num_updates - done)
        rs, m = runner.run(rs, n)
        m = jax.tree_util.tree_map(np.asarray, m)
        collected.append(m)
        done += n
        if callback is not None:
            callback(done, rs, m)
    metrics = {k: np.concatenate([m[k] for m in collected], axis=1) for k in collected[0]} if collected else {}
    return rs, metrics


def env_steps_axis(c: PPOConfig, num_updates: int) -> np.ndarray:
    """Env steps per seed after each update."""
    return (np.arange(1, num_updates + 1) * c.batch_size).astype(np.int64)


def policy_normalisation(c: PPOConfig) -> dict:
    """save_policy keywords describing what the actor was trained on (norm() in make_trainer): normalised and
    clipped observations, or with normalize_observations false the raw, unclipped ones (kind "none")."""
    if c.normalize_observations:
        return {"normalisation": "running_mean_std", "obs_clip": c.obs_clip}
    return {"normalisation": "none"}


def actor_of(rs: RunnerState, i: int):
    """(layers, log_std, obs_mean, obs_var) of seed i as numpy arrays, ready for policy.save_policy."""
    pick = lambda z: np.asarray(z[i])  # noqa: E731
    layers = [(pick(w), pick(b)) for w, b in rs.params["actor"]]
    return layers, pick(rs.params["log_std"]), pick(rs.obs_norm.mean), pick(rs.obs_norm.var)


def replace(c: PPOConfig, **kw) -> PPOConfig:
    return dataclasses.replace(c, **kw)
