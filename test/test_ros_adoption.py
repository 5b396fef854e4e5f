"""Reference adoption off the control path, over DDS (issue 16 §1): a 1e6-s span and a 100 000-point
reference sent mid-flight leave every odometry message answered, and the commands computed while one is
being adopted are the old plan's; an absurd span is rejected and the tracker flies on.

The old plan holds the quadrotor at p0 (odometry at p0, at rest: the command is hover thrust exactly), the
new plans lie 5 m above it (the command climbs): each command says which plan computed it.

Deterministic under CPU contention: odometry goes in lockstep (the next once the last is answered) and
everything is counted, never timed. How many answers fall inside the worker's real parse depends on who gets
the CPU (on a loaded machine the test process can sleep through all of it), so the tracker runs with a test
hook (fixtures/adoption_hold/sitecustomize.py) that holds the worker, after its real parse and check of the
100 000 points, until the test has had odometry answered on the old plan: adoption off the control path is
shown on a window the test controls (adoption on the control thread would leave that odometry unanswered).
"""

import os
import signal
import subprocess
import time

import numpy as np
import pytest
from ros_testing import BIN, REPO, ros_env, use_domain

pytestmark = pytest.mark.slow

P0 = np.array([0.0, 0.0, 1.0])
Q0 = np.array([0.0, 0.0, 0.0, 1.0])
BASE_NS = 10**9 * 100
STALE = 0.5  # s


def source_pauses(times, stale):
    """As test_ros_safety.source_pauses: lockstep intervals recv(k+1) - send(k) >= stale (only those can let
    the tracker's odometry go stale through this process's fault)."""
    return sum(1 for (s0, _), (_, r1) in zip(times, times[1:]) if r1 - s0 >= stale)


@pytest.fixture(scope="module")
def graph(tmp_path_factory):
    import rclpy
    from diagnostic_msgs.msg import DiagnosticArray
    from geometry_msgs.msg import WrenchStamped
    from nav_msgs.msg import Odometry
    from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
    from std_msgs.msg import Float64MultiArray
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    hold = tmp_path_factory.mktemp("adoption_hold")
    hook = str(REPO / "test" / "fixtures" / "adoption_hold")
    env = ros_env(EQTRACK_TEST_HOLD_DIR=str(hold), EQTRACK_TEST_HOLD_BYTES="1000000",
                  PYTHONPATH=os.pathsep.join(filter(None, [hook, os.environ.get("PYTHONPATH")])))
    use_domain(env)
    # limits raised above the 1e6-s / 100 000-point plans, so that they are really adopted (in the worker)
    tracker = subprocess.Popen(
        [str(BIN / "tracker"), "--ros-args", "-p", "system:=quadrotor", "-p", "controller:=geometric",
         "-p", f"stale_timeout:={STALE}", "-p", "diagnostics_period:=0.05", "-p", "max_reference_span:=2000000.0",
         "-p", "max_reference_points:=200000"],
        env=env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True, stdin=subprocess.DEVNULL)
    rclpy.init()
    node = rclpy.create_node("adoption_test")
    reliable = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    latched = QoSProfile(depth=1, reliability=ReliabilityPolicy.RELIABLE, durability=DurabilityPolicy.TRANSIENT_LOCAL)
    g = {"node": node, "wrench": [], "rotors": {}, "diag": [], "tracker": tracker, "hold": hold}
    g["pub_odom"] = node.create_publisher(Odometry, "odom", reliable)
    g["pub_ref"] = node.create_publisher(MultiDOFJointTrajectory, "reference", latched)
    node.create_subscription(WrenchStamped, "cmd_wrench", lambda m: g["wrench"].append(m), reliable)
    node.create_subscription(Float64MultiArray, "cmd_rotor_thrusts", lambda m: g.setdefault("rotor_list", []).append(m),
                             reliable)
    node.create_subscription(DiagnosticArray, "diagnostics", lambda m: g["diag"].append(m), reliable)
    deadline = time.monotonic() + 300
    while node.count_subscribers("odom") == 0 or node.count_publishers("cmd_wrench") == 0 or not g["diag"]:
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


def diag(g):
    return {kv.key: kv.value for kv in g["diag"][-1].status[0].values}


def fresh_diag(g):
    """The next diagnostics message (published every 0.05 s of the tracker's clock)."""
    import rclpy

    n = len(g["diag"])
    while len(g["diag"]) == n:
        assert g["tracker"].poll() is None, g["tracker"].stdout.read()
        rclpy.spin_once(g["node"], timeout_sec=0.05)
    return diag(g)


def step(g, k, guard_s=120.0):
    """Odometry k (at p0, at rest), then spin until its command; returns the total rotor thrust [N]."""
    import rclpy
    from eqtrack_ros.bags import messages
    from eqtrack_ros.ros import convert

    stamp = BASE_NS + k * 20_000_000
    n = len(g["wrench"])
    t_send = time.monotonic()
    g["pub_odom"].publish(convert.odometry_msg(stamp, P0, Q0, np.zeros(3), np.zeros(3)))
    end = time.monotonic() + guard_s  # a hang guard only: nothing is asserted on the time an answer takes
    while time.monotonic() < end:
        for m in g["wrench"][n:]:
            if messages.time_ns(m.header.stamp) == stamp:
                g.setdefault("lockstep", []).append((t_send, time.monotonic()))
                return m.wrench.force.z
        rclpy.spin_once(g["node"], timeout_sec=0.005)
    raise AssertionError(f"odometry {k} unanswered (hang guard {guard_s} s)")


