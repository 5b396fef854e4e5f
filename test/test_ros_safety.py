"""Input safety of the real tracker node over DDS: bad odometry, stale odometry, bad references.

One tracker process (quadrotor, geometric baseline: the checks concern the node's input handling, not
the policy) and this test process as the odometry/reference source. Every command seen on the wire must
be finite and within the rotor limits; the failsafe (hover thrust) must engage within one control period
of the stale timeout and release on fresh odometry; diagnostics must say why.
"""

import os
import signal
import subprocess
import time

import numpy as np
import pytest
from ros_testing import BIN, ros_env, use_domain

pytestmark = pytest.mark.slow

STALE = 0.3  # s


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    env = ros_env()
    use_domain(env)
    bag = tmp_path_factory.mktemp("safety") / "bag"
    tracker = subprocess.Popen(
        [str(BIN / "tracker"), "--ros-args", "-p", "system:=quadrotor", "-p", "controller:=geometric",
         "-p", f"stale_timeout:={STALE}", "-p", "diagnostics_period:=0.05", "-p", f"log_bag:={bag}"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, stdin=subprocess.DEVNULL)
    rclpy.init()
    node = rclpy.create_node("safety_test")
    reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    g = {"node": node, "wrench": [], "rotors": [], "diag": [], "tracker": tracker, "bag": bag}
    g["pub_odom"] = node.create_publisher(Odometry, "odom", reliable)
    g["pub_ref"] = node.create_publisher(MultiDOFJointTrajectory, "reference", latched)
    node.create_subscription(WrenchStamped, "cmd_wrench", lambda m: g["wrench"].append((time.time(), m)), reliable)
    node.create_subscription(Float64MultiArray, "cmd_rotor_thrusts", lambda m: g["rotors"].append(m), reliable)
    node.create_subscription(DiagnosticArray, "/diagnostics", lambda m: g["diag"].append(m), reliable)
    deadline = time.monotonic() + 120
    while node.count_subscribers("odom") == 0 or node.count_publishers("cmd_wrench") == 0:
        assert tracker.poll() is None, tracker.stdout.read()
        assert time.monotonic() < deadline, "tracker did not come up"
        rclpy.spin_once(node, timeout_sec=0.1)
    yield g
    if tracker.poll() is None:
        tracker.send_signal(signal.SIGINT)
        tracker.communicate(timeout=30)
    node.destroy_node()
    rclpy.shutdown()


def spin(g, seconds):
    import rclpy

    end = time.monotonic() + seconds
    while time.monotonic() < end:
        rclpy.spin_once(g["node"], timeout_sec=0.005)


def diag_values(g):
    st = g["diag"][-1].status[0]
    return st, {kv.key: kv.value for kv in st.values}


def spin_until(g, pred, guard_s=120.0):
    """Spin until pred() (a hang guard of guard_s, never a time limit on the tracker); returns pred()."""
    end = time.monotonic() + guard_s
    while not pred() and time.monotonic() < end:
        spin(g, 0.01)
    return pred()


def wait_diag(g, pred, seconds=60.0):
    end = time.monotonic() + seconds
    while time.monotonic() < end:
        spin(g, 0.05)
        if g["diag"] and pred(*diag_values(g)):
            return diag_values(g)
    return diag_values(g)


def test_input_safety(graph):
    from eqtrack_ros.ros import convert
    from eqtrack_ros.bags import messages
    from eqtrack_ros.references.planned import planned_trajectory
    from eqtrack_ros.tracker.inputs import ReferenceTrajectory
    from eqtrack_ros.systems import make_system

    g = graph
    system = make_system("quadrotor")
    dt, dt_ns = system.dt, int(round(system.dt * 1e9))
    traj = planned_trajectory(system, seed=0, duration=20.0)
    g["pub_ref"].publish(convert.reference_msg(traj))
    g["references"] = 1
    st, kv = wait_diag(g, lambda st, kv: kv["reference"] == f"{len(traj.times)} points", 120.0)
    assert kv["reference"] == f"{len(traj.times)} points" and kv["mode"] == "waiting"
    # matched readers of each command topic: this test node and the tracker's own bag recorder (a lockstep
    # sim waits on this count so that no recorder misses the first commands)
    st, kv = wait_diag(g, lambda st, kv: kv["command_subscribers"] == "2", 30.0)
    assert kv["command_subscribers"] == "2"

    def send(k, **bad):
        fields = dict(position=traj.positions[k], orientation=traj.orientations[k], angular=traj.angular[k],
                      linear=traj.linear[k])
        fields.update(bad)
        t_pub = time.time()
        g["pub_odom"].publish(convert.odometry_msg(k * dt_ns, **fields))
        g.setdefault("sent", []).append(k * dt_ns)
        spin(g, dt)
        return t_pub

    stamps = lambda: [messages.time_ns(m.header.stamp) for _, m in g["wrench"]]  # noqa: E731
    k = 0

    def keep_flying(pred, seconds=120.0):
        """Send good odometry every period (never stale) until the diagnostics satisfy pred."""
        nonlocal k
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            send(k)
            k += 1
            if g["diag"] and pred(*diag_values(g)):
                break
        return diag_values(g)

    for k in range(20):
        send(k)
    k = 20
    keep_flying(lambda st, kv: int(kv["commands"]) >= 20)
    # published by the tracker (its count) is not yet received here: wait for them, however loaded the machine
    assert spin_until(g, lambda: set(j * dt_ns for j in range(20)) <= set(stamps())), \
        "every good odometry sample is answered"

    # bad odometry: NaN, zero quaternion, out-of-order stamp -> no command answers them
    send(k, position=np.array([np.nan, 0.0, 0.0]))
    send(k + 1, orientation=np.zeros(4))
    nan_stamp, zero_q_stamp = k * dt_ns, (k + 1) * dt_ns
    old = k - 10  # 0.2 s back: out of order (more than 1 s back would be a time reset, accepted)
    send(old, linear=np.array([9.0, 9.0, 9.0]))
    k += 2
    # bad references: decreasing times, empty -> rejected, the previous one kept
    d = traj.__dict__
    g["pub_ref"].publish(convert.reference_msg(ReferenceTrajectory(**{**d, "times": traj.times[::-1].copy()})))
    spin(g, 0.1)  # a latched (depth 1) publisher keeps only its newest reference for late readers
    empty = {key: (v[:0] if isinstance(v, np.ndarray) else v) for key, v in d.items()}
    g["pub_ref"].publish(convert.reference_msg(ReferenceTrajectory(**empty)))
    g["references"] = 3
    st, kv = keep_flying(lambda st, kv: int(kv["rejected.reference_empty"]) >= 1
                         and int(kv["rejected.reference_times"]) >= 1)
    assert nan_stamp not in stamps() and zero_q_stamp not in stamps()
    assert stamps().count(old * dt_ns) == 1  # answered once, when it was in order
    assert int(kv["rejected.non_finite"]) == 1 and int(kv["rejected.quaternion_norm"]) == 1
    assert int(kv["rejected.out_of_order"]) == 1
    assert int(kv["rejected.reference_times"]) == 1 and int(kv["rejected.reference_empty"]) == 1
    assert kv["mode"] == "tracking" and kv["reference"] == f"{len(traj.times)} points"
    assert "inputs rejected" in st.message
    episodes = int(kv["failsafe_count"])

    # stale odometry (the source pauses): failsafe within one period of the timeout, then recovery
    n_cmd = len(g["wrench"])
    last_sent = send(k)
    spin(g, STALE + 0.5)
    is_failsafe = lambda m: messages.time_ns(m.header.stamp) not in set(g["sent"])  # noqa: E731
    spin_until(g, lambda: any(is_failsafe(m) for _, m in g["wrench"][n_cmd:]))  # a loaded tracker may be late
    fresh = g["wrench"][n_cmd:]
    failsafe = [(t, m) for t, m in fresh if is_failsafe(m)]
    assert failsafe, "no failsafe command while odometry was stale"
    first_stamp = messages.time_ns(failsafe[0][1].header.stamp) * 1e-9  # tracker clock (system time)
    # the tracker's own clock at the failsafe publication: timeout + at most one period (+ 50 ms for the
    # last odometry to travel and be handled)
    # never early (a safety property, deterministic); on time (within a period + 50 ms) is a real-time property a
    # loaded machine cannot promise, so it is checked only while the load leaves this test a core (issue 16 §6)
    assert STALE <= first_stamp - last_sent, first_stamp - last_sent
    if os.getloadavg()[0] < (os.cpu_count() or 1) - 0.5:
        assert first_stamp - last_sent <= STALE + dt + 0.05, first_stamp - last_sent
    hover = np.full(4, system.hover_thrust)
    assert spin_until(g, lambda: any(np.allclose(np.asarray(m.data), hover, rtol=1e-5) for m in g["rotors"][-5:]))
    st, kv = wait_diag(g, lambda st, kv: kv["mode"] == "failsafe")
    assert kv["mode"] == "failsafe" and st.level == st.ERROR and "stale" in st.message
    k += 1
    st, kv = keep_flying(lambda st, kv: kv["mode"] == "tracking")
    assert kv["mode"] == "tracking" and int(kv["failsafe_count"]) == episodes + 1
    assert spin_until(g, lambda: (k - 1) * dt_ns in stamps())  # its answer may still be on its way

    # everything on the wire: finite, rotor thrusts within [0, 3] N
    rotors = [np.asarray(m.data) for m in g["rotors"]]
    assert len(rotors) > 40 and len(g["wrench"]) > 40
    lo, hi = np.asarray(system.u_lower), np.asarray(system.u_upper)
    for r in rotors:
        assert r.shape == (4,) and np.all(np.isfinite(r)) and np.all(r >= lo) and np.all(r <= hi), r
    for _, m in g["wrench"]:
        w = m.wrench
        assert np.all(np.isfinite([w.force.x, w.force.y, w.force.z, w.torque.x, w.torque.y, w.torque.z]))


def answer_in_lockstep(g, stamp_ns, position, orientation, angular, linear, guard_s=120.0):
    """Publish one odometry message and spin until the command answering it arrives (its stamp): the next is
    sent only then, so a loaded machine slows the test down but cannot make the tracker's queue overflow.
    guard_s only stops a hung test; nothing is asserted on how long an answer took. Returns the command."""
    from eqtrack_ros.ros import convert
    from eqtrack_ros.bags import messages

    n = len(g["wrench"])
    t_send = time.monotonic()
    g["pub_odom"].publish(convert.odometry_msg(stamp_ns, position, orientation, angular, linear))
    g.setdefault("sent", []).append(stamp_ns)
    end = time.monotonic() + guard_s
    while time.monotonic() < end:
        for _, m in g["wrench"][n:]:
            if messages.time_ns(m.header.stamp) == stamp_ns:
                g.setdefault("lockstep", []).append((t_send, time.monotonic()))
                return m
        rclpy_spin_once(g, 0.005)
    raise AssertionError(f"odometry {stamp_ns} unanswered after {guard_s} s (hang guard)")


def source_pauses(times, stale):
    """How many times this process, as the odometry source, may itself have let the tracker's odometry go
    stale: the tracker handled message k after we sent it and message k+1 before we saw its answer, so its
    gap is at most recv(k+1) - send(k); only such a bound >= stale can explain a failsafe (the rest are the
    tracker's). Counted from our own send/receive times: a loaded machine raises it, the verdict stays."""
    return sum(1 for (s0, _), (_, r1) in zip(times, times[1:]) if r1 - s0 >= stale)


def rclpy_spin_once(g, timeout):
    import rclpy

    rclpy.spin_once(g["node"], timeout_sec=timeout)


def test_replanning_mid_flight_answers_every_odometry(graph):
    """References of new lengths arriving during a flight (a re-planning planner): each is adopted off the
    control path, every odometry message is answered, no failsafe. Odometry goes in lockstep (the next one
    once the last is answered), so CPU contention cannot drop any (issue 16 §6); adopting used to compile
    the control step per length bucket (0.3-1.2 s) and, under load, the queue (depth 20) overflowed."""
    from eqtrack_ros.ros import convert
    from eqtrack_ros.bags import messages
    from eqtrack_ros.references.planned import planned_trajectory
    from eqtrack_ros.tracker.inputs import ReferenceTrajectory
    from eqtrack_ros.systems import make_system

    g = graph
    system = make_system("quadrotor")
    dt_ns = int(round(system.dt * 1e9))
    base_s = 500.0  # after every stamp of test_input_safety: in order, not a time reset
    # 151, 366, 2051 and 4501 points: none in a length seen before (the first flight's reference has 1001)
    plans = [planned_trajectory(system, seed=seed, duration=d) for seed, d in ((3, 3.0), (4, 7.3), (5, 41.0),
                                                                              (6, 90.0))]
    # serialised before the flight: building a 4501-point message here takes longer than the stale timeout
    from rclpy.serialization import serialize_message

    wire = [serialize_message(convert.reference_msg(ReferenceTrajectory(**{**plan.__dict__, "start": base_s})))
            for plan in plans]
    st, kv = wait_diag(g, lambda st, kv: True)
    episodes = int(kv["failsafe_count"])
    sent, k = [], 0
    g["lockstep"] = []
    for data in wire:
        g["pub_ref"].publish(data)
        g["references"] = g.get("references", 0) + 1
        for _ in range(30):  # keep flying meanwhile, one odometry message per answer
            stamp = int(base_s * 1e9) + k * dt_ns
            j = min(k, len(plans[0].times) - 1)
            answer_in_lockstep(g, stamp, plans[0].positions[j], plans[0].orientations[j], plans[0].angular[j],
                               plans[0].linear[j])
            sent.append(stamp)
            k += 1
    want = f"{len(plans[-1].times)} points"
    while True:  # until the last plan is adopted (counted in messages: lockstep odometry goes on meanwhile)
        st, kv = wait_diag(g, lambda st, kv: True, 0.05)
        if kv["reference"] == want:
            break
        assert k < 100_000, kv
        stamp = int(base_s * 1e9) + k * dt_ns
        answer_in_lockstep(g, stamp, plans[0].positions[-1], plans[0].orientations[-1], plans[0].angular[-1],
                           plans[0].linear[-1])
        sent.append(stamp)
        k += 1
    answered = {messages.time_ns(m.header.stamp) for _, m in g["wrench"]}
    unanswered = [s for s in sent if s not in answered]
    assert not unanswered, f"{len(unanswered)} of {len(sent)} odometry messages unanswered while re-planning"
    st, kv = wait_diag(g, lambda st, kv: kv["reference"] == want and int(kv["references_pending"]) == 0)
    assert kv["reference"] == want and kv["mode"] == "tracking" and kv["references_pending"] == "0"
    # no failsafe but those our own pauses could cause (none on an idle machine)
    assert int(kv["failsafe_count"]) - episodes <= source_pauses(g["lockstep"], STALE), g["lockstep"]
    assert kv["reference_adopt_ms.max"] and kv["reference_blocked_ms.max"]  # both reported


def test_sigterm_finalises_the_tracker_bag(graph):
    """The tracker's own bag (log_bag) is complete after SIGTERM: every command seen on the wire is in it."""
    from eqtrack_ros.ros import convert
    from eqtrack_ros.bags import messages
    from eqtrack_ros.bags.flight import read_flight

    from eqtrack_ros.references.planned import planned_trajectory
    from eqtrack_ros.systems import make_system

    g = graph
    traj = planned_trajectory(make_system("quadrotor"), seed=0, duration=2.0)
    base = 10**9 * 1000  # after any stamp of the other test
    for k in range(10):  # this test's own odometry, so it also runs alone
        g["pub_odom"].publish(convert.odometry_msg(base + k * 20_000_000, traj.positions[k], traj.orientations[k],
                                                   traj.angular[k], traj.linear[k]))
        g.setdefault("sent", []).append(base + k * 20_000_000)
        spin(g, 0.02)
    spin(g, 0.2)
    g["tracker"].send_signal(signal.SIGTERM)
    out, _ = g["tracker"].communicate(timeout=30)
    assert g["tracker"].returncode == 0, out
    spin(g, 0.2)
    flight = read_flight(g["bag"])
    on_wire = [messages.time_ns(m.header.stamp) for _, m in g["wrench"]]
    # everything that was on the wire, rejected inputs included (replay needs them)
    assert [o.stamp_ns for o in flight.odometry] == g["sent"]
    assert len(flight.references) == g.get("references", 0) and len(g["sent"]) >= 10
    assert base + 9 * 20_000_000 in set(flight.wrench_stamps_ns)
    # at most the messages of the last control period may be missing from the bag
    missing = [s for s in on_wire if s not in set(flight.wrench_stamps_ns)]
    assert len(missing) <= 2, missing
    assert len(flight.rotors) >= len(on_wire) - 2


def _sim_flight(tmp_path, params, setup, timeout=120.0):
    """Run a `sim` process with `params` (NAME:=VALUE) and a stats file; this process plays the other nodes:
    setup(node, spin_until, output) creates its publishers/subscriptions (and may publish and wait on the sim's
    output lines), then it spins until the sim exits. Returns (stats dict or None, sim output, exit code)."""
    import json
    import threading

    import rclpy

    env = ros_env()
    stats = tmp_path / "stats.json"
    args = [a for item in [*params, f"stats_file:={stats}"] for a in ("-p", item)]
    sim = subprocess.Popen([str(BIN / "sim"), "--ros-args", *args], env=env, stdout=subprocess.PIPE,
                           stderr=subprocess.STDOUT, text=True, stdin=subprocess.DEVNULL)
    output = []
    reader = threading.Thread(target=lambda: output.extend(iter(sim.stdout.readline, "")), daemon=True)
    reader.start()
    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(env["ROS_DOMAIN_ID"]))
    try:
        node = rclpy.create_node("sim_commander", context=ctx)
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        ex.add_node(node)

        def spin_until(pred, seconds):
            end = time.monotonic() + seconds
            while not pred() and sim.poll() is None and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.05)
            return pred()

        setup(node, spin_until, output)
        spin_until(lambda: False, timeout)
    finally:
        rclpy.shutdown(context=ctx)
        if sim.poll() is None:
            sim.send_signal(signal.SIGINT)
        sim.wait(30)
        reader.join(10)
    return (json.loads(stats.read_text()) if stats.exists() else None), "".join(output), sim.returncode


