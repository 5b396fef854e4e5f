"""`reference`: publishes a planned trajectory on `reference` (MultiDOFJointTrajectory, transient local).

    reference --ros-args -p system:=quadrotor -p seed:=3 -p duration:=30.0
    reference --ros-args -p system:=astrobee -p file:=my_plan.csv
header.stamp is the start time: `start_time` (s, on the odometry clock), or, when negative, the node's
clock now + `start_delay`. Transient-local durability lets a tracker that starts later still get it.
"""

from __future__ import annotations

import math
import sys

from rclpy.node import Node
from trajectory_msgs.msg import MultiDOFJointTrajectory

from ..interface import TOPICS
from . import convert, params
from .params import StartupError
from .process import Registered, qos_profile, run_nodes

PARAMETERS = params.REFERENCE  # ros/params.py


class ReferenceNode(Registered, Node):
    def __init__(self, **kwargs):
        super().__init__("reference", **kwargs)
        p = params.declare(self, PARAMETERS)  # StartupError for a wrongly-typed value, as the other nodes
        # every check that needs no robot model first: a bad value is refused without importing jax
        params.require_system(p["system"])
        if not (math.isfinite(p["start_delay"]) and p["start_delay"] >= 0):
            raise StartupError(f"parameter 'start_delay' must be finite and >= 0, got {p['start_delay']}")
        if not math.isfinite(p["start_time"]):
            raise StartupError(f"parameter 'start_time' must be finite, got {p['start_time']}")
        for name in ("duration", "sample_rate"):  # planned_trajectory checks them too, for its other callers
            if not (math.isfinite(p[name]) and p[name] >= 0):
                raise StartupError(f"parameter '{name}' must be finite and >= 0 (0 = the default), got {p[name]}")
        # lazy: imports jax (start-up time of this module)
        from ..references.planned import planned_trajectory
        from ..systems import make_system

        system = make_system(p["system"])
        start = p["start_time"]
        if start < 0:
            start = self.get_clock().now().nanoseconds * 1e-9 + p["start_delay"]
        traj = planned_trajectory(system, seed=p["seed"], file=p["file"], duration=p["duration"],
                                  sample_rate=p["sample_rate"], start=start, frame_id=p["frame_id"])
        self.msg = convert.reference_msg(traj, p["joint_name"])
        self.pub = self.create_publisher(MultiDOFJointTrajectory, TOPICS["reference"].name,
                                         qos_profile(TOPICS["reference"].qos))
        self.pub.publish(self.msg)
        self.get_logger().info(f"published {len(traj.times)} points over {traj.duration:.1f} s "
                               f"({'file ' + p['file'] if p['file'] else 'Lissajous seed %d' % p['seed']}), "
                               f"start {start:.3f} s")


def main(args=None):
    # unknown system, bad or infeasible file: message and exit code 2
    return run_nodes("reference", ReferenceNode, args, parameters=PARAMETERS)


if __name__ == "__main__":
    sys.exit(main())
