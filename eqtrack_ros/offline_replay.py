"""Offline replay of a recorded flight: recompute the tracker's commands and compare (no rclpy).

For each recorded odometry message, in the order the recorder logged it (a reference logged at the
same time is applied first), the same `tracker.core.TrackerCore` the node runs computes the command;
recomputed and recorded commands are paired by the odometry stamp they answer (commands carry it) and
compared per channel (max and RMS of the difference). With the policy that flew, they agree to float
round-off; with another policy or code change the report is the regression check. Also reported: the
recorded flight's tracking errors (evaluation/metrics.py, `rms` / `rms_settled` as `eqtrack evaluate`) and the
latency the tracker recorded in its diagnostics.
"""

from __future__ import annotations

import math
from pathlib import Path

import numpy as np

from .bags.flight import WRENCH_CHANNELS, RecordedFlight, load_flight
from .bags.reader import BagError, open_bag
from .config import ConfigError
from .policy import default_policy_path, deployed_default, load_policy, shipped_policy_files


def shipped_policy_with_digest(system_name: str, variant: str, digest: str):
    """The shipped policy file of `variant` whose weights digest (Policy.digest) is `digest`, or None: the
    deployed default and the variant's best-seed file first, then its shipped seeds."""
    candidates = []
    deployed = deployed_default(system_name)
    if deployed is not None and deployed.variant == variant:
        candidates.append(deployed.policy_path)
    candidates += shipped_policy_files(system_name, variant)
    seen = set()
    for path in candidates:
        if path in seen:
            continue
        seen.add(path)
        try:
            if load_policy(path).digest == digest:
                return path
        except ConfigError:
            continue  # a broken or foreign file is not the one that flew
    return None


def flight_controller(flight: RecordedFlight, policy: str = "", controller: str = ""):
    """(system, Controller, description): --policy / --controller, else what the diagnostics say flew."""
    # lazy: imports jax (start-up time of this module)
    from .tracker.core import make_tracker_controller

    if policy and controller:
        raise ConfigError("give either --policy or --controller, not both")
    if policy:
        system, ctrl = make_tracker_controller(flight.system_name, "policy", policy=policy)
        return system, ctrl, f"{ctrl.name} ({policy})"
    name = controller or flight.controller_name
    if not name:
        raise BagError(f"{flight.bag.path}: the bag records no tracker diagnostics naming the controller; "
                       f"pass --policy FILE or --controller NAME")
    if name.startswith("policy:"):
        variant = name.split("/", 1)[1] if "/" in name else ""
        if flight.policy_digest and not controller:  # the very file that flew, among the shipped ones
            path = shipped_policy_with_digest(flight.system_name, variant, flight.policy_digest)
            if path is None:
                raise BagError(f"{flight.bag.path}: the flight's policy ({name}, weights digest "
                               f"{flight.policy_digest}) is none of the shipped policies of {flight.system_name}; "
                               f"pass the file that flew with --policy FILE")
            system, ctrl = make_tracker_controller(flight.system_name, "policy", policy=str(path))
            return system, ctrl, f"{ctrl.name} (shipped {path}, the file that flew)"
        system, ctrl = make_tracker_controller(flight.system_name, "policy", variant=variant)
        return system, ctrl, f"{ctrl.name} (shipped {default_policy_path(flight.system_name, variant)})"
    system, ctrl = make_tracker_controller(flight.system_name, name)
    return system, ctrl, ctrl.name


def recompute(system, controller, flight: RecordedFlight):
    """TrackerCore's command for every recorded odometry message: list of (Odometry, Command or None).

    The input checks are the recorded tracker's (its diagnostics' `config.*` values); a bag without them
    gets the first odometry's frame ids and the default tolerances. Staleness does not apply offline."""
    # lazy: imports jax (start-up time of this module)
    from .tracker.core import RuntimeConfig, TrackerCore, replayed_config

    first = flight.odometry[0]
    checks = replayed_config(flight.diagnostics) or {"world_frame": first.frame_id,
                                                      "body_frame": first.child_frame_id}
    core = TrackerCore(system, controller, RuntimeConfig(stale_timeout=math.inf, **checks))
    # reference before odometry at equal log times: the sim starts only once the reference is out
    events = sorted([(t, 0, i) for i, t in enumerate(flight.reference_log_ns)]
                    + [(t, 1, i) for i, t in enumerate(flight.odometry_log_ns)])
    out = []
    for t, kind, i in events:
        if kind == 0:
            core.set_reference(flight.references[i])
        else:
            odom = flight.odometry[i]
            cmd, _ = core.on_odometry(odom, t * 1e-9)
            out.append((odom, cmd))
    return out, core


