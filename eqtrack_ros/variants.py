"""The eight observation variants: quotient map p(s), action map h(s, u), lift, and their symmetry group.

Each variant is a named entry in a registry keyed by (system, variant). A variant carries the group
G it claims to reduce by (a sampler for g and its actions Φ_g on states and Ψ_g on actions), so
`symmetry.py` can check numerically that (p, h) is an MDP homomorphism (paper, Thms. 1-3):
  p(Φ_g s) = p(s),  R(Φ_g s, Ψ_g u) = R(s, u),  p(τ(Φ_g s, Ψ_g u)) = p(τ(s, u)),  h(s, lift(s, a)) = a.

Actions: the policy outputs a normalised a; `lift` maps it to actuator units (before clipping) and
`h` maps actuator units back. For h = id (paper) that is just the system's affine action map; for
the particle's TR^3 x R^3 variant the lift adds the reference force, u = scale * a + u_d.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass
from typing import Any, Callable

import jax
import jax.numpy as jnp

from . import lie
from .config import ConfigError
from .systems import make_system
from .systems.rigid_body import random_rotation
from .robust import for_variant, memory_init, memory_layout, observe_memory, unknown_variant_changes

Array = jax.Array


@dataclass(frozen=True)
class Group:
    """A Lie group acting on tracking states (Φ) and actions (Ψ); `sample` draws a random element."""

    name: str
    sample: Callable[[Any, Array], Any]  # (system, key) -> g
    act_state: Callable[[Any, Any, Any], Any]  # (system, g, s) -> Φ_g(s)
    act_action: Callable[[Any, Any, Array], Array]  # (system, g, u) -> Ψ_g(u)
    dim: int  # dim G: the quotient keeps dim S - dim G directions of s (verify's information check)


@dataclass(frozen=True)
class Variant:
    """One observation variant of a system's tracking MDP."""

    system: str
    name: str
    group: Group
    layout: tuple[tuple[str, int], ...]  # (field name, size) in observation order
    observe: Callable[[Any, Any], Array]  # p(s)
    lift: Callable[[Any, Any, Array], Array]  # (system, s, a) -> u (actuator units, unclipped)
    action_map: Callable[[Any, Any, Array], Array]  # h(s, u) -> a
    description: str = ""
    full_reduction: bool = False  # the system's largest reduction: what a deployed tracker uses by default
    # robust training (robust.py): the MDP state carries theta, W, lag and memory, the observation ends in the
    # memory (layout includes it), and the deployed controller carries the memory between control steps
    robust: bool = False
    # a zero-offset policy (zero_offset_variant): the observation is the pair (p(s), p(s0)), s0 the state with the
    # robot on its reference, and the actor outputs N(p(s)) - N(p(s0)) (policy.actor_mean): 0 on the reference
    zero_offset: bool = False
    # a robust variant: the memory's fields at the end of its (own half of the) layout, as registered
    memory_fields: tuple[tuple[str, int], ...] = ()

    @property
    def key(self) -> str:
        return f"{self.system}/{self.name}"

    @property
    def obs_size(self) -> int:
        return sum(n for _, n in self.layout)

    def command(self, system, s, a):
        """Normalised policy action a -> actuator command: lift, then clip (the one place limits apply).
        Training (TrackingEnv), evaluation and the deployed policy all command through this."""
        return system.clip(self.lift(system, s, a))


# --- groups ---------------------------------------------------------------------------------

TRIVIAL = Group(
    name="{1}",
    sample=lambda system, key: None,
    act_state=lambda system, g, s: s,
    act_action=lambda system, g, u: u,
    dim=0,
)


def _translate_point_mass(x, k_r, k_v):
    return dataclasses.replace(x, r=x.r + k_r, v=x.v + k_v)


def _r3_sample(system, key):
    return {"k_r": jax.random.uniform(key, (3,), minval=-10.0, maxval=10.0)}


def _tr3_sample(system, key):
    k1, k2 = jax.random.split(key)
    return {
        "k_r": jax.random.uniform(k1, (3,), minval=-10.0, maxval=10.0),
        "k_v": jax.random.uniform(k2, (3,), minval=-2.0, maxval=2.0),
    }


