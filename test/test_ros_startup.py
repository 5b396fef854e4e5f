"""Bad tracker configuration fails at start-up: non-zero exit and a message naming the problem.

All cases start in parallel (each is a real `tracker` process that exits before creating its graph).
"""

import json
import shutil
import subprocess

import numpy as np
import pytest
from ros_testing import BIN, REPO, ros_env

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def policies(tmp_path_factory):
    """A valid particle policy file (zero network) plus broken copies of it."""
    from eqtrack_ros.policy import save_policy
    from eqtrack_ros.quotients import get_variant
    from eqtrack_ros.systems import make_system

    d = tmp_path_factory.mktemp("policies")
    system, variant = make_system("particle"), get_variant("particle")
    layers = [(np.zeros((variant.obs_size, 4)), np.zeros(4)), (np.zeros((4, 3)), np.zeros(3))]
    good = save_policy(d / "good", system, variant, layers, np.zeros(3), np.zeros(variant.obs_size),
                       np.ones(variant.obs_size), hidden=(4,))
    (d / "corrupt.json").write_text("{ not json")
    shutil.copy(d / "good.npz", d / "corrupt.npz")
    meta = json.loads(good.read_text())
    meta["profile"]["hash"] = "0123456789abcdef"
    (d / "otherprofile.json").write_text(json.dumps(meta))
    shutil.copy(d / "good.npz", d / "otherprofile.npz")
    (d / "badweights.json").write_text(good.read_text())
    (d / "badweights.npz").write_bytes(b"PK\x03\x04 truncated")
    return d


CASES = {
    "no_system": ([], "parameter 'system' is required"),
    "unknown_system": (["system:=blimp"], "unknown system 'blimp'"),
    "unknown_variant": (["system:=particle", "variant:=nope"], "unknown variant 'nope'"),
    "missing_policy": (["system:=particle", "policy:={d}/absent.json"], "policy metadata file not found"),
    "corrupt_policy": (["system:=particle", "policy:={d}/corrupt.json"], "invalid JSON"),
    "corrupt_weights": (["system:=particle", "policy:={d}/badweights.json"], "cannot read weights"),
    "other_system": (["system:=astrobee", "policy:={d}/good.json"], "policy is for system 'particle'"),
    "other_profile": (["system:=particle", "policy:={d}/otherprofile.json"], "profile mismatch"),
    "unknown_controller": (["system:=particle", "controller:=lqr"], "lqr"),
    # the system comes from the shipped params file: proves --params-file is read
    "params_file": (["--params-file", "{repo}/config/astrobee.yaml", "variant:=nope"],
                    "unknown variant 'nope' for system 'astrobee'"),
    # a wrong type (rclpy's InvalidParameterTypeException) and out-of-range values name the parameter
    "int_for_double": (["system:=particle", "stale_timeout:=1"], "parameter 'stale_timeout' must be a double"),
    "string_for_bool": (["system:=particle", "odom_best_effort:=maybe"], "parameter 'odom_best_effort' must be a bool"),
    "quaternion_tolerance": (["system:=particle", "quaternion_tolerance:=1.5"],
                             "parameter 'quaternion_tolerance' must be finite with 0 < tolerance < 1"),
    "quaternion_tolerance_nan": (["system:=particle", "quaternion_tolerance:=.nan"],
                                 "parameter 'quaternion_tolerance' must be finite"),
    "diagnostics_period": (["system:=particle", "diagnostics_period:=0.0"],
                           "parameter 'diagnostics_period' must be a finite number of seconds > 0"),
    # log_bag must be a new directory; one that cannot be created (its parent is a file) is an error too
    "log_bag_exists": (["system:=particle", "log_bag:={d}"], "parameter 'log_bag': {d} exists already"),
    "log_bag_uncreatable": (["system:=particle", "controller:=pd", "log_bag:={d}/corrupt.json/bag"],
                            "parameter 'log_bag': cannot create the bag {d}/corrupt.json/bag"),
}


def test_bad_configuration_exits_nonzero_with_message(policies):
    env = ros_env()
    procs = {}
    for name, (params, _) in CASES.items():
        args = []
        for p in (p.format(d=policies, repo=REPO) for p in params):
            if p.startswith("--") or (args and args[-1] == "--params-file"):
                args.append(p)  # --params-file FILE
            else:
                args += ["-p", p]
        procs[name] = subprocess.Popen([str(BIN / "tracker"), "--ros-args", *args], env=env, text=True,
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    failures = []
    for name, proc in procs.items():
        out, err = proc.communicate(timeout=240)
        expect = CASES[name][1].format(d=policies)
        if proc.returncode != 2 or expect not in err or not err.startswith("tracker: error:"):
            failures.append(f"{name}: rc={proc.returncode} stderr={err[-600:]!r}")
    assert not failures, "\n".join(failures)
