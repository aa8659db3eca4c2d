#!/usr/bin/env bash
# The main job: builds (release) and runs the paper's example distributed, one process per
# agent over DDS (leader, 4 followers, plant, recorder), then prints the summary table. The
# report (trajectories.csv, summary.json, plots, logs) goes to DIR.
# Usage: launch_scripts/run.sh [--out DIR] [--set KEY=VALUE ...]   (default results/<UTC timestamp>)
set -euo pipefail
cd "$(dirname "$0")/.."
args=()
out="results/$(date -u +%Y%m%d-%H%M%S)"
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out="${2:?--out needs a directory}"; shift 2 ;;
    --set) args+=(--set "${2:?--set needs KEY=VALUE}"); shift 2 ;;
    -h|--help) sed -n '2,5p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "run.sh: unknown argument '$1' (expected --out DIR, --set KEY=VALUE)" >&2; exit 2 ;;
  esac
done
cargo build --release --workspace --bins
exec launch_scripts/launch.sh launch_scripts/scenarios/paper.toml --out "$out" "${args[@]}"
