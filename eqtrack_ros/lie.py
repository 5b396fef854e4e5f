"""SO(3) and SE(3) in jax.numpy: hat/vee, exp/log, composition; robust near 0 and near pi.

Conventions (as the paper): a pose q = (R, r) is the homogeneous transform [[R, r], [0, 1]];
a body twist is xi = (omega, v) in R^6, omega first; q_{t+1} = q_t exp(hat(xi) dt).
All functions act on a single element; use jax.vmap for batches.
"""

from __future__ import annotations

import jax.numpy as jnp

# Below this angle (rad) the trigonometric coefficients switch to their Taylor series: in float32,
# sin(t)/t and (1 - cos t)/t^2 lose all precision long before t underflows.
_SMALL = 1e-2
# Above this angle the SO(3) log recovers the axis from the symmetric part of R, because
# the skew part of R, sin(t) n, vanishes at pi and no longer determines the axis accurately.
_NEAR_PI = 2.5


def hat(w):
    """so(3) hat: R^3 -> 3x3 skew-symmetric matrix with hat(w) @ x = cross(w, x)."""
    w = jnp.asarray(w)
    z = jnp.zeros_like(w[..., 0])
    return jnp.stack(
        [
            jnp.stack([z, -w[..., 2], w[..., 1]], -1),
            jnp.stack([w[..., 2], z, -w[..., 0]], -1),
            jnp.stack([-w[..., 1], w[..., 0], z], -1),
        ],
        -2,
    )


def vee(W):
    """Inverse of hat: 3x3 (skew part) -> R^3."""
    W = jnp.asarray(W)
    return 0.5 * jnp.stack(
        [W[..., 2, 1] - W[..., 1, 2], W[..., 0, 2] - W[..., 2, 0], W[..., 1, 0] - W[..., 0, 1]], -1
    )


def _coefficients(theta2):
    """A = sin t / t, B = (1 - cos t) / t^2, C = (t - sin t) / t^3 for t^2 = theta2, series near 0."""
    small = theta2 < _SMALL**2
    safe2 = jnp.where(small, 1.0, theta2)
    t = jnp.sqrt(safe2)
    A = jnp.where(small, 1.0 - theta2 / 6.0 + theta2**2 / 120.0, jnp.sin(t) / t)
    B = jnp.where(small, 0.5 - theta2 / 24.0 + theta2**2 / 720.0, (1.0 - jnp.cos(t)) / safe2)
    C = jnp.where(small, 1.0 / 6.0 - theta2 / 120.0 + theta2**2 / 5040.0, (t - jnp.sin(t)) / (safe2 * t))
    return A, B, C


def so3_exp(w):
    """Rodrigues' formula exp(hat(w)) for w in R^3 (rad)."""
    w = jnp.asarray(w)
    W = hat(w)
    A, B, _ = _coefficients(jnp.dot(w, w))
    return jnp.eye(3, dtype=W.dtype) + A * W + B * (W @ W)


def so3_angle(R):
    """Rotation angle in [0, pi] of R, accurate over the whole range (atan2, not arccos)."""
    a = vee(R)  # skew part of R: sin(t) n
    c = 0.5 * (jnp.trace(R) - 1.0)
    return jnp.arctan2(jnp.linalg.norm(a), c)


def so3_log(R):
    """Matrix logarithm of a rotation: R -> w in R^3 with |w| in [0, pi] and so3_exp(w) = R."""
    R = jnp.asarray(R)
    a = vee(R)  # skew part of R: sin(t) n
    c = 0.5 * (jnp.trace(R) - 1.0)
    s = jnp.linalg.norm(a)
    theta = jnp.arctan2(s, c)
    theta2 = theta * theta
    # Regular branch: w = theta / sin(theta) * a.
    small = theta < _SMALL
    safe_s = jnp.where(small, 1.0, s)
    k = jnp.where(small, 1.0 + theta2 / 6.0 + 7.0 * theta2**2 / 360.0, theta / safe_s)
    w_regular = k * a
    # Near pi: (R + R^T)/2 - cos(t) I = (1 - cos t) n n^T; take its largest column, fix the sign by a.
    S = 0.5 * (R + R.T) - c * jnp.eye(3, dtype=R.dtype)
    i = jnp.argmax(jnp.diagonal(S))
    col = S[:, i]
    n = col / jnp.maximum(jnp.linalg.norm(col), 1e-30)
    sign = jnp.where(jnp.dot(n, a) < 0.0, -1.0, 1.0)
    w_pi = sign * theta * n
    return jnp.where(theta > _NEAR_PI, w_pi, w_regular)


