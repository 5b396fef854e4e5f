"""Rotor geometry (issue 15 §2; docs/rotor_geometry.md): the quadrotor's mixer derived from its rotors' positions
and spin directions (the paper's + layout bit for bit, the profile hash unchanged), the X layout, and the mounting
transform (systems/mounting.py) through which an X-frame vehicle flies the shipped + policy: TrackerCore with
RuntimeConfig(frame='x') against an X-frame sim plant (sim/plant.py), in process."""

from __future__ import annotations

import dataclasses
import json
import math
import re

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from eqtrack_sim.plant import Plant, initial_state

from eqtrack_ros import config, lie
from eqtrack_ros.references.planned import planned_trajectory
from eqtrack_ros.tracker import core as tracker_core
from eqtrack_ros.policy import default_policy_path, load_policy
from eqtrack_ros.tracker.core import RuntimeConfig, TrackerCore
from eqtrack_ros.tracker.inputs import Odometry
from eqtrack_ros.systems import PROFILE_DIR, make_system
from eqtrack_ros.systems.mounting import (Mounting, mounting_for_frame, quat_multiply, solve_mounting,
                                          system_with_frame)
from eqtrack_ros.systems.quadrotor import QuadrotorProfile, QuadrotorRotors, mixer_matrix, plus_rotors, x_rotors


def _bits(a):
    return np.asarray(a, np.float32).view(np.uint32)


@pytest.fixture(scope="module")
def quad():
    return make_system("quadrotor")


@pytest.fixture(scope="module")
def xquad(quad):
    return system_with_frame(quad, "x")


# --- the + default: today's mixer, bit for bit ------------------------------------------------------


def _paper(system):
    """The hard-coded mixer, wrench and inverse mixer as they were before the geometry existed (verbatim)."""
    p = system.profile.physical
    l, c = p.arm_length, p.yaw_moment_coefficient
    M = jnp.array([[1.0, 1.0, 1.0, 1.0], [l, 0.0, -l, 0.0], [0.0, l, 0.0, -l], [c, -c, c, -c]], dtype=jnp.float32)

    def wrench(u):
        mu = jnp.stack([l * (u[0] - u[2]), l * (u[1] - u[3]), c * ((u[0] + u[2]) - (u[1] + u[3]))])
        thrust = (u[0] + u[2]) + (u[1] + u[3])
        return mu, jnp.stack([jnp.zeros_like(thrust), jnp.zeros_like(thrust), thrust])

    def rotors_from_wrench(thrust, mu):
        t, roll, pitch, yaw = thrust / 4.0, mu[0] / (2.0 * l), mu[1] / (2.0 * l), mu[2] / (4.0 * c)
        return jnp.stack([t + roll + yaw, t + pitch - yaw, t - roll + yaw, t - pitch - yaw])

    return M, wrench, rotors_from_wrench


def test_plus_layout_gives_todays_mixer_bit_for_bit(quad):
    """The shipped profile spells out the + layout; the derived matrix, System.wrench and the inverse mixer are the
    paper's hard-coded ones bit for bit (jitted and vmapped, and eager), and hover makes exactly zero torque."""
    M, wrench, inverse = _paper(quad)
    assert quad.rotors == plus_rotors(quad.profile.physical.arm_length)
    assert quad.profile.rotors is not None  # spelt out in the shipped YAML
    np.testing.assert_array_equal(_bits(quad.mixer), _bits(M))
    rng = np.random.default_rng(0)
    U = rng.uniform(0.0, 3.0, (2000, 4)).astype(np.float32)
    U[:10] = quad.hover_thrust  # exact hover
    for new, old in zip(jax.jit(jax.vmap(quad.wrench))(U), jax.jit(jax.vmap(wrench))(U)):
        np.testing.assert_array_equal(_bits(new), _bits(old))
    for u in U[:20]:
        for new, old in zip(quad.wrench(jnp.asarray(u)), wrench(jnp.asarray(u))):
            np.testing.assert_array_equal(_bits(new), _bits(old))
    np.testing.assert_array_equal(np.asarray(jax.vmap(quad.wrench)(U[:10])[0]), 0.0)
    W = rng.normal(size=(2000, 4)).astype(np.float32) * np.array([2.0, 0.05, 0.05, 0.01], np.float32)
    new = jax.jit(jax.vmap(quad.rotors_from_wrench))(W[:, 0], W[:, 1:])
    old = jax.jit(jax.vmap(inverse))(W[:, 0], W[:, 1:])
    np.testing.assert_array_equal(_bits(new), _bits(old))
    for w in W[:20]:
        np.testing.assert_array_equal(_bits(quad.rotors_from_wrench(w[0], jnp.asarray(w[1:]))),
                                      _bits(inverse(w[0], jnp.asarray(w[1:]))))


