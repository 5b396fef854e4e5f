"""Robust symmetric training (issue 15 §3): per-episode plant randomisation, a world-frame disturbance carried
in the state, policy memory, and the widened training envelope — all from the profile's `robust` section.

The section (typed, unknown keys rejected; docs/robust_training.md):

    robust:
      randomisation:              # per-episode plant parameters, names and meaning as plants.PlantModel
        mass_scale: [lo, hi]              # m = s_m m_0, s_m ~ U(lo, hi)
        inertia_scale: [lo, hi]           # J = diag(s) J_0, each s_i ~ U(lo, hi) independently (rigid bodies)
        actuator_gain: [lo, hi]           # actuator i produces k_i y_i, each k_i ~ U(lo, hi)
        actuator_time_constant: [lo, hi]  # s, one tau ~ U(lo, hi) for every actuator: y' = (u - y) / tau
        rotor_drag: [lo, hi]              # 1/s (quadrotor), one d ~ U(lo, hi) for both body axes (plants' term)
        command_delay: [lo, hi]           # control periods, D ~ U(lo, hi): the command sent at t_k acts from
                                          # t_k + D dt (plants' term; the pending commands are part of the state)
        wind_force: {mean: [3], std: [3]} # N, world frame, constant per episode: W ~ N(mean, diag(std^2))
      memory:                     # what the policy carries between control steps (part of the MDP state)
        integral_leak: 0.5                # 1/s
        integral_limit: 2.0               # m s, bound on |z|
        previous_action: true
        action_history: 1                 # commands observed (a_prev = the last K, newest first); needs previous_action
        integral_gate: 0.0                # m: the integral runs only while |r - r_d| <= gate (0: always; anti-windup)
      precision:                  # optional reward term for the settled error (training only; default off)
        weight: 0.0                       # w: the term is -w tanh(|r - r_d| / length), invariant under G
        length: 0.01                      # m: the error at which it reaches tanh(1) = 0.76 of w
      envelope:                   # the references the policy is trained for; the tracker warns beyond it
        max_speed: 2.0                    # m/s, |v_d| (world)
        max_angular_rate: 2.2             # rad/s, |omega_d|
        frequency: [0.02, 0.15]           # Hz, planned Lissajous references (stated, see references/)
      rho: {...}                  # field overrides of the profile's rho for training (optional)
      initial: {...}              # field overrides of the profile's initial for training (optional)
      variants:                   # changes to this section for one robust variant (optional; for_variant)
        NAME: {randomisation: {command_delay: [0.0, 1.5]}, memory: {action_history: 4}}

The extended tracking state s = (x, x_d, u_d, theta, W, y, m): theta the per-episode plant parameters (body
frame / actuator space: G does not act on them), W the world-frame disturbance force (Φ_g rotates it:
Group.act_state), y the actuator outputs of the first-order lag (actuator space; for a group that shifts
actions, Ψ_g shifts y too), m the memory (z: a leaky, bounded integral of the world-frame position error
r - r_d, which Φ_g rotates, observed as R^T z; a_prev: the previous normalised command h(s, u), invariant; with
memory.action_history K > 1 the last K of them, newest first).

Plant step, per control period dt (plants.PlantDynamics' lag and world-force functions, one lag segment):
    applied = u + (y - u) tau / dt (1 - e),  y+ = u + (y - u) e,  e = exp(-dt / tau)  (tau = 0: applied = u)
    x+ = f_theta(x, k * applied)  (the system's own integrator with m, J scaled)
    then the constant world force over the period: r+ += W dt^2 / 2m,  v+ += R+^T W dt / m  (world v for a
    point mass). With rotor drag (quadrotor), W is joined by the drag at the period's start, R F_d with the body
    force F_d = -(T / g) d (v_x, v_y, 0) (T the applied collective thrust; plants' rotor_drag with d_x = d_y = d,
    held over the period): body-frame, so G does not act on d, and R F_d rotates with R_g as a world force must.
With a command delay D = d + phi (randomisation.command_delay; d whole periods, 0 <= phi < 1) y is joined by
the last B = ceil(high) commands sent (the MDP state's `lag` is then the (B + 1, m) array (y, u_{k-B}, ..,
u_{k-1})), and the period's actuator input is u_{k-d-1} on [0, phi dt), u_{k-d} on [phi dt, dt) (plants'
command_delay): the lag is solved exactly over the two pieces and the system is driven by the period's mean
output, as without a delay. Pending commands are actuator-space quantities (Ψ_g shifts them as it shifts u).
Memory update (after the command u at s):
    z+ = clip_|.|<=L( exp(-lambda dt) z + dt (r - r_d) g ),  a_prev+ = h(s, u)
    (g = 1, or with memory.integral_gate e_g > 0 g = [|r - r_d| <= e_g]: conditional integration, so the initial
    offset's transient does not wind the integral up; |r - r_d| is invariant, so g is too)
    (history K > 1: a_prev+ = (h(s, u), a_prev[0], .., a_prev[K-2]): shifted, the oldest dropped; reset: K copies
    of h(s, u_d)).
The norm bound (not a per-axis clip) keeps the update rotation-equivariant.
"""

