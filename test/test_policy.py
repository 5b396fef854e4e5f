"""The policy file: round trip, one forward pass in jax and numpy, and every malformed file rejected."""

from __future__ import annotations

import dataclasses
import json
import shutil

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqtrack_ros import policy as pol
from eqtrack_ros.policy import PolicyError, default_policy_path, load_policy, save_policy
from eqtrack_ros.variants import all_variants, full_reductions, get_variant, robust_variants
from eqtrack_ros.systems import make_system
from eqtrack_ros.systems.particle import Particle
from eqtrack_ros.tracking import TrackingEnv

HIDDEN = (16, 16)


def random_actor(obs_size, act_size, seed=0, hidden=HIDDEN):
    rng = np.random.default_rng(seed)
    sizes = [obs_size, *hidden, act_size]
    layers = [(rng.normal(size=(a, b)) / np.sqrt(a), 0.1 * rng.normal(size=b)) for a, b in zip(sizes[:-1], sizes[1:])]
    return layers, -0.5 * np.ones(act_size), rng.normal(size=obs_size), rng.uniform(0.5, 2.0, size=obs_size)


def write(tmp_path, system_name="particle", variant_name="tr3xr3", name="p", **kw):
    system = make_system(system_name)
    variant = get_variant(system_name, variant_name)
    layers, log_std, mean, var = random_actor(variant.obs_size, system.action_dim)
    path = save_policy(tmp_path / name, system, variant, layers, log_std, mean, var, hidden=HIDDEN,
                       training={"env_steps": 123, "seed": 7}, **kw)
    return path, (layers, log_std, mean, var)


def test_round_trip(tmp_path):
    path, (layers, log_std, mean, var) = write(tmp_path)
    assert path.suffix == ".json" and path.with_suffix(".npz").is_file()
    p = load_policy(path)
    assert p.system_name == "particle" and p.variant.key == "particle/tr3xr3"
    for (w, b), (w2, b2) in zip(layers, p.layers):
        np.testing.assert_array_equal(np.float32(w), w2)
        np.testing.assert_array_equal(np.float32(b), b2)
    np.testing.assert_array_equal(np.float32(mean), p.obs_mean)
    np.testing.assert_array_equal(np.float32(var), p.obs_var)
    meta = p.metadata
    assert meta["profile"]["hash"] == make_system("particle").hash()
    assert meta["observation"]["size"] == 6 and meta["action"]["size"] == 3
    assert meta["network"]["hidden"] == list(HIDDEN) and meta["training"]["seed"] == 7
    # the stem and the .npz name load the same policy
    for alias in (path.with_suffix(""), path.with_suffix(".npz")):
        np.testing.assert_array_equal(load_policy(alias).layers[0][0], p.layers[0][0])


@pytest.mark.parametrize("key", ["particle/baseline", "astrobee/se3", "quadrotor/se2xr"])
def test_numpy_forward_equals_jax(tmp_path, key):
    s, v = key.split("/")
    p = load_policy(write(tmp_path, s, v)[0])
    obs = np.random.default_rng(1).normal(scale=3.0, size=(257, p.obs_size)).astype(np.float32)
    a_np = p.act_numpy(obs)
    a_jax = np.asarray(jax.jit(jax.vmap(p.mean_action))(obs))
    assert a_np.shape == (257, p.action_size)
    np.testing.assert_allclose(a_np, a_jax, rtol=1e-5, atol=1e-5)
    # single observation as well (the node's per-step call)
    np.testing.assert_allclose(p.act_numpy(obs[0]), np.asarray(p.mean_action(obs[0])), rtol=1e-5, atol=1e-5)


@pytest.mark.parametrize("key", ["particle/tr3xr3", "quadrotor/se2xr"])
def test_controller_is_clip_lift_mean(tmp_path, key):
    s, v = key.split("/")
    system = make_system(s)
    p = load_policy(write(tmp_path, s, v)[0], system)
    env = TrackingEnv(system, p.variant)
    _, state = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(3), 32))
    ctrl = p.controller(system)
    u = jax.jit(jax.vmap(ctrl.command))(state)
    obs = np.asarray(jax.vmap(env.observe)(state))
    expected = jax.vmap(env.command)(state, jnp.asarray(p.act_numpy(obs)))
    np.testing.assert_allclose(np.asarray(u), np.asarray(expected), rtol=1e-5, atol=1e-5)
    assert np.all(np.asarray(u) <= np.asarray(system.u_upper) + 1e-6)
    assert np.all(np.asarray(u) >= np.asarray(system.u_lower) - 1e-6)
    assert ctrl.name == f"policy:{key}"


