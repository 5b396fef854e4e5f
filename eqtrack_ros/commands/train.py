"""`eqtrack train`: PPO on one (system, variant) or on all variants of a system (Fig. 1 panel).

DIR/ receives: config.yaml (resolved PPO config), git_commit.txt, run.json (what was trained, from which git
commit, how long it took), curves.csv (per seed and update: env steps, mean episode return and
length), curve.png (mean ± std over seeds), seed_<k>.npz/.json (one policy per seed), policy.npz/.json
(the best seed's), and checkpoint.npz/.json (the full training state, every --checkpoint-every
updates) so `--resume DIR` continues an interrupted run to the same result. With --all-variants each
variant's run is DIR/<variant>/, and DIR/ also gets summary.json and the Fig. 1 panel fig1_<system>.png.
"""

from __future__ import annotations

import csv
import json
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

from .. import config as cfg

CURVE_FIELDS = ("seed", "update", "env_steps", "episode_return", "episode_length", "episodes")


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


# --- checkpoints ------------------------------------------------------------------------------------


def save_checkpoint(out: Path, rs, done: int, metrics: dict, run: dict) -> None:
    """Training state leaves + metrics so far; written atomically (tmp file, then rename)."""
    import jax

    leaves = jax.tree_util.tree_leaves(rs)
    arrays = {f"leaf_{i}": np.asarray(x) for i, x in enumerate(leaves)}
    arrays.update({f"metric.{k}": v for k, v in metrics.items()})
    tmp = out / "checkpoint.tmp.npz"
    with open(tmp, "wb") as fh:
        np.savez(fh, **arrays)
    tmp.replace(out / "checkpoint.npz")
    meta = dict(run, done_updates=done, leaves=len(leaves))
    (out / "checkpoint.tmp.json").write_text(json.dumps(meta, indent=2) + "\n")
    (out / "checkpoint.tmp.json").replace(out / "checkpoint.json")


def load_checkpoint(out: Path, template):
    """(RunnerState, done_updates, metrics) from DIR/checkpoint.*, checked against `template`'s tree."""
    import jax

    meta = json.loads((out / "checkpoint.json").read_text())
    with np.load(out / "checkpoint.npz") as data:
        leaves_t, treedef = jax.tree_util.tree_flatten(template)
        if meta["leaves"] != len(leaves_t):
            raise cfg.ConfigError(f"{out}/checkpoint.npz: {meta['leaves']} arrays, this code expects {len(leaves_t)}")
        leaves = []
        for i, t in enumerate(leaves_t):
            a = data[f"leaf_{i}"]
            if a.shape != t.shape:
                raise cfg.ConfigError(f"{out}/checkpoint.npz: leaf {i} has shape {a.shape}, expected {t.shape}")
            leaves.append(a.astype(t.dtype))
        metrics = {k[len("metric."):]: data[k] for k in data.files if k.startswith("metric.")}
    return jax.tree_util.tree_unflatten(treedef, leaves), int(meta["done_updates"]), metrics


# --- outputs -----------------------------------------------------------------------------------------


def write_curves(path: Path, seeds, env_steps, metrics) -> None:
    with open(path, "w", newline="") as fh:
        w = csv.writer(fh)
        w.writerow(CURVE_FIELDS)
        for i, seed in enumerate(seeds):
            for u in range(len(env_steps)):
                w.writerow([
                    seed, u + 1, int(env_steps[u]),
                    f"{metrics['episode_return'][i, u]:.4f}", f"{metrics['episode_length'][i, u]:.2f}",
                    int(metrics["episodes"][i, u]),
                ])


def read_curves(path: Path):
    """curves.csv -> (seeds, env_steps, returns[seed, update])."""
    rows = list(csv.DictReader(open(path)))
    seeds = sorted({int(r["seed"]) for r in rows})
    steps = sorted({int(r["env_steps"]) for r in rows})
    ret = np.full((len(seeds), len(steps)), np.nan)
    si = {s: i for i, s in enumerate(seeds)}
    ti = {s: i for i, s in enumerate(steps)}
    for r in rows:
        ret[si[int(r["seed"])], ti[int(r["env_steps"])]] = float(r["episode_return"])
    return seeds, np.array(steps), ret