def test_profile_hash_unchanged_and_shipped_policies_load(quad, tmp_path):
    """The hash leaves the `rotors` section out when it is the + layout: the shipped policies' recorded hash is
    the running profile's (with the section spelt out, or without it), they load; another geometry changes it."""
    recorded = {json.loads(default_policy_path("quadrotor", v).read_text())["profile"]["hash"]
                for v in ("se2xr", "baseline")}
    assert recorded == {quad.hash()}
    for variant in ("se2xr", "baseline"):
        load_policy(default_policy_path("quadrotor", variant), quad)
    data = config.load_yaml(PROFILE_DIR / "quadrotor.yaml")
    data.pop("rotors")
    bare = type(quad)(config.from_dict(QuadrotorProfile, data))
    assert bare.profile.rotors is None and bare.rotors == quad.rotors and bare.hash() == quad.hash()
    np.testing.assert_array_equal(_bits(bare.mixer), _bits(quad.mixer))
    assert system_with_frame(quad, "x").hash() != quad.hash()


def test_bad_geometry_is_refused(quad):
    data = config.load_yaml(PROFILE_DIR / "quadrotor.yaml")
    for rotors, text in (({"positions": data["rotors"]["positions"], "spin": [1, 1, -1, 2]}, "spin"),
                         ({"positions": data["rotors"]["positions"][:3], "spin": [1, 1, -1]}, "4 rotors"),
                         ({"positions": data["rotors"]["positions"], "spin": [1, 1, 1, 1]}, "singular")):
        with pytest.raises(config.ConfigError, match=text):
            config.from_dict(QuadrotorProfile, data | {"rotors": rotors})


def test_any_invertible_geometry_gets_a_consistent_mixer(quad):
    """A geometry without the + / X structure (arms at uneven angles and lengths) takes the general path: wrench is
    mixer @ u and rotors_from_wrench its inverse."""
    rotors = QuadrotorRotors(positions=((0.05, 0.2, 0.0), (-0.18, 0.03, 0.01), (0.02, -0.15, 0.0), (0.16, -0.04, 0.0)),
                             spin=(-1, 1, -1, 1))
    system = type(quad)(dataclasses.replace(quad.profile, rotors=rotors))
    M = mixer_matrix(rotors, quad.profile.physical.yaw_moment_coefficient)
    U = np.random.default_rng(5).uniform(0.0, 3.0, (200, 4)).astype(np.float32)
    mu, f = (np.asarray(a, np.float64) for a in jax.vmap(system.wrench)(U))
    np.testing.assert_allclose(np.concatenate([f[:, 2:], mu], axis=1), U @ M.T, atol=2e-6)
    back = jax.vmap(system.rotors_from_wrench)(jnp.asarray(f[:, 2], jnp.float32), jnp.asarray(mu, jnp.float32))
    np.testing.assert_allclose(back, U, atol=5e-5)
    np.testing.assert_allclose(system.mixer, M, rtol=1e-7)


# --- the X layout is the + one, rotated and renumbered ---------------------------------------------------


