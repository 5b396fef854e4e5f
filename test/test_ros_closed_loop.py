"""Closed-loop flights over real DDS: sim + reference + tracker (shipped policy) + recorder, lockstep.

One 30 s (sim time) flight per system, shared by every assertion on it (module-scoped fixture), plus
one repeat flight of the particle for determinism. Thresholds: RMS bounds are the values measured
with the shipped policies (BENCHMARKS.md, ## ROS runtime) times a 1.5 margin (other CPUs, retrained
policies of the same quality); lockstep flights are deterministic, so on one machine the value repeats.
"""

import os
import re

import numpy as np
import pytest
from ros_testing import closed_loop, ros_env, shipped_policy

pytestmark = pytest.mark.slow

DURATION = 30.0
MARGIN = 1.5
# measured position RMS [cm] of the tracker's default policies (policies/<system>/deployed.json) in this flight
# (seed 0, offset 0.2 -0.2 0.1 m). 2026-12-18: particle tr3xr3 seed 1 (the same file as before), Astrobee
# se3_robust seed 2 (was se3: 6.89 / 0.388; the robust one is the more precise on the realistic plant, not here);
# 2026-12-22: quadrotor se2xr_robust seed 3, trained with wind σ 0.5 N (se2xr: 3.61 / 0.277); Astrobee
# se3_robust_zm seed 5 (the command history; se3_robust seed 2 was 6.91 / 1.08: the zero-offset actor settles on
# the reference, its transient is slower); 2026-12-24: Astrobee se3_robust_rm seed 6 (the residual on the geometric
# controller; se3_robust_zm seed 5 was 7.66 / 0.00625); Astrobee se3_robust_ri seed 6 (the residual whose integral
# acts at zero error; se3_robust_rm seed 6 was 7.02 / 0.00313: in a 30 s flight the integral is still unwinding
# the initial offset's transient, docs/robust_training.md); 2026-12-25: particle tr3xr3 seed 9 (trained on raw
# observations; the normalised tr3xr3 seed 1 was 5.34 / 0.189); quadrotor se2xr_robust_ri seed 7 (select-default
# admits only policies no worse than the nominal one on the nominal plant and divergence-free on every sweep point
# where the geometric controller is; se2xr_robust seed 3 was 4.09 / 0.663); Astrobee se3_robust_ri seed 5 (the
# evaluation now runs each seed alone, so seed 6's numbers no longer depend on the seeds beside it; seed 6 was
# 7.18 / 0.305); particle tr3xr3 seed 9 retrained with the learning rate decaying to 0 (the seed 9 of lr -> 1e-4
# was 5.17 / 0.0519); Astrobee se3_robust_ra seed 0 (the residual of a quarter of the actuator range;
# se3_robust_ri seed 5 was 6.93 / 0.339; the geometric controller flies 7.53 / 0.0037 here)
MEASURED_POSITION_CM = {"particle": {"rms": 5.16, "rms_settled": 0.0430},
                        "astrobee": {"rms": 7.38, "rms_settled": 0.188},
                        "quadrotor": {"rms": 3.70, "rms_settled": 0.00616}}
# Until a policy's own flight is measured: the analytic baseline's full-horizon position RMS in this same
# flight (geometric, measured) x 1.25 (issue 4's goal for the full-reduction policy) x MARGIN.
ANALYTIC_POSITION_CM = {"particle": None, "astrobee": 7.53, "quadrotor": 3.41}
SYSTEMS = list(MEASURED_POSITION_CM)
# measured position RMS [cm] of the shipped particle policy on test_reference_file_flight's circle (2026-12-25,
# tr3xr3 seed 9, learning rate decaying to 0; the seed 9 of lr -> 1e-4: 7.65 / 0.0536; seed 1 on normalised
# observations: 7.57 / 0.188)
REFERENCE_FILE_POSITION_CM = {"rms": 7.65, "rms_settled": 0.0449}


