"""Shared rigid-body machinery for Astrobee and Quadrotor: state, integrator, costs, sampling.

State x = (q, xi) with q = (R, r) in SE(3) and body twist xi = (omega, v). Continuous dynamics:
  q' = q hat(xi),  J omega' = mu - omega x J omega,  v' = f / m - omega x v - g R^T e3,
where (mu, f) is the body wrench. Every term is expressed in the body frame, so any left action
on q that fixes gravity (all of SE(3) when g = 0; rotations about e3 and translations otherwise)
commutes with the integrator below exactly.
"""

from __future__ import annotations

from dataclasses import dataclass
from typing import ClassVar

import jax
import jax.numpy as jnp
import numpy as np

from .. import lie
from .base import System, alpha, as_array, uniform_from_normal

# e3 (world up), shared by the dynamics, the references and the controllers. numpy: a jax array made at
# import would start jax before the node executables set its dispatch option (ros.synchronous_dispatch)
E3 = np.array([0.0, 0.0, 1.0], dtype=np.float32)


@jax.tree_util.register_dataclass
@dataclass(frozen=True)
class RigidBodyState:
    """Pose (R world<-body, r world position [m]) and body twist (w [rad/s], v [m/s])."""

    R: jax.Array
    r: jax.Array
    w: jax.Array
    v: jax.Array

    @property
    def xi(self):
        return jnp.concatenate([self.w, self.v])


@dataclass(frozen=True)
class RigidBodyCosts:
    """J_X = α(r - r_d) + c_R |log(R^T R_d)| + c_xi |xi - xi_d|;  J_U = c_u |u - u_d| (normalised)."""

    c_r: float
    a_r: float
    c_R: float
    c_xi: float
    c_u: float


@dataclass(frozen=True)
class RigidBodyInitial:
    """Reference: r_d uniform in a box, R_d uniform on SO(3) (full_rotation) or yaw-uniform with a
    small Gaussian tilt, twist uniform. Actual state = reference + offsets (attitude R_d exp(δ))."""

    reference_position: tuple[float, float, float]  # m, half-widths
    full_rotation: bool
    yaw_range: float  # rad, half-width (when not full_rotation)
    tilt_std: float  # rad (when not full_rotation)
    reference_angular_velocity: float  # rad/s, half-width per axis
    reference_velocity: float  # m/s, half-width per axis
    position_offset_std: float  # m
    attitude_offset_std: float  # rad, per axis of the rotation vector
    angular_velocity_offset_std: float  # rad/s
    velocity_offset_std: float  # m/s


def random_rotation(key):
    """Uniform on SO(3) from a uniformly random unit quaternion."""
    q = jax.random.normal(key, (4,))
    return lie.quat_to_rotation(q / jnp.linalg.norm(q))