def smooth(returns: np.ndarray, window: int = 5) -> np.ndarray:
    """Trailing moving average over updates that ignores NaN (updates with no finished episode)."""
    returns = np.asarray(returns, dtype=float)
    out = np.full_like(returns, np.nan)
    for u in range(returns.shape[-1]):
        seg = returns[..., max(0, u - window + 1): u + 1]
        ok = np.isfinite(seg)
        cnt = ok.sum(-1)
        tot = np.where(ok, seg, 0.0).sum(-1)
        out[..., u] = np.where(cnt > 0, tot / np.maximum(cnt, 1), np.nan)
    return out


def steps_to_threshold(env_steps, returns, threshold: float, window: int = 5) -> np.ndarray:
    """Per seed: first env step at which the smoothed mean episode return reaches `threshold` (NaN: never)."""
    s = smooth(returns, window)
    out = np.full(returns.shape[0], np.nan)
    for i in range(returns.shape[0]):
        hit = np.nonzero(s[i] >= threshold)[0]
        if hit.size:
            out[i] = env_steps[hit[0]]
    return out


def plot_curves(path: Path, curves: dict, title: str, threshold: float | None = None) -> None:
    """Mean ± std over seeds of the (smoothed) episode return vs env steps, one line per entry."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    import warnings

    fig, ax = plt.subplots(figsize=(4.2, 3.0), dpi=100)
    for label, (steps, ret) in curves.items():
        s = smooth(ret)
        with np.errstate(all="ignore"), warnings.catch_warnings():
            warnings.simplefilter("ignore", RuntimeWarning)
            m, sd = np.nanmean(s, 0), np.nanstd(s, 0)
        ax.plot(steps, m, label=label, lw=1.3)
        ax.fill_between(steps, m - sd, m + sd, alpha=0.2)
    if threshold is not None:
        ax.axhline(threshold, color="k", ls=":", lw=0.8, label="threshold")
    ax.set_xlabel("env steps (per seed)")
    ax.set_ylabel("mean episode return")
    ax.set_title(title, fontsize=9)
    ax.legend(fontsize=7)
    ax.grid(alpha=0.3)
    fig.tight_layout()
    fig.savefig(path)
    plt.close(fig)


def default_chunk(num_updates: int) -> int:
    """About 20 checkpoints per run, as a divisor of the run so only one chunk program compiles."""
    target = max(1, num_updates // 20)
    best = max(d for d in range(1, target + 1) if num_updates % d == 0)
    return best if 2 * best >= target else target  # else accept one extra compile for the remainder


# --- one run ------------------------------------------------------------------------------------------


RUN_FILES = ("checkpoint.json", "checkpoint.npz", "run.json", "policy.json", "policy.npz", "curves.csv", "curve.png",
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
    import jax
    from tqdm import tqdm

    from .. import ppo
    from ..policy import save_policy
    from ..tracking import TrackingEnv

    env = TrackingEnv(system_name, variant_name)
    c = ppo.replace(ppo_config, total_steps=int(steps))
    trainer = ppo.make_trainer(c, env)
    n_up = trainer.num_updates
    chunk = int(chunk_updates or default_chunk(n_up))
    run = {
        "system": system_name, "variant": variant_name, "seeds": [int(s) for s in seeds],
        "steps": int(steps), "num_updates": n_up, "env_steps_per_seed": n_up * c.batch_size,
        "chunk_updates": chunk, "config_hash": cfg.stable_hash(c), "profile_hash": env.system.hash(),
    }
    if not resume:
        clear_previous_run(out, overwrite)
    out.mkdir(parents=True, exist_ok=True)
    start, metrics, state = 0, {}, None
    elapsed_before = 0.0
    if resume:
        meta = json.loads((out / "checkpoint.json").read_text())
        for k in ("system", "variant", "seeds", "steps", "chunk_updates", "config_hash", "profile_hash"):
            if meta.get(k) != run[k]:
                raise cfg.ConfigError(f"{out}/checkpoint.json: '{k}' is {meta.get(k)!r}, this run has {run[k]!r}")
        template = jax.eval_shape(jax.vmap(trainer.init), ppo.seed_keys(seeds))
        state, start, metrics = load_checkpoint(out, template)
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
    from ..policy import load_policy, update_metadata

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
    import jax
    import jax.numpy as jnp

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


def draw_fig1(system_name: str, out: Path, variants, threshold: float) -> Path:
    """The paper's Fig. 1 panel for one system from DIR/<variant>/curves.csv."""
    curves = {}
    for v in variants:
        _, steps, ret = read_curves(out / v / "curves.csv")
        curves[v] = (steps, ret)
    path = out / f"fig1_{system_name}.png"
    n = max(r.shape[0] for _, r in curves.values())
    plot_curves(path, curves, f"{system_name}: mean ± std over {n} seed(s)", threshold)
    return path