@pytest.fixture(scope="module")
def flights(tmp_path_factory):
    cache = {}

    def get(system, run=0):
        if (system, run) not in cache:
            if shipped_policy(system) is None:
                pytest.skip(f"no shipped policy for {system} yet (policies/{system}/)")
            tmp = tmp_path_factory.mktemp(f"{system}-{run}")
            summary, proc = closed_loop(tmp, system, "--duration", str(DURATION), "--seed", "0",
                                        "--bag", str(tmp / "bag"), env=ros_env())
            cache[(system, run)] = summary
        return cache[(system, run)]

    return get


@pytest.mark.parametrize("system", SYSTEMS)
def test_flight_tracks_within_measured_bound(flights, system):
    s = flights(system)
    assert s["controller"].startswith(f"policy:{system}/")
    assert s["steps"] == round(DURATION / {"particle": 0.05, "astrobee": 0.05, "quadrotor": 0.02}[system])
    assert s["lockstep_timeouts"] == 0 and s["failsafe_count"] == 0
    measured = MEASURED_POSITION_CM[system]
    bounds = {key: MARGIN * measured[key] for key in measured if measured[key] is not None}
    if not bounds:
        assert ANALYTIC_POSITION_CM[system] is not None, f"no measured bound for {system}"
        bounds = {"rms": 1.25 * MARGIN * ANALYTIC_POSITION_CM[system]}
    for key, bound in bounds.items():
        value = s[key]["position_cm"]["mean"]
        assert np.isfinite(value) and value <= bound, (key, value, bound)
    fields = {"position_cm", "velocity_cm_s"} | ({"rotation_rad", "angular_velocity_rad_s"}
                                                 if system != "particle" else set())
    assert set(s["rms"]) == fields and set(s["rms_settled"]) == fields
    assert set(s["latency_ms"]) == {"p50", "p99", "max"}
    assert s["real_time_factor"] > 0 and s["wall_s"] > 0
    from eqtrack_ros.ros.process import process_settings

    assert s["process_settings"] == process_settings()  # what the nodes inherited (defaults: lean, 1 ns)
    from eqtrack_ros.ros.process import FLIGHT_DISCOVERY_PROFILE, dds_profile

    assert s["dds_profile"] == (dds_profile(os.environ) or FLIGHT_DISCOVERY_PROFILE)  # flight_discovery_env


@pytest.mark.parametrize("system", SYSTEMS)
def test_bag_opens_with_expected_topics_and_counts(flights, system):
    from mcap.reader import make_reader
    from rosbags.highlevel import AnyReader

    from eqtrack_ros.bags.flight import read_flight
    from eqtrack_ros.bags.reader import read_raw
    from eqtrack_ros.bags.writer import typestore

    s = flights(system)
    bag = s["bag"]
    from pathlib import Path

    with AnyReader([Path(bag)], default_typestore=typestore()) as reader:
        counts = {c.topic: c.msgcount for c in reader.connections}
        types = {c.topic: c.msgtype for c in reader.connections}
    expected = {"/odom": "nav_msgs/msg/Odometry", "/reference": "trajectory_msgs/msg/MultiDOFJointTrajectory",
                "/cmd_wrench": "geometry_msgs/msg/WrenchStamped", "/diagnostics": "diagnostic_msgs/msg/DiagnosticArray",
                "/clock": "rosgraph_msgs/msg/Clock"}
    if system == "quadrotor":
        expected["/cmd_rotor_thrusts"] = "std_msgs/msg/Float64MultiArray"
    assert types == expected
    steps = s["steps"]
    assert counts["/odom"] == steps and counts["/clock"] == steps and counts["/reference"] == 1
    # the recorder starts after the reference (--start-after): a bag never lacks the flight's reference
    assert next(read_raw(bag))[0] == "/reference"
    assert counts["/cmd_wrench"] >= steps and counts["/diagnostics"] >= 1
    if system == "quadrotor":
        assert counts["/cmd_rotor_thrusts"] == counts["/cmd_wrench"]
    with open(next(Path(bag).glob("*.mcap")), "rb") as fh:
        summary = make_reader(fh).get_summary()
    by_channel = {ch.topic: summary.statistics.channel_message_counts[cid] for cid, ch in summary.channels.items()}
    assert by_channel == counts
    assert {sc.name for sc in summary.schemas.values()} == set(expected.values())
    # every command answers an odometry stamp, and every odometry stamp is answered
    flight = read_flight(bag)
    odom_stamps = [o.stamp_ns for o in flight.odometry]
    assert odom_stamps == sorted(odom_stamps) and len(set(odom_stamps)) == steps
    assert set(odom_stamps) <= set(flight.wrench_stamps_ns)


