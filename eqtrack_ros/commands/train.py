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
import hashlib
import io
import json
import subprocess
import sys
import time
import zipfile
from pathlib import Path

import numpy as np

from .. import config as cfg
from . import require_count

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
    """Training state leaves + metrics so far, as a consistent pair checkpoint.npz + checkpoint.json.

    checkpoint.json records the sha256 of the checkpoint.npz it belongs to (`npz_sha256`). Both new files are
    written complete under temporary names before either replaces the old pair, so a kill at any moment
    leaves either the old pair, the new pair, or (killed between the two renames) the new checkpoint.npz
    beside the old checkpoint.json and the new checkpoint.tmp.json, which `resume_meta` then uses."""
    import jax

    leaves = jax.tree_util.tree_leaves(rs)
    arrays = {f"leaf_{i}": np.asarray(x) for i, x in enumerate(leaves)}
    arrays.update({f"metric.{k}": v for k, v in metrics.items()})
    buf = io.BytesIO()
    np.savez(buf, **arrays)
    blob = buf.getvalue()
    meta = dict(run, done_updates=done, leaves=len(leaves), npz_sha256=hashlib.sha256(blob).hexdigest())
    tmp_npz, tmp_json = out / "checkpoint.tmp.npz", out / "checkpoint.tmp.json"
    tmp_npz.write_bytes(blob)
    tmp_json.write_text(json.dumps(meta, indent=2) + "\n")
    tmp_npz.replace(out / "checkpoint.npz")
    tmp_json.replace(out / "checkpoint.json")


# checkpoint.json fields a resume reads, with their JSON types
CHECKPOINT_FIELDS = {"system": str, "variant": str, "seeds": list, "steps": int, "num_updates": int,
                     "chunk_updates": int, "done_updates": int, "leaves": int}


def read_checkpoint_json(path: Path) -> dict:
    """checkpoint.json (or checkpoint.tmp.json) as a dict with CHECKPOINT_FIELDS; ConfigError naming the file
    and the problem otherwise."""
    try:
        text = path.read_text()
    except FileNotFoundError:
        raise cfg.ConfigError(f"{path}: not found") from None
    except (OSError, UnicodeDecodeError) as exc:
        raise cfg.ConfigError(f"{path}: cannot read it: {getattr(exc, 'strerror', None) or exc}") from None
    try:
        meta = json.loads(text)
    except json.JSONDecodeError as exc:
        raise cfg.ConfigError(f"{path}: damaged checkpoint, not valid JSON ({exc})") from None
    if not isinstance(meta, dict):
        raise cfg.ConfigError(f"{path}: damaged checkpoint, expected a JSON object, got {type(meta).__name__}")
    for key, tp in CHECKPOINT_FIELDS.items():
        v = meta.get(key)
        if not isinstance(v, tp) or isinstance(v, bool):
            raise cfg.ConfigError(f"{path}: damaged checkpoint, '{key}' is {v!r}, expected a JSON {tp.__name__}")
    if not meta["seeds"] or not all(isinstance(x, int) and not isinstance(x, bool) for x in meta["seeds"]):
        raise cfg.ConfigError(f"{path}: damaged checkpoint, 'seeds' is {meta['seeds']!r}, expected a list of integers")
    if not 1 <= meta["done_updates"] <= meta["num_updates"]:
        raise cfg.ConfigError(f"{path}: damaged checkpoint, done_updates {meta['done_updates']} is not in "
                              f"1..num_updates ({meta['num_updates']})")
    return meta


def _npz_bytes(out: Path) -> bytes:
    path = out / "checkpoint.npz"
    try:
        return path.read_bytes()
    except FileNotFoundError:
        raise cfg.ConfigError(f"{path}: not found: the checkpoint's training state is missing "
                              f"({out / 'checkpoint.json'} cannot be resumed without it)") from None
    except OSError as exc:
        raise cfg.ConfigError(f"{path}: cannot read it: {exc.strerror or exc}") from None


