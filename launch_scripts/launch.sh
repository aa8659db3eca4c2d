#!/usr/bin/env bash
# Starts one process per agent of a scenario: recorder, leader, N followers, plant, each a
# ROS 2 node on the domain $ROS_DOMAIN_ID (default 0), with a log file each under DIR/logs.
# Stops all of them when any fails or on Ctrl-C; exits non-zero if a node failed.
#
# Usage: launch_scripts/launch.sh SCENARIO [--out DIR] [--set KEY=VALUE ...] [--stats]
#                                 [--wait-for TOPIC=COUNT ...] [--restart]
#                                 [--restart-delay SECONDS] [--secure KEYSTORE] [--no-pin]
#                                 [--per-process K] [--live [PORT]] [--live-queue N]
#                                 [--progress] [--dry-run]
#   --out DIR    where the recorder writes the report (default results/<UTC timestamp>)
#   --set K=V    scenario overrides, as for `mas simulate`
#   --wait-for TOPIC=COUNT  TOPIC's writer waits before step 0 until COUNT subscriptions from
#                outside the run have matched (timing.wait_for_subscribers; at most
#                timing.discovery_timeout_s), e.g. --wait-for /follower_1/state=1 for a
#                `ros2 topic echo` you start after the run. Observers that exist already are
#                always waited for (timing.observer_wait_s).
#   --stats      nodes write per-step timing CSVs under DIR/stats (used by the benchmark), row by
#                row as they go; a restarted node appends to its own
#   --restart    any node killed by a signal (kill -9, a crash) is started again after
#                --restart-delay seconds (default 1), or, if DIR/run/NAME.hold exists, once it
#                is removed (launch_scripts/kill_agent.sh). A restarted leader joins at the
#                current step; a restarted recorder resumes its record; the plant and
#                the followers checkpoint every step (DIR/run/NAME.checkpoint.json) and a
#                restarted one resumes from its checkpoint. A node that is stopped (SIGSTOP,
#                Ctrl-Z) and continued needs none of this: it carries on (with or without
#                --restart).
#   --secure KS  DDS Security for every node: ROS_SECURITY_ENABLE=true, ROS_SECURITY_STRATEGY=Enforce,
#                ROS_SECURITY_KEYSTORE=KS, and each node's enclave /NAME (`--ros-args --enclave`);
#                make KS with launch_scripts/keystore.sh for this scenario and domain.
#   --per-process K  K followers per process (default 1: one process per agent), as ROS 2
#                composition does: followers 1..K in the process named followers_1-K, and so on.
#                Each follower is still its own ROS 2 node (name, topics, parameters, report,
#                checkpoint DIR/run/follower_J.checkpoint.json); the process has one DDS
#                participant. With --restart a killed process restarts its followers, each from
#                its checkpoint. Not with --secure (an enclave is one node's).
#   --no-pin     let the kernel place every node. By default the plant and each follower run on
#                one core each (taskset; round robin over the cores, the plant on the first):
#                a node's DDS threads and its control loop then hand samples over on one core.
#                The recorder, which nobody waits for within a step, runs on any core, at
#                nice 19 while it keeps up and at 0 when it falls behind (--nice 19).
#                See docs/src/benchmarks.md, "Where a distributed step's time goes".
#   --progress   print the plant's step, the step rate and the time left, once a second (on a
#                terminal that is the default, as one line rewritten in place; --progress makes
#                it a line each second wherever stderr goes): "step K/N (P%), R steps/s, ETA S s"
#   --live [PORT]  also start the live view (node /live, binary live): a Foxglove WebSocket
#                server on 127.0.0.1:PORT (default 8765) streaming every topic of the run, the
#                run's simulated time as its time; open ws://localhost:PORT in the Foxglove app
#                (docs/src/live.md; layout launch_scripts/foxglove/mas-layout.json). It ends with
#                the run; a viewer too slow to keep up loses frames (counted in its report),
#                never slows the run.
#   --live-queue N  frames each live view client's queue holds (default 4096)
#   --dry-run    start nothing: resolve the scenario into DIR/scenario.toml and print the plan,
#                one line per node in start order: NAME, then the command it would run
#                (shell-quoted words, as bash's printf %q writes them). The launch file
#                launch_scripts/mas.launch.xml is checked against this plan.
# DIR/run holds NAME.pid (current pid), step (the plant's step, every /clock period),
# events.log (starts, exits, restarts, with the step; and "discovered after S s": how long from
# the launch until step 0 began, which it also prints) and the nodes' end-of-run reports
# (NAME.report.jsonl, via MAS_RUN_DIR), folded into summary.json at the end. Binaries come
# from $MAS_BIN (default target/release of this checkout; build them with `cargo build --release`).
set -uo pipefail
# the whole script is one compound command, read before it runs: editing this file during a run
# cannot break the run
{
root=$(cd "$(dirname "$0")/.." && pwd)
bin=${MAS_BIN:-$root/target/release}
usage() { awk 'NR == 1 { next } /^#/ { sub(/^# ?/, ""); print; next } { exit }' "$0"; }
[ $# -ge 1 ] || { usage >&2; exit 2; }
case "$1" in -h|--help) usage; exit 0 ;; esac
scenario=$1; shift
out="results/$(date -u +%Y%m%d-%H%M%S)"
sets=(); stats=0; restart=0; delay=1; secure=; waits=(); pin=1; dry=0; progress=0; live=; live_queue=4096; per=1
[ -t 2 ] && progress=tty
while [ $# -gt 0 ]; do
  case "$1" in
    --out) out="${2:?--out needs a directory}"; shift 2 ;;
    --set) sets+=(--set "${2:?--set needs KEY=VALUE}"); shift 2 ;;
    --stats) stats=1; shift ;;
    --wait-for)
      w="${2:?--wait-for needs TOPIC=COUNT}"; shift 2
      [[ "$w" =~ ^(/[A-Za-z0-9_/]+)=([1-9][0-9]*)$ ]] || { echo "launch.sh: --wait-for: expected TOPIC=COUNT such as /follower_1/state=1, got '$w'" >&2; exit 2; }
      waits+=("\"${BASH_REMATCH[1]}\" = ${BASH_REMATCH[2]}") ;;
    --restart) restart=1; shift ;;
    --no-pin) pin=0; shift ;;
    --per-process)
      per="${2:?--per-process needs a number of followers}"; shift 2
      [[ "$per" =~ ^[1-9][0-9]*$ ]] || { echo "launch.sh: --per-process: expected a number of followers per process >= 1, got '$per'" >&2; exit 2; } ;;
    --dry-run) dry=1; shift ;;
    --progress) progress=lines; shift ;;
    --live) live=8765; shift
      if [[ "${1:-}" =~ ^[0-9]+$ ]]; then live=$1; shift; fi
      [ "$live" -ge 1 ] && [ "$live" -le 65535 ] || { echo "launch.sh: --live: expected a port 1-65535, got '$live'" >&2; exit 2; } ;;
    --live-queue)
      live_queue="${2:?--live-queue needs a number of frames}"; shift 2
      [[ "$live_queue" =~ ^[1-9][0-9]*$ ]] || { echo "launch.sh: --live-queue: expected a number of frames >= 1, got '$live_queue'" >&2; exit 2; } ;;
    --secure) secure="${2:?--secure needs a keystore directory}"; shift 2
      [ -d "$secure/enclaves" ] || { echo "launch.sh: --secure $secure: no enclaves/ there; make it with launch_scripts/keystore.sh SCENARIO $secure" >&2; exit 2; }
      secure=$(cd "$secure" && pwd) ;;
    --restart-delay)
      delay="${2:?--restart-delay needs seconds}"; shift 2
      [[ "$delay" =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "launch.sh: --restart-delay: expected seconds >= 0, got '$delay'" >&2; exit 2; } ;;
    *) echo "launch.sh: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
  esac
