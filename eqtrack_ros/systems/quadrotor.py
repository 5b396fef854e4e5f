"""Quadrotor: four rotor thrusts, gravity along -e3 (paper, Example Quadrotor; Mellinger & Kumar 2011)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import jax.numpy as jnp

from .base import ProfileBase
from .rigid_body import RigidBody, RigidBodyCosts, RigidBodyInitial, RigidBodyState


@dataclass(frozen=True)
class QuadrotorPhysical:
    mass: float  # kg
    inertia: tuple[float, float, float]  # kg·m^2
    arm_length: float  # m, rotor to centre (ℓ)
    yaw_moment_coefficient: float  # m, c = k_m / k_f
    gravity: float  # m/s^2


@dataclass(frozen=True)
class QuadrotorProfile(ProfileBase):
    physical: QuadrotorPhysical
    costs: RigidBodyCosts
    initial: RigidBodyInitial


@dataclass(frozen=True)
class Quadrotor(RigidBody):
    """u = (u1, u2, u3, u4) rotor thrusts [N]; mixer exactly as the paper."""

    profile: QuadrotorProfile
    name: ClassVar[str] = "quadrotor"
    action_dim: ClassVar[int] = 4
    action_labels: ClassVar[tuple[str, ...]] = ("rotor1", "rotor2", "rotor3", "rotor4")
    state_size: ClassVar[int] = 18

    @property
    def gravity(self) -> float:
        return self.profile.physical.gravity

    @property
    def hover_thrust(self) -> float:
        """Per-rotor thrust [N] that holds a level hover: m g / 4."""
        return self.mass * self.gravity / 4.0

    @property
    def mixer(self):
        """4x4 matrix M with (f_z, mu_x, mu_y, mu_z) = M u."""
        p = self.profile.physical
        l, c = p.arm_length, p.yaw_moment_coefficient
        return jnp.array(
            [[1.0, 1.0, 1.0, 1.0], [l, 0.0, -l, 0.0], [0.0, l, 0.0, -l], [c, -c, c, -c]], dtype=jnp.float32
        )

    def wrench(self, u):
        """f = (0, 0, sum u), mu = (ℓ(u1 - u3), ℓ(u2 - u4), c(u1 - u2 + u3 - u4))."""
        # Written out, not as mixer @ u: a fused multiply-add in the matmul leaves a ~1e-9 N·m torque
        # at exact hover, which the open-loop-unstable attitude dynamics then amplify.
        p = self.profile.physical
        l, c = p.arm_length, p.yaw_moment_coefficient
        mu = jnp.stack([l * (u[0] - u[2]), l * (u[1] - u[3]), c * ((u[0] + u[2]) - (u[1] + u[3]))])
        thrust = (u[0] + u[2]) + (u[1] + u[3])
        return mu, jnp.stack([jnp.zeros_like(thrust), jnp.zeros_like(thrust), thrust])

    def rotors_from_wrench(self, thrust, mu):
        """Inverse mixer: collective thrust [N] and body torque [N·m] -> rotor thrusts [N]."""
        return jnp.linalg.solve(self.mixer, jnp.concatenate([jnp.atleast_1d(thrust), mu]))

    def inverse_dynamics(self, x: RigidBodyState, xdot):
        """Rotor thrusts producing twist rate xdot; the lateral body force it would need is dropped
        (zero for a dynamically feasible, e.g. differentially flat, reference)."""
        mu, f = RigidBody.inverse_dynamics(self, x, xdot)
        return self.rotors_from_wrench(f[2], mu)