from __future__ import annotations

import dataclasses
import math
from dataclasses import dataclass, field
from typing import Any

import jax
import jax.numpy as jnp
import numpy as np

from . import config
from .config import ConfigError
from .plants.model import add_world_force, lag_factors, lag_output


# ------------------------------------------------------------------------------------------------
# The typed profile section.
# ------------------------------------------------------------------------------------------------


@dataclass(frozen=True)
class WindForce:
    """Constant world-frame force per episode, W ~ N(mean, diag(std^2)) [N]. It must be G-invariant
    (verify-symmetry's distribution check): zero mean and equal std in the directions G rotates."""

    mean: tuple[float, float, float] = (0.0, 0.0, 0.0)
    std: tuple[float, float, float] = (0.0, 0.0, 0.0)


@dataclass(frozen=True)
class Randomisation:
    """Per-episode plant parameter ranges (uniform); names as plants.PlantModel's. Defaults: nominal."""

    mass_scale: tuple[float, float] = (1.0, 1.0)
    inertia_scale: tuple[float, float] = (1.0, 1.0)
    actuator_gain: tuple[float, float] = (1.0, 1.0)
    actuator_time_constant: tuple[float, float] = (0.0, 0.0)  # s
    wind_force: WindForce = WindForce()
    rotor_drag: tuple[float, float] = (0.0, 0.0)  # 1/s at hover thrust, both body axes (quadrotor only)
    command_delay: tuple[float, float] = (0.0, 0.0)  # control periods


@dataclass(frozen=True)
class MemoryConfig:
    """z+ = clip_|.|<=integral_limit(exp(-integral_leak dt) z + dt (r - r_d) g); a_prev+ = h(s, u); g = 1, or
    [|r - r_d| <= integral_gate] when integral_gate > 0."""

    integral_leak: float = 0.5  # 1/s
    integral_limit: float = 2.0  # m s
    previous_action: bool = True
    action_history: int = 1  # K: the last K commands observed (newest first); 1 = a_prev alone
    integral_gate: float = 0.0  # m: integrate only while |r - r_d| <= this (0: always)


@dataclass(frozen=True)
class Precision:
    """An extra reward term -w tanh(|r - r_d| / length) for robust training (0 by default: the paper's reward).

    The paper's alpha(y) = c_r |y| + tanh(a_r |y|) - 1 has slope c_r + a_r at y = 0 (5.5 per m for Astrobee): a
    settled error of 1 cm costs 0.05 per step, small against the return's noise. This term's slope is w / length
    (0.2 / 0.01 m = 20 per m) and it saturates at w, so it changes the settled behaviour, not the transient.
    |r - r_d| is invariant under every group here, so the reward, and the MDP, stay G-invariant."""

    weight: float = 0.0
    length: float = 0.01  # m


@dataclass(frozen=True)
class Envelope:
    """The reference envelope the robust policy is trained for (the tracker warns beyond it)."""

    max_speed: float  # m/s, |v_d| world
    max_angular_rate: float = 0.0  # rad/s, |omega_d| (0: not checked, e.g. the point mass)
    frequency: tuple[float, float] = (0.0, 0.0)  # Hz, planned Lissajous references (documentation)