done
for b in mas leader follower plant recorder ${live:+live}; do
  [ -x "$bin/$b" ] || { echo "launch.sh: $bin/$b not found: run 'cargo build --release' first" >&2; exit 2; }
done
if [ "$per" -gt 1 ] && [ -n "$secure" ]; then
  echo "launch.sh: --per-process $per with --secure: a secured node has an enclave of its own, so a secured run has one follower per process" >&2; exit 2
fi
if [ -n "$live" ] && [ -n "$secure" ] && [ ! -d "$secure/enclaves/live" ]; then
  echo "launch.sh: --live with --secure $secure: the keystore has no enclave /live (enclaves/live); a live view of a secured run needs one" >&2; exit 2
fi
if [ "$dry" = 1 ]; then
  mkdir -p "$out" || exit 2
else
  mkdir -p "$out/logs" "$out/run" || exit 2
  rm -f "$out/run/"*.hold "$out/run/step" "$out/run/"*.report.jsonl "$out/run/"*.checkpoint.json
fi
export MAS_RUN_DIR="$out/run"
resolved="$out/scenario.toml"
if [ "${#waits[@]}" -gt 0 ]; then
  joined=$(IFS=,; echo "${waits[*]}")
  sets+=(--set "timing.wait_for_subscribers={ $joined }")