@pytest.mark.parametrize("system", SYSTEMS)
def test_commands_on_the_wire_finite_and_within_limits(flights, system):
    from eqtrack_ros.bags.flight import read_flight
    from eqtrack_ros.systems.odometry import wrench_command
    from eqtrack_ros.systems import make_system

    sysm = make_system(system)
    flight = read_flight(flights(system)["bag"])
    lo, hi = np.asarray(sysm.u_lower) - 1e-6, np.asarray(sysm.u_upper) + 1e-6
    if system == "quadrotor":
        u = np.stack(flight.rotors)
    else:
        u = np.stack([wrench_command(sysm, t, f) for t, f in zip(flight.wrench_torque, flight.wrench_force)])
    assert np.all(np.isfinite(u)) and np.all(u >= lo) and np.all(u <= hi)
    assert np.all(np.isfinite(flight.wrench_torque)) and np.all(np.isfinite(flight.wrench_force))


def test_same_seed_same_commands(flights):
    """Two lockstep flights with the same seed command exactly the same sequence."""
    from eqtrack_ros.bags.flight import read_flight

    a, b = (read_flight(flights("particle", run)["bag"]) for run in (0, 1))

    def answers(f):
        """The first command carrying each odometry stamp (later ones are failsafe commands published
        after the sim stopped, stamped with the frozen sim clock)."""
        odom, seen, out = set(o.stamp_ns for o in f.odometry), set(), []
        for s, t, fo in zip(f.wrench_stamps_ns, f.wrench_torque, f.wrench_force):
            if s in odom and s not in seen:
                seen.add(s)
                out.append((s, tuple(t), tuple(fo)))
        return out

    ca, cb = answers(a), answers(b)
    assert len(ca) == len(a.odometry) > 100
    assert ca == cb
    assert [tuple(o.position) for o in a.odometry] == [tuple(o.position) for o in b.odometry]


def test_lockstep_real_time_factor_throttles(tmp_path):
    """Lockstep with --real-time-factor 2: still every odometry answered (deterministic stepping), and never
    faster than 2x wall time (the sim holds each step until it is due; slower is fine on a loaded machine)."""
    if shipped_policy("particle") is None:
        pytest.skip("no shipped particle policy yet")
    s, _ = closed_loop(tmp_path, "particle", "--duration", "3", "--real-time-factor", "2", "--bag",
                       str(tmp_path / "bag"), env=ros_env())
    assert s["lockstep"] is True and s["steps"] == 60 and s["lockstep_timeouts"] == 0
    assert s["real_time_factor"] <= 2.0 * 1.02, s["real_time_factor"]  # unthrottled lockstep runs at ~25x
    assert s["wall_s"] >= 3.0 / 2.0 * 0.98


# measured position RMS [cm] of the deployed quadrotor policy (policies/quadrotor/deployed.json) on the `realistic`
# plant in this flight (30 s, seed 0); the nominally tuned geometric controller diverges on this plant
# 2026-12-25: se2xr_robust_ri seed 7 (se2xr_robust seed 3, trained with wind σ 0.5 N, was 4.05 / 0.552 from 2026-12-22)
REALISTIC_POSITION_CM = {"rms": 3.72, "rms_settled": 0.992}