@dataclass(frozen=True)
class RobustSection:
    randomisation: Randomisation
    memory: MemoryConfig
    envelope: Envelope
    precision: Precision = Precision()
    rho: dict[str, Any] = field(default_factory=dict)  # overrides of profile.rho fields (training only)
    initial: dict[str, Any] = field(default_factory=dict)  # overrides of profile.initial fields (training only)
    # variant name -> changes to this section (nested keys as above) for that robust variant alone (for_variant)
    variants: dict[str, Any] = field(default_factory=dict)

    def __hash__(self):  # dict fields: hash the canonical values (profiles are hashed by jit closures)
        return hash(config.stable_hash(self))


RANGES = {  # what a randomisation range may span (values outside are almost surely typos); plants.RANGES
    "mass_scale": (0.2, 5.0),
    "inertia_scale": (0.2, 5.0),
    "actuator_gain": (0.2, 2.0),
    "actuator_time_constant": (0.0, 1.0),
    "rotor_drag": (0.0, 5.0),
    "command_delay": (0.0, 3.0),
}


def check_section(sec: RobustSection, system_cls, where: str) -> None:
    """ConfigError naming the key for an empty/reversed/out-of-range range or a bad memory/envelope value."""
    r = sec.randomisation
    for key, (lo, hi) in RANGES.items():
        a, b = getattr(r, key)
        if not (math.isfinite(a) and math.isfinite(b) and lo <= a <= b <= hi):
            raise ConfigError(f"{where}.randomisation.{key}: need {lo} <= low <= high <= {hi}, got [{a}, {b}]")
    if not system_cls.has_attitude and tuple(r.inertia_scale) != (1.0, 1.0):
        raise ConfigError(f"{where}.randomisation.inertia_scale: does not apply to a point mass")
    if getattr(system_cls, "name", "") != "quadrotor" and tuple(r.rotor_drag) != (0.0, 0.0):
        raise ConfigError(f"{where}.randomisation.rotor_drag: rotor drag applies to the quadrotor only")
    for k in ("mean", "std"):
        v = getattr(r.wind_force, k)
        if not all(math.isfinite(x) and abs(x) <= 100.0 for x in v) or (k == "std" and min(v) < 0):
            raise ConfigError(f"{where}.randomisation.wind_force.{k}: need finite values in [-100, 100] N "
                              f"(std >= 0), got {list(v)}")
    m = sec.memory
    if not (math.isfinite(m.integral_leak) and m.integral_leak >= 0):
        raise ConfigError(f"{where}.memory.integral_leak must be >= 0 (1/s), got {m.integral_leak!r}")
    if not (math.isfinite(m.integral_limit) and m.integral_limit > 0):
        raise ConfigError(f"{where}.memory.integral_limit must be > 0 (m s), got {m.integral_limit!r}")
    if not (math.isfinite(m.integral_gate) and m.integral_gate >= 0):
        raise ConfigError(f"{where}.memory.integral_gate must be >= 0 (m; 0 = off), got {m.integral_gate!r}")
    k = m.action_history
    if isinstance(k, bool) or not isinstance(k, int) or not 1 <= k <= 16:
        raise ConfigError(f"{where}.memory.action_history must be an integer in [1, 16] (commands), got {k!r}")
    if k > 1 and not m.previous_action:
        raise ConfigError(f"{where}.memory.action_history: {k} commands need previous_action: true")
    pr = sec.precision
    if not (math.isfinite(pr.weight) and pr.weight >= 0 and math.isfinite(pr.length) and pr.length > 0):
        raise ConfigError(f"{where}.precision: need weight >= 0 and length > 0 (m), got weight {pr.weight!r}, "
                          f"length {pr.length!r}")
    e = sec.envelope
    if not (e.max_speed > 0 and e.max_angular_rate >= 0 and 0 <= e.frequency[0] <= e.frequency[1]):
        raise ConfigError(f"{where}.envelope: need max_speed > 0, max_angular_rate >= 0, 0 <= frequency low <= high")
    for name, changes in sec.variants.items():
        check_section(merged_section(sec, changes, f"{where}.variants.{name}"), system_cls, f"{where}.variants.{name}")


