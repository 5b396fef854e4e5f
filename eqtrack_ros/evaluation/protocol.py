"""Zero-shot evaluation on planned references: batched rollouts, RMS metrics (Table I), error plots.

Protocol (`evaluate`):
* references: N Lissajous references from `references.lissajous_references(system, N, seed)` (the same
  N for every controller given the seed), or N copies of one reference file;
* initial state: x_0 = system.perturb(key_i, x_d(0)) -- the profile's `initial` offsets, the same as in
  training: position N(0, s_r^2) per axis, attitude R_d exp(N(0, s_R^2 I)), twist offsets N(0, s^2);
  key_i = fold_in(PRNGKey(seed + 1), i), so every controller starts from the same states;
* closed loop for `duration` s at the control period dt: u_k = controller(s_k), s_k = (x_k, x_d(t_k), u_d(t_k), k),
  x_{k+1} = system.step(x_k, u_k); the reference is the planned one (not re-integrated). No early
  termination: a diverging run keeps its (large) errors, and `diverged` counts runs whose position error
  ever exceeded the profile's termination bound;
* errors per sample t_k (k = 0 .. T-1): |r - r_d| [cm], |V - V_d| [cm/s] with V = R v the world-frame
  velocity, rotation angle |log(R^T R_d)| [rad], |omega - omega_d| [rad/s] (body rates) -- the definitions of
  metrics.py;
* RMS per trajectory over the full horizon and over t >= 10 s ("settled"; a rollout shorter than that
  has no settled samples: its settled values are NaN here and null in the JSON);
* Table I aggregation: per training seed, the RMS over its trajectories (sqrt of the mean of the
  per-trajectory mean squares), then mean and std (population, ddof = 0) over seeds. An analytic
  controller is one "seed" (std 0).
Rollouts are one jitted program, lax.scan over time of vmap over trajectories, called once per seed, so that a
seed's numbers are the same whichever seeds are evaluated beside it.

The JSON (`summary`, `write_json`) is strict JSON: a non-finite value (a diverged rollout's NaN/inf
error, or a settled RMS without settled samples) is written as null, and `diverged` counts the rollouts
that diverged.
"""

from __future__ import annotations

import dataclasses
import json
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

import jax
import jax.numpy as jnp
import numpy as np

from .. import policy as pol, references
from .metrics import FIELDS, SETTLE_S, sample_squared_errors
from ..systems import System
from ..tracking import TrackingState
from ..config import ConfigError
from ..policy import PolicyError, SOURCE_POLICY_DIR, load_policy
from ..plants import load_plant
from .. import robust

LABELS = {
    "position_cm": "r [cm]",
    "velocity_cm_s": "v [cm/s]",
    "rotation_rad": "R [rad]",
    "angular_velocity_rad_s": "ω [rad/s]",
}


def fields_for(system: System) -> tuple[str, ...]:
    return FIELDS if system.has_attitude else FIELDS[:2]


def rms(sq, axis=-1):
    """Root of the mean of squared errors along `axis` (NaN, without a warning, where that axis is empty)."""
    sq = np.asarray(sq, np.float64)
    if sq.shape[axis] == 0:
        return np.full(tuple(np.delete(sq.shape, axis % sq.ndim)), np.nan)
    return np.sqrt(np.mean(sq, axis=axis))


def json_safe(obj):
    """`obj` with every non-finite float (NaN, ±inf; also numpy scalars) replaced by None, so that
    json.dumps(..., allow_nan=False) writes valid JSON (null) instead of the non-standard NaN."""
    if isinstance(obj, dict):
        return {k: json_safe(v) for k, v in obj.items()}
    if isinstance(obj, (list, tuple)):
        return [json_safe(v) for v in obj]
    if isinstance(obj, np.ndarray):
        return json_safe(obj.tolist())
    if isinstance(obj, (bool, np.bool_)):
        return bool(obj)
    if isinstance(obj, (int, np.integer)):
        return int(obj)
    if isinstance(obj, (float, np.floating)):
        return float(obj) if math.isfinite(obj) else None
    return obj


def finite(value) -> bool:
    """A mean/std read from a summary is a number (not None/null, not NaN or inf)."""
    return value is not None and math.isfinite(value)


TIMING_KEYS = ("compile_s", "run_s", "wall_s")  # protocol entries that are measurements of this run, not results


