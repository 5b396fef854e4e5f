"""Analytic baselines: they track planned references within a stated bound, and saturate sensibly."""

from __future__ import annotations

import jax.numpy as jnp
import numpy as np
import pytest

from eqtrack_ros import controllers as C
from eqtrack_ros.evaluation import protocol
from eqtrack_ros.config import ConfigError
from eqtrack_ros.systems import RigidBodyState, make_system
from eqtrack_ros.tracking import TrackingState

from registry_testing import SYSTEM_NAMES

# Settled (t >= 10 s) RMS bounds from the profile's initial offsets (0.2-0.5 m, 0.1-0.2 rad per axis):
# a wrong sign or frame anywhere makes these runs diverge or stall far above them.
BOUNDS = {
    "particle": {"position_cm": 1.0, "velocity_cm_s": 1.0},
    "astrobee": {"position_cm": 1.0, "velocity_cm_s": 1.0, "rotation_rad": 0.01, "angular_velocity_rad_s": 0.01},
    "quadrotor": {"position_cm": 1.0, "velocity_cm_s": 2.0, "rotation_rad": 0.01, "angular_velocity_rad_s": 0.02},
}


@pytest.fixture(scope="module", params=SYSTEM_NAMES)
def run(request):
    s = make_system(request.param)
    return protocol.evaluate_controller(C.make_controller(s), n=3, duration=25.0, seed=7)


def test_controller_tracks_within_bound(run):
    name = run.system.name
    settled = run.aggregate(settled=True)
    full = run.aggregate(settled=False)
    for k, bound in BOUNDS[name].items():
        assert settled[k]["mean"] < bound, (name, k, settled[k])
        assert settled[k]["mean"] < full[k]["mean"], (name, k)  # the initial offset is corrected
    assert run.summary()["diverged"] == 0


def test_registry():
    assert C.controller_names("particle") == ["pd"]
    assert C.controller_names(make_system("quadrotor")) == ["geometric", "geometric_realistic"]
    assert C.make_controller(make_system("astrobee")).name == "geometric"
    with pytest.raises(ConfigError, match="unknown controller 'lqr'.*known: \\['pd'\\]"):
        C.make_controller(make_system("particle"), "lqr")


def test_quadrotor_hover_is_a_fixed_point():
    s = make_system("quadrotor")
    x = RigidBodyState(R=jnp.eye(3), r=jnp.array([1.0, 2.0, 3.0]), w=jnp.zeros(3), v=jnp.zeros(3))
    u_d = jnp.full(4, s.hover_thrust)
    u = C.make_controller(s)(TrackingState(x=x, x_d=x, u_d=u_d, t=jnp.int32(0)))
    np.testing.assert_allclose(u, u_d, rtol=1e-5)


def test_allocation_keeps_thrust_and_tilt_before_yaw():
    s = make_system("quadrotor")
    T = 4 * s.hover_thrust
    mu = jnp.array([0.02, -0.01, 0.2])  # yaw torque far beyond what the rotors can give at this thrust
    u = C.allocate(s, T, mu)
    assert bool(jnp.all(u >= s.u_lower - 1e-6) & jnp.all(u <= s.u_upper + 1e-6))
    y = s.mixer @ u
    np.testing.assert_allclose(y[:3], jnp.concatenate([jnp.array([T]), mu[:2]]), rtol=1e-4, atol=1e-6)
    assert 0.0 < float(y[3]) < float(mu[2])  # yaw scaled down, same sign
    small = jnp.array([0.01, 0.0, 0.001])
    np.testing.assert_allclose(C.allocate(s, T, small), s.rotors_from_wrench(T, small), atol=1e-6)


def test_scale_into_box_keeps_direction():
    lo, hi = -jnp.ones(3), jnp.ones(3)
    u = jnp.array([3.0, -1.5, 0.5])
    v = C.scale_into_box(u, lo, hi)
    np.testing.assert_allclose(v, u / 3.0, rtol=1e-6)
    np.testing.assert_allclose(C.scale_into_box(0.5 * v, lo, hi), 0.5 * v)


@pytest.mark.parametrize("axis", range(3))
def test_attitude_error_is_the_small_rotation_angle(axis):
    """Lee et al.'s e_R = vee(R_c^T R - R^T R_c) / 2 equals the rotation vector of R_c^T R for small angles
    (so the rotational gains are natural frequency and damping ratio, as documented)."""
    from eqtrack_ros import lie
    from eqtrack_ros.controllers import _attitude_errors

    rot = np.zeros(3)
    rot[axis] = 1e-2
    R_c = lie.so3_exp(jnp.asarray([0.3, -0.2, 0.5], jnp.float32))
    R = R_c @ lie.so3_exp(jnp.asarray(rot, jnp.float32))
    e_R, e_w = _attitude_errors(R, jnp.zeros(3), R_c, jnp.zeros(3))
    np.testing.assert_allclose(np.asarray(e_R), rot, atol=2e-5)
    np.testing.assert_allclose(np.asarray(e_w), 0.0, atol=1e-7)


def test_quadrotor_gains_retuned_for_the_realistic_plant_fly_it_where_the_nominal_ones_diverge():
    """The realistic set's motor lag and command delay make the nominally tuned geometric controller diverge;
    the same law with the gains tuned there (geometric_realistic) flies it, and still tracks the nominal model."""
    system = make_system("quadrotor")
    bound = system.profile.termination.max_position_error
    out = {}
    for name in ("geometric", "geometric_realistic"):
        ctrl = C.make_controller(system, name)
        assert ctrl.name == name
        for plant in ("realistic", "nominal"):
            ev = protocol.evaluate_controller(ctrl, 2, 15.0, plant=plant)
            out[name, plant] = (int(np.sum(~(ev.max_position_error_m <= bound))), ev.seed_rms(True)["position_cm"][0])
    assert out["geometric", "realistic"][0] == 2 and out["geometric_realistic", "realistic"][0] == 0
    assert out["geometric_realistic", "realistic"][1] < 5.0
    assert out["geometric_realistic", "nominal"] == (0, pytest.approx(out["geometric", "nominal"][1], abs=0.01))