@dataclass(frozen=True)
class RigidBody(System):
    """Common rigid-body implementation; subclasses supply `wrench(u)` and the gravity constant."""

    @property
    def gravity(self) -> float:
        return 0.0

    @property
    def mass(self) -> float:
        return self.profile.physical.mass

    @property
    def inertia(self):
        return as_array(self.profile.physical.inertia)

    def twist_rate(self, R, w, v, mu, f):
        """(omega', v') from Euler's and Newton's equations in the body frame."""
        w_dot = self.angular_acceleration(w, mu)
        v_dot = f / self.mass - jnp.cross(w, v)
        if self.gravity:
            v_dot = v_dot - self.gravity * (R.T @ E3)
        return w_dot, v_dot

    def angular_acceleration(self, w, mu):
        """Euler's equation: omega' = J^-1 (mu - omega x J omega)."""
        J = self.inertia
        return (mu - jnp.cross(w, J * w)) / J

    def step(self, x: RigidBodyState, u) -> RigidBodyState:
        """One control period: `substeps` second-order steps on SE(3) x R^6, zero-order hold on u.

        Rotation: explicit midpoint on Euler's equation, R <- R exp(h omega_mid) (stays on SO(3)).
        Translation: the body-frame Newton equation v' = f/m - omega x v - g R^T e3 is exactly
        d/dt (R^T v_w) for the world velocity v_w = R v, so each sub-step advances v_w with the
        midpoint world acceleration and maps back, v = R^T v_w. This conserves linear momentum
        exactly when force-free, and every operation is covariant under left actions that fix
        gravity, so the symmetry of the paper's model is kept. R is re-orthonormalised per period.
        """
        mu, f = self.wrench(u)
        h = self.profile.dt / self.profile.substeps
        a_body = f / self.mass
        g_world = self.gravity * E3

        def substep(_, s):
            R, r, w, v = s
            w_mid = w + 0.5 * h * self.angular_acceleration(w, mu)
            R_mid = R @ lie.so3_exp(0.5 * h * w)
            R_next = R @ lie.so3_exp(h * w_mid)
            a_world = R_mid @ a_body - g_world
            v_world = R @ v
            r_next = r + h * v_world + 0.5 * h * h * a_world
            v_next = R_next.T @ (v_world + h * a_world)
            return R_next, r_next, w + h * self.angular_acceleration(w_mid, mu), v_next

        R, r, w, v = jax.lax.fori_loop(0, self.profile.substeps, substep, (x.R, x.r, x.w, x.v))
        return RigidBodyState(R=lie.so3_project(R), r=r, w=w, v=v)

    def inverse_dynamics(self, x: RigidBodyState, xdot):
        """Body wrench (mu, f) that produces twist rate xdot = (omega', v') at state x."""
        J = self.inertia
        w_dot, v_dot = xdot[:3], xdot[3:]
        mu = J * w_dot + jnp.cross(x.w, J * x.w)
        f = self.mass * (v_dot + jnp.cross(x.w, x.v) + self.gravity * (x.R.T @ E3))
        return mu, f

    def tracking_cost(self, x: RigidBodyState, x_d: RigidBodyState):
        c = self.profile.costs
        rot = lie.so3_angle(x.R.T @ x_d.R)
        return alpha(x.r - x_d.r, c.c_r, c.a_r) + c.c_R * rot + c.c_xi * jnp.linalg.norm(x.xi - x_d.xi)

    reference_noise_size: ClassVar[int] = 14  # z[13] is spare (the quadrotor's yaw rate)
    perturb_noise_size: ClassVar[int] = 12

    def reference_from_noise(self, z) -> RigidBodyState:
        """r_d ~ U(box); R_d uniform on SO(3) or yaw-uniform with Gaussian tilt; twist ~ U(box)."""
        ini = self.profile.initial
        r = uniform_from_normal(z[0:3], as_array(ini.reference_position))
        if ini.full_rotation:
            q = z[3:7]  # a normalised Gaussian 4-vector is a uniform unit quaternion
            R = lie.quat_to_rotation(q / jnp.linalg.norm(q))
        else:
            yaw = uniform_from_normal(z[3], ini.yaw_range)
            tilt = ini.tilt_std * jnp.stack([z[4], z[5], 0.0 * z[6]])
            R = lie.rotz(yaw) @ lie.so3_exp(tilt)
        w = uniform_from_normal(z[7:10], ini.reference_angular_velocity)
        v = uniform_from_normal(z[10:13], ini.reference_velocity)
        return RigidBodyState(R=R, r=r, w=w, v=v)

    def perturb_from_noise(self, z, x_d: RigidBodyState) -> RigidBodyState:
        """R = R_d exp(N(0, σ_R^2 I)), r, ω, v offset by Gaussians (profile.initial)."""
        ini = self.profile.initial
        return RigidBodyState(
            R=x_d.R @ lie.so3_exp(ini.attitude_offset_std * z[0:3]),
            r=x_d.r + ini.position_offset_std * z[3:6],
            w=x_d.w + ini.angular_velocity_offset_std * z[6:9],
            v=x_d.v + ini.velocity_offset_std * z[9:12],
        )

    def terminated(self, x: RigidBodyState, x_d: RigidBodyState):
        """Position error and twist norms only: invariant under left actions on the pose."""
        t = self.profile.termination
        return (
            (jnp.linalg.norm(x.r - x_d.r) > t.max_position_error)
            | (jnp.linalg.norm(x.v) > t.max_velocity_error)
            | (jnp.linalg.norm(x_d.v) > t.max_velocity_error)
            | (jnp.linalg.norm(x.w) > t.max_angular_speed)
            | (jnp.linalg.norm(x_d.w) > t.max_angular_speed)
        )

    def flatten(self, x: RigidBodyState):
        """Full-state encoding (r, R flattened row-major, omega, v): continuous, no Euler angles."""
        return jnp.concatenate([x.r, x.R.reshape(-1), x.w, x.v])

    def position(self, x):
        return x.r

    def world_velocity(self, x):
        return x.R @ x.v

    def energy(self, x: RigidBodyState):
        """Kinetic + gravitational potential energy [J]."""
        J = self.inertia
        return 0.5 * jnp.dot(x.w, J * x.w) + 0.5 * self.mass * jnp.dot(x.v, x.v) + self.mass * self.gravity * x.r[2]

    def angular_momentum_world(self, x: RigidBodyState):
        """Angular momentum about the world origin, world frame: R J omega + r x m R v."""
        return x.R @ (self.inertia * x.w) + jnp.cross(x.r, self.mass * (x.R @ x.v))
