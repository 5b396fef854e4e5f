"""`eqtrack evaluate` (zero-shot tracking on planned references) and `eqtrack report` (RESULTS.md)."""

from __future__ import annotations

import sys
import time
from pathlib import Path

from .. import registry
from ..config import ConfigError
from ..outputs import check_output_dir, check_output_file, writing
from ..policy import default_policy_path


def _print_summary(out: dict) -> None:
    # lazy: imports jax (start-up time of this module)
    from ..evaluation.protocol import FIELDS, LABELS, finite

    present = [k for k in FIELDS if k in out["rms"]]
    print(f"{out['system']} / {out['controller']}: {out['trajectories']} trajectories x {out['seeds']} seed(s), "
          f"{out['protocol']['duration_s']:.0f} s, diverged {out['diverged']}")
    for label, key in (("full horizon", "rms"), (f"t >= {out['protocol']['settle_s']:g} s", "rms_settled")):
        if key == "rms_settled" and not out["protocol"].get("settled_samples", 1):
            print(f"  RMS {label}: none (the rollouts are shorter than {out['protocol']['settle_s']:g} s)")
            continue

        def cell(v):
            if not finite(v["mean"]):
                return "diverged (non-finite)"
            return f"{v['mean']:.4g} ± {v['std']:.2g}" if finite(v["std"]) else f"{v['mean']:.4g}"

        cells = ", ".join(f"{LABELS[k]} {cell(out[key][k])}" for k in present)
        print(f"  RMS {label}: {cells}")


FLAGS = ("--trajectories", "--duration", "--initial-scale")  # protocol.check_protocol's names for them


def _cmd_evaluate(args) -> int:
    # lazy: imports jax (start-up time of this module)
    from .. import references
    from ..evaluation import protocol
    from ..systems import make_system

    system = make_system(args.system, args.profile)
    if args.controller and (args.variant or args.policy or args.seeds_dir):
        raise ConfigError("give either --controller or --variant/--policy/--seeds-dir, not both")
    if not args.controller and not (args.variant or args.policy or args.seeds_dir):
        raise ConfigError("need --controller NAME or --variant V [--policy FILE | --seeds-dir DIR]")
    if args.policy and args.seeds_dir:
        raise ConfigError("give either --policy or --seeds-dir, not both")
    protocol.check_protocol(system.dt, args.trajectories, args.duration, args.initial_scale, names=FLAGS)
    if args.json:
        check_output_file("--json", args.json)
    if args.plots:
        check_output_dir("--plots", args.plots)
    if args.plant:
        # lazy: imports jax (start-up time of this module)
        from ..plants import load_plant

        load_plant(args.plant, system)  # a bad plant name/file/key: error now, before any rollout
    common = dict(n=args.trajectories, duration=args.duration, seed=args.seed, reference_file=args.reference_file,
                  initial_scale=args.initial_scale, plant=args.plant or None)
    if args.reference_file:
        # a bad file: its error now (the note below would otherwise come first), before any rollout
        references.load_reference_csv(system, args.reference_file)
        print(f"eqtrack evaluate: --reference-file {args.reference_file}: --duration is replaced by the file's span, "
              f"and the same file is flown {args.trajectories} times (--trajectories; only the initial offsets "
              f"differ)", file=sys.stderr)
    t0 = time.perf_counter()
    if args.controller:
        # lazy: imports jax (start-up time of this module)
        from ..controllers import make_controller

        ev = protocol.evaluate_controller(make_controller(system, args.controller), **common)
    else:
        seeds_dir = args.seeds_dir
        if not seeds_dir and not args.policy and args.variant:
            seeds_dir = protocol.shipped_seed_dir(system.name, args.variant)  # shipped training seeds, if any
        if seeds_dir:
            paths = protocol.seed_policy_paths(seeds_dir)
        else:
            paths = [Path(args.policy) if args.policy else default_policy_path(system.name, args.variant)]
        ev = protocol.evaluate_policies(system, paths, variant=args.variant, **common)
    ev.info["wall_s"] = time.perf_counter() - t0
    if args.json:
        with writing(args.json):
            out = protocol.write_json(ev, args.json)
    else:
        out = ev.summary()
    _print_summary(out)
    if args.plots:
        path = Path(args.plots) / f"{system.name}_{ev.controller.replace(':', '_').replace('/', '_')}.png"
        with writing(path):
            protocol.plot_errors(ev, path)
        print(f"  plot: {path}")
    return 0