@dataclass
class Evaluation:
    """Squared errors sq[field] of shape (seeds, trajectories, T) on times (T,), plus what produced them."""

    system: System
    controller: str
    seeds: list
    times: np.ndarray
    sq: dict
    max_position_error_m: np.ndarray  # (seeds, trajectories)
    settle_s: float = SETTLE_S
    info: dict = field(default_factory=dict)

    @property
    def n_seeds(self) -> int:
        return len(self.seeds)

    @property
    def n_trajectories(self) -> int:
        return next(iter(self.sq.values())).shape[1]

    def _mask(self, settled: bool):
        return self.times >= self.times[0] + self.settle_s if settled else np.ones_like(self.times, bool)

    def trajectory_rms(self, settled: bool = False) -> dict:
        """{field: (seeds, trajectories)} RMS over time."""
        m = self._mask(settled)
        return {k: rms(v[..., m]) for k, v in self.sq.items()}

    def seed_rms(self, settled: bool = False) -> dict:
        """{field: (seeds,)}: RMS over each seed's trajectories (and time)."""
        m = self._mask(settled)
        return {k: rms(v[..., m].reshape(v.shape[0], v.shape[1] * int(m.sum()))) for k, v in self.sq.items()}

    def aggregate(self, settled: bool = False) -> dict:
        """Table I: {field: {mean, std}} over seeds."""
        return {k: {"mean": float(np.mean(v)), "std": float(np.std(v))} for k, v in self.seed_rms(settled).items()}

    def diverged(self) -> np.ndarray:
        """(seeds,): the rollouts whose position error ever left the profile's termination bound (a NaN error
        counts as diverged)."""
        bound = self.system.profile.termination.max_position_error
        return np.sum(~(self.max_position_error_m <= bound), axis=1)

    def best_seed(self) -> int:
        """The seed with the lowest position RMS (a non-finite one, a diverged seed, is never the best)."""
        r = self.seed_rms()["position_cm"]
        return int(np.argmin(np.where(np.isfinite(r), r, np.inf)))

    def summary(self, timings: bool = True) -> dict:
        """The documented JSON object (plus per-seed values and the protocol); non-finite values are None.
        `timings=False` leaves out the protocol's TIMING_KEYS (measurements of this run, not results), so a
        regenerated file (eqtrack report's results/*.json, the policies' `evaluation`) differs only where
        results do."""
        return json_safe({
            "system": self.system.name,
            "controller": self.controller,
            "trajectories": self.n_trajectories,
            "seeds": self.n_seeds,
            "rms": self.aggregate(False),
            "rms_settled": self.aggregate(True),
            "per_seed": {
                "seeds": [str(s) for s in self.seeds],
                "rms": {k: v.tolist() for k, v in self.seed_rms(False).items()},
                "rms_settled": {k: v.tolist() for k, v in self.seed_rms(True).items()},
            },
            "diverged": int(np.sum(self.diverged())),
            "protocol": {
                "duration_s": float(self.times[-1] - self.times[0] + self.system.dt),
                "dt_s": float(self.system.dt),
                "settle_s": self.settle_s,
                "settled_samples": int(np.sum(self._mask(True))),
                **{k: v for k, v in self.info.items() if timings or k not in TIMING_KEYS},
            },
        })


# ------------------------------------------------------------------------------------------------
# Rollouts.
# ------------------------------------------------------------------------------------------------


def scaled_offsets(system: System, scale: float) -> System:
    """The same system with every `initial.*_offset_std` multiplied by `scale` (for x_0 sampling only)."""
    if scale == 1.0:
        return system
    ini = system.profile.initial
    changes = {f.name: getattr(ini, f.name) * scale for f in dataclasses.fields(ini) if f.name.endswith("_offset_std")}
    profile = dataclasses.replace(system.profile, initial=dataclasses.replace(ini, **changes))
    return type(system)(profile)


def initial_states(system: System, x_d0, seed: int, scale: float = 1.0, jitter=None):
    """x_0 per trajectory: system.perturb around x_d(0) (offsets x `scale`), key fold_in(PRNGKey(seed + 1), i).
    jitter (epsilon, k): then epsilon * N(0, 1) added to every component of every x_0 (key k, leaf by leaf), a
    rounding-sized move that tells how many digits of a closed loop's RMS resolve (bench/metric_spread.py)."""
    n = jax.tree_util.tree_leaves(x_d0)[0].shape[0]
    keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(seed + 1), i))(jnp.arange(n))
    x0 = jax.vmap(scaled_offsets(system, scale).perturb)(keys, x_d0)
    if jitter is None:
        return x0
    epsilon, k = jitter
    leaves, tree = jax.tree_util.tree_flatten(x0)
    base = jax.random.fold_in(jax.random.PRNGKey(seed + 1), 2**32 - 1)  # no trajectory's index
    subkeys = jax.random.split(jax.random.fold_in(base, int(k)), len(leaves))
    return jax.tree_util.tree_unflatten(tree, [a + epsilon * jax.random.normal(key, a.shape, a.dtype)
                                               for a, key in zip(leaves, subkeys)])


