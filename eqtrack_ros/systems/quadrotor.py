"""Quadrotor: four rotor thrusts, gravity along -e3 (paper, Example Quadrotor; Mellinger & Kumar 2011)."""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import jax.numpy as jnp

from .base import ProfileBase, as_array, uniform_from_normal
from .rigid_body import RigidBody, RigidBodyCosts, RigidBodyInitial, RigidBodyState


@dataclass(frozen=True)
class QuadrotorPhysical:
    mass: float  # kg
    inertia: tuple[float, float, float]  # kg·m^2
    arm_length: float  # m, rotor to centre (ℓ)
    yaw_moment_coefficient: float  # m, c = k_m / k_f
    gravity: float  # m/s^2


@dataclass(frozen=True)
class QuadrotorRho:
    """ρ for the quadrotor: hover plus Gaussian collective-thrust and body-torque noise, mapped to the
    rotors by the inverse mixer and clipped.

    Independent per-rotor noise cannot do this: it puts ~5x more noise on roll/pitch torque than on
    yaw torque, and roll/pitch noise integrates twice into tilt and then into falling, so the open-
    loop reference leaves every bound before it has explored yaw rates or thrust changes. Noise per
    wrench channel keeps the reference upright while still covering what planned references need.
    """

    thrust_std: float  # N, collective thrust (mean: m g)
    torque_std: tuple[float, float, float]  # N·m, body torque (mean: 0)


@dataclass(frozen=True)
class QuadrotorInitial(RigidBodyInitial):
    """As for every rigid body, plus its own yaw-rate range (yawing at constant rate is a valid hover
    reference; a roll/pitch spin is not, so the two ranges differ)."""

    reference_yaw_rate: float = 0.0  # rad/s, half-width of ω_d,z


@dataclass(frozen=True)
class QuadrotorProfile(ProfileBase):
    physical: QuadrotorPhysical
    costs: RigidBodyCosts
    initial: QuadrotorInitial
    rho: QuadrotorRho


@dataclass(frozen=True)
class Quadrotor(RigidBody):
    """u = (u1, u2, u3, u4) rotor thrusts [N]; mixer exactly as the paper."""

    profile: QuadrotorProfile
    name: ClassVar[str] = "quadrotor"
    action_dim: ClassVar[int] = 4
    action_labels: ClassVar[tuple[str, ...]] = ("rotor1", "rotor2", "rotor3", "rotor4")
    state_size: ClassVar[int] = 18
    wrench_input: ClassVar[bool] = False  # rotor thrusts (cmd_rotor_thrusts), the wrench is for information
    actuator_label: ClassVar[str] = "rotor"
    flat_references: ClassVar[bool] = True  # underactuated: references by differential flatness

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
        p = self.profile.physical
        l, c = p.arm_length, p.yaw_moment_coefficient
        t, roll, pitch, yaw = thrust / 4.0, mu[0] / (2.0 * l), mu[1] / (2.0 * l), mu[2] / (4.0 * c)
        return jnp.stack([t + roll + yaw, t + pitch - yaw, t - roll + yaw, t - pitch - yaw])

    def rho_from_noise(self, z):
        """u_d ~ ρ (QuadrotorRho): hover + wrench noise through the inverse mixer, clipped."""
        r = self.profile.rho
        thrust = self.mass * self.gravity + r.thrust_std * z[0]
        return self.clip(self.rotors_from_wrench(thrust, as_array(r.torque_std) * z[1:4]))

    def reference_from_noise(self, z) -> RigidBodyState:
        x = RigidBody.reference_from_noise(self, z)
        yaw_rate = uniform_from_normal(z[13], self.profile.initial.reference_yaw_rate)
        return RigidBodyState(R=x.R, r=x.r, w=x.w.at[2].set(yaw_rate), v=x.v)

    def inverse_dynamics(self, x: RigidBodyState, xdot):
        """Rotor thrusts producing twist rate xdot; the lateral body force it would need is dropped
        (zero for a dynamically feasible, e.g. differentially flat, reference)."""
        mu, f = RigidBody.inverse_dynamics(self, x, xdot)
        return self.rotors_from_wrench(f[2], mu)
