"""`eqtrack select-default`: the tracker's default policy per system, the best on a plant set among those no worse
than the nominal policy on the nominal plant (evaluation/deployment.py; writes policies/<system>/deployed.json)."""

from __future__ import annotations

import shlex
import sys
from pathlib import Path

from ..config import ConfigError
from ..outputs import writing
from ..policy import SOURCE_POLICY_DIR

FLAGS = ("--trajectories", "--duration", "--initial-scale")


def _cmd_select_default(args) -> int:
    # lazy: imports jax (start-up time of this module)
    from ..evaluation import deployment, protocol as evaluate
    # lazy: imports jax (start-up time of this module)
    from ..plants import load_plant, plant_set_names
    # lazy: imports jax (start-up time of this module)
    from ..systems import make_system
    # lazy: imports jax (start-up time of this module)
    from ..training.run import git_commit
    # lazy: imports jax (start-up time of this module)
    from ..variants import full_reduction

    system = make_system(args.system)
    evaluate.check_protocol(system.dt, args.trajectories, args.duration, names=FLAGS)
    if args.plant not in plant_set_names() and not Path(args.plant).is_file():
        raise ConfigError(f"--plant: unknown plant set '{args.plant}'; shipped: {', '.join(plant_set_names())}, "
                          f"or a file")
    load_plant(args.plant, system)  # ConfigError for a malformed file
    policy_dir = Path(args.policies) if args.policies else SOURCE_POLICY_DIR
    variants = args.variant or deployment.default_candidates(system.name, policy_dir)
    if not variants:
        raise ConfigError(f"no shipped policies for {system.name} under {policy_dir / system.name}")
    log = (lambda msg: print(msg, file=sys.stderr, flush=True)) if not args.quiet else (lambda msg: None)
    protocol = dict(n=args.trajectories, duration=args.duration, seed=args.seed)
    rows, proto = deployment.evaluate_candidates(system, variants, args.plant, policy_dir, log=log, **protocol)
    # rule step 0: every candidate on the nominal plant too, and the full reduction there as the bar (evaluated
    # for the bar alone when it is not a candidate but has shipped files)
    reference_variant = full_reduction(system.name)
    nominal_variants = list(variants) + ([reference_variant] if reference_variant not in variants
                                         and deployment.candidate_files(system.name, reference_variant, policy_dir)
                                         else [])
    if args.plant == deployment.NOMINAL_PLANT and nominal_variants == list(variants):
        nominal_rows = rows
    else:
        nominal_rows, _ = deployment.evaluate_candidates(system, nominal_variants, deployment.NOMINAL_PLANT,
                                                         policy_dir, log=log, **protocol)
    reference = deployment.nominal_reference(system.name, nominal_rows)
    if reference is None:
        log(f"  no shipped files of the full reduction {reference_variant}: every candidate is admissible")
    rows = deployment.mark_admissible(rows, nominal_rows, reference)
    # rule step 0b: no divergence at a sweep point where the analytic controller diverges at none
    sweeps = None
    if args.no_sweeps:
        rows, _ = deployment.mark_sweeps(rows, None)
    else:
        sweeps = deployment.sweep_points(system, log=log, **protocol)
        failures = deployment.sweep_failures(system, variants, sweeps, policy_dir, log=log, **protocol)
        rows, sweeps["met_by_none"] = deployment.mark_sweeps(rows, failures)
        if sweeps["met_by_none"]:
            print(f"{system.name}: warning: every admissible candidate diverges at a sweep point where "
                  f"{sweeps['controller']} does not; chosen without that condition", file=sys.stderr)
    command = " ".join(["eqtrack select-default --system", system.name]
                       + [f"--variant {shlex.quote(v)}" for v in (args.variant or [])]
                       + ([f"--plant {shlex.quote(args.plant)}"] if args.plant != "realistic" else [])
                       + ([f"--trajectories {args.trajectories}"] if args.trajectories != 20 else [])
                       + ([f"--duration {args.duration:g}"] if args.duration != 100.0 else [])
                       + ([f"--seed {args.seed}"] if args.seed != 0 else [])
                       + (["--no-sweeps"] if args.no_sweeps else []))
    doc = deployment.deployed_document(system.name, args.plant, rows, proto, command, git_commit(), reference,
                                       sweeps)
    best = doc["selected"]
    print(f"{system.name}: best on '{args.plant}': {best['policy']} (variant {best['variant']}): diverged "
          f"{best['diverged']}/{best['rollouts']}, position RMS {best['rms_position_cm']} cm, settled "
          f"{best['rms_settled_position_cm']} cm ({len(rows)} candidates, "
          f"{sum(r['admissible'] for r in rows)} admissible)")
    if args.dry_run:
        return 0
    path = policy_dir / system.name / "deployed.json"
    with writing(path):
        path = deployment.write_deployed(doc, policy_dir)
    print(f"wrote {path}")
    return 0


def register(sub) -> None:
    p = sub.add_parser("select-default", help="make the best policy on a plant set (default: realistic) the "
                                              "tracker's default (policies/<system>/deployed.json)")
    p.add_argument("--system", required=True, help="particle | astrobee | quadrotor")
    p.add_argument("--variant", action="append",
                   help="candidate variant (repeatable; default: the full reduction and the robust variants that "
                        "have shipped policies); every shipped seed of each is a candidate")
    p.add_argument("--plant", default="realistic", help="plant set or YAML file (default: realistic)")
    p.add_argument("--trajectories", type=int, default=20, help="number of planned references, >= 1 (default 20)")
    p.add_argument("--duration", type=float, default=100.0,
                   help="seconds per rollout, at least one control period (default 100)")
    p.add_argument("--seed", type=int, default=0, help="reference + initial-state seed (default 0)")
    p.add_argument("--policies", help="policy directory (default: the package's policies/)")
    p.add_argument("--no-sweeps", action="store_true",
                   help="skip the sweep condition (a candidate must not diverge at a one-axis sweep point of "
                        "`eqtrack robustness` where the analytic controller does not; the slow part)")
    p.add_argument("--dry-run", action="store_true", help="rank and print, write nothing")
    p.add_argument("--quiet", action="store_true", help="no per-candidate progress on stderr")
    p.set_defaults(func=_cmd_select_default)