def _tr3xr3_sample(system, key):
    k1, k2 = jax.random.split(key)
    g = _tr3_sample(system, k1)
    g["h"] = 0.3 * jax.random.uniform(k2, (3,), minval=-1.0, maxval=1.0) * system.action_scale
    return g


def _act_point_masses(system, g, s):
    """Translations (and boosts) of x and x_d, the force shift h of u_d (and of the actuator-lag state, which is
    in the same units). A world force W and the memory (an integral of r - r_d, and h(s, u)) are invariant."""
    k_v = g.get("k_v", jnp.zeros(3))
    changes = {}
    if s.lag is not None:
        changes["lag"] = s.lag + g.get("h", 0.0)
    return dataclasses.replace(
        s,
        x=_translate_point_mass(s.x, g["k_r"], k_v),
        x_d=_translate_point_mass(s.x_d, g["k_r"], k_v),
        u_d=s.u_d + g.get("h", 0.0),
        **changes,
    )


R3 = Group("R^3", _r3_sample, _act_point_masses, lambda system, g, u: u, dim=3)
TR3 = Group("TR^3", _tr3_sample, _act_point_masses, lambda system, g, u: u, dim=6)
TR3xR3 = Group(
    "TR^3 x R^3",
    _tr3xr3_sample,
    _act_point_masses,
    lambda system, g, u: u + g["h"],
    dim=9,
)


def _left_act_pose(x, R_g, t_g):
    return dataclasses.replace(x, R=R_g @ x.R, r=R_g @ x.r + t_g)


def _act_poses(system, g, s):
    """Left action on both poses; world-frame vectors of a robust state rotate with R_g: the disturbance force W
    and the memory's world-frame integral z (theta, the lag state and a_prev are body/actuator quantities)."""
    changes = {}
    if s.disturbance is not None:
        changes["disturbance"] = g["R"] @ s.disturbance
    if s.memory is not None:
        changes["memory"] = dataclasses.replace(s.memory, integral=g["R"] @ s.memory.integral)
    return dataclasses.replace(s, x=_left_act_pose(s.x, g["R"], g["t"]), x_d=_left_act_pose(s.x_d, g["R"], g["t"]),
                               **changes)


def _se3_sample(system, key):
    k1, k2 = jax.random.split(key)
    return {"R": random_rotation(k1), "t": jax.random.uniform(k2, (3,), minval=-10.0, maxval=10.0)}


def _se2xr_sample(system, key):
    k1, k2 = jax.random.split(key)
    theta = jax.random.uniform(k1, (), minval=-jnp.pi, maxval=jnp.pi)
    return {"R": lie.rotz(theta), "t": jax.random.uniform(k2, (3,), minval=-10.0, maxval=10.0)}


SE3 = Group("SE(3)", _se3_sample, _act_poses, lambda system, g, u: u, dim=6)
SE2xR = Group("SE(2) x R", _se2xr_sample, _act_poses, lambda system, g, u: u, dim=4)


# --- lifts ----------------------------------------------------------------------------------


def lift_identity(system, s, a):
    """h = id: the policy commands the actuators directly (through the normalised action box)."""
    return system.to_actuator(a)


def action_map_identity(system, s, u):
    return system.to_normalised(u)


def lift_add_reference(system, s, a):
    """Lift for TR^3 x R^3: u = π̃(p(s)) + u_d (paper, eq. particle_lifted_policy)."""
    return s.u_d + system.action_scale * a


def action_map_subtract_reference(system, s, u):
    """h(s, u) = u - u_d (in normalised units)."""
    return (u - s.u_d) / system.action_scale


def analytic_command(system, s, controller: str | None = None):
    """c(s): analytic controller `controller` of `system` (controllers.py, default gains; None: the system's first
    registered one), clipped."""
    # lazy: controllers imports the systems package, which imports this module's dependencies
    from .controllers import make_controller

    return make_controller(system, controller).command(s)


_RESIDUAL_LIFTS: dict[tuple[str, float], tuple[Callable, Callable]] = {}


