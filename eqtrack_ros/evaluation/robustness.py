"""`eqtrack robustness`: the `eqtrack evaluate` protocol on plants that differ from the training model.

For one system: the named plant sets (nominal, realistic, stress) and one-axis sweeps (AXES below: every
other term nominal), each rolled out with exactly evaluate's protocol (same references, initial states,
JSON fields rms / rms_settled / diverged) for a learned controller (default: the shipped full-reduction
policy, all its shipped training seeds when present) and the system's analytic controller, side by side.
The divergence-free range of an axis is the widest interval of its values around the nominal one (1x /
0) in which no rollout diverged. Plot: settled position RMS and divergence count vs each axis.

Sweep axes (value -> plant term; docs/robustness.md):
  mass     mass_scale s_m                                   0.7 0.85 1 1.15 1.3 1.5
  inertia  inertia_scale (s, s, s)   (rigid bodies)         0.7 0.85 1 1.15 1.3 1.5
  lag      actuator_time_constant tau [s], every actuator   0 0.01 0.02 0.05 0.1 0.2
  drag     [1/s] quadrotor: rotor_drag (d, d); else linear_drag = d m (an acceleration -d V)
                                                            0 0.1 0.25 0.45 0.7 1.0
  delay    command_delay [control periods]                  0 0.5 1 1.5 2 3
  noise    odometry noise scale s: position s [m], velocity 5 s [m/s], attitude 2 s [rad] and
           angular velocity 10 s [rad/s] (rigid bodies)     0 0.0005 0.001 0.003 0.01 0.03
  wind     constant world force along x = a m [N], a [m/s^2]: WIND_ACCEL[system] (per system: each one's
           force authority differs by 100x)
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass
from pathlib import Path

import numpy as np

from ..plants import OdometryNoise, PlantModel, load_plant, plant_set_names
from ..config import ConfigError
from ..controllers import make_controller
from . import protocol as evaluate
from ..policy import load_policy
from ..variants import full_reduction
from ..policy import default_policy_path

AXIS_VALUES = {
    "mass": (0.7, 0.85, 1.0, 1.15, 1.3, 1.5),
    "inertia": (0.7, 0.85, 1.0, 1.15, 1.3, 1.5),
    "lag": (0.0, 0.01, 0.02, 0.05, 0.1, 0.2),
    "drag": (0.0, 0.1, 0.25, 0.45, 0.7, 1.0),
    "delay": (0.0, 0.5, 1.0, 1.5, 2.0, 3.0),
    "noise": (0.0, 0.0005, 0.001, 0.003, 0.01, 0.03),
    "wind": None,  # per system: WIND_ACCEL
}
WIND_ACCEL = {
    "particle": (0.0, 0.05, 0.1, 0.2, 0.4, 0.8),  # |u| <= 1 N on 1 kg
    "astrobee": (0.0, 0.002, 0.005, 0.01, 0.02, 0.04),  # a few tenths of a N on 9.58 kg
    "quadrotor": (0.0, 0.25, 0.5, 1.0, 2.0, 4.0),
}
AXIS_UNITS = {"mass": "× m", "inertia": "× J", "lag": "τ [s]", "drag": "d [1/s]", "delay": "periods",
              "noise": "σ_r [m]", "wind": "a [m/s²]"}
AXES = tuple(AXIS_VALUES)
SETS = ("nominal", "realistic", "stress")
NOMINAL_VALUE = {"mass": 1.0, "inertia": 1.0}  # others: 0


def axes_for(system) -> tuple[str, ...]:
    """The axes that apply to `system` (inertia: rigid bodies only)."""
    return tuple(a for a in AXES if system.has_attitude or a != "inertia")


def axis_values(system, axis: str) -> tuple[float, ...]:
    return WIND_ACCEL[system.name] if axis == "wind" else AXIS_VALUES[axis]


def axis_model(system, axis: str, value: float) -> PlantModel:
    """The plant of one sweep point: `axis` at `value`, every other term nominal."""
    v = float(value)
    if axis == "mass":
        return PlantModel(mass_scale=v)
    if axis == "inertia":
        return PlantModel(inertia_scale=(v, v, v))
    if axis == "lag":
        return PlantModel(actuator_time_constant=(v,))
    if axis == "drag":
        if system.name == "quadrotor":
            return PlantModel(rotor_drag=(v, v))
        return PlantModel(linear_drag=v * system.profile.physical.mass)
    if axis == "delay":
        return PlantModel(command_delay=v)
    if axis == "noise":
        rigid = system.has_attitude
        return PlantModel(odometry_noise=OdometryNoise(position=v, velocity=5 * v, attitude=2 * v if rigid else 0.0,
                                                       angular_velocity=10 * v if rigid else 0.0))
    if axis == "wind":
        return PlantModel(wind_force=(v * system.profile.physical.mass, 0.0, 0.0))

    raise ConfigError(f"unknown sweep axis '{axis}'; known: {', '.join(AXES)}")


@dataclass
class Contender:
    """One controller of the comparison: label, kind ('learned'/'analytic') and evaluate(plant) -> Evaluation."""

    label: str
    kind: str
    evaluate: object
    source: str = ""


def learned(system, variant=None, policy=None, best_seed=False, label=None, **protocol) -> Contender:
    """The learned controller: --policy FILE, or the variant's shipped seeds (policies/<system>/<variant>/)
    when present and not best_seed, else its shipped best-seed file; default variant: the full reduction."""

    variant = variant or (None if policy else full_reduction(system.name))
    if policy:
        paths = [Path(policy)]
    else:
        d = None if best_seed else evaluate.shipped_seed_dir(system.name, variant)
        paths = evaluate.seed_policy_paths(d) if d else [default_policy_path(system.name, variant)]

    load_policy(paths[0], system)  # a missing/broken policy: an error now, before any rollout
    label = label or f"policy:{variant or Path(policy).stem}"
    src = ", ".join(evaluate.display_path(p) for p in paths[:1]) + (f" (+{len(paths) - 1} seeds)" if len(paths) > 1 else "")
    return Contender(label, "learned",
                     lambda plant: evaluate.evaluate_policies(system, paths, variant=variant, plant=plant, **protocol),
                     src)


def analytic(system, controller=None, **protocol) -> Contender:

    ctrl = make_controller(system, controller)
    return Contender(ctrl.name, "analytic", lambda plant: evaluate.evaluate_controller(ctrl, plant=plant, **protocol),
                     ctrl.name)


def _result(ev) -> dict:
    out = ev.summary(timings=False)
    return {"rms": out["rms"], "rms_settled": out["rms_settled"], "diverged": out["diverged"],
            "rollouts": out["trajectories"] * out["seeds"]}


def divergence_free_range(values, diverged, nominal) -> list | None:
    """[lo, hi]: the widest run of consecutive sweep values containing `nominal` with no divergence (None when
    the nominal point itself diverged)."""
    values = list(values)
    i = min(range(len(values)), key=lambda j: abs(values[j] - nominal))
    if diverged[i]:
        return None
    lo = hi = i
    while lo > 0 and not diverged[lo - 1]:
        lo -= 1
    while hi < len(values) - 1 and not diverged[hi + 1]:
        hi += 1
    return [values[lo], values[hi]]


def run(system, contenders, axes=None, sets=SETS, log=print) -> dict:
    """Every set and sweep point for every contender; the JSON object `eqtrack robustness` writes."""
    axes = tuple(axes_for(system) if axes is None else axes)
    t0 = time.perf_counter()
    out = {"system": system.name,
           "controllers": {c.label: {"kind": c.kind, "source": c.source} for c in contenders},
           "sets": {}, "sweeps": {}, "divergence_free": {}}
    protocol = None
    for name in sets:
        out["sets"][name] = {}
        for c in contenders:
            ev = c.evaluate(name)
            protocol = protocol or {k: v for k, v in ev.summary(timings=False)["protocol"].items() if k != "plant"}
            out["sets"][name][c.label] = _result(ev)
            log(f"  {system.name} {name:9s} {c.label:18s} {_line(out['sets'][name][c.label])}")
    for axis in axes:
        values = axis_values(system, axis)
        sweep = {"values": list(values), "unit": AXIS_UNITS[axis], "results": {}}
        for c in contenders:
            rows = []
            for v in values:
                ev = c.evaluate(axis_model(system, axis, v))
                protocol = protocol or {k: v for k, v in ev.summary(timings=False)["protocol"].items() if k != "plant"}
                rows.append(_result(ev))
                log(f"  {system.name} {axis}={v:<8g} {c.label:18s} {_line(rows[-1])}")
            sweep["results"][c.label] = rows
        out["sweeps"][axis] = sweep
        out["divergence_free"][axis] = {
            c: divergence_free_range(values, [r["diverged"] > 0 for r in rows], NOMINAL_VALUE.get(axis, 0.0))
            for c, rows in sweep["results"].items()}
    out["protocol"] = protocol or {}
    out["wall_s"] = time.perf_counter() - t0
    return out


def _fmt(v, d=3):
    return "nan" if v is None or not math.isfinite(v) else f"{v:.{d}g}"


def _line(r) -> str:
    return (f"rms {_fmt(r['rms']['position_cm']['mean'])} cm, settled {_fmt(r['rms_settled']['position_cm']['mean'])}"
            f" cm, diverged {r['diverged']}/{r['rollouts']}")


def plot(result: dict, path) -> Path:
    """Settled position RMS (log, solid) and divergence count (dashed, right axis) vs each axis, per controller."""
    # lazy: matplotlib only when a figure is drawn
    import matplotlib

    matplotlib.use("Agg")
    # lazy: matplotlib only when a figure is drawn
    import matplotlib.pyplot as plt

    axes = list(result["sweeps"])
    ncol = min(4, max(1, len(axes)))
    nrow = max(1, math.ceil(len(axes) / ncol))
    fig, grid = plt.subplots(nrow, ncol, figsize=(3.2 * ncol, 2.5 * nrow), dpi=80, squeeze=False)
    for ax in grid.ravel()[len(axes):]:
        ax.set_visible(False)
    for ax, axis in zip(grid.ravel(), axes):
        sw = result["sweeps"][axis]
        twin = ax.twinx()
        for i, (label, rows) in enumerate(sw["results"].items()):
            y = [r["rms_settled"]["position_cm"]["mean"] for r in rows]
            y = [np.nan if v is None else v for v in y]
            (line,) = ax.plot(sw["values"], y, "o-", ms=3, lw=1.0, label=label)
            twin.plot(sw["values"], [r["diverged"] for r in rows], "--", color=line.get_color(), lw=0.8)
        ax.set_yscale("log")
        ax.set_xlabel(f"{axis} ({sw['unit']})", fontsize=7)
        ax.set_ylabel("settled r RMS [cm]", fontsize=7)
        twin.set_ylabel("diverged (dashed)", fontsize=7)
        ax.tick_params(labelsize=6)
        twin.tick_params(labelsize=6)
        ax.grid(alpha=0.3)
    grid[0][0].legend(fontsize=6, loc="upper left")
    fig.suptitle(f"{result['system']}: robustness (one-axis sweeps)", fontsize=8)
    fig.tight_layout()
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(path)
    plt.close(fig)
    return path


def markdown(results: list[dict]) -> list[str]:
    """Tables for RESULTS.md: the named sets, and each axis' divergence-free range, per system."""
    L = ["| system | plant | controller | r RMS [cm] | r RMS settled [cm] | diverged |", "|---|---|---|---|---|---|"]
    for res in results:
        for name, per in res["sets"].items():
            for label, r in per.items():
                L.append(f"| {res['system']} | {name} | {label} | {_fmt(r['rms']['position_cm']['mean'])} | "
                         f"{_fmt(r['rms_settled']['position_cm']['mean'])} | {r['diverged']}/{r['rollouts']} |")
    L += ["", "Divergence-free range of each one-axis sweep (values in `eqtrack_ros/evaluation/robustness.py`; "
              "'none': the nominal point diverged):", "",
          "| system | axis | " + " | ".join(["controller", "range"]) + " |", "|---|---|---|---|"]
    for res in results:
        for axis, per in res["divergence_free"].items():
            unit = res["sweeps"][axis]["unit"]
            top = res["sweeps"][axis]["values"][-1]
            for label, rng in per.items():
                cell = "none" if rng is None else f"{rng[0]:g} – {rng[1]:g}" + (" (all)" if rng[1] == top else "")
                L.append(f"| {res['system']} | {axis} ({unit}) | {label} | {cell} |")
    return L


def check_names(system, axes, sets) -> None:

    for a in axes:
        if a not in AXES:
            raise ConfigError(f"--axis: unknown axis '{a}'; known: {', '.join(AXES)}")
        if a not in axes_for(system):
            raise ConfigError(f"--axis: '{a}' does not apply to {system.name}")
    for s in sets:
        if s not in plant_set_names() and not Path(s).is_file():
            raise ConfigError(f"--set: unknown plant set '{s}'; shipped: {', '.join(plant_set_names())}, or a file")
        load_plant(s, system)