def test_x_mixer_is_the_plus_mixer_rotated_and_permuted(quad, xquad):
    """M_X[:, i] = diag(1, C) M_+[:, pi(i)] with C = Rz(-45 deg), pi = (4, 2, 1, 3) (1-based): the same wrench
    on the same body; the X system's wrench and inverse mixer agree, and its hover torque is exactly zero."""
    m = mounting_for_frame(quad, "x")
    assert m.permutation == (3, 1, 0, 2) and math.isclose(m.angle, -math.pi / 4, abs_tol=1e-12)
    c = quad.profile.physical.yaw_moment_coefficient
    Mp, Mx = mixer_matrix(quad.rotors, c), mixer_matrix(xquad.rotors, c)
    D = np.eye(4)
    D[1:, 1:] = m.rotation
    np.testing.assert_allclose(Mx, (D @ Mp)[:, list(m.permutation)], atol=1e-15)
    # spin directions carried over: the drag-torque row is a permutation of the + one
    np.testing.assert_array_equal(np.asarray(xquad.rotors.spin), np.asarray(quad.rotors.spin)[list(m.permutation)])
    U = np.random.default_rng(1).uniform(0.0, 3.0, (500, 4)).astype(np.float32)
    mu_x, f_x = (np.asarray(a, np.float64) for a in jax.vmap(xquad.wrench)(U[:, list(m.permutation)]))
    mu_p, f_p = (np.asarray(a, np.float64) for a in jax.vmap(quad.wrench)(U))
    np.testing.assert_allclose(mu_x, mu_p @ m.rotation.T, atol=2e-6)
    np.testing.assert_allclose(f_x, f_p, atol=2e-6)
    np.testing.assert_allclose(mu_x, U[:, list(m.permutation)] @ Mx[1:].T, atol=2e-6)
    back = jax.vmap(xquad.rotors_from_wrench)(jnp.asarray(f_x[:, 2], jnp.float32), jnp.asarray(mu_x, jnp.float32))
    np.testing.assert_allclose(back, U[:, list(m.permutation)], atol=5e-5)
    hover = jnp.full(4, xquad.hover_thrust, jnp.float32)
    np.testing.assert_array_equal(np.asarray(xquad.wrench(hover)[0]), 0.0)


def test_mounting_solver_checks_spin_directions(quad):
    """Rotors in the X positions whose diagonal pairs turn opposite ways (a wrongly propped vehicle) are not the
    profile's quadrotor: refused, naming the spin directions. (Reversing every rotor of a cross is the same
    vehicle turned 90 deg, so that one is mountable.) An unknown frame, and a frame for a system without rotors,
    are refused too."""
    x = x_rotors(quad.profile.physical.arm_length)
    mirror = QuadrotorRotors(positions=x.positions, spin=(1, -1, -1, 1))
    reversed_ = solve_mounting(QuadrotorRotors(positions=x.positions, spin=tuple(-s for s in x.spin)), quad.rotors)
    assert math.isclose(reversed_.angle, math.pi / 4)  # turned the other way
    with pytest.raises(config.ConfigError, match="spin directions differ"):
        solve_mounting(mirror, quad.rotors)
    assert solve_mounting(quad.rotors, quad.rotors).identity
    assert mounting_for_frame(quad, "plus") is None and mounting_for_frame(quad, "") is None
    with pytest.raises(config.ConfigError, match=re.escape("parameter 'frame' must be one of")):
        mounting_for_frame(quad, "h")
    with pytest.raises(config.ConfigError, match="applies only to a system with rotors"):
        mounting_for_frame(make_system("astrobee"), "x")
    with pytest.raises(config.ConfigError, match=re.escape("parameter 'frame' must be one of")):
        TrackerCore(make_system("particle"), None, RuntimeConfig(frame="X"))


# --- the mounting transform round-trips ----------------------------------------------------------------------