def residual_lift(controller: str, authority: float = 1.0) -> tuple[Callable, Callable]:
    """(lift, h) of the residual lift on analytic controller `controller`: u = c(s) + k scale * a, h(s, u) =
    (u - c(s)) / (k scale), k = `authority` (0 < k <= 1): the share of the actuator range the policy's correction
    spans (a normalised action of ±1 moves u by ±k scale). The policy learns a correction to a tuned controller
    (residual RL). c is G-equivariant wherever the analytic controller is (the geometric controllers see only
    relative pose and body-twist errors and the reference's heading; body wrenches and rotor thrusts are not acted
    on), and k is a constant, so h stays invariant and the quotient MDP is the same one (verify-symmetry checks the
    lift's equivariance). The controller's gains (controllers.DEFAULT_GAINS) are part of the lift: a policy trained
    with them flies with them. The lift is named `lift_add_<controller>` (k = 1) or `lift_add_<controller>_k<k>`
    (the policy file records it)."""
    authority = float(authority)
    if not 0.0 < authority <= 1.0:
        raise ValueError(f"residual authority must be in (0, 1], got {authority!r}")
    key = (controller, authority)
    if key not in _RESIDUAL_LIFTS:
        def lift(system, s, a):
            return analytic_command(system, s, controller) + authority * system.action_scale * a

        def action_map(system, s, u):
            return (u - analytic_command(system, s, controller)) / (authority * system.action_scale)

        suffix = "" if authority == 1.0 else f"_k{authority:g}"
        lift.__name__ = f"lift_add_{controller}{suffix}"
        action_map.__name__ = f"action_map_subtract_{controller}{suffix}"
        _RESIDUAL_LIFTS[key] = (lift, action_map)
    return _RESIDUAL_LIFTS[key]


# --- observations ---------------------------------------------------------------------------


def _particle_baseline(system, s):
    return jnp.concatenate([s.x.r, s.x.v, s.x_d.r, s.x_d.v, s.u_d])


def _particle_r3(system, s):
    return jnp.concatenate([s.x.r - s.x_d.r, s.x.v, s.x_d.v, s.u_d])


def _particle_tr3(system, s):
    return jnp.concatenate([s.x.r - s.x_d.r, s.x.v - s.x_d.v, s.u_d])


def _particle_tr3xr3(system, s):
    return jnp.concatenate([s.x.r - s.x_d.r, s.x.v - s.x_d.v])


def _rigid_baseline(system, s):
    return jnp.concatenate([system.flatten(s.x), system.flatten(s.x_d), s.u_d])


def _pose_error(s):
    """q^{-1} q_d = (R^T R_d, R^T (r_d - r)): the reference pose seen from the body."""
    R_e, r_e = lie.pose_between(s.x.R, s.x.r, s.x_d.R, s.x_d.r)
    return [R_e.reshape(-1), r_e]


def _astrobee_se3(system, s):
    return jnp.concatenate(_pose_error(s) + [s.x.xi, s.x_d.xi, s.u_d])


def _quadrotor_se2xr(system, s):
    gravity_dir = s.x.R.T @ jnp.array([0.0, 0.0, 1.0])  # R^T e3, body frame
    return jnp.concatenate(_pose_error(s) + [gravity_dir, s.x.xi, s.x_d.xi, s.u_d])


_RIGID_X = (("r", 3), ("R", 9), ("omega", 3), ("v", 3))


def _prefixed(prefix, fields):
    return tuple((f"{prefix}{n}", k) for n, k in fields)


VARIANTS: dict[tuple[str, str], Variant] = {}


def register(variant: Variant) -> Variant:
    """Add a variant to the registry (a user adding a robot registers theirs the same way)."""
    VARIANTS[(variant.system, variant.name)] = variant
    return variant


