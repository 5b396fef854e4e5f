"""`closed_loop`: fly sim + reference + tracker + recorder as separate processes over real DDS.

    closed_loop --system quadrotor [--variant V | --controller NAME] [--duration 30] [--seed K]
                [--reference-file F] [--bag DIR] [--json OUT] [--lockstep | --realtime]
Prints a short table (summary_table) and writes the summary JSON with --json: RMS tracking errors (evaluation/metrics.py fields, `rms`/`rms_settled` as `eqtrack
evaluate`, one trajectory), odom->command latency (measured by the sim: odometry published to command
received, wall clock), wall time, real-time factor, steps, failsafe count and the bag path. The summary is
strict JSON: an undefined value (no latency sample, a flight shorter than the settling time) is null, never NaN.
The node executables are taken from the directory of this script when they are there (so an installed
`closed_loop` flies the installed `tracker`), else run as `python -m` modules.
"""

from __future__ import annotations

import argparse
import json
import math
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from ..bags.flight import read_flight
from ..outputs import check_output_dir, check_output_file
from ..registry import controllers_text, system_names
from .process import dds_profile, enable_compile_cache, flight_discovery_env, process_settings
from ..evaluation.plot import plot_bags
from .process import die_with_parent
from ..bags.recovery import recover_mcap
from ..tracker.startup import StartupError, check_tracker_parameters, parse_parameter_value

MODULES = {"sim": "eqtrack_sim.node", "reference": "eqtrack_ros.ros.reference",
           "tracker": "eqtrack_ros.ros.tracker"}