def resume_meta(out: Path, announce: bool = True) -> dict:
    """The checkpoint.json that belongs to DIR/checkpoint.npz: checkpoint.json itself, or after a save that was
    killed between its two renames the complete checkpoint.tmp.json written for that npz. A pair that does not
    belong together is refused (ConfigError): a resume never continues from an inconsistent pair."""
    path = out / "checkpoint.json"
    meta = read_checkpoint_json(path)
    if "npz_sha256" not in meta:  # written before checkpoints recorded the hash: load_checkpoint's checks only
        return meta
    digest = hashlib.sha256(_npz_bytes(out)).hexdigest()
    if meta["npz_sha256"] == digest:
        return meta
    tmp = out / "checkpoint.tmp.json"
    try:
        newer = read_checkpoint_json(tmp) if tmp.is_file() else None
    except cfg.ConfigError:
        newer = None
    if newer is not None and newer.get("npz_sha256") == digest:
        if announce:
            print(f"{out}: the last checkpoint save was interrupted; resuming from its complete state "
                  f"(update {newer['done_updates']}, {tmp.name})")
        return newer
    raise cfg.ConfigError(f"{out / 'checkpoint.npz'}: does not match {path} (update {meta['done_updates']}): its "
                          "sha256 differs from the one recorded there (a damaged file, or one of another save); the "
                          "checkpoint pair is inconsistent and cannot be resumed; start the run again with --overwrite")


def load_checkpoint(out: Path, template, meta: dict | None = None):
    """(RunnerState, done_updates, metrics) from DIR/checkpoint.*, checked against `template`'s tree and against
    `meta` (default: resume_meta(out)); a missing, damaged or mismatched file is a ConfigError naming it."""
    import jax

    meta = resume_meta(out) if meta is None else meta
    path = out / "checkpoint.npz"
    blob = _npz_bytes(out)
    if "npz_sha256" in meta and meta["npz_sha256"] != hashlib.sha256(blob).hexdigest():
        raise cfg.ConfigError(f"{path}: changed while resuming (its sha256 differs from the checkpoint's)")
    leaves_t, treedef = jax.tree_util.tree_flatten(template)
    if meta["leaves"] != len(leaves_t):
        raise cfg.ConfigError(f"{path}: {meta['leaves']} arrays, this code expects {len(leaves_t)}")
    try:
        with np.load(io.BytesIO(blob)) as data:
            arrays = {k: data[k] for k in data.files}
    except (OSError, EOFError, ValueError, zipfile.BadZipFile, zipfile.LargeZipFile) as exc:
        raise cfg.ConfigError(f"{path}: damaged checkpoint, not a readable .npz file ({exc})") from None
    leaves = []
    for i, t in enumerate(leaves_t):
        a = arrays.get(f"leaf_{i}")
        if a is None:
            raise cfg.ConfigError(f"{path}: damaged checkpoint, array leaf_{i} is missing")
        if a.shape != t.shape:
            raise cfg.ConfigError(f"{path}: leaf {i} has shape {a.shape}, expected {t.shape}")
        leaves.append(a.astype(t.dtype))
    metrics = {k[len("metric."):]: v for k, v in arrays.items() if k.startswith("metric.")}
    state = jax.tree_util.tree_unflatten(treedef, leaves)
    # the state and the metrics must be at the update checkpoint.json names (also for checkpoints without a hash)
    done = meta["done_updates"]
    at = sorted({int(u) for u in np.ravel(np.asarray(state.update))})
    if at != [done]:
        raise cfg.ConfigError(f"{path}: the training state is at update {at[0] if len(at) == 1 else at}, but "
                              f"checkpoint.json says {done}: the checkpoint pair is inconsistent and cannot be "
                              "resumed; start the run again with --overwrite")
    n_seeds = len(meta["seeds"])
    bad = [k for k, v in metrics.items() if v.ndim != 2 or v.shape != (n_seeds, done)]
    if not metrics or bad:
        raise cfg.ConfigError(f"{path}: damaged checkpoint, metrics {bad or '(none)'} are not {n_seeds} seeds x "
                              f"{done} updates")
    return state, done, metrics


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


