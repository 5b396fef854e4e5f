"""Lie-group primitives: exp/log round trips, including the hard regions near 0 and near pi."""

import math

import jax
import jax.numpy as jnp
import numpy as np
import pytest

from eqtrack_ros import lie


def _axis(key):
    n = jax.random.normal(key, (3,))
    return n / jnp.linalg.norm(n)


@pytest.mark.parametrize("angle", [0.0, 1e-7, 1e-4, 1e-2, 0.3, 1.0, 2.0, 2.5, 3.0, np.pi - 1e-3, np.pi - 1e-5, np.pi])
def test_so3_exp_log_round_trip(angle):
    for i in range(8):
        w = angle * _axis(jax.random.PRNGKey(i))
        R = lie.so3_exp(w)
        np.testing.assert_allclose(R @ R.T, np.eye(3), atol=2e-6)
        np.testing.assert_allclose(np.linalg.det(R), 1.0, atol=2e-6)
        w_back = lie.so3_log(R)
        # At exactly pi, w and -w are the same rotation: compare rotations, and the angle.
        np.testing.assert_allclose(lie.so3_exp(w_back), R, atol=5e-6)
        assert abs(float(jnp.linalg.norm(w_back)) - angle) < 5e-5
        if angle < np.pi - 1e-3:
            np.testing.assert_allclose(w_back, w, atol=5e-5)


def test_so3_exp_matches_series_definition():
    w = jnp.array([0.3, -0.2, 0.5])
    W = np.asarray(lie.hat(w), dtype=np.float64)
    series = sum(np.linalg.matrix_power(W, k) / math.factorial(k) for k in range(25))
    np.testing.assert_allclose(lie.so3_exp(w), series, atol=1e-6)


def test_hat_vee():
    w = jnp.array([1.0, -2.0, 3.0])
    x = jnp.array([0.5, 0.1, -0.7])
    np.testing.assert_allclose(lie.hat(w) @ x, jnp.cross(w, x), atol=1e-6)
    np.testing.assert_allclose(lie.vee(lie.hat(w)), w)


@pytest.mark.parametrize("angle", [0.0, 1e-5, 0.5, 2.0, 3.1])
def test_se3_exp_log_round_trip(angle):
    key = jax.random.PRNGKey(3)
    w = angle * _axis(key)
    v = jax.random.normal(jax.random.PRNGKey(4), (3,))
    xi = jnp.concatenate([w, v])
    R, r = lie.se3_exp(xi)
    np.testing.assert_allclose(lie.se3_log(R, r), xi, atol=5e-5)


def test_se3_exp_matches_matrix_exponential():
    """exp(hat(xi)) equals the 4x4 matrix exponential (scipy, float64), small to large angles."""
    from scipy.linalg import expm

    for angle in (0.0, 1e-4, 0.7, 2.0, 3.1):
        xi = np.concatenate([angle * np.array([0.48, -0.36, 0.8]), [1.0, 0.5, -0.2]])
        T = np.zeros((4, 4))
        T[:3, :3] = np.asarray(lie.hat(jnp.asarray(xi[:3])), dtype=np.float64)
        T[:3, 3] = xi[3:]
        E = expm(T)
        R, r = lie.se3_exp(jnp.asarray(xi))
        np.testing.assert_allclose(R, E[:3, :3], atol=2e-6)
        np.testing.assert_allclose(r, E[:3, 3], atol=5e-6)


def test_quaternion_round_trip_and_convention():
    for i in range(20):
        R = lie.so3_exp(3.0 * jax.random.uniform(jax.random.PRNGKey(i), (3,), minval=-1, maxval=1))
        q = lie.rotation_to_quat(R)
        assert float(q[3]) >= 0.0
        np.testing.assert_allclose(lie.quat_to_rotation(q), R, atol=3e-6)
    # ROS ordering (x, y, z, w): 90 deg about z
    q = jnp.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])
    np.testing.assert_allclose(lie.quat_to_rotation(q), lie.rotz(np.pi / 2), atol=1e-6)


def test_project_restores_orthonormality():
    """One Newton-Schulz step squares the orthonormality error (quadratic convergence)."""
    R = lie.so3_exp(jnp.array([0.3, 0.2, -1.0])) + 1e-3 * jnp.ones((3, 3))
    before = float(jnp.abs(R @ R.T - jnp.eye(3)).max())
    P = lie.so3_project(R)
    after = float(jnp.abs(P @ P.T - jnp.eye(3)).max())
    assert before > 1e-3 and after < 3 * before**2
