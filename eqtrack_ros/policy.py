"""The policy file: save / load / validate a trained actor, and run it (jax or numpy).

A policy is two files with the same stem:
  <name>.npz   weights (actor.<i>.w, actor.<i>.b, actor.log_std) and the observation-normalisation
               statistics (obs_norm.mean, obs_norm.var) the actor was trained with;
               observation.normalisation in the .json says how they are applied: kind
               "running_mean_std" (clip((obs - mean) / sqrt(var + eps), ±clip); the default, and what files
               without the field mean) or "none" (the actor was trained on raw observations: no
               normalisation and no clipping; the statistics are stored but unused);
  <name>.json  what the weights mean: system, variant, profile name + hash of its values, dt,
               observation layout and size, action size and scaling, network architecture,
               training steps, seed, config, package version, git commit, evaluation summary.

One loader (`load_policy`) is used everywhere (evaluation, the tracker node, replay). It validates
everything and raises `PolicyError` naming the file and the problem. The deterministic action is
the Gaussian mean: `mean_action(obs)` (jax-traceable, vmappable, jit once) or `act_numpy(obs)`
(a numpy forward pass, tested equal to the jax one) for a per-control-step call without jax.
"""

from __future__ import annotations

import hashlib
import json
import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from .config import ConfigError
from . import __version__

FORMAT_VERSION = 1
SOURCE_POLICY_DIR = Path(__file__).resolve().parent.parent / "policies"
ACTIVATIONS = ("tanh", "relu")
OBS_EPS = 1e-8  # added to the running variance before the square root
NORMALISATIONS = ("running_mean_std", "none")  # observation.normalisation.kind
DEFAULT_OBS_CLIP = 10.0  # a running_mean_std file without a clip
RUN_DTYPE = np.float32  # the dtype the actor runs in (jax and numpy forward passes): weights are validated in it


class PolicyError(ConfigError):
    """A policy file is missing, malformed, or does not match the running system (a ValueError)."""


# --- the one shared inference function ------------------------------------------------------


def normalise_obs(xp, obs, mean, var, clip):
    """(obs - mean) / sqrt(var + eps), clipped to ±clip: identical for every variant."""
    return xp.clip((obs - mean) / xp.sqrt(var + OBS_EPS), -clip, clip)


def actor_input(xp, obs, mean, var, clip, kind: str = "running_mean_std"):
    """What the actor sees: normalise_obs for kind "running_mean_std", the raw observation for "none"
    (training with normalize_observations: false); the same choice as ppo.make_trainer's norm()."""
    if kind == "none":
        return obs
    return normalise_obs(xp, obs, mean, var, clip)


def actor_mean(xp, layers, obs, mean, var, clip, kind, activation, zero_offset: bool = False):
    """The deterministic normalised action π̃(obs): actor input, then the MLP (xp = numpy or jax.numpy).

    zero_offset (a Variant.zero_offset variant): obs is the pair (p(s), p(s0)), normalised alike (the file's
    statistics are the first half's, repeated), and π̃ = N(x[:n]) - N(x[n:]): exactly 0 on the reference."""
    return structured_actor(xp, layers, actor_input(xp, obs, mean, var, clip, kind), activation, zero_offset)


def structured_actor(xp, layers, x, activation, zero_offset: bool = False):
    """The actor on its (normalised) input x: the MLP, or for a zero-offset variant N(x[:n]) - N(x[n:])."""
    if not zero_offset:
        return mlp(xp, layers, x, activation)
    n = x.shape[-1] // 2
    return mlp(xp, layers, x[..., :n], activation) - mlp(xp, layers, x[..., n:], activation)


def policy_command(system, variant, s, layers, mean, var, clip, kind, activation):
    """The deployed command clip(lift(s, π̃(p(s)))) for weights `layers` (jax-traceable): the one forward
    pass behind Policy.controller and the seed-stacked evaluation (evaluate.stack_policies)."""
    # lazy: jax takes seconds to import; only this path needs it
    import jax.numpy as jnp

    obs = jnp.asarray(variant.observe(system, s), jnp.float32)
    return variant.command(system, s, actor_mean(jnp, layers, obs, mean, var, clip, kind, activation,
                                                 variant.zero_offset))


