"""Analytic tracking controllers behind the same `Controller` interface as a learned policy.

These are what a user would run instead of RL, so they are meant as a fair, strong comparison:
feedback on the pose/twist error plus the reference's own feedforward u_d (which references/ derives
from the system's inverse dynamics), with saturation handled so that the limited actuators are spent
on what matters most.

* particle `pd`:        u = u_d + m (-k_p (r - r_d) - k_d (v - v_d)), then the direction-preserving
                        saturation below.
* astrobee `geometric`: SE(3) PD with feedforward, fully actuated (Lee, Leok & McClamroch 2010 for the
                        attitude; body force from the world-frame acceleration command):
                          a_c = p''_d - k_p e_r - k_d e_v           (world, e_v = R v - R_d v_d)
                          f   = m R^T a_c                           (since p'' = R f / m)
                          mu  = -k_R e_R - k_w e_w + w x J w - J (hat(w) R^T R_d w_d - R^T R_d w'_d)
                        with e_R = vee(R_d^T R - R^T R_d) / 2, e_w = w - R^T R_d w_d; gains k_R, k_w scaled
                        by J per axis. Force and torque vectors are each scaled down as a whole when a
                        component exceeds its limit (keeps the direction; per-channel clipping would not).
* quadrotor `geometric`: Lee-Leok-McClamroch (2010) / Mellinger-Kumar (2011):
                          F = m (p''_d - k_p e_r - k_d e_v + g e3), thrust T = F . R e3,
                          R_c = [b1c b2c b3c], b3c = F/|F|, b2c = b3c x b1d / |.|, b1d = R_d e1 (reference heading),
                          mu = J (-k_R e_R - k_w e_w) + w x J w - J (hat(w) R^T R_c w_d - R^T R_c w'_d)
                        (e_R, e_w against R_c; w_d, w'_d are the reference's flatness feedforward). Rotor
                        allocation through the system's inverse mixer with priorities: collective thrust first,
                        then roll/pitch torque, then yaw torque are scaled down just enough to keep all rotor
                        thrusts in [0, 3] N (yaw is the least important axis and the weakest: c = 0.0244 m).

Gains are natural frequencies (rad/s) and damping ratios, multiplied by the mass / inertia, so they
read the same on every system. How they were chosen: a grid search (`bench/tune_controllers.py`) on
Lissajous references from a *tuning* seed (1000; evaluation uses seed 0), all gain sets in one vmapped
rollout: among the gain sets within 5 % of the lowest full-horizon position RMS, the one with the lowest
sum of the other Table I columns (each normalised by its best on the grid). The grids and the results are
in BENCHMARKS.md, section "Evaluation". All commands end in `system.clip`, the one place limits are enforced.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any, Callable

import jax.numpy as jnp

from . import lie, registry
from .systems import System
from .systems.rigid_body import E3
from .config import ConfigError


@dataclass(frozen=True)
class Controller:
    """`command(s) -> u` plus what a log or a diagnostics message should say about it."""

    name: str  # e.g. "policy:quadrotor/se2xr" or "geometric"
    system: System
    command: Callable[[Any], Any]  # TrackingState -> u (clipped, actuator units)
    # A controller with memory (a robust policy, robust.py): command reads s.memory; the caller (tracker core,
    # evaluation) starts it with memory_init(s) and carries memory_update(s, u) to the next control step.
    memory_init: Callable[[Any], Any] | None = None  # TrackingState -> memory
    memory_update: Callable[[Any, Any], Any] | None = None  # (TrackingState with memory, u) -> next memory
    digest: str = ""  # a learned policy's weights digest (Policy.digest): which file flew, for an offline replay

    def __call__(self, s):
        return self.command(s)


@dataclass(frozen=True)
class Gains:
    """Translational (omega_p, zeta_p) and rotational (omega_R, zeta_R) loop natural frequencies [rad/s]."""

    omega_p: float
    zeta_p: float = 1.0
    omega_R: float = 0.0
    zeta_R: float = 1.0

    @property
    def k_p(self):
        return self.omega_p**2

    @property
    def k_d(self):
        return 2.0 * self.zeta_p * self.omega_p

    @property
    def k_R(self):
        return self.omega_R**2

    @property
    def k_w(self):
        return 2.0 * self.zeta_R * self.omega_R


# Chosen by bench/tune_controllers.py (tuning seed 1000, 10 references x 100 s, the evaluation protocol
# otherwise; grids, rule and results in BENCHMARKS.md "Evaluation"). The rotational gains were tuned while
# e_R lacked Lee's 1/2 (twice the angle): (omega_R, 1) then is (sqrt(2) omega_R, 1/sqrt(2)) now, same law.
DEFAULT_GAINS: dict[tuple[str, str], Gains] = {
    ("particle", "pd"): Gains(omega_p=2.0, zeta_p=1.0),
    ("astrobee", "geometric"): Gains(omega_p=1.2, zeta_p=1.0, omega_R=2.0**0.5, zeta_R=0.5**0.5),
    ("quadrotor", "geometric"): Gains(omega_p=4.0, zeta_p=0.7, omega_R=20.0 * 2.0**0.5, zeta_R=0.5**0.5),
    # The same law re-tuned on the `realistic` plant (plants/sets/realistic.yaml: 25 ms motor lag and one period
    # of command delay, on which the gains above diverge on every reference): `bench/tune_controllers.py --system
    # quadrotor --plant realistic --grid-scale 0.25 0.5 1` (tuning seed 1000; BENCHMARKS.md "Robustness"). The
    # fair analytic baseline on that plant. (Astrobee's and the particle's gains, re-tuned there, come out
    # within the rule's tolerance of the ones above, so they have no second set.)
    ("quadrotor", "geometric_realistic"): Gains(omega_p=4.0, zeta_p=1.0, omega_R=12.0, zeta_R=1.0),
}


def scale_into_box(u, lower, upper):
    """Scale u toward 0 by the largest factor in (0, 1] that puts it inside [lower, upper] (needs lower < 0 < upper)."""
    ratio = jnp.maximum(jnp.where(u > 0, u / upper, 0.0), jnp.where(u < 0, u / lower, 0.0))
    return u / jnp.maximum(1.0, jnp.max(ratio))


def _largest_step(a, b, lower, upper):
    """Largest lam in [0, 1] with lower <= a + lam b <= upper component-wise (a assumed inside)."""
    safe_b = jnp.where(b == 0, 1.0, b)
    hi = jnp.where(b > 0, (upper - a) / safe_b, jnp.where(b < 0, (lower - a) / safe_b, jnp.inf))
    return jnp.clip(jnp.min(hi), 0.0, 1.0)


def _attitude_errors(R, w, R_c, w_c):
    """e_R = vee(R_c^T R - R^T R_c) / 2, e_w = w - R^T R_c w_c (Lee et al. 2010); e_R ≈ the small rotation angle.

    (lie.vee reads the skew part, W -> (W - W^T)/2 as a vector, so the Lee's 1/2 is written here.)
    """
    e_R = 0.5 * lie.vee(R_c.T @ R - R.T @ R_c)
    return e_R, w - R.T @ R_c @ w_c


def _reference_twist_rates(system, s):
    """(w'_d, v'_d) of the reference from its u_d through the system's own dynamics."""
    mu, f = system.wrench(s.u_d)
    return system.twist_rate(s.x_d.R, s.x_d.w, s.x_d.v, mu, f)


def particle_pd(system: System, gains: Gains | None = None) -> Controller:
    """PD on (r - r_d, v - v_d) plus the feedforward force u_d (N)."""
    g = gains or DEFAULT_GAINS[("particle", "pd")]
    m = system.profile.physical.mass

    def command(s):
        x, x_d = s.x, s.x_d
        fb = m * (-g.k_p * (x.r - x_d.r) - g.k_d * (x.v - x_d.v))
        return system.clip(scale_into_box(s.u_d + fb, system.u_lower, system.u_upper))

    return Controller(name="pd", system=system, command=command)


def astrobee_geometric(system: System, gains: Gains | None = None) -> Controller:
    """SE(3) geometric PD with feedforward for the fully actuated Astrobee: u = (mu [N·m], f [N])."""
    g = gains or DEFAULT_GAINS[("astrobee", "geometric")]
    m, J = system.mass, system.inertia

    def command(s):
        x, x_d = s.x, s.x_d
        w_dot_d, v_dot_d = _reference_twist_rates(system, s)
        a_d = x_d.R @ (v_dot_d + jnp.cross(x_d.w, x_d.v))  # world acceleration of the reference
        e_r = x.r - x_d.r
        e_v = x.R @ x.v - x_d.R @ x_d.v
        f = m * (x.R.T @ (a_d - g.k_p * e_r - g.k_d * e_v))
        e_R, e_w = _attitude_errors(x.R, x.w, x_d.R, x_d.w)
        RtRd = x.R.T @ x_d.R
        mu = (
            J * (-g.k_R * e_R - g.k_w * e_w)
            + jnp.cross(x.w, J * x.w)
            - J * (jnp.cross(x.w, RtRd @ x_d.w) - RtRd @ w_dot_d)
        )
        lo, hi = system.u_lower, system.u_upper
        u = jnp.concatenate([scale_into_box(mu, lo[:3], hi[:3]), scale_into_box(f, lo[3:], hi[3:])])
        return system.clip(u)

    return Controller(name="geometric", system=system, command=command)


def quadrotor_geometric(system: System, gains: Gains | None = None) -> Controller:
    """Lee-Leok-McClamroch / Mellinger-Kumar tracking controller -> rotor thrusts [N] with prioritised saturation."""
    g = gains or DEFAULT_GAINS[("quadrotor", "geometric")]
    m, J, grav = system.mass, system.inertia, system.gravity

    def command(s):
        x, x_d = s.x, s.x_d
        w_dot_d, v_dot_d = _reference_twist_rates(system, s)
        a_d = x_d.R @ (v_dot_d + jnp.cross(x_d.w, x_d.v)) + grav * E3  # = p''_d + g e3
        e_r = x.r - x_d.r
        e_v = x.R @ x.v - x_d.R @ x_d.v
        F = m * (a_d - g.k_p * e_r - g.k_d * e_v)
        thrust = jnp.dot(F, x.R @ E3)
        b3 = F / jnp.maximum(jnp.linalg.norm(F), 1e-6)
        b2 = jnp.cross(b3, x_d.R[:, 0])
        b2 = b2 / jnp.maximum(jnp.linalg.norm(b2), 1e-6)
        R_c = jnp.stack([jnp.cross(b2, b3), b2, b3], axis=1)
        e_R, e_w = _attitude_errors(x.R, x.w, R_c, x_d.w)
        RtRc = x.R.T @ R_c
        mu = (
            J * (-g.k_R * e_R - g.k_w * e_w)
            + jnp.cross(x.w, J * x.w)
            - J * (jnp.cross(x.w, RtRc @ x_d.w) - RtRc @ w_dot_d)
        )
        return system.clip(allocate(system, thrust, mu))

    return Controller(name="geometric", system=system, command=command)


def quadrotor_geometric_realistic(system: System, gains: Gains | None = None) -> Controller:
    """quadrotor_geometric with the gains tuned on the `realistic` plant (DEFAULT_GAINS)."""
    c = quadrotor_geometric(system, gains or DEFAULT_GAINS[("quadrotor", "geometric_realistic")])
    return Controller(name="geometric_realistic", system=system, command=c.command)


def allocate(system, thrust, mu):
    """Rotor thrusts for (thrust [N], mu [N·m]) with priorities thrust > roll/pitch > yaw under the limits."""
    lo, hi = system.u_lower, system.u_upper
    zero = jnp.zeros(())
    u_T = system.clip(system.rotors_from_wrench(thrust, jnp.zeros(3)))  # equal rotors, clipped
    u_xy = system.rotors_from_wrench(zero, jnp.stack([mu[0], mu[1], zero]))
    u_z = system.rotors_from_wrench(zero, jnp.stack([zero, zero, mu[2]]))
    lam_xy = _largest_step(u_T, u_xy, lo, hi)
    base = u_T + lam_xy * u_xy
    lam_z = _largest_step(base, u_z, lo, hi)
    return base + lam_z * u_z


_REGISTRY = {
    "particle": {"pd": particle_pd},
    "astrobee": {"geometric": astrobee_geometric},
    "quadrotor": {"geometric": quadrotor_geometric, "geometric_realistic": quadrotor_geometric_realistic},
}
# the same names in registry.py (jax-free, for start-up checks): the two must agree
registry.check_implemented("analytic controllers", {s: tuple(c) for s, c in _REGISTRY.items() if c},
                           registry.CONTROLLERS)


def controller_names(system: System | str) -> list[str]:
    """Analytic controllers available for a system; the first is the system's analytic controller (Table I, the
    default of `eqtrack robustness`), the others re-tuned versions of it (for model-mismatch plants)."""
    return registry.controller_names(system if isinstance(system, str) else system.name)


def make_controller(system: System, name: str | None = None, gains: Gains | None = None) -> Controller:
    """Analytic controller `name` (default: the system's only one) for `system`, optionally with other gains."""
    names = controller_names(system)
    if name is None:
        name = names[0]
    if name not in names:
        raise ConfigError(f"unknown controller '{name}' for system '{system.name}'; known: {names}")
    return _REGISTRY[system.name][name](system, gains)
