#!/usr/bin/env bash
# Crash-tests a running launch: kill -9 one agent of a run started by launch.sh.
#
# Usage: launch_scripts/kill_agent.sh RUN_DIR NAME [--hold | --release]
#   NAME       recorder, leader, plant or follower_J (as in RUN_DIR/run/NAME.pid)
#   --hold     keep it down: `launch.sh --restart` waits until --release before restarting it
#   --release  only lift the hold (the agent is restarted at once)
# Without --restart, launch.sh treats the kill as a failure and stops the run.
set -uo pipefail
usage() { sed -n '2,8p' "$0" | sed 's/^# \{0,1\}//'; }
[ $# -ge 2 ] || { usage >&2; exit 2; }
dir=$1 name=$2 mode=${3:-}
case "$mode" in ""|--hold|--release) ;; *) echo "kill_agent.sh: unknown argument '$mode'" >&2; usage >&2; exit 2 ;; esac
[[ "$name" =~ ^(recorder|leader|plant|follower_[1-9][0-9]*)$ ]] ||
  { echo "kill_agent.sh: NAME: expected recorder, leader, plant or follower_J, got '$name'" >&2; exit 2; }
run="$dir/run"
[ -d "$run" ] || { echo "kill_agent.sh: $run not found: is RUN_DIR a launch.sh --out directory?" >&2; exit 2; }
if [ "$mode" = --release ]; then
  rm -f "$run/$name.hold"; exit 0
fi
pidfile="$run/$name.pid"
[ -f "$pidfile" ] || { echo "kill_agent.sh: $pidfile not found" >&2; exit 2; }
pid=$(cat "$pidfile")
[ "$mode" = --hold ] && touch "$run/$name.hold"
if ! kill -KILL "$pid" 2>/dev/null; then
  echo "kill_agent.sh: $name (pid $pid) is not running" >&2; exit 1
fi
echo "kill_agent.sh: killed $name (pid $pid) at step $(cat "$run/step" 2>/dev/null || echo '?')" >&2