def mlp(xp, layers, x, activation: str = "tanh"):
    """Dense layers [(w, b), ...]; `activation` between layers, linear output. xp = numpy or jax.numpy."""
    act = xp.tanh if activation == "tanh" else (lambda z: xp.maximum(z, 0.0))
    for i, (w, b) in enumerate(layers):
        x = x @ w + b
        if i < len(layers) - 1:
            x = act(x)
    return x


# --- file format ----------------------------------------------------------------------------


def _stem(path) -> Path:
    path = Path(path)
    return path.with_suffix("") if path.suffix in (".json", ".npz") else path


def policy_arrays(actor_layers, log_std, obs_mean, obs_var) -> dict[str, np.ndarray]:
    """Flatten the actor + normalisation statistics to the npz key layout."""
    arrays = {}
    for i, (w, b) in enumerate(actor_layers):
        arrays[f"actor.{i}.w"] = np.asarray(w, dtype=np.float32)
        arrays[f"actor.{i}.b"] = np.asarray(b, dtype=np.float32)
    arrays["actor.log_std"] = np.asarray(log_std, dtype=np.float32)
    arrays["obs_norm.mean"] = np.asarray(obs_mean, dtype=np.float32)
    arrays["obs_norm.var"] = np.asarray(obs_var, dtype=np.float32)
    return arrays


def save_policy(
    path_stem,
    system,
    variant,
    actor_layers,
    log_std,
    obs_mean,
    obs_var,
    *,
    hidden: tuple[int, ...],
    activation: str = "tanh",
    obs_clip: float = DEFAULT_OBS_CLIP,
    normalisation: str = "running_mean_std",
    training: dict | None = None,
    evaluation: dict | None = None,
) -> Path:
    """Write <stem>.npz + <stem>.json for an actor trained on (system, variant); returns the .json path.

    normalisation: "running_mean_std" (the actor saw normalise_obs(obs, mean, var, obs_clip)) or "none"
    (it saw raw observations; obs_clip is not written, mean/var are stored but unused)."""
    if normalisation not in NORMALISATIONS:
        raise PolicyError(f"unknown observation normalisation {normalisation!r}; known: {list(NORMALISATIONS)}")
    if normalisation == "none":
        norm_meta = {"kind": "none"}
    else:
        norm_meta = {"kind": normalisation, "clip": float(obs_clip), "eps": OBS_EPS}
    stem = _stem(path_stem)
    stem.parent.mkdir(parents=True, exist_ok=True)
    arrays = policy_arrays(actor_layers, log_std, obs_mean, obs_var)
    meta = {
        "format_version": FORMAT_VERSION,
        "system": system.name,
        "variant": variant.name,
        "profile": {"name": system.profile.name, "hash": system.hash()},
        "dt": float(system.dt),
        "observation": {
            "size": int(variant.obs_size),
            "layout": [[n, int(k)] for n, k in variant.layout],
            "normalisation": norm_meta,
        },
        "action": {
            "size": int(system.action_dim),
            "labels": list(system.action_labels),
            "normalised": "u = lift(s, a) then clip to limits; identity lift: u = center + scale * a",
            "center": [float(v) for v in system.profile.action.center],
            "scale": [float(v) for v in system.profile.action.scale],
            "lower": [float(v) for v in system.profile.limits.lower],
            "upper": [float(v) for v in system.profile.limits.upper],
            "lift": variant.lift.__name__,
        },
        "network": {"kind": "mlp_gaussian", "hidden": [int(h) for h in hidden], "activation": activation},
        "training": training or {},
        "package_version": __version__,
        "evaluation": evaluation,
    }
    if getattr(variant, "robust", False):
        # lazy: imports jax (start-up time of this module)
        from . import robust

        system = robust.for_variant(system, variant)  # the section this variant trains with
        meta["memory"] = robust.memory_metadata(system)
        meta["robust"] = {"hash": robust.section_hash(system), "section": robust.section_dict(system)}
    with open(stem.with_suffix(".npz"), "wb") as fh:
        np.savez(fh, **arrays)
    stem.with_suffix(".json").write_text(json.dumps(meta, indent=2, sort_keys=False) + "\n")
    return stem.with_suffix(".json")


