"""closed_loop's process tree (issue 16 §3): the tracker's refusals are found before any process starts (one
shared check, tracker/startup.py); a node that fails has its error printed first and the others end without
tracebacks, leaving no bag; SIGKILL of closed_loop takes every child with it (PR_SET_PDEATHSIG) and the bag on
disk holds the flight up to about the last flush; SIGINT during start-up leaves no unfinished bag; the sim logs
the position it really starts at.

Deterministic under load: processes are counted and polled with generous timeouts, nothing asserts on elapsed
time.
"""

from __future__ import annotations

import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from ros_testing import BIN, REPO, ros_env

POLL_S = 240.0  # generous: a loaded 2-core machine starts the four processes in 30-90 s


def _stat(pid: int):
    try:
        with open(f"/proc/{pid}/stat") as fh:
            return fh.read().rsplit(")", 1)[1].split()
    except OSError:
        return None


def children(pid: int) -> list[int]:
    """Live (not zombie) processes whose parent is `pid`."""
    out = []
    for d in os.listdir("/proc"):
        if d.isdigit():
            fields = _stat(int(d))
            if fields is not None and int(fields[1]) == pid and fields[0] != "Z":
                out.append(int(d))
    return out


def alive(pids) -> list[int]:
    return [p for p in pids if (f := _stat(p)) is not None and f[0] != "Z"]


def poll(predicate, timeout: float, what: str, proc=None):
    deadline = time.monotonic() + timeout
    while not predicate():
        if proc is not None and proc.poll() is not None:
            out, err = proc.communicate()
            pytest.fail(f"closed_loop ended ({proc.returncode}) while waiting for {what}:\n{out[-2000:]}\n{err[-4000:]}")
        if time.monotonic() > deadline:
            pytest.fail(f"not within {timeout:.0f} s: {what}")
        time.sleep(0.2)


# --- the tracker's refusals, before any process starts --------------------------------------------------------

REFUSED = {
    "policy of another system": (["--system", "particle", "--policy", str(REPO / "policies/astrobee/se3.json")],
                                 "policy is for system 'astrobee'"),
    "controller of another system": (["--system", "particle", "--controller", "geometric"],
                                     "unknown controller 'geometric' for system 'particle'"),
    "integer for a double": (["--system", "particle", "--controller", "pd", "--tracker-param", "stale_timeout:=1"],
                             "parameter 'stale_timeout' must be a double (write 1.0, not 1)"),
    "value out of range": (["--system", "particle", "--controller", "pd", "--tracker-param",
                            "quaternion_tolerance:=2.0"], "parameter 'quaternion_tolerance' must be finite"),
    "frame for a system without rotors": (["--system", "astrobee", "--controller", "geometric", "--tracker-param",
                                           "frame:=x"], "rotors"),
}


@pytest.mark.parametrize("case", sorted(REFUSED))
def test_tracker_refusal_fails_before_any_process(case, tmp_path, monkeypatch, capsys):
    from eqtrack_ros.ros import closed_loop

    def no_process(*a, **k):
        raise AssertionError("a process was started")

    monkeypatch.setattr(closed_loop.subprocess, "Popen", no_process)
    argv, message = REFUSED[case]
    bag = tmp_path / "bag"
    assert closed_loop.main([*argv, "--duration", "5", "--bag", str(bag)]) == 2
    err = capsys.readouterr().err
    assert err.startswith("closed_loop: error: tracker would refuse this configuration: "), err
    assert message in err and "Traceback" not in err, err
    assert not bag.exists() and not (tmp_path / "bag.logs").exists()  # nothing left behind


def test_good_tracker_params_pass_the_check():
    from eqtrack_ros.ros.closed_loop import build_parser, check_tracker

    check_tracker(build_parser().parse_args(["--system", "particle", "--controller", "pd", "--tracker-param",
                                             "stale_timeout:=2.0", "--tracker-param", "world_frame:=map"]))


def test_the_check_is_the_trackers_own(tmp_path):
    """The tracker node refuses what the shared check refuses, with the same message (one subprocess)."""
    from eqtrack_ros.tracker.startup import StartupError, check_tracker_parameters

    policy = str(REPO / "policies/astrobee/se3.json")
    with pytest.raises(StartupError) as exc:
        check_tracker_parameters({"system": "particle", "policy": policy})
    proc = subprocess.run([str(BIN / "tracker"), "--ros-args", "-p", "system:=particle", "-p", f"policy:={policy}"],
                          env=ros_env(), capture_output=True, text=True, timeout=POLL_S, stdin=subprocess.DEVNULL)
    assert proc.returncode == 2, proc.stderr
    assert f"tracker: error: {exc.value}" in proc.stderr


# --- a node that fails after start --------------------------------------------------------------------------

FAKE_TRACKER = """import sys, time
time.sleep(3.0)  # the others are running (or still importing) by now
print("tracker: error: fake start-up failure", file=sys.stderr, flush=True)
sys.exit(2)
"""
FAKE_SLEEPER = "import time\ntime.sleep(600)\n"  # SIGINT here prints a KeyboardInterrupt traceback; SIGTERM does not