def recorded_commands(flight: RecordedFlight):
    """{stamp_ns: (log_ns, u or None, torque, force)} of the recorded commands, and notes on pairing.

    Rotor thrusts have no header: the k-th `cmd_rotor_thrusts` is the one published with the k-th
    `cmd_wrench` (the tracker sends them together), so they are paired by order when the counts agree.
    """
    # lazy: imports jax (start-up time of this module)
    from .systems.odometry import wrench_command
    from .systems import make_system

    notes = []
    rotors = None
    system = make_system(flight.system_name)
    if not system.wrench_input:
        if len(flight.rotors) == len(flight.wrench_stamps_ns):
            rotors = flight.rotors
        else:
            notes.append(f"{len(flight.rotors)} rotor messages for {len(flight.wrench_stamps_ns)} wrenches: "
                         "rotors not compared")
    out, duplicates = {}, 0
    for k, (log_ns, stamp, torque, force) in enumerate(zip(flight.wrench_log_ns, flight.wrench_stamps_ns,
                                                            flight.wrench_torque, flight.wrench_force)):
        if stamp in out:
            duplicates += 1  # e.g. a failsafe tick at an odometry stamp: keep the first (the answer)
            continue
        if not system.wrench_input:
            u = rotors[k] if rotors is not None else None
        else:
            u = wrench_command(system, torque, force)
        out[stamp] = (log_ns, u, torque, force)
    return out, duplicates, notes


def _stats(diff) -> dict:
    diff = np.abs(np.asarray(diff, np.float64))
    return {"max_abs": float(diff.max()) if diff.size else float("nan"),
            "rms": float(np.sqrt(np.mean(diff ** 2))) if diff.size else float("nan")}


def compare(system, flight: RecordedFlight, recomputed) -> tuple[dict, dict]:
    """Per-channel max / RMS |recomputed - recorded| over commands paired by stamp; and the series."""
    recorded, duplicates, notes = recorded_commands(flight)
    if system.wrench_input:  # u is the wrench itself: torque and force, or a point mass's force alone
        u_names = WRENCH_CHANNELS if system.has_attitude else WRENCH_CHANNELS[3:]
    else:
        u_names = tuple(f"{system.actuator_label or 'actuator'}_{i}" for i in range(system.action_dim))
    rows = {"t": [], "rec_u": [], "new_u": [], "rec_w": [], "new_w": []}
    modes: dict[str, int] = {}
    unanswered_recorded = unanswered_new = 0
    odom_stamps = set()
    for odom, cmd in recomputed:
        odom_stamps.add(odom.stamp_ns)
        rec = recorded.get(odom.stamp_ns)
        if cmd is None or rec is None:
            unanswered_new += cmd is not None and rec is None
            unanswered_recorded += cmd is None and rec is not None
            continue
        modes[cmd.mode] = modes.get(cmd.mode, 0) + 1
        rows["t"].append(odom.stamp)
        rows["rec_w"].append(np.concatenate([rec[2], rec[3]]))
        rows["new_w"].append(np.concatenate([cmd.torque, cmd.force]))
        if rec[1] is not None:
            rows["rec_u"].append(rec[1])
            rows["new_u"].append(cmd.u)
    series = {k: np.asarray(v, np.float64) for k, v in rows.items()}
    channels = {}
    if len(series["new_u"]):
        for j, name in enumerate(u_names):
            channels[name] = {**_stats(series["new_u"][:, j] - series["rec_u"][:, j]),
                              "recorded_max_abs": float(np.abs(series["rec_u"][:, j]).max())}
    if len(series["new_w"]):
        for j, name in enumerate(WRENCH_CHANNELS):
            if name in channels:
                continue  # a wrench-input system's u is the wrench itself
            channels[name if system.wrench_input else f"wrench.{name}"] = {
                **_stats(series["new_w"][:, j] - series["rec_w"][:, j]),
                "recorded_max_abs": float(np.abs(series["rec_w"][:, j]).max())}
    u_diff = (series["new_u"] - series["rec_u"]) if len(series["new_u"]) else np.zeros((0,))
    report = {
        "compared": len(series["t"]),
        "recorded": len(flight.wrench_stamps_ns),
        "odometry": len(recomputed),
        "recorded_without_recomputed": unanswered_recorded,  # the node answered, TrackerCore rejected
        "recomputed_without_recorded": unanswered_new,  # TrackerCore answered, nothing on the wire
        "recorded_not_answering_odometry": sum(1 for s in recorded if s not in odom_stamps),  # failsafe ticks
        "duplicate_stamps": duplicates,
        "actuator_channels": list(u_names),
        "actuator": _stats(u_diff),
        "channels": channels,
        "modes": modes,
        "notes": notes,
    }
    return report, {**series, "u_names": u_names}


