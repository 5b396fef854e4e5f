"""The tracker's start-up check, ROS-free: every configuration the `tracker` node refuses, as one function.

`check_tracker_parameters(values)` takes a plain dict {parameter name: value} (what the node reads from its
declared parameters, or what `closed_loop` is about to pass it) and raises `StartupError` naming the first
parameter that cannot work: a value of the wrong type (as rclpy refuses it on declaration: `stale_timeout:=1`
is an integer for a double), a value out of range, an existing `log_bag`, an unknown system / variant /
controller, a policy file that is missing, corrupt or for another system, profile or variant, a rotor frame the
system cannot be mounted as. On success it returns a `TrackerSetup` (the system, the controller and where it
came from) that the node builds on, so the node and closed_loop's pre-flight check cannot disagree.

The parameter table (names, defaults, kinds) is ros/params.py's TRACKER, which is ROS-free too.
`parse_parameter_value` reads a `NAME:=VALUE` override's value the way rcl does
(a YAML scalar: `1` an integer, `1.0` a double, `true` a bool, anything else a string).
"""

from __future__ import annotations

import math
from dataclasses import dataclass
from pathlib import Path
from typing import Any

from ..config import ConfigError
from ..registry import FRAMES, controller_names  # names only: no jax
from ..ros.params import StartupError  # the one start-up error type (a ValueError): the node prints it, exits 2
from ..ros.params import require_system
from ..ros.params import _TYPE_WORDS
import yaml
from ..ros.params import TRACKER


def _table():
    """The tracker's parameter table (ros/params.py TRACKER: ROS-free, rcl imported only to declare)."""

    return TRACKER


def defaults() -> dict:
    return {p.name: p.default for p in _table()}


def kinds() -> dict:
    return {p.name: p.kind for p in _table()}


@dataclass(frozen=True)
class TrackerSetup:
    """What a configuration that passed the check starts with."""

    values: dict  # every parameter, defaults filled in
    system: Any  # systems.System
    controller: Any  # controllers.Controller
    source: str  # the policy file, or "analytic"


def parse_parameter_value(text: str):
    """The value of a `-p NAME:=VALUE` rule as rcl types it: a YAML scalar or flow sequence."""

    try:
        value = yaml.safe_load(text) if text.strip() else ""
    except yaml.YAMLError:
        return text
    if isinstance(value, str) and text.strip()[:1] not in ("'", '"'):
        try:  # rcl reads 1e3 as a double where YAML 1.1 (PyYAML) reads a string
            return float(text) if any(c in text for c in ".eE") and math.isfinite(float(text)) else value
        except ValueError:
            return value
    return "" if value is None else value


def _is_kind(value, kind: str) -> bool:
    if kind == "bool":
        return isinstance(value, bool)
    if kind == "double":
        return isinstance(value, float)
    if kind == "integer":
        return isinstance(value, int) and not isinstance(value, bool)
    if kind == "double[]":
        return isinstance(value, (list, tuple)) and all(isinstance(v, float) for v in value)
    return isinstance(value, str)


def check_types(values: dict) -> None:
    """StartupError for a known parameter whose value has the wrong type (what rclpy refuses on declaration)."""

    table = kinds()
    for name, value in values.items():
        kind = table.get(name)
        if kind is not None and not _is_kind(value, kind):
            raise StartupError(f"parameter '{name}' must be {_TYPE_WORDS[kind]}, got {value!r}")


def check_values(p: dict) -> None:
    """StartupError naming the first parameter whose value cannot work (`p`: every parameter, typed)."""

    require_system(p["system"])
    if not p["stale_timeout"] > 0:
        raise StartupError(f"parameter 'stale_timeout' must be > 0, got {p['stale_timeout']}")
    tol = p["quaternion_tolerance"]
    if not (math.isfinite(tol) and 0.0 < tol < 1.0):
        raise StartupError(f"parameter 'quaternion_tolerance' must be finite with 0 < tolerance < 1, got {tol}")
    span = p["max_reference_span"]
    if not (math.isfinite(span) and span > 0):
        raise StartupError(f"parameter 'max_reference_span' must be a finite number of seconds > 0, got {span}")
    if not p["max_reference_points"] >= 1:
        raise StartupError(f"parameter 'max_reference_points' must be >= 1, got {p['max_reference_points']}")
    period = p["diagnostics_period"]
    if not (math.isfinite(period) and period > 0):
        raise StartupError(f"parameter 'diagnostics_period' must be a finite number of seconds > 0, got {period}")
    if p["frame"] not in FRAMES:
        raise StartupError(f"parameter 'frame' must be one of {list(FRAMES)} ('' = the profile's own rotor layout, "
                           f"'x' = an X-frame quadrotor), got {p['frame']!r}")
    baselines = controller_names(p["system"])
    if p["controller"] != "policy" and p["controller"] not in baselines:
        raise StartupError(f"parameter 'controller': unknown controller {p['controller']!r} for system "
                           f"'{p['system']}'; known: policy (learned), {', '.join(baselines) or 'no analytic one'}")
    if p["controller"] != "policy":
        given = [name for name in ("variant", "policy") if p[name]]
        if given:
            raise StartupError(f"parameter '{given[0]}' applies only with controller:=policy; controller is "
                               f"{p['controller']!r} (an analytic baseline has no variant or policy file)")
    if p["log_bag"] and Path(p["log_bag"]).exists():
        raise StartupError(f"parameter 'log_bag': {p['log_bag']} exists already; the tracker writes a new bag and "
                           f"never overwrites one (remove it or choose a new directory)")


def check_tracker_parameters(values: dict) -> TrackerSetup:
    """Everything the tracker node refuses at start-up, for `values` {name: value} (missing names take their
    defaults; names the tracker does not declare are ignored, as rclpy ignores such overrides). Loads the
    policy (numpy only) and checks the rotor frame; raises StartupError, returns the TrackerSetup."""
    table = kinds()
    p = {**defaults(), **{k: v for k, v in values.items() if k in table}}
    check_types(p)
    check_values(p)
    # lazy: imports jax (start-up time of this module)
    from ..systems.mounting import mounting_for_frame
    # lazy: imports jax (start-up time of this module)
    from .core import make_tracker_controller, policy_path

    try:
        system, controller = make_tracker_controller(p["system"], p["controller"], p["variant"], p["policy"])
        source = policy_path(p["system"], p["variant"], p["policy"]) if p["controller"] == "policy" else "analytic"
        mounting_for_frame(system, p["frame"])  # ConfigError: a frame for a system without rotors, or unmountable
    except StartupError:
        raise
    except ConfigError as exc:
        raise StartupError(str(exc)) from None
    return TrackerSetup(values=p, system=system, controller=controller, source=source)
