"""A `reference` message's serialised CDR bytes -> ReferenceTrajectory, without rclpy (docs/reliability.md).

rclpy turns a MultiDOFJointTrajectory into Python objects inside the executor, holding the GIL the whole
time (about 14 s for 100 000 points): the tracker subscribes to `reference` raw (the CDR bytes) and parses
them here, in its adoption worker thread. The common layout (every point with exactly one transform, one
velocity and one acceleration) is read by numpy as one fixed-stride record array; anything else falls back
to a general reader. Both give what `bags.messages.reference_from_msg` gives for rclpy's own
deserialisation (test/test_wire.py), bit for bit. The point count is read before the points, so a
reference with more than `max_points` is refused before anything proportional to it is allocated.
"""

from __future__ import annotations

import struct

import numpy as np

from .inputs import Odometry, ReferenceTrajectory


class WireError(ValueError):
    """The bytes are not a well-formed CDR MultiDOFJointTrajectory."""


class TooManyPoints(ValueError):
    """More points than the caller's bound (raised before the points are read)."""

    def __init__(self, n_points: int, max_points: int):
        super().__init__(f"{n_points} points, more than max_reference_points {max_points}")
        self.n_points, self.max_points = n_points, max_points


# one point in the common layout, starting 8-aligned (offsets relative to the CDR body)
_POINT = {"names": ["n_tf", "tf", "n_vel", "vel", "n_acc", "acc", "sec", "nsec"],
          "formats": ["u4", ("f8", 7), "u4", ("f8", 6), "u4", ("f8", 6), "i4", "u4"],
          "offsets": [0, 8, 64, 72, 120, 128, 176, 180], "itemsize": 184}


class _Reader:
    def __init__(self, data, little: bool):
        self.buf = memoryview(data)
        self.pos = 4  # after the encapsulation header; alignment counts from here
        self.e = "<" if little else ">"

    def align(self, n: int):
        self.pos += (-(self.pos - 4)) % n

    def take(self, fmt: str, size: int, align: int):
        self.align(align)
        if self.pos + size > len(self.buf):
            raise WireError(f"truncated at byte {self.pos}: needs {size} more bytes, has {len(self.buf) - self.pos}")
        out = struct.unpack_from(self.e + fmt, self.buf, self.pos)
        self.pos += size
        return out

    def u32(self) -> int:
        return self.take("I", 4, 4)[0]

    def string(self) -> str:
        n = self.u32()
        if n == 0:
            return ""
        if self.pos + n > len(self.buf):
            raise WireError(f"string of {n} bytes at byte {self.pos} runs past the end")
        raw = bytes(self.buf[self.pos:self.pos + n])
        self.pos += n
        return raw[:-1].decode("utf-8") if raw[-1:] == b"\0" else raw.decode("utf-8")

    def count(self, what: str, min_size: int) -> int:
        n = self.u32()
        if n * min_size > len(self.buf) - self.pos:
            raise WireError(f"{what}: {n} elements cannot fit in the {len(self.buf) - self.pos} bytes left")
        return n

    def doubles(self, n: int):
        return self.take(f"{n}d", 8 * n, 8)


def _time_s(sec: int, nsec: int) -> float:
    return (int(sec) * 1_000_000_000 + int(nsec)) * 1e-9  # as bags.messages.time_ns(...) * 1e-9


def parse_reference(data, max_points: int | None = None, fast: bool = True) -> ReferenceTrajectory:
    """CDR bytes (rclpy's raw subscription, or serialize_message) -> ReferenceTrajectory, as
    bags.messages.reference_from_msg(deserialize_message(data)). WireError if malformed; TooManyPoints
    (before reading the points) when there are more than max_points. fast=False: the general reader only."""
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        raise WireError("not a plain CDR payload (encapsulation header 00 00 or 00 01 expected)")
    r = _Reader(data, little=data[1] == 1)
    sec, nsec = r.take("iI", 8, 4)
    frame_id = r.string()
    for _ in range(r.count("joint_names", 4)):
        r.string()
    n = r.count("points", 4 + 4 + 4 + 8)  # three empty sequences and a Duration at least
    if max_points is not None and n > max_points:
        raise TooManyPoints(n, max_points)
    pos = np.zeros((n, 3))
    quats = np.zeros((n, 4))
    ang, lin, ang_acc, lin_acc = (np.zeros((n, 3)) for _ in range(4))
    times = np.zeros(n)
    i = 0
    while i < n:
        if fast and r.e == "<" and (r.pos - 4) % 8 == 0 and _fast(r, i, n, times, pos, quats, lin, ang, lin_acc, ang_acc):
            break
        _point(r, i, times, pos, quats, lin, ang, lin_acc, ang_acc)
        i += 1
    return ReferenceTrajectory(start=_time_s(sec, nsec), times=times, positions=pos, orientations=quats,
                               angular=ang, linear=lin, angular_acc=ang_acc, linear_acc=lin_acc, frame_id=frame_id)


