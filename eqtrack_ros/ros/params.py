"""Typed parameter tables of the node executables, and the one way a node declares them.

Each node has one table, a tuple of `Param`, ROS-free (docs/ros.md is generated from it, see
scripts/ros_params_doc.py). `declare(node, table)` declares every parameter with its type, description and
read-only flag (a parameter the node reads only at start-up is read-only, so `ros2 param set` refuses it
instead of answering success and changing nothing), turns a wrongly-typed override into `StartupError`,
and warns about `-p NAME:=VALUE` rules naming no parameter of the node. `help_text` is `--help`.
Descriptions may name `{systems}` (the registered robots) and `{controllers}` (each robot's analytic
baselines); both are filled in from the registries when shown.
"""

from __future__ import annotations

import sys
from typing import Any, NamedTuple
from rcl_interfaces.msg import ParameterDescriptor
from rcl_interfaces.msg import ParameterType as T

from ..registry import controllers_text, system_names  # names only: no jax

KINDS = ("string", "double", "integer", "bool", "double[]")
_TYPE_WORDS = {"string": "a string", "double": "a double (write 1.0, not 1)", "integer": "an integer",
               "bool": "a bool (true or false)",
               "double[]": "an array of doubles (write [1.0, 2.0, 3.0], not [1, 2, 3])"}
# declared by rclpy itself on every node, or by its QoS-override machinery: never "unknown"
_RCLPY_PARAMETERS = ("use_sim_time", "start_type_description_service")


class StartupError(ValueError):
    """Bad configuration found while a node starts: the node prints `prog: error: <message>`, exits with code 2."""


class Param(NamedTuple):
    name: str
    default: Any
    kind: str  # one of KINDS
    description: str
    read_only: bool = True  # read only at start-up: `ros2 param set` is refused


def registry_words() -> dict:
    """The values of `{systems}` and `{controllers}` in descriptions, from the system and controller registries."""

    return {"systems": ", ".join(system_names()), "controllers": controllers_text()}


def describe(param: Param, words: dict | None = None) -> str:
    """The description with the registry names filled in."""
    return param.description.format(**(words if words is not None else registry_words()))


def shown(value) -> str:
    """A default as it is written on the command line (-p name:=VALUE) and in YAML."""
    if isinstance(value, bool):
        return "true" if value else "false"
    if isinstance(value, str):
        return repr(value)
    return str(list(value) if isinstance(value, tuple) else value)


def help_text(prog: str, table) -> str:
    """`prog --help`: usage and the table (name, type, default, read-only: description)."""
    words = registry_words()
    lines = [f"usage: {prog} [--ros-args [-p NAME:=VALUE ...] [--params-file FILE] [-r __ns:=/NS] ...]", "",
             "parameters (name (type, default): description; all are read at start-up and read-only unless "
             "marked 'settable'):"]
    for p in table:
        flag = "" if p.read_only else " [settable]"
        lines.append(f"  {p.name} ({p.kind}, {shown(p.default)}): {describe(p, words)}{flag}")
    return "\n".join(lines)


def _parameter_type(kind: str):

    return {"string": T.PARAMETER_STRING, "double": T.PARAMETER_DOUBLE, "integer": T.PARAMETER_INTEGER,
            "bool": T.PARAMETER_BOOL, "double[]": T.PARAMETER_DOUBLE_ARRAY}[kind]


def parameter_rules(argv) -> list[tuple[str, str]]:
    """The (node name or '', parameter name) of every `-p`/`--param` rule in the --ros-args sections of argv."""
    rules, in_ros, expect = [], False, False
    for arg in argv:
        if expect:
            expect = False
            target, _, _ = arg.partition(":=")
            node, _, name = target.rpartition(":")
            rules.append((node, name))
        elif arg == "--ros-args":
            in_ros = True
        elif arg == "--":
            in_ros = False
        elif in_ros and arg in ("-p", "--param"):
            expect = True
    return rules


