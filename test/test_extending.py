"""A new robot needs no edits in the shared code: behaviour follows the System's declared capabilities
(has_attitude, wrench_input, actuator_label, flat_references, wrench/from_wrench), never its name.

Each shipped system is re-declared under another name (a subclass that changes nothing else) and run through
the generic code paths: the runtime conversions and rest/failsafe commands, the tracker's control step,
reference sampling and CSV round trips, feasibility, metrics fields, the simulator plant and its lockstep
pairing map, and the bag's topic list. Everything must match the original system exactly. (README, "Adding
a robot".)
"""

from dataclasses import dataclass
from typing import ClassVar

import jax
import numpy as np
import pytest

from eqtrack_ros import controllers
from eqtrack_ros.evaluation import metrics, protocol
from eqtrack_ros.references import planned
from eqtrack_ros.systems import odometry
from eqtrack_ros.tracker import inputs
from eqtrack_ros.tracker.core import TrackerCore
from eqtrack_ros.references import SampledReference, load_reference_csv, sample_lissajous, save_reference_csv
from eqtrack_ros.systems import SYSTEMS, Astrobee, Particle, Quadrotor, make_system

BASELINE = {"particle": controllers.particle_pd, "astrobee": controllers.astrobee_geometric,
            "quadrotor": controllers.quadrotor_geometric}


@dataclass(frozen=True)
class PointBot(Particle):
    name: ClassVar[str] = "pointbot"


@dataclass(frozen=True)
class FreeFlyer(Astrobee):
    name: ClassVar[str] = "freeflyer"


@dataclass(frozen=True)
class Copter(Quadrotor):
    name: ClassVar[str] = "copter"


RENAMED = {"particle": PointBot, "astrobee": FreeFlyer, "quadrotor": Copter}


@pytest.fixture(params=list(RENAMED))
def pair(request):
    original = make_system(request.param)
    return original, RENAMED[request.param](original.profile)


def leaves(tree):
    return [np.asarray(a) for a in jax.tree_util.tree_leaves(tree)]


def same(a, b):
    la, lb = leaves(a), leaves(b)
    return len(la) == len(lb) and all(x.shape == y.shape and np.array_equal(x, y) for x, y in zip(la, lb))


def test_capabilities_are_declared():
    assert (Particle.has_attitude, Astrobee.has_attitude, Quadrotor.has_attitude) == (False, True, True)
    assert (Particle.wrench_input, Astrobee.wrench_input, Quadrotor.wrench_input) == (True, True, False)
    assert Quadrotor.actuator_label == "rotor" and Quadrotor.flat_references and not Astrobee.flat_references


def test_runtime_conversions_follow_capabilities(pair):
    original, renamed = pair
    assert renamed.name != original.name
    p, q = np.array([0.3, -0.2, 1.0]), np.array([0.1, -0.2, 0.3, 0.9]) / np.linalg.norm([0.1, -0.2, 0.3, 0.9])
    w, v = np.array([0.1, 0.0, -0.2]), np.array([0.5, 0.1, 0.0])
    assert same(odometry.odometry_state(original, p, q, w, v), odometry.odometry_state(renamed, p, q, w, v))
    assert same(odometry.rest_state(original, p, q), odometry.rest_state(renamed, p, q))
    np.testing.assert_array_equal(odometry.failsafe_command(original), odometry.failsafe_command(renamed))
    u = np.asarray(original.u_lower + 0.3 * (original.u_upper - original.u_lower))
    assert same(odometry.body_wrench(original, u), odometry.body_wrench(renamed, u))
    if renamed.wrench_input:
        mu, f = (np.asarray(a, np.float64) for a in odometry.body_wrench(renamed, u))
        np.testing.assert_allclose(odometry.wrench_command(renamed, mu, f), u, rtol=1e-6, atol=1e-7)
    else:
        with pytest.raises(NotImplementedError, match="actuator commands"):
            odometry.wrench_command(renamed, np.zeros(3), np.zeros(3))
    assert protocol.fields_for(renamed) == protocol.fields_for(original)
    x, x_d = odometry.odometry_state(renamed, p, q, w, v), odometry.rest_state(renamed, p, q)
    errors = metrics.sample_squared_errors(renamed, x, x_d)
    assert tuple(errors) == protocol.fields_for(original)
    assert same(errors, metrics.sample_squared_errors(original, x, x_d))


