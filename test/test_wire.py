"""tracker/wire.py: the CDR readers of `reference` and `odom` messages equal rclpy's own deserialisation, bit for bit;
ros/convert.py's command serializers give the messages rclpy's serializer gives."""

import numpy as np
import pytest

pytest.importorskip("rclpy")


def _random_msg(rng, n_points, common=True):
    from geometry_msgs.msg import Quaternion, Transform, Twist, Vector3
    from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

    def v3():
        return Vector3(x=float(rng.normal()), y=float(rng.normal()), z=float(rng.normal()))

    def twist():
        return Twist(linear=v3(), angular=v3())

    def transform():
        q = rng.normal(size=4)
        return Transform(translation=v3(), rotation=Quaternion(x=q[0], y=q[1], z=q[2], w=q[3]))

    msg = MultiDOFJointTrajectory()
    msg.header.stamp.sec = int(rng.integers(-2**31, 2**31))
    msg.header.stamp.nanosec = int(rng.integers(0, 10**9))
    msg.header.frame_id = "w" * int(rng.integers(0, 9))  # every string length mod 4 and mod 8
    msg.joint_names = ["j" * int(rng.integers(0, 7)) for _ in range(int(rng.integers(0, 4)))]
    for _ in range(n_points):
        pt = MultiDOFJointTrajectoryPoint()
        if common:
            counts = (1, 1, 1)
        else:
            counts = tuple(int(c) for c in rng.integers(0, 3, size=3))
        pt.transforms = [transform() for _ in range(counts[0])]
        pt.velocities = [twist() for _ in range(counts[1])]
        pt.accelerations = [twist() for _ in range(counts[2])]
        pt.time_from_start.sec = int(rng.integers(-2**31, 2**31))
        pt.time_from_start.nanosec = int(rng.integers(0, 10**9))
        msg.points.append(pt)
    return msg


def _assert_same(a, b):
    assert a.frame_id == b.frame_id and (a.start == b.start)
    for name in ("times", "positions", "orientations", "angular", "linear", "angular_acc", "linear_acc"):
        x, y = getattr(a, name), getattr(b, name)
        assert x.dtype == y.dtype and x.shape == y.shape, name
        np.testing.assert_array_equal(x, y, err_msg=name)  # NaN == NaN here (no transform)


@pytest.mark.parametrize("common", [True, False])
def test_parse_reference_equals_rclpy(common):
    from rclpy.serialization import deserialize_message, serialize_message
    from trajectory_msgs.msg import MultiDOFJointTrajectory

    from eqtrack_ros.bags.messages import reference_from_msg
    from eqtrack_ros.tracker.wire import parse_reference

    rng = np.random.default_rng(0 if common else 1)
    fast_hits = 0
    for trial in range(60):
        n = int(rng.choice([0, 1, 2, 3, 17, 200]))
        msg = _random_msg(rng, n, common=common or trial % 5 == 0)
        data = serialize_message(msg)
        want = reference_from_msg(deserialize_message(data, MultiDOFJointTrajectory))
        _assert_same(parse_reference(data), want)
        _assert_same(parse_reference(data, fast=False), want)
        fast_hits += common and n > 1
    assert not common or fast_hits > 10


def test_parse_reference_bounds_and_errors():
    from rclpy.serialization import serialize_message

    from eqtrack_ros.tracker.wire import TooManyPoints, WireError, parse_reference

    data = serialize_message(_random_msg(np.random.default_rng(2), 30))
    with pytest.raises(TooManyPoints) as info:
        parse_reference(data, max_points=29)
    assert info.value.n_points == 30
    assert len(parse_reference(data, max_points=30).times) == 30
    for bad in (data[:-9], data[:3], b"\x01\x00\x00\x00" + data[4:], data[:40]):
        with pytest.raises(WireError):
            parse_reference(bad)
    # a count claiming 2**32 - 1 points is refused without allocating for them
    import struct
    from trajectory_msgs.msg import MultiDOFJointTrajectory
    empty = serialize_message(MultiDOFJointTrajectory())
    huge = empty[:-4] + struct.pack("<I", 2**32 - 1)
    with pytest.raises(WireError):
        parse_reference(huge)