def _edit_json(path, fn):
    meta = json.loads(path.read_text())
    fn(meta)
    path.write_text(json.dumps(meta))


def _edit_npz(path, fn):
    npz = path.with_suffix(".npz")
    with np.load(npz) as d:
        arrays = {k: d[k] for k in d.files}
    fn(arrays)
    with open(npz, "wb") as fh:
        np.savez(fh, **arrays)


def _set(keys, value):
    def fn(meta):
        node = meta
        for k in keys[:-1]:
            node = node[k]
        node[keys[-1]] = value

    return fn


def _nan_weight(arrays):
    arrays["actor.1.w"][0, 0] = np.nan


def _inf_norm(arrays):
    arrays["obs_norm.mean"][2] = np.inf


def _wrong_shape(arrays):
    arrays["actor.0.w"] = arrays["actor.0.w"][:, :-1]


def _missing_array(arrays):
    del arrays["actor.log_std"]


def _string_array(arrays):
    arrays["obs_norm.var"] = np.array(["1.0"] * arrays["obs_norm.var"].shape[0])


def _int_array(arrays):
    arrays["actor.0.b"] = np.zeros(arrays["actor.0.b"].shape, np.int64)


_CLIP = ["observation", "normalisation", "clip"]


MALFORMED = {
    "missing json": (lambda p: p.unlink(), "metadata file not found"),
    "missing npz": (lambda p: p.with_suffix(".npz").unlink(), "weights file not found"),
    "invalid json": (lambda p: p.write_text("{not json"), "invalid JSON"),
    "unknown system": (lambda p: _edit_json(p, _set(["system"], "blimp")), "unknown system 'blimp'"),
    "unknown variant": (lambda p: _edit_json(p, _set(["variant"], "so3")), "unknown variant 'so3'"),
    "profile hash": (lambda p: _edit_json(p, _set(["profile", "hash"], "0123456789abcdef")), "profile mismatch"),
    "profile name": (lambda p: _edit_json(p, _set(["profile", "name"], "other")), "profile mismatch"),
    "dt": (lambda p: _edit_json(p, _set(["dt"], 0.01)), "dt mismatch"),
    "obs size": (lambda p: _edit_json(p, _set(["observation", "size"], 9)), "shape mismatch: observation size 9"),
    "layout": (lambda p: _edit_json(p, _set(["observation", "layout"], [["r", 3], ["v", 3]])), "observation layout"),
    "action size": (lambda p: _edit_json(p, _set(["action", "size"], 4)), "shape mismatch: action size 4"),
    "hidden": (lambda p: _edit_json(p, _set(["network", "hidden"], [16, 32])), "shape mismatch: 'actor.1.w'"),
    "activation": (lambda p: _edit_json(p, _set(["network", "activation"], "gelu")), "unknown activation"),
    "format version": (lambda p: _edit_json(p, _set(["format_version"], 99)), "unsupported format_version"),
    "missing field": (lambda p: _edit_json(p, lambda m: m.pop("profile")), "missing field 'profile"),
    "weight shape": (lambda p: _edit_npz(p, _wrong_shape), "shape mismatch: 'actor.0.w'"),
    "missing array": (lambda p: _edit_npz(p, _missing_array), "missing array 'actor.log_std'"),
    "nan weight": (lambda p: _edit_npz(p, _nan_weight), "non-finite values in 'actor.1.w'"),
    "inf normalisation": (lambda p: _edit_npz(p, _inf_norm), "non-finite values in 'obs_norm.mean'"),
    "corrupt npz": (lambda p: p.with_suffix(".npz").write_bytes(b"garbage"), "cannot read weights"),
    "normalisation not an object": (lambda p: _edit_json(p, _set(["observation", "normalisation"], "running")),
                                    "observation.normalisation must be an object"),
    "normalisation kind": (lambda p: _edit_json(p, _set(["observation", "normalisation", "kind"], "whiten")),
                           "unknown observation.normalisation.kind 'whiten'"),
    "nan clip": (lambda p: _edit_json(p, _set(_CLIP, float("nan"))), "clip must be a finite positive number, got nan"),
    "inf clip": (lambda p: _edit_json(p, _set(_CLIP, float("inf"))), "clip must be a finite positive number"),
    "negative clip": (lambda p: _edit_json(p, _set(_CLIP, -1.0)), "clip must be a finite positive number, got -1.0"),
    "zero clip": (lambda p: _edit_json(p, _set(_CLIP, 0)), "clip must be a finite positive number, got 0"),
    "string clip": (lambda p: _edit_json(p, _set(_CLIP, "10")), "clip must be a finite positive number, got '10'"),
    "bool clip": (lambda p: _edit_json(p, _set(_CLIP, True)), "clip must be a finite positive number, got True"),
    "string dtype array": (lambda p: _edit_npz(p, _string_array), "'obs_norm.var' has dtype <U3, expected a float"),
    "integer dtype array": (lambda p: _edit_npz(p, _int_array), "'actor.0.b' has dtype int64, expected a float"),
    "non-string system": (lambda p: _edit_json(p, _set(["system"], ["particle"])), "'system' must be a string"),
    "non-string variant": (lambda p: _edit_json(p, _set(["variant"], {"name": "tr3xr3"})), "'variant' must be a string"),
    # anything else malformed (here: a layout that is not a list of pairs) is still a PolicyError naming the file
    "layout not a list": (lambda p: _edit_json(p, _set(["observation", "layout"], 6)), "malformed policy: TypeError"),
}