def merged_section(sec: RobustSection, changes, where: str) -> RobustSection:
    """`sec` with `changes` (a nested mapping of its keys) applied: mappings merge key by key, any other value
    replaces; the result has no `variants` of its own. ConfigError (naming `where`) for an unknown key or type."""
    if not isinstance(changes, dict) or not changes:
        raise ConfigError(f"{where}: expected a non-empty mapping of robust-section keys, got {changes!r}")
    if "variants" in changes:
        raise ConfigError(f"{where}: a variant's changes cannot hold `variants`")

    def merge(base, over):
        if isinstance(base, dict) and isinstance(over, dict):
            return {**base, **{k: merge(base[k], v) if k in base else v for k, v in over.items()}}
        return over

    d = config.to_dict(sec)
    d["variants"] = {}
    return config.from_dict(RobustSection, merge(d, changes), where=where)


def for_variant(system, variant):
    """The system whose robust section is the one `variant` trains and flies with: the profile's section with
    its `variants[variant.name]` changes applied (dynamics, costs, limits and the profile hash unchanged), or
    `system` itself when there are none (every non-robust variant; idempotent). Training, policy files,
    evaluation, verify-symmetry and the tracker's memory all take the section from here."""
    sec = getattr(system.profile, "robust", None)
    if sec is None or not getattr(variant, "robust", False) or variant.name not in sec.variants:
        return system
    key = (type(system), system.hash(), config.stable_hash(sec), variant.name)  # profiles hold dicts: unhashable
    if key not in _VARIANT_SYSTEMS:
        prof = system.profile
        merged = merged_section(sec, sec.variants[variant.name], f"{prof.name}.robust.variants.{variant.name}")
        _VARIANT_SYSTEMS[key] = type(system)(dataclasses.replace(prof, robust=merged))
    return _VARIANT_SYSTEMS[key]


_VARIANT_SYSTEMS: dict = {}  # one system per (profile, section, variant): jit caches see the same object


def unknown_variant_changes(system, known) -> list[str]:
    """Names in the section's `variants` that are not among `known` (the system's robust variants)."""
    sec = getattr(system.profile, "robust", None)
    return [] if sec is None else sorted(set(sec.variants) - set(known))


def section_of(system) -> RobustSection:
    sec = getattr(system.profile, "robust", None)
    if sec is None:
        raise ConfigError(f"profile '{system.profile.name}' has no `robust` section (needed by the robust variants)")
    return sec


def section_dict(system) -> dict:
    """The section as a plain dict, less its per-variant changes (for_variant applies those; a policy file
    records the section it was trained with)."""
    d = config.to_dict(section_of(system))
    d.pop("variants", None)
    return d


# keys added to the section after policies were shipped: (part, its dataclass, key); left out of the hash while
# at the dataclass default (section_hash), so the files trained before them still load
_ADDED_LATER = (("memory", MemoryConfig, "action_history"), ("memory", MemoryConfig, "integral_gate"),
                ("randomisation", Randomisation, "rotor_drag"), ("randomisation", Randomisation, "command_delay"))


def section_hash(system) -> str:
    """Hash of the robust section. Terms added later (rotor_drag, command_delay, precision, memory.action_history,
    memory.integral_gate) are left out while they are at their defaults, so the policies trained before they
    existed still load; so are the per-variant changes (the section of for_variant(system, v) is hashed for v's
    files)."""
    d = section_dict(system)
    for part, cls, key in _ADDED_LATER:
        default = getattr(cls, key)
        value = d[part].get(key, default)
        if (tuple(value) == tuple(default)) if isinstance(default, tuple) else value == default:
            d[part].pop(key, None)
    if float(d.get("precision", {}).get("weight", 0.0)) == 0.0:
        d.pop("precision", None)
    return config.stable_hash(d)


def precision_cost(system, x, x_d):
    """w tanh(|r - r_d| / length) (Precision; 0 when the section's weight is 0)."""
    pr = section_of(system).precision
    if pr.weight == 0.0:
        return jnp.float32(0.0)
    e = jnp.linalg.norm(system.position(x) - system.position(x_d))
    return pr.weight * jnp.tanh(e / pr.length)


