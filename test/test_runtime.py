"""The tracker's pure control step (TrackerCore) and its message conversions (the plant: test_sim_plant.py; bags:
test_bags.py; metrics: test_metrics.py).

No ROS graph here: these run in-process in a few seconds. The ROS-graph tests are test_ros_*.py.
"""

import os
import logging

import jax
import jax.numpy as jnp
import numpy as np
import pytest
from ros_testing import ros_env

from eqtrack_ros.references import planned
from eqtrack_ros.systems import odometry
from eqtrack_ros.tracker import inputs
from eqtrack_ros.controllers import make_controller
from eqtrack_ros.tracker.core import RuntimeConfig, TrackerCore
from eqtrack_ros.tracker.inputs import Odometry
from eqtrack_ros.systems import make_system

from registry_testing import BASELINE

SYSTEMS = list(BASELINE)


@pytest.fixture(scope="module", params=SYSTEMS)
def setup(request):
    system = make_system(request.param)
    core = TrackerCore(system, make_controller(system, BASELINE[request.param]), RuntimeConfig(stale_timeout=0.2))
    traj = planned.planned_trajectory(system, seed=1, duration=8.0)
    return system, core, traj


def odom_at(traj, k, stamp, **changes):
    fields = dict(stamp=stamp, position=traj.positions[k], orientation=traj.orientations[k],
                  angular=traj.angular[k], linear=traj.linear[k], frame_id="world", child_frame_id="base_link")
    fields.update(changes)
    return Odometry(**fields)


@pytest.fixture
def fresh(setup):
    """The module's TrackerCore, reset (keeps its compiled control step: tests stay fast)."""
    core = setup[1]
    core.reset()
    return core


def test_failsafe_is_rest_command(setup):
    system, core, _ = setup
    if system.name == "quadrotor":
        np.testing.assert_allclose(core.failsafe, np.full(4, system.hover_thrust), rtol=1e-5)
    else:
        np.testing.assert_array_equal(core.failsafe, np.zeros(system.action_dim))
    assert core.within_limits(core.failsafe)


def test_modes_hold_and_track_without_recompiling(setup, fresh):
    system, _, traj = setup
    core = fresh
    n0 = core.compile_count()
    # before a reference: hold the first received pose (x_d at rest there)
    first = odom_at(traj, 0, 0.0, position=traj.positions[0] + 0.3)
    cmd, _ = core.on_odometry(first, 0.0)
    assert cmd.mode == "hold_initial"
    x_d, u_d, _ = core.desired(0.0)
    np.testing.assert_allclose(np.asarray(system.position(x_d)), first.position, atol=1e-6)
    np.testing.assert_allclose(np.asarray(system.world_velocity(x_d)), 0.0, atol=1e-7)
    ok, _ = core.set_reference(inputs.ReferenceTrajectory(**{**traj.__dict__, "start": 1.0}))
    assert ok
    n1 = core.compile_count()
    assert n1 <= n0 + 1  # at most one compile for this reference length, at set_reference
    modes = []
    dt = system.dt
    for k in range(1, 9 * int(round(1 / dt)) + 40):
        t = k * dt
        i = min(max(int(round((t - 1.0) / dt)), 0), len(traj.times) - 1)
        cmd, kind = core.on_odometry(odom_at(traj, i, t), t)
        assert kind is None and core.within_limits(cmd.u)
        modes.append(cmd.mode)
    assert modes[0] == "pre_start" and "tracking" in modes and modes[-1] == "hold_final"
    x_d, _, mode = core.desired(100.0)
    assert mode == "hold_final"
    np.testing.assert_allclose(np.asarray(system.position(x_d)), traj.positions[-1], atol=1e-5)
    assert core.compile_count() == n1  # nothing compiled inside the control steps