def test_deployed_quadrotor_policy_flies_the_realistic_plant(tmp_path):
    """The tracker's default for the quadrotor is the best shipped policy on the `realistic` plant (motor lag,
    rotor drag, a period of command delay, mass and gain errors, mocap noise): flown there over DDS it tracks
    without a failsafe, every command finite and within limits, within the measured RMS x MARGIN."""
    from eqtrack_ros.bags.flight import read_flight
    from eqtrack_ros.policy import deployed_default, load_policy

    deployed = deployed_default("quadrotor")
    if deployed is None:
        pytest.skip("no deployed quadrotor default (policies/quadrotor/deployed.json)")
    s, _ = closed_loop(tmp_path, "quadrotor", "--duration", "30", "--seed", "0", "--plant", "realistic",
                       "--bag", str(tmp_path / "bag"), env=ros_env())
    assert s["controller"] == f"policy:quadrotor/{deployed.variant}"
    assert s["steps"] == 1500 and s["lockstep_timeouts"] == 0 and s["failsafe_count"] == 0
    for key, measured in REALISTIC_POSITION_CM.items():
        value = s[key]["position_cm"]["mean"]
        assert np.isfinite(value) and value <= MARGIN * measured, (key, value, measured)
    flight = read_flight(s["bag"])
    rotors = np.asarray(flight.rotors)
    assert rotors.shape == (1500, 4) and np.all(np.isfinite(rotors))
    digests = {d.get("policy_digest") for d in flight.diagnostics} - {None}
    assert digests == {load_policy(deployed.policy_path).digest}  # the bag says which file flew


def test_realtime_flight_with_noise_and_disturbance(tmp_path):
    """Realtime mode (wall timer at 4x) with odometry noise and a constant + random force: paced by the
    sim's timer; every command on the wire is finite, within limits, and either answers an odometry
    stamp or is the failsafe. No tracking or failsafe-count bound here: on this shared machine (load ~10
    on 2 cores) the tracker is sometimes descheduled for > 0.5 s wall (= 2 s of sim time at 4x), which
    correctly triggers the failsafe (measured: 0 to 2 episodes per flight) - lockstep flights carry the
    tracking bounds."""
    from eqtrack_ros.bags.flight import read_flight

    if shipped_policy("particle") is None:
        pytest.skip("no shipped particle policy yet")
    s, _ = closed_loop(tmp_path, "particle", "--duration", "10", "--realtime", "--real-time-factor", "4",
                       "--bag", str(tmp_path / "bag"), "--sim-param", "noise_position_std:=0.005",
                       "--sim-param", "noise_velocity_std:=0.005", "--sim-param", "disturbance_force:=[0.1,-0.05,0.0]",
                       "--sim-param", "disturbance_std:=0.05", env=ros_env())
    assert s["lockstep"] is False and s["steps"] == 200
    assert s["real_time_factor"] <= 4.4  # paced by the wall timer, never faster
    if os.getloadavg()[0] < (os.cpu_count() or 1) - 0.5:  # keeping up with real time needs a free core
        assert s["real_time_factor"] > 1.0, s["real_time_factor"]
    flight = read_flight(s["bag"])
    odom = {o.stamp_ns for o in flight.odometry}
    f = np.asarray(flight.wrench_force)
    assert np.all(np.isfinite(f)) and np.all(np.abs(f) <= 1.0 + 1e-6)
    answers = np.array([st in odom for st in flight.wrench_stamps_ns])
    assert answers.sum() > 0.5 * s["steps"]
    # commands answering no odometry sample are failsafe commands: zero force for the particle
    # (the frozen sim clock can stamp a failsafe with the last odometry stamp, so check by value)
    non_answers = f[~answers]
    assert np.all(non_answers == 0.0)


def _circle_csv(path, duration=14.0, radius=1.0, period=20.0):
    """A particle reference in the CSV format of references/: positions only (derivatives by spline)."""
    t = np.arange(0.0, duration + 1e-9, 0.1)
    w = 2 * np.pi / period
    rows = ["t,x,y,z"] + [f"{tk:.3f},{radius * np.cos(w * tk):.6f},{radius * np.sin(w * tk):.6f},0.5" for tk in t]
    path.write_text("\n".join(rows) + "\n")
    return path