def has_rotor_drag(system) -> bool:
    return tuple(section_of(system).randomisation.rotor_drag) != (0.0, 0.0)


def delay_buffer(system) -> int:
    """B: how many pending commands the state carries (ceil of the delay range's high end; 0 without a delay)."""
    return int(math.ceil(section_of(system).randomisation.command_delay[1] - 1e-9))


def initial_lag(system, u):
    """The lag state at an episode's start: the actuators at u, and (with a delay) u pending B times."""
    B = delay_buffer(system)
    u = jnp.asarray(u, jnp.float32)
    return u if B == 0 else jnp.broadcast_to(u, (B + 1,) + u.shape)


def training_system(system):
    """The system whose rho / initial are the robust section's overrides: used for sampling s_0 and u_d+ only
    (dynamics, costs, limits, termination and the profile hash stay the nominal system's)."""
    sec = section_of(system)
    prof = system.profile
    changes = {}
    for name in ("rho", "initial"):
        over = getattr(sec, name)
        if over:
            base = getattr(prof, name)
            changes[name] = config.from_dict(type(base), {**config.to_dict(base), **over},
                                             where=f"{prof.name}.robust.{name}")
    if not changes:
        return system
    return type(system)(dataclasses.replace(prof, **changes))


# ------------------------------------------------------------------------------------------------
# State pieces.
# ------------------------------------------------------------------------------------------------


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class PlantParams:
    """theta: one episode's plant (body frame / actuator space; G does not act on it)."""

    mass_scale: jax.Array  # ()
    inertia_scale: jax.Array  # (3,)
    actuator_gain: jax.Array  # (m,)
    actuator_time_constant: jax.Array  # () s
    rotor_drag: jax.Array  # () 1/s (0 without the term)
    command_delay: jax.Array  # () control periods (0 without the term)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class Memory:
    """m = (z, a_prev): z world frame [m s] (Φ_g rotates it), a_prev normalised (invariant)."""

    integral: jax.Array  # (3,)
    action: jax.Array  # (m,) (size 0 without previous_action)


def noise_size(system) -> int:
    """Normal draws per episode: mass, inertia (3), gains (m), tau, wind (3), then rotor drag and the command delay
    when randomised (last, so that a section without them draws exactly as before the terms existed)."""
    return 1 + 3 + system.action_dim + 1 + 3 + (1 if has_rotor_drag(system) else 0) + (1 if delay_buffer(system) else 0)


def _uniform(z, lo_hi):
    lo, hi = lo_hi
    return lo + (hi - lo) * jax.scipy.special.ndtr(z)


def draw(system, z):
    """(theta, W) from one standard-normal vector of noise_size(system)."""
    r = section_of(system).randomisation
    m = system.action_dim
    params = PlantParams(
        mass_scale=_uniform(z[0], r.mass_scale),
        inertia_scale=_uniform(z[1:4], r.inertia_scale),
        actuator_gain=_uniform(z[4:4 + m], r.actuator_gain),
        actuator_time_constant=_uniform(z[4 + m], r.actuator_time_constant),
        rotor_drag=_uniform(z[8 + m], r.rotor_drag) if has_rotor_drag(system) else jnp.float32(0.0),
        command_delay=(_uniform(z[8 + m + int(has_rotor_drag(system))], r.command_delay) if delay_buffer(system)
                       else jnp.float32(0.0)),
    )
    wind = jnp.asarray(r.wind_force.mean, jnp.float32) + jnp.asarray(r.wind_force.std, jnp.float32) * z[5 + m:8 + m]
    return params, wind


def nominal_params(system) -> PlantParams:
    m = system.action_dim
    return PlantParams(jnp.float32(1.0), jnp.ones(3, jnp.float32), jnp.ones(m, jnp.float32), jnp.float32(0.0),
                       jnp.float32(0.0), jnp.float32(0.0))


def action_history(system) -> int:
    """K: the commands the memory holds (0 without previous_action)."""
    mem = section_of(system).memory
    return int(mem.action_history) if mem.previous_action else 0


def memory_size(system) -> int:
    return 3 + system.action_dim * action_history(system)