def _check_robust(path: Path, meta: dict, system, variant) -> None:
    """A robust variant's file records its memory (layout, update rule, parameters) and its robust section's hash
    (the profile's section with the variant's own changes, robust.for_variant); both must match the running
    profile's (the tracker carries the memory by that section's rule)."""
    # lazy: imports jax (start-up time of this module)
    from . import robust

    try:
        system = robust.for_variant(system, variant)  # the section this variant trains and flies with
        want_mem, want_hash = robust.memory_metadata(system), robust.section_hash(system)
    except ConfigError as exc:
        raise PolicyError(f"{path}: {exc}") from None
    got = _require(meta, path, "memory")
    if got != want_mem:
        raise PolicyError(f"{path}: memory {got!r} differs from the running profile's {want_mem!r}")
    h = _require(meta, path, "robust", "hash")
    if h != want_hash:
        raise PolicyError(f"{path}: robust section mismatch: policy trained with hash {h}, the running profile "
                          f"'{system.profile.name}' has {want_hash}")


def update_metadata(path, **fields) -> Path:
    """Add or replace top-level .json fields (e.g. evaluation=summary) without touching the weights."""
    path = _stem(path).with_suffix(".json")
    meta = _read_json(path)
    meta.update(fields)
    path.write_text(json.dumps(meta, indent=2) + "\n")
    return path


# --- loading and validation -----------------------------------------------------------------


@dataclass(frozen=True, eq=False)
class Policy:
    """A validated policy: the actor's mean as a jax-traceable and a numpy function."""

    path: Path
    system_name: str
    variant: Any  # variants.Variant
    metadata: dict
    layers: tuple[tuple[np.ndarray, np.ndarray], ...]
    log_std: np.ndarray
    obs_mean: np.ndarray
    obs_var: np.ndarray
    obs_clip: float | None  # None for normalisation "none"
    activation: str
    obs_normalisation: str = "running_mean_std"  # observation.normalisation.kind

    @property
    def obs_size(self) -> int:
        return int(self.obs_mean.shape[0])

    @property
    def digest(self) -> str:
        """sha256 (16 hex) of the weights as they run (float32 layers, log_std, normalisation): the same for two
        files that fly identically, whatever their names or zip metadata. The tracker reports it in its
        diagnostics (`policy_digest`), so that an offline replay finds the file that flew."""
        h = hashlib.sha256()
        for a in [x for wb in self.layers for x in wb] + [self.log_std, self.obs_mean, self.obs_var]:
            h.update(str(a.shape).encode())
            h.update(np.ascontiguousarray(a, dtype=RUN_DTYPE).tobytes())
        return h.hexdigest()[:16]

    @property
    def action_size(self) -> int:
        return int(self.log_std.shape[0])

    @property
    def zero_offset(self) -> bool:
        """The variant's zero-offset actor (N(p(s)) - N(p(s0)); obs is the pair): see actor_mean."""
        return self.variant.zero_offset

    def mean_action(self, obs):
        """Deterministic normalised action π̃(p(s)) (jax-traceable; obs of shape (..., obs_size))."""
        # lazy: jax takes seconds to import; only this path needs it
        import jax.numpy as jnp

        # numpy weights enter the trace as constants (no device arrays cached across traces)
        return actor_mean(jnp, self.layers, jnp.asarray(obs, jnp.float32), self.obs_mean, self.obs_var,
                          self.obs_clip, self.obs_normalisation, self.activation, self.zero_offset)

    def act_numpy(self, obs) -> np.ndarray:
        """The same forward pass in numpy (float32), for a per-step call that needs no jit."""
        obs = np.asarray(obs, dtype=np.float32)
        clip = None if self.obs_clip is None else np.float32(self.obs_clip)
        return actor_mean(np, self.layers, obs, self.obs_mean, self.obs_var, clip, self.obs_normalisation,
                          self.activation, self.zero_offset).astype(np.float32)

    def controller(self, system):
        """Controller whose command(s) = clip(lift(s, π̃(p(s)))): the deployed tracking policy."""
        # lazy: imports jax (start-up time of this module)
        from .controllers import Controller

        _check_profile(self.path, self.metadata, system)
        variant = self.variant
        robust_variant = getattr(variant, "robust", False)
        if robust_variant:
            # lazy: imports jax (start-up time of this module)
            from . import robust

            system = robust.for_variant(system, variant)  # its memory and observation follow the variant's section

        def command(s):  # numpy weights enter the trace as constants
            return policy_command(system, variant, s, self.layers, self.obs_mean, self.obs_var, self.obs_clip,
                                  self.obs_normalisation, self.activation)

        if robust_variant:
            return Controller(name=f"policy:{variant.key}", system=system, command=command,
                              memory_init=lambda s: robust.memory_init(system, variant, s),
                              memory_update=lambda s, u: robust.memory_update(system, variant, s, u),
                              digest=self.digest)
        return Controller(name=f"policy:{variant.key}", system=system, command=command, digest=self.digest)