def test_reference_file_flight(tmp_path):
    """`--reference-file`: the reference node publishes the CSV plan, the flight tracks it, and the bag's
    reference is that plan (its first point is the file's first row)."""
    from eqtrack_ros.bags.flight import read_flight

    if shipped_policy("particle") is None:
        pytest.skip("no shipped particle policy yet")
    csv = _circle_csv(tmp_path / "circle.csv")
    s, _ = closed_loop(tmp_path, "particle", "--duration", "12", "--reference-file", str(csv),
                       "--bag", str(tmp_path / "bag"), env=ros_env())
    assert s["steps"] == 240 and s["failsafe_count"] == 0
    flight = read_flight(s["bag"])
    np.testing.assert_allclose(flight.reference.positions[0], [1.0, 0.0, 0.5], atol=1e-3)  # spline-smoothed
    k = int(round(6.0 / (flight.reference.times[1] - flight.reference.times[0])))
    w = 2 * np.pi / 20.0
    np.testing.assert_allclose(flight.reference.positions[k], [np.cos(w * 6.0), np.sin(w * 6.0), 0.5], atol=1e-3)
    # started 0.3 m off the plan (the default offset); settled after 10 s on it
    for key, measured in REFERENCE_FILE_POSITION_CM.items():
        assert s[key]["position_cm"]["mean"] <= MARGIN * measured, (key, s[key])


def test_bad_reference_file_fails_with_the_files_message(tmp_path):
    bad = tmp_path / "bad.csv"
    bad.write_text("t,x,y,z\n0,0,0,0\n0.5,0,abc,0\n")
    out = tmp_path / "s.json"
    import subprocess

    from ros_testing import BIN

    proc = subprocess.run([str(BIN / "closed_loop"), "--system", "particle", "--duration", "5", "--reference-file",
                           str(bad), "--bag", str(tmp_path / "bag"), "--json", str(out)], env=ros_env(), cwd=tmp_path,
                          capture_output=True, text=True, timeout=300, stdin=subprocess.DEVNULL)
    # checked before any process starts: exit 2, the file's message, no bag and no process logs
    assert proc.returncode == 2 and not out.exists(), proc.stderr
    assert proc.stderr.startswith("closed_loop: error:"), proc.stderr
    assert "bad.csv:3:3 (y)" in proc.stderr and "cannot parse 'abc'" in proc.stderr
    assert not (tmp_path / "bag").exists() and not (tmp_path / "bag.logs").exists()


# closed_loop's options, checked before any process starts (check_args; main prints them, exit 2)
BAD_OPTIONS = {
    "system_unknown": (["--system", "hexacopter"], "--system: unknown system 'hexacopter'; known systems: particle"),
    "duration_zero": (["--duration", "0"], "--duration must be a finite number of seconds > 0"),
    "duration_nan": (["--duration", "nan"], "--duration must be a finite number of seconds > 0"),
    "rtf_negative": (["--real-time-factor", "-1"], "--real-time-factor must be finite and > 0"),
    "rtf_zero_realtime": (["--realtime", "--real-time-factor", "0"], "--real-time-factor must be finite and > 0"),
    "timeout": (["--timeout", "-5"], "--timeout must be finite and >= 0"),
    "offset": (["--offset", "0", "inf", "0"], "--offset must be finite"),
    "sim_param": (["--sim-param", "bogus"], "--sim-param 'bogus': expected NAME:=VALUE"),
    "tracker_param": (["--tracker-param", ":=3"], "--tracker-param ':=3': expected NAME:=VALUE"),
    "policy_with_controller": (["--controller", "pd", "--policy", "x.json"], "--policy applies only to the learned"),
    "exe_dir": (["--exe-dir", "{tmp}"], "no sim, reference, tracker executable there"),
    "bag_exists": (["--bag", "{tmp}"], "exists already"),
    "bag_uncreatable": (["--bag", "{tmp}/afile/bag"], "/afile is not a directory"),
    "json_directory": (["--json", "{tmp}"], "(--json): is a directory"),
    "json_unwritable": (["--json", "/proc/eqtrack-summary.json"], "cannot write /proc/eqtrack-summary.json (--json)"),
    "reference_missing": (["--reference-file", "{tmp}/absent.csv"], "absent.csv"),
}