def _random_odometry(rng):
    from nav_msgs.msg import Odometry

    msg = Odometry()
    msg.header.stamp.sec = int(rng.integers(-2**31, 2**31))
    msg.header.stamp.nanosec = int(rng.integers(0, 10**9))
    msg.header.frame_id = "w" * int(rng.integers(0, 9))  # every string length mod 4 and mod 8
    msg.child_frame_id = "b" * int(rng.integers(0, 9))
    v = rng.normal(size=13) * 10.0 ** rng.integers(-3, 4, size=13)
    if rng.random() < 0.2:  # non-finite values pass through as they are (the core rejects them)
        v[int(rng.integers(0, 13))] = rng.choice([np.nan, np.inf, -np.inf])
    p, t = msg.pose.pose, msg.twist.twist
    p.position.x, p.position.y, p.position.z = (float(a) for a in v[0:3])
    p.orientation.x, p.orientation.y, p.orientation.z, p.orientation.w = (float(a) for a in v[3:7])
    t.linear.x, t.linear.y, t.linear.z = (float(a) for a in v[7:10])
    t.angular.x, t.angular.y, t.angular.z = (float(a) for a in v[10:13])
    msg.pose.covariance = rng.normal(size=36).tolist()
    msg.twist.covariance = rng.normal(size=36).tolist()
    return msg


def test_parse_odometry_equals_rclpy():
    from rclpy.serialization import deserialize_message, serialize_message
    from nav_msgs.msg import Odometry

    from eqtrack_ros.bags.messages import odometry_from_msg
    from eqtrack_ros.tracker.wire import WireError, parse_odometry

    rng = np.random.default_rng(3)
    for _ in range(200):
        data = serialize_message(_random_odometry(rng))
        want, got = odometry_from_msg(deserialize_message(data, Odometry)), parse_odometry(data)
        for name in ("stamp", "stamp_ns", "frame_id", "child_frame_id"):
            assert getattr(got, name) == getattr(want, name), name
        for name in ("position", "orientation", "angular", "linear"):
            x, y = getattr(got, name), getattr(want, name)
            assert x.dtype == y.dtype and x.shape == y.shape, name
            np.testing.assert_array_equal(x, y, err_msg=name)
    for bad in (data[:-1], data[:3], b"\x01\x00\x00\x00" + data[4:], data[:30]):
        with pytest.raises(WireError):
            parse_odometry(bad)


def _assert_same_message(ours: bytes, theirs: bytes, msg_type):
    """The same length and the same message; rclpy's padding bytes are not initialised, so not compared."""
    from rclpy.serialization import deserialize_message

    assert len(ours) == len(theirs)
    assert deserialize_message(ours, msg_type) == deserialize_message(theirs, msg_type)
    assert np.count_nonzero(np.frombuffer(ours, np.uint8) != np.frombuffer(theirs, np.uint8)) <= 7  # padding only


def test_command_serializers_equal_rclpy():
    from geometry_msgs.msg import WrenchStamped
    from rclpy.serialization import serialize_message
    from std_msgs.msg import Float64MultiArray

    from eqtrack_ros.ros import convert
    from eqtrack_ros.tracker.inputs import Command

    rng = np.random.default_rng(4)
    for frame in ("", "b", "base_link", "uav1/base_link_x"):
        wrench = convert.WrenchStampedCDR(frame)
        for _ in range(20):
            ns = int(rng.integers(0, 2**31 * 10**9)) if rng.random() < 0.9 else None
            cmd = Command(stamp=float(rng.uniform(0, 1e5)), u=rng.normal(size=4), torque=rng.normal(size=3),
                          force=rng.normal(size=3) * 1e3, mode="tracking", stamp_ns=ns)
            _assert_same_message(wrench.serialize(cmd), serialize_message(convert.wrench_msg(cmd, frame)), WrenchStamped)
    for n, label in ((4, "rotor"), (6, "thruster"), (1, "")):
        rotors = convert.RotorCDR(n, label)
        for _ in range(20):
            u = rng.normal(size=n) * 10.0
            _assert_same_message(rotors.serialize(u), serialize_message(convert.rotor_msg(u, label)), Float64MultiArray)
