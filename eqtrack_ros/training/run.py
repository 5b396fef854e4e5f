"""Training runs: `train_one`, the MDP check, finished/interrupted run identity, git commit, `training_of`."""

from __future__ import annotations

import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .. import config as cfg
from .checkpoint import load_checkpoint, resume_meta, save_checkpoint
from .curves import plot_curves, smooth, steps_to_threshold, write_curves
from ..policy import load_policy, save_policy, update_metadata


def git_commit() -> str:
    """HEAD of the source tree (suffix '+dirty' with uncommitted changes), or 'unknown'."""
    root = Path(__file__).resolve().parents[2]
    try:
        head = subprocess.run(["git", "rev-parse", "HEAD"], cwd=root, capture_output=True, text=True, timeout=10)
        if head.returncode != 0:
            return "unknown"
        dirty = subprocess.run(
            ["git", "status", "--porcelain", "--untracked-files=no"], cwd=root, capture_output=True, text=True, timeout=10
        )
        return head.stdout.strip() + ("+dirty" if dirty.stdout.strip() else "")
    except (OSError, subprocess.SubprocessError):
        return "unknown"


def default_chunk(num_updates: int) -> int:
    """About 20 checkpoints per run, as a divisor of the run so only one chunk program compiles."""
    target = max(1, num_updates // 20)
    best = max(d for d in range(1, target + 1) if num_updates % d == 0)
    return best if 2 * best >= target else target  # else accept one extra compile for the remainder


# --- one run ------------------------------------------------------------------------------------------


RUN_FILES = ("checkpoint.json", "checkpoint.npz", "checkpoint.tmp.json", "checkpoint.tmp.npz", "run.json", "policy.json",
             "policy.npz", "curves.csv", "curve.png",
             "config.yaml", "git_commit.txt")


def refuse_previous_run(out: Path, overwrite: bool) -> bool:
    """True when `out` holds a previous run (to be replaced: overwrite); without overwrite that is an error."""
    found = [f for f in ("checkpoint.json", "run.json", "policy.json") if (out / f).is_file()]
    if found and not overwrite:
        raise cfg.ConfigError(f"{out}: holds a previous run ({', '.join(found)}); pass --resume {out} to continue it, "
                              "--overwrite to replace it, or choose another --out")
    return bool(found)


def clear_previous_run(out: Path, overwrite: bool) -> None:
    """A directory that already holds a run is only reused on purpose: refuse, or (overwrite) remove that
    run's files first, so no stale seed or policy file of the old run is left beside the new one."""
    if not refuse_previous_run(out, overwrite):
        return
    for f in [*(out / n for n in RUN_FILES), *out.glob("seed_*.json"), *out.glob("seed_*.npz")]:
        if f.is_file():
            f.unlink()


def train_one(system_name, variant_name, seeds, steps, out: Path, ppo_config, chunk_updates=None,
              resume=False, stop_after=None, progress=True, check_envs: int = 128, overwrite: bool = False) -> dict:
    """Train (or resume) one (system, variant) over `seeds` into `out`; returns the run summary."""
    # lazy: jax takes seconds to import; only this path needs it
    import jax
    # lazy: tqdm only for the progress bar
    from tqdm import tqdm

    # lazy: imports jax (start-up time of this module)
    from .. import ppo
    from ..tracking import TrackingEnv

    env = TrackingEnv(system_name, variant_name)
    c = ppo.replace(ppo_config, total_steps=int(steps))
    trainer = ppo.make_trainer(c, env)
    n_up = trainer.num_updates
    chunk = int(chunk_updates or default_chunk(n_up))
    run = {
        "system": system_name, "variant": variant_name, "seeds": [int(s) for s in seeds],
        "steps": int(steps), "num_updates": n_up, "env_steps_per_seed": n_up * c.batch_size,
        "chunk_updates": chunk, "config_hash": cfg.stable_hash(c),
        "profile_hash": run_profile_hash(env.system, env.variant),
    }
    if not resume:
        clear_previous_run(out, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    start, metrics, state = 0, {}, None
    elapsed_before = 0.0
    if resume:
        meta = resume_meta(out, announce=False)  # _cmd_train / _interrupted_run announced it
        for k in ("system", "variant", "seeds", "steps", "chunk_updates", "config_hash", "profile_hash"):
            if meta.get(k) != run[k]:
                raise cfg.ConfigError(f"{out}/checkpoint.json: '{k}' is {meta.get(k)!r}, this run has {run[k]!r}")
        template = jax.eval_shape(jax.vmap(trainer.init), ppo.seed_keys(seeds))
        state, start, metrics = load_checkpoint(out, template, meta)
        elapsed_before = float(meta.get("train_seconds", 0.0))
    else:
        (out / "config.yaml").write_text(
            "# resolved PPO config (eqtrack train)\n" + __import__("yaml").safe_dump(cfg.to_dict(c), sort_keys=False)
        )
    commit = git_commit()
    (out / "git_commit.txt").write_text(commit + "\n")

    bar = tqdm(total=n_up, initial=start, unit="upd", disable=not progress, dynamic_ncols=True,
               desc=f"{system_name}/{variant_name}", file=sys.stderr)
    t0 = time.time()
    t_last = [t0, start]
    parts = [metrics] if metrics else []

    class Stop(Exception):
        pass

    def callback(done, rs, m):
        parts.append(m)
        now = time.time()
        sps = (done - t_last[1]) * c.batch_size * len(seeds) / max(now - t_last[0], 1e-9)
        t_last[:] = [now, done]
        tail = m["episode_return"][:, -max(1, m["episode_return"].shape[1] // 4):]
        ret = float(np.mean(tail[np.isfinite(tail)])) if np.isfinite(tail).any() else float("nan")
        bar.update(done - bar.n)
        bar.set_postfix_str(f"env steps {done * c.batch_size:.3g}/seed, {sps:,.0f} steps/s, return {ret:.1f}")
        merged = {k: np.concatenate([p[k] for p in parts], axis=1) for k in parts[0]}
        save_checkpoint(out, rs, done, merged, dict(run, train_seconds=elapsed_before + now - t0))
        if stop_after is not None and done >= stop_after:
            raise Stop

    try:
        rs, _ = ppo.train_seeds(c, env, seeds, chunk_updates=chunk, callback=callback, state=state, start_update=start)
    except Stop:
        bar.close()
        return {"stopped_at": stop_after}
    bar.close()
    train_seconds = elapsed_before + time.time() - t0
    metrics = {k: np.concatenate([p[k] for p in parts], axis=1) for k in parts[0]}
    env_steps = ppo.env_steps_axis(c, n_up)

    write_curves(out / "curves.csv", seeds, env_steps, metrics)
    plot_curves(out / "curve.png", {variant_name: (env_steps, metrics["episode_return"])},
                f"{system_name}/{variant_name}: {len(seeds)} seeds", c.return_threshold)
    final = smooth(metrics["episode_return"], max(1, n_up // 10))[:, -1]
    best = int(np.nanargmax(np.where(np.isfinite(final), final, -np.inf)))
    for i, seed in enumerate(seeds):
        layers, log_std, mean, var = ppo.actor_of(rs, i)
        training = {
            "env_steps": int(env_steps[-1]), "seed": int(seed), "seeds_trained_together": [int(s) for s in seeds],
            "final_mean_episode_return": None if not np.isfinite(final[i]) else float(final[i]),
            "train_seconds_all_seeds": round(train_seconds, 1), "git_commit": commit,
            "config": cfg.to_dict(c),
        }
        kw = dict(hidden=c.actor_hidden, activation=c.activation, training=training, **ppo.policy_normalisation(c))
        save_policy(out / f"seed_{seed}", env.system, env.variant, layers, log_std, mean, var, **kw)
        if i == best:
            save_policy(out / "policy", env.system, env.variant, layers, log_std, mean, var, **kw)

    check = None
    if check_envs > 0:
        check = mdp_check(load_policy(out / "policy.json", env.system), env.system, envs=check_envs)
        update_metadata(out / "policy.json", training=dict(training_of(out / "policy.json"), mdp_check=check))
    thr = steps_to_threshold(env_steps, metrics["episode_return"], c.return_threshold)
    summary = dict(
        run, git_commit=commit, train_seconds=round(train_seconds, 1),
        env_steps_per_second=round(n_up * c.batch_size * len(seeds) / max(train_seconds, 1e-9)),
        best_seed=int(seeds[best]), final_mean_episode_return=[None if not np.isfinite(f) else float(f) for f in final],
        return_threshold=c.return_threshold,
        steps_to_threshold=[None if not np.isfinite(t) else int(t) for t in thr],
        mdp_check_best_seed=check,
    )
    (out / "run.json").write_text(json.dumps(summary, indent=2) + "\n")
    return summary


def mdp_check(policy, system, envs: int = 128, seed: int = 12345) -> dict:
    """Deterministic policy on the tracking MDP for one episode per env (fresh seed, no exploration):
    mean episode return, mean position error |r - r_d| [m] over the steps alive, fraction terminated."""
    # lazy: jax takes seconds to import; only this path needs it
    import jax
    import jax.numpy as jnp

    # lazy: imports jax (start-up time of this module)
    from ..tracking import TrackingEnv

    env = TrackingEnv(system, policy.variant)
    T = env.episode_steps

    @jax.jit
    def run(key):
        k0, k1 = jax.random.split(key)
        obs, s = jax.vmap(env.reset)(jax.random.split(k0, envs))

        def body(c, k):
            obs, s, ret, alive, err, term = c
            err = err + alive * jnp.linalg.norm(system.position(s.x) - system.position(s.x_d), axis=-1)
            obs, s, r, done, info = jax.vmap(env.step)(jax.random.split(k, envs), s, policy.mean_action(obs))
            ret = ret + alive * r
            term = term + alive * info["terminated"]
            return (obs, s, ret, alive * (1 - done), err, term), alive

        z = jnp.zeros(envs)
        (_, _, ret, _, err, term), alive = jax.lax.scan(body, (obs, s, z, jnp.ones(envs), z, z), jax.random.split(k1, T))
        return ret, err / alive.sum(0), term

    ret, err, term = (np.asarray(x) for x in run(jax.random.PRNGKey(seed)))
    return {"envs": envs, "seed": seed, "mean_episode_return": round(float(ret.mean()), 2),
            "mean_position_error_m": round(float(err.mean()), 4), "terminated_fraction": round(float(term.mean()), 3)}


def _finished_run(out: Path, system, variant, seeds, steps, c) -> dict | None:
    """run.json of a finished run with exactly these settings (same config and profile hash), else None."""
    try:
        s = json.loads((out / "run.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    ok = all(s.get(k) == v for k, v in _identity(system, variant, seeds, steps, c).items()) \
        and (out / "policy.json").is_file()
    return s if ok else None


def _identity(system, variant, seeds, steps, c) -> dict:
    """What makes two runs the same run (also the fields checkpoint.json records)."""
    # lazy: imports jax (start-up time of this module)
    from .. import ppo
    from ..systems import make_system

    return {"system": system, "variant": variant, "seeds": list(seeds), "steps": int(steps),
            "config_hash": cfg.stable_hash(ppo.replace(c, total_steps=int(steps))),
            "profile_hash": run_profile_hash(make_system(system), variant)}


def run_profile_hash(system, variant) -> str:
    """The profile hash a run is identified by; a robust variant's includes the profile's robust section."""
    # lazy: imports jax (start-up time of this module)
    from ..variants import Variant, get_variant

    v = variant if isinstance(variant, Variant) else get_variant(system.name, variant)
    if v.robust:
        # lazy: imports jax (start-up time of this module)
        from ..robust import for_variant, section_hash

        return f"{system.hash()}+robust:{section_hash(for_variant(system, v))}"
    return system.hash()


def _interrupted_run(out: Path, system, variant, seeds, steps, c) -> dict | None:
    """checkpoint.json of an unfinished run with exactly these settings (to resume), else None."""
    if (out / "run.json").is_file() or not (out / "checkpoint.json").is_file():
        return None
    try:
        meta = resume_meta(out)
    except cfg.ConfigError as exc:
        print(f"{system}/{variant}: not resuming the checkpoint in {out}: {exc}", file=sys.stderr)
        return None
    ok = all(meta.get(k) == v for k, v in _identity(system, variant, seeds, steps, c).items())
    return meta if ok and (out / "checkpoint.npz").is_file() else None


def training_of(path: Path) -> dict:
    return json.loads(Path(path).read_text())["training"]
