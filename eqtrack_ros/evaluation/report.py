"""`eqtrack report`: regenerate RESULTS.md -- Table I (ours beside the paper's), Fig. 1 panels, error plots.

Every number in the report is recomputed here from the shipped (or given) policies and the analytic
controllers, with protocol.py's protocol; only the paper's published Table I is quoted (PAPER_TABLE_I).
"""

from __future__ import annotations

import json
import math
import os
import platform
import time
from pathlib import Path

from . import protocol
from ..controllers import DEFAULT_GAINS, controller_names, make_controller
from .protocol import FIELDS
from ..policy import SOURCE_POLICY_DIR, PolicyError, default_policy_path, deployed_default, update_metadata
from ..variants import full_reduction, variant_names
from ..systems import make_system, system_names
from ..config import ConfigError
from ..outputs import check_output_dir, check_output_file, writing
from .bounds import particle_position_bound
from . import robustness as rb
from . import protocol as evaluation_protocol
from ..outputs import writing

# The paper's Table I (mean ± std over 10 training seeds of the RMS over 20 trajectories):
# (r [cm], v [cm/s], R [rad], omega [rad/s]); None where the paper has "-".
PAPER_TABLE_I = {
    ("particle", "baseline"): ((298.3, 1.2), (103.0, 1.1), None, None),
    ("particle", "r3"): ((10.0, 0.1), (4.8, 0.1), None, None),
    ("particle", "tr3"): ((9.8, 0.2), (4.3, 0.0), None, None),
    ("particle", "tr3xr3"): ((8.3, 0.1), (3.9, 0.2), None, None),
    ("astrobee", "baseline"): ((10.4, 1.0), (6.0, 1.0), (0.75, 0.01), (0.24, 0.02)),
    ("astrobee", "se3"): ((1.3, 2.7), (3.3, 3.1), (0.37, 0.04), (0.16, 0.06)),
    ("quadrotor", "baseline"): ((66.3, 3.2), (41.3, 2.5), (0.48, 0.02), (0.25, 0.02)),
    ("quadrotor", "se2xr"): ((28.4, 4.1), (19.6, 3.1), (0.25, 0.05), (0.12, 0.01)),
}
GROUP_NAMES = {
    "baseline": "Baseline", "r3": "R³", "tr3": "TR³", "tr3xr3": "TR³×R³", "se3": "SE(3)", "se2xr": "SE(2)×R",
}
GOAL_PARTICLE_CM = 2.8
GOAL_RATIO = 1.25
GOAL_EVAL_S = 60.0


def _seed_dir(system: str, variant: str, runs: Path | None) -> Path | None:
    """Where the per-seed policies of (system, variant) live, if anywhere."""
    return protocol.shipped_seed_dir(system, variant, runs)


def _runs_has(runs: Path, system: str, variant: str) -> bool:
    d = runs / system / variant
    return d.is_dir() and any(d.glob("seed_*.json"))


def _check_runs(runs: Path, systems, log) -> None:
    """A --runs root must exist and hold seeds of at least one reported variant; the ones it lacks are said."""
    if not runs.is_dir():
        raise ConfigError(f"runs root {runs}: {'not a directory' if runs.exists() else 'not found'}")
    wanted = [(s, v) for s in systems for v in variant_names(s)]
    lacking = [f"{s}/{v}" for s, v in wanted if not _runs_has(runs, s, v)]
    if len(lacking) == len(wanted):
        raise ConfigError(f"runs root {runs}: no <system>/<variant>/seed_<k>.json for any of {', '.join(lacking)}")
    if lacking:
        log(f"warning: runs root {runs} has no seeds for {', '.join(lacking)}: those rows use the shipped "
            "policies (see the source column)")


def _curves(system: str, variant: str, runs: Path | None) -> Path | None:
    cands = ([runs / system / variant / "curves.csv"] if runs else []) + [
        SOURCE_POLICY_DIR / system / variant / "curves.csv",
        SOURCE_POLICY_DIR / system / f"{variant}_curves.csv",
        SOURCE_POLICY_DIR / system / f"{variant}.curves.csv",
    ]
    return next((c for c in cands if c.is_file()), None)


