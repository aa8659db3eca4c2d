#!/usr/bin/env bash
# Fault study of the paper's example, every case a distributed lockstep run (one process per
# agent, launch.sh) on its own ROS_DOMAIN_ID:
#   nominal          no fault
#   drop23_hold      link 2->3 dropped on [3, 5) s, follower 3 holds the last value
#   drop23_disconnect  the same, the edge is removed from z_{3,1} and d_3 while down
#   loss02_20        20 % of the leader's messages to follower 2 lost (seed 7)
#   crash3           follower 3 killed (kill -9) at t = 4 s and restarted at t = 5 s, with
#                    timing.on_absent = "zero" (the plant goes on, u_3 = 0 meanwhile)
#   crash3_wait      follower 3 killed at t = 4 s under the default on_absent = "wait": it
#                    resumes from its checkpoint and the run equals nominal byte for byte
# and writes DIR/report.md: a table of settling, worst error after T, deadline misses, missing
# samples and rejections per case, with links to each case's plots (DIR/<case>/*.png).
#
# Usage: launch_scripts/fault_study.sh [--out DIR] [--domain ID] [--set KEY=VALUE ...]
#   --out DIR     default results/fault-study-<UTC timestamp>
#   --domain ID   first ROS_DOMAIN_ID (default 40; cases use ID .. ID+5)
#   --set K=V     applied to every case (e.g. --set timing.t_end=8)
# Builds the release binaries first. Exit status: 0 report written, 1 a case failed to run.
set -uo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
usage() { sed -n '2,19p' "$0" | sed 's/^# \{0,1\}//'; }
out="results/fault-study-$(date -u +%Y%m%d-%H%M%S)"
domain=40; sets=()
while [ $# -gt 0 ]; do
  case "$1" in
    -h|--help) usage; exit 0 ;;
    --out) out="${2:?--out needs a directory}"; shift 2 ;;
    --domain) domain="${2:?--domain needs an id}"; shift 2
      [[ "$domain" =~ ^[0-9]+$ ]] && [ "$domain" -le 227 ] || { echo "fault_study.sh: --domain: expected 0..227, got '$domain'" >&2; exit 2; } ;;
    --set) sets+=(--set "${2:?--set needs KEY=VALUE}"); shift 2 ;;
    *) echo "fault_study.sh: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
  esac
done
cd "$root" || exit 2
cargo build --release --quiet --bins -p mas-agents -p mas-leader || exit 1
bin=${MAS_BIN:-$root/target/release}
scenario=launch_scripts/scenarios/paper.toml
mkdir -p "$out" || exit 2
dt=$("$bin/mas" info --scenario "$scenario" "${sets[@]}" | sed -n 's/^dt=//p')
[ -n "$dt" ] || exit 2
step_of() { awk -v t="$1" -v dt="$dt" 'BEGIN { printf "%d", t / dt + 0.5 }'; }
t_of() { awk -v k="$1" -v dt="$dt" 'BEGIN { print k * dt }'; }

failed=0
run_case() { # name, domain offset, launch.sh arguments...
  local name=$1 off=$2; shift 2
  echo "fault_study.sh: case $name" >&2
  ROS_DOMAIN_ID=$((domain + off)) "$root/launch_scripts/launch.sh" "$scenario" --out "$out/$name" "${sets[@]}" "$@" \
    >"$out/$name.out" 2>&1
  [ -f "$out/$name/summary.json" ] || { echo "fault_study.sh: case $name wrote no summary; see $out/$name.out" >&2; failed=1; }
}

run_case nominal 0
run_case drop23_hold 1 --set 'faults=[{link="2->3",from=3.0,until=5.0}]' --set controller.link_policy=hold
run_case drop23_disconnect 2 --set 'faults=[{link="2->3",from=3.0,until=5.0}]' --set controller.link_policy=disconnect
run_case loss02_20 3 --set 'faults=[{link="0->2",loss=0.2,seed=7}]'

# crash3: launch with --restart, kill -9 follower 3 once the plant reaches t = 4 s and keep it
# down (hold) until t = 5 s
kill_at=$(step_of 4.0); back_at=$(step_of 5.0)
crash_dir="$out/crash3"
rm -rf "$crash_dir"
# under on_absent = "zero" the plant goes on without follower 3 (u_3 = 0) while it is held down
ROS_DOMAIN_ID=$((domain + 4)) "$root/launch_scripts/launch.sh" "$scenario" --out "$crash_dir" "${sets[@]}" --restart \
  --set 'timing.on_absent="zero"' >"$out/crash3.out" 2>&1 &