def _read_json(path: Path) -> dict:
    if not path.is_file():
        raise PolicyError(f"{path}: policy metadata file not found")
    try:
        meta = json.loads(path.read_text())
    except (json.JSONDecodeError, UnicodeDecodeError) as exc:
        raise PolicyError(f"{path}: invalid JSON: {exc}") from None
    if not isinstance(meta, dict):
        raise PolicyError(f"{path}: expected a JSON object, got {type(meta).__name__}")
    return meta


def _require(meta: dict, path: Path, *keys):
    node = meta
    for i, k in enumerate(keys):
        if not isinstance(node, dict) or k not in node:
            raise PolicyError(f"{path}: missing field '{'.'.join(keys[: i + 1])}'")
        node = node[k]
    return node


def _check_profile(path: Path, meta: dict, system) -> None:
    name = _require(meta, path, "profile", "name")
    want = _require(meta, path, "profile", "hash")
    if system.name != meta.get("system"):
        raise PolicyError(f"{path}: policy is for system '{meta.get('system')}', the running system is '{system.name}'")
    if name != system.profile.name or want != system.hash():
        raise PolicyError(
            f"{path}: profile mismatch: policy was trained on profile '{name}' (hash {want}), "
            f"the running system has '{system.profile.name}' (hash {system.hash()})"
        )
    dt = _require(meta, path, "dt")
    if not isinstance(dt, (int, float)) or not math.isclose(float(dt), system.dt, rel_tol=1e-9):
        raise PolicyError(f"{path}: dt mismatch: policy {dt} s, running system {system.dt} s")


ACTION_RTOL, ACTION_ATOL = 1e-6, 1e-9  # float tolerance of the action section against the running profile


def _action_vector(meta: dict, path: Path, field: str, size: int) -> list[float]:
    value = _require(meta, path, "action", field)
    if (not isinstance(value, list) or len(value) != size
            or not all(isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v) for v in value)):
        raise PolicyError(f"{path}: action.{field} must be a list of {size} finite numbers, got {value!r}")
    return [float(v) for v in value]


def _check_action(meta: dict, path: Path, system, variant) -> None:
    """The action section (what save_policy writes): center, scale, lower, upper finite numeric lists of the
    action size, scale > 0, lower < upper, all equal (within float tolerance) to the running system's profile
    (the runtime uses the profile's values, so a file that disagrees is corrupt or for another profile), and
    lift the variant's lift."""
    size = system.action_dim
    got = {f: _action_vector(meta, path, f, size) for f in ("center", "scale", "lower", "upper")}
    if not all(v > 0 for v in got["scale"]):
        raise PolicyError(f"{path}: action.scale must be positive, got {got['scale']}")
    if not all(lo < hi for lo, hi in zip(got["lower"], got["upper"])):
        raise PolicyError(f"{path}: action.lower must be < action.upper, got {got['lower']} / {got['upper']}")
    want = {"center": system.profile.action.center, "scale": system.profile.action.scale,
            "lower": system.profile.limits.lower, "upper": system.profile.limits.upper}
    for f, values in got.items():
        ref = [float(v) for v in want[f]]
        if not all(math.isclose(a, b, rel_tol=ACTION_RTOL, abs_tol=ACTION_ATOL) for a, b in zip(values, ref)):
            raise PolicyError(f"{path}: action.{f} {values} differs from the running system's {ref} "
                              f"(profile '{system.profile.name}'): a corrupt file or one for another profile")
    lift = _require(meta, path, "action", "lift")
    if lift != variant.lift.__name__:
        raise PolicyError(f"{path}: action.lift is {lift!r}, variant {variant.key} uses '{variant.lift.__name__}'")