def tracking_errors(system, flight: RecordedFlight):
    """(times, x, x_d) over the odometry inside the (last) reference's span, as closed_loop computes them."""
    # lazy: imports jax (start-up time of this module)
    from .evaluation.metrics import odometry_errors

    return odometry_errors(system, flight.odometry, flight.reference)


def latency(flight: RecordedFlight, recorded) -> dict:
    """The tracker's own odom->command latency (diagnostics, last window and worst), and recorder log delay."""
    keys = ("p50", "p99", "max")
    diag = [d for d in flight.diagnostics if "latency_ms.p50" in d]
    out = {"tracker_ms": None, "tracker_max_ms_over_flight": None, "diagnostics": len(diag)}
    if diag:
        out["tracker_ms"] = {k: float(diag[-1][f"latency_ms.{k}"]) for k in keys}
        out["tracker_max_ms_over_flight"] = max(float(d["latency_ms.max"]) for d in diag)
    delays = [(recorded[o.stamp_ns][0] - t) * 1e-6 for t, o in zip(flight.odometry_log_ns, flight.odometry)
              if o.stamp_ns in recorded]
    if delays:
        d = np.asarray(delays)
        out["log_delay_ms"] = {"p50": float(np.percentile(d, 50)), "p99": float(np.percentile(d, 99)),
                               "max": float(d.max())}
    return out


def replay_offline(path, policy: str = "", controller: str = "", namespace: str | None = None,
                   system_name: str = "", recover: bool = False, plots: str = ""):
    """The offline replay report (a JSON-ready dict) for one bag."""
    # lazy: imports jax (start-up time of this module)
    from .evaluation.metrics import one_trajectory, trajectory_rms

    bag = open_bag(path, recover=recover)
    flight = load_flight(bag, namespace, system_name)
    system, ctrl, described = flight_controller(flight, policy, controller)
    recomputed, core = recompute(system, ctrl, flight)
    commands, series = compare(system, flight, recomputed)
    times, x, x_d = tracking_errors(system, flight)
    rms = trajectory_rms(system, times, x, x_d)
    recorded, _, _ = recorded_commands(flight)
    report = {
        "bag": str(bag.path),
        "system": system.name,
        "namespace": flight.namespace or "/",
        "controller_recorded": flight.controller_name or None,
        "controller": described,
        "recovered": bag.warning,
        # --recover: messages whose payload could not be decoded, skipped (topic, index in topic, log time, error)
        "undecodable": {"count": len(bag.undecodable), "messages": list(bag.undecodable)},
        "messages": flight.counts,
        "commands": commands,
        "trajectories": 1,
        "seeds": 1,
        "rms": one_trajectory(rms["rms"]),
        "rms_settled": one_trajectory(rms["rms_settled"]),
        "latency_ms": latency(flight, recorded),
        "rejected_offline": {k: v for k, v in core.counters.rejected.items() if v},
    }
    if plots:
        report["plots"] = write_plots(system, series, times, x, x_d, Path(plots), bag.path.name)
    return report


