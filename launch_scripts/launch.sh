#!/usr/bin/env bash
# Starts one process per agent of a scenario: recorder, leader, N followers, plant, each a
# ROS 2 node on the domain $ROS_DOMAIN_ID (default 0), with a log file each under DIR/logs.
# Stops all of them when any fails or on Ctrl-C; exits non-zero if a node failed.
#
# Usage: launch_scripts/launch.sh SCENARIO [--out DIR] [--set KEY=VALUE ...] [--stats]
#   --out DIR    where the recorder writes the report (default results/<UTC timestamp>)
#   --set K=V    scenario overrides, as for `mas simulate`
#   --stats      nodes write per-step timing CSVs under DIR/stats (used by the benchmark)
# Binaries come from $MAS_BIN (default target/release of this checkout; build them first with
# `cargo build --release`).
set -uo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
bin=${MAS_BIN:-$root/target/release}
usage() { sed -n '2,11p' "$0" | sed 's/^# \{0,1\}//'; }
[ $# -ge 1 ] || { usage >&2; exit 2; }
case "$1" in -h|--help) usage; exit 0 ;; esac
scenario=$1; shift
out="results/$(date -u +%Y%m%d-%H%M%S)"
sets=(); stats=0
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out="${2:?--out needs a directory}"; shift 2 ;;
    --set) sets+=(--set "${2:?--set needs KEY=VALUE}"); shift 2 ;;
    --stats) stats=1; shift ;;
    *) echo "launch.sh: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
  esac
done
for b in mas leader follower plant recorder; do
  [ -x "$bin/$b" ] || { echo "launch.sh: $bin/$b not found: run 'cargo build --release' first" >&2; exit 2; }
done
mkdir -p "$out/logs" || exit 2
resolved="$out/scenario.toml"
"$bin/mas" resolve --scenario "$scenario" "${sets[@]}" --out "$resolved" || exit 2
followers=$("$bin/mas" info --scenario "$resolved" | sed -n 's/^followers=//p')
[ -n "$followers" ] || { echo "launch.sh: cannot read the number of followers" >&2; exit 2; }
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-0}
[ "$stats" = 1 ] && mkdir -p "$out/stats"
statarg() { [ "$stats" = 1 ] && echo "--stats=$out/stats/$1.csv"; }

declare -A name_of=()
pids=()
start() { # name, command...
  local name=$1; shift
  "$@" >"$out/logs/$name.out" 2>"$out/logs/$name.log" &
  pids+=($!); name_of[$!]=$name
}
stop_all() {
  for p in "${pids[@]}"; do kill -TERM "$p" 2>/dev/null; done
  sleep 0.5
  for p in "${pids[@]}"; do kill -KILL "$p" 2>/dev/null; done
  wait 2>/dev/null
}
trap 'echo "launch.sh: interrupted, stopping all nodes" >&2; stop_all; exit 130' INT TERM

start recorder "$bin/recorder" --scenario "$resolved" --out "$out"
start leader "$bin/leader" --scenario "$resolved"
for j in $(seq 1 "$followers"); do
  start "follower_$j" "$bin/follower" --scenario "$resolved" --index "$j" $(statarg "follower_$j")
done
start plant "$bin/plant" --scenario "$resolved" $(statarg plant)
echo "launch.sh: ROS_DOMAIN_ID=$ROS_DOMAIN_ID, $((followers + 3)) processes, logs in $out/logs" >&2

status=0
left=${#pids[@]}
while [ "$left" -gt 0 ]; do
  wait -n -p done_pid; rc=$?
  [ -n "${done_pid:-}" ] || break
  left=$((left - 1))
  if [ "$rc" -ne 0 ]; then
    echo "launch.sh: ${name_of[$done_pid]} failed (exit $rc), stopping the others; see $out/logs/${name_of[$done_pid]}.log:" >&2
    tail -n 5 "$out/logs/${name_of[$done_pid]}.log" >&2
    status=1
    stop_all
    break
  fi
done
cat "$out/logs/recorder.out"
exit $status