def _normalisation(meta: dict, path: Path) -> tuple[str, float | None]:
    """(kind, clip) from observation.normalisation; absent: running_mean_std with the default clip."""
    norm = meta["observation"].get("normalisation", {})
    if not isinstance(norm, dict):
        raise PolicyError(f"{path}: observation.normalisation must be an object, got {norm!r}")
    kind = norm.get("kind", "running_mean_std")
    if not isinstance(kind, str) or kind not in NORMALISATIONS:
        raise PolicyError(f"{path}: unknown observation.normalisation.kind {kind!r}; known: {list(NORMALISATIONS)}")
    if kind == "none":
        return kind, None
    clip = norm.get("clip", DEFAULT_OBS_CLIP)
    if isinstance(clip, bool) or not isinstance(clip, (int, float)) or not math.isfinite(clip) or clip <= 0:
        raise PolicyError(f"{path}: observation.normalisation.clip must be a finite positive number, got {clip!r}")
    return kind, float(clip)


def load_policy(path, system=None) -> Policy:
    """Load and validate a policy (.json, .npz or their stem). `system` defaults to the shipped profile.

    Raises PolicyError for: a missing file, unknown system/variant, a profile (or dt) that differs
    from the running system's, an observation/action/weight shape mismatch, an action section (center,
    scale, lower, upper, lift) that is malformed or differs from the running system's profile and the
    variant's lift, non-float or non-finite weights, a bad normalisation (unknown kind, clip not a finite
    positive number); anything else a
    malformed file trips is a PolicyError naming the file too.
    """
    stem = _stem(path)
    try:
        return _load_policy(stem, system)
    except PolicyError:
        raise
    except Exception as exc:  # a malformed value the checks did not anticipate: still a clean, named error
        raise PolicyError(f"{stem.with_suffix('.json')}: malformed policy: {type(exc).__name__}: {exc}") from exc