def write_plots(system, series, times, x, x_d, out: Path, stem: str) -> list[str]:
    """Recorded vs recomputed commands per channel, and the recorded tracking error over time."""
    # lazy: matplotlib is slow to import; only plotting needs it
    import matplotlib

    matplotlib.use("Agg")
    # lazy: matplotlib is slow to import; only plotting needs it
    import matplotlib.pyplot as plt

    # lazy: imports jax (start-up time of this module)
    from .evaluation.metrics import squared_errors

    out.mkdir(parents=True, exist_ok=True)
    paths = []
    t = series["t"]
    use_u = len(series["new_u"]) > 0
    rec = series["rec_u"] if use_u else series["rec_w"]
    new = series["new_u"] if use_u else series["new_w"]
    names = series["u_names"] if use_u else WRENCH_CHANNELS
    fig, axes = plt.subplots(len(names), 1, figsize=(8, 1.6 * len(names) + 0.8), sharex=True, squeeze=False)
    for j, (ax, name) in enumerate(zip(axes[:, 0], names)):
        ax.plot(t, rec[:, j], lw=2.2, alpha=0.5, label="recorded")
        ax.plot(t, new[:, j], lw=0.9, ls="--", label="recomputed")
        ax.set_ylabel(name, fontsize=8)
    axes[0, 0].legend(fontsize=8, loc="upper right")
    axes[-1, 0].set_xlabel("odometry stamp [s]")
    fig.suptitle(f"{stem} ({system.name}): commands, recorded vs recomputed")
    fig.tight_layout()
    p = out / f"{stem}_commands.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    paths.append(str(p))

    sq = squared_errors(system, x, x_d)
    fig, axes = plt.subplots(len(sq), 1, figsize=(8, 1.8 * len(sq) + 0.8), sharex=True, squeeze=False)
    for ax, (k, v) in zip(axes[:, 0], sq.items()):
        ax.plot(times, np.sqrt(v), lw=1.0)
        ax.set_ylabel(k, fontsize=8)
    axes[-1, 0].set_xlabel("odometry stamp [s]")
    fig.suptitle(f"{stem} ({system.name}): tracking error of the recorded flight")
    fig.tight_layout()
    p = out / f"{stem}_tracking_error.png"
    fig.savefig(p, dpi=100)
    plt.close(fig)
    paths.append(str(p))
    return paths


def format_report(r: dict) -> str:
    """A short human summary of the offline replay report."""
    c = r["commands"]
    lines = [f"{r['bag']}: {r['system']} ({r['namespace']}), recorded controller {r['controller_recorded']}, "
             f"recomputed with {r['controller']}"]
    if r["recovered"]:
        lines.append(f"  recovered: {r['recovered']}")
    skipped = r.get("undecodable", {}).get("messages", [])
    if skipped:
        lines.append(f"  undecodable messages skipped: {len(skipped)}")
        for u in skipped[:10]:
            lines.append(f"    {u['topic']} message {u['index']} at log time {u['log_time_ns'] * 1e-9:.3f} s: {u['error']}")
        if len(skipped) > 10:
            lines.append(f"    ... and {len(skipped) - 10} more (all in the JSON report)")
    lines.append(f"  commands: {c['compared']} compared of {c['recorded']} recorded / {c['odometry']} odometry; "
                 f"actuator max |diff| {c['actuator']['max_abs']:.3g}, RMS {c['actuator']['rms']:.3g}")
    for name, s in c["channels"].items():
        lines.append(f"    {name:18s} max {s['max_abs']:.3g}  rms {s['rms']:.3g}  (recorded |max| {s['recorded_max_abs']:.3g})")
    for k in ("recorded_without_recomputed", "recomputed_without_recorded", "recorded_not_answering_odometry",
              "duplicate_stamps"):
        if c[k]:
            lines.append(f"    {k}: {c[k]}")
    for note in c["notes"]:
        lines.append(f"    note: {note}")
    cells = ", ".join(f"{k} {v['mean']:.4g}" for k, v in r["rms"].items() if v["mean"] is not None)
    lines.append(f"  tracking RMS (full horizon): {cells}")
    lat = r["latency_ms"]
    if lat["tracker_ms"]:
        lines.append("  tracker latency ms: " + ", ".join(f"{k} {v:.3f}" for k, v in lat["tracker_ms"].items())
                     + f" (worst over flight {lat['tracker_max_ms_over_flight']:.3f})")
    return "\n".join(lines)
