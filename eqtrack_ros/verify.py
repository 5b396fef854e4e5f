"""Numerical proof that a variant's (p, h) is an MDP homomorphism of the tracking MDP (paper, Thms. 1-3).

For random states s, actions u (inside the actuator limits), group elements g and one shared draw
of u_d+, report the largest residual of
  invariance   |p(Φ_g s) - p(s)|
  reward       |R(Φ_g s, Ψ_g u) - R(s, u)|
  transition   |p(τ(Φ_g s, Ψ_g u)) - p(τ(s, u))|
  lift         |h(s, lift(s, a)) - a|
Residuals are relative: divided by max(1, |reference value|), so float32 round-off on large
coordinates does not read as a broken symmetry. Dynamics are evaluated without saturation:
clipping at the actuator limits is the one place where a lifted reduction is only approximate
(Ψ_g u can leave the box that u was in), so actions and group shifts are drawn well inside it.
"""

from __future__ import annotations

from dataclasses import dataclass

import jax
import jax.numpy as jnp

from . import tracking
from .quotients import Variant
from .systems import System

#: float32 round-off level, after the relative scaling above. A broken reduction shows up at O(1).
TOLERANCE = 1e-4

CHECKS = ("invariance", "reward", "transition", "lift")


@dataclass(frozen=True)
class Report:
    system: str
    variant: str
    group: str
    samples: int
    residuals: dict[str, float]
    tolerance: float = TOLERANCE

    @property
    def passed(self) -> bool:
        return all(v <= self.tolerance for v in self.residuals.values())

    def as_dict(self) -> dict:
        return {
            "system": self.system,
            "variant": self.variant,
            "group": self.group,
            "samples": self.samples,
            "tolerance": self.tolerance,
            "residuals": self.residuals,
            "passed": self.passed,
        }


def _rel(a, b):
    a, b = jnp.ravel(a), jnp.ravel(b)
    return jnp.max(jnp.abs(a - b) / jnp.maximum(1.0, jnp.abs(b)))


def _sample_action(system: System, key):
    """u uniformly in the middle half of the actuator box."""
    lo, hi = system.u_lower, system.u_upper
    mid, half = 0.5 * (lo + hi), 0.25 * (hi - lo)
    return mid + half * jax.random.uniform(key, (system.action_dim,), minval=-1.0, maxval=1.0)


def _one_sample(system: System, variant: Variant, key):
    ks, ku, kg, ka, kn = jax.random.split(key, 5)
    s = tracking.initial_state(system, ks)
    # Spread u_d over the box too, not only around ρ's mean.
    s = tracking.TrackingState(x=s.x, x_d=s.x_d, u_d=_sample_action(system, kn), t=s.t)
    u = _sample_action(system, ku)
    g = variant.group.sample(system, kg)
    gs = variant.group.act_state(system, g, s)
    gu = variant.group.act_action(system, g, u)
    u_d_next = system.sample_rho(jax.random.fold_in(key, 7))

    invariance = _rel(variant.observe(system, gs), variant.observe(system, s))
    reward = _rel(tracking.reward(system, gs, gu), tracking.reward(system, s, u))
    next_s = tracking.transition(system, s, u, u_d_next)
    next_gs = tracking.transition(system, gs, gu, u_d_next)
    transition = _rel(variant.observe(system, next_gs), variant.observe(system, next_s))
    a = jax.random.uniform(ka, (system.action_dim,), minval=-0.5, maxval=0.5)
    lift = _rel(variant.action_map(system, s, variant.lift(system, s, a)), a)
    return jnp.stack([invariance, reward, transition, lift])


def verify_variant(system: System, variant: Variant, samples: int = 512, seed: int = 0) -> Report:
    """Check one variant on `samples` random (s, u, g) triples; returns the max residual per check."""
    keys = jax.random.split(jax.random.PRNGKey(seed), samples)
    res = jax.jit(jax.vmap(lambda k: _one_sample(system, variant, k)))(keys)
    worst = jnp.max(res, axis=0)
    return Report(
        system=system.name,
        variant=variant.name,
        group=variant.group.name,
        samples=samples,
        residuals={name: float(v) for name, v in zip(CHECKS, worst)},
    )


def format_table(reports: list[Report]) -> str:
    header = f"{'system':<10} {'variant':<9} {'group':<11} " + " ".join(f"{c:>11}" for c in CHECKS) + "  result"
    lines = [header, "-" * len(header)]
    for r in reports:
        vals = " ".join(f"{r.residuals[c]:11.2e}" for c in CHECKS)
        lines.append(f"{r.system:<10} {r.variant:<9} {r.group:<11} {vals}  {'PASS' if r.passed else 'FAIL'}")
    lines.append(f"tolerance: {TOLERANCE:.0e} (relative, float32); actions drawn inside the actuator limits")
    return "\n".join(lines)