def memory_init(system, variant, s) -> Memory:
    """m_0 = (0, h(s, u_d) K times): no integral, 'the previous commands were the feedforward' (invariant)."""
    k = action_history(system)
    a = variant.action_map(system, s, s.u_d) if k else jnp.zeros((0,), jnp.float32)
    return Memory(integral=jnp.zeros(3, jnp.float32), action=jnp.tile(jnp.asarray(a, jnp.float32), max(k, 1)))


def memory_update(system, variant, s, u) -> Memory:
    """m+ from m at s after the (clipped) command u (module docstring)."""
    mem = section_of(system).memory
    decay = math.exp(-mem.integral_leak * system.dt)
    e = system.position(s.x) - system.position(s.x_d)
    if mem.integral_gate > 0:  # conditional integration (anti-windup): only near the reference
        e = jnp.where(jnp.linalg.norm(e) <= mem.integral_gate, e, jnp.zeros_like(e))
    z = decay * s.memory.integral + system.dt * e
    n = jnp.linalg.norm(z)
    z = z * jnp.minimum(1.0, mem.integral_limit / jnp.maximum(n, 1e-12))
    k = action_history(system)
    if not k:
        return Memory(integral=z, action=s.memory.action)
    a = jnp.asarray(variant.action_map(system, s, u), jnp.float32)
    if k > 1:  # newest first, the oldest dropped
        a = jnp.concatenate([a, s.memory.action[:-system.action_dim]])
    return Memory(integral=z, action=a)


def observe_memory(system, s):
    """The memory as the policy sees it: (R^T z, a_prev) (z for a point mass): invariant."""
    z = s.memory.integral
    if system.has_attitude:
        z = s.x.R.T @ z
    return jnp.concatenate([z, s.memory.action])


def memory_layout(system) -> tuple[tuple[str, int], ...]:
    z = ("R^T z", 3) if system.has_attitude else ("z", 3)
    k = action_history(system)
    return (z, ("a_prev", system.action_dim * k)) if k else (z,)


def memory_metadata(system) -> dict:
    """What the policy file records about the memory (checked against the running profile at load)."""
    mem = section_of(system).memory
    # the loader compares the rule exactly: each clause is added only when its key is off its default, so the
    # files trained before a key existed record (and match) the text of then
    gate = " [|r - r_d| <= integral_gate]" if mem.integral_gate > 0 else ""
    z_rule = (f"z+ = clip_norm<=integral_limit(exp(-integral_leak dt) z + dt (r - r_d){gate}) (world frame, "
              "observed R^T z); ")
    if int(mem.action_history) > 1:
        a_rule = ("a_prev+ = (h(s, u), a_prev[:-1 command]) (the last action_history normalised commands, newest "
                  "first); reset: z = 0, a_prev = h(s, u_d) action_history times")
    else:
        a_rule = "a_prev+ = h(s, u) (normalised command); reset: z = 0, a_prev = h(s, u_d)"
    meta = {
        "fields": [[n, k] for n, k in memory_layout(system)],
        "rule": z_rule + a_rule,
        "integral_leak": float(mem.integral_leak),
        "integral_limit": float(mem.integral_limit),
        "previous_action": bool(mem.previous_action),
        "dt": float(system.dt),
    }
    if int(mem.action_history) > 1:
        meta["action_history"] = int(mem.action_history)
    if mem.integral_gate > 0:
        meta["integral_gate"] = float(mem.integral_gate)
    return meta


# ------------------------------------------------------------------------------------------------
# The randomised plant step.
# ------------------------------------------------------------------------------------------------


def plant_system(system, params: PlantParams):
    """The same System class with m, J scaled by traced per-episode factors (same integrator code)."""
    prof = system.profile
    phys = prof.physical
    changes = {"mass": phys.mass * params.mass_scale}
    if system.has_attitude:
        changes["inertia"] = jnp.asarray(phys.inertia, jnp.float32) * params.inertia_scale
    return type(system)(dataclasses.replace(prof, physical=dataclasses.replace(phys, **changes)))