def rollout(system: System, command, params, refs, x0, steps: int, timings: dict | None = None, memory=None,
            plant=None, plant_keys=None):
    """Closed loop of `command(params, s) -> u` for `steps` periods.

    memory: (init(s) -> m, update(s, u) -> m) for a controller with memory (a robust policy): s.memory starts
    at init(s_0) and is carried from step to step; None: stateless.
    plant: an object with init(key, x0, u0), observe(ps, x), step(ps, x, u) (plants.PlantDynamics on the plants
    branch), trajectory i's plant state started with plant_keys[i]; None: the system itself.

    params: pytree with a leading seed axis S (or None for one parameter-free controller, S = 1);
    refs: batched Reference (N); x0: batched state (N). Returns ({field: (S, N, T)}, max |r - r_d| (S, N));
    `timings` (if given) receives compile_s and run_s. `plant` (a plants.PlantDynamics, or None for the
    system itself): the controller sees plant.observe(ps, x) and the state advances by plant.step(ps, x, u),
    its state ps started by plant.init(plant_keys[i], x0_i, u_d,i(0)) (the same for every seed)."""
    dt = system.dt
    times = jnp.arange(steps, dtype=jnp.float32) * dt
    seeded = params is not None

    def program(params, refs, x0, plant_keys):
        # Planned reference at every sample, shared by all seeds: (N, T, ...).
        x_d, u_d = jax.vmap(lambda r: jax.vmap(r.sample)(times))(refs)
        x_d_t = jax.tree_util.tree_map(lambda a: jnp.swapaxes(a, 0, 1), x_d)  # (T, N, ...)
        u_d_t = jnp.swapaxes(u_d, 0, 1)

        if memory is None and plant is None:
            def one(p, x, xd, ud, k):
                s = TrackingState(x=x, x_d=xd, u_d=ud, t=k)
                u = command(p, s)
                return system.step(x, u), sample_squared_errors(system, x, xd)
        else:  # the carry is (x, memory, plant state); either may be None (an empty pytree)
            def one(p, carry, xd, ud, k):
                x, m, ps = carry
                s = TrackingState(x=x if plant is None else plant.observe(ps, x), x_d=xd, u_d=ud, t=k)
                if memory is not None:
                    m = jax.tree_util.tree_map(lambda a, b: jnp.where(k == 0, a, b), memory[0](s), m)
                    s = dataclasses.replace(s, memory=m)
                u = command(p, s)
                if memory is not None:
                    m = memory[1](s, u)
                if plant is None:
                    x_next = system.step(x, u)
                else:
                    ps, x_next = plant.step(ps, x, u)
                return (x_next, m, ps), sample_squared_errors(system, x, xd)

        per_traj = jax.vmap(one, in_axes=(None, 0, 0, 0, None))
        per_seed = jax.vmap(per_traj, in_axes=(0, 0, None, None, None))

        def body(x, inp):
            xd, ud, k = inp
            x_next, sq = per_seed(params, x, xd, ud, k)
            return x_next, sq

        S = jax.tree_util.tree_leaves(params)[0].shape[0]
        carry = x0
        if memory is not None or plant is not None:
            m0 = ps0 = None
            if memory is not None:  # a placeholder memory (replaced by init(s_0) at k = 0), same pytree
                x_d00 = jax.tree_util.tree_map(lambda a: a[0], x_d_t)
                m0 = jax.vmap(lambda x, xd, ud: memory[0](TrackingState(x=x, x_d=xd, u_d=ud, t=jnp.int32(0))))(
                    x0, x_d00, u_d_t[0])
            if plant is not None:  # the plant's own state, started at u_d(0) (plants.PlantDynamics.init)
                ps0 = jax.vmap(plant.init)(plant_keys, x0, u_d_t[0])
            carry = (x0, m0, ps0)
        xs = jax.tree_util.tree_map(lambda a: jnp.broadcast_to(a, (S,) + a.shape), carry)
        _, sq = jax.lax.scan(body, xs, (x_d_t, u_d_t, jnp.arange(steps, dtype=jnp.int32)))
        return {k: jnp.moveaxis(v, 0, -1) for k, v in sq.items()}  # (S, N, T)

    if not seeded:
        params = jnp.zeros((1,))
        inner = command
        command = lambda p, s: inner(None, s)  # noqa: E731
    t0 = time.perf_counter()
    if plant_keys is None:
        plant_keys = jnp.zeros((1,), jnp.uint32)
    # One seed per call of one executable: a seed's numbers must not depend on which other seeds are evaluated
    # beside it. Vmapped over S seeds, XLA picks other kernels for some S (Astrobee's policies: S <= 2 against
    # S >= 3), and the closed loop carries the rounding difference up to a settled RMS that differs by 3 %
    # (nominal) to 20 % (realistic) per policy. Compilation, not the run, dominates, so this costs little.
    one_seed = jax.tree_util.tree_map(lambda a: a[:1], params)
    compiled = jax.jit(program).lower(one_seed, refs, x0, plant_keys).compile()
    t1 = time.perf_counter()
    S = jax.tree_util.tree_leaves(params)[0].shape[0]
    parts = [jax.block_until_ready(compiled(jax.tree_util.tree_map(lambda a, i=i: a[i:i + 1], params),
                                            refs, x0, plant_keys)) for i in range(S)]
    t2 = time.perf_counter()
    if timings is not None:
        timings.update(compile_s=t1 - t0, run_s=t2 - t1)
    sq = {k: np.concatenate([np.asarray(p[k]) for p in parts]) for k in parts[0]}
    return sq, np.sqrt(np.max(sq["position_cm"], axis=-1)) / 100.0