def _reliable(depth=50):
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    return QoSProfile(depth=depth, reliability=ReliabilityPolicy.RELIABLE)


def test_sim_ignores_non_finite_commands_and_times_out(tmp_path):
    """Lockstep sim: NaN answers are ignored (last good command held), the lockstep timeout steps on,
    the flight finishes with finite odometry."""
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry

    from eqtrack_ros.ros import convert
    from eqtrack_ros.bags import messages
    from eqtrack_ros.tracker.inputs import Command

    odoms = []

    def setup(node, spin_until, output):
        pub = node.create_publisher(WrenchStamped, "cmd_wrench", _reliable())

        def answer(msg):
            o = messages.odometry_from_msg(msg)
            odoms.append(o)
            k = len(odoms)
            force = np.full(3, np.nan) if k % 5 == 0 else np.array([0.5, 0.0, 0.0])
            pub.publish(convert.wrench_msg(Command(o.stamp, force, np.zeros(3), force, "test", o.stamp_ns)))

        node.create_subscription(Odometry, "odom", answer, _reliable())

    s, out, rc = _sim_flight(tmp_path, ["system:=particle", "wait_for_reference:=false", "duration:=1.0",
                                        # 2 s: only the NaN answers may time out, not a good answer that a loaded
                                        # machine delays (0.3 s counted such delays as timeouts: issue 16 §6)
                                        "lockstep_timeout:=2.0", "start_delay:=0.1",
                                        "initial_position:=[1.0,2.0,3.0]"], setup)
    assert rc == 0, out
    nan_answers = sum(1 for k in range(1, len(odoms) + 1) if k % 5 == 0)
    assert s["steps"] == 20 and len(odoms) == 20
    assert s["ignored_commands"] == nan_answers == s["lockstep_timeouts"] == 4
    assert s["ignored_by_kind"] == {"cmd_wrench.non_finite": 4}
    assert "non-finite command" in out and "holding the last command" in out
    for o in odoms:
        assert np.all(np.isfinite(o.position)) and np.all(np.isfinite(o.linear))
    # the held command (0.5 N on x) kept accelerating the 1 kg particle: v_x = 0.5 m/s^2 * t
    assert odoms[-1].linear[0] == pytest.approx(0.5 * 19 * 0.05, rel=1e-4)