MAX_SEED = 2**32 - 1  # jax.random.PRNGKey(seed) of a larger seed equals that of seed mod 2**32


def _check_flags(args) -> None:
    """Ranges and combinations of the options, before anything is read, trained or written."""
    for flag, value, low in (("--steps", args.steps, 1), ("--seeds", args.seeds, 1),
                             ("--first-seed", args.first_seed, 0), ("--checkpoint-every", args.checkpoint_every, 1),
                             ("--check-envs", args.check_envs, 0), ("--stop-after", args.stop_after, 1)):
        if value is not None:
            require_count(flag, value, low)
    last = (args.first_seed or 0) + (args.seeds or 1) - 1
    if last > MAX_SEED:
        raise cfg.ConfigError(f"seeds up to {last} requested (--first-seed {args.first_seed or 0}, --seeds "
                              f"{args.seeds or 1}): seeds must be <= {MAX_SEED} (larger ones repeat the smaller ones' "
                              "random streams)")
    if args.resume:
        for flag, given in (("--all-variants", args.all_variants), ("--overwrite", args.overwrite),
                            ("--skip-done", args.skip_done)):
            if given:
                raise cfg.ConfigError(f"{flag} cannot be combined with --resume (--resume continues the one run in "
                                      f"{args.resume}; to continue interrupted --all-variants runs, repeat that "
                                      "command with --skip-done)")
        return
    if args.skip_done and not args.all_variants:
        raise cfg.ConfigError("--skip-done only applies with --all-variants")


def _check_resume_flags(args, out: Path, meta: dict) -> None:
    """Options given with --resume must name the checkpointed run's own settings; a different value is an error
    (a resumed run keeps its settings, so that it ends as the uninterrupted run would have)."""
    from .. import ppo
    from ..quotients import get_variant

    def conflict(flag, given, recorded):
        raise cfg.ConfigError(f"{flag} {given} conflicts with the run being resumed in {out} ({recorded}); "
                              f"--resume continues a run with its own settings: omit {flag} or give the same value")

    if args.system is not None and args.system != meta["system"]:
        conflict("--system", args.system, f"system {meta['system']}")
    if args.variant is not None and get_variant(meta["system"], args.variant).name != meta["variant"]:
        conflict("--variant", args.variant, f"variant {meta['variant']}")
    if args.seeds is not None and args.seeds != len(meta["seeds"]):
        conflict("--seeds", args.seeds, f"{len(meta['seeds'])} seed(s) {meta['seeds']}")
    if args.first_seed is not None and args.first_seed != meta["seeds"][0]:
        conflict("--first-seed", args.first_seed, f"seeds {meta['seeds']}")
    if args.steps is not None and args.steps != meta["steps"]:
        conflict("--steps", args.steps, f"--steps {meta['steps']}, {meta['num_updates']} updates")
    if args.checkpoint_every is not None and args.checkpoint_every != meta["chunk_updates"]:
        conflict("--checkpoint-every", args.checkpoint_every, f"checkpoint every {meta['chunk_updates']} updates")
    if args.out is not None and Path(args.out).resolve() != out.resolve():
        conflict("--out", args.out, "a resumed run writes into its own directory")
    if args.config is not None:
        given = ppo.load_config(meta["system"], args.config)
        if cfg.stable_hash(ppo.replace(given, total_steps=int(meta["steps"]))) != meta.get("config_hash"):
            conflict("--config", args.config, f"its config is {out / 'config.yaml'}, which differs")


def _budget_note(c, steps: int, source: str) -> str | None:
    """One line when the env-step budget is not a whole number of updates (it is rounded: see --steps)."""
    n_up = c.num_updates(steps)
    total = n_up * c.batch_size
    if total == steps:
        return None
    how = "down" if total < steps else "up (one update is the minimum)"
    return (f"note: the budget of {steps:,} env steps per seed ({source}) is rounded {how} to {total:,}: "
            f"{n_up} update{'s' if n_up != 1 else ''} of {c.batch_size:,} steps "
            f"(num_envs {c.num_envs} x num_steps {c.num_steps})")