def make_references(system: System, n: int, seed: int, duration: float, reference_file=None):
    """(batched Reference of N, duration actually used, description)."""
    if reference_file is not None:
        ref = references.load_reference_csv(system, reference_file)
        duration = min(duration, float(ref.duration))
        return references.stack([ref] * n), duration, {"reference": f"file:{Path(reference_file).name}"}
    refs = references.lissajous_references(system, n, seed=seed, duration=duration)
    return refs, duration, {"reference": "lissajous", "reference_seed": seed}


PROTOCOL_NAMES = ("the number of references", "the duration", "the initial-offset scale")


def check_protocol(dt: float, n, duration, initial_scale=1.0, names=PROTOCOL_NAMES) -> None:
    """Raise ConfigError (a ValueError) for a protocol that cannot be rolled out at control period dt: n < 1
    references, a duration that is not finite or shorter than one control period, an initial-offset scale
    that is not finite and >= 0. `names` words the three in the message (the CLI passes its flags)."""
    if isinstance(n, bool) or not isinstance(n, (int, np.integer)) or n < 1:
        raise ConfigError(f"{names[0]} must be an integer >= 1, got {n!r}")
    if not math.isfinite(duration) or duration < dt:
        raise ConfigError(f"{names[1]} must be finite and at least one control period ({dt:g} s), got {duration:g} s")
    if not math.isfinite(initial_scale) or initial_scale < 0:
        raise ConfigError(f"{names[2]} must be finite and >= 0, got {initial_scale:g}")