def _load_policy(stem: Path, system) -> Policy:
    # lazy: imports jax (start-up time of this module)
    from .variants import for_system, get_variant
    from .systems import make_system

    jpath, npath = stem.with_suffix(".json"), stem.with_suffix(".npz")
    meta = _read_json(jpath)
    if not npath.is_file():
        raise PolicyError(f"{npath}: policy weights file not found")
    version = meta.get("format_version")
    if version != FORMAT_VERSION:
        raise PolicyError(f"{jpath}: unsupported format_version {version!r} (expected {FORMAT_VERSION})")

    system_name = _require(meta, jpath, "system")
    variant_name = _require(meta, jpath, "variant")
    for key, value in (("system", system_name), ("variant", variant_name)):
        if not isinstance(value, str):
            raise PolicyError(f"{jpath}: '{key}' must be a string, got {value!r}")
    try:
        variant = get_variant(system_name, variant_name)
        if system is None:
            system = make_system(system_name)
    except ConfigError as exc:
        raise PolicyError(f"{jpath}: {exc}") from None
    _check_profile(jpath, meta, system)
    variant = for_system(variant, system)  # a robust variant's memory fields: the running profile's

    obs_size = _require(meta, jpath, "observation", "size")
    layout = _require(meta, jpath, "observation", "layout")
    if obs_size != variant.obs_size:
        raise PolicyError(f"{jpath}: shape mismatch: observation size {obs_size}, variant {variant.key} has {variant.obs_size}")
    if [list(x) for x in layout] != [[n, k] for n, k in variant.layout]:
        raise PolicyError(f"{jpath}: observation layout {layout} differs from variant {variant.key}'s {list(variant.layout)}")
    act_size = _require(meta, jpath, "action", "size")
    if act_size != system.action_dim:
        raise PolicyError(f"{jpath}: shape mismatch: action size {act_size}, system {system.name} has {system.action_dim}")
    _check_action(meta, jpath, system, variant)
    if getattr(variant, "robust", False):
        _check_robust(jpath, meta, system, variant)
    hidden = _require(meta, jpath, "network", "hidden")
    activation = _require(meta, jpath, "network", "activation")
    if activation not in ACTIVATIONS:
        raise PolicyError(f"{jpath}: unknown activation '{activation}'; known: {list(ACTIVATIONS)}")
    if not isinstance(hidden, list) or not all(isinstance(h, int) and h > 0 for h in hidden):
        raise PolicyError(f"{jpath}: network.hidden must be a list of positive integers, got {hidden!r}")
    obs_kind, obs_clip = _normalisation(meta, jpath)

    try:
        with np.load(npath, allow_pickle=False) as data:
            arrays = {k: np.asarray(data[k]) for k in data.files}
    except Exception as exc:  # zipfile/pickle errors: the file is not a valid npz
        raise PolicyError(f"{npath}: cannot read weights: {exc}") from None

    # a zero-offset actor's network sees one half of the pair (p(s), p(s0)) at a time
    sizes = [obs_size // 2 if variant.zero_offset else obs_size, *hidden, act_size]
    expected = {}
    for i in range(len(sizes) - 1):
        expected[f"actor.{i}.w"] = (sizes[i], sizes[i + 1])
        expected[f"actor.{i}.b"] = (sizes[i + 1],)
    expected["actor.log_std"] = (act_size,)
    expected["obs_norm.mean"] = (obs_size,)
    expected["obs_norm.var"] = (obs_size,)
    for k, shape in expected.items():
        if k not in arrays:
            raise PolicyError(f"{npath}: missing array '{k}'")
        if arrays[k].shape != shape:
            raise PolicyError(f"{npath}: shape mismatch: '{k}' has shape {arrays[k].shape}, expected {shape}")
        if not np.issubdtype(arrays[k].dtype, np.floating):
            raise PolicyError(f"{npath}: '{k}' has dtype {arrays[k].dtype}, expected a float array")
        if not np.all(np.isfinite(arrays[k])):
            raise PolicyError(f"{npath}: non-finite values in '{k}'")
        # validated in the dtype that runs: a finite float64 beyond float32's range (1e39) is inf there
        with np.errstate(over="ignore"):
            running = arrays[k].astype(RUN_DTYPE)
        if not np.all(np.isfinite(running)):
            worst = float(np.max(np.abs(arrays[k].astype(np.float64))))
            raise PolicyError(f"{npath}: '{k}' holds values beyond the range of {np.dtype(RUN_DTYPE).name}, the "
                              f"dtype the policy runs in (largest magnitude {worst:.3g} > "
                              f"{float(np.finfo(RUN_DTYPE).max):.3g}): non-finite once loaded")
        arrays[k] = running
    extra = sorted(set(arrays) - set(expected))
    if extra:
        raise PolicyError(f"{npath}: unexpected arrays {extra}")
    if np.any(arrays["obs_norm.var"] < 0):
        raise PolicyError(f"{npath}: negative variance in 'obs_norm.var'")
    if variant.zero_offset:
        n = obs_size // 2
        for k in ("obs_norm.mean", "obs_norm.var"):  # both halves normalised alike, or π̃ is not 0 on the reference
            if not np.array_equal(arrays[k][:n], arrays[k][n:]):
                raise PolicyError(f"{npath}: '{k}' differs between p(s) and p(s0): a zero-offset policy normalises "
                                  f"both halves with the same statistics")

    f32 = lambda a: np.ascontiguousarray(a, dtype=RUN_DTYPE)  # noqa: E731
    layers = tuple((f32(arrays[f"actor.{i}.w"]), f32(arrays[f"actor.{i}.b"])) for i in range(len(sizes) - 1))
    return Policy(
        path=jpath,
        system_name=system_name,
        variant=variant,
        metadata=meta,
        layers=layers,
        log_std=f32(arrays["actor.log_std"]),
        obs_mean=f32(arrays["obs_norm.mean"]),
        obs_var=f32(arrays["obs_norm.var"]),
        obs_clip=obs_clip,
        activation=activation,
        obs_normalisation=obs_kind,
    )


def _share_policy_dir() -> Path | None:
    """share/eqtrack_ros/policies of a colcon install, or None without ament_index / the package."""
    try:
        # lazy: optional, present only in a ROS/colcon install
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except Exception:
        return None
    try:
        return Path(get_package_share_directory("eqtrack_ros")) / "policies"
    except (PackageNotFoundError, LookupError, ValueError, OSError):
        return None


DEPLOYED_FILE = "deployed.json"  # policies/<system>/deployed.json: the tracker's default policy (select-default)
DEPLOYED_FORMAT = 1


@dataclass(frozen=True)
class Deployed:
    """policies/<system>/deployed.json: the shipped policy a tracker flies when no variant or file is given,
    written by `eqtrack select-default` (the best policy on a plant set; evaluation/deployment.py)."""

    system: str
    variant: str
    policy: str  # relative to the file's directory
    plant: str
    path: Path  # of deployed.json

    @property
    def policy_path(self) -> Path:
        return self.path.parent / self.policy


def read_deployed(path, system_name: str | None = None) -> Deployed:
    """Parse a deployed.json; PolicyError naming the file for anything malformed (never a silent fallback:
    a tracker must not fly another policy than the one the file names)."""
    path = Path(path)
    try:
        d = json.loads(path.read_text())
    except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
        raise PolicyError(f"{path}: cannot read the deployed-default file: {exc}") from None
    if not isinstance(d, dict) or d.get("format_version") != DEPLOYED_FORMAT:
        raise PolicyError(f"{path}: not a deployed-default file of format_version {DEPLOYED_FORMAT}")
    for key in ("system", "variant", "policy", "plant"):
        if not isinstance(d.get(key), str) or not d[key]:
            raise PolicyError(f"{path}: field '{key}' missing or not a string")
    if system_name is not None and d["system"] != system_name:
        raise PolicyError(f"{path}: names system '{d['system']}', expected '{system_name}'")
    rel = Path(d["policy"])
    if rel.is_absolute() or ".." in rel.parts or rel.suffix != ".json":
        raise PolicyError(f"{path}: 'policy' must be a .json path inside {path.parent}, got '{d['policy']}'")
    out = Deployed(d["system"], d["variant"], d["policy"], d["plant"], path)
    if not out.policy_path.is_file():
        raise PolicyError(f"{path}: the deployed policy {out.policy_path} does not exist")
    return out


def _policy_dirs() -> list[Path]:
    """Where shipped policies are looked up: the source tree first, then the colcon share directory."""
    share = _share_policy_dir()
    return [SOURCE_POLICY_DIR] + ([share] if share is not None else [])


def shipped_policy_files(system_name: str, variant: str) -> list[Path]:
    """Every shipped file of (system, variant): policies/<system>/<variant>.json, then <variant>/seed_*.json,
    in each policy directory (source tree, share)."""
    out = []
    for d in _policy_dirs():
        best = d / system_name / f"{variant}.json"
        if best.is_file():
            out.append(best)
        out += sorted((d / system_name / variant).glob("seed_*.json"))
    return out


def deployed_default(system_name: str) -> Deployed | None:
    """The system's deployed default (the first policies/<system>/deployed.json found), or None."""
    for d in _policy_dirs():
        f = d / system_name / DEPLOYED_FILE
        if f.is_file():
            return read_deployed(f, system_name)
    return None


def default_policy_path(system_name: str, variant: str | None = None) -> Path:
    """The shipped policy for (system, variant), source tree first, then the colcon share directory.

    variant None: the deployed default (policies/<system>/deployed.json, `eqtrack select-default`), or the
    full reduction's policies/<system>/<full reduction>.json when the system has none. A named variant:
    policies/<system>/<variant>.json (its best training seed). Returns the source-tree path when no
    directory has the file."""
    # lazy: imports jax (start-up time of this module)
    from .variants import full_reduction, full_reductions

    if variant is None:
        if system_name not in full_reductions():
            raise PolicyError(f"unknown system '{system_name}'; known systems: {sorted(full_reductions())}")
        deployed = deployed_default(system_name)
        if deployed is not None:
            return deployed.policy_path
        variant = full_reduction(system_name)
    rel = Path(system_name) / f"{variant}.json"
    candidates = [d / rel for d in _policy_dirs()]
    for c in candidates:
        if c.is_file():
            return c
    return candidates[0]