def test_rejects_bad_odometry_and_keeps_last_state(setup, fresh):
    system, _, traj = setup
    core = fresh
    assert core.on_odometry(odom_at(traj, 0, 1.0), 0.0)[0] is not None
    cases = {
        "non_finite": odom_at(traj, 1, 2.0, position=np.array([np.nan, 0.0, 0.0])),
        "quaternion_norm": odom_at(traj, 1, 3.0, orientation=np.zeros(4)),
        "out_of_order": odom_at(traj, 1, 0.5),
        "frame_id": odom_at(traj, 1, 4.0, frame_id="map"),
        "child_frame_id": odom_at(traj, 1, 5.0, child_frame_id="other"),
    }
    for kind, odom in cases.items():
        cmd, warn = core.on_odometry(odom, 0.01)
        assert cmd is None and warn == kind
        assert core.on_odometry(odom, 0.01) == (None, None)  # warned once, counted twice
        assert core.counters.rejected[kind] == 2
    assert np.isinf(cases["non_finite"].angular).sum() == 0  # (the case really is NaN, not inf)
    inf = odom_at(traj, 1, 6.0, linear=np.array([np.inf, 0.0, 0.0]))
    assert core.on_odometry(inf, 0.01)[0] is None


def test_stale_odometry_failsafe_and_recovery(setup, fresh):
    system, _, traj = setup
    core = fresh
    core.on_odometry(odom_at(traj, 0, 1.0), now=10.0)
    assert core.tick(10.1) is None  # within stale_timeout = 0.2 s
    cmd = core.tick(10.21)
    assert cmd.mode == "failsafe" and np.array_equal(cmd.u, core.failsafe)
    assert core.status()["mode"] == "failsafe" and core.counters.failsafe_count == 1
    core.tick(10.3)
    assert core.counters.failsafe_count == 1  # one episode, two failsafe commands
    back, _ = core.on_odometry(odom_at(traj, 1, 1.0 + system.dt), now=10.35)
    assert back.mode != "failsafe" and core.tick(10.4) is None


def test_rejects_bad_references(setup, fresh):
    system, _, traj = setup
    core = fresh
    d = traj.__dict__
    bad_times = {**d, "times": traj.times[::-1].copy()}
    empty = {**d, **{k: v[:0] for k, v in d.items() if isinstance(v, np.ndarray)}}
    nan = {**d, "positions": np.where(np.arange(len(traj.times))[:, None] == 3, np.nan, traj.positions)}
    frame = {**d, "frame_id": "map"}
    for fields, kind in ((bad_times, "reference_times"), (empty, "reference_empty"),
                         (nan, "reference_non_finite"), (frame, "reference_frame_id")):
        ok, warn = core.set_reference(inputs.ReferenceTrajectory(**fields))
        assert not ok and warn == kind and core.reference is None
    assert core.set_reference(traj)[0]


def test_every_command_finite_and_within_limits_under_garbage(setup, fresh):
    """Finite but absurd odometry (huge errors and rates) still yields commands inside the limits."""
    system, _, traj = setup
    core = fresh
    core.set_reference(traj)
    rng = np.random.default_rng(0)
    for k in range(200):
        q = rng.normal(size=4)
        odom = odom_at(traj, 0, 0.01 * (k + 1), position=rng.normal(scale=1e4, size=3),
                       orientation=q / np.linalg.norm(q), angular=rng.normal(scale=1e3, size=3),
                       linear=rng.normal(scale=1e4, size=3))
        cmd, _ = core.on_odometry(odom, 0.0)
        assert core.within_limits(cmd.u), cmd.u
        assert np.all(np.isfinite(cmd.force)) and np.all(np.isfinite(cmd.torque))


def test_non_finite_controller_output_becomes_failsafe():
    from eqtrack_ros.controllers import Controller

    system = make_system("quadrotor")
    nan_ctrl = Controller("nan", system, lambda s: jnp.full(4, jnp.nan))
    core = TrackerCore(system, nan_ctrl)
    cmd, _ = core.on_odometry(Odometry(0.0, np.zeros(3), np.array([0, 0, 0, 1.0]), np.zeros(3), np.zeros(3),
                                       "world", "base_link"), 0.0)
    np.testing.assert_array_equal(cmd.u, core.failsafe)
    assert core.counters.non_finite_outputs == 1


def test_odometry_state_round_trip(setup):
    system, _, traj = setup
    x = odometry.odometry_state(system, traj.positions[5], traj.orientations[5], traj.angular[5], traj.linear[5])
    p, q, w, v = odometry.state_odometry(system, x)
    np.testing.assert_allclose(np.asarray(p), traj.positions[5], atol=1e-6)
    np.testing.assert_allclose(np.asarray(v), traj.linear[5], atol=1e-5)
    if system.name != "particle":
        assert abs(abs(float(np.dot(np.asarray(q), traj.orientations[5]))) - 1.0) < 1e-6


