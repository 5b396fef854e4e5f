"""Numerical proof that a variant's (p, h) is an MDP homomorphism of the tracking MDP (paper, Thms. 1-3).

For random states s, actions u (inside the actuator limits), group elements g and one shared draw
of u_d+, report the largest residual of
  invariance   |p(Φ_g s) - p(s)|
  reward       |R(Φ_g s, Ψ_g u) - R(s, u)|
  transition   |p(τ(Φ_g s, Ψ_g u)) - p(τ(s, u))|
  lift         |h(s, lift(s, a)) - a| and |lift(Φ_g s, a) - Ψ_g lift(s, a)|: the lift inverts h and is equivariant
               (a lift that reads the state, u_d + π̃ or an analytic controller's c(s) + π̃, must transform with it)
  termination  |T(Φ_g s) - T(s)| and |T(τ(Φ_g s, Ψ_g u)) - T(τ(s, u))| (T = the system's termination, 0/1)
  distribution (robust variants, robust.py; 0 otherwise) the per-episode draws are G-invariant: Φ_g leaves the
               plant parameters theta unchanged, and the world-disturbance law W ~ N(μ, A A^T) is mapped to
               itself, |Φ_g μ - μ| and |(Φ_g A)(Φ_g A)^T - A A^T| (Φ_g acting on W as on the state)
  information  |rank ∂p/∂s - (dim S - dim G)|: p(s) keeps exactly the orbit space's information
For a robust variant s also carries theta, W, the lag state and the memory; Φ_g acts on them as the group's
act_state says (W and the memory's world-frame integral rotate), and the memory and lag are drawn at random.
Residuals are relative: divided by max(1, |reference value|), so float32 round-off on large
coordinates does not read as a broken symmetry. Dynamics are evaluated without saturation:
clipping at the actuator limits is the one place where a lifted reduction is only approximate
(Ψ_g u can leave the box that u was in), so actions and group shifts are drawn well inside it.

The information check: invariance alone is passed by an observation that drops information (a
constant p(s) is invariant). p must instead be a local coordinate chart of the orbit space S/G, so
the Jacobian of p(s) with respect to local coordinates of s (additive for vectors, R exp(hat δ) for
3x3 rotation fields; the step counter is not part of s; a robust variant's memory is, while theta, W and
the lag state are the hidden part of its state, never observed by design) has numerical rank dim S - dim G at
every sampled state: lower means p drops information, higher that it is not invariant. dim G comes from the
group's `dim` (variants.Group).
"""

from __future__ import annotations

import dataclasses
from dataclasses import dataclass

import jax
import jax.numpy as jnp

from . import lie, tracking
from .variants import Variant
from .systems import System
from . import robust

#: float32 round-off level, after the relative scaling above. A broken reduction shows up at O(1).
TOLERANCE = 1e-4

CHECKS = ("invariance", "reward", "transition", "lift", "termination", "distribution", "information")

#: A singular value of ∂p/∂s below this fraction of the largest counts as zero (float32 noise is ~1e-7,
#: the directions p does see are O(0.1-1)).
RANK_RTOL = 1e-4


@dataclass(frozen=True)
class Report:
    system: str
    variant: str
    group: str
    samples: int
    residuals: dict[str, float]
    #: information check: dim S, dim G, and the rank of ∂p/∂s seen (min, max)
    state_dim: int
    group_dim: int
    rank: tuple[int, int]
    tolerance: float = TOLERANCE

    @property
    def passed(self) -> bool:
        return all(v <= self.tolerance for v in self.residuals.values())

    def as_dict(self) -> dict:
        info = {"state_dim": self.state_dim, "group_dim": self.group_dim,
                "expected_rank": self.state_dim - self.group_dim, "rank_min": self.rank[0], "rank_max": self.rank[1]}
        return {
            "system": self.system,
            "variant": self.variant,
            "group": self.group,
            "samples": self.samples,
            "tolerance": self.tolerance,
            "residuals": self.residuals,
            "information": info,
            "passed": self.passed,
        }


