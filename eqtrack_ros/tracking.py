"""The tracking MDP of the paper (Def. 3), as a pure, jittable, vmappable environment.

State s = (x, x_d, u_d); action u; transitions x+ = f(x, u), x_d+ = f(x_d, u_d), u_d+ ~ ρ;
reward R(s, u) = -J_X(x, x_d) - J_U(u, u_d). A variant (variants.py) only changes what the
policy observes, p(s), and how its normalised action is lifted to u.

API in the gymnax/brax style:
    obs, state = env.reset(key)
    obs, state, reward, done, info = env.step(key, state, action)
`step` auto-resets: when an episode ends, the returned obs/state are those of a fresh episode
(`jnp.where` over the state tree), and info carries `terminated`/`truncated` for the old one.
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from .variants import Variant, for_system, get_variant
from .systems import System, make_system
from .robust import training_system
from . import robust


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class TrackingState:
    """s = (x, x_d, u_d) plus the step counter t of the current episode.

    The robust variants (robust.py) extend it with the per-episode plant parameters `plant` (theta), the
    world-frame disturbance force `disturbance` (W), the actuator-lag state `lag` (y) and the policy's
    `memory` (m); None (an empty pytree) for every other variant, whose MDP is unchanged."""

    x: object
    x_d: object
    u_d: jax.Array
    t: jax.Array
    plant: object = None
    disturbance: object = None
    lag: object = None
    memory: object = None


def transition(system: System, s: TrackingState, u, u_d_next, variant: Variant | None = None) -> TrackingState:
    """τ(s, u) with the draw u_d+ given: (f(x, u), f(x_d, u_d), u_d+); for a robust state the plant is the
    episode's (theta, W, lag) and the memory is updated (robust.py; needs the variant for h)."""
    if s.plant is None:
        return TrackingState(x=system.step(s.x, u), x_d=system.step(s.x_d, s.u_d), u_d=u_d_next, t=s.t + 1)

    x_next, lag = robust.plant_step(system, s.plant, s.disturbance, s.lag, s.x, u)
    memory = None if s.memory is None else robust.memory_update(system, variant, s, u)
    return TrackingState(x=x_next, x_d=system.step(s.x_d, s.u_d), u_d=u_d_next, t=s.t + 1, plant=s.plant,
                         disturbance=s.disturbance, lag=lag, memory=memory)


def reward(system: System, s: TrackingState, u):
    """R(s, u) = -J_X(x, x_d) - J_U(u, u_d) (paper, eq. tracking_mdp_reward); a robust state adds the robust
    section's optional precision term (robust.Precision, 0 by default)."""
    r = -system.tracking_cost(s.x, s.x_d) - system.effort_cost(u, s.u_d)
    if s.plant is not None:
        r = r - robust.precision_cost(system, s.x, s.x_d)
    return r


def _noise_size(system: System) -> int:
    return system.reference_noise_size + system.perturb_noise_size + system.action_dim


def initial_state_from_noise(system: System, z) -> TrackingState:
    """s_0 from one standard-normal vector (see System: one PRNG call per reset)."""
    a = system.reference_noise_size
    b = a + system.perturb_noise_size
    x_d = system.reference_from_noise(z[:a])
    x = system.perturb_from_noise(z[a:b], x_d)
    return TrackingState(x=x, x_d=x_d, u_d=system.rho_from_noise(z[b:]), t=jnp.int32(0))


def initial_state(system: System, key, variant: Variant | None = None) -> TrackingState:
    """s_0: x_d from the profile's reference distribution, x offset from it, u_d ~ ρ (a robust variant: from
    the robust section's training distribution, plus theta, W, lag and memory: robust_initial_state)."""
    if variant is not None and variant.robust:
        return robust_initial_state(system, variant, jax.random.normal(key, (robust_noise_size(system),)))
    return initial_state_from_noise(system, jax.random.normal(key, (_noise_size(system),)))


def robust_noise_size(system: System) -> int:

    return _noise_size(system) + robust.noise_size(system)


def robust_initial_state(system: System, variant: Variant, z) -> TrackingState:
    """s_0 of a robust variant: (x, x_d, u_d) from the training system (robust rho/initial overrides), theta and
    W drawn per episode, the actuators at u_d (lag y = u_d; with a command delay u_d also pending), memory reset
    (robust.memory_init)."""

    n = _noise_size(system)
    s = initial_state_from_noise(robust.training_system(system), z[:n])
    params, wind = robust.draw(system, z[n:])
    s = TrackingState(x=s.x, x_d=s.x_d, u_d=s.u_d, t=s.t, plant=params, disturbance=wind,
                      lag=robust.initial_lag(system, s.u_d))
    return dataclasses.replace(s, memory=robust.memory_init(system, variant, s))


class TrackingEnv:
    """Tracking MDP for one (system, variant); normalised actions in, p(s) out."""

    def __init__(self, system: System | str, variant: Variant | str | None = None):
        self.system = make_system(system) if isinstance(system, str) else system
        if variant is None or isinstance(variant, str):
            variant = get_variant(self.system.name, variant)
        if variant.system != self.system.name:
            raise ValueError(f"variant {variant.key} does not belong to system '{self.system.name}'")
        self.system = robust.for_variant(self.system, variant)  # a robust variant's section (its own changes)
        self.variant = for_system(variant, self.system)  # a robust variant's memory fields: this profile's

    @property
    def obs_size(self) -> int:
        return self.variant.obs_size

    @property
    def action_size(self) -> int:
        return self.system.action_dim

    @property
    def episode_steps(self) -> int:
        return self.system.profile.termination.episode_steps

    def observe(self, s: TrackingState):
        return self.variant.observe(self.system, s)

    def command(self, s: TrackingState, action):
        """Normalised policy action -> actuator command: lift, then clip (the one place limits apply)."""
        return self.variant.command(self.system, s, action)

    def reset(self, key):
        s = initial_state(self.system, key, self.variant)
        return self.observe(s), s

    def step(self, key, s: TrackingState, action):
        m = self.system.action_dim
        if self.variant.robust:  # u_d+ from the training system's ρ (robust overrides); a fresh robust s_0

            rho_system = training_system(self.system)
            z = jax.random.normal(key, (m + robust_noise_size(self.system),))
            fresh = lambda z0: robust_initial_state(self.system, self.variant, z0)  # noqa: E731
        else:
            rho_system = self.system
            z = jax.random.normal(key, (m + _noise_size(self.system),))  # u_d+ and a fresh s_0 in one draw
            fresh = lambda z0: initial_state_from_noise(self.system, z0)  # noqa: E731
        u = self.command(s, action)
        r = reward(self.system, s, u)
        s_next = transition(self.system, s, u, rho_system.rho_from_noise(z[:m]), self.variant)
        terminated = self.system.terminated(s_next.x, s_next.x_d)
        truncated = (s_next.t >= self.episode_steps) & ~terminated
        penalty = self.system.profile.termination.penalty
        r = r - penalty * terminated.astype(r.dtype)
        done = terminated | truncated
        s_reset = fresh(z[m:])
        s_out = jax.tree_util.tree_map(lambda a, b: jnp.where(done, a, b), s_reset, s_next)
        info = {"terminated": terminated, "truncated": truncated, "obs_final": self.observe(s_next)}
        return self.observe(s_out), s_out, r, done, info
