#!/usr/bin/env bash
# Regenerates the shipped policies/ (all 8 variants), their learning curves and one Fig. 1 panel
# per system, with `eqtrack train --all-variants` (same config and seeds for every variant); then the robust
# variants (10 seeds each) and each system's deployed default (`eqtrack select-default`).
#   make policies            # or: bash scripts/make_policies.sh
# Override with SEEDS=... (default 10; or PARTICLE_SEEDS=..., ASTROBEE_SEEDS=..., QUADROTOR_SEEDS=...), PARTICLE_STEPS=..., ASTROBEE_STEPS=..., QUADROTOR_STEPS=..., RUNS=...
# Ships policies/<system>/<variant>.{npz,json} (the best seed over all runs, by final training return: the tracker default) and
# every seed as policies/<system>/<variant>/seed_<k>.{npz,json} (eqtrack evaluate/report: mean ± std).
# Training runs land in $RUNS/<system>/<variant>/ (checkpoints, per-seed policies); finished runs
# with identical settings are reused (--skip-done), interrupted ones can be continued with
# `eqtrack train --resume $RUNS/<system>/<variant>`.
set -euo pipefail
# One XLA:CPU thread per process: on 2 cores shared with other jobs, multi-threaded XLA spent most of
# its time waiting on its own thread pool (particle r3: 12 -> 72 updates per ~100 s single-threaded).
export XLA_FLAGS="${XLA_FLAGS:---xla_cpu_multi_thread_eigen=false intra_op_parallelism_threads=1}"
cd "$(dirname "$0")/.."
EQTRACK=${EQTRACK:-eqtrack}
command -v "$EQTRACK" >/dev/null || EQTRACK=.venv/bin/eqtrack
SEEDS=${SEEDS:-10}  # every system (the paper's 10)
# Seeds per system, one seed per process (--first-seed k) for every system, so that a seed's policy does
# not depend on how many seeds trained beside it and two processes can share the two cores. (Vmapped seeds
# used to deadlock XLA:CPU in the batched orthogonal init — fixed in ppo.SeedRunner, 2026-12-16.)
# scripts/merge_seed_runs.py ships the best seed's policy as the default.
declare -A NSEEDS=(
  [particle]=${PARTICLE_SEEDS:-$SEEDS}
  [astrobee]=${ASTROBEE_SEEDS:-$SEEDS}
  [quadrotor]=${QUADROTOR_SEEDS:-$SEEDS}  # 8 M steps x 2 variants per seed: ~11 min alone, ~17 min for two seeds side by side
)
declare -A PER_PROCESS=([particle]=1 [astrobee]=1 [quadrotor]=1)
RUNS=${RUNS:-runs/policies}
declare -A STEPS=(
  [particle]=${PARTICLE_STEPS:-2000000}
  [astrobee]=${ASTROBEE_STEPS:-3000000}
  [quadrotor]=${QUADROTOR_STEPS:-8000000}
)
SYSTEMS=${SYSTEMS:-particle astrobee quadrotor}
ship_run() {  # ship_run RUN_DIR SYSTEM: every seed's policy files of a finished run into policies/
  local run=$1 system=$2 variant
  variant=$(basename "$run")
  [ -f "$run/policy.json" ] || return 0
  mkdir -p "policies/$system/$variant"
  cp "$run"/seed_*.json "$run"/seed_*.npz "policies/$system/$variant/"
}
for system in $SYSTEMS; do
  n=${NSEEDS[$system]}
  together=$n
  [ "${PER_PROCESS[$system]}" = 1 ] && together=1
  "$EQTRACK" train --system "$system" --all-variants --seeds "$together" --steps "${STEPS[$system]}" \
    --out "$RUNS/$system" --skip-done --overwrite --quiet
  mkdir -p "policies/$system"
  for run in "$RUNS/$system"/*/; do
    variant=$(basename "$run")
    [ -f "$run/policy.json" ] || continue
    cp "$run/policy.npz" "policies/$system/$variant.npz"
    cp "$run/policy.json" "policies/$system/$variant.json"
    cp "$run/curves.csv" "policies/$system/${variant}_curves.csv"
    rm -f "policies/$system/$variant"/seed_*  # no stale seeds from an earlier, larger run
    ship_run "$run" "$system"
  done
  if [ "$together" = 1 ]; then  # the other seeds, one process each (merge_seed_runs.py then ships the best seed over all runs as the default)
    for ((k = 1; k < n; k++)); do
      "$EQTRACK" train --system "$system" --all-variants --seeds 1 --first-seed "$k" --steps "${STEPS[$system]}" \
        --out "$RUNS/${system}_seed$k" --skip-done --overwrite --quiet
      for run in "$RUNS/${system}_seed$k"/*/; do ship_run "$run" "$system"; done
    done
  fi
  if [ "$together" = 1 ] && [ "$n" -gt 1 ]; then  # one summary, learning curves and Fig. 1 over all seeds
    runs=("$RUNS/$system")
    for ((k = 1; k < n; k++)); do runs+=("$RUNS/${system}_seed$k"); done
    "${PYTHON:-.venv/bin/python}" scripts/merge_seed_runs.py "policies/$system" "${runs[@]}"
  else
    cp "$RUNS/$system/fig1_$system.png" "policies/$system/fig1_$system.png"
    cp "$RUNS/$system/summary.json" "policies/$system/summary.json"
  fi