def unknown_parameters(table, node_name: str, argv) -> list[str]:
    """Names of `-p` rules in argv meant for this node (no node prefix, or its name) that the table lacks."""
    known = {p.name for p in table} | set(_RCLPY_PARAMETERS)
    return [name for node, name in parameter_rules(argv)
            if node in ("", node_name, "*", "**") and name not in known and not name.startswith("qos_overrides.")]


def declare(node, table, argv=None) -> dict:
    """Declare `table` on `node` and return {name: value}; StartupError for a value of the wrong type."""
    # lazy: rclpy only once a node starts (ROS-free callers, --help)
    from rclpy.exceptions import ParameterException

    words = registry_words()
    for p in table:
        descriptor = ParameterDescriptor(type=_parameter_type(p.kind), description=describe(p, words),
                                         read_only=p.read_only)
        try:
            node.declare_parameter(p.name, p.default, descriptor)
        except ParameterException as exc:  # e.g. -p stale_timeout:=1 (an integer for a double)
            raise StartupError(f"parameter '{p.name}' must be {_TYPE_WORDS[p.kind]}: {exc}") from None
    for name in unknown_parameters(table, node.get_name(), sys.argv if argv is None else argv):
        known = ", ".join(p.name for p in table)
        node.get_logger().warning(f"unknown parameter '{name}' ignored (-p {name}:=...): {node.get_name()} "
                                  f"has {known}")
    return {p.name: node.get_parameter(p.name).value for p in table}


def require_system(value: str) -> str:
    """The `system` parameter, checked against the registry: StartupError naming the registered robots."""
    if not value:
        raise StartupError(f"parameter 'system' is required ({', '.join(system_names())})")
    if value not in system_names():
        raise StartupError(f"parameter 'system': unknown system {value!r}; registered: {', '.join(system_names())}")
    return value


# --- the tables ------------------------------------------------------------------------------------------

TRACKER = (
    Param("system", "", "string", "robot: {systems} (required)"),
    Param("variant", "", "string", "observation variant of the policy; empty = the policy's own (default policy: "
          "the system's deployed default, policies/<system>/deployed.json)"),
    Param("policy", "", "string", "policy file (.json/.npz); empty = the shipped policies/<system>/<variant>.json, "
          "or with no variant the deployed default (the best policy on the realistic plant among those "
          "no worse than the nominal one on the nominal plant)"),
    Param("controller", "policy", "string", "'policy' or an analytic baseline ({controllers})"),
    Param("stale_timeout", 0.5, "double", "s (steady clock) without good odometry before the failsafe command"),
    Param("log_bag", "", "string", "new directory (must not exist) for an MCAP bag of this tracker's topics; "
          "empty = no bag"),
    Param("world_frame", "world", "string", "expected odom header.frame_id / reference frame; empty = any"),
    Param("body_frame", "base_link", "string", "expected odom child_frame_id, and the frame of cmd_wrench; "
          "empty = any"),
    Param("quaternion_tolerance", 0.05, "double", "reject odometry and reference points whose | |q| - 1 | "
          "exceeds this (0 < tol < 1)"),
    Param("diagnostics_period", 0.5, "double", "s between diagnostics messages (steady clock)"),
    Param("odom_best_effort", False, "bool", "subscribe to odom with best-effort QoS (e.g. a sensor-data "
          "publisher)"),
    Param("max_reference_span", 3600.0, "double", "s: references spanning more (last time_from_start minus the "
          "first) are rejected (reference_too_large)"),
    Param("max_reference_points", 20000, "integer", "references with more points are rejected (reference_too_large), "
          "before their points are read"),
    Param("frame", "", "string", "the vehicle's rotor layout if not the profile's: '' (the profile's), 'plus', or 'x' "
          "(quadrotor X frame, PX4 rotor order): odom, reference and commands are converted (docs/rotor_geometry.md)"),
    Param("publish_desired_pose", True, "bool", "publish the reference's desired pose at each control step "
          "(desired_pose) and its planned path once per reference (planned_path), for RViz / Foxglove"),
)