def test_mounting_round_trips_odometry_and_commands(quad):
    m = mounting_for_frame(quad, "x")
    rng = np.random.default_rng(2)
    q = rng.normal(size=(50, 4))
    q /= np.linalg.norm(q, axis=1, keepdims=True)
    p, w, v = rng.normal(size=(3, 50, 3))
    to_p = m.odometry_to_profile(p, q, w, v)
    for a, b in zip(m.odometry_to_vehicle(*to_p), (p, q, w, v)):
        np.testing.assert_allclose(a, b, atol=1e-12)
    # R_WP = R_WV C: a world vector is the same whichever body frame reads it (v_world = R_WV v_V = R_WP v_P)
    R_v = np.asarray(jax.vmap(lie.quat_to_rotation)(jnp.asarray(q, jnp.float32)), np.float64)
    R_p = np.asarray(jax.vmap(lie.quat_to_rotation)(jnp.asarray(to_p[1], jnp.float32)), np.float64)
    np.testing.assert_allclose(R_p, R_v @ m.rotation, atol=1e-6)
    np.testing.assert_allclose(np.einsum("nij,nj->ni", R_v, v), np.einsum("nij,nj->ni", R_p, to_p[3]), atol=1e-6)
    np.testing.assert_allclose(np.linalg.norm(to_p[1], axis=1), 1.0, atol=1e-12)
    np.testing.assert_allclose(quat_multiply(m.quaternion, [0, 0, 0, 1.0]), m.quaternion)
    u = rng.uniform(0.0, 3.0, (50, 4))
    u_v, mu_v, f_v = m.command_to_vehicle(u, w, v)
    np.testing.assert_array_equal(m.rotors_to_profile(u_v), u)
    np.testing.assert_allclose(m.vectors_to_profile(mu_v), w, atol=1e-12)
    np.testing.assert_allclose(m.vectors_to_profile(f_v), v, atol=1e-12)
    assert Mounting("id", 0.0, (0, 1, 2, 3)).identity


def test_tracker_with_frame_x_is_the_plus_tracker_at_the_wire(quad):
    """TrackerCore(frame='x') answers X-body odometry (and an X-body reference) with exactly what the + tracker
    answers the converted odometry, reordered to the X rotors, its wrench in the X frame; diagnostics report it."""
    system, ctrl = tracker_core.make_tracker_controller("quadrotor", controller="geometric")
    m = mounting_for_frame(system, "x")
    plus, xcore = TrackerCore(system, ctrl), TrackerCore(system, ctrl, RuntimeConfig(frame="x"))
    traj = planned_trajectory(system, seed=3, duration=4.0)
    traj_x = dataclasses.replace(traj, orientations=m.orientation_to_vehicle(traj.orientations),
                                 **{k: m.vectors_to_vehicle(getattr(traj, k))
                                    for k in ("angular", "linear", "angular_acc", "linear_acc")})
    assert plus.set_reference(traj)[0] and xcore.set_reference(traj_x)[0]
    rng = np.random.default_rng(4)
    for k in range(0, len(traj.times), 9):
        pose = (traj.positions[k] + 0.1 * rng.normal(size=3), traj.orientations[k], traj.angular[k] + 0.1,
                traj.linear[k] - 0.1)
        t = float(traj.times[k])
        cp, _ = plus.on_odometry(Odometry(t, *m.odometry_to_profile(*m.odometry_to_vehicle(*pose)),
                                          "world", "base_link"), t)
        cx, _ = xcore.on_odometry(Odometry(t, *m.odometry_to_vehicle(*pose), "world", "base_link"), t)
        assert cx.mode == cp.mode == "tracking"
        u, mu, f = m.command_to_vehicle(cp.u, cp.torque, cp.force)
        np.testing.assert_array_equal(cx.u, u)
        np.testing.assert_allclose(cx.torque, mu, atol=1e-12)
        np.testing.assert_allclose(cx.force, f, atol=1e-12)
        assert xcore.within_limits(cx.u)
    fs = xcore.tick(1e6)
    np.testing.assert_array_equal(fs.u, xcore.failsafe[list(m.permutation)])
    assert xcore.status()["config.frame"] == "x" and plus.status()["config.frame"] == ""
    assert tracker_core.replayed_config([{k: str(v) for k, v in xcore.status().items()
                                     if k.startswith("config.")}])["frame"] == "x"