def run(system: System, name: str, command, params, seeds, n: int = 20, duration: float = 100.0, seed: int = 0,
        reference_file=None, initial_scale: float = 1.0, memory=None, plant=None, jitter=None) -> Evaluation:
    """Evaluate `command(params, s)` (params stacked over `seeds`, or None) on N references
    (check_protocol's errors first, before anything is computed). `plant`: a plant set name, file or
    plants.PlantModel (None: the system itself; a nominal model is run as the system itself, bit-identical);
    trajectory i's plant draws use fold_in(PRNGKey(model.seed), i). `jitter`: initial_states'."""
    check_protocol(system.dt, n, duration, initial_scale)
    plant_label = None
    if plant is not None:

        plant_label = plant if isinstance(plant, str) else getattr(plant, "description", "") or "model"
        plant = load_plant(plant, system)
        plant = None if plant.is_nominal else plant
    refs, duration, info = make_references(system, n, seed, duration, reference_file)
    if duration < system.dt:
        raise ConfigError(f"{reference_file}: the reference lasts {duration:g} s, less than one control period "
                          f"({system.dt:g} s)")
    x_d0, _ = jax.vmap(lambda r: r.sample(0.0))(refs)
    x0 = initial_states(system, x_d0, seed, initial_scale, jitter)
    info["initial_scale"] = initial_scale
    if jitter is not None:
        info["initial_jitter"] = [float(jitter[0]), int(jitter[1])]
    steps = int(round(duration / system.dt))
    timings = {}
    dyn = keys = None
    if plant is not None:  # trajectory i's plant draws use fold_in(PRNGKey(plant.seed), i)
        dyn = plant.build(system)
        keys = jax.vmap(lambda i: jax.random.fold_in(jax.random.PRNGKey(plant.seed), i))(jnp.arange(n))
    sq, max_err = rollout(system, command, params, refs, x0, steps, timings, memory=memory, plant=dyn,
                          plant_keys=keys)
    info = {**info, "initial_state": "system.perturb (profile.initial offsets)", **timings}
    if plant_label is not None:
        info["plant"] = str(plant_label)
    times = np.arange(steps) * system.dt
    return Evaluation(system, name, list(seeds), times, sq, max_err, info=info)


def evaluate_controller(controller, n: int = 20, duration: float = 100.0, seed: int = 0,
                        reference_file=None, initial_scale: float = 1.0, plant=None, jitter=None) -> Evaluation:
    """An analytic (or any parameter-free) Controller as one 'seed'."""
    memory = None if controller.memory_init is None else (controller.memory_init, controller.memory_update)
    return run(controller.system, controller.name, lambda _p, s: controller(s), None, ["-"], n, duration, seed,
               reference_file, initial_scale, memory=memory, plant=plant, jitter=jitter)


# ------------------------------------------------------------------------------------------------
# Policies over seeds (weights stacked, one vmapped forward pass: policy.py's own functions).
# ------------------------------------------------------------------------------------------------


def stack_policies(policies):
    """Stack same-architecture policies' weights along a seed axis -> (params, command(params, s))."""
    first = policies[0]
    for p in policies[1:]:
        same = (p.variant.key == first.variant.key and p.activation == first.activation
                and p.obs_clip == first.obs_clip and p.obs_normalisation == first.obs_normalisation
                and [w.shape for w, _ in p.layers] == [w.shape for w, _ in first.layers])
        if not same:
            raise pol.PolicyError(f"{p.path}: differs from {first.path} in variant or architecture; cannot stack seeds")
    params = {
        "layers": [(jnp.stack([p.layers[i][0] for p in policies]), jnp.stack([p.layers[i][1] for p in policies]))
                   for i in range(len(first.layers))],
        "mean": jnp.stack([p.obs_mean for p in policies]),
        "var": jnp.stack([p.obs_var for p in policies]),
    }
    variant, clip, act, kind = first.variant, first.obs_clip, first.activation, first.obs_normalisation

    def command_for(system):
        def command(prm, s):
            return pol.policy_command(system, variant, s, prm["layers"], prm["mean"], prm["var"], clip, kind, act)

        return command

    return params, command_for


def seed_policy_paths(directory) -> list[Path]:
    """The per-seed policies of a training run: DIR/seed_<k>.json (as `eqtrack train` writes), sorted by k;
    without any, every other DIR/*.json with an .npz beside it (checkpoints excluded)."""
    d = Path(directory)
    if not d.is_dir():
        raise PolicyError(f"{d}: seeds directory not found")
    seeds = [p for p in d.glob("seed_*.json") if p.with_suffix(".npz").is_file()]
    if seeds:
        return sorted(seeds, key=lambda p: (len(p.stem), p.stem))
    other = sorted(p for p in d.glob("*.json") if p.with_suffix(".npz").is_file() and not p.stem.startswith("checkpoint"))
    if not other:
        raise PolicyError(f"{d}: no policy files (seed_<k>.json + .npz) found")
    return other


def display_path(path) -> str:
    """A path relative to the repository when inside it (results should not name a home directory)."""
    try:
        return Path(path).resolve().relative_to(SOURCE_POLICY_DIR.parent).as_posix()
    except ValueError:
        return str(path)