REFERENCE = (
    Param("system", "", "string", "robot: {systems} (required)"),
    Param("seed", 0, "integer", "which Lissajous draw (the same draws as `eqtrack evaluate --seed`)"),
    Param("file", "", "string", "CSV trajectory (references/csv_io.py format) instead of a Lissajous draw"),
    Param("duration", 0.0, "double", "s; 0 = the file's span, or 60 s for a Lissajous reference"),
    Param("sample_rate", 0.0, "double", "points per second; 0 = the control rate"),
    Param("start_time", -1.0, "double", "s on the odometry clock (header.stamp); negative = now + start_delay"),
    Param("start_delay", 1.0, "double", "s after now when start_time is negative"),
    Param("frame_id", "world", "string", "world frame of the poses"),
    Param("joint_name", "base_link", "string", "the single joint (the body)"),
)

SIM = (
    Param("system", "", "string", "robot: {systems} (required)"),
    Param("lockstep", True, "bool", "wait for the command answering each odometry stamp before stepping"),
    Param("lockstep_timeout", 2.0, "double", "s (wall) to wait for that command before holding the last one"),
    Param("real_time_factor", 0.0, "double", "sim s per wall s; 0 = as fast as possible (lockstep only)"),
    Param("duration", 0.0, "double", "s of sim time to fly, then exit; 0 = forever"),
    Param("wait_for_reference", True, "bool", "start only once a reference arrived (its first point = initial "
          "pose)"),
    Param("wait_for_tracker", False, "bool", "start only once the tracker's diagnostics say it holds the reference "
          "(closed_loop lockstep: otherwise the first odometry can beat the reference to the tracker, and two "
          "flights with the same seed differ)"),
    Param("min_subscribers", 1, "integer", "start once odom has this many matched subscribers (closed_loop: "
          "tracker + recorder)"),
    Param("min_clock_subscribers", 0, "integer", "start once /clock has this many matched subscribers "
          "(closed_loop: 3, the tracker's and recorder's sim-time clocks and the recorder's bag)"),
    Param("min_command_subscribers", 0, "integer", "with wait_for_tracker: start once the tracker's diagnostics "
          "report this many matched subscribers on each command topic (closed_loop: sim + recorder, so the bag "
          "misses none)"),
    Param("start_delay", 0.5, "double", "s (wall) to wait after everything is connected, before the first step"),
    Param("initial_position", [0.0], "double[]", "m, world; [0.0] (one value) = the reference's first point"),
    Param("initial_offset", [0.0, 0.0, 0.0], "double[]", "m, added to the initial position"),
    Param("substep_factor", 4, "integer", "integration sub-steps per profile sub-step (finer than training)"),
    Param("saturate", True, "bool", "clip commands to the actuator limits (the vehicle's own saturation)"),
    Param("seed", 0, "integer", "seed of the odometry noise and random disturbance"),
    Param("noise_position_std", 0.0, "double", "m"),
    Param("noise_velocity_std", 0.0, "double", "m/s (body)"),
    Param("noise_attitude_std", 0.0, "double", "rad (per axis)"),
    Param("noise_angular_std", 0.0, "double", "rad/s (body)"),
    Param("disturbance_force", [0.0, 0.0, 0.0], "double[]", "N, constant world-frame force on the centre of mass"),
    Param("disturbance_std", 0.0, "double", "N, Gaussian world-frame force, redrawn every period"),
    Param("world_frame", "world", "string", "odom header.frame_id"),
    Param("body_frame", "base_link", "string", "odom child_frame_id"),
    Param("stats_file", "", "string", "write a JSON summary (steps, wall time, latency) here at exit"),
    Param("frame", "", "string", "the vehicle's rotor layout: '' (the profile's), 'plus' or 'x' (quadrotor X frame, "
          "PX4 rotor order; its mixer comes from that geometry: docs/rotor_geometry.md)"),
    Param("plant", "nominal", "string", "plant model (docs/robustness.md): a shipped set (nominal, realistic, stress) "
          "or a plant YAML file; nominal = the training model"),
)

TABLES = {"tracker": TRACKER, "sim": SIM, "reference": REFERENCE}