fi
"$bin/mas" resolve --scenario "$scenario" "${sets[@]}" --out "$resolved" || exit 2
info=$("$bin/mas" info --scenario "$resolved")
followers=$(sed -n 's/^followers=//p' <<<"$info")
steps=$(sed -n 's/^steps=//p' <<<"$info")
[ -n "$followers" ] && [ -n "$steps" ] || { echo "launch.sh: cannot read the number of followers and steps" >&2; exit 2; }
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-0}
[ "$stats" = 1 ] && mkdir -p "$out/stats"
if [ -n "$secure" ]; then
  export ROS_SECURITY_ENABLE=true ROS_SECURITY_STRATEGY=Enforce ROS_SECURITY_KEYSTORE=$secure
  unset ROS_SECURITY_ENCLAVE_OVERRIDE
fi
# each node's enclave, when secured
enclave() { [ -n "$secure" ] && printf '%s\n' --ros-args --enclave "/$1" --; }
statarg() { [ "$stats" = 1 ] && echo "--stats=$out/stats/$1.csv"; }
# where a node runs: on_core K, niced (pin, --no-pin)
. "$root/launch_scripts/placement.sh"

declare -A name_of=() cmd_of=() pid_of=()
step_now() { cat "$out/run/step" 2>/dev/null || echo "-"; }
# the plant's step, its rate over the last second and the time left at that rate (--progress)
shown_at=0 shown_step=0
show_progress() {
  [ "$progress" = 0 ] && return 0
  local now=${EPOCHREALTIME/./} k rate
  [ "$now" -ge $((shown_at + 1000000)) ] || return 0
  k=$(step_now)
  [[ "$k" =~ ^[0-9]+$ ]] || return 0
  local line="step $k/$steps ($((100 * k / (steps > 0 ? steps : 1)))%)"
  if [ "$shown_at" -gt 0 ] && [ "$k" -gt "$shown_step" ]; then
    rate=$(((k - shown_step) * 1000000 / (now - shown_at)))
    line="$line, $rate steps/s, ETA $(((steps - k) / (rate > 0 ? rate : 1))) s"
  fi
  if [ "$progress" = tty ]; then printf '\r%s\033[K' "$line" >&2; else echo "$line" >&2; fi
  shown_at=$now shown_step=$k
}
event() { echo "$(date -u +%H:%M:%S.%3N) step=$(step_now) $*" >>"$out/run/events.log"; }
start() { # name, command...
  local name=$1; shift
  if [ "$dry" = 1 ]; then printf '%s' "$name"; printf ' %q' "$@"; printf '\n'; return; fi
  cmd_of[$name]=$(printf '%q ' "$@")   # quoted, so paths with spaces survive a restart
  "$@" >>"$out/logs/$name.out" 2>>"$out/logs/$name.log" 3>&- &
  local p=$!
  name_of[$p]=$name; pid_of[$name]=$p
  echo "$p" >"$out/run/$name.pid"
  event "start $name pid=$p"
}
stop_all() {
  for p in "${pid_of[@]}"; do kill -TERM "$p" 2>/dev/null; done
  sleep 0.5
  for p in "${pid_of[@]}"; do kill -KILL "$p" 2>/dev/null; done
  wait 2>/dev/null
}
trap 'echo "launch.sh: interrupted, stopping all nodes" >&2; stop_all; exit 130' INT TERM