@pytest.mark.parametrize("case", BAD_OPTIONS)
def test_closed_loop_checks_its_options_before_starting(case, tmp_path):
    from eqtrack_ros.ros.closed_loop import build_parser, check_args

    (tmp_path / "afile").write_text("")
    argv, expect = BAD_OPTIONS[case]
    base = ["--system", "particle", "--bag", str(tmp_path / "new" / "bag")]
    check_args(build_parser().parse_args(base))  # the defaults fly
    with pytest.raises(ValueError, match=re.escape(expect)):
        check_args(build_parser().parse_args(base + [a.format(tmp=tmp_path) for a in argv]))
    assert not (tmp_path / "new").exists()  # nothing created


def test_closed_loop_bad_option_exits_2_before_any_process(tmp_path):
    import subprocess

    from ros_testing import BIN

    proc = subprocess.run([str(BIN / "closed_loop"), "--system", "particle", "--duration", "0", "--bag",
                           str(tmp_path / "bag")], env=ros_env(), cwd=tmp_path, capture_output=True, text=True,
                          timeout=120, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2 and "closed_loop: error: --duration must be" in proc.stderr, proc.stderr
    assert list(tmp_path.iterdir()) == []


def _children(pid):
    """PIDs whose parent is `pid` (from /proc)."""
    import os

    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            try:
                with open(f"/proc/{d}/stat") as fh:
                    fields = fh.read().rsplit(")", 1)[1].split()
            except OSError:
                continue
            if int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(d))
    return out