def test_quadrotor_sim_rejects_and_counts_bad_commands(tmp_path):
    """Lockstep quadrotor sim: NaN rotor thrusts, a rotor array of the wrong size and a NaN cmd_wrench are each
    ignored, warned about (own text per kind) and counted; each such step ends by the lockstep timeout."""
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from std_msgs.msg import Float64MultiArray

    from eqtrack_ros.ros import convert
    from eqtrack_ros.bags import messages
    from eqtrack_ros.tracker.inputs import Command
    from eqtrack_ros.systems import make_system

    system = make_system("quadrotor")
    hover = np.full(4, system.hover_thrust)
    wrench = np.asarray(system.mixer, np.float64) @ hover  # (collective thrust, torque)
    force, torque = np.array([0.0, 0.0, wrench[0]]), wrench[1:]
    bad = {3: "nan_rotors", 5: "short_rotors", 7: "nan_wrench"}  # answer k (1-based) -> what is wrong
    odoms = []

    def setup(node, spin_until, output):
        pub_w = node.create_publisher(WrenchStamped, "cmd_wrench", _reliable())
        pub_r = node.create_publisher(Float64MultiArray, "cmd_rotor_thrusts", _reliable())

        def answer(msg):
            o = messages.odometry_from_msg(msg)
            odoms.append(o)
            kind = bad.get(len(odoms))
            u = {"nan_rotors": np.full(4, np.nan), "short_rotors": hover[:3]}.get(kind, hover)
            f = np.full(3, np.nan) if kind == "nan_wrench" else force
            pub_r.publish(convert.rotor_msg(u))  # as the tracker: thrusts, then the wrench with the stamp
            pub_w.publish(convert.wrench_msg(Command(o.stamp, hover, torque, f, "test", o.stamp_ns)))

        node.create_subscription(Odometry, "odom", answer, _reliable())

    s, out, rc = _sim_flight(tmp_path, ["system:=quadrotor", "wait_for_reference:=false", "duration:=0.2",
                                        "lockstep_timeout:=2.0", "start_delay:=0.1"], setup)
    assert rc == 0, out
    assert s["steps"] == 10 and len(odoms) == 10
    assert s["ignored_by_kind"] == {"cmd_rotor_thrusts.non_finite": 1, "cmd_rotor_thrusts.wrong_size": 1,
                                    "cmd_wrench.non_finite": 1}, (s, out)
    assert s["ignored_commands"] == 3 and s["lockstep_timeouts"] == 3
    assert "ignored a non-finite command on cmd_rotor_thrusts" in out
    assert "ignored a command with 3 values (expected 4) on cmd_rotor_thrusts" in out
    assert "ignored a non-finite command on cmd_wrench" in out
    for o in odoms:  # hover thrust held throughout: at rest, finite
        assert np.all(np.isfinite(o.position)) and np.all(np.abs(o.position) < 1e-3), o.position