# --- conversions and bags (messages, no graph) ----------------------------------------------------


def test_message_round_trips(setup, fresh):
    from eqtrack_ros.ros import convert
    from eqtrack_ros.bags import messages

    system, _, traj = setup
    core = fresh
    back = messages.reference_from_msg(convert.reference_msg(traj))
    for name in ("times", "positions", "orientations", "angular", "linear", "angular_acc", "linear_acc"):
        np.testing.assert_allclose(getattr(back, name), getattr(traj, name), atol=1e-9, err_msg=name)
    msg = convert.odometry_msg(1_234_567_891, traj.positions[2], traj.orientations[2], traj.angular[2],
                               traj.linear[2])
    o = messages.odometry_from_msg(msg)
    assert o.stamp_ns == 1_234_567_891 and o.frame_id == "world" and o.child_frame_id == "base_link"
    np.testing.assert_array_equal(o.position, traj.positions[2])
    cmd, _ = core.on_odometry(o, 0.0)
    stamp, torque, force = messages.wrench_from_msg(convert.wrench_msg(cmd))
    assert stamp == 1_234_567_891
    np.testing.assert_allclose(odometry.wrench_command(system, torque, force)
                               if system.name != "quadrotor" else messages.rotors_from_msg(convert.rotor_msg(cmd.u)),
                               cmd.u)


# --- review fixes: failsafe stamps, time resets, reference buckets, feasibility, diagnostics -------


def test_failsafe_never_carries_an_unanswered_odometry_stamp(setup, fresh):
    """A frozen ROS clock (a paused sim: /clock = the pending odometry stamp) never stamps a failsafe with an
    odometry stamp: last accepted + k ns instead; an advancing clock is used as it is."""
    system, _, traj = setup
    core = fresh
    last = 1_000_000_000
    core.on_odometry(odom_at(traj, 0, last * 1e-9, stamp_ns=last), now=10.0)
    pending = last + 20_000_000  # the sim's next odometry, never received; /clock sits there
    stamps = [core.tick(10.21 + 0.02 * j, stamp_ns=pending).stamp_ns for j in range(3)]
    assert stamps == [last + 1, last + 2, last + 3]
    # the clock is past last + stale_timeout (0.2 s) but sits at an odometry message that was received and
    # rejected (a lockstep sim waits for its answer): not that stamp either
    rejected = last + 300_000_000
    assert core.on_odometry(odom_at(traj, 0, rejected * 1e-9, stamp_ns=rejected, frame_id="map"), 10.3)[0] is None
    assert core.tick(10.32, stamp_ns=rejected).stamp_ns == last + 4
    clock = last + 320_000_000  # an advancing clock, past last + stale_timeout: used as it is
    assert core.tick(10.34, stamp_ns=clock).stamp_ns == clock
    assert core.tick(10.36, stamp_ns=clock).stamp_ns == clock + 1  # strictly increasing
    # fresh odometry: answered with its own stamp, the next failsafe episode starts from it
    back, _ = core.on_odometry(odom_at(traj, 0, 2.0, stamp_ns=2_000_000_000), now=10.5)
    assert back.stamp_ns == 2_000_000_000
    assert core.tick(10.75, stamp_ns=2_000_000_000).stamp_ns == 2_000_000_001
    assert core.tick(10.8).stamp_ns == int(round(10.8 * 1e9))  # default clock: `now` (steady), far ahead


