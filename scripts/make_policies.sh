#!/usr/bin/env bash
# Regenerates the shipped policies/ (all 8 variants), their learning curves and one Fig. 1 panel
# per system, with `eqtrack train --all-variants` (same config and seeds for every variant).
#   make policies            # or: bash scripts/make_policies.sh
# Override with SEEDS=... (or PARTICLE_SEEDS=... etc.), PARTICLE_STEPS=..., ASTROBEE_STEPS=..., QUADROTOR_STEPS=..., RUNS=...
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
SEEDS=${SEEDS:-2}
# Astrobee trains one seed per run: two vmapped Astrobee seeds deadlock XLA:CPU (jax 0.10.2) on this
# machine (every thread parked on a futex after ~20 CPU-s; one seed, or two of the other systems, run fine).
declare -A NSEEDS=(
  [particle]=${PARTICLE_SEEDS:-$SEEDS}
  [astrobee]=${ASTROBEE_SEEDS:-1}
  [quadrotor]=${QUADROTOR_SEEDS:-$SEEDS}
)
RUNS=${RUNS:-runs/policies}
declare -A STEPS=(
  [particle]=${PARTICLE_STEPS:-2000000}
  [astrobee]=${ASTROBEE_STEPS:-3000000}
  [quadrotor]=${QUADROTOR_STEPS:-8000000}
)
SYSTEMS=${SYSTEMS:-particle astrobee quadrotor}
for system in $SYSTEMS; do
  "$EQTRACK" train --system "$system" --all-variants --seeds "${NSEEDS[$system]}" --steps "${STEPS[$system]}" \
    --out "$RUNS/$system" --skip-done --quiet
  mkdir -p "policies/$system"
  for run in "$RUNS/$system"/*/; do
    variant=$(basename "$run")
    [ -f "$run/policy.json" ] || continue
    cp "$run/policy.npz" "policies/$system/$variant.npz"
    cp "$run/policy.json" "policies/$system/$variant.json"
    cp "$run/curves.csv" "policies/$system/${variant}_curves.csv"
  done
  cp "$RUNS/$system/fig1_$system.png" "policies/$system/fig1_$system.png"
  cp "$RUNS/$system/summary.json" "policies/$system/summary.json"
done
echo "policies/ updated"