register(
    Variant(
        "particle",
        "baseline",
        TRIVIAL,
        (("r", 3), ("v", 3), ("r_d", 3), ("v_d", 3), ("u_d", 3)),
        _particle_baseline,
        lift_identity,
        action_map_identity,
        "p(s) = s: full state (15-D)",
    )
)
register(
    Variant(
        "particle",
        "r3",
        R3,
        (("r - r_d", 3), ("v", 3), ("v_d", 3), ("u_d", 3)),
        _particle_r3,
        lift_identity,
        action_map_identity,
        "translations reduced: (r - r_d, v, v_d, u_d)",
    )
)
register(
    Variant(
        "particle",
        "tr3",
        TR3,
        (("r - r_d", 3), ("v - v_d", 3), ("u_d", 3)),
        _particle_tr3,
        lift_identity,
        action_map_identity,
        "translations and velocities reduced: (r - r_d, v - v_d, u_d)",
    )
)
register(
    Variant(
        "particle",
        "tr3xr3",
        TR3xR3,
        (("r - r_d", 3), ("v - v_d", 3)),
        _particle_tr3xr3,
        lift_add_reference,
        action_map_subtract_reference,
        "full reduction: (r - r_d, v - v_d), lift u = π̃ + u_d",
        full_reduction=True,
    )
)
register(
    Variant(
        "astrobee",
        "baseline",
        TRIVIAL,
        _prefixed("", _RIGID_X) + _prefixed("d.", _RIGID_X) + (("u_d", 6),),
        _rigid_baseline,
        lift_identity,
        action_map_identity,
        "p(s) = (x, x_d, u_d), rotations as flattened matrices (42-D)",
    )
)
register(
    Variant(
        "astrobee",
        "se3",
        SE3,
        (("R^T R_d", 9), ("R^T (r_d - r)", 3), ("xi", 6), ("xi_d", 6), ("u_d", 6)),
        _astrobee_se3,
        lift_identity,
        action_map_identity,
        "SE(3) reduction: (q^-1 q_d, xi, xi_d, u_d), h = id",
        full_reduction=True,
    )
)
register(
    Variant(
        "quadrotor",
        "baseline",
        TRIVIAL,
        _prefixed("", _RIGID_X) + _prefixed("d.", _RIGID_X) + (("u_d", 4),),
        _rigid_baseline,
        lift_identity,
        action_map_identity,
        "p(s) = (x, x_d, u_d) (40-D)",
    )
)
register(
    Variant(
        "quadrotor",
        "se2xr",
        SE2xR,
        (("R^T R_d", 9), ("R^T (r_d - r)", 3), ("R^T e3", 3), ("xi", 6), ("xi_d", 6), ("u_d", 4)),
        _quadrotor_se2xr,
        lift_identity,
        action_map_identity,
        "SE(2) x R reduction: (q^-1 q_d, R^T e3, xi, xi_d, u_d), h = id",
        full_reduction=True,
    )
)

# --- robust variants (robust.py): the full reduction's observation plus the memory ----------------------


def _with_memory(observe):
    def observe_robust(system, s):

        return jnp.concatenate([observe(system, s), observe_memory(system, s)])

    observe_robust.__name__ = f"{observe.__name__}_with_memory"
    return observe_robust


def _shipped_memory_layout(system_name: str) -> tuple[tuple[str, int], ...]:
    return memory_layout(make_system(system_name))  # the shipped profile (loaded once, cached)


def robust_variant(base: Variant, name: str, group: Group | None = None, feedforward: bool = False,
                   residual: str = "", authority: float = 1.0) -> Variant:
    """`base` with its observation extended by the memory (z seen in the body frame, a_prev), robust=True.
    The registered layout's memory fields are the shipped profile's (robust.memory_layout); `for_system` gives a
    user profile's (another memory.action_history, no previous_action).

    feedforward=True: the lift u = π̃(p(s)) + u_d (h(s, u) = u - u_d, normalised), so the reference's feedforward is
    exact and the policy learns the feedback only. It is a state-dependent reparametrisation of the actions, not a
    group: u_d is unchanged by every group here (body wrenches, rotor thrusts, and TR^3's forces are not acted on),
    so h is invariant and the quotient MDP is the same one (verify-symmetry checks it).
    residual="<controller>": the lift u = c(s) + k π̃(p(s)), c that analytic controller and k = `authority` of the
    actuator range (residual_lift)."""
    extra = _shipped_memory_layout(base.system)
    if feedforward and residual:
        raise ValueError("a robust variant has one lift: feedforward or residual, not both")
    lift, action_map, described = base.lift, base.action_map, ""
    if feedforward:
        lift, action_map, described = lift_add_reference, action_map_subtract_reference, "; lift u = π̃ + u_d"
    if authority != 1.0 and not residual:
        raise ValueError(f"{name}: authority applies to a residual lift")
    if residual:
        lift, action_map = residual_lift(residual, authority)
        k = "" if authority == 1.0 else f"{authority:g} "
        described = f"; lift u = c(s) + {k}π̃, c the {residual} controller"
    return Variant(base.system, name, group or base.group, base.layout + extra, _with_memory(base.observe), lift,
                   action_map, base.description + "; robust: randomised plant, world disturbance, memory "
                   "(z, a_prev)" + described, full_reduction=False, robust=True, memory_fields=extra)