def _fields(x):
    return [(f.name, getattr(x, f.name)) for f in dataclasses.fields(x)]


def _is_rotation(v) -> bool:
    return jnp.shape(v) == (3, 3)


def state_dimension(s: tracking.TrackingState) -> int:
    """dim S of the (observable) tracking state space (x, x_d, u_d[, memory]): a 3x3 field is a rotation (3), a
    vector its size."""
    n = s.u_d.size
    for x in (s.x, s.x_d):
        n += sum(3 if _is_rotation(v) else v.size for _, v in _fields(x))
    if s.memory is not None:
        n += s.memory.integral.size + s.memory.action.size
    return n


def _retract(s: tracking.TrackingState, delta) -> tracking.TrackingState:
    """The state at local coordinates delta around s (delta = 0 gives s)."""
    i = 0

    def take(n):
        nonlocal i
        out = delta[i : i + n]
        i += n
        return out

    parts = []
    for x in (s.x, s.x_d):
        new = {}
        for name, v in _fields(x):
            if _is_rotation(v):
                new[name] = v @ lie.so3_exp(take(3))
            else:
                new[name] = v + take(v.size).reshape(v.shape)
        parts.append(dataclasses.replace(x, **new))
    u_d = s.u_d + take(s.u_d.size)
    memory = s.memory
    if memory is not None:
        memory = dataclasses.replace(memory, integral=memory.integral + take(memory.integral.size),
                                     action=memory.action + take(memory.action.size))
    return dataclasses.replace(s, x=parts[0], x_d=parts[1], u_d=u_d, memory=memory)


def observation_rank(system: System, variant: Variant, s: tracking.TrackingState):
    """Numerical rank of ∂p/∂s at s (local coordinates of s, see the module docstring)."""
    n = state_dimension(s)
    J = jax.jacfwd(lambda d: variant.observe(system, _retract(s, d)))(jnp.zeros((n,), jnp.float32))
    sv = jnp.linalg.svd(J, compute_uv=False)
    return jnp.sum(sv > RANK_RTOL * jnp.max(sv))


def _rel(a, b):
    a, b = jnp.ravel(a), jnp.ravel(b)
    return jnp.max(jnp.abs(a - b) / jnp.maximum(1.0, jnp.abs(b)))


def _sample_action(system: System, key):
    """u uniformly in the middle half of the actuator box."""
    lo, hi = system.u_lower, system.u_upper
    mid, half = 0.5 * (lo + hi), 0.25 * (hi - lo)
    return mid + half * jax.random.uniform(key, (system.action_dim,), minval=-1.0, maxval=1.0)


def _robust_spread(system: System, s, key):
    """A robust state with the lag inside the box and the memory at random (not only their reset values)."""
    k1, k2, k3 = jax.random.split(key, 3)
    mem = s.memory
    if mem is not None:
        mem = dataclasses.replace(mem, integral=jax.random.normal(k1, (3,)) * 0.5,
                                  action=jax.random.uniform(k2, mem.action.shape, minval=-0.5, maxval=0.5))
    lag = jax.vmap(lambda k: _sample_action(system, k))(jax.random.split(k3, s.lag.shape[0])) if s.lag.ndim == 2 \
        else _sample_action(system, k3)  # with a command delay: (y, pending commands)
    return dataclasses.replace(s, lag=lag, memory=mem)


def _distribution(system: System, variant: Variant, s, g, gs):
    """The per-episode draws are G-invariant (module docstring): theta unchanged, N(μ, A A^T) mapped to itself."""

    theta = jnp.max(jnp.stack([_rel(a, b) for a, b in zip(jax.tree_util.tree_leaves(gs.plant),
                                                          jax.tree_util.tree_leaves(s.plant))]))
    mu, A = robust.wind_law(system)
    act = lambda w: variant.group.act_state(system, g, dataclasses.replace(s, disturbance=w)).disturbance  # noqa: E731
    gA = jax.vmap(act, in_axes=1, out_axes=1)(A)
    return jnp.maximum(theta, jnp.maximum(_rel(act(mu), mu), _rel(gA @ gA.T, A @ A.T)))