@pytest.mark.parametrize("case", sorted(MALFORMED))
def test_malformed_policy_rejected(tmp_path, case):
    path, _ = write(tmp_path)
    load_policy(path)  # valid before the damage
    damage, message = MALFORMED[case]
    damage(path)
    with pytest.raises(PolicyError, match=message) as exc:
        load_policy(path)
    assert str(tmp_path / "p") in str(exc.value)  # names the file
    assert isinstance(exc.value, ValueError)


def test_old_file_without_normalisation_field_loads(tmp_path):
    """Files written before observation.normalisation existed (or without its clip) mean running_mean_std, clip 10."""
    path, _ = write(tmp_path)
    _edit_json(path, lambda m: m["observation"].pop("normalisation"))
    p = load_policy(path)
    assert p.obs_normalisation == "running_mean_std" and p.obs_clip == 10.0
    _edit_json(path, _set(["observation", "normalisation"], {"kind": "running_mean_std"}))
    assert load_policy(path).obs_clip == 10.0
    _edit_json(path, _set(["observation", "normalisation"], {"kind": "running_mean_std", "clip": 5, "eps": 1e-8}))
    assert load_policy(path).obs_clip == 5.0


def test_normalisation_none_feeds_raw_observations(tmp_path):
    """kind "none": the actor sees the raw observation, neither normalised nor clipped (jax and numpy alike)."""
    path, (layers, _, mean, var) = write(tmp_path, normalisation="none")
    meta = json.loads(path.read_text())
    assert meta["observation"]["normalisation"] == {"kind": "none"}
    p = load_policy(path)
    assert p.obs_normalisation == "none" and p.obs_clip is None
    obs = np.random.default_rng(2).normal(scale=50.0, size=(64, p.obs_size)).astype(np.float32)  # >> any clip
    want = pol.mlp(np, [(np.float32(w), np.float32(b)) for w, b in layers], obs)
    np.testing.assert_allclose(p.act_numpy(obs), want, rtol=1e-5, atol=1e-5)
    np.testing.assert_allclose(np.asarray(jax.jit(jax.vmap(p.mean_action))(obs)), want, rtol=1e-5, atol=1e-4)
    normalised = pol.mlp(np, p.layers, pol.normalise_obs(np, obs, p.obs_mean, p.obs_var, np.float32(10.0)))
    assert not np.allclose(normalised, want, atol=1e-3)  # the two kinds really differ on these inputs
    with pytest.raises(PolicyError, match="unknown observation normalisation"):
        write(tmp_path, name="q", normalisation="whiten")


def test_profile_mismatch_with_running_system(tmp_path):
    path, _ = write(tmp_path)
    system = make_system("particle")
    changed = Particle(dataclasses.replace(system.profile, costs=dataclasses.replace(system.profile.costs, c_u=0.5)))
    with pytest.raises(PolicyError, match="profile mismatch"):
        load_policy(path, changed)
    p = load_policy(path, system)
    with pytest.raises(PolicyError, match="profile mismatch"):
        p.controller(changed)
    with pytest.raises(PolicyError, match="running system is 'astrobee'"):
        load_policy(path, make_system("astrobee"))


