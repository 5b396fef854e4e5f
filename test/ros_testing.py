"""Helpers for tests that start real ROS nodes (real DDS on loopback, own random domain id)."""

from __future__ import annotations

import json
import os
import random
import subprocess
import sys
import time
from pathlib import Path

from registry_testing import BASELINE  # noqa: F401 (re-exported for the ROS tests)

REPO = Path(__file__).resolve().parents[1]
BIN = Path(sys.executable).parent
FIXTURE_BAGS = REPO / "test" / "fixtures" / "bags"




def ros_env(**extra) -> dict:
    """A child environment on a random domain, loopback only, so parallel runs never cross-talk, with the Fast DDS
    discovery profile closed_loop gives its nodes (process.flight_discovery_env; yours if you set one): a process
    started after another then finds it within 0.25 s, not at its next announcement up to 3 s later."""
    from eqtrack_ros.ros.process import flight_discovery_env

    env = flight_discovery_env(dict(os.environ))
    env["ROS_DOMAIN_ID"] = str(random.SystemRandom().randint(1, 200))
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env["PYTHONUNBUFFERED"] = "1"
    env.update(extra)
    return env


def use_domain(env: dict):
    """Put this test process on the same domain as `env` (before rclpy.init)."""
    os.environ["ROS_DOMAIN_ID"] = env["ROS_DOMAIN_ID"]
    os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"


def shipped_policy(system: str) -> Path | None:
    from eqtrack_ros.policy import default_policy_path

    path = default_policy_path(system)
    return path if path.is_file() else None


def closed_loop(tmp: Path, system: str, *extra: str, exe: str | None = None, env=None, timeout=400):
    """Run `closed_loop` (subprocess), return (summary dict, CompletedProcess)."""
    out = tmp / f"{system}-summary.json"
    cmd = [exe or str(BIN / "closed_loop"), "--system", system, "--json", str(out), *extra]
    t0 = time.monotonic()
    proc = subprocess.run(cmd, env=env or ros_env(), cwd=tmp, capture_output=True, text=True, timeout=timeout,
                          stdin=subprocess.DEVNULL)
    assert proc.returncode == 0, f"closed_loop failed ({proc.returncode}):\n{proc.stdout[-4000:]}\n{proc.stderr[-6000:]}"
    summary = json.loads(out.read_text())
    summary["_test_wall_s"] = time.monotonic() - t0
    return summary, proc
