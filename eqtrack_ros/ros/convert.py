"""ROS messages <-> the runtime's plain arrays (pure: no node, no graph; testable on its own).

Conventions (the topic contract, README "ROS runtime"): odometry pose in the world frame, twist in the body frame;
reference points carry pose, body twist and body twist-rate (MultiDOFJointTrajectoryPoint.velocities /
.accelerations, one transform per point), `time_from_start`, and header.stamp = start time; commands
carry the stamp of the odometry they answer. Times are float seconds; stamps also kept as exact ns.
"""

from __future__ import annotations

import numpy as np
from builtin_interfaces.msg import Duration, Time
from geometry_msgs.msg import Quaternion, Transform, Twist, Vector3, WrenchStamped
from nav_msgs.msg import Odometry as OdometryMsg
from rclpy.serialization import serialize_message
from rosgraph_msgs.msg import Clock
from std_msgs.msg import Float64MultiArray, MultiArrayDimension
from trajectory_msgs.msg import MultiDOFJointTrajectory, MultiDOFJointTrajectoryPoint

from ..tracker.inputs import Command, ReferenceTrajectory

ROTOR_LABEL = "rotor"


def to_time(ns: int) -> Time:
    return Time(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def to_duration(seconds: float) -> Duration:
    ns = int(round(seconds * 1e9))
    return Duration(sec=int(ns // 1_000_000_000), nanosec=int(ns % 1_000_000_000))


def _vector3(a) -> Vector3:
    return Vector3(x=float(a[0]), y=float(a[1]), z=float(a[2]))


def odometry_msg(stamp_ns: int, position, orientation, angular, linear,
                 frame_id: str = "world", child_frame_id: str = "base_link") -> OdometryMsg:
    msg = OdometryMsg()
    msg.header.stamp = to_time(stamp_ns)
    msg.header.frame_id = frame_id
    msg.child_frame_id = child_frame_id
    pose = msg.pose.pose
    pose.position.x, pose.position.y, pose.position.z = (float(a) for a in position)
    pose.orientation = Quaternion(x=float(orientation[0]), y=float(orientation[1]),
                                  z=float(orientation[2]), w=float(orientation[3]))
    msg.twist.twist.angular = _vector3(angular)
    msg.twist.twist.linear = _vector3(linear)
    return msg


def reference_msg(traj: ReferenceTrajectory, joint_name: str = "base_link") -> MultiDOFJointTrajectory:
    msg = MultiDOFJointTrajectory()
    msg.header.stamp = to_time(int(round(traj.start * 1e9)))
    msg.header.frame_id = traj.frame_id
    msg.joint_names = [joint_name]
    for i in range(len(traj.times)):
        pt = MultiDOFJointTrajectoryPoint()
        pt.transforms = [Transform(translation=_vector3(traj.positions[i]),
                                   rotation=Quaternion(x=float(traj.orientations[i][0]),
                                                       y=float(traj.orientations[i][1]),
                                                       z=float(traj.orientations[i][2]),
                                                       w=float(traj.orientations[i][3])))]
        pt.velocities = [Twist(linear=_vector3(traj.linear[i]), angular=_vector3(traj.angular[i]))]
        pt.accelerations = [Twist(linear=_vector3(traj.linear_acc[i]), angular=_vector3(traj.angular_acc[i]))]
        pt.time_from_start = to_duration(float(traj.times[i]))
        msg.points.append(pt)
    return msg


# --- commands ---------------------------------------------------------------------------------------


def wrench_msg(cmd: Command, frame_id: str = "base_link") -> WrenchStamped:
    msg = WrenchStamped()
    msg.header.stamp = to_time(cmd.stamp_ns if cmd.stamp_ns is not None else int(round(cmd.stamp * 1e9)))
    msg.header.frame_id = frame_id
    msg.wrench.force = _vector3(cmd.force)
    msg.wrench.torque = _vector3(cmd.torque)
    return msg


def rotor_msg(u, label: str = ROTOR_LABEL) -> Float64MultiArray:
    """Actuator commands (rotor thrusts [N]), layout label `label` (the system's actuator_label, `rotor`).
    Float64MultiArray has no header: the stamp it answers is on the `cmd_wrench` published with it."""
    msg = Float64MultiArray()
    msg.layout.dim = [MultiArrayDimension(label=label, size=len(u), stride=len(u))]
    msg.data = [float(a) for a in u]
    return msg


def clock_msg(ns: int) -> Clock:
    return Clock(clock=to_time(ns))


PATH_MAX_POSES = 1000  # planned_path: at most this many poses (a visualiser's line)
_CDR_HEADER = b"\x00\x01\x00\x00"  # XCDR1, little endian; alignment counts from the byte after it


def _cdr_string(text: str, offset: int) -> tuple[bytes, int]:
    """A CDR string at payload offset `offset` (4-aligned): length (with NUL), bytes, NUL."""
    raw = text.encode() + b"\x00"
    return np.uint32(len(raw)).tobytes() + raw, offset + 4 + len(raw)


def _pad(offset: int, align: int) -> int:
    return (-offset) % align


def _pose_stamped_layout(frame_id: str, offset: int) -> tuple[int, int]:
    """(bytes from `offset` up to the first double, total size) of one PoseStamped starting at `offset` (4-aligned)."""
    head = 8 + 4 + len(frame_id.encode()) + 1  # stamp, string length, chars + NUL
    lead = head + _pad(offset + head, 8)
    return lead, lead + 56


def path_cdr(traj: ReferenceTrajectory, frame_id: str = "world") -> bytes:
    """nav_msgs/Path of the planned poses (decimated to PATH_MAX_POSES, last point kept), each stamped with its own
    time (start + time_from_start), serialized as CDR with numpy: building 1000 rclpy PoseStamped messages took
    20-150 ms on the control thread, this takes well under a millisecond (test_ros_params checks it against rclpy's
    serializer)."""
    n = len(traj.times)
    idx = np.unique(np.linspace(0, n - 1, min(n, PATH_MAX_POSES)).round().astype(int)) if n else np.zeros(0, int)
    start_ns = int(round(traj.start * 1e9))
    stamps = start_ns + np.round(np.asarray(traj.times, np.float64)[idx] * 1e9).astype(np.int64)
    frame, off = _cdr_string(frame_id, 8)
    sec, nanosec = divmod(start_ns, 1_000_000_000)
    out = bytearray(np.int32(sec).astype("<i4").tobytes() + np.uint32(nanosec).astype("<u4").tobytes())
    out += frame
    out += b"\x00" * _pad(off, 4)
    off += _pad(off, 4)
    out += np.uint32(len(idx)).tobytes()
    off += 4
    if len(idx):
        first_lead, first_size = _pose_stamped_layout(frame_id, off)
        lead, size = _pose_stamped_layout(frame_id, off + first_size)  # every later pose starts 8-aligned
        body = np.zeros((len(idx), size), np.uint8)
        fid, _ = _cdr_string(frame_id, 0)
        body[:, 8:8 + len(fid)] = np.frombuffer(fid, np.uint8)
        body[:, 0:4] = (stamps // 1_000_000_000).astype("<i4").view(np.uint8).reshape(-1, 4)
        body[:, 4:8] = (stamps % 1_000_000_000).astype("<u4").view(np.uint8).reshape(-1, 4)
        values = np.concatenate([np.asarray(traj.positions, np.float64)[idx],
                                 np.asarray(traj.orientations, np.float64)[idx]], axis=1)
        body[:, lead:lead + 56] = values.astype("<f8").view(np.uint8).reshape(-1, 56)
        first = np.zeros(first_size, np.uint8)
        first[:8 + len(fid)] = body[0, :8 + len(fid)]
        first[first_lead:] = body[0, lead:]
        out += first.tobytes() + body[1:].tobytes()
    return _CDR_HEADER + bytes(out)


class PoseStampedCDR:
    """geometry_msgs/PoseStamped serialized into one reused buffer: a few microseconds per control step."""

    def __init__(self, frame_id: str = "world"):
        fid, _ = _cdr_string(frame_id, 8)
        lead, size = _pose_stamped_layout(frame_id, 0)
        self._buf = np.zeros(4 + size, np.uint8)
        self._buf[:4] = np.frombuffer(_CDR_HEADER, np.uint8)
        self._buf[12:12 + len(fid)] = np.frombuffer(fid, np.uint8)
        self._stamp = self._buf[4:12].view("<u4")
        self._values = self._buf[4 + lead:4 + lead + 56].view("<f8")

    def serialize(self, stamp_ns: int, position, orientation) -> bytes:
        self._stamp[0], self._stamp[1] = divmod(int(stamp_ns), 1_000_000_000)
        self._values[:3] = position
        self._values[3:] = orientation
        return self._buf.tobytes()


class _Template:
    """A message serialized once by rclpy with marker values in its float64 fields; each call writes the stamp and
    the values into a copy at the markers' offsets (a few microseconds, against 0.04-0.08 ms to build and serialize
    an rclpy message per command; test_wire.py checks the bytes against rclpy's serializer)."""

    def __init__(self, msg, n_values: int, stamped: bool):
        raw = serialize_message(msg)
        assert raw[:2] == b"\x00\x01", "little-endian CDR expected"
        self._buf = np.frombuffer(raw, np.uint8).copy()
        marker = _markers(n_values).astype("<f8").tobytes()
        at = raw.find(marker)
        assert at >= 0 and at % 4 == 0 and raw.find(marker, at + 1) < 0, "marker values not found once"
        self._values = self._buf[at:at + 8 * n_values].view("<f8")
        # std_msgs/Header first: stamp (int32 sec, uint32 nanosec) at payload offset 0
        self._sec, self._nsec = (self._buf[4:8].view("<i4"), self._buf[8:12].view("<u4")) if stamped else (None, None)

    def serialize(self, values, stamp_ns: int | None = None) -> bytes:
        self._values[:] = values
        if self._sec is not None:
            self._sec[0], self._nsec[0] = divmod(int(stamp_ns), 1_000_000_000)
        return self._buf.tobytes()


def _markers(n: int) -> np.ndarray:
    return 1.0e300 * (1.0 + np.arange(1, n + 1) / 64.0)  # values no command takes, distinct and exact in float64


class WrenchStampedCDR:
    """`cmd_wrench` (geometry_msgs/WrenchStamped) serialized as wrench_msg(cmd, frame_id) is, from one template."""

    def __init__(self, frame_id: str = "base_link"):
        m = _markers(6)
        msg = WrenchStamped()
        msg.header.frame_id = frame_id
        msg.wrench.force = Vector3(x=m[0], y=m[1], z=m[2])
        msg.wrench.torque = Vector3(x=m[3], y=m[4], z=m[5])
        self._t = _Template(msg, 6, stamped=True)
        self._v = np.zeros(6)

    def serialize(self, cmd: Command) -> bytes:
        self._v[:3], self._v[3:] = cmd.force, cmd.torque
        return self._t.serialize(self._v, cmd.stamp_ns if cmd.stamp_ns is not None else int(round(cmd.stamp * 1e9)))


class RotorCDR:
    """`cmd_rotor_thrusts` (std_msgs/Float64MultiArray) serialized as rotor_msg(u, label) is, from one template."""

    def __init__(self, n: int, label: str = ROTOR_LABEL):
        self._t = _Template(rotor_msg(_markers(n), label), n, stamped=False)

    def serialize(self, u) -> bytes:
        return self._t.serialize(u)


def desired_pose(traj: ReferenceTrajectory, t: float):
    """(position (3,), orientation (4,)) of the plan at time t (s, odometry clock): positions interpolated
    linearly, the orientation of the nearest earlier point; the first/last point outside the plan (the holds)."""
    tau = t - traj.start
    times = traj.times
    i = int(np.searchsorted(times, tau, side="right")) - 1
    if i < 0:
        return traj.positions[0], traj.orientations[0]
    if i >= len(times) - 1:
        return traj.positions[-1], traj.orientations[-1]
    w = (tau - times[i]) / (times[i + 1] - times[i]) if times[i + 1] > times[i] else 0.0
    return traj.positions[i] + w * (traj.positions[i + 1] - traj.positions[i]), traj.orientations[i]
