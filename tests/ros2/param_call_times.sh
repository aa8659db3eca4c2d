#!/usr/bin/env bash
# How long does a ROS 2 tool's parameter call to one of our nodes take?
#
# Usage: tests/ros2/param_call_times.sh [--calls N] [--node NAME] [--domain D] [--limit S] [--drop FROM]
#   --calls N    calls, one after another, each a fresh rclpy process (default 40)
#   --node NAME  the node asked (default /follower_4)
#   --domain D   ROS_DOMAIN_ID of the run (default 203)
#   --limit S    "answered within" limit (default 2)
#   --drop FROM  each call is `drop_link.sh FROM TO`, then `... --restore`, in turn (TO from
#                NAME = /follower_TO): a get and a set, as the soak does (limit applies per call)
# Binaries come from $MAS_BIN (default target/release), as for launch.sh.
#
# Starts one long lockstep paper run (launch.sh), then runs
# `peer_params.py --node NAME --get dropped_links` N times (what drop_link.sh and
# `ros2 param get` do: discover the node, call /NAME/get_parameters), and prints the
# distribution of the wall time per call (start of python to its exit) and how many took
# longer than the limit. Exit 0 when every call succeeded within the limit.
set -uo pipefail
here=$(cd "$(dirname "$0")" && pwd)
root=$(cd "$here/../.." && pwd)
calls=40; node=/follower_4; domain=203; limit=2; drop=
usage() { sed -n '2,15p' "$0" | sed 's/^# \{0,1\}//'; }
while [ $# -gt 0 ]; do
  case "$1" in
    --calls) calls=$2; shift 2 ;;
    --node) node=$2; shift 2 ;;
    --domain) domain=$2; shift 2 ;;
    --limit) limit=$2; shift 2 ;;
    --drop) drop=$2; shift 2 ;;
    -h|--help) usage; exit 0 ;;
    *) echo "param_call_times.sh: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
  esac
done
[[ "$calls" =~ ^[0-9]+$ && "$calls" -ge 1 && "$domain" =~ ^[0-9]+$ && "$domain" -le 232 ]] \
  || { echo "param_call_times.sh: --calls must be >= 1 and --domain in 0..232" >&2; exit 2; }
[ -z "$drop" ] || [[ "$drop" =~ ^[0-9]+$ && "$node" =~ ^/follower_[0-9]+$ ]] \
  || { echo "param_call_times.sh: --drop FROM needs an agent number and --node /follower_TO" >&2; exit 2; }
what="peer_params.py --get"; [ -n "$drop" ] && what="drop_link.sh $drop ${node#/follower_} (and --restore)"
bash "$here/setup.sh" >/dev/null || exit 1
. "$here/env.sh"
export ROS_DOMAIN_ID=$domain
tmp=$(mktemp -d)
# long enough for every call (about 1 s each, 370 lockstep steps per second here)
t_end=$(( calls * 3 + 30 ))
bash "$root/launch_scripts/launch.sh" "$root/launch_scripts/scenarios/paper.toml" --out "$tmp/run" \
  --set "timing.t_end=$t_end" >"$tmp/launch.out" 2>&1 &
run=$!
# TERM, not INT: an asynchronous command of a script ignores SIGINT (bash), and launch.sh could not trap it
trap 'kill -TERM $run 2>/dev/null; wait $run 2>/dev/null; rm -rf "$tmp"' EXIT
for _ in $(seq 150); do [ -s "$tmp/run/run/step" ] && break; sleep 0.2; done
[ -s "$tmp/run/run/step" ] || { echo "param_call_times.sh: the run did not start:" >&2; cat "$tmp/launch.out" >&2; exit 1; }
: >"$tmp/times"
fails=0
for i in $(seq "$calls"); do
  s=$(date +%s%N)
  if [ -n "$drop" ]; then
    restore=; [ $((i % 2)) = 0 ] && restore=--restore
    DROP_LINK_TIMEOUT=30 bash "$root/launch_scripts/drop_link.sh" "$drop" "${node#/follower_}" $restore >"$tmp/call.out" 2>&1
  else
    python3 "$here/peer_params.py" --node "$node" --get dropped_links --timeout 30 >"$tmp/call.out" 2>&1
  fi
  rc=$?
  e=$(date +%s%N)
  echo "$(( (e - s) / 1000000 ))" >>"$tmp/times"
  if [ $rc -ne 0 ]; then fails=$((fails + 1)); echo "call $i failed (exit $rc): $(tail -1 "$tmp/call.out")" >&2; fi
  kill -0 $run 2>/dev/null || { echo "param_call_times.sh: the run ended after $i calls" >&2; break; }
done
python3 - "$tmp/times" "$limit" "$fails" "$node" "$what" <<'EOF'
import sys
ms = sorted(int(l) for l in open(sys.argv[1]) if l.strip())
limit, fails, node, what = float(sys.argv[2]), int(sys.argv[3]), sys.argv[4], sys.argv[5]
q = lambda p: ms[min(len(ms) - 1, int(round(p * (len(ms) - 1))))] / 1e3
over = sum(1 for m in ms if m / 1e3 > limit)
print(f"{len(ms)} calls of {what} to {node}: median {q(0.5):.2f} s, p90 {q(0.9):.2f} s, "
      f"max {ms[-1] / 1e3:.2f} s; {over} over {limit:g} s; {fails} failed")
sys.exit(0 if over == 0 and fails == 0 else 1)
EOF
