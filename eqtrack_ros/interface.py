"""The wire contract, ROS-free: each topic's relative name, message type, QoS and role.

The tracker, sim, reference node, recorder, bag player and the bag code read names, types and QoS from
here (ros/process.qos_profile turns a `Qos` into rclpy's QoSProfile). Names are relative to the vehicle's
namespace, except /clock.
"""

from __future__ import annotations

from dataclasses import dataclass
from .registry import takes_actuator_commands


@dataclass(frozen=True)
class Qos:
    reliability: str  # "reliable" | "best_effort"
    durability: str  # "volatile" | "transient_local" (latched: a late subscriber gets the last message)
    depth: int

    @property
    def latched(self) -> bool:
        return self.durability == "transient_local"


STREAM = Qos("reliable", "volatile", 20)  # odometry, commands, diagnostics, clock
STREAM_BEST_EFFORT = Qos("best_effort", "volatile", 5)  # the tracker's odom with odom_best_effort:=true
LATCHED = Qos("reliable", "transient_local", 1)  # the reference, the planned path: one message, kept for late joiners
LATEST = Qos("reliable", "volatile", 1)  # the desired pose: only the newest matters (reliable readers such as RViz's match)


@dataclass(frozen=True)
class Topic:
    name: str
    type: str  # ROS message type name, pkg/msg/Name
    qos: Qos
    role: str


TOPICS = {t.name: t for t in (
    Topic("odom", "nav_msgs/msg/Odometry", STREAM,
          "sim -> tracker: pose (world frame) and body twist, stamped"),
    Topic("reference", "trajectory_msgs/msg/MultiDOFJointTrajectory", LATCHED,
          "reference node -> tracker (and sim): the planned trajectory, pose + body twist + twist rate per point"),
    Topic("cmd_wrench", "geometry_msgs/msg/WrenchStamped", STREAM,
          "tracker -> sim: body wrench, stamped with the odometry it answers"),
    Topic("cmd_rotor_thrusts", "std_msgs/msg/Float64MultiArray", STREAM,
          "tracker -> sim: actuator commands (systems that take actuator values, e.g. rotor thrusts [N])"),
    Topic("/diagnostics", "diagnostic_msgs/msg/DiagnosticArray", STREAM,
          "tracker -> anyone (absolute, like every ROS diagnostics publisher; the status name carries the "
          "node's namespace): mode, rejected/warned inputs, timing, the settings replay needs"),
    Topic("planned_path", "nav_msgs/msg/Path", LATCHED,
          "tracker -> visualisers: the adopted reference's positions, once per reference (not recorded by default)"),
    Topic("desired_pose", "geometry_msgs/msg/PoseStamped", LATEST,
          "tracker -> visualisers: the reference pose at the odometry stamp, after each command (not recorded by "
          "default)"),
    Topic("/clock", "rosgraph_msgs/msg/Clock", STREAM,
          "sim -> all (use_sim_time): simulated time"),
)}


# (name, type) pairs, as the bag code lists topics
ODOM, REFERENCE, WRENCH, ROTORS, DIAGNOSTICS, CLOCK, PLANNED_PATH, DESIRED_POSE = (
    (TOPICS[n].name, TOPICS[n].type) for n in ("odom", "reference", "cmd_wrench", "cmd_rotor_thrusts", "/diagnostics",
                                              "/clock", "planned_path", "desired_pose"))
LATCHED_TOPICS = {n for n, t in TOPICS.items() if t.qos.latched}


def default_topics(system_name: str) -> list[tuple[str, str]]:
    """The flight topics of one vehicle (relative names) for `system_name`: with its actuator commands
    (cmd_rotor_thrusts) when the system takes actuator values rather than a wrench (registry.py: names only,
    no jax, so the recorder never imports it)."""
    topics = [ODOM, REFERENCE, WRENCH, DIAGNOSTICS, CLOCK]
    if takes_actuator_commands(system_name):
        topics.insert(3, ROTORS)
    return topics