# A rollout whose state blew up (e.g. a quadrotor spinning ever faster after it left the bounds) has
# non-finite errors, and so has any mean over it: said in words rather than printed as "nan". In the
# summaries (protocol.summary, the per-row JSON, report.json) such a value is null (None).
NON_FINITE = "diverged (non-finite)"
_finite = protocol.finite


def _ranked(m) -> float:
    """Comparison value of a mean error: a non-finite or null one (a diverged rollout) is worse than any number."""
    return float(m) if _finite(m) else math.inf


def _num(m, fmt: str) -> str:
    """A mean error formatted, or NON_FINITE for a null/non-finite one."""
    return format(m, fmt) if _finite(m) else NON_FINITE


def _cell(agg, k, significant: bool = False):
    """Table I precision (cm: 1 decimal, rad: 2), or 3 significant digits for the small settled errors."""
    if k not in agg:
        return "-"
    m, s = agg[k]["mean"], agg[k]["std"]
    if not _finite(m):
        return NON_FINITE
    if not _finite(s):
        s = math.nan
    if significant:
        return f"{m:.3g} ± {s:.2g}"
    d = 1 if k in ("position_cm", "velocity_cm_s") else 2
    return f"{m:.{d}f} ± {s:.{d}f}"


_rel = protocol.display_path


def _paper_cell(p, i):
    v = p[i] if p else None
    if v is None:
        return "-"
    d = 1 if i < 2 else 2
    return f"{v[0]:.{d}f} ± {v[1]:.{d}f}"


# The protocol RESULTS.md states (eqtrack report's defaults). Only a report with it writes the policies'
# `evaluation` field: a quicker or different one (fewer references, a test) leaves the shipped files alone.
STANDARD_PROTOCOL = {"n": 20, "duration": 100.0, "seed": 0}


def evaluate_rows(system_name: str, runs, n, duration, seed, figures: Path, log):
    """Evaluate every variant that has policies, and every analytic controller, of one system."""
    standard = {"n": n, "duration": float(duration), "seed": seed} == STANDARD_PROTOCOL
    system = make_system(system_name)
    rows = []
    for v in variant_names(system_name):
        d = _seed_dir(system_name, v, runs)
        try:
            if d is not None:
                paths = protocol.seed_policy_paths(d)
                source = f"{len(paths)} seeds in {_rel(d)}"
            else:
                p = default_policy_path(system_name, v)
                if not p.is_file():
                    rows.append({"kind": "variant", "name": v, "missing": f"no policy ({_rel(p)} not found)"})
                    log(f"  {system_name}/{v}: no policy, skipped")
                    continue
                paths, source = [p], f"shipped best seed only ({_rel(p)})"
            t0 = time.perf_counter()
            ev = protocol.evaluate_policies(system, paths, n, duration, seed, variant=v)
            ev.info["wall_s"] = time.perf_counter() - t0
        except PolicyError as exc:
            rows.append({"kind": "variant", "name": v, "missing": str(exc)})
            log(f"  {system_name}/{v}: {exc}")
            continue
        rows.append(_finish(ev, "variant", v, source, figures, log))
        if standard:
            record_evaluation(ev, paths, copies=[default_policy_path(system_name, v)])
    for c in controller_names(system_name)[:1]:  # the system's analytic controller (re-tunings: robustness)
        t0 = time.perf_counter()
        ev = protocol.evaluate_controller(make_controller(system, c), n, duration, seed)
        ev.info["wall_s"] = time.perf_counter() - t0
        rows.append(_finish(ev, "controller", c, "analytic (controllers.py)", figures, log))
    return system, rows