[ "$dry" = 1 ] || : >"$out/run/events.log"
launched_at=${EPOCHREALTIME/./}
# the live view first: its subscriptions are there when the run's writers look for observers
if [ -n "$live" ]; then
  start live "$bin/live" --scenario "$resolved" --port "$live" --queue "$live_queue" $(enclave live)
  [ "$dry" = 1 ] || echo "live view: ws://localhost:$live" >&2
fi
start recorder "$bin/recorder" --scenario "$resolved" --out "$out" $(niced) $(enclave recorder)
start leader "$bin/leader" --scenario "$resolved" $(enclave leader)
processes=0
for first in $(seq 1 "$per" "$followers"); do
  last=$((first + per - 1)); [ "$last" -gt "$followers" ] && last=$followers
  processes=$((processes + 1))
  if [ "$first" = "$last" ]; then
    j=$first
    fck=(); [ "$restart" = 1 ] && fck=(--checkpoint "$out/run/follower_$j.checkpoint.json")
    start "follower_$j" $(on_core "$j") "$bin/follower" --scenario "$resolved" --index "$j" "${fck[@]}" $(statarg "follower_$j") $(enclave "follower_$j")
    continue
  fi
  # one process, one node per follower: {j} in its paths is each follower's index
  fck=(); [ "$restart" = 1 ] && fck=(--checkpoint "$out/run/follower_{j}.checkpoint.json")
  start "followers_$first-$last" $(on_core "$first") "$bin/follower" --scenario "$resolved" --index "$(seq -s, "$first" "$last")" "${fck[@]}" $(statarg "follower_{j}")
done
ckpt=(); [ "$restart" = 1 ] && ckpt=(--checkpoint "$out/run/plant.checkpoint.json")
start plant $(on_core 0) "$bin/plant" --scenario "$resolved" --progress "$out/run/step" "${ckpt[@]}" $(statarg plant) $(enclave plant)
[ "$dry" = 1 ] && exit 0
nodes=$((processes + 3)); [ -n "$live" ] && nodes=$((nodes + 1))
echo "launch.sh: ROS_DOMAIN_ID=$ROS_DOMAIN_ID, $nodes processes${secure:+, secured by $secure}, logs in $out/logs" >&2