def _cmd_train(args) -> int:
    from .. import ppo
    from ..quotients import get_variant, variant_names
    from ..systems import make_system

    _check_flags(args)
    if args.resume:
        out = Path(args.resume)
        if not (out / "checkpoint.json").is_file():
            raise cfg.ConfigError(f"{out}: no checkpoint.json to resume from")
        meta = resume_meta(out)
        _check_resume_flags(args, out, meta)
        c = ppo.load_config(path=out / "config.yaml")
        s = train_one(meta["system"], meta["variant"], meta["seeds"], meta["steps"], out, c,
                      chunk_updates=meta["chunk_updates"], resume=True, stop_after=args.stop_after,
                      progress=not args.quiet, check_envs=args.check_envs)
        _report(s)
        return 0
    if not args.system:
        raise cfg.ConfigError("--system is required (or --resume DIR)")
    make_system(args.system)
    if args.variant is not None:
        variant = get_variant(args.system, args.variant).name  # unknown: an error, also with --all-variants
        if args.all_variants:
            raise cfg.ConfigError(f"--variant {args.variant} and --all-variants conflict: give one variant or all")
    else:
        variant = get_variant(args.system).name
    c = ppo.load_config(args.system, args.config)
    steps = args.steps if args.steps is not None else c.total_steps
    note = _budget_note(c, steps, "--steps" if args.steps is not None else "the config's total_steps")
    first = 0 if args.first_seed is None else args.first_seed
    seeds = list(range(first, first + (1 if args.seeds is None else args.seeds)))
    out = Path(args.out or f"runs/{args.system}")
    if note:
        print(note)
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
    p.add_argument("--variant", help="default: the system's full reduction (not with --all-variants)")
    p.add_argument("--all-variants", action="store_true", help="every variant, same config and seeds; draws Fig. 1")
    p.add_argument("--seeds", type=int, metavar="N", help="number of seeds trained together (vmapped), >= 1 (default 1)")
    p.add_argument("--first-seed", type=int, metavar="K", help="first seed, >= 0 (default 0): seeds k .. k + N - 1")
    p.add_argument("--steps", type=int, metavar="N",
                   help="env steps per seed, >= 1 (default: the config's total_steps); the budget is rounded to whole "
                        "updates of num_envs x num_steps env steps: down, but up to one update at least (a note says "
                        "so when it changes)")
    p.add_argument("--out", help="output directory (default runs/<system>)")
    p.add_argument("--config", help="PPO config YAML (default: the shipped configs/<system>.yaml)")
    p.add_argument("--resume", metavar="DIR",
                   help="continue the interrupted run in DIR with its recorded settings (the same result as an "
                        "uninterrupted run); --system, --variant, --seeds, --first-seed, --steps, --config, "
                        "--checkpoint-every and --out may be given only with that run's own values (another value "
                        "is an error), --all-variants, --overwrite and --skip-done not at all")
    p.add_argument("--checkpoint-every", type=int, metavar="N",
                   help="updates between checkpoints, >= 1 (default: 1/20 of the run)")
    p.add_argument("--stop-after", type=int, help=argparse_suppress())
    p.add_argument("--overwrite", action="store_true",
                   help="replace a previous run found in the output directory (default: refuse)")
    p.add_argument("--skip-done", action="store_true",
                   help="with --all-variants: reuse a variant's finished run with identical settings, "
                        "resume its interrupted one")
    p.add_argument("--check-envs", type=int, default=128,
                   help="envs of the deterministic check of the best policy after training, >= 0 (0: skip)")
    p.add_argument("--quiet", action="store_true", help="no progress bar")
    p.set_defaults(func=_cmd_train)


def argparse_suppress():
    import argparse

    return argparse.SUPPRESS