def test_default_policy_path(tmp_path, monkeypatch):
    assert default_policy_path("astrobee", "se3") == pol.SOURCE_POLICY_DIR / "astrobee" / "se3.json"
    assert default_policy_path("astrobee") == pol.deployed_default("astrobee").policy_path  # deployed.json
    assert default_policy_path("particle", "r3").name == "r3.json"
    with pytest.raises(PolicyError, match="unknown system"):
        default_policy_path("blimp")
    # without the source-tree file, the colcon share directory is searched
    share = tmp_path / "share" / "policies"
    (share / "particle").mkdir(parents=True)
    (share / "particle" / "nonexistent_variant.json").write_text("{}")
    monkeypatch.setattr(pol, "_share_policy_dir", lambda: share)
    assert default_policy_path("particle", "nonexistent_variant") == share / "particle" / "nonexistent_variant.json"
    # and with neither (no ament_index), the source-tree path comes back for a clean "not found"
    monkeypatch.setattr(pol, "_share_policy_dir", lambda: None)
    missing = default_policy_path("particle", "nonexistent_variant")
    assert missing == pol.SOURCE_POLICY_DIR / "particle" / "nonexistent_variant.json"
    with pytest.raises(PolicyError, match="not found"):
        load_policy(missing)


def test_share_dir_without_ament_index_is_none(monkeypatch):
    import builtins

    real_import = builtins.__import__

    def fake_import(name, *a, **kw):
        if name.startswith("ament_index_python"):
            raise ImportError(name)
        return real_import(name, *a, **kw)

    monkeypatch.setattr(builtins, "__import__", fake_import)
    assert pol._share_policy_dir() is None


@pytest.mark.parametrize("variant", all_variants(), ids=lambda v: v.key)
def test_shipped_policy_loads_and_validates(variant):
    path = pol.SOURCE_POLICY_DIR / variant.system / f"{variant.name}.json"
    assert path.is_file(), f"shipped policy missing: {path}"
    system = make_system(variant.system)
    p = load_policy(path, system)
    assert p.variant is variant
    assert p.metadata["training"]["env_steps"] > 0
    env = TrackingEnv(system, variant)
    obs, _ = jax.vmap(env.reset)(jax.random.split(jax.random.PRNGKey(0), 16))
    a = p.act_numpy(np.asarray(obs))
    assert a.shape == (16, system.action_dim) and np.all(np.isfinite(a))
    # its learning curve ships next to it
    assert (path.parent / f"{variant.name}_curves.csv").is_file()


def test_shipped_full_reduction_files_exist_and_the_default_is_the_deployed_one():
    """Every system ships its full reduction's best-seed file; the default (no variant) is the deployed one
    (policies/<system>/deployed.json: test_deployment.py), else that file."""
    from eqtrack_ros.policy import deployed_default

    for system, variant in full_reductions().items():
        path = default_policy_path(system, variant)
        assert path.name == f"{variant}.json" and path.is_file()
        deployed = deployed_default(system)
        assert default_policy_path(system) == (path if deployed is None else deployed.policy_path)


def test_a_colcon_install_finds_the_deployed_default_in_its_share_directory(tmp_path, monkeypatch):
    """Without a source tree, policies/<system>/deployed.json of the share directory names the default."""
    share = tmp_path / "share" / "policies"
    shutil.copytree(pol.SOURCE_POLICY_DIR / "particle", share / "particle")
    monkeypatch.setattr(pol, "SOURCE_POLICY_DIR", tmp_path / "no-source-tree")
    monkeypatch.setattr(pol, "_share_policy_dir", lambda: share)
    deployed = pol.deployed_default("particle")
    assert deployed.path == share / "particle" / "deployed.json"
    assert default_policy_path("particle") == share / "particle" / deployed.policy


def test_copied_policy_still_loads(tmp_path):
    """A policy is self-contained: both files moved elsewhere still load."""
    path, _ = write(tmp_path / "a")
    dst = tmp_path / "b"
    dst.mkdir()
    shutil.copy(path, dst / "q.json")
    shutil.copy(path.with_suffix(".npz"), dst / "q.npz")
    assert load_policy(dst / "q.json").variant.key == "particle/tr3xr3"


_SHIPPED_ROBUST = [v for v in robust_variants() if (pol.SOURCE_POLICY_DIR / v.system / v.name).is_dir()]


