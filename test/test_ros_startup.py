"""Bad tracker and sim configuration fails at start-up: non-zero exit and a message naming the problem.

All cases start in parallel (each is a real `tracker` or `sim` process that exits before creating its graph).
"""

import json
import re
import shutil
import signal
import subprocess
import time
import warnings

import numpy as np
import pytest
from ros_testing import BIN, REPO, ros_env

pytestmark = pytest.mark.slow


@pytest.fixture(scope="module")
def policies(tmp_path_factory):
    """A valid particle policy file (zero network) plus broken copies of it."""
    from eqtrack_ros.policy import save_policy
    from eqtrack_ros.variants import get_variant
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


def _error_line(err: str, prog: str) -> bool:
    """stderr is `prog: error: ...`, preceded only by rcl's own log lines (rcl logs `[ERROR] ... [rcl]: Failed
    to parse global arguments` itself before rclpy.init raises)."""
    lines = err.splitlines()
    while lines and lines[0].startswith("[ERROR]") and "[rcl]" in lines[0]:
        lines.pop(0)
    return bool(lines) and lines[0].startswith(f"{prog}: error:")


def _startup_failure(name, proc, err, expect, prog, watchdog) -> str | None:
    """What is wrong with a process that should have refused its configuration, or None. Exit 2 with the
    message; or exit 1 by run_nodes' watchdog when tearing the fresh DDS participant down hung (README, process
    settings: the message is out first) - collected in `watchdog` and shown as a warning, not a failure."""
    ok_message = expect in err and _error_line(err, prog)
    from eqtrack_ros.ros.process import STARTUP_EXIT_GRACE_S

    timeout = f"Timeout (0:00:{int(STARTUP_EXIT_GRACE_S):02d})!"  # faulthandler's header
    if proc.returncode == 1 and timeout in err and ok_message:
        watchdog.append(f"{name}: the DDS teardown hung; run_nodes' watchdog ended it after 10 s:\n{err[-3000:]}")
        return None
    if proc.returncode != 2 or not ok_message:
        return f"{name}: rc={proc.returncode} stderr={err[-600:]!r}"
    return None