def _one_sample(system: System, variant: Variant, key):
    ks, ku, kg, ka, kn = jax.random.split(key, 5)
    s = tracking.initial_state(system, ks, variant)
    # Spread u_d over the box too, not only around ρ's mean.
    s = dataclasses.replace(s, u_d=_sample_action(system, kn))
    if variant.robust:
        s = _robust_spread(system, s, jax.random.fold_in(key, 11))
    u = _sample_action(system, ku)
    g = variant.group.sample(system, kg)
    gs = variant.group.act_state(system, g, s)
    gu = variant.group.act_action(system, g, u)
    u_d_next = system.sample_rho(jax.random.fold_in(key, 7))

    invariance = _rel(variant.observe(system, gs), variant.observe(system, s))
    reward = _rel(tracking.reward(system, gs, gu), tracking.reward(system, s, u))
    next_s = tracking.transition(system, s, u, u_d_next, variant)
    next_gs = tracking.transition(system, gs, gu, u_d_next, variant)
    distribution = _distribution(system, variant, s, g, gs) if variant.robust else jnp.float32(0.0)
    transition = _rel(variant.observe(system, next_gs), variant.observe(system, next_s))
    a = jax.random.uniform(ka, (system.action_dim,), minval=-0.5, maxval=0.5)
    lifted = variant.lift(system, s, a)
    lift = jnp.maximum(_rel(variant.action_map(system, s, lifted), a),
                       _rel(variant.lift(system, gs, a), variant.group.act_action(system, g, lifted)))

    def term(z):
        return system.terminated(z.x, z.x_d).astype(jnp.float32)

    termination = jnp.maximum(jnp.abs(term(gs) - term(s)), jnp.abs(term(next_gs) - term(next_s)))
    return (jnp.stack([invariance, reward, transition, lift, termination, distribution]),
            observation_rank(system, variant, s))


def verify_variant(system: System, variant: Variant, samples: int = 512, seed: int = 0) -> Report:
    """Check one variant on `samples` random (s, u, g) triples; returns the max residual per check (a robust
    variant in the MDP of its own section, robust.for_variant)."""
    system = robust.for_variant(system, variant)
    keys = jax.random.split(jax.random.PRNGKey(seed), samples)
    res, rank = jax.jit(jax.vmap(lambda k: _one_sample(system, variant, k)))(keys)
    worst = jnp.max(res, axis=0)
    residuals = {name: float(v) for name, v in zip(CHECKS, worst)}
    n = state_dimension(tracking.initial_state(system, jax.random.PRNGKey(0), variant))
    k = variant.group.dim
    lo, hi = int(jnp.min(rank)), int(jnp.max(rank))
    residuals["information"] = float(max(abs(lo - (n - k)), abs(hi - (n - k))))
    return Report(
        system=system.name,
        variant=variant.name,
        group=variant.group.name,
        samples=samples,
        residuals=residuals,
        state_dim=n,
        group_dim=k,
        rank=(lo, hi),
    )


def format_table(reports: list[Report]) -> str:
    header = f"{'system':<10} {'variant':<9} {'group':<11} " + " ".join(f"{c:>11}" for c in CHECKS) + "  result"
    lines = [header, "-" * len(header)]
    for r in reports:
        vals = " ".join(f"{r.residuals[c]:11.2e}" for c in CHECKS)
        lines.append(f"{r.system:<10} {r.variant:<9} {r.group:<11} {vals}  {'PASS' if r.passed else 'FAIL'}")
    lines.append(f"tolerance: {TOLERANCE:.0e} (relative, float32); actions drawn inside the actuator limits; "
                 "information = |rank dp/ds - (dim S - dim G)|")
    return "\n".join(lines)