@pytest.mark.parametrize("variant", all_variants() + _SHIPPED_ROBUST, ids=lambda v: v.key)
def test_shipped_seeds_load_and_include_the_default(variant):
    """Every training seed ships in policies/<system>/<variant>/seed_<k>.json (Table I's mean ± std over
    seeds; issue 15's 10 for a robust variant); each loads for its variant against the shipped profile (a robust
    variant's section with its own changes, robust.for_variant: a changed section makes old files refuse to
    load), the seeds differ, and the tracker's default is one of them."""
    d = pol.SOURCE_POLICY_DIR / variant.system / variant.name
    paths = sorted(d.glob("seed_*.json"))
    assert len(paths) >= 2, f"fewer than 2 seeds shipped in {d}"
    if variant.robust:
        assert len(paths) == 10, f"{d}: {len(paths)} seeds shipped, issue 15 asks for 10"
    system = make_system(variant.system)
    seeds = []
    for path in paths:
        p = load_policy(path, system)
        # a robust variant's layout follows the profile's section (variants.for_system): the same variant by key
        assert p.variant is variant or (variant.robust and p.variant.key == variant.key)
        assert path.stem == f"seed_{p.metadata['training']['seed']}"
        seeds.append(p.metadata["training"]["seed"])
    assert len(set(seeds)) == len(seeds)
    default = (d.parent / f"{variant.name}.npz").read_bytes()
    assert any(path.with_suffix(".npz").read_bytes() == default for path in paths)


def test_some_robust_variants_ship_for_every_system():
    assert {v.system for v in _SHIPPED_ROBUST} == {"particle", "astrobee", "quadrotor"}


_ACTION_DAMAGE = {
    "lift name": (["action", "lift"], "nope", "action.lift is 'nope', variant particle/tr3xr3 uses 'lift_add_reference'"),
    "other variant's lift": (["action", "lift"], "lift_identity", "action.lift is 'lift_identity'"),
    "string scale": (["action", "scale"], "abc", "action.scale must be a list of 3 finite numbers, got 'abc'"),
    "string in scale": (["action", "scale"], [1.0, "1", 1.0], "action.scale must be a list of 3 finite numbers"),
    "bool in center": (["action", "center"], [0.0, False, 0.0], "action.center must be a list of 3 finite numbers"),
    "short scale": (["action", "scale"], [1.0, 1.0], "action.scale must be a list of 3 finite numbers"),
    "nan lower": (["action", "lower"], [-1.0, float("nan"), -1.0], "action.lower must be a list of 3 finite numbers"),
    "zero scale": (["action", "scale"], [0, 0, 0], "action.scale must be positive, got [0.0, 0.0, 0.0]"),
    "negative scale": (["action", "scale"], [1.0, -1.0, 1.0], "action.scale must be positive"),
    "lower above upper": (["action", "lower"], [2.0, -1.0, -1.0], "action.lower must be < action.upper"),
    "scale differs": (["action", "scale"], [2.0, 1.0, 1.0], "action.scale [2.0, 1.0, 1.0] differs from the running"),
    "center differs": (["action", "center"], [0.0, 0.0, 0.5], "action.center [0.0, 0.0, 0.5] differs"),
    "upper differs": (["action", "upper"], [1.0, 1.0, 3.0], "action.upper [1.0, 1.0, 3.0] differs"),
}


@pytest.mark.parametrize("case", sorted(_ACTION_DAMAGE) + ["missing lift", "missing scale"])
def test_action_section_validated(tmp_path, case):
    """The action section is checked (what save_policy writes: the running profile's center, scale, limits and
    the variant's lift); a file that disagrees is refused, naming the file and the field."""
    import re

    path, _ = write(tmp_path)
    if case.startswith("missing"):
        field = case.split()[1]
        _edit_json(path, lambda m: m["action"].pop(field))
        message = f"missing field 'action.{field}'"
    else:
        keys, value, message = _ACTION_DAMAGE[case]
        _edit_json(path, _set(keys, value))
    with pytest.raises(PolicyError, match=re.escape(message)) as exc:
        load_policy(path)
    assert str(path) in str(exc.value)


def test_action_section_within_float_tolerance_loads(tmp_path):
    path, _ = write(tmp_path, "quadrotor", "se2xr")
    _edit_json(path, lambda m: m["action"].update(center=[v * (1 + 1e-9) for v in m["action"]["center"]]))
    load_policy(path)