launch_pid=$!
at_step() { # wait until the plant is at step >= $1 (or the launch ended)
  while kill -0 "$launch_pid" 2>/dev/null; do
    s=$(cat "$crash_dir/run/step" 2>/dev/null || echo 0)
    [ "${s:-0}" -ge "$1" ] && return 0
    sleep 0.005
  done
  return 1
}
crash_note="follower 3 was not killed: the run ended first"
if at_step "$kill_at"; then
  "$root/launch_scripts/kill_agent.sh" "$crash_dir" follower_3 --hold 2>>"$out/crash3.out"
  killed=$(cat "$crash_dir/run/step")
  if at_step "$back_at"; then
    "$root/launch_scripts/kill_agent.sh" "$crash_dir" follower_3 --release
    released=$(cat "$crash_dir/run/step")
    crash_note="follower 3 killed at step $killed (t = $(t_of "$killed") s), restart released at step $released (t = $(t_of "$released") s)"
  fi
fi
wait "$launch_pid"
[ -f "$crash_dir/summary.json" ] || { echo "fault_study.sh: case crash3 wrote no summary; see $out/crash3.out" >&2; failed=1; }
rejoined=$(grep -h "joined the run at step" "$crash_dir/logs/follower_3.log" 2>/dev/null | sed -n 's/.*joined the run at step \([0-9]*\).*/\1/p' | head -1)
[ -n "$rejoined" ] && crash_note="$crash_note; it rejoined at step $rejoined (t = $(t_of "$rejoined") s) with filter and estimates re-initialised"

# the same kill under the default on_absent = "wait": simulated time waits, follower 3 resumes
# from its checkpoint after launch.sh's restart delay, and the run is the nominal one
wait_dir="$out/crash3_wait"
rm -rf "$wait_dir"
ROS_DOMAIN_ID=$((domain + 5)) "$root/launch_scripts/launch.sh" "$scenario" --out "$wait_dir" "${sets[@]}" --restart \
  >"$out/crash3_wait.out" 2>&1 &
launch_pid=$!
crash_dir=$wait_dir
wait_note="follower 3 was not killed: the run ended first"
if at_step "$kill_at"; then
  "$root/launch_scripts/kill_agent.sh" "$wait_dir" follower_3 2>>"$out/crash3_wait.out"
  wait_note="follower 3 killed at step $(cat "$wait_dir/run/step") and restarted by launch.sh 1 s later"
fi
wait "$launch_pid"
[ -f "$wait_dir/summary.json" ] || { echo "fault_study.sh: case crash3_wait wrote no summary; see $out/crash3_wait.out" >&2; failed=1; }
if cmp -s "$wait_dir/trajectories.csv" "$out/nominal/trajectories.csv"; then
  wait_note="$wait_note; trajectories.csv is byte-identical to the nominal run's"
else
  wait_note="$wait_note; trajectories.csv DIFFERS from the nominal run's"
fi

cases=()
for c in nominal drop23_hold drop23_disconnect loss02_20 crash3 crash3_wait; do
  [ -f "$out/$c/summary.json" ] && cases+=(--case "$c=$out/$c")
done
{
  echo "# Fault study: the paper's example under link faults and a crash"
  echo
  echo "Distributed lockstep runs (one process per agent), $(date -u +%Y-%m-%dT%H:%M:%SZ), \`launch_scripts/fault_study.sh${sets[*]:+ ${sets[*]}}\`."
  echo "T = 2 s, nu = 16/121; settling = first time after which |z_{j,1}| stays <= nu."
  echo
  "$bin/mas" compare "${cases[@]}"
  echo
  echo "- drop23_*: link 2->3 down on [3, 5) s (shaded on the plots). loss02_20: link 0->2 loses 20 % of its messages (seeded)."
  echo "- crash3 (timing.on_absent = \"zero\"): $crash_note. While it was down the plant applied u_3 = 0 once it was absent (after timing.absent_after deadline misses) and follower 4 fell back on its link policy for 3->4."
  echo "- crash3_wait (the default timing.on_absent = \"wait\"): $wait_note."
  echo
  echo "Plots (z1, outputs, control, estimates, filters) per case:"
  for c in nominal drop23_hold drop23_disconnect loss02_20 crash3 crash3_wait; do
    [ -f "$out/$c/z1.png" ] && echo "- $c: [z1]($c/z1.png), [outputs]($c/outputs.png), [control]($c/control.png), [chi_hat]($c/chi_hat.png); events: $c/run/events.log"
  done
} >"$out/report.md"
cat "$out/report.md"
echo "fault_study.sh: wrote $out/report.md" >&2
exit $failed