def test_large_backwards_stamp_is_a_time_reset(setup, fresh):
    system, _, traj = setup
    core = fresh
    assert core.on_odometry(odom_at(traj, 0, 1e6), 0.0)[1] is None  # one far-future stamp
    cmd, warn = core.on_odometry(odom_at(traj, 0, 1.0), 0.01)  # the real stream: a time reset, accepted
    assert cmd is not None and cmd.stamp == 1.0 and warn == "time_reset"
    assert core.counters.time_resets == 1 and "jumped back" in core.detail("time_reset")
    assert core.on_odometry(odom_at(traj, 0, 1.02), 0.02)[1] is None
    cmd, warn = core.on_odometry(odom_at(traj, 0, 0.5), 0.03)  # less than 1 s back: out of order
    assert cmd is None and warn == "out_of_order" and core.counters.time_resets == 1
    cmd, warn = core.on_odometry(odom_at(traj, 0, 0.0), 0.04)  # a restart at 0 after 1.02 s: a reset
    assert cmd is not None and warn == "time_reset" and core.status()["time_resets"] == 2


class _CompileLog(logging.Handler):
    """Counts XLA compilations (jax's log_compiles records) while installed."""

    def __init__(self):
        super().__init__()
        self.compiled: list[str] = []

    def emit(self, record):
        if record.getMessage().startswith("Compiling"):
            self.compiled.append(record.getMessage()[:160])

    def __enter__(self):
        self._previous = jax.config.jax_log_compiles
        jax.config.update("jax_log_compiles", True)
        logging.getLogger("jax").addHandler(self)
        return self

    def __exit__(self, *exc):
        logging.getLogger("jax").removeHandler(self)
        jax.config.update("jax_log_compiles", self._previous)


