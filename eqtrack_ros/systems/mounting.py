"""Mounting transform: fly a policy trained on the profile's rotor layout on a vehicle with another one.

ROS-free numpy (the tracker core, offline replay and the tests all use it). See docs/rotor_geometry.md.

A vehicle is the profile's quadrotor built another way when its rotors are the profile's up to a rotation
about body z and a renumbering: with C = Rz(theta) (coordinates in the profile's body frame P -> the vehicle's
body frame V, v_V = C v_P) and a permutation pi,

    p_V,i = C p_P,pi(i)   and   spin_V,i = spin_P,pi(i)      for every vehicle rotor i.

Its X body frame is then the P frame turned by -theta about z (R_WP = R_WV C), and at the wire
    odometry / reference (vehicle -> profile): q_P = q_V * q(C),  r_P = r_V,  w_P = C^T w_V,  v_P = C^T v_V
                                              (and the reference's body accelerations like w, v)
    command (profile -> vehicle):             u_V,i = u_P,pi(i),  mu_V = C mu_P,  f_V = C f_P
which makes the vehicle's wrench from u_V equal C times the profile's wrench from u_P: the same forces on the
same rigid body. For the + profile and an X vehicle numbered as PX4 (quadrotor.x_rotors): theta = -45 deg,
pi = (4, 2, 1, 3) (1-based).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
import dataclasses

import numpy as np

from .. import config
from ..registry import FRAMES  # the tracker's and the sim's `frame` parameter ("" = the profile's own layout)


@dataclass(frozen=True)
class Mounting:
    """The vehicle's body frame and rotor numbering relative to the profile's (see the module docstring)."""

    name: str
    angle: float  # theta [rad]: C = Rz(theta), v_vehicle = C v_profile
    permutation: tuple[int, ...]  # vehicle rotor i is profile rotor permutation[i] (0-based)

    @property
    def rotation(self) -> np.ndarray:
        """C = Rz(theta): profile body coordinates -> vehicle body coordinates."""
        c, s = math.cos(self.angle), math.sin(self.angle)
        return np.array([[c, -s, 0.0], [s, c, 0.0], [0.0, 0.0, 1.0]])

    @property
    def quaternion(self) -> np.ndarray:
        """q(C), (x, y, z, w)."""
        return np.array([0.0, 0.0, math.sin(self.angle / 2), math.cos(self.angle / 2)])

    @property
    def identity(self) -> bool:
        return self.angle == 0.0 and self.permutation == tuple(range(len(self.permutation)))

    @property
    def inverse_permutation(self) -> np.ndarray:
        return np.argsort(np.asarray(self.permutation))

    # -- vehicle -> profile (inputs) -------------------------------------------------------------
    def orientation_to_profile(self, q):
        """q_V (world <- vehicle body, xyzw; any leading shape) -> q_P = q_V * q(C)."""
        return quat_multiply(np.asarray(q, np.float64), self.quaternion)

    def vectors_to_profile(self, v):
        """Body vectors (..., 3) in vehicle coordinates -> profile coordinates: C^T v."""
        return np.asarray(v, np.float64) @ self.rotation  # row vectors: v C = (C^T v^T)^T

    def odometry_to_profile(self, position, orientation, angular, linear):
        return (np.asarray(position, np.float64), self.orientation_to_profile(orientation),
                self.vectors_to_profile(angular), self.vectors_to_profile(linear))

    # -- profile -> vehicle (outputs; and the inverse of the above, for the sim side and tests) ---------
    def orientation_to_vehicle(self, q):
        return quat_multiply(np.asarray(q, np.float64), quat_conjugate(self.quaternion))

    def vectors_to_vehicle(self, v):
        """C v."""
        return np.asarray(v, np.float64) @ self.rotation.T

    def odometry_to_vehicle(self, position, orientation, angular, linear):
        return (np.asarray(position, np.float64), self.orientation_to_vehicle(orientation),
                self.vectors_to_vehicle(angular), self.vectors_to_vehicle(linear))

    def command_to_vehicle(self, u, torque, force):
        """Rotor thrusts in the profile's order and the body wrench in its frame -> the vehicle's."""
        return (np.asarray(u, np.float64)[..., list(self.permutation)], self.vectors_to_vehicle(torque),
                self.vectors_to_vehicle(force))

    def rotors_to_profile(self, u):
        """Vehicle rotor thrusts -> the profile's order (u_P[pi(i)] = u_V[i])."""
        return np.asarray(u, np.float64)[..., self.inverse_permutation]