def record_evaluation(ev, paths, copies=()) -> list[Path]:
    """Write each evaluated seed's own result into the `evaluation` field of its policy file (issue 3's
    "evaluation summary once evaluated"): the protocol and that seed's RMS values, full and settled.

    `paths` are the files `ev` evaluated, in its seed order. A file in `copies` (the shipped default of the
    variant) gets the result of the evaluated file whose weights (.npz) it holds byte for byte, and is left
    alone when it holds none of them: evaluating other policies (a `--runs` root, a test's fakes) must not
    write their numbers into the shipped default."""
    summary = ev.summary(timings=False)
    per = summary["per_seed"]
    evaluated = [Path(p).with_suffix(".json") for p in paths]
    if len(evaluated) != len(per["seeds"]):
        raise ValueError(f"record_evaluation: {len(evaluated)} files for {len(per['seeds'])} evaluated seeds")
    targets = {path: i for i, path in enumerate(evaluated)}
    weights = {path.with_suffix(".npz").read_bytes(): i for i, path in enumerate(evaluated)}
    for copy in (Path(c).with_suffix(".json") for c in copies):
        if copy not in targets and copy.with_suffix(".npz").is_file():
            i = weights.get(copy.with_suffix(".npz").read_bytes())
            if i is not None:
                targets[copy] = i
    written = []
    for path, i in targets.items():
        update_metadata(path, evaluation={
            "command": "eqtrack report",
            "trajectories": summary["trajectories"], "protocol": summary["protocol"],
            "rms": {k: v[i] for k, v in per["rms"].items()},
            "rms_settled": {k: v[i] for k, v in per["rms_settled"].items()},
        })
        written.append(path)
    return written


def _finish(ev, kind, name, source, figures: Path, log):
    s = ev.system.name
    stem = f"{s}_{name}"
    summary = protocol.write_json(ev, figures / f"{stem}.json", timings=False)  # timings: RESULTS.md only
    plot = protocol.plot_errors(ev, figures / f"eval_{stem}.png",
                                title=f"{s} / {name}: best seed, mean ± std over {ev.n_trajectories} references")
    log(f"  {s}/{name}: r {_num(summary['rms']['position_cm']['mean'], '.3g')} cm ({ev.info['wall_s']:.1f} s)")
    return {"kind": kind, "name": name, "source": source, "summary": summary, "plot": plot,
            "wall_s": ev.info["wall_s"]}


def _fig1(system_name, runs, figures: Path):
    try:  # lazy: inside the try, a missing plotting stack leaves Fig. 1 out
        from ..training.curves import plot_curves, read_curves
    except ImportError:
        return None
    curves = {}
    for v in variant_names(system_name):
        c = _curves(system_name, v, runs)
        if c is not None:
            _, steps, ret = read_curves(c)
            curves[v] = (steps, ret)
    if not curves:
        return None
    path = figures / f"fig1_{system_name}.png"
    plot_curves(path, curves, f"{system_name}: mean episode return ± std over seeds")
    return path


def _goals(results) -> list[str]:
    lines = []
    for system_name, (system, rows) in results.items():
        by = {r["name"]: r for r in rows if "summary" in r}
        full, base = full_reduction(system_name), "baseline"
        ctrl = next((r for r in rows if r["kind"] == "controller"), None)
        if full in by and base in by:
            f, b = by[full]["summary"]["rms"], by[base]["summary"]["rms"]
            worse = [k for k in f if _ranked(f[k]["mean"]) >= _ranked(b[k]["mean"])]
            verdict = "met" if not worse else f"NOT met (not better on {', '.join(worse)})"
            lines.append(f"- {system_name}: full reduction `{full}` beats `baseline` on every metric: **{verdict}**.")
        else:
            lines.append(f"- {system_name}: full reduction vs baseline: not measured (policy missing).")
        if full in by and ctrl is not None:
            r_f = by[full]["summary"]["rms"]["position_cm"]["mean"]
            r_c = ctrl["summary"]["rms"]["position_cm"]["mean"]
            if _finite(r_f) and _finite(r_c):
                ok = r_f <= GOAL_RATIO * r_c
                ratio = f"ratio {r_f / r_c:.2f}"
            else:  # a diverged full reduction never meets it; against a diverged controller it does
                ok, ratio = not _finite(r_c) and _finite(r_f), "ratio undefined"
            lines.append(f"- {system_name}: `{full}` position RMS {_num(r_f, '.2f')} cm vs `{ctrl['name']}` "
                         f"{_num(r_c, '.2f')} cm ({ratio}; goal ≤ {GOAL_RATIO}): **{'met' if ok else 'NOT met'}**.")
        if system_name == "particle" and "tr3xr3" in by:
            r = by["tr3xr3"]["summary"]["rms"]["position_cm"]["mean"]
            lines.append(f"- particle `tr3xr3` position RMS {_num(r, '.2f')} cm (goal ≤ {GOAL_PARTICLE_CM} cm, paper "
                         f"8.3 cm): **{'met' if _ranked(r) <= GOAL_PARTICLE_CM else 'NOT met'}**.")
            proto = by["tr3xr3"]["summary"]["protocol"]
            scale = proto.get("initial_scale", 1.0)
            b = particle_position_bound(by["tr3xr3"]["summary"]["trajectories"], proto.get("reference_seed", 0),
                                        proto["duration_s"], horizon=10.0, initial_scale=scale)
            ini = system.profile.initial
            factor = f"{r / b['position_cm']:.3f}× it" if _finite(r) else f"{NON_FINITE}, not comparable with it"
            lines.append(f"  The exact optimal-control lower bound for these references and initial states "
                         f"(|u_i| ≤ {b['u_max']:g} N; eqtrack_ros/evaluation/bounds.py) is {b['position_cm']:.2f} cm: no controller "
                         f"can do better under this protocol, and `tr3xr3` is {factor}. The initial "
                         f"offsets (σ {scale * ini.position_offset_std:g} m, {scale * ini.velocity_offset_std:g} m/s "
                         f"per axis) dominate the full-horizon RMS.")
        for r in rows:
            if r["kind"] == "variant" and "summary" in r:
                ok = r["wall_s"] <= GOAL_EVAL_S
                lines.append(f"- {system_name}/{r['name']}: evaluation of {r['summary']['trajectories']} references × "
                             f"{r['summary']['seeds']} seed(s) × {r['summary']['protocol']['duration_s']:.0f} s took "
                             f"{r['wall_s']:.1f} s (goal ≤ {GOAL_EVAL_S:.0f} s): **{'met' if ok else 'NOT met'}**.")
    return lines