def test_sigterm_stops_every_process(tmp_path):
    """closed_loop ended by SIGTERM (a `timeout`, a CI runner) stops its four processes, leaves none."""
    import os
    import signal
    import subprocess
    import time

    from ros_testing import BIN

    proc = subprocess.Popen([str(BIN / "closed_loop"), "--system", "particle", "--controller", "pd", "--duration",
                             "600", "--bag", str(tmp_path / "bag")], env=ros_env(), cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    deadline = time.monotonic() + 120
    while len(_children(proc.pid)) < 4:
        assert proc.poll() is None and time.monotonic() < deadline, proc.communicate()
        time.sleep(0.2)
    kids = _children(proc.pid)
    time.sleep(3.0)
    proc.send_signal(signal.SIGTERM)
    _, err = proc.communicate(timeout=90)
    assert proc.returncode == 128 + signal.SIGTERM, err
    alive = []
    for pid in kids:
        try:
            os.kill(pid, 0)
            with open(f"/proc/{pid}/stat") as fh:
                if fh.read().rsplit(")", 1)[1].split()[0] != "Z":
                    alive.append(pid)
        except (ProcessLookupError, FileNotFoundError):
            pass
    assert not alive, f"left running: {alive}"


def test_summary_is_strict_json():
    """closed_loop's summary replaces every non-finite float by null (json.dumps(allow_nan=False) succeeds)."""
    import json

    from eqtrack_ros.evaluation.protocol import json_safe  # what closed_loop's summary goes through

    got = json_safe({"a": float("nan"), "b": [1.0, float("inf"), {"c": np.float64("nan")}], "d": "x", "e": 2,
                     "f": None, "g": (0.5, -float("inf"))})
    assert got == {"a": None, "b": [1.0, None, {"c": None}], "d": "x", "e": 2, "f": None, "g": [0.5, None]}
    json.dumps(got, allow_nan=False)


def test_realtime_quadrotor_measures_latency(tmp_path):
    """Realtime quadrotor: the sim applies the rotor thrusts as they arrive and takes the latency from the
    cmd_wrench sent with them (its stamp). Was: no sample, NaN in the stats file and the summary."""
    import json

    def strict(text):
        return json.loads(text, parse_constant=lambda c: pytest.fail(f"{c} in {text}"))

    s, _ = closed_loop(tmp_path, "quadrotor", "--controller", "geometric", "--realtime", "--duration", "2",
                       "--bag", str(tmp_path / "bag"), env=ros_env())
    strict((tmp_path / "quadrotor-summary.json").read_text())
    stats = strict((tmp_path / "bag.logs" / "sim_stats.json").read_text())
    assert s["lockstep"] is False and s["steps"] == 100
    assert stats["latency_ms"]["count"] > 0.25 * s["steps"], stats
    for key in ("p50", "p99", "max"):
        assert isinstance(s["latency_ms"][key], float) and 0 < s["latency_ms"][key] < 5000, s["latency_ms"]


def test_shipped_config_flies_the_three_nodes(tmp_path):
    """sim, reference and tracker started with ros_params/particle.yaml, as the README shows: the reference starts
    at 0 on the sim's clock (start_time: 0.0), so the odometry falls inside its span and the tracker tracks it.
    Was: start = the reference node's system time (about 1.7e9 s), the tracker held the first point forever."""
    import signal
    import subprocess
    import time

    from ros_testing import BIN, REPO

    from eqtrack_ros.bags.flight import read_flight

    env = ros_env()
    bag, stats = tmp_path / "bag", tmp_path / "sim_stats.json"
    common = ["--ros-args", "--params-file", str(REPO / "ros_params" / "particle.yaml"), "-p", "duration:=3.0"]
    extra = {"tracker": ["-p", "controller:=pd", "-p", f"log_bag:={bag}"], "reference": [],
             # the first step waits until the tracker holds the reference and its log_bag recorder is matched
             # on odom and the commands (as closed_loop does): else a fast 3 s lockstep flight could end before
             # that recorder had the latched reference (seen once in a CI check)
             "sim": ["-p", f"stats_file:={stats}", "-p", "wait_for_tracker:=true", "-p", "min_subscribers:=2",
                     "-p", "min_command_subscribers:=2"]}
    procs = {name: subprocess.Popen([str(BIN / name), *common, *args], env=env, stdout=subprocess.PIPE,
                                    stderr=subprocess.STDOUT, text=True, stdin=subprocess.DEVNULL)
             for name, args in extra.items()}
    try:
        procs["sim"].wait(300)
        time.sleep(0.5)  # the last commands reach the tracker's bag
    finally:
        for name in ("tracker", "reference", "sim"):
            if procs[name].poll() is None:
                procs[name].send_signal(signal.SIGINT)
        outs = {name: p.communicate(timeout=60)[0] for name, p in procs.items()}
    assert procs["sim"].returncode == 0 and procs["tracker"].returncode == 0, outs
    flight = read_flight(bag)
    assert flight.reference.start == 0.0, outs["reference"]
    tau = np.array([o.stamp for o in flight.odometry]) - flight.reference.start
    inside = (tau >= flight.reference.times[0]) & (tau <= flight.reference.times[-1])
    assert len(flight.odometry) >= 40 and inside.all(), (tau[:3], outs["sim"])


def test_sigterm_mid_flight_leaves_a_finalised_bag(tmp_path):
    """SIGTERM to closed_loop during a realtime flight: it stops the four processes and the recorder
    finalises its bag (metadata.yaml, readable, odometry and commands in it). (With the recorder stopped
    after the sim and tracker it intermittently did not — an empty .mcap — see closed_loop.STOP_ORDER.)"""
    import signal
    import subprocess
    import time

    from eqtrack_ros.bags.flight import read_flight
    from ros_testing import BIN

    bag = tmp_path / "bag"
    proc = subprocess.Popen([str(BIN / "closed_loop"), "--system", "particle", "--controller", "pd", "--realtime",
                             "--duration", "60", "--bag", str(bag)], env=ros_env(), cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
    deadline = time.monotonic() + 120
    sim_log = tmp_path / "bag.logs" / "sim.log"
    while time.monotonic() < deadline and "starting at" not in (sim_log.read_text() if sim_log.exists() else ""):
        time.sleep(0.2)
    time.sleep(3.0)  # a few seconds of flight
    proc.send_signal(signal.SIGTERM)
    out, err = proc.communicate(timeout=120)
    assert proc.returncode != 0, out
    assert (bag / "metadata.yaml").is_file(), err[-3000:]
    flight = read_flight(bag)
    assert len(flight.odometry) > 20 and flight.counts.get("/cmd_wrench", 0) > 20, flight.counts
