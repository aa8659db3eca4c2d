#!/usr/bin/env bash
# How fast does a ROS 2 (Fast DDS, rclpy) node match every endpoint of a paper run?
#
# Usage: tests/ros2/match_times.sh [--tries N] [--out DIR] [--domains LO-HI] [--t-end S]
#                                  [--late-after S] [--limit S] [--keep]
#   --tries N       tries (default 20), each a fresh 7-process run (launch.sh, paper.toml)
#   --out DIR       where the tries go (default: a temporary directory, removed unless --keep)
#   --domains LO-HI ROS_DOMAIN_IDs to use, one per try, round robin (default 60-79)
#   --t-end S       timing.t_end of each run (default 3)
#   --late-after S  the second peer starts S seconds after the run (default 1)
#   --limit S       "matched within" limit (default 1)
# Binaries come from $MAS_BIN (default target/release), as for launch.sh.
#
# Each try: tests/ros2/match_peer.py "match_early" starts BEFORE the run and waits for
# READY; the run starts; "match_late" starts DURING the run. Both subscribe to every
# topic of the run and publish on every topic our nodes read (bogus agent id 99, rejected;
# /clock is matched but never written). tests/ros2/match_times.py then prints, per peer and
# direction, the distribution of (match time - time both endpoints existed) over every
# endpoint of ours, and "k/N tries with every endpoint matched within LIMIT s". Exit 0 when
# every try of both peers matched everything within the limit.
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
tries=20; out=""; lo=60; hi=79; t_end=3; late_after=1; limit=1; keep=0
usage() { sed -n '2,21p' "$0" | sed 's/^# \{0,1\}//'; }
while [ $# -gt 0 ]; do
  case "$1" in
    --tries) tries=$2; shift 2 ;;
    --out) out=$2; keep=1; shift 2 ;;
    --domains) lo=${2%-*}; hi=${2#*-}; shift 2 ;;
    --t-end) t_end=$2; shift 2 ;;
    --late-after) late_after=$2; shift 2 ;;
    --limit) limit=$2; shift 2 ;;
    --keep) keep=1; shift ;;
    -h|--help) usage; exit 0 ;;
    *) echo "match_times.sh: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
  esac
done
[[ "$tries" =~ ^[0-9]+$ && "$lo" =~ ^[0-9]+$ && "$hi" =~ ^[0-9]+$ && "$lo" -le "$hi" && "$hi" -le 232 ]] \
  || { echo "match_times.sh: bad --tries or --domains" >&2; exit 2; }
. "$here/env.sh" || exit 2
[ -n "$out" ] || out=$(mktemp -d /tmp/match_times.XXXXXX)
mkdir -p "$out" || exit 2
# our nodes log RustDDS's "Matched new remote writer" lines (the rest of RustDDS stays quiet)
export RUST_LOG="${RUST_LOG:-info,rustdds=off,rustdds::rtps::reader=info,ros2_client=error}"

pgids=()
cleanup() {
  for g in "${pgids[@]}"; do kill -TERM -- "-$g" 2>/dev/null; done
  sleep 0.3
  for g in "${pgids[@]}"; do kill -KILL -- "-$g" 2>/dev/null; done
  pgids=()
}
trap 'cleanup; exit 130' INT TERM
trap cleanup EXIT

wait_ready() { # file, seconds
  local i
  for i in $(seq 1 $(( $2 * 20 ))); do grep -q READY "$1" 2>/dev/null && return 0; sleep 0.05; done
  return 1
}

dirs=()
for i in $(seq 1 "$tries"); do
  d="$out/try$(printf %02d "$i")"; rm -rf "$d"; mkdir -p "$d"; dirs+=("$d")
  export ROS_DOMAIN_ID=$(( lo + (i - 1) % (hi - lo + 1) ))
  dur=$(awk -v t="$t_end" 'BEGIN { print t + 60 }')
  setsid python3 "$here/match_peer.py" --name match_early --duration "$dur" --out "$d/early.json" \
    >"$d/early.out" 2>"$d/early.err" &
  pe=$!; pgids+=("$pe")
  wait_ready "$d/early.out" 30 || { echo "try $i: match_early never became READY" >&2; cat "$d/early.err" >&2; }
  setsid "$root/launch_scripts/launch.sh" "$root/launch_scripts/scenarios/paper.toml" --out "$d/run" \
    --set "timing.t_end=$t_end" >"$d/launch.out" 2>&1 &
  pl=$!; pgids+=("$pl")
  sleep "$late_after"
  setsid python3 "$here/match_peer.py" --name match_late --duration "$dur" \
    --out "$d/late.json" >"$d/late.out" 2>"$d/late.err" &
  pp=$!; pgids+=("$pp")
  # (bash's wait, unlike a foreground command, lets the INT/TERM trap run at once)
  setsid bash -c "sleep 180; kill -TERM -- -$pl" 2>/dev/null & wd=$!
  wait "$pl"; rc=$?
  kill -- "-$wd" 2>/dev/null; wait "$wd" 2>/dev/null
  # the run is over: the peers write their JSON on SIGTERM
  kill -TERM "$pe" "$pp" 2>/dev/null
  setsid bash -c "sleep 10; kill -KILL $pe $pp" 2>/dev/null & wd=$!
  wait "$pe" "$pp" 2>/dev/null
  kill -- "-$wd" 2>/dev/null; wait "$wd" 2>/dev/null
  cleanup
  printf 'try %2d  ROS_DOMAIN_ID=%s  launch.sh exit %s\n' "$i" "$ROS_DOMAIN_ID" "$rc" >&2
done
python3 "$here/match_times.py" --limit "$limit" "${dirs[@]}"; st=$?
if [ "$keep" = 1 ]; then echo "tries kept in $out" >&2; else rm -rf "$out"; fi
exit "$st"
