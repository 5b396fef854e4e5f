#!/usr/bin/env bash
# Regenerate the fixture bags test/fixtures/bags/<system>/ (used by test/test_replay.py).
#
#   scripts/make_fixture_bags.sh                 # all systems, shipped full-reduction policies
#   SYSTEMS="particle" scripts/make_fixture_bags.sh
#   CONTROLLER=analytic scripts/make_fixture_bags.sh   # analytic baselines instead
#   CONTROLLER=auto scripts/make_fixture_bags.sh       # the shipped policy where there is one, else analytic
#
# Each bag is a 3 s lockstep closed_loop flight (seed 0) recorded by closed_loop's recorder, then
# checked: `eqtrack replay --offline` must reproduce its commands (--tolerance 1e-5). Re-run this
# whenever the control step, a controller or a shipped policy changes on purpose: the fixtures pin
# what the tracker commands, so test_replay.py fails until they are regenerated.
set -euo pipefail
cd "$(dirname "$0")/.."
BIN=${BIN:-$PWD/.venv/bin}
DURATION=${DURATION:-3}
SYSTEMS=${SYSTEMS:-particle astrobee quadrotor}
CONTROLLER=${CONTROLLER:-policy}
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-$((RANDOM % 100 + 100))}
tmp=$(mktemp -d)
trap 'rm -rf "$tmp"' EXIT

for system in $SYSTEMS; do
  out=test/fixtures/bags/$system
  ctrl=()
  mode=$CONTROLLER
  if [ "$mode" = auto ]; then
    if "$BIN/python" -c "from eqtrack_ros.policy import default_policy_path as p; import sys; sys.exit(not p('$system').is_file())"; then
      mode=policy
    else
      mode=analytic
      echo "   $system: no shipped policy, recording the analytic baseline" >&2
    fi
  fi
  if [ "$mode" = analytic ]; then
    ctrl=(--controller "$("$BIN/python" -c "from eqtrack_ros.controllers import controller_names as n; print(n('$system')[0])")")
  elif [ "$mode" != policy ]; then
    ctrl=(--controller "$mode")
  fi
  rm -rf "$tmp/$system" "$tmp/$system.logs"
  echo "== $system: closed_loop ${ctrl[*]:-(shipped policy)} for $DURATION s" >&2
  "$BIN/closed_loop" --system "$system" "${ctrl[@]}" --duration "$DURATION" --seed 0 \
      --bag "$tmp/$system" --json "$tmp/$system.json" > /dev/null
  "$BIN/eqtrack" replay --offline "$tmp/$system" --tolerance 1e-5 > "$tmp/$system.replay.txt"
  rm -rf "$out"
  mkdir -p "$(dirname "$out")"
  # rosbags names the .mcap after the directory; keep that name consistent with the fixture path
  mv "$tmp/$system" "$out"
  echo "   $(du -sh "$out" | cut -f1) $out; offline replay:" >&2
  sed -n 2,3p "$tmp/$system.replay.txt" >&2
done