def _comparisons(results) -> list[str]:
    lines = []
    names = ("r", "v", "R", "ω")
    for system_name, (_, rows) in results.items():
        for r in rows:
            p = PAPER_TABLE_I.get((system_name, r["name"]))
            if p is None or "summary" not in r:
                continue
            parts = []
            for i, k in enumerate(FIELDS):
                if p[i] is None or k not in r["summary"]["rms"]:
                    continue
                ours, theirs = r["summary"]["rms"][k]["mean"], p[i][0]
                word = "better" if _ranked(ours) < theirs else "worse"
                shown = _num(ours, ".3g")
                parts.append(f"{names[i]} {shown} vs {theirs:.3g} ({word})")
            div = r["summary"]["diverged"]
            note = (f" Diverged (position error beyond the termination bound) on {div} of "
                    f"{r['summary']['trajectories'] * r['summary']['seeds']} rollouts." if div else "")
            lines.append(f"- {system_name} {GROUP_NAMES.get(r['name'], r['name'])}: " + "; ".join(parts) + "." + note)
    return lines


ROBUSTNESS_PROTOCOL = {"n": 5, "duration": 30.0, "seed": 0}  # `eqtrack report --robustness`: a small protocol


def _robustness_section(systems, protocol: dict, figures: Path, rel, log) -> list[str]:
    """`eqtrack robustness` for each system with a small protocol, its JSON and plot under `figures`, and the tables
    for RESULTS.md: the best-seed full-reduction policy, the deployed default (policies/<system>/deployed.json)
    when it is another file, the analytic controller and its re-tunings for mismatched plants."""

    p = {**ROBUSTNESS_PROTOCOL, **protocol}
    results, plots = [], []
    for name in systems:
        system = make_system(name)
        log(f"{name}: robustness")
        kw = dict(n=p["n"], duration=p["duration"], seed=p["seed"])
        contenders = [rb.learned(system, best_seed=True, **kw)]
        deployed = deployed_default(name)
        if deployed is not None and deployed.policy_path.resolve() != default_policy_path(name, full_reduction(name)).resolve():
            contenders.append(rb.learned(system, policy=str(deployed.policy_path), **kw,
                                         label=f"policy:{deployed.variant} (deployed: {deployed.policy})"))
        contenders += [rb.analytic(system, c, **kw) for c in controller_names(name)]
        res = rb.run(system, contenders, axes=p.get("axes"), sets=p.get("sets", rb.SETS), log=lambda m: log(m))
        with writing(figures / f"robustness_{name}.json"):
            (figures / f"robustness_{name}.json").write_text(
                json.dumps(evaluation_protocol.json_safe(res), indent=2, allow_nan=False) + "\n")
        plots.append((name, rb.plot(res, figures / f"robustness_{name}.png")))
        results.append(res)
    L = ["## Robustness: plants that differ from the training model", "",
         f"`eqtrack robustness` (docs/robustness.md) with a small protocol: {p['n']} references × {p['duration']:.0f} s "
         f"(seed {p['seed']}), the shipped best-seed full-reduction policy, the deployed default "
         "(policies/<system>/deployed.json, the best shipped policy on the `realistic` plant among those no worse than "
         "the nominal policy on `nominal` and divergence-free in the sweeps wherever the analytic controller is: "
         "`eqtrack select-default`) where it is another "
         "file, and the analytic controller (with its re-tuning for the `realistic` plant where it has one), on the "
         "named plant sets and one-axis sweeps. The full protocol is `eqtrack robustness --system S`.", ""]
    L += rb.markdown(results) + [""]
    L += [f"![{n} robustness]({rel(path)})" for n, path in plots] + [""]
    return L