def _report(failures, watchdog):
    for text in watchdog:
        warnings.warn(text, RuntimeWarning, stacklevel=2)
    failures = [f for f in failures if f]
    assert not failures, "\n".join(failures)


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
    "params_file": (["--params-file", "{repo}/ros_params/astrobee.yaml", "variant:=nope"],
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
    # ROS arguments rcl cannot parse (run_nodes: exit 2 before any node exists)
    "params_file_missing": (["--params-file", "{d}/absent.yaml"], "bad ROS arguments: Couldn't parse params file"),
    "params_file_malformed": (["--params-file", "{d}/corrupt.json"], "bad ROS arguments: Couldn't parse params file"),
    # an analytic controller has no variant or policy: one given is a mistake, not silently ignored
    "variant_with_analytic": (["system:=particle", "controller:=pd", "variant:=r3"],
                              "parameter 'variant' applies only with controller:=policy"),
    "policy_with_analytic": (["system:=particle", "controller:=pd", "policy:={d}/good.json"],
                             "parameter 'policy' applies only with controller:=policy"),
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
    failures, watchdog = [], []
    for name, proc in procs.items():
        try:
            out, err = proc.communicate(timeout=240)
        except subprocess.TimeoutExpired:  # a hang: have it print every thread's stack (run_nodes), then kill it
            proc.send_signal(signal.SIGUSR1)
            time.sleep(2.0)
            proc.kill()
            out, err = proc.communicate()
            failures.append(f"{name}: still running after 240 s; its stacks:\n{err[-6000:]}")
            continue
        failures.append(_startup_failure(name, proc, err, CASES[name][1].format(d=policies), "tracker", watchdog))
    _report(failures, watchdog)


# one case per node that needs no robot model to refuse: refused without importing jax (registry.py, run_nodes'
# jax settings through the environment), about 0.3 s of CPU instead of 1.5
NO_JAX_CASES = {
    "tracker": (["system:=blimp"], "unknown system 'blimp'"),
    "tracker@controller": (["system:=quadrotor", "controller:=lqr"], "unknown controller 'lqr'"),
    "sim": (["system:=particle", "frame:=h"], "parameter 'frame' must be one of"),
    "reference": (["system:=particle", "sample_rate:=-5.0"], "parameter 'sample_rate' must be finite and >= 0"),
}


def test_nodes_refuse_a_bad_value_without_importing_jax():
    env = ros_env(PYTHONPROFILEIMPORTTIME="1")  # python -X importtime: every import, on stderr
    procs = {name: subprocess.Popen([str(BIN / name.split("@")[0]), "--ros-args",
                                     *[a for p in params for a in ("-p", p)]], env=env, text=True,
                                    stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
             for name, (params, _) in NO_JAX_CASES.items()}
    failures = []
    for name, proc in procs.items():
        _, err = proc.communicate(timeout=120)
        imports = [line for line in err.splitlines() if line.startswith("import time:")]
        rest = "\n".join(line for line in err.splitlines() if not line.startswith("import time:"))
        assert len(imports) > 100, err[-2000:]  # the import log is there: the check below can fail
        if proc.returncode != 2 or NO_JAX_CASES[name][1] not in rest:
            failures.append(f"{name}: rc={proc.returncode} stderr={rest[-600:]!r}")
        jax = [line for line in imports if re.search(r"\|\s+(jax|jaxlib)$", line)]
        if jax:
            failures.append(f"{name}: imported jax before refusing its configuration: {jax}")
    assert not failures, "\n".join(failures)


# Bad sim parameters: checked in SimNode.__init__ (check_parameters), before anything is simulated. Every rule
# is covered in-process (cheap); one real `sim` process per kind of error shows the `sim: error:` / exit 2 path.
SIM_BAD_VALUES = {
    "initial_position": ([1.0, 2.0], "parameter 'initial_position' must have 3 values"),
    "initial_offset": ([0.1, 0.2], "parameter 'initial_offset' must have 3 values"),
    "disturbance_force": ([0.0], "parameter 'disturbance_force' must have 3 values"),
    "lockstep_timeout": (0.0, "parameter 'lockstep_timeout' must be > 0"),
    "substep_factor": (0, "parameter 'substep_factor' must be >= 1"),
    "noise_position_std": (-0.1, "parameter 'noise_position_std' must be finite and >= 0"),
    "noise_velocity_std": (float("inf"), "parameter 'noise_velocity_std' must be finite and >= 0"),
    "noise_attitude_std": (-1.0, "parameter 'noise_attitude_std' must be finite and >= 0"),
    "noise_angular_std": (-1.0, "parameter 'noise_angular_std' must be finite and >= 0"),
    "disturbance_std": (float("nan"), "parameter 'disturbance_std' must be finite and >= 0"),
    "real_time_factor": (-1.0, "parameter 'real_time_factor' must be finite and >= 0"),
    "duration": (-1.0, "parameter 'duration' must be >= 0"),
    "start_delay": (float("nan"), "parameter 'start_delay' must be >= 0"),
    "min_subscribers": (-1, "parameter 'min_subscribers' must be >= 0"),
    "system": ("", "parameter 'system' is required"),
    # written at exit: checked at start-up (a directory, a missing directory, a place nothing can be written)
    "stats_file": ("/tmp", "parameter 'stats_file': cannot write /tmp (stats_file): is a directory"),
    "stats_file@under_a_file": ("/dev/null/stats.json",
                                "parameter 'stats_file': cannot write /dev/null/stats.json (stats_file): "
                                "/dev/null is not a directory"),
    "stats_file@unwritable": ("/proc/eqtrack-stats.json",
                              "parameter 'stats_file': cannot write /proc/eqtrack-stats.json (stats_file)"),
}


def _sim_defaults():
    from eqtrack_sim.node import PARAMETERS

    return {name: default for name, default, *_ in PARAMETERS} | {"system": "particle"}


@pytest.mark.parametrize("name", SIM_BAD_VALUES)
def test_sim_check_parameters_names_the_parameter(name):
    from eqtrack_sim.node import check_parameters

    check_parameters(_sim_defaults())  # the defaults are fine
    value, expect = SIM_BAD_VALUES[name]
    with pytest.raises(ValueError, match=re.escape(expect)):
        check_parameters(_sim_defaults() | {name.split("@")[0]: value})  # "name@case": another case of name
    with pytest.raises(ValueError, match=re.escape("must be > 0 without lockstep")):
        check_parameters(_sim_defaults() | {"lockstep": False})
    check_parameters(_sim_defaults() | {"initial_position": [1.0, 2.0, 3.0], "lockstep": False,
                                        "real_time_factor": 2.0})


# (parameters after system:=particle (None: no parameter at all), text that stderr must contain)
SIM_CASES = {
    "no_system": (None, "parameter 'system' is required"),
    "array_length": (["initial_position:=[1.0,2.0]"], "parameter 'initial_position' must have 3 values"),
    "not_finite": (["initial_offset:=[0.0,.nan,0.0]"], "parameter 'initial_offset' must be finite"),
    "range": (["lockstep_timeout:=0.0"], "parameter 'lockstep_timeout' must be > 0"),
    # a wrong type (rclpy's InvalidParameterTypeException) names the parameter and the type it must have
    "wrong_type": (["initial_offset:=[1,2,3]"], "parameter 'initial_offset' must be an array of doubles"),
    "int_for_double": (["lockstep_timeout:=1"], "parameter 'lockstep_timeout' must be a double"),
    "stats_file": (["stats_file:=/proc/eqtrack-stats.json"], "parameter 'stats_file': cannot write /proc/eqtrack-stats.json"),
    "params_file": (["--params-file", "/nonexistent-eqtrack.yaml"], "bad ROS arguments: Couldn't parse params file"),
}


def test_bad_sim_parameters_exit_2_with_message():
    env = ros_env()
    procs = {}
    for name, (params, _) in SIM_CASES.items():
        args = []
        for p in (["system:=particle", *params] if params else []):
            args += [p] if p.startswith("--") or (args and args[-1] == "--params-file") else ["-p", p]
        procs[name] = subprocess.Popen([str(BIN / "sim"), "--ros-args", *args], env=env, text=True,
                                       stdout=subprocess.PIPE, stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
    failures, watchdog = [], []
    deadline = time.monotonic() + 120  # shared: a case that is not rejected waits for a reference forever
    for name, proc in procs.items():
        try:
            out, err = proc.communicate(timeout=max(1.0, deadline - time.monotonic()))
        except subprocess.TimeoutExpired:  # it started: the parameter was not rejected
            proc.kill()
            out, err = proc.communicate()
        failures.append(_startup_failure(name, proc, err, SIM_CASES[name][1], "sim", watchdog))
    _report(failures, watchdog)


# the reference publisher: out-of-range values are errors, not silently the defaults
REFERENCE_CASES = {
    "no_system": ([], "parameter 'system' is required"),
    "duration": (["system:=particle", "duration:=-5.0"],
                 "parameter 'duration' must be finite and >= 0 (0 = the default), got -5.0"),
    "sample_rate": (["system:=particle", "sample_rate:=-5.0"],
                    "parameter 'sample_rate' must be finite and >= 0 (0 = the default), got -5.0"),
    "start_delay": (["system:=particle", "start_delay:=.nan"], "parameter 'start_delay' must be finite and >= 0"),
    "start_time": (["system:=particle", "start_time:=.inf"], "parameter 'start_time' must be finite"),
}


def test_bad_reference_parameters_exit_2_with_message():
    env = ros_env()
    procs = {name: subprocess.Popen([str(BIN / "reference"), "--ros-args", *[a for p in params for a in ("-p", p)]],
                                    env=env, text=True, stdout=subprocess.PIPE, stderr=subprocess.PIPE,
                                    stdin=subprocess.DEVNULL)
             for name, (params, _) in REFERENCE_CASES.items()}
    failures, watchdog = [], []
    for name, proc in procs.items():
        try:
            _, err = proc.communicate(timeout=120)
        except subprocess.TimeoutExpired:  # it published and kept running: the value was accepted
            proc.kill()
            _, err = proc.communicate()
        failures.append(_startup_failure(name, proc, err, REFERENCE_CASES[name][1], "reference", watchdog))
    _report(failures, watchdog)


def test_node_help_lists_every_parameter():
    """`tracker/sim/reference --help` (and -h) print usage and every declared parameter with its type and
    default, exit 0, and start no ROS graph."""
    from eqtrack_ros.ros import reference, tracker
    from eqtrack_sim import node as sim

    env = ros_env()
    tables = {"tracker": tracker.PARAMETERS, "sim": sim.PARAMETERS, "reference": reference.PARAMETERS}
    procs = {(exe, flag): subprocess.Popen([str(BIN / exe), flag], env=env, text=True, stdout=subprocess.PIPE,
                                           stderr=subprocess.PIPE, stdin=subprocess.DEVNULL)
             for exe in tables for flag in ("--help", "-h")}
    outs = {}
    for (exe, flag), proc in procs.items():
        out, err = proc.communicate(timeout=120)
        assert proc.returncode == 0, (exe, flag, err)
        assert out.startswith(f"usage: {exe} [--ros-args"), out
        listed = re.findall(r"^  (\w+) \((string|double|integer|bool|double\[\])", out, re.M)
        assert [name for name, _ in listed] == [name for name, *_ in tables[exe]], (exe, out)
        outs[exe, flag] = out
    assert "\n  stale_timeout (double, 0.5): s (steady clock)" in outs["tracker", "--help"]
    assert "\n  initial_offset (double[], [0.0, 0.0, 0.0]): m" in outs["sim", "-h"]
    assert "\n  odom_best_effort (bool, false): " in outs["tracker", "-h"]