def test_sim_ignores_a_bad_first_reference_pose(tmp_path):
    """A reference with a zero quaternion or a NaN position is ignored with a warning (the sim keeps waiting);
    the next good one (quaternion norm 1.03: accepted, normalised) is the initial pose."""
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from eqtrack_ros.ros import convert
    from eqtrack_ros.bags import messages
    from eqtrack_ros.references.planned import planned_trajectory
    from eqtrack_ros.tracker.inputs import Command, ReferenceTrajectory
    from eqtrack_ros.systems import make_system

    traj = planned_trajectory(make_system("particle"), seed=0, duration=2.0, start=0.0)

    def with_first(position=None, orientation=None):
        d = {k: (v.copy() if isinstance(v, np.ndarray) else v) for k, v in traj.__dict__.items()}
        if position is not None:
            d["positions"][0] = position
        if orientation is not None:
            d["orientations"][0] = orientation
        return convert.reference_msg(ReferenceTrajectory(**d))

    odoms = []
    found = lambda output, text: any(text in line for line in output)  # noqa: E731

    def setup(node, spin_until, output):
        latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE,
                             durability=DurabilityPolicy.TRANSIENT_LOCAL)
        pub_ref = node.create_publisher(MultiDOFJointTrajectory, "reference", latched)
        pub = node.create_publisher(WrenchStamped, "cmd_wrench", _reliable())

        def answer(msg):
            o = messages.odometry_from_msg(msg)
            odoms.append(o)
            pub.publish(convert.wrench_msg(Command(o.stamp, np.zeros(3), np.zeros(3), np.zeros(3), "test",
                                                   o.stamp_ns)))

        node.create_subscription(Odometry, "odom", answer, _reliable())
        pub_ref.publish(with_first(orientation=np.zeros(4)))
        assert spin_until(lambda: found(output, "first orientation has norm 0"), 120), "".join(output)
        pub_ref.publish(with_first(position=np.array([np.nan, 0.0, 0.0])))
        assert spin_until(lambda: found(output, "first point is not finite"), 30), "".join(output)
        assert not odoms and not found(output, "starting at"), "the sim started from a bad reference"
        pub_ref.publish(with_first(position=np.array([1.0, 2.0, 3.0]), orientation=np.array([0.0, 0.0, 0.0, 1.03])))

    s, out, rc = _sim_flight(tmp_path, ["system:=particle", "duration:=0.1", "lockstep_timeout:=0.5",
                                        "start_delay:=0.1"], setup)
    assert rc == 0, out
    assert s["steps"] == 2 and len(odoms) == 2, out
    np.testing.assert_allclose(odoms[0].position, [1.0, 2.0, 3.0], atol=1e-9)
    for o in odoms:
        assert np.all(np.isfinite(o.position)) and np.all(np.isfinite(o.linear))