def _cmd_report(args) -> int:
    # lazy: imports jax (start-up time of this module)
    from ..evaluation import protocol, report
    from ..systems import make_system, system_names

    # before the first evaluation (a standard-protocol report rewrites the policies' evaluation); build_report
    # checks the output paths itself
    systems = [make_system(s) for s in (args.system or system_names())]  # an unknown --system: error now
    protocol.check_protocol(max(s.dt for s in systems), args.trajectories, args.duration, names=FLAGS)
    if args.robustness:
        protocol.check_protocol(max(s.dt for s in systems), args.robustness_trajectories, args.robustness_duration,
                                names=("--robustness-trajectories", "--robustness-duration", "-"))
    text = report.build_report(
        out=Path(args.out),
        figures=Path(args.figures),
        runs=Path(args.runs) if args.runs else None,
        n=args.trajectories,
        duration=args.duration,
        seed=args.seed,
        systems=args.system or None,
        log=lambda msg: print(msg, file=sys.stderr, flush=True),
        robustness=({"n": args.robustness_trajectories, "duration": args.robustness_duration}
                    if args.robustness else None),
    )
    print(f"wrote {args.out} ({len(text.splitlines())} lines)")
    return 0


def _common(p) -> None:
    p.add_argument("--trajectories", type=int, default=20, help="number of planned references, >= 1 (default 20)")
    p.add_argument("--duration", type=float, default=100.0,
                   help="seconds per rollout, at least one control period (default 100)")
    p.add_argument("--seed", type=int, default=0, help="reference + initial-state seed (default 0)")


def register(sub) -> None:
    p = sub.add_parser("evaluate", help="zero-shot tracking RMS of a policy (over seeds) or an analytic controller")
    p.add_argument("--system", required=True, help="particle | astrobee | quadrotor")
    p.add_argument("--variant", help="policy variant; alone: the shipped seeds policies/<system>/<variant>/seed_*.json "
                                     "if present, else the shipped best seed policies/<system>/<variant>.json")
    p.add_argument("--policy", help="one policy file (.json/.npz/stem)")
    p.add_argument("--seeds-dir", help="directory of per-seed policies (seed_<k>.json, as `eqtrack train` writes)")
    p.add_argument("--controller", help=f"analytic controller ({registry.controllers_text()})")
    p.add_argument("--reference-file", help="CSV reference (see references/csv_io.py) instead of Lissajous references; "
                   "it replaces --duration (each rollout lasts the file's span) and is flown --trajectories times "
                   "(only the initial offsets differ)")
    p.add_argument("--initial-scale", type=float, default=1.0,
                   help="scale (finite, >= 0) of the initial offsets from the reference start (1 = the profile's "
                        "training offsets)")
    p.add_argument("--profile", help="profile YAML instead of the shipped one")
    p.add_argument("--plant", help="plant the controller flies (model mismatch, docs/robustness.md): a shipped set "
                                   "(nominal, realistic, stress) or a plant YAML file (default: the training model)")
    _common(p)
    p.add_argument("--json", help="write the summary JSON here")
    p.add_argument("--plots", help="write error-vs-time plots into this directory")
    p.set_defaults(func=_cmd_evaluate)

    p = sub.add_parser("report", help="regenerate RESULTS.md: Table I (ours vs the paper), Fig. 1 panels, error plots")
    p.add_argument("--out", default="RESULTS.md", help="the Markdown report to write (default RESULTS.md)")
    p.add_argument("--figures", default="results", help="where PNGs and per-row JSON go (default results/)")
    p.add_argument("--runs", help="a root with <system>/<variant>/seed_<k>.json holding every seed (default: "
                                  "policies/<system>/<variant>/ if present, else the shipped best-seed policy); "
                                  "not make_policies' runs/policies, whose seeds are in <system>_seed<k>/ "
                                  "directories (its policies/ copy gathers them). A root that does not exist, or "
                                  "has seeds for none of the reported systems' variants, is an error; a variant "
                                  "it lacks is reported from the shipped policies, with a warning on stderr "
                                  "and the shipped path in the table's source column")
    p.add_argument("--system", action="append", help="only these systems (repeatable)")
    p.add_argument("--robustness", action="store_true",
                   help="add a robustness section (eqtrack robustness: plant sets and sweeps, best-seed policy vs "
                        "analytic) with a small protocol (--robustness-trajectories x --robustness-duration)")
    p.add_argument("--robustness-trajectories", type=int, default=5, help="references per robustness point (default 5)")
    p.add_argument("--robustness-duration", type=float, default=30.0, help="s per robustness rollout (default 30)")
    _common(p)
    p.set_defaults(func=_cmd_report)