def _cmd_train(args) -> int:
    from .. import ppo
    from ..quotients import get_variant, variant_names
    from ..systems import make_system

    if args.resume:
        out = Path(args.resume)
        if not (out / "checkpoint.json").is_file():
            raise cfg.ConfigError(f"{out}: no checkpoint.json to resume from")
        meta = json.loads((out / "checkpoint.json").read_text())
        c = ppo.load_config(path=out / "config.yaml")
        s = train_one(meta["system"], meta["variant"], meta["seeds"], meta["steps"], out, c,
                      chunk_updates=meta["chunk_updates"], resume=True, stop_after=args.stop_after,
                      progress=not args.quiet, check_envs=args.check_envs)
        _report(s)
        return 0
    if not args.system:
        raise cfg.ConfigError("--system is required (or --resume DIR)")
    make_system(args.system)
    c = ppo.load_config(args.system, args.config)
    steps = args.steps or c.total_steps
    seeds = list(range(args.first_seed, args.first_seed + args.seeds))
    out = Path(args.out or f"runs/{args.system}")
    if args.all_variants:
        from ..quotients import FULL_REDUCTION

        # the full reduction first: it is the deployed policy, so it is ready soonest
        variants = sorted(variant_names(args.system), key=lambda v: v != FULL_REDUCTION[args.system])
        finished = {v: _finished_run(out / v, args.system, v, seeds, steps, c) if args.skip_done else None
                    for v in variants}
        # --skip-done also continues an interrupted identical run from its checkpoint (same result as an
        # uninterrupted one) instead of replacing it
        interrupted = {v: _interrupted_run(out / v, args.system, v, seeds, steps, c)
                       if args.skip_done and finished[v] is None else None for v in variants}
        for v in variants:  # refuse before training anything, not after the first variants ran
            if finished[v] is None and interrupted[v] is None:
                refuse_previous_run(out / v, args.overwrite)
        summaries = {}
        for v in variants:
            done = finished[v]
            if done is not None:
                print(f"{args.system}/{v}: reusing the finished identical run in {out / v}")
                summaries[v] = done
            elif interrupted[v] is not None:
                meta = interrupted[v]
                print(f"{args.system}/{v}: resuming the interrupted identical run in {out / v} "
                      f"(update {meta.get('done_updates')} of {meta.get('num_updates')})")
                summaries[v] = train_one(args.system, v, seeds, steps, out / v, c, meta["chunk_updates"],
                                         resume=True, progress=not args.quiet, check_envs=args.check_envs)
            else:
                summaries[v] = train_one(args.system, v, seeds, steps, out / v, c, args.checkpoint_every,
                                         progress=not args.quiet, check_envs=args.check_envs,
                                         overwrite=args.overwrite)
            _report(summaries[v])
        fig = draw_fig1(args.system, out, variants, c.return_threshold)
        table = {v: {"steps_to_threshold": s["steps_to_threshold"], "final_mean_episode_return": s["final_mean_episode_return"],
                     "train_seconds": s["train_seconds"], "env_steps_per_seed": s["env_steps_per_seed"]}
                 for v, s in summaries.items()}
        (out / "summary.json").write_text(json.dumps({"system": args.system, "threshold": c.return_threshold,
                                                      "seeds": seeds, "variants": table}, indent=2) + "\n")
        print(f"Fig. 1 panel: {fig}")
        return 0
    variant = get_variant(args.system, args.variant).name
    s = train_one(args.system, variant, seeds, steps, out, c, args.checkpoint_every, stop_after=args.stop_after,
                  progress=not args.quiet, check_envs=args.check_envs, overwrite=args.overwrite)
    _report(s)
    return 0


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
    from .. import ppo
    from ..systems import make_system

    return {"system": system, "variant": variant, "seeds": list(seeds), "steps": int(steps),
            "config_hash": cfg.stable_hash(ppo.replace(c, total_steps=int(steps))),
            "profile_hash": make_system(system).hash()}


