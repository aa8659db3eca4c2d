#!/usr/bin/env bash
# The main job: builds (release) and runs the paper's example distributed, one process per
# agent over DDS (leader, 4 followers, plant, recorder), then prints the summary table. The
# report (trajectories.csv, summary.json, plots, logs) goes to DIR.
# Usage: launch_scripts/run.sh [--out DIR] [--set KEY=VALUE ...] [--wait-for TOPIC=COUNT ...]
#                              [--secure KEYSTORE] [--no-build] [--live [PORT]]
#   (default DIR results/<UTC timestamp>; --wait-for: as for launch.sh, step 0 waits for COUNT
#   subscriptions from outside the run on TOPIC; --secure: DDS Security, the keystore made first
#   with keystore.sh if KEYSTORE does not exist yet; --live: the live view, a Foxglove
#   WebSocket server on ws://localhost:PORT (default 8765) streaming every topic as the run
#   goes, see docs/src/live.md; --no-build: use the binaries already in $MAS_BIN, default
#   target/release)
set -euo pipefail
cd "$(dirname "$0")/.."
args=(); secure=(); waits=(); live=(); build=1
out="results/$(date -u +%Y%m%d-%H%M%S)"
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out="${2:?--out needs a directory}"; shift 2 ;;
    --set) args+=(--set "${2:?--set needs KEY=VALUE}"); shift 2 ;;
    --wait-for) waits+=(--wait-for "${2:?--wait-for needs TOPIC=COUNT}"); shift 2 ;;
    --secure) secure=(--secure "${2:?--secure needs a keystore directory}"); shift 2 ;;
    --no-build) build=0; shift ;;
    --live) live=(--live); shift
      if [[ "${1:-}" =~ ^[0-9]+$ ]]; then live+=("$1"); shift; fi ;;
    -h|--help) sed -n '2,12p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "run.sh: unknown argument '$1' (expected --out DIR, --set KEY=VALUE, --wait-for TOPIC=COUNT, --secure KEYSTORE, --live [PORT], --no-build)" >&2; exit 2 ;;
  esac
done
if [ "$build" = 1 ]; then
  bash launch_scripts/deps.sh
  cargo build --release --bins
fi
scenario=launch_scripts/scenarios/paper.toml
if [ "${#secure[@]}" -gt 0 ] && [ ! -d "${secure[1]}/enclaves" ]; then
  launch_scripts/keystore.sh "$scenario" "${secure[1]}" "${args[@]}"
fi
exec launch_scripts/launch.sh "$scenario" --out "$out" "${args[@]}" "${waits[@]}" "${secure[@]}" "${live[@]}"