def build_parser():
    ap = argparse.ArgumentParser(prog="closed_loop", description=__doc__.split("\n\n")[0])
    ap.add_argument("--system", required=True, help="a registered system (systems.SYSTEMS): particle, astrobee, "
                    "quadrotor")
    g = ap.add_mutually_exclusive_group()
    g.add_argument("--variant", default="", help="policy variant (default: the full reduction)")
    g.add_argument("--controller", default="policy",
                   help=f"'policy' (default) or an analytic baseline ({controllers_text()})")
    ap.add_argument("--policy", default="", help="policy file (default: the shipped one)")
    ap.add_argument("--duration", type=float, default=30.0, help="s of sim time (default 30)")
    ap.add_argument("--reference-file", default="", help="CSV reference instead of a Lissajous draw")
    ap.add_argument("--seed", type=int, default=0, help="Lissajous draw and sim noise seed")
    ap.add_argument("--bag", default="", help="bag directory to create (default runs/bags/<system>-<time>)")
    ap.add_argument("--json", default="", help="write the machine-readable summary (JSON) here; stdout gets a "
                    "short table")
    ap.add_argument("--plot", action="store_true", help="also draw the flight (`eqtrack plot`) into <bag>.png, "
                    "next to the bag")
    m = ap.add_mutually_exclusive_group()
    m.add_argument("--lockstep", dest="lockstep", action="store_true", default=True,
                   help="deterministic, as fast as the nodes allow (default)")
    m.add_argument("--realtime", dest="lockstep", action="store_false", help="sim runs on a wall timer")
    ap.add_argument("--real-time-factor", type=float, default=None,
                    help="sim s per wall s (default: unthrottled in lockstep, 1 in realtime)")
    ap.add_argument("--offset", type=float, nargs=3, default=[0.2, -0.2, 0.1], metavar=("DX", "DY", "DZ"),
                    help="initial position offset from the reference start, m (default 0.2 -0.2 0.1)")
    ap.add_argument("--plant", default="nominal", help="plant the sim flies: a shipped set (nominal, realistic, "
                                                       "stress) or a plant YAML file (docs/robustness.md)")
    ap.add_argument("--sim-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="extra sim parameter (e.g. noise_position_std:=0.01), repeatable")
    ap.add_argument("--tracker-param", action="append", default=[], metavar="NAME:=VALUE",
                    help="extra tracker parameter, repeatable")
    ap.add_argument("--exe-dir", default="", help="directory holding the tracker/sim/reference executables")
    ap.add_argument("--timeout", type=float, default=0.0, help="wall s before giving up (default: generous)")
    return ap


def _command(name: str, exe_dir: Path | None) -> list[str]:
    if exe_dir is not None and (exe_dir / name).is_file():
        return [str(exe_dir / name)]
    return [sys.executable, "-m", MODULES[name]]


def _params(d: dict) -> list[str]:
    out = []
    for k, v in d.items():
        if isinstance(v, bool):
            v = "true" if v else "false"
        elif isinstance(v, (list, tuple)):
            v = "[" + ",".join(repr(float(a)) for a in v) + "]"
        elif isinstance(v, str):
            v = "'" + v.replace("'", "''") + "'"  # a YAML string, also when empty or numeric-looking
        out += ["-p", f"{k}:={v}"]
    return out


def stop_process(proc: subprocess.Popen, timeout: float = 15.0, sig=signal.SIGINT):
    """`sig` (SIGINT), wait up to `timeout` s, then SIGUSR1 (every node executable prints all its threads' Python
    stacks on it, into its log: where it hung) and SIGKILL a second later; returns the exit code."""
    if proc.poll() is None:
        proc.send_signal(sig)
        try:
            proc.wait(timeout)
        except subprocess.TimeoutExpired:
            proc.send_signal(signal.SIGUSR1)
            try:
                proc.wait(1.0)
            except subprocess.TimeoutExpired:
                pass
            proc.kill()
            proc.wait()
    return proc.returncode


# The recorder is stopped first. Stopping it after the sim and tracker (so that an interrupted flight's bag
# would hold everything they published) was tried on 2026-12-16: the recorder then missed rclpy's SIGINT
# shutdown — killed after 15 s in 2 of ~40 CI flights, and every time in a SIGTERMed realtime flight, with
# an empty, unfinalised bag. Cause not isolated; so an interrupted flight's bag ends when the recorder
# stopped (the last fraction of a second the other processes ran is not in it).
STOP_ORDER = ("recorder", "reference", "tracker", "sim")


def stop_all(procs: dict, timeout: float = 15.0, sig=signal.SIGINT) -> dict:
    """Stop the recorder (STOP_ORDER's first) and wait for it, then the others together: `sig` to all of them at
    once, each waited for up to `timeout` s in STOP_ORDER (then SIGKILL); one after another, each rclpy shutdown
    waited for the previous one's. Returns {name: exit code}.

    A flight that failed is ended with SIGTERM instead: a node still importing (no handler yet) then ends
    without the KeyboardInterrupt traceback SIGINT gives, and a started one shuts down as on SIGINT (rclpy)."""
    first, rest = STOP_ORDER[0], [name for name in STOP_ORDER[1:] if name in procs]
    codes = {first: stop_process(procs[first], timeout, sig)} if first in procs else {}
    for name in rest:
        if procs[name].poll() is None:
            procs[name].send_signal(sig)
    codes.update({name: stop_process(procs[name], timeout, sig) for name in rest})  # signalled: waits, kills
    return codes


def tracker_parameters(args) -> dict:
    """The tracker's parameters for this flight, as closed_loop passes them (-p rules; --tracker-param last)."""
    p = {"system": args.system, "controller": args.controller, "variant": args.variant, "policy": args.policy,
         "use_sim_time": True}
    if args.lockstep:
        # wall-clock gaps in lockstep are scheduling stalls of these processes, not lost odometry: generous
        # timeouts keep loaded-machine flights deterministic while a real hang still shows
        p["stale_timeout"] = 10.0
    return p


def check_tracker(args):
    """The tracker's own start-up check (tracker/startup.py) on the parameters this flight would give it, so a
    configuration the tracker refuses fails here, before any process starts (ValueError: 'tracker would refuse
    this configuration: ...')."""

    values = tracker_parameters(args)
    for item in args.tracker_param:  # NAME:=VALUE, typed as rcl types it; later rules win, as in rcl
        name, _, text = item.partition(":=")
        values[name.strip()] = parse_parameter_value(text)
    try:
        check_tracker_parameters(values)
    except StartupError as exc:
        raise ValueError(f"tracker would refuse this configuration: {exc}") from None


def remove_empty_bag(bag: Path) -> bool:
    """Delete `bag` when it holds no message (a flight that never started: a recorder stopped or killed before the
    first message leaves a bag that only blocks the same --bag next time). Only the bag's own files
    (metadata.yaml, *.mcap) are removed, and the directory if that empties it. True when removed."""

    if not bag.is_dir():
        return False
    mcaps = sorted(bag.glob("*.mcap"))
    for f in mcaps:
        if f.stat().st_size == 0:
            continue
        try:
            if recover_mcap(f)[2].messages:
                return False
        except Exception:  # damaged beyond reading: keep it for a person to look at
            return False
    for f in mcaps + [bag / "metadata.yaml"]:
        f.unlink(missing_ok=True)
    try:
        bag.rmdir()
    except OSError:  # something else is in there: not ours to delete
        return False
    return True


def check_args(args):
    """ValueError naming the first option that cannot fly, before any process starts (main: exit 2).

    Also fixes args.bag to the default path when it is empty, so the flight writes where this checked.
    """
    def finite(*values):
        return all(math.isfinite(v) for v in values)

    if args.system not in system_names():
        raise ValueError(f"--system: unknown system {args.system!r}; known systems: {', '.join(system_names())}")
    if not (finite(args.duration) and args.duration > 0):
        raise ValueError(f"--duration must be a finite number of seconds > 0, got {args.duration}")
    rtf = args.real_time_factor
    if rtf is not None and not (finite(rtf) and (rtf > 0 or (rtf == 0 and args.lockstep))):
        raise ValueError(f"--real-time-factor must be finite and > 0 (0 = unthrottled, with --lockstep only), "
                         f"got {rtf}")
    if not (finite(args.timeout) and args.timeout >= 0):
        raise ValueError(f"--timeout must be finite and >= 0 (0 = generous default), got {args.timeout}")
    if not finite(*args.offset):
        raise ValueError(f"--offset must be finite, got {args.offset}")
    for flag, items in (("--sim-param", args.sim_param), ("--tracker-param", args.tracker_param)):
        for item in items:
            name, sep, _ = item.partition(":=")
            if not sep or not name.strip() or " " in name.strip():
                raise ValueError(f"{flag} {item!r}: expected NAME:=VALUE (e.g. noise_position_std:=0.01)")
    if args.plant not in ("", "nominal"):
        # lazy: imports jax (start-up time of this module)
        from ..plants import load_plant
        # lazy: imports jax (start-up time of this module)
        from ..systems import make_system

        try:
            load_plant(args.plant, make_system(args.system))
        except ValueError as exc:
            raise ValueError(f"--plant: {exc}") from None
        if Path(args.plant).is_file():
            args.plant = str(Path(args.plant).resolve())  # a file: absolute, for the sim process
    if args.policy and args.controller != "policy":
        raise ValueError(f"--policy applies only to the learned controller, not --controller {args.controller}")
    if args.exe_dir:
        missing = [name for name in MODULES if not (Path(args.exe_dir) / name).is_file()]
        if missing:
            raise ValueError(f"--exe-dir {args.exe_dir}: no {', '.join(missing)} executable there")
    if args.reference_file:
        # lazy: imports jax (start-up time of this module)
        from ..references import load_reference_csv
        from ..systems import make_system

        try:  # the reference node would fail the same way, after every process had started
            load_reference_csv(make_system(args.system), args.reference_file)
        except OSError as exc:
            raise ValueError(f"--reference-file {args.reference_file}: {exc.strerror}") from None
    check_tracker(args)  # everything the tracker would refuse (policy, controller, parameters), before it starts
    if not args.bag:
        stamp = time.strftime("%Y%m%d-%H%M%S")
        args.bag = str(Path("runs") / "bags" / f"{args.system}-{stamp}-{os.getpid()}")

    bag = Path(args.bag)
    if bag.exists():
        raise ValueError(f"--bag {bag}: exists already; choose another (a bag is never overwritten)")
    check_output_dir("--bag", bag)  # ConfigError (a ValueError): creates nothing
    if args.json:
        check_output_file("--json", args.json)


def fly(args) -> dict:
    """Run one flight; returns the summary (raises RuntimeError with the logs' tails on failure).

    `check_args(args)` first: it validates the options and sets the bag path."""
    bag = Path(args.bag)
    if bag.exists():
        raise RuntimeError(f"bag directory {bag} exists already; choose another --bag")
    logdir = bag.parent / (bag.name + ".logs")
    logdir.mkdir(parents=True, exist_ok=True)
    stats_file = logdir / "sim_stats.json"
    here = Path(sys.argv[0]).resolve().parent
    exe_dir = Path(args.exe_dir) if args.exe_dir else (here if (here / "tracker").is_file() else None)
    rtf = args.real_time_factor if args.real_time_factor is not None else (0.0 if args.lockstep else 1.0)
    sim_time = {"use_sim_time": True}

    sim_p = {"system": args.system, "lockstep": args.lockstep, "real_time_factor": rtf,
             "duration": args.duration, "seed": args.seed, "initial_offset": list(args.offset),
             "stats_file": str(stats_file), "plant": args.plant,
             # odom reaches tracker and recorder, /clock the tracker's and recorder's sim-time clocks and the
             # recorder's bag, commands reach sim and recorder, before step 0
             "min_subscribers": 2, "min_clock_subscribers": 3, "min_command_subscribers": 2,
             "wait_for_tracker": True}  # the first odometry must not beat the reference to the tracker
    ref_p = {"system": args.system, "seed": args.seed, "duration": args.duration, "start_time": 0.0,
             "file": args.reference_file}
    trk_p = tracker_parameters(args)  # what check_args checked with the tracker's own check
    if args.lockstep:
        sim_p["lockstep_timeout"] = 10.0  # as the tracker's stale_timeout (tracker_parameters)

    def extra(items):
        return [a for item in items for a in ("-p", item)]

    cmds = {
        # the recorder subscribes to odom (which the sim waits for) only once it holds the reference
        "recorder": [sys.executable, "-m", "eqtrack_ros.ros.recorder", str(bag), "--system", args.system,
                     "--start-after", "reference", "--ros-args", *_params(sim_time)],
        "reference": _command("reference", exe_dir) + ["--ros-args", *_params(ref_p)],
        "tracker": _command("tracker", exe_dir) + ["--ros-args", *_params(trk_p), *extra(args.tracker_param)],
        "sim": _command("sim", exe_dir) + ["--ros-args", *_params(sim_p), *extra(args.sim_param)],
    }
    procs, logs = {}, {}
    # a lockstep flight wakes every process per step: there the LeanExecutor pays (docs/reliability.md), for the
    # tracker too (whose own default is rclpy's executor); an explicit $EQTRACK_EXECUTOR wins
    # and participants announce themselves every 0.25 s (flight_discovery_env), unless the user set a DDS profile
    child_env = flight_discovery_env({**os.environ, "EQTRACK_EXECUTOR": os.environ.get("EQTRACK_EXECUTOR") or "lean"})
    t0 = time.monotonic()

    failed = None
    try:
        for name, cmd in cmds.items():
            logs[name] = open(logdir / f"{name}.log", "w")
            # die_with_parent: a closed_loop killed with SIGKILL (no code of it runs) takes its children along
            # (PR_SET_PDEATHSIG; Popen runs in the main thread, whose exit is what the kernel watches). Their own
            # process group: a terminal's Ctrl-C reaches closed_loop only, which stops them in STOP_ORDER.
            procs[name] = subprocess.Popen(cmd, stdout=logs[name], stderr=subprocess.STDOUT, stdin=subprocess.DEVNULL,
                                           preexec_fn=die_with_parent(), process_group=0, env=child_env)
        budget = args.timeout or (120.0 + (args.duration / rtf if rtf > 0 else args.duration))
        while procs["sim"].poll() is None:
            for name in ("tracker", "reference", "recorder"):
                if procs[name].poll() is not None:
                    failed = name
                    raise RuntimeError(f"{name} exited early with code {procs[name].returncode}")
            if time.monotonic() - t0 > budget:
                raise RuntimeError(f"flight did not finish within {budget:.0f} s")
            time.sleep(0.05)
        if procs["sim"].returncode != 0:
            failed = "sim"
            raise RuntimeError(f"sim exited with code {procs['sim'].returncode}")
        time.sleep(0.5)  # let the last command and diagnostics reach the recorder
    except RuntimeError as exc:
        stop_all(procs, 5.0, signal.SIGTERM)
        for fh in logs.values():
            fh.flush()
        removed = remove_empty_bag(bag)
        note = f"\n(no message was recorded: the empty bag {bag} was removed)" if removed else ""
        raise RuntimeError(f"{exc}{note}\n" + _tails(logdir, first=failed)) from None
    finally:  # also on SIGINT/SIGTERM (KeyboardInterrupt / SystemExit): the bag is finalised
        codes = stop_all(procs)
        for fh in logs.values():
            fh.close()
        if failed is None and sys.exc_info()[0] is not None:  # interrupted: a flight that never started
            remove_empty_bag(bag)  # leaves no bag (not a 0-message bag, nor an unfinished .mcap)
    wall = time.monotonic() - t0
    bad = {n: c for n, c in codes.items() if c not in (0, -signal.SIGINT)}
    warnings = []
    for name in ("reference", "tracker"):
        # Neither holds data of a finished flight (the recorder has the reference and every command; the sim's
        # statistics are written): on a loaded machine each has been seen, rarely, not to return from rclpy's
        # SIGINT shutdown within 15 s (the tracker once in CI, 2026-12-18). It is then killed, its log holds
        # every thread's stack (stop_process), and the summary says so instead of discarding a complete,
        # finalised flight. The sim and the recorder failing to stop is still an error.
        if name in bad and stats_file.exists():
            warnings.append(f"{name} did not stop on SIGINT within 15 s (exit {bad.pop(name)}); killed, its stacks "
                            f"are in {logdir / (name + '.log')}")
            print(f"closed_loop: warning: {warnings[-1]}", file=sys.stderr)
    if bad:
        raise RuntimeError(f"processes did not exit cleanly: {bad}\n" + _tails(logdir))
    stats = json.loads(stats_file.read_text())
    summary = summarize(args.system, bag, stats)
    summary.update({"warnings": warnings,
                    "controller": args.controller if args.controller != "policy" else _policy_name(logdir),
                    "process_wall_s": wall, "lockstep": args.lockstep,
                    "dds_profile": dds_profile(child_env),
                    "executables": {name: cmd[0] if len(cmd) < 3 or cmd[1] != "-m" else cmd[2]
                                    for name, cmd in cmds.items()}})
    # lazy: imports jax (start-up time of this module)
    from ..evaluation.protocol import json_safe

    return json_safe(summary)


def _policy_name(logdir: Path) -> str:
    for line in (logdir / "tracker.log").read_text().splitlines():
        if "tracking with " in line:
            return line.split("tracking with ", 1)[1].split(" on ", 1)[0]  # "policy:<system>/<variant>"
    return "policy"


def _tails(logdir: Path, n: int = 25, first: str | None = None) -> str:
    """The last `n` lines of every process's log; `first` (the process that failed) first, so its own error
    is what one reads first."""
    out = []
    files = sorted(logdir.glob("*.log"), key=lambda f: (f.stem != first, f.name))
    for f in files:
        lines = f.read_text(errors="replace").splitlines()[-n:]
        out.append(f"--- {f.name} ---\n" + "\n".join(lines))
    return "\n".join(out)


def summarize(system_name: str, bag: Path, stats: dict) -> dict:
    # lazy: imports jax (start-up time of this module)
    from ..evaluation.metrics import odometry_errors, one_trajectory, trajectory_rms
    from ..systems import make_system

    system = make_system(system_name)
    flight = read_flight(bag)
    rms = trajectory_rms(system, *odometry_errors(system, flight.odometry, flight.reference))

    # failsafe episodes during the flight: the tracker going stale after the sim's last step is not one
    final = max((int(d["accepted"]) for d in flight.diagnostics if "accepted" in d), default=0)
    during = [d for d in flight.diagnostics if "accepted" in d and int(d["accepted"]) < final]
    failsafe = max((int(d["failsafe_count"]) for d in during), default=0)
    after = max((int(d.get("failsafe_count", 0)) for d in flight.diagnostics), default=0) > failsafe
    return {
        "system": system_name,
        "trajectories": 1,
        "seeds": 1,
        "rms": one_trajectory(rms["rms"]),
        "rms_settled": one_trajectory(rms["rms_settled"]),
        "latency_ms": {k: stats["latency_ms"][k] for k in ("p50", "p99", "max")},
        "wall_s": stats["wall_s"],
        "sim_s": stats["sim_s"],
        "real_time_factor": stats["real_time_factor"],
        "steps": stats["steps"],
        "lockstep_timeouts": stats["lockstep_timeouts"],
        "failsafe_count": failsafe,
        "failsafe_after_end": after,
        "bag": str(bag),
        "messages": flight.counts,
    }


def summary_table(summary: dict, png=None, json_path=None) -> str:
    """A person's view of the summary: RMS errors (full and settled), latency, failsafes, where the files are."""
    # lazy: imports jax (start-up time of this module)
    from ..evaluation.metrics import SETTLE_S

    def cell(block, key):
        v = (summary.get(block) or {}).get(key)
        v = v.get("mean") if isinstance(v, dict) else v
        return "-" if v is None else f"{v:.3g}"

    rows = [("position [cm]", "position_cm"), ("velocity [cm/s]", "velocity_cm_s"),
            ("attitude [rad]", "rotation_rad"), ("rates [rad/s]", "angular_velocity_rad_s")]
    lat = summary.get("latency_ms") or {}
    fmt = lambda v: "-" if v is None else f"{v:.2f}"  # noqa: E731
    lines = [f"{summary.get('system')} with {summary.get('controller')}: {summary.get('sim_s', 0):.1f} s sim in "
             f"{summary.get('wall_s', 0):.1f} s wall ({summary.get('steps')} steps)",
             f"  {'RMS error':<16} {'full':>9} {'settled':>9}   (settled: after the first {SETTLE_S:g} s)"]
    lines += [f"  {name:<16} {cell('rms', key):>9} {cell('rms_settled', key):>9}" for name, key in rows
              if key in (summary.get("rms") or {})]
    lines += [f"  latency odom->command [ms]: p50 {fmt(lat.get('p50'))}, p99 {fmt(lat.get('p99'))}",
              f"  failsafes: {summary.get('failsafe_count', 0)}"
              + (" (and one after the end)" if summary.get("failsafe_after_end") else "")
              + (f"; lockstep timeouts: {summary['lockstep_timeouts']}" if summary.get("lockstep_timeouts") else ""),
              f"  bag: {summary.get('bag')}"]
    if png is not None:
        lines.append(f"  plot: {png}")
    if json_path:
        lines.append(f"  summary JSON: {json_path}")
    lines += [f"  warning: {w}" for w in summary.get("warnings") or []]
    return "\n".join(lines)


def main(argv=None) -> int:
    args = build_parser().parse_args(argv)
    # SIGTERM (a `timeout`, a CI runner) unwinds like SIGINT, so fly()'s cleanup stops the four processes
    # instead of leaving them running
    signal.signal(signal.SIGTERM, lambda signum, frame: sys.exit(128 + signum))
    # started in the background by a non-interactive shell (`closed_loop ... &` in a script), a process inherits
    # SIGINT ignored, and Python then installs no KeyboardInterrupt handler: SIGINT must still stop the flight and
    # finalise the bag, so take it back (found by a fresh-clone test run started that way, 2026-12-22)
    if signal.getsignal(signal.SIGINT) is signal.SIG_IGN:
        signal.signal(signal.SIGINT, signal.default_int_handler)

    try:  # the nodes inherit these settings; a bad one would stop each of them, so say it once, here
        settings = process_settings()
    except ValueError as exc:
        print(f"closed_loop: error: {exc}", file=sys.stderr)
        return 2
    enable_compile_cache()  # the summary's jitted metric code
    try:
        check_args(args)
    except ValueError as exc:  # also references' ConfigError (a malformed or infeasible --reference-file)
        print(f"closed_loop: error: {exc}", file=sys.stderr)
        return 2
    try:
        summary = fly(args)
        summary["process_settings"] = settings  # what the timings were measured with
    except RuntimeError as exc:
        print(f"closed_loop: error: {exc}", file=sys.stderr)
        return 1
    except KeyboardInterrupt:  # the processes are stopped and the bag finalised (fly's cleanup)
        print("closed_loop: interrupted; processes stopped, the bag holds the flight so far", file=sys.stderr)
        return 130
    # lazy: imports jax (start-up time of this module)
    from ..evaluation.protocol import json_safe

    text = json.dumps(json_safe(summary), indent=2, allow_nan=False)
    png = None
    if args.plot:

        try:
            png, _ = plot_bags([summary["bag"]])
        except Exception as exc:  # the flight and its summary stand; only the picture is missing
            print(f"closed_loop: warning: no plot: {exc}", file=sys.stderr)
    print(summary_table(summary, png=png, json_path=args.json or None))
    if args.json:
        Path(args.json).parent.mkdir(parents=True, exist_ok=True)
        Path(args.json).write_text(text + "\n")
    return 0


if __name__ == "__main__":
    sys.exit(main())