def quat_multiply(a, b):
    """Hamilton product a * b of (x, y, z, w) quaternions (broadcasting)."""
    ax, ay, az, aw = np.moveaxis(np.asarray(a, np.float64), -1, 0)
    bx, by, bz, bw = np.moveaxis(np.asarray(b, np.float64), -1, 0)
    return np.stack([aw * bx + ax * bw + ay * bz - az * by,
                     aw * by - ax * bz + ay * bw + az * bx,
                     aw * bz + ax * by - ay * bx + az * bw,
                     aw * bw - ax * bx - ay * by - az * bz], axis=-1)


def quat_conjugate(q):
    q = np.asarray(q, np.float64)
    return q * np.array([-1.0, -1.0, -1.0, 1.0])


def solve_mounting(vehicle, profile, name: str = "", tol: float = 1e-6) -> Mounting:
    """The rotation about z and rotor renumbering taking the profile's rotors (quadrotor.QuadrotorRotors) onto
    the vehicle's, positions within tol x the arm length and spin directions equal; the smallest |theta| when
    several fit (a symmetric vehicle). ConfigError when none does (another vehicle: a mirror image, other spin
    directions, other arm lengths), naming what differs."""
    pv = np.asarray(vehicle.positions, np.float64)[:, :2]
    pp = np.asarray(profile.positions, np.float64)[:, :2]
    n = len(pp)
    if len(pv) != n:
        raise config.ConfigError(f"the vehicle has {len(pv)} rotors, the profile {n}")
    scale = max(float(np.max(np.linalg.norm(pp, axis=1))), 1e-9)
    best, spin_only = None, False
    for k in range(n):  # profile rotor k is vehicle rotor 0
        theta = math.atan2(pv[0, 1], pv[0, 0]) - math.atan2(pp[k, 1], pp[k, 0])
        theta = math.atan2(math.sin(theta), math.cos(theta))  # (-pi, pi]
        c, s = math.cos(theta), math.sin(theta)
        moved = pp @ np.array([[c, s], [-s, c]])  # C p for each row p
        perm = []
        for i in range(n):
            d = np.linalg.norm(moved - pv[i], axis=1)
            j = int(np.argmin(d))
            perm.append(j if d[j] <= tol * scale else -1)
        if -1 in perm or len(set(perm)) != n:
            continue
        if any(vehicle.spin[i] != profile.spin[perm[i]] for i in range(n)):
            spin_only = True
            continue
        if best is None or abs(theta) < abs(best.angle) - 1e-12:
            best = Mounting(name=name, angle=0.0 if abs(theta) < 1e-15 else theta, permutation=tuple(perm))
    if best is None:
        why = ("its rotors sit where the profile's do after a rotation about z, but the spin directions differ "
               "(a mirror-image or re-propped vehicle: the yaw torque would have the wrong sign)") if spin_only else (
               "no rotation about body z maps the profile's rotor positions onto the vehicle's")
        raise config.ConfigError(f"vehicle rotor geometry {name or ''} is not the profile's quadrotor: {why}; "
                                 f"vehicle positions {pv.tolist()} spin {list(vehicle.spin)}, profile positions "
                                 f"{pp.tolist()} spin {list(profile.spin)}")
    return best


def mounting_for_frame(system, frame: str) -> Mounting | None:
    """The tracker's `frame` parameter -> the mounting between the named vehicle layout and the system's profile
    (None: no transform, the vehicle is the profile's layout). ConfigError for an unknown frame, or a frame
    given for a system without rotors."""
    vehicle = _frame_rotors(system, frame)
    if vehicle is None:
        return None
    mounting = solve_mounting(vehicle, system.rotors, name=frame)
    return None if mounting.identity else mounting


def system_with_frame(system, frame: str):
    """The simulator's `frame` parameter: the same system with the named rotor layout (quadrotor.ROTOR_LAYOUTS)
    in its profile, so its mixer is that vehicle's; '' = unchanged. ConfigError as mounting_for_frame."""
    rotors = _frame_rotors(system, frame)
    return system if rotors is None else type(system)(dataclasses.replace(system.profile, rotors=rotors))


def _frame_rotors(system, frame: str):
    """The rotor layout the `frame` parameter names, for this system's arm length (None for ''); ConfigError for
    an unknown frame, or a frame given for a system without rotors."""
    # lazy: imports jax (start-up time of this module)
    from .quadrotor import ROTOR_LAYOUTS

    if frame not in FRAMES:
        raise config.ConfigError(f"parameter 'frame' must be one of {list(FRAMES)} ('' = the profile's own rotor "
                                 f"layout), got {frame!r}")
    if not frame:
        return None
    if not hasattr(system, "rotors"):
        raise config.ConfigError(f"parameter 'frame' ({frame!r}) applies only to a system with rotors (the "
                                 f"quadrotor), not {system.name}; leave it empty")
    return ROTOR_LAYOUTS[frame](system.profile.physical.arm_length)