def test_sim_latency_memory_bounded_and_stats_json_safe():
    """In-process SimNode (never spun): no latency sample -> null (strict JSON); latency samples beyond
    LATENCY_SAMPLES drop the oldest (a flight with duration 0 runs forever), `count` keeps the total."""
    import json

    import rclpy
    from rclpy.parameter import Parameter

    from eqtrack_sim.node import LATENCY_SAMPLES, SimNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(ros_env()["ROS_DOMAIN_ID"]))
    try:
        node = SimNode(context=ctx, parameter_overrides=[Parameter("system", Parameter.Type.STRING, "particle")])
        s = node.stats()
        assert s["latency_ms"] == {"p50": None, "p99": None, "max": None, "count": 0}
        json.dumps(s, allow_nan=False)
        n = LATENCY_SAMPLES + 5
        for k in range(n):
            node.published_at[k] = node._wall() - (1.0 if k < 5 else 0.001)  # the oldest 5: 1000 ms
            node._latency(k)
        s = node.stats()
        assert len(node.latency_ms) == LATENCY_SAMPLES and s["latency_ms"]["count"] == n
        assert s["latency_ms"]["max"] < 500.0  # the 1000 ms samples were the oldest: dropped
        json.dumps(s, allow_nan=False)
        node.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_best_effort_odom_is_in_the_tracker_bag(tmp_path):
    """odom_best_effort:=true with log_bag: the tracker's recorder subscribes odom best-effort too, so a
    best-effort odometry publisher reaches the bag (a reliable reader matches no best-effort writer)."""
    import rclpy
    from nav_msgs.msg import Odometry
    from rclpy.parameter import Parameter
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from eqtrack_ros.ros import convert
    from eqtrack_ros.bags.flight import read_flight
    from eqtrack_ros.ros.tracker import TrackerNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(ros_env()["ROS_DOMAIN_ID"]))
    bag = tmp_path / "bag"
    try:
        params = [Parameter("system", value="particle"), Parameter("controller", value="pd"),
                  Parameter("odom_best_effort", value=True), Parameter("log_bag", value=str(bag))]
        tracker = TrackerNode(context=ctx, parameter_overrides=params)
        source = rclpy.create_node("best_effort_odom", context=ctx)
        pub = source.create_publisher(Odometry, "odom", QoSProfile(depth=10, reliability=ReliabilityPolicy.BEST_EFFORT))
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        for n in (tracker, tracker.recorder, source):
            ex.add_node(n)
        end = time.monotonic() + 30
        while pub.get_subscription_count() < 2 and time.monotonic() < end:  # the tracker and its recorder
            ex.spin_once(timeout_sec=0.05)
        assert pub.get_subscription_count() == 2, "the recorder's odom subscription does not match best effort"
        sent = [k * 50_000_000 for k in range(1, 11)]
        for ns in sent:
            pub.publish(convert.odometry_msg(ns, [0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0], np.zeros(3), np.zeros(3)))
            end = time.monotonic() + 0.05
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.005)
        end = time.monotonic() + 2.0
        while tracker.core.counters.accepted < len(sent) and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        for _ in range(20):
            ex.spin_once(timeout_sec=0.01)
        tracker.recorder.close()
        recorded = [o.stamp_ns for o in read_flight(bag).odometry]
        assert tracker.core.counters.accepted > 0
        assert recorded and set(recorded) <= set(sent) and len(recorded) >= len(sent) - 2, recorded
        tracker.recorder.destroy_node()
        tracker.destroy_node()
        source.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_recorder_start_after_waits_for_the_reference(tmp_path):
    """Recorder(start_after="reference") (closed_loop's recorder): odom is not subscribed, so a publisher that
    waits for subscribers cannot start, until the latched reference is in the bag; then it is the bag's first
    message. An unknown start_after topic is refused."""
    import rclpy
    from nav_msgs.msg import Odometry
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from eqtrack_ros.ros import convert
    from eqtrack_ros.bags.reader import read_raw
    from eqtrack_ros.interface import default_topics
    from eqtrack_ros.ros.recorder import Recorder
    from eqtrack_ros.interface import TOPICS
    from eqtrack_ros.ros.process import qos_profile

    LATCHED = qos_profile(TOPICS["reference"].qos)

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(ros_env()["ROS_DOMAIN_ID"]))
    bag = tmp_path / "bag"
    try:
        with pytest.raises(ValueError, match="not recorded"):
            Recorder(tmp_path / "other", default_topics("particle"), start_after="nope", context=ctx)
        assert not (tmp_path / "other").exists()
        rec = Recorder(bag, default_topics("particle"), start_after="reference", context=ctx)
        source = rclpy.create_node("source", context=ctx)
        odom = source.create_publisher(Odometry, "odom", 10)
        ex = rclpy.executors.SingleThreadedExecutor(context=ctx)
        for n in (rec, source):
            ex.add_node(n)
        end = time.monotonic() + 2.0
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert odom.get_subscription_count() == 0 and not rec.started
        msg = MultiDOFJointTrajectory()
        msg.header.frame_id = "world"
        ref = source.create_publisher(MultiDOFJointTrajectory, "reference", LATCHED)
        ref.publish(msg)
        end = time.monotonic() + 30
        while odom.get_subscription_count() < 1 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        assert rec.started and odom.get_subscription_count() == 1
        for k in range(1, 4):
            odom.publish(convert.odometry_msg(k * 10_000_000, [0.0, 0.0, 1.0], [0.0, 0.0, 0.0, 1.0],
                                              np.zeros(3), np.zeros(3)))
        # the publisher's match can precede the recorder's; a reliable writer then resends, on its heartbeat
        end = time.monotonic() + 30
        while rec.writer.counts.get("/odom", 0) < 3 and time.monotonic() < end:
            ex.spin_once(timeout_sec=0.01)
        for _ in range(20):  # nothing more arrives
            ex.spin_once(timeout_sec=0.01)
        rec.close()
        topics = [t for t, *_ in read_raw(bag)]
        assert topics == ["/reference", "/odom", "/odom", "/odom"], topics
        rec.destroy_node()
        source.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)