def _point(r: _Reader, i, times, pos, quats, lin, ang, lin_acc, ang_acc):
    """One point, any layout (the first transform / velocity / acceleration is used, as reference_from_msg)."""
    n_tf = r.count("transforms", 56)
    for j in range(n_tf):
        v = r.doubles(7)
        if j == 0:
            pos[i], quats[i] = v[:3], v[3:]
    if n_tf == 0:
        quats[i] = np.nan  # rejected by tracker.inputs.reference_problem
    for out_lin, out_ang, what in ((lin, ang, "velocities"), (lin_acc, ang_acc, "accelerations")):
        for j in range(r.count(what, 48)):
            v = r.doubles(6)
            if j == 0:
                out_lin[i], out_ang[i] = v[:3], v[3:]
    sec, nsec = r.take("iI", 8, 4)
    times[i] = _time_s(sec, nsec)


def _fast(r: _Reader, i, n, times, pos, quats, lin, ang, lin_acc, ang_acc) -> bool:
    """Points i.. as one record array, if they all have the common layout and end the message; else False
    (nothing consumed: the general reader goes on)."""
    rest = n - i
    if not 0 <= len(r.buf) - (r.pos + rest * 184) < 4:  # the end, up to a 4-byte padding
        return False
    rec = np.frombuffer(r.buf, dtype=np.dtype(_POINT), count=rest, offset=r.pos)
    if not (np.all(rec["n_tf"] == 1) and np.all(rec["n_vel"] == 1) and np.all(rec["n_acc"] == 1)):
        return False
    pos[i:], quats[i:] = rec["tf"][:, :3], rec["tf"][:, 3:]
    lin[i:], ang[i:] = rec["vel"][:, :3], rec["vel"][:, 3:]
    lin_acc[i:], ang_acc[i:] = rec["acc"][:, :3], rec["acc"][:, 3:]
    times[i:] = (rec["sec"].astype(np.int64) * 1_000_000_000 + rec["nsec"].astype(np.int64)).astype(np.float64) * 1e-9
    r.pos += rest * 184
    return True


# --- odometry (the tracker's raw `odom` subscription) ------------------------------------------------


def parse_odometry(data) -> Odometry:
    """CDR bytes of a nav_msgs/Odometry -> tracker.inputs.Odometry, as
    bags.messages.odometry_from_msg(deserialize_message(data)) gives, bit for bit (test/test_wire.py), in a few
    microseconds: rclpy's own conversion builds both 36-element covariances as Python objects on every message
    (0.08 ms of the tracker's 100 Hz callback; issue 16 §5). The covariances are skipped, not read. WireError if
    the bytes are not a well-formed Odometry."""
    if len(data) < 4 or data[0] != 0 or data[1] not in (0, 1):
        raise WireError("not a plain CDR payload (encapsulation header 00 00 or 00 01 expected)")
    r = _Reader(data, little=data[1] == 1)
    sec, nsec = r.take("iI", 8, 4)
    frame_id = r.string()
    child_frame_id = r.string()
    r.align(8)
    if r.pos + 85 * 8 > len(r.buf):  # pose 7, its covariance 36, twist 6, its covariance 36 (not used)
        raise WireError(f"truncated at byte {r.pos}: an Odometry's 85 doubles need {85 * 8} bytes, "
                        f"{len(r.buf) - r.pos} left")
    # one read for all 13 values (fewer calls: the tracker's callback runs with cold caches at 100 Hz)
    v = np.frombuffer(r.buf, np.dtype(r.e + "f8"), count=49, offset=r.pos).astype(np.float64)
    ns = int(sec) * 1_000_000_000 + int(nsec)
    return Odometry(stamp=ns * 1e-9, position=v[0:3], orientation=v[3:7], angular=v[46:49], linear=v[43:46],
                    frame_id=frame_id, child_frame_id=child_frame_id, stamp_ns=ns)