def test_references_follow_capabilities(pair, tmp_path):
    original, renamed = pair
    key = jax.random.PRNGKey(3)
    a, b = sample_lissajous(original, key), sample_lissajous(renamed, key)
    assert a.kind == b.kind == ("none" if not original.has_attitude else "flat" if original.flat_references
                                else "expmap")
    times = np.arange(0.0, 6.0, original.dt, dtype=np.float32)
    sa, sb = SampledReference.from_reference(a, times), SampledReference.from_reference(b, times)
    assert same(sa, sb)
    # the tracker's reference path: ReferenceTrajectory -> SampledReference -> feasibility
    traj = planned.planned_trajectory(original, seed=1, duration=6.0)
    assert same(inputs.build_reference(original, traj), inputs.build_reference(renamed, traj))
    # a CSV the renamed system writes reads back as the original's does
    for system, ref in ((original, a), (renamed, b)):
        save_reference_csv(ref, tmp_path / f"{system.name}.csv", times)
    ra = load_reference_csv(original, tmp_path / f"{original.name}.csv", check=False)
    rb = load_reference_csv(renamed, tmp_path / f"{renamed.name}.csv", check=False)
    assert same(jax.vmap(ra.derivatives)(times[:50]), jax.vmap(rb.derivatives)(times[:50]))


def test_tracker_commands_follow_capabilities(pair):
    original, renamed = pair
    traj = planned.planned_trajectory(original, seed=2, duration=3.0)
    cores = [TrackerCore(s, BASELINE[original.name](s, None)) for s in (original, renamed)]
    for core in cores:
        assert core.set_reference(traj)[0]
    for k in range(0, len(traj.times), 7):
        odom = inputs.Odometry(float(traj.times[k]), traj.positions[k] + 0.1, traj.orientations[k], traj.angular[k],
                                traj.linear[k], "world", "base_link")
        (ca, _), (cb, _) = (core.on_odometry(odom, 0.0) for core in cores)
        assert ca.mode == cb.mode == "tracking"
        np.testing.assert_array_equal(ca.u, cb.u)
        np.testing.assert_array_equal(ca.torque, cb.torque)
        np.testing.assert_array_equal(ca.force, cb.force)


def test_simulator_follows_capabilities(pair, monkeypatch):
    from eqtrack_ros.interface import ROTORS, default_topics
    from eqtrack_sim.node import actuator_wrench_map
    from eqtrack_sim.plant import Plant, initial_state

    original, renamed = pair
    plants = []
    for system in (original, renamed):
        x0 = initial_state(system, np.array([0.1, 0.2, 0.3]), np.array([0.0, 0.0, 0.0, 1.0]), [0.1, 0.0, 0.0])
        plants.append(Plant(system, x0, seed=4, noise_position_std=0.01, noise_attitude_std=0.01,
                            noise_angular_std=0.01))
    u = np.asarray(odometry.failsafe_command(original)) + 0.05
    for plant in plants:
        assert plant.command(u)
        for _ in range(5):
            plant.step()
    for a, b in zip(plants[0].measurement(), plants[1].measurement()):
        np.testing.assert_array_equal(a, b)
    if not renamed.wrench_input:  # lockstep pairs the actuator message with its wrench through this map
        wrench_of = actuator_wrench_map(renamed)
        for u in np.random.default_rng(0).uniform(renamed.u_lower, renamed.u_upper, (5, renamed.action_dim)):
            want = np.concatenate([np.asarray(a) for a in renamed.wrench(u.astype(np.float32))])
            np.testing.assert_allclose(wrench_of(u), want, rtol=1e-5, atol=1e-6)
    # a registered new system (docs/extending.md: in SYSTEMS and, by name, in registry.py) gets its actuator
    # topic in every bag
    from eqtrack_ros import registry

    monkeypatch.setitem(SYSTEMS, renamed.name, (type(renamed), type(renamed.profile)))
    monkeypatch.setitem(registry.ACTUATOR_COMMANDS, renamed.name, not renamed.wrench_input)
    registry.check_implemented("systems", {n: not c.wrench_input for n, (c, _) in SYSTEMS.items()},
                               registry.ACTUATOR_COMMANDS)
    assert (ROTORS in default_topics(renamed.name)) == (not renamed.wrench_input)
    assert default_topics(renamed.name) == default_topics(original.name)