def _lag_piece(tau, h, c, y):
    """(integral of the lag output over h seconds, output at its end) for the command c held from output y: the
    plant model's lag_factors / lag_output over a traced h that may be 0 (a delay's pieces; nothing happens then)."""
    some = h > 0
    e, mean = lag_factors(tau, jnp.where(some, h, 1.0), jnp)
    out_mean, y_end = lag_output(c, y, e, mean)
    return jnp.where(some, h * out_mean, 0.0), jnp.where(some | (tau <= 0), y_end, y)  # no lag: the output is c


def actuator(system, params: PlantParams, lag, u):
    """(applied actuator output over the period, lag state after it) for command u; first-order lag, exact. With
    a command delay (delay_buffer > 0) lag is (y, pending commands) and the input switches at phi dt."""
    B = delay_buffer(system)
    if B == 0:
        e, mean = lag_factors(params.actuator_time_constant, system.dt, jnp)
        applied, lag_next = lag_output(u, lag, e, mean)
        return params.actuator_gain * applied, lag_next
    y, pending = lag[0], lag[1:]
    full = jnp.concatenate([pending, u[None]], axis=0)  # u_{k-B} .. u_k
    D = params.command_delay
    d = jnp.clip(jnp.floor(D + 1e-6), 0, B)
    phi = jnp.clip(D - d, 0.0, 1.0)
    idx = (B - d).astype(jnp.int32)  # u_{k-d}
    newer, older = full[idx], full[jnp.maximum(idx - 1, 0)]
    dt, tau = system.dt, params.actuator_time_constant
    i1, y1 = _lag_piece(tau, phi * dt, older, y)
    i2, y2 = _lag_piece(tau, (1.0 - phi) * dt, newer, y1)
    applied = (i1 + i2) / dt
    return params.actuator_gain * applied, jnp.concatenate([y2[None], full[1:]], axis=0)


def plant_step(system, params: PlantParams, wind, lag, x, u):
    """(x+, y+): one control period of the randomised plant (module docstring)."""
    u_act, lag_next = actuator(system, params, lag, u)
    sysm = plant_system(system, params)
    x1 = sysm.step(x, u_act)
    m = system.profile.physical.mass * params.mass_scale
    force = wind
    if has_rotor_drag(system):  # body force -(T / g) d (v_x, v_y, 0) at the period's start, as a world force
        _, f = sysm.wrench(u_act)
        drag = -(f[2] / system.gravity) * params.rotor_drag * x.v * jnp.asarray([1.0, 1.0, 0.0], jnp.float32)
        force = wind + x.R @ drag
    return add_world_force(x1, force, system.dt, m, system.has_attitude), lag_next


# ------------------------------------------------------------------------------------------------
# Distribution invariance (verify-symmetry).
# ------------------------------------------------------------------------------------------------


def wind_law(system):
    """(mean (3,), A (3, 3)) with W = mean + A n, n ~ N(0, I)."""
    w = section_of(system).randomisation.wind_force
    return jnp.asarray(w.mean, jnp.float32), jnp.diag(jnp.asarray(w.std, jnp.float32))


def envelope_problem(system, traj) -> str | None:
    """What of a ReferenceTrajectory (tracker/inputs.py) lies beyond the profile's robust envelope, or None."""
    sec = getattr(system.profile, "robust", None)
    if sec is None:
        return None
    e = sec.envelope
    lin = np.asarray(traj.linear, np.float64)
    speed = float(np.max(np.linalg.norm(lin, axis=-1))) if lin.size else 0.0
    out = []
    if speed > e.max_speed * (1 + 1e-6):
        out.append(f"speed {speed:.3g} m/s > {e.max_speed:g} m/s")
    if e.max_angular_rate > 0 and traj.angular is not None:
        ang = np.asarray(traj.angular, np.float64)
        rate = float(np.max(np.linalg.norm(ang, axis=-1))) if ang.size else 0.0
        if rate > e.max_angular_rate * (1 + 1e-6):
            out.append(f"angular rate {rate:.3g} rad/s > {e.max_angular_rate:g} rad/s")
    if not out:
        return None
    return ("reference leaves the robust policy's training envelope (profile robust.envelope; accepted, tracking "
            "may degrade): " + ", ".join(out))
