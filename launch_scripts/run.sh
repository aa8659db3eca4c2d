#!/usr/bin/env bash
# The main job: the paper's example with its report (trajectories.csv, summary.json, plots).
# Usage: launch_scripts/run.sh [--out DIR]     (default results/<UTC timestamp>)
set -euo pipefail
cd "$(dirname "$0")/.."
out="results/$(date -u +%Y%m%d-%H%M%S)"
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out="${2:?--out needs a directory}"; shift 2 ;;
    -h|--help) sed -n '2,3p' "$0"; exit 0 ;;
    *) echo "run.sh: unknown argument '$1' (expected --out DIR)" >&2; exit 2 ;;
  esac
done
cargo build --release -p mas-agents --bin mas
./target/release/mas simulate --scenario launch_scripts/scenarios/paper.toml --out "$out"