def for_system(variant: Variant, system) -> Variant:
    """`variant` with the observation layout of `system`'s profile: a robust variant's memory fields follow the
    profile's `robust.memory` (robust.memory_layout), so a user profile that observes, say, the last 8 commands
    trains and loads with that layout (with the section's changes for this variant, robust.for_variant); every
    other variant is returned unchanged. ConfigError for a `robust.variants` entry that names no robust variant of
    the system (a typo there would otherwise train with the plain section)."""
    if not variant.robust:
        return variant
    unknown = unknown_variant_changes(system, [v.name for v in robust_variants(system.name)])
    if unknown:
        raise ConfigError(f"profile '{system.profile.name}': robust.variants names {unknown}, not robust variants "
                          f"of {system.name} ({', '.join(v.name for v in robust_variants(system.name))})")
    fields = memory_layout(for_variant(system, variant))
    if fields == variant.memory_fields:
        return variant
    n = len(variant.memory_fields)
    own = variant.layout[:len(variant.layout) // 2] if variant.zero_offset else variant.layout
    base = own[:len(own) - n] + fields
    layout = base + _prefixed("ref.", base) if variant.zero_offset else base
    return dataclasses.replace(variant, layout=layout, memory_fields=fields)


# The particle's robust variant is TR^3 (it observes u_d), not TR^3 x R^3: with the plant's mass or actuator gain
# randomised, shifting u and u_d by the same force h moves x and x_d differently, so TR^3 x R^3 is no longer a
# symmetry of the randomised MDP (verify-symmetry fails for it: test/test_robust.py).
# They live in their own registry: `all_variants()` / `variant_names()` stay the paper's eight (Fig. 1, Table I,
# `eqtrack train --all-variants`); `get_variant` finds both, `robust_variants()` lists these.
ROBUST_VARIANTS: dict[tuple[str, str], Variant] = {}


def register_robust(variant: Variant) -> Variant:
    ROBUST_VARIANTS[(variant.system, variant.name)] = variant
    return variant


register_robust(robust_variant(VARIANTS[("particle", "tr3")], "tr3_robust"))
register_robust(robust_variant(VARIANTS[("astrobee", "se3")], "se3_robust"))
register_robust(robust_variant(VARIANTS[("quadrotor", "se2xr")], "se2xr_robust"))
# the same with the feedforward lift u = π̃ + u_d (issue 15 §5: settled precision; the particle's deployed tr3xr3
# has that lift already)
register_robust(robust_variant(VARIANTS[("astrobee", "se3")], "se3_robust_ff", feedforward=True))
register_robust(robust_variant(VARIANTS[("quadrotor", "se2xr")], "se2xr_robust_ff", feedforward=True))


def reference_state(system, variant: Variant, s, keep_memory: bool = False, zero_integral: bool = False):
    """s0: s with the robot on its reference (x = x_d) and the memory as at a reset there (no integral, a_prev =
    h(s0, u_d)), or with keep_memory the memory of s unchanged, or with keep_memory and zero_integral the
    commands of s's memory kept and its integral 0. Φ_g acts on x and x_d alike (and on the memory as on the
    state; it rotates z, and 0 to 0), so Φ_g(s)0 = Φ_g(s0): p(s0) is invariant whenever p is."""
    s0 = dataclasses.replace(s, x=s.x_d)
    if s.memory is None or (keep_memory and not zero_integral):
        return s0
    if keep_memory:
        return dataclasses.replace(s0, memory=dataclasses.replace(s.memory, integral=jnp.zeros_like(s.memory.integral)))
    return dataclasses.replace(s0, memory=memory_init(system, variant, s0))


def zero_offset_variant(base: Variant, name: str, keep_memory: bool = False, zero_integral: bool = False) -> Variant:
    """`base` (a variant with the feedforward lift u = π̃ + u_d) with a zero-offset actor: the observation is
    (p(s), p(s0)) (reference_state) and the policy's normalised action is N(p(s)) - N(p(s0)) for its network N
    (policy.actor_mean). On the reference the action is exactly 0, so u = u_d: the reference is a fixed point of
    the closed loop on the nominal plant whatever the network learned. keep_memory=False: s0 has a fresh memory,
    so that point is (x = x_d, no integral) and the memory can still act at zero error; keep_memory=True: s0 keeps
    s's memory, so u = u_d whenever x = x_d, whatever the memory holds (no integral action at zero error);
    keep_memory and zero_integral: s0 keeps s's commands (with a delay, what is still pending) and has no
    integral, so u = u_d at x = x_d with z = 0 and the integral can act at zero error. The MDP,
    its reward and its group are base's; p(s0) is a function of the reference part of s (and of the memory),
    invariant because p is (verify-symmetry checks the pair)."""
    if zero_integral and not keep_memory:
        raise ValueError(f"{name}: zero_integral applies to a kept memory (a fresh one has no integral already)")
    if base.lift is not lift_add_reference and base.lift not in [f for f, _ in _RESIDUAL_LIFTS.values()]:
        raise ValueError(f"{base.key}: a zero-offset actor needs the feedforward lift u = π̃ + u_d or the residual "
                         f"lift u = c(s) + π̃ (u = u_d on the reference), not {base.lift.__name__}")

    def observe_pair(system, s):
        s0 = reference_state(system, base, s, keep_memory, zero_integral)
        return jnp.concatenate([base.observe(system, s), base.observe(system, s0)])

    observe_pair.__name__ = f"{base.observe.__name__}_and_at_reference"
    kept = (", commands kept, no integral" if zero_integral else ", memory kept") if keep_memory else ", fresh memory"
    return dataclasses.replace(base, name=name, layout=base.layout + _prefixed("ref.", base.layout),
                               observe=observe_pair, zero_offset=True,
                               description=base.description + f"; zero-offset actor N(p(s)) - N(p(s0)){kept}")


# zero-offset actors on the feedforward variants (issue 15 §5: the settled error is a bias of the network at zero
# error; this structure has none on the nominal plant). _zo: s0 with a fresh memory; _zm: s0 keeps the memory
register_robust(zero_offset_variant(ROBUST_VARIANTS[("astrobee", "se3_robust_ff")], "se3_robust_zo"))
register_robust(zero_offset_variant(ROBUST_VARIANTS[("quadrotor", "se2xr_robust_ff")], "se2xr_robust_zo"))
register_robust(zero_offset_variant(ROBUST_VARIANTS[("astrobee", "se3_robust_ff")], "se3_robust_zm", keep_memory=True))
register_robust(zero_offset_variant(ROBUST_VARIANTS[("quadrotor", "se2xr_robust_ff")], "se2xr_robust_zm",
                                    keep_memory=True))
# the residual lift u = c(s) + π̃ on the analytic controller, with the zero-offset actor (memory kept): on the
# reference c(s0) = u_d (the geometric controller's feedforward), so u = u_d there as with _zm
# (the quadrotor's on the gains re-tuned for model-mismatch plants, which fly both the nominal and realistic plants)
register_robust(robust_variant(VARIANTS[("astrobee", "se3")], "se3_robust_res", residual="geometric"))
register_robust(zero_offset_variant(ROBUST_VARIANTS[("astrobee", "se3_robust_res")], "se3_robust_rm",
                                    keep_memory=True))
register_robust(robust_variant(VARIANTS[("quadrotor", "se2xr")], "se2xr_robust_res", residual="geometric_realistic"))
register_robust(zero_offset_variant(ROBUST_VARIANTS[("quadrotor", "se2xr_robust_res")], "se2xr_robust_rm",
                                    keep_memory=True))
# _rm's s0 keeps the integral, so the integral cannot act at zero error: a constant force (a mass or centre-of-mass
# error) is held only by a steady position error (docs/robust_training.md, 2026-12-24). _ri: s0 keeps the commands
# and has no integral.
register_robust(zero_offset_variant(ROBUST_VARIANTS[("quadrotor", "se2xr_robust_res")], "se2xr_robust_ri",
                                    keep_memory=True, zero_integral=True))
register_robust(zero_offset_variant(ROBUST_VARIANTS[("astrobee", "se3_robust_res")], "se3_robust_ri",
                                    keep_memory=True, zero_integral=True))


def small_authority_residual(system: str, base: str, controller: str, authority: float, name: str) -> Variant:
    """_ri (the residual on `controller`, a zero-offset actor whose reference state keeps the commands and has no
    integral) with a correction of `authority` of the actuator range, u = c(s) + k scale π̃ (residual_lift)."""
    res = robust_variant(VARIANTS[(system, base)], f"{base}_robust_res_k{authority:g}", residual=controller,
                         authority=authority)
    return zero_offset_variant(res, name, keep_memory=True, zero_integral=True)


# _ri with a correction of small authority: with the full range the learned correction overshot the geometric
# controller's approach from large initial offsets (5-10 s), which set _ri's full-horizon error; trained with wider
# initial offsets too (the profile's robust.variants; docs/robust_training.md, 2026-12-25)
register_robust(small_authority_residual("astrobee", "se3", "geometric", 0.25, "se3_robust_ra"))
# The quadrotor's _ri with a correction of a quarter (_ra), half (_rh) or three quarters (_r3q) of the range (trials,
# not shipped): five of _ri's ten seeds diverge on 1-2 of 20 references at 0.7x the mass, where the geometric
# controller flies (docs/robust_training.md, "The quadrotor: a correction of half the range")
for _k, _name in [(0.25, "se2xr_robust_ra"), (0.5, "se2xr_robust_rh"), (0.75, "se2xr_robust_r3q")]:
    register_robust(small_authority_residual("quadrotor", "se2xr", "geometric_realistic", _k, _name))
# A fixed integral force in the lift ("se3_robust_i", commit a341a21) was trained once and failed (half the episodes
# terminated: docs/robust_training.md); it was removed.


def robust_variants(system: str | None = None) -> list[Variant]:
    """The robust variants (robust.py), of one system or all."""
    return [v for (s, _), v in ROBUST_VARIANTS.items() if system is None or s == system]


def full_reductions() -> dict[str, str]:
    """System -> the variant a deployed tracker uses by default (its largest reduction, `Variant.full_reduction`)."""
    out: dict[str, str] = {}
    for v in VARIANTS.values():
        if v.full_reduction:
            out.setdefault(v.system, v.name)
    return out


def full_reduction(system: str) -> str:
    """The name of `system`'s full-reduction variant; ConfigError naming the known systems if it has none."""
    known = full_reductions()
    if system not in known:
        raise ConfigError(f"unknown system '{system}'; known systems: {sorted(known)}")
    return known[system]


def variant_names(system: str) -> list[str]:
    return [v for (s, v) in VARIANTS if s == system]


def get_variant(system: str, name: str | None = None) -> Variant:
    """Look up a registered variant; None means the system's full reduction. (A robust variant's layout is the
    shipped profile's: `for_system` adapts it to another profile.)"""
    if name is None:
        name = full_reduction(system)
    try:
        return VARIANTS[(system, name)]
    except KeyError:
        if (system, name) in ROBUST_VARIANTS:
            return ROBUST_VARIANTS[(system, name)]
        known = variant_names(system) + [v.name for v in robust_variants(system)]
        if not known:
            raise ConfigError(f"unknown system '{system}'; known systems: {sorted(full_reductions())}") from None
        raise ConfigError(f"unknown variant '{name}' for system '{system}'; known variants: {known}") from None


def all_variants() -> list[Variant]:
    return list(VARIANTS.values())