def test_failing_node_error_first_others_end_quietly_no_bag(tmp_path):
    exe = tmp_path / "exe"
    exe.mkdir()
    for name, text in (("tracker", FAKE_TRACKER), ("sim", FAKE_SLEEPER), ("reference", FAKE_SLEEPER)):
        (exe / name).write_text(f"#!{sys.executable}\n{text}")
        (exe / name).chmod(0o755)
    bag = tmp_path / "bag"
    proc = subprocess.run([str(BIN / "closed_loop"), "--system", "particle", "--controller", "pd", "--duration", "5",
                           "--bag", str(bag), "--exe-dir", str(exe)], env=ros_env(), cwd=tmp_path,
                          capture_output=True, text=True, timeout=600, stdin=subprocess.DEVNULL)
    err = proc.stderr
    assert proc.returncode == 1, err
    assert err.startswith("closed_loop: error: tracker exited early with code 2"), err
    sections = re.findall(r"^--- (\S+) ---$", err, re.M)
    assert sections and sections[0] == "tracker.log", sections
    first = err.split("--- tracker.log ---", 1)[1]
    assert first.lstrip().startswith("tracker: error: fake start-up failure"), err
    assert "Traceback" not in err and "KeyboardInterrupt" not in err, err
    assert not bag.exists(), sorted(p.name for p in bag.iterdir())


# --- SIGKILL of closed_loop mid-flight ----------------------------------------------------------------------


def _recoverable_odometry(bag: Path) -> int:
    from eqtrack_ros.bags.recovery import recover_mcap

    files = list(bag.glob("*.mcap")) if bag.is_dir() else []
    if not files:
        return 0
    try:
        msgs = recover_mcap(files[0])[0]
    except Exception:
        return 0
    return sum(1 for m in msgs if m.topic == "/odom")


def test_sigkill_takes_every_child_and_leaves_a_recoverable_bag(tmp_path):
    import numpy as np

    from eqtrack_ros.bags.flight import load_flight
    from eqtrack_ros.bags.reader import open_bag

    bag = tmp_path / "bag"
    proc = subprocess.Popen([str(BIN / "closed_loop"), "--system", "particle", "--controller", "pd", "--duration",
                             "600", "--real-time-factor", "1", "--bag", str(bag)], env=ros_env(), cwd=tmp_path,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    kids = []
    try:
        poll(lambda: len(children(proc.pid)) == 4, POLL_S, "four children", proc)
        kids = children(proc.pid)
        # flying: odometry reaches the .mcap on disk long before rosbags' 1 MiB chunk (≈ 0.5 s flush period)
        poll(lambda: _recoverable_odometry(bag) >= 50, POLL_S, "50 odometry messages on disk", proc)
        before = _recoverable_odometry(bag)
        os.kill(proc.pid, signal.SIGKILL)
        proc.wait(60)
        # PDEATHSIG: every child gets SIGKILL from the kernel; nothing of closed_loop ran
        poll(lambda: not alive(kids), 120.0, f"children {alive(kids)} gone")
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in alive(kids):  # only on failure: never leave them running
            os.kill(pid, signal.SIGKILL)
    assert not alive(kids)
    assert not (bag / "metadata.yaml").exists()  # the recorder was killed too: the crash signature
    opened = open_bag(bag, recover=True)
    assert opened.warning and "recovered" in opened.warning
    flight = load_flight(opened, strict=False)
    assert len(flight.odometry) >= before >= 50  # what was on disk stays readable
    assert flight.references and len(flight.wrench_stamps_ns) > 0
    # the sim logs the position it starts at: the reference start plus --offset (default 0.2 -0.2 0.1), which is
    # the first odometry's position (no noise by default)
    log = (tmp_path / "bag.logs" / "sim.log").read_text()
    logged = np.array(eval(re.search(r"starting at (\[[^\]]*\])", log).group(1)))  # noqa: S307 (a list literal)
    first = np.asarray(flight.odometry[0].position)
    np.testing.assert_allclose(logged, first, atol=1e-3)
    ref0 = np.asarray(flight.reference.positions[0])
    np.testing.assert_allclose(first - ref0, [0.2, -0.2, 0.1], atol=1e-6)


# --- SIGINT during start-up ---------------------------------------------------------------------------------


@pytest.mark.parametrize("inherited", ["default", "ignored"])
def test_sigint_during_startup_leaves_no_unfinished_bag(tmp_path, inherited):
    """inherited="ignored": closed_loop started the way a non-interactive shell starts `closed_loop ... &` (SIGINT
    ignored, so Python installs no KeyboardInterrupt handler); SIGINT must stop it all the same."""
    bag = tmp_path / "bag"
    ignore = (lambda: signal.signal(signal.SIGINT, signal.SIG_IGN)) if inherited == "ignored" else None
    proc = subprocess.Popen([str(BIN / "closed_loop"), "--system", "particle", "--controller", "pd", "--duration",
                             "30", "--bag", str(bag)], env=ros_env(), cwd=tmp_path, preexec_fn=ignore,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, stdin=subprocess.DEVNULL)
    kids = []
    try:
        poll(lambda: len(children(proc.pid)) == 4, POLL_S, "four children", proc)
        kids = children(proc.pid)
        poll(lambda: bag.is_dir(), POLL_S, "the recorder's bag directory", proc)  # the recorder is starting
        proc.send_signal(signal.SIGINT)
        out, err = proc.communicate(timeout=300)
    finally:
        if proc.poll() is None:
            proc.kill()
        for pid in alive(kids):
            os.kill(pid, signal.SIGKILL)
    assert proc.returncode == 130, err[-3000:]
    assert not alive(kids)
    if bag.exists():  # the reference may already be in it: then a finalised bag, never an unfinished one
        assert (bag / "metadata.yaml").is_file(), sorted(p.name for p in bag.iterdir())
        assert all(f.stat().st_size > 0 for f in bag.glob("*.mcap"))