# --- flying an X-frame plant with the shipped + policy ------------------------------------------------------


def _fly(system, controller, plant_frame, tracker_frame, duration=12.0, seed=0, offset=(0.2, -0.2, 0.1)):
    """Position RMS [m] over the flight (inf if it left the reference by > 3 m or went non-finite) and the time it
    diverged: the policy's TrackerCore and the sim plant in a Python loop, both given the same Lissajous."""
    plant_system = system_with_frame(system, plant_frame)
    traj = planned_trajectory(system, seed=seed, duration=duration)
    core = TrackerCore(system, controller, RuntimeConfig(frame=tracker_frame))
    assert core.set_reference(traj)[0]
    plant = Plant(plant_system, initial_state(plant_system, traj.positions[0], traj.orientations[0], offset))
    errors = []
    for k, t in enumerate(traj.times):
        p, q, w, v = plant.measurement()
        e = float(np.linalg.norm(p - traj.positions[k]))
        if not plant.finite() or e > 3.0:
            return math.inf, float(t)
        errors.append(e)
        cmd, _ = core.on_odometry(Odometry(float(t), p, q, w, v, "world", "base_link"), float(t))
        assert plant.command(cmd.u)
        plant.step()
    return float(np.sqrt(np.mean(np.square(errors)))), None


def test_x_frame_plant_flies_the_plus_policy_through_the_mounting():
    """The deployed quadrotor policy, 12 s of Lissajous seed 0, initial offset (0.2, -0.2, 0.1) m: the X-frame plant
    through the mounting transform tracks within 1.1x of the + plant's position RMS (measured 2026-12-25 with
    se2xr_robust_ri seed 7: 5.750 vs 5.842 cm, 0.984x; se2xr: 5.83 vs 5.69 cm, 1.025x); flown rotor i -> rotor i
    without it, the same X plant diverges (measured: 3 m off the reference at 1.02 s; se2xr 0.96 s)."""
    system, controller = tracker_core.make_tracker_controller("quadrotor")
    rms_plus, _ = _fly(system, controller, "", "")
    rms_x, _ = _fly(system, controller, "x", "x")
    rms_raw, diverged_at = _fly(system, controller, "x", "")
    assert rms_plus < 0.1, rms_plus
    assert rms_x <= 1.1 * rms_plus, (rms_x, rms_plus)
    assert rms_raw > 5 * rms_plus, (rms_raw, rms_plus, diverged_at)


# --- the nodes' `frame` parameters ------------------------------------------------------------------------------


def test_node_frame_parameters_are_checked_at_startup():
    pytest.importorskip("rclpy")
    from eqtrack_sim import node as sim
    from eqtrack_ros.ros import tracker

    tp = {name: default for name, default, *_ in tracker.PARAMETERS} | {"system": "quadrotor"}
    tracker.check_parameters(tp | {"frame": "x"})
    with pytest.raises(tracker.StartupError, match=re.escape("parameter 'frame' must be one of")):
        tracker.check_parameters(tp | {"frame": "X-frame"})
    sp = {name: default for name, default, *_ in sim.PARAMETERS} | {"system": "quadrotor"}
    sim.check_parameters(sp | {"frame": "x"})
    with pytest.raises(ValueError, match=re.escape("parameter 'frame' must be one of")):
        sim.check_parameters(sp | {"frame": "plus-frame"})
    with pytest.raises(config.ConfigError, match="applies only to a system with rotors"):
        system_with_frame(make_system("particle"), "x")