def test_watchdog_adopts_without_odometry_and_fails_safe():
    """The tracker node's timers, in-process (its callbacks called directly, no DDS): a reference is adopted
    with no odometry at all (the worker wakes the control thread through a guard condition; nothing polls);
    the staleness watchdog (which wakes about once per stale_timeout) never fails safe while odometry flows, does
    once odometry stops (never before stale_timeout), then publishes the failsafe at the control rate, and fresh
    odometry re-arms it at the timeout. Every wait is counted in callbacks (wall clock only as a hang guard)."""
    import rclpy
    from rclpy.parameter import Parameter
    from rclpy.serialization import serialize_message

    from eqtrack_ros.references.planned import planned_trajectory
    from eqtrack_ros.ros import convert
    from eqtrack_ros.ros.executor import LeanExecutor
    from eqtrack_ros.ros.tracker import TrackerNode

    ctx = rclpy.Context()
    rclpy.init(context=ctx, domain_id=int(ros_env()["ROS_DOMAIN_ID"]))
    stale, gap = 0.3, 0.05
    try:
        params = [Parameter("system", value="quadrotor"), Parameter("controller", value="geometric"),
                  Parameter("stale_timeout", value=stale)]
        tracker = TrackerNode(context=ctx, parameter_overrides=params)
        ex = LeanExecutor(context=ctx)
        ex.add_node(tracker)

        def spin_until(pred, guard_s=60.0):
            end = time.monotonic() + guard_s
            while not pred() and time.monotonic() < end:
                ex.spin_once(timeout_sec=0.01)
            return pred()

        traj = planned_trajectory(tracker.system, seed=0, duration=5.0, start=0.0)
        tracker.adopter.submit(serialize_message(convert.reference_msg(traj)))
        assert spin_until(lambda: tracker.core.reference is not None), "reference not adopted without odometry"
        assert tracker.core.counters.failsafe_commands == 0 and tracker._watchdog.is_canceled() and tracker._watching

        def odom(k):
            i = min(k, len(traj.times) - 1)
            return serialize_message(convert.odometry_msg(int(round(k * gap * 1e9)), traj.positions[i],
                                                          traj.orientations[i], traj.angular[i], traj.linear[i]))

        late = 0  # gaps a loaded machine stretched past the stale timeout (0 on any machine that keeps up)
        for k in range(12):  # odometry every >= 50 ms, well inside the stale timeout
            last = time.monotonic()  # before the callback: the core's last good odometry time is later
            tracker.on_odom(odom(k))
            end = time.monotonic() + gap
            while time.monotonic() < end:
                ex.spin_once(timeout_sec=0.005)
            if time.monotonic() - last < stale:
                assert not tracker._watching, "the watchdog found odometry stale while it was flowing"
            else:
                late += 1
        assert tracker.core.counters.commands == 12
        if not late:
            assert tracker.core.mode == "tracking" and tracker.core.counters.failsafe_commands == 0
        n0 = tracker.core.counters.failsafe_commands
        assert spin_until(lambda: tracker.core.counters.failsafe_commands >= n0 + 1)
        assert time.monotonic() - last >= stale  # never early (counted from before the last odometry's callback)
        assert tracker.core.mode == "failsafe" and tracker._watching
        assert tracker._watchdog.timer_period_ns == int(round(tracker.system.dt * 1e9))
        n = tracker.core.counters.failsafe_commands
        assert spin_until(lambda: tracker.core.counters.failsafe_commands >= n + 5)  # at the control rate
        tracker.on_odom(odom(12))
        assert tracker.core.mode == "tracking" and not tracker._watching
        assert tracker._watchdog.timer_period_ns == int(round(stale * 1e9))
        tracker.destroy_node()
    finally:
        rclpy.shutdown(context=ctx)