done
# Robust variants (issue 15 §3, docs/robust_training.md): 10 seeds each on the system's recipe with a longer budget
# (the randomised MDP is harder; the curves still rose at the nominal one). Astrobee has two, both with a zero-offset
# actor, the command delay and the last 4 commands in the memory: se3_robust_zm (feedforward lift u = u_d + π̃) and
# se3_robust_ra (residual lift u = c(s) + 0.25 scale π̃ on the geometric controller, the reference state keeping
# the commands and no integral, trained with wider initial offsets: the profile's robust.variants); one seed per
# process (334-388 s a seed with two side by side: BENCHMARKS.md, "2026-12-25 (day, later)"; it replaced se3_robust_ri,
# whose correction spanned the whole actuator range). The quadrotor has se2xr_robust (feedforward lift) and
# se2xr_robust_ri (the residual on geometric_realistic with a zero-offset actor whose reference state keeps the
# commands and has no integral, trained with its own section changes, a command delay and the last 4 commands: the
# profile's robust.variants; one seed per process, ~750 s a seed with two side by side: BENCHMARKS.md, "2026-12-24
# (evening)").
# select-default (below) picks the deployed file among all of them.
# ROBUST_VARIANTS lists each system's robust variants; ROBUST_SPLIT gives each variant's seeds per process in order
# (e.g. "4 6": seeds 0-3, then 4-9, in two processes; the shipped files were trained with these splits, and are
# reproduced with them; whether a seed's numbers depend on its vmapped batch is not checked). ROBUST=0 skips them.
declare -A ROBUST_VARIANTS=([particle]="tr3_robust" [astrobee]="se3_robust_zm se3_robust_ra" [quadrotor]="se2xr_robust se2xr_robust_ri")
declare -A ROBUST_STEPS=([particle]=${PARTICLE_ROBUST_STEPS:-4000000} [astrobee]=${ASTROBEE_ROBUST_STEPS:-6000000}
                         [quadrotor]=${QUADROTOR_ROBUST_STEPS:-8000000})
declare -A ROBUST_SPLIT=([tr3_robust]="10" [se3_robust_zm]="1 1 1 1 1 1 1 1 1 1"
                         [se3_robust_ra]="1 1 1 1 1 1 1 1 1 1" [se2xr_robust]="5 5"
                         [se2xr_robust_ri]="1 1 1 1 1 1 1 1 1 1")
if [ "${ROBUST:-1}" = 1 ]; then
  for system in $SYSTEMS; do
    for variant in ${ROBUST_VARIANTS[$system]}; do
      first=0
      runs=()
      for n in ${ROBUST_SPLIT[$variant]}; do
        run="$RUNS/robust/${system}_${variant}_s$first-$((first + n - 1))"
        if [ ! -f "$run/run.json" ]; then  # a finished run is reused (delete $RUNS/robust to retrain)
          "$EQTRACK" train --system "$system" --variant "$variant" --seeds "$n" --first-seed "$first" \
            --steps "${ROBUST_STEPS[$system]}" --out "$run" --overwrite --quiet
        fi
        runs+=("$run")
        first=$((first + n))
      done
      "${PYTHON:-.venv/bin/python}" scripts/merge_variant_runs.py "policies/$system" "${runs[@]}"
    done
  done
fi
# The tracker's default per system: the best shipped policy (full reduction or robust, every seed) on the
# `realistic` plant among those no worse than the full reduction on `nominal` and divergence-free at every sweep
# point where the analytic controller is, with the evaluate protocol (policies/<system>/deployed.json;
# evaluation/deployment.py; ~15 min each for Astrobee and the quadrotor, most of it the sweeps).
for system in $SYSTEMS; do
  "$EQTRACK" select-default --system "$system" --quiet
done
echo "policies/ updated"