def shipped_seed_dir(system_name: str, variant: str, runs=None) -> Path | None:
    """A directory with the per-seed policies of (system, variant): RUNS/<system>/<variant>/ (when given),
    else policies/<system>/<variant>/ when the training seeds are shipped; None when neither has seeds."""
    cands = ([Path(runs) / system_name / variant] if runs else []) + [SOURCE_POLICY_DIR / system_name / variant]
    return next((d for d in cands if d.is_dir() and any(d.glob("seed_*.json"))), None)


def evaluate_policies(system: System, paths, n: int = 20, duration: float = 100.0, seed: int = 0,
                      reference_file=None, variant: str | None = None, initial_scale: float = 1.0,
                      plant=None, jitter=None) -> Evaluation:
    """Policies (one per training seed) of one variant, each through the same compiled rollout."""
    policies = [load_policy(p, system) for p in paths]
    if not policies:
        raise PolicyError("no policy files to evaluate")
    if variant is not None:
        for p in policies:
            if p.variant.name != variant:
                raise PolicyError(f"{p.path}: policy is for variant '{p.variant.name}', asked for '{variant}'")
    params, command_for = stack_policies(policies)
    labels = [p.metadata.get("training", {}).get("seed", p.path.stem) for p in policies]
    v = policies[0].variant
    memory = None
    if v.robust:
        system = robust.for_variant(system, v)  # the section the variant flies with (its memory, observation)
        memory = (lambda s: robust.memory_init(system, v, s), lambda s, u: robust.memory_update(system, v, s, u))
    ev = run(system, f"policy:{v.key}", command_for(system), params, labels, n, duration, seed,
             reference_file, initial_scale, memory=memory, plant=plant, jitter=jitter)
    ev.info["policies"] = [display_path(p.path) for p in policies]
    return ev


# ------------------------------------------------------------------------------------------------
# Plots (the paper's Fig. 1 evaluation panels: best seed, mean ± std over trajectories).
# ------------------------------------------------------------------------------------------------


def plot_errors(ev: Evaluation, path, title: str | None = None) -> Path:
    """Error vs time for the best seed: mean ± std over trajectories (log axis, band's lower edge clipped at
    mean / 10); translational solid, rotational dashed."""
    # lazy: matplotlib is slow to import; only plotting needs it
    import matplotlib

    matplotlib.use("Agg")
    # lazy: matplotlib is slow to import; only plotting needs it
    import matplotlib.pyplot as plt

    s = ev.best_seed()
    rigid = "rotation_rad" in ev.sq
    fig, axes = plt.subplots(1, 2 if rigid else 1, figsize=(7.0 if rigid else 3.6, 2.4), dpi=80, squeeze=False)
    groups = [("position_cm", "velocity_cm_s")] + ([("rotation_rad", "angular_velocity_rad_s")] if rigid else [])
    for ax, group in zip(axes[0], groups):
        for k, style in zip(group, ("-", "-")):
            e = np.sqrt(ev.sq[k][s])  # (N, T)
            with np.errstate(invalid="ignore", over="ignore"):  # a diverged rollout (inf) leaves a gap, no warning
                mu, sd = e.mean(0), e.std(0)
            ls = "--" if k in ("rotation_rad", "angular_velocity_rad_s") else style
            (line,) = ax.plot(ev.times, mu, ls, lw=1.0, label=LABELS[k])
            # ± 1 std band; on the log axis its lower edge is clipped at mean / 10
            ax.fill_between(ev.times, np.maximum(mu - sd, 0.1 * mu), mu + sd, color=line.get_color(), alpha=0.2, lw=0)
        ax.set_xlabel("t [s]")
        ax.set_yscale("log")
        ax.legend(fontsize=7, loc="upper right")
        ax.grid(alpha=0.3)
    fig.suptitle(title or f"{ev.system.name} / {ev.controller}", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def write_json(ev: Evaluation, path, timings: bool = True) -> dict:
    """ev.summary(timings) as strict JSON at `path` (parents created)."""
    out = ev.summary(timings)
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    path.write_text(json.dumps(out, indent=2, allow_nan=False) + "\n")
    return out


def format_row(agg: dict, fields) -> str:
    """'mean±std' cells in Table I's precision (cm: 1 decimal; rad: 2 decimals)."""
    cells = []
    for k in FIELDS:
        if k not in fields or k not in agg:
            cells.append("-")
            continue
        m, s = agg[k]["mean"], agg[k]["std"]
        d = 1 if k in ("position_cm", "velocity_cm_s") else 2
        cells.append("nan" if not finite(m) else f"{m:.{d}f} ± {s:.{d}f}")
    return " | ".join(cells)