def _interrupted_run(out: Path, system, variant, seeds, steps, c) -> dict | None:
    """checkpoint.json of an unfinished run with exactly these settings (to resume), else None."""
    if (out / "run.json").is_file():
        return None
    try:
        meta = json.loads((out / "checkpoint.json").read_text())
    except (OSError, json.JSONDecodeError):
        return None
    ok = all(meta.get(k) == v for k, v in _identity(system, variant, seeds, steps, c).items())
    return meta if ok and (out / "checkpoint.npz").is_file() else None


def training_of(path: Path) -> dict:
    return json.loads(Path(path).read_text())["training"]


def _report(s: dict) -> None:
    if "stopped_at" in s:
        print(f"stopped after {s['stopped_at']} updates (checkpoint written)")
        return
    finals = [None if r is None else round(r, 1) for r in s["final_mean_episode_return"]]
    line = (f"{s['system']}/{s['variant']}: {len(s['seeds'])} seeds x {s['env_steps_per_seed']:,} env steps in "
            f"{s['train_seconds']:.0f} s ({s['env_steps_per_second']:,} steps/s); final return per seed {finals}; "
            f"best seed {s['best_seed']}")
    chk = s.get("mdp_check_best_seed")
    if chk:
        line += (f"; deterministic check: return {chk['mean_episode_return']}, position error "
                 f"{chk['mean_position_error_m']} m, terminated {chk['terminated_fraction']}")
    print(line)


def register(sub) -> None:
    p = sub.add_parser("train", help="train PPO policies on a tracking MDP (one variant or all of a system)")
    p.add_argument("--system", help="particle | astrobee | quadrotor")
    p.add_argument("--variant", help="default: the system's full reduction")
    p.add_argument("--all-variants", action="store_true", help="every variant, same config and seeds; draws Fig. 1")
    p.add_argument("--seeds", type=int, default=1, help="number of seeds trained together (vmapped)")
    p.add_argument("--first-seed", type=int, default=0)
    p.add_argument("--steps", type=int, help="env steps per seed (default: the config's total_steps)")
    p.add_argument("--out", help="output directory (default runs/<system>)")
    p.add_argument("--config", help="PPO config YAML (default: the shipped configs/<system>.yaml)")
    p.add_argument("--resume", help="continue the interrupted run in this directory")
    p.add_argument("--checkpoint-every", type=int, help="updates between checkpoints (default: 1/20 of the run)")
    p.add_argument("--stop-after", type=int, help=argparse_suppress())
    p.add_argument("--overwrite", action="store_true",
                   help="replace a previous run found in the output directory (default: refuse)")
    p.add_argument("--skip-done", action="store_true",
                   help="with --all-variants: reuse a variant's finished run with identical settings, "
                        "resume its interrupted one")
    p.add_argument("--check-envs", type=int, default=128,
                   help="envs of the deterministic check of the best policy after training (0: skip)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)


def argparse_suppress():
    import argparse

    return argparse.SUPPRESS