def so3_project(R):
    """One Newton step of the polar decomposition: pulls a nearly orthonormal R back onto SO(3)."""
    return 1.5 * R - 0.5 * R @ R.T @ R


def se3_exp(xi):
    """exp(hat(xi)) for a twist xi = (omega, v): returns (R, r)."""
    xi = jnp.asarray(xi)
    w, v = xi[:3], xi[3:]
    W = hat(w)
    A, B, C = _coefficients(jnp.dot(w, w))
    eye = jnp.eye(3, dtype=W.dtype)
    R = eye + A * W + B * (W @ W)
    V = eye + B * W + C * (W @ W)
    return R, V @ v


def se3_log(R, r):
    """Inverse of se3_exp: (R, r) -> xi = (omega, v)."""
    w = so3_log(R)
    W = hat(w)
    theta2 = jnp.dot(w, w)
    A, B, _ = _coefficients(theta2)
    small = theta2 < _SMALL**2
    safe2 = jnp.where(small, 1.0, theta2)
    # V^{-1} = I - W/2 + D W^2 with D = (1 - A / (2B)) / t^2.
    D = jnp.where(small, 1.0 / 12.0 + theta2 / 720.0 + theta2**2 / 30240.0, (1.0 - A / (2.0 * B)) / safe2)
    Vinv = jnp.eye(3, dtype=W.dtype) - 0.5 * W + D * (W @ W)
    return jnp.concatenate([w, Vinv @ r])


def pose_between(R, r, R_d, r_d):
    """q^{-1} q_d: the reference pose expressed in the body frame of q."""
    return R.T @ R_d, R.T @ (r_d - r)


def rotz(theta):
    """Rotation by theta (rad) about the world z axis."""
    c, s = jnp.cos(theta), jnp.sin(theta)
    z, o = jnp.zeros_like(theta), jnp.ones_like(theta)
    return jnp.stack([jnp.stack([c, -s, z]), jnp.stack([s, c, z]), jnp.stack([z, z, o])])


def quat_to_rotation(q):
    """Unit quaternion (x, y, z, w) -> rotation matrix (ROS ordering)."""
    q = jnp.asarray(q)
    q = q / jnp.linalg.norm(q)
    x, y, z, w = q[0], q[1], q[2], q[3]
    return jnp.array(
        [
            [1 - 2 * (y * y + z * z), 2 * (x * y - z * w), 2 * (x * z + y * w)],
            [2 * (x * y + z * w), 1 - 2 * (x * x + z * z), 2 * (y * z - x * w)],
            [2 * (x * z - y * w), 2 * (y * z + x * w), 1 - 2 * (x * x + y * y)],
        ]
    )


def rotation_to_quat(R):
    """Rotation matrix -> unit quaternion (x, y, z, w), w >= 0 (Shepperd's method, branch-free select)."""
    R = jnp.asarray(R)
    tr = jnp.trace(R)
    d = jnp.diagonal(R)
    # Four candidate formulas; pick the numerically largest pivot.
    cand = jnp.stack([tr, d[0], d[1], d[2]])
    k = jnp.argmax(cand)
    qw = jnp.array([1 + tr, R[2, 1] - R[1, 2], R[0, 2] - R[2, 0], R[1, 0] - R[0, 1]])  # (w, x, y, z)*4w
    qx = jnp.array([R[2, 1] - R[1, 2], 1 + R[0, 0] - R[1, 1] - R[2, 2], R[0, 1] + R[1, 0], R[0, 2] + R[2, 0]])
    qy = jnp.array([R[0, 2] - R[2, 0], R[0, 1] + R[1, 0], 1 - R[0, 0] + R[1, 1] - R[2, 2], R[1, 2] + R[2, 1]])
    qz = jnp.array([R[1, 0] - R[0, 1], R[0, 2] + R[2, 0], R[1, 2] + R[2, 1], 1 - R[0, 0] - R[1, 1] + R[2, 2]])
    q = jnp.stack([qw, qx, qy, qz])[k]
    q = q / jnp.linalg.norm(q)
    q = jnp.where(q[0] < 0, -q, q)
    return jnp.array([q[1], q[2], q[3], q[0]])