def build_report(out: Path, figures: Path, runs: Path | None = None, n: int = STANDARD_PROTOCOL["n"],
                 duration: float = STANDARD_PROTOCOL["duration"], seed: int = STANDARD_PROTOCOL["seed"],
                 systems=None, log=print, robustness: dict | None = None) -> str:
    """Evaluate everything, write figures/JSON under `figures` and the markdown to `out`; returns the text.

    Every path is checked (and `figures` and `out`'s folder created) before the first evaluation: with the
    standard protocol the evaluations rewrite the policies' `evaluation` field, and nothing after that may
    fail for a path reason. Image links are relative to `out`'s folder (any two locations). `runs`, when
    given, must be a directory with seeds for at least one reported variant (ConfigError otherwise); the
    variants it lacks come from the shipped policies, said by `log` and in the table's source column."""
    out, figures = Path(out), Path(figures)
    systems = list(systems or system_names())
    check_output_file("--out", out)
    check_output_dir("--figures", figures)
    if runs is not None:
        runs = Path(runs)
        _check_runs(runs, systems, log)
    figures.mkdir(parents=True, exist_ok=True)
    out.parent.mkdir(parents=True, exist_ok=True)
    check_output_file("--figures", figures / "report.json")
    base = out.resolve().parent
    results, fig1 = {}, {}
    for s in systems:
        log(f"{s}:")
        results[s] = evaluate_rows(s, runs, n, duration, seed, figures, log)
        fig1[s] = _fig1(s, runs, figures)

    rel = lambda p: Path(os.path.relpath(Path(p).resolve(), base)).as_posix() if p else None  # noqa: E731
    L = ["# Results", "",
         "Regenerated by `eqtrack report` (do not edit by hand). Every number below is recomputed from the",
         "shipped policies and the analytic controllers with the protocol of `eqtrack_ros/protocol.py`; only the",
         "paper's Table I is quoted.", "",
         f"Protocol: {n} Lissajous references (seed {seed}, the same for every row), {duration:.0f} s each at the",
         "control period, initial state = the profile's training offsets around the reference start",
         "(`system.perturb`), no early termination. RMS over the full horizon (Table I) and over t ≥ 10 s",
         "(settled). Per training seed the RMS over its references, then mean ± std over seeds. Analytic",
         "controllers are deterministic: one \"seed\", std 0.", "",
         f"Machine: {platform.machine()}, {os.cpu_count()} CPUs, Python {platform.python_version()}, jax CPU.", "",
         "Analytic controllers' gains (natural frequency ω [rad/s], damping ζ; translational p, rotational R), "
         "grid-searched on a separate tuning seed (BENCHMARKS.md, \"Evaluation\"): "
         + "; ".join(f"{s_}/{c}: ω_p {g.omega_p:g}, ζ_p {g.zeta_p:g}" + (f", ω_R {g.omega_R:g}, ζ_R {g.zeta_R:g}" if g.omega_R else "")
                     for (s_, c), g in DEFAULT_GAINS.items()) + ".", "",
         "## Table I: RMS tracking error on planned trajectories (full horizon)", "",
         "| System | G | r [cm] | v [cm/s] | R [rad] | ω [rad/s] | paper r | paper v | paper R | paper ω | seeds × refs |",
         "|---|---|---|---|---|---|---|---|---|---|---|"]
    for s, (_, rows) in results.items():
        for r in rows:
            label = GROUP_NAMES.get(r["name"], r["name"]) if r["kind"] == "variant" else f"`{r['name']}` (analytic)"
            p = PAPER_TABLE_I.get((s, r["name"]))
            paper = " | ".join(_paper_cell(p, i) for i in range(4))
            if "summary" not in r:
                L.append(f"| {s} | {label} | not available | | | | {paper} | — |")
                continue
            agg = r["summary"]["rms"]
            ours = " | ".join(_cell(agg, k) for k in FIELDS)
            L.append(f"| {s} | {label} | {ours} | {paper} | {r['summary']['seeds']} × {r['summary']['trajectories']} |")
    L += ["", "## After the 10 s settling window (ours)", "",
          "| System | G | r [cm] | v [cm/s] | R [rad] | ω [rad/s] | diverged runs | source |", "|---|---|---|---|---|---|---|---|"]
    for s, (_, rows) in results.items():
        for r in rows:
            if "summary" not in r:
                L.append(f"| {s} | {r['name']} | — | | | | | {r['missing']} |")
                continue
            agg = r["summary"]["rms_settled"]
            if r["summary"]["protocol"].get("settled_samples", 1) == 0:  # rollouts shorter than the window
                cells = " | ".join("no samples" if k in agg else "-" for k in FIELDS)
            else:
                cells = " | ".join(_cell(agg, k, significant=True) for k in FIELDS)
            L.append(f"| {s} | {r['name']} | {cells} | {r['summary']['diverged']} | {r['source']} |")
    L += ["", "## Goals (issue 4)", ""] + _goals(results)
    L += ["", "## Ours vs the paper, plainly (full-horizon means)", ""] + (_comparisons(results) or ["- no policy rows yet."])
    L += ["", "Protocol differences from the paper (why the numbers are not like for like):",
          "- Physical models: Astrobee uses the real vehicle's mass/inertia and its wrench envelope "
          "(|f| ≤ 1 N, |μ| ≤ 0.15 N·m per axis), the quadrotor is the AscTec Hummingbird with rotor limits 0–3 N; "
          "the paper's public code used other constants.",
          "- Reduced observations are exactly invariant here (body-frame velocities, Rᵀe₃); the paper's code kept "
          "world-frame velocities and R's third column, and silently dropped its rotation reward weight.",
          "- References: amplitudes/frequencies from our profiles (`reference` section), quadrotor references by "
          "differential flatness with a smooth yaw; the paper's exact trajectory set is not published.",
          "- Duration, initial-state spread and the seed count follow our profiles and configs (see the table's last "
          "column)" + ("; rows marked \"shipped best seed only\" have a single seed, so their std is 0 and the mean "
                       "is optimistic compared with a 10-seed mean." if any(
                           str(r.get("source", "")).startswith("shipped best seed only")
                           for _, rows in results.values() for r in rows) else "."), ""]
    if robustness is not None:
        L += _robustness_section(systems, robustness, figures, rel, log)
    L += ["## Figures", ""]
    for s in results:
        if fig1.get(s):
            L.append(f"![{s} training]({rel(fig1[s])})")
        else:
            L.append(f"- {s}: no training curves found (Fig. 1 panel not drawn).")
        for r in results[s][1]:
            if "plot" in r:
                L.append(f"![{s} {r['name']}]({rel(r['plot'])})")
        L.append("")
    text = "\n".join(L) + "\n"
    with writing(out):
        out.write_text(text)
    # no timings (they are RESULTS.md's evaluation-speed lines): a regenerated report.json changes only with results
    rows_json = {s: [{k: v for k, v in r.items() if k != "plot" and k not in protocol.TIMING_KEYS}
                     | ({"plot": _rel(r["plot"])} if "plot" in r else {}) for r in rows]
                 for s, (_, rows) in results.items()}
    # strict JSON: non-finite numbers as null (what the per-row summaries already hold)
    with writing(figures / "report.json"):
        (figures / "report.json").write_text(json.dumps(protocol.json_safe(rows_json), indent=2, default=str,
                                                        allow_nan=False) + "\n")
    return text