def test_references_of_any_length_are_adopted_and_tracked_without_compiling(setup, fresh):
    """No reference compiles anything when it arrives or while it is tracked (a compile on the control thread
    stalled the tracker 0.5-1.2 s); fails if the step depends on the reference's length again."""
    system, core, traj = setup
    core = fresh
    long = planned.planned_trajectory(system, seed=2, duration=60.0)
    d = long.__dict__
    cut = lambda n: inputs.ReferenceTrajectory(**{k: (v[:n] if isinstance(v, np.ndarray) else v)  # noqa: E731
                                                   for k, v in d.items()})
    counts = core.compile_count(), core.feasibility_compile_count()
    assert counts == (2, 1)  # hold + track, and the feasibility check: all compiled at construction
    with _CompileLog() as log:
        for n in (1, 2, 3, 17, 70, 129, 1000, len(long.times)):
            core.reset()  # the odometry below starts at t = 0 for every reference
            ok, _ = core.set_reference(cut(n))
            assert ok and len(core.reference) == max(n, 2)  # a single point is held as two
            for k in sorted({0, n // 2, n - 1}):
                t = float(long.times[k])
                cmd, _ = core.on_odometry(odom_at(long, k, t, position=long.positions[k] + 0.05), t)
                assert cmd.mode == "tracking" and core.within_limits(cmd.u)
    assert log.compiled == [], log.compiled
    assert (core.compile_count(), core.feasibility_compile_count()) == counts


def test_reference_window_samples_exactly_like_the_whole_reference(setup, fresh):
    from eqtrack_ros.references import PackedReference

    system, core, traj = setup
    core = fresh
    assert core.set_reference(traj)[0]
    ref, packed = core.reference, core._packed
    T = packed.times
    assert len(packed) == len(ref) == len(traj.times)
    # point times, midpoints, both ends and beyond them (ends held), float32 as the tracker passes them
    taus = np.concatenate([T, 0.5 * (T[1:] + T[:-1]), [T[0] - 1.0, T[-1] + 1.0, np.nextafter(T[-1], np.inf)]])
    taus = taus.astype(np.float32)
    windows = packed.window(taus)  # the feasibility check's vectorised path
    whole = jax.jit(lambda r, t: r.sample(t))
    part = jax.jit(lambda w, t: PackedReference.unpack(system, w).sample(t))
    for k, tau in enumerate(taus):
        w = packed.window(tau)  # the control step's scalar path: the same segment
        np.testing.assert_array_equal(w, windows[k])
        assert w[0, 0] <= max(tau, T[0]) and (min(tau, T[-1]) <= w[1, 0])
        want = jax.tree_util.tree_leaves(whole(ref, tau))
        got = jax.tree_util.tree_leaves(part(w, tau))
        assert all(np.array_equal(a, b) for a, b in zip(want, got)), tau
    # and the control step: the command equals the control law on the whole reference's sample
    for i in (0, 3, len(T) // 2, len(T) - 1):
        t = float(traj.times[i])
        cmd, _ = core.on_odometry(odom_at(traj, i, t, position=traj.positions[i] + 0.05), t)
        assert cmd.mode == "tracking"
        args = [np.asarray(x, np.float32) for x in (traj.positions[i] + 0.05, traj.orientations[i],
                                                    traj.angular[i], traj.linear[i])]
        x_d, u_d = whole(ref, np.float32(t - traj.start))
        u, mu, f, _ = core._law(*args, x_d, jnp.asarray(u_d, jnp.float32))
        np.testing.assert_allclose(cmd.u, np.clip(np.asarray(u, np.float64), core.lower, core.upper),
                                   rtol=1e-5, atol=1e-6)
        np.testing.assert_allclose(cmd.force, np.asarray(f, np.float64), rtol=1e-5, atol=1e-6)


def test_reference_window_skips_points_whose_times_coincide_in_float32():
    """Times distinct in float64 but equal in float32 (a late time_from_start): the window's segment is the one
    the whole reference interpolates on at every t, before its start too (no zero-length segment, no NaN)."""
    from eqtrack_ros.references import PackedReference, SampledReference

    system = make_system("particle")
    ref = SampledReference.from_arrays(system, [1e5, 1e5 + 1e-3, 1e5 + 2e-3, 1e5 + 0.5],
                                       np.arange(12.0).reshape(4, 3))
    packed = PackedReference(ref)
    whole = jax.jit(lambda r, t: r.sample(t))
    part = jax.jit(lambda w, t: PackedReference.unpack(system, w).sample(t))
    for tau in np.array([99999.0, 1e5, 1e5 + 0.25, 1e5 + 0.5, 1e5 + 1.0, np.inf, -np.inf], np.float32):
        got = jax.tree_util.tree_leaves(part(packed.window(tau), tau))
        assert all(np.all(np.isfinite(g)) for g in got), tau
        assert all(np.array_equal(w, g) for w, g in zip(jax.tree_util.tree_leaves(whole(ref, tau)), got)), tau
        np.testing.assert_array_equal(packed.window(tau), packed.window(np.array([tau]))[0])


def test_infeasible_reference_is_accepted_counted_and_described(setup, fresh):
    from eqtrack_ros.references import check_feasibility

    system, _, traj = setup
    core = fresh
    assert core.set_reference(traj) == (True, None) and core.feasibility.feasible
    assert core.status()["reference_infeasible"] == 0
    fast = inputs.ReferenceTrajectory(**{**traj.__dict__, "linear_acc": traj.linear_acc * 200.0 + 50.0})
    ok, warn = core.set_reference(fast)
    assert ok and warn == "reference_infeasible" and core.trajectory is fast
    feas = core.feasibility
    assert not feas.feasible and feas.excess > 0
    text = core.detail("reference_infeasible")
    assert feas.channel in text and "beyond" in text and "time_from_start" in text
    ref = check_feasibility(core.reference)  # the library's check on the unpadded reference agrees
    assert ref.channel == feas.channel and ref.time == pytest.approx(feas.time, abs=1e-4)
    assert ref.excess == pytest.approx(feas.excess, rel=1e-5, abs=1e-6)
    assert core.set_reference(fast) == (True, None)  # warned once, counted twice
    assert core.status()["reference_infeasible"] == 2 and core.status()["reference_limit_excess"] != ""


def test_rejections_say_what_was_wrong(setup, fresh):
    system, _, traj = setup
    core = fresh
    cmd, kind = core.on_odometry(odom_at(traj, 0, 1.0, frame_id="odom"), 0.0)
    assert kind == "frame_id" and "'odom'" in core.detail(kind) and "'world'" in core.detail(kind)
    cmd, kind = core.on_odometry(odom_at(traj, 0, 1.0, child_frame_id="base_footprint"), 0.0)
    assert "'base_footprint'" in core.detail(kind) and "'base_link'" in core.detail(kind)
    assert core.status()["last_reference_error"] == ""
    ok, kind = core.set_reference(inputs.ReferenceTrajectory(**{**traj.__dict__, "frame_id": "map"}))
    assert not ok and "'map'" in core.status()["last_reference_error"]
    bad = traj.times.copy()
    bad[7] = bad[6]
    ok, kind = core.set_reference(inputs.ReferenceTrajectory(**{**traj.__dict__, "times": bad}))
    assert kind == "reference_times" and "point 7" in core.status()["last_reference_error"]
    core.reset()
    assert core.status()["last_reference_error"] == "" and core.detail("frame_id") == ""


def test_diagnostics_warn_on_non_finite_outputs():
    from eqtrack_ros.ros.tracker import diagnostic_summary

    system = make_system("particle")
    core = TrackerCore(system, make_controller(system, "pd"))
    assert diagnostic_summary(core.status()) == ("OK", "waiting")
    core.counters.non_finite_outputs = 3
    level, message = diagnostic_summary(core.status())
    assert level == "WARN" and "3 non-finite controller outputs replaced by the failsafe" in message
    core.mode = "failsafe"
    assert diagnostic_summary(core.status())[0] == "ERROR"


def test_reference_quaternion_tolerance_is_the_trackers_parameter(setup):
    """A reference point whose quaternion norm is 1.08 is rejected at the default 0.05 and accepted with a
    tolerance of 0.1 (TrackerCore passes its config's quaternion_tolerance, the parameter that governs odometry)."""
    system, _, traj = setup
    q = traj.orientations.copy()
    q[3] *= 1.08
    bad = inputs.ReferenceTrajectory(**{**traj.__dict__, "orientations": q})
    kind, detail = inputs.reference_problem(bad)
    assert kind == "reference_invalid" and "point 3" in detail and "within 0.05" in detail
    assert inputs.reference_problem(bad, quaternion_tolerance=0.1) == (None, "")


def test_node_executables_dispatch_jax_synchronously():
    """run_nodes' synchronous_dispatch really turns asynchronous CPU dispatch off (it swallows an unknown option:
    a jax that renamed it would silently bring back the thread hand-off per control step)."""
    import subprocess
    import sys

    code = ("import jax; from eqtrack_ros.ros.process import synchronous_dispatch; "
            "assert jax.config.values['jax_cpu_enable_async_dispatch']; synchronous_dispatch(); "
            "assert not jax.config.values['jax_cpu_enable_async_dispatch']")
    subprocess.run([sys.executable, "-c", code], check=True, timeout=120)


def test_node_jax_settings_wait_for_the_first_jax_import(tmp_path):
    """run_nodes' jax settings (node_jax_settings) import nothing themselves and are applied the moment jax is
    first imported, by whatever imports it: jax then runs with the compile cache and synchronous dispatch; its
    module keeps its own loader; a find_spec before the import does not use the hook up."""
    import subprocess
    import sys

    code = ("import importlib.util, sys; from eqtrack_ros.ros.process import node_jax_settings; "
            "node_jax_settings(); node_jax_settings(); "
            "assert 'jax' not in sys.modules, 'node_jax_settings imported jax'; "
            "assert importlib.util.find_spec('jax') is not None and 'jax' not in sys.modules; "
            "import jax.numpy; v = jax.config.values; "
            "assert v['jax_cpu_enable_async_dispatch'] is False, v['jax_cpu_enable_async_dispatch']; "
            f"assert v['jax_compilation_cache_dir'] == {str(tmp_path / 'cache')!r}, v['jax_compilation_cache_dir']; "
            "assert v['jax_persistent_cache_min_compile_time_secs'] == 0.0; "
            "assert type(jax.__loader__).__name__ == 'SourceFileLoader', jax.__loader__; "
            "assert not any(type(f).__name__ == '_AfterImport' for f in sys.meta_path); "
            "assert float(jax.numpy.ones(2).sum()) == 2.0")
    env = dict(os.environ) | {"EQTRACK_JAX_CACHE": str(tmp_path / "cache")}
    env.pop("JAX_COMPILATION_CACHE_DIR", None)
    proc = subprocess.run([sys.executable, "-c", code], env=env, capture_output=True, text=True, timeout=120)
    assert proc.returncode == 0, proc.stderr
    assert "RuntimeWarning" not in proc.stderr, proc.stderr  # synchronous_dispatch found no backend running


def test_registry_names_what_is_implemented():
    """registry.py (names only, jax-free) and the implementations it names agree, and a mismatch is refused."""
    from eqtrack_ros import controllers, registry, systems

    assert registry.system_names() == list(systems.SYSTEMS)
    for name, (cls, _) in systems.SYSTEMS.items():
        assert registry.takes_actuator_commands(name) is (not cls.wrench_input)
        assert registry.controller_names(name) == list(controllers._REGISTRY.get(name, {}))
    assert registry.controller_names("blimp") == [] and registry.takes_actuator_commands("blimp") is False
    with pytest.raises(RuntimeError, match="register a new one in both places"):
        registry.check_implemented("systems", {**registry.ACTUATOR_COMMANDS, "blimp": False},
                                   registry.ACTUATOR_COMMANDS)
    with pytest.raises(RuntimeError):  # a robot's wrench_input that contradicts the registry
        registry.check_implemented("systems", {**registry.ACTUATOR_COMMANDS, "quadrotor": False},
                                   registry.ACTUATOR_COMMANDS)


def test_closed_loop_flights_announce_participants_often_unless_a_dds_profile_is_set():
    """flight_discovery_env: the shipped Fast DDS profile (a participant announced every 0.25 s) for closed_loop's
    children; a profile of the user's or another RMW left alone; and Fast DDS loads the file without an error."""
    import subprocess
    import sys
    import xml.etree.ElementTree as ET

    from eqtrack_ros.ros.process import FLIGHT_DISCOVERY_PROFILE, flight_discovery_env

    env = flight_discovery_env({"PATH": "/bin", "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp"})
    assert env == {"PATH": "/bin", "RMW_IMPLEMENTATION": "rmw_fastrtps_cpp",
                   "FASTRTPS_DEFAULT_PROFILES_FILE": FLIGHT_DISCOVERY_PROFILE}
    assert flight_discovery_env({})["FASTRTPS_DEFAULT_PROFILES_FILE"] == FLIGHT_DISCOVERY_PROFILE
    for own in ({"FASTRTPS_DEFAULT_PROFILES_FILE": "/mine.xml"}, {"FASTDDS_DEFAULT_PROFILES_FILE": "/mine.xml"},
                {"RMW_IMPLEMENTATION": "rmw_cyclonedds_cpp"}):
        assert flight_discovery_env(own) == own
    ns = {"d": "http://www.eprosima.com/XMLSchemas/fastRTPS_Profiles"}
    root = ET.parse(FLIGHT_DISCOVERY_PROFILE).getroot()
    lease = root.find("d:participant/d:rtps/d:builtin/d:discovery_config/d:leaseAnnouncement", ns)
    assert root.find("d:participant", ns).get("is_default_profile") == "true"
    assert (int(lease.find("d:sec", ns).text), int(lease.find("d:nanosec", ns).text)) == (0, 250_000_000)
    # Fast DDS parses it (a malformed or unknown element is an XMLPARSER error on stderr, and the node still starts);
    # ros_env() gives the child this profile (flight_discovery_env), unless the caller's environment names its own
    code = "import rclpy; rclpy.init(); n = rclpy.create_node('profile_check'); n.destroy_node(); rclpy.shutdown()"
    run = subprocess.run([sys.executable, "-c", code], env=ros_env(), capture_output=True, text=True, timeout=120)
    assert run.returncode == 0 and "XMLPARSER" not in run.stdout + run.stderr, run.stdout + run.stderr


# A robot's odometry clock is epoch time: ~1.7e9 s. The reference is sampled at stamp - start (float64), and the
# command is the controller's on (x, x_d(tau), u_d(tau)) from the planned reference itself (not the tracker's copy).
ROBOT_START = 1.7e9 + 0.25


def test_tracking_samples_the_reference_at_stamp_minus_start(setup, fresh):
    from eqtrack_ros import references
    from eqtrack_ros.tracking import TrackingState

    system, core, _ = setup
    traj = planned.planned_trajectory(system, seed=1, duration=8.0, start=ROBOT_START)
    ref = references.index(references.lissajous_references(system, 1, seed=1, duration=8.0), 0)  # what it sampled
    assert fresh.set_reference(traj)[0]
    sample = jax.jit(ref.sample)
    command = jax.jit(lambda s: system.clip(core.controller.command(s)))
    span = np.asarray(system.u_upper) - np.asarray(system.u_lower)
    rng = np.random.default_rng(3)
    for k in (5, 40, 101, len(traj.times) - 2):
        tau = float(traj.times[k])
        # off the reference (position, velocity), so the controller's feedback terms matter too
        odom = odom_at(traj, k, ROBOT_START + tau, position=traj.positions[k] + rng.normal(0, 0.05, 3),
                       linear=traj.linear[k] + rng.normal(0, 0.05, 3))
        cmd, kind = fresh.on_odometry(odom, now=float(k))
        assert kind is None and cmd.mode == "tracking", (k, cmd.mode)
        x = odometry.odometry_state(system, odom.position, odom.orientation, odom.angular, odom.linear)
        x_d, u_d = sample(jnp.float32(tau))
        want = np.asarray(command(TrackingState(x=x, x_d=x_d, u_d=jnp.asarray(u_d, jnp.float32), t=jnp.int32(0))))
        np.testing.assert_allclose(cmd.u, want, atol=2e-3 * float(span.max()), rtol=0, err_msg=f"k={k}")
        assert cmd.stamp == ROBOT_START + tau  # the command answers this odometry


def test_particle_odometry_velocity_is_body_frame(fresh):
    """The particle's odometry twist is in the body (child) frame: a heading rotates it into the world."""
    system = make_system("particle")
    quarter = np.array([0.0, 0.0, np.sin(np.pi / 4), np.cos(np.pi / 4)])  # 90 deg about z
    x = odometry.odometry_state(system, np.zeros(3), quarter, np.zeros(3), np.array([1.0, 0.0, 0.5]))
    np.testing.assert_allclose(np.asarray(x.v), [0.0, 1.0, 0.5], atol=1e-6)
    x0 = odometry.odometry_state(system, np.zeros(3), np.array([0.0, 0.0, 0.0, 1.0]), np.zeros(3),
                                np.array([0.0, 1.0, 0.5]))
    np.testing.assert_allclose(np.asarray(x.v), np.asarray(x0.v), atol=1e-6)  # the same world velocity


def test_holds_are_at_rest_at_the_right_point(setup, fresh):
    """pre_start holds the reference's first point, hold_final its last, at rest; with gravity level at the
    point's heading (the body x axis's yaw, odometry.rest_state) and u_d holds it (zero acceleration)."""
    from eqtrack_ros import lie

    system, _, _ = setup
    traj = planned.planned_trajectory(system, seed=1, duration=8.0, start=ROBOT_START)
    assert fresh.set_reference(traj)[0]
    for t, mode, k in ((ROBOT_START - 1.0, "pre_start", 0), (ROBOT_START + 20.0, "hold_final", -1)):
        x_d, u_d, got = fresh.desired(t)
        assert got == mode
        np.testing.assert_allclose(np.asarray(system.position(x_d)), traj.positions[k], atol=1e-5)
        np.testing.assert_allclose(np.asarray(system.world_velocity(x_d)), 0.0, atol=1e-7)
        xdot = jnp.zeros(3 if system.name == "particle" else 6, jnp.float32)
        np.testing.assert_allclose(np.asarray(u_d), np.asarray(system.clip(system.inverse_dynamics(x_d, xdot))),
                                   atol=1e-6)
        if system.name == "particle":
            continue
        np.testing.assert_allclose(np.asarray(x_d.w), 0.0, atol=1e-7)
        R_point = np.asarray(lie.quat_to_rotation(jnp.asarray(traj.orientations[k], jnp.float32)))
        R_hold = np.asarray(x_d.R)
        if system.name == "quadrotor":
            yaw = np.arctan2(R_point[1, 0], R_point[0, 0])
            np.testing.assert_allclose(R_hold, np.asarray(lie.rotz(jnp.float32(yaw))), atol=1e-5)
            # and it is level: the thrust axis is vertical, so the rotors' thrusts cancel gravity alone
            np.testing.assert_allclose(R_hold[:, 2], [0.0, 0.0, 1.0], atol=1e-6)
        else:  # Astrobee holds the point's full attitude (no gravity to level against)
            np.testing.assert_allclose(R_hold, R_point, atol=1e-5)