def plan(n, span, lift):
    from eqtrack_ros.tracker.inputs import ReferenceTrajectory

    times = np.linspace(0.0, span, n)
    pos = np.tile(P0 + [0.0, 0.0, lift], (n, 1))
    z = np.zeros((n, 3))
    return ReferenceTrajectory(BASE_NS * 1e-9, times, pos, np.tile(Q0, (n, 1)), z, z, z, z, "world")


def serialised(traj):
    """The reference message as CDR bytes, made before the flight: building and serialising 100 000 points
    takes this process seconds, during which it would send no odometry (a real failsafe, not the tracker's)."""
    from rclpy.serialization import serialize_message

    from eqtrack_ros.ros import convert

    return serialize_message(convert.reference_msg(traj)), len(traj.times)


def fly_through_adoption(g, k, msg, is_new, held=0):
    """Publish a serialised reference mid-flight; lockstep odometry until the tracker has adopted it. Returns
    (k, answers on the old plan after the worker had the reference, answers on the new one before adoption
    was reported). held > 0: a message the hook holds (>= 1 MB); `held` more odometry are answered once the worker
    has prepared it and waits, then it is released."""
    data, n_points = msg
    adopted_before = fresh_diag(g)["reference"]
    g["pub_ref"].publish(data)  # raw bytes: no seconds of serialisation here
    while int(fresh_diag(g)["references_pending"]) == 0 and diag(g)["reference"] == adopted_before:
        k += 1
        step(g, k)  # the reference is in flight (serialised, sent): keep flying
    old_during = new_early = 0
    want = f"{n_points} points"
    if held:
        prepared, n_held = g["hold"] / "prepared", 0
        while n_held < held:  # the worker's real parse and check, then the hold
            n_held += prepared.exists()
            k += 1
            assert not is_new(step(g, k)), f"odometry {k}: the new plan before the worker released it"
            old_during += 1
            assert diag(g)["reference"] != want, "adopted while held: is the hook loaded?"
            assert k < 10**6
        (g["hold"] / "release").touch()
    while True:
        k += 1
        if is_new(step(g, k)):
            new_early += 1  # computed on the new plan: adopted since the last diagnostics message
        else:
            assert new_early == 0, f"odometry {k}: the old plan again after the new one had answered"
            old_during += 1
        d = fresh_diag(g)
        if d["reference"] == want and d["references_pending"] == "0":
            break
        assert k < 10**6
    assert is_new(step(g, k + 1))
    return k + 1, old_during, new_early


def test_long_and_large_references_adopted_mid_flight(graph):
    from eqtrack_ros.systems import make_system

    g = graph
    system = make_system("quadrotor")
    hover_force = 4 * system.hover_thrust
    long_span, many_points = serialised(plan(1001, 1e6, 5.0)), serialised(plan(100_000, 1000.0, 0.0))
    absurd = serialised(plan(2, 2147483647.0, 5.0))
    g["pub_ref"].publish(serialised(plan(200, 4.0, 0.0))[0])
    k = 0
    while fresh_diag(g)["reference"] != "200 points":
        k += 1
        step(g, k)
    for _ in range(5):
        k += 1
        assert abs(step(g, k) - hover_force) < 1e-3  # the old plan: hold p0 (hover)
    episodes = int(diag(g)["failsafe_count"])
    g["lockstep"] = []

    def climbs(force):
        return force > hover_force + 0.5

    # a 1e6-s span (1001 points): used to block the control thread 15 s; feasibility is now capped work
    k, old1, _ = fly_through_adoption(g, k, long_span, climbs)
    # 100 000 points back at p0: rclpy's deserialisation alone used to block it 14 s
    k, old2, _ = fly_through_adoption(g, k, many_points, lambda f: not climbs(f), held=3)
    d = fresh_diag(g)
    # answered on the old plan while the 100 000 points were parsed and checked in the worker (0.25-0.4 s of its
    # time idle; how many answers fall in it is the scheduler's choice) and then while the hook held it: at least
    # the 3 held ones. The 1001-point plan is adopted in a few ms, often within the diagnostics period in which it
    # arrives, so no count is asserted for it (old1 = 0 and 1 both occur): only that the switch is clean, old plan
    # then new, checked in fly_through_adoption.
    assert old2 >= 3, (old1, old2)
    # no failsafe but those this process's own pauses as the odometry source could cause (test_ros_safety)
    assert int(d["failsafe_count"]) - episodes <= source_pauses(g["lockstep"], STALE) and d["mode"] == "tracking"
    assert int(d["commands"]) == int(d["accepted"]) >= k  # every odometry answered (each by its own stamp)
    assert int(d["rejected.reference_too_large"]) == 0

    # an absurd span: rejected (its reason in the diagnostics), the 100 000-point plan flies on
    g["pub_ref"].publish(absurd[0])
    while int(fresh_diag(g)["rejected.reference_too_large"]) == 0:
        k += 1
        step(g, k)
    d = diag(g)
    assert "max_reference_span" in d["last_reference_error"] and d["reference"] == "100000 points"
    k += 1
    assert abs(step(g, k) - hover_force) < 1e-3
    assert g["tracker"].poll() is None