status=0
plant_done=0
# The supervisor polls every node (kill -0, then `wait PID` for the status bash kept) instead
# of `wait -n`: bash 5.2's `wait -n` returns one of the children that died together and drops
# the others (two followers killed at once: only the first was restarted). A node to restart
# waits in `due` (its restart time in us, or "hold" while RUN_DIR/run/NAME.hold exists) while
# the others are watched, so deaths during another node's delay or hold are seen too.
declare -A due=()
delay_us=$(awk -v d="$delay" 'BEGIN { printf "%d", d * 1e6 }')
tick=$(mktemp -u); mkfifo "$tick" && exec 3<>"$tick"; rm -f "$tick"
restart_node() { # name
  local name=$1 cmd
  unset "due[$name]"
  if [ "$plant_done" = 1 ]; then
    event "not restarting $name: the plant is done"
    return
  fi
  cmd=${cmd_of[$name]}
  [ "$name" = recorder ] && cmd="$cmd --resume"
  [ "$name" = leader ] && cmd="$cmd --rejoin"
  # the plant and the followers checkpointed: a restarted one resumes from its checkpoint
  # (if it got as far as writing one)
  if [[ "$name" =~ ^(plant|follower_[0-9]+)$ ]] && [[ "$cmd" != *--resume* ]] &&
     [ -f "$out/run/$name.checkpoint.json" ]; then
    cmd="$cmd --resume"
  fi
  # a group resumes each of its followers whose checkpoint exists
  [[ "$name" =~ ^followers_ ]] && [[ "$cmd" == *--checkpoint* ]] && [[ "$cmd" != *--resume* ]] && cmd="$cmd --resume"
  eval "start \"\$name\" $cmd"
  event "restart $name"
}
on_exit() { # name pid rc; returns 1 when the run is to stop
  local name=$1 p=$2 rc=$3
  unset "pid_of[$name]"
  event "exit $name pid=$p rc=$rc"
  if [ "$rc" -eq 0 ]; then
    [ "$name" = plant ] && plant_done=1
    return 0
  fi
  # killed by a signal (rc > 128) or a Rust panic (101): restartable; 1-4 are the node's
  # verdict (docs/src/distributed.md, "Exit statuses"). A node stopped and continued just carries on.
  if [ "$restart" = 1 ] && [ "$plant_done" = 0 ] && { [ "$rc" -gt 128 ] || [ "$rc" -eq 101 ]; }; then
    echo "launch.sh: $name died (exit $rc) at step $(step_now); restarting it" >&2
    if [ -e "$out/run/$name.hold" ]; then
      event "hold $name"
      due[$name]=hold
    else
      due[$name]=$((${EPOCHREALTIME/./} + delay_us))
    fi
    return 0
  fi
  echo "launch.sh: $name failed (exit $rc); see $out/logs/$name.log:" >&2
  tail -n 5 "$out/logs/$name.log" >&2
  status=1
  if [ "$restart" = 0 ] || [ "$name" = plant ]; then
    echo "launch.sh: stopping the others" >&2
    stop_all
    return 1
  fi
}
running=1
while [ "$running" = 1 ] && [ $((${#pid_of[@]} + ${#due[@]})) -gt 0 ]; do
  for name in "${!pid_of[@]}"; do
    p=${pid_of[$name]}
    kill -0 "$p" 2>/dev/null && continue
    wait "$p"; rc=$?
    on_exit "$name" "$p" "$rc" || { running=0; break; }
  done
  [ "$running" = 1 ] || break
  for name in "${!due[@]}"; do
    if [ "${due[$name]}" = hold ]; then
      # held until released (or nobody else is left)
      [ -e "$out/run/$name.hold" ] && [ "${#pid_of[@]}" -gt 0 ] && continue
    elif [ "${EPOCHREALTIME/./}" -lt "${due[$name]}" ]; then
      continue
    fi
    restart_node "$name"
  done
  read -r -t 0.02 -u 3 _
  show_progress
  # the plant starts step 0 once it has matched every follower's measurement reader and
  # control writer: the time from the launch to there (a follower answers step 0 only once it
  # has matched its in-neighbours too)
  if [ -z "${discovered:-}" ] && [ -s "$out/run/step" ]; then
    discovered=$(((${EPOCHREALTIME/./} - launched_at) / 1000))
    discovered=$(printf '%d.%03d' $((discovered / 1000)) $((discovered % 1000)))
    echo "launch.sh: discovery: step 0 began ${discovered} s after the launch ($nodes processes)" >&2
    event "discovered after ${discovered} s"
  fi
done
[ "$progress" = tty ] && [ "$shown_at" -gt 0 ] && echo >&2
if [ -f "$out/summary.json" ]; then
  "$bin/mas" node-reports --run "$out" || status=1
fi
cat "$out/logs/recorder.out"
exit $status
}
