#!/usr/bin/env bash
# Soak test: ONE distributed lockstep run of the paper's example (launch.sh --restart) with one
# fault of every kind injected in turn, at seeded random steps, each once the previous one has
# recovered (the node is back and the plant has gone on for 300 steps):
#   drop one in-link of the graph through the follower parameter dropped_links (drop_link.sh)
#   and restore it 1-2 s (wall) after the drop took effect; kill -9 the recorder, the leader,
#   one follower and the plant (launch.sh restarts them); SIGSTOP one follower for 5 s (wall)
#   then SIGCONT. Seeded: the follower killed, the follower stopped, the link, the order.
# Faults are scheduled within [10 %, 75 %] of the run (one is late if the one before took longer
# than its slot); none is injected after 85 %. The report is the product's (`mas soak-report`):
# DIR/soak.json (read by tests) and DIR/soak.md (printed) of the same data: the faults (steps,
# wall time to recover), outages per node, rows recorded, missing cells and the fault each
# belongs to, max |z1| after the last recovery, and whether every follower is in the band
# |z1| <= nu over the last 10 % of the run. DIR/faults.tsv is the fault log it reads. Progress
# lines on stderr.
#
# Usage: launch_scripts/soak.sh [--seed S] [--t-end T] [--out DIR] [--stop-seconds S]
#   --seed S          seed of the fault steps and targets (default 1)
#   --t-end T         simulated seconds, timing.t_end (default 60)
#   --out DIR         the run's directory, must not hold a run yet (default results/soak-<UTC>)
#   --stop-seconds S  how long the follower stays stopped (default 5)
# ROS_DOMAIN_ID from the environment (default 90); binaries from $MAS_BIN as for launch.sh;
# RUST_LOG default info,rustdds=error,ros2_client=error (RustDDS errors go to the node logs).
# Exit status 0: the run completed (launch.sh rc 0), every fault was injected and recovered,
# every missing cell belongs to a fault, every row was recorded and every follower is back in
# the band. 1 otherwise, with the reasons on stderr; 2 bad usage, or a run directory the report
# cannot read (the file and field named).
set -uo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
usage() { sed -n '2,28p' "$0" | sed 's/^# \{0,1\}//'; }
seed=1 t_end=60 out="results/soak-$(date -u +%Y%m%d-%H%M%S)" stop_s=5
while [ $# -gt 0 ]; do
  case "$1" in
    -h|--help) usage; exit 0 ;;
    --seed) seed="${2:?--seed needs a number}"; shift 2 ;;
    --t-end) t_end="${2:?--t-end needs seconds}"; shift 2 ;;
    --out) out="${2:?--out needs a directory}"; shift 2 ;;
    --stop-seconds) stop_s="${2:?--stop-seconds needs seconds}"; shift 2 ;;
    *) echo "soak.sh: unknown argument '$1'" >&2; usage >&2; exit 2 ;;
  esac
done
[[ "$seed" =~ ^[0-9]+$ ]] || { echo "soak.sh: --seed: expected an integer >= 0, got '$seed'" >&2; exit 2; }
[[ "$t_end" =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "soak.sh: --t-end: expected seconds, got '$t_end'" >&2; exit 2; }
[[ "$stop_s" =~ ^[0-9]+([.][0-9]+)?$ ]] || { echo "soak.sh: --stop-seconds: expected seconds, got '$stop_s'" >&2; exit 2; }
export ROS_DOMAIN_ID=${ROS_DOMAIN_ID:-90}
export MAS_BIN=${MAS_BIN:-$root/target/release}
export RUST_LOG=${RUST_LOG:-info,rustdds=error,ros2_client=error}
scenario=$root/launch_scripts/scenarios/paper.toml
[ -e "$out/run" ] && { echo "soak.sh: $out already holds a run: choose a new --out" >&2; exit 2; }
mkdir -p "$out" || exit 2
out=$(cd "$out" && pwd)
run=$out/run
log=$out/soak.log          # output of kill_agent.sh / drop_link.sh
: >"$log"

info=$("$MAS_BIN/mas" info --scenario "$scenario" --set "timing.t_end=$t_end") || exit 2
steps=$(sed -n 's/^steps=//p' <<<"$info")
followers=$(sed -n 's/^followers=//p' <<<"$info")
[ "$(sed -n 's/^mode=//p' <<<"$info")" = lockstep ] || { echo "soak.sh: the scenario is not lockstep" >&2; exit 2; }
# the in-links of the graph, FROM->TO (0 = the leader): a_jk != 0 (j hears k) and b_j != 0
read -ra links <<<"$(sed -n 's/^links=//p' <<<"$info")"
[ "${#links[@]}" -gt 0 ] || { echo "soak.sh: no links in $scenario" >&2; exit 2; }

# --- the fault plan, from a small LCG seeded with --seed --------------------------------------
rng=$(( (seed * 2654435761 + 12345) % 2147483648 ))
rand() { # rand N: R = a number in [0, N)
  rng=$(( (rng * 1103515245 + 12345) % 2147483648 ))
  R=$(( (rng >> 8) % $1 ))
}
rand "$followers"; killed=follower_$((R + 1))
rand "$followers"; stopped=follower_$((R + 1))
rand "${#links[@]}"; link=${links[$R]}
rand 1001; hold=$(awk -v r="$R" 'BEGIN { printf "%.2f", 1 + r / 1000 }')   # 1..2 s
# the link drop goes first: it is the one fault during which simulated time runs on (for the
# several wall seconds drop_link.sh takes, twice); the others follow in a seeded order
rest=("kill recorder" "kill leader" "kill $killed" "kill plant" "stop $stopped")
for ((i = ${#rest[@]} - 1; i > 0; i--)); do
  rand $((i + 1)); t=${rest[$i]}; rest[$i]=${rest[$R]}; rest[$R]=$t
done
plan=("drop $link" "${rest[@]}")
recover=300                                 # steps the plant must go on for after a fault
first=$((steps / 10)) last=$((steps * 75 / 100)) quiet=$((steps * 85 / 100))
slot=$(( (last - first) / ${#plan[@]} ))
sched=()
for i in "${!plan[@]}"; do rand $((slot / 3 + 1)); sched[$i]=$((first + i * slot + R)); done
stall=150                                   # s without progress = stuck (absent_timeout is 120 s)

echo "soak.sh: paper.toml, t_end = $t_end s ($steps steps), seed $seed, ROS_DOMAIN_ID=$ROS_DOMAIN_ID, out $out" >&2
for i in "${!plan[@]}"; do echo "soak.sh:   plan $((i + 1)): ${plan[$i]} at step ${sched[$i]}" >&2; done

# --- the run -----------------------------------------------------------------------------------
t_start=$(date +%s.%N)
bash "$root/launch_scripts/launch.sh" "$scenario" --out "$out" --set "timing.t_end=$t_end" --restart \
  >"$out/launch.log" 2>&1 &
launch_pid=$!
stopped_pid=""
cleanup() {
  [ -n "$stopped_pid" ] && kill -CONT "$stopped_pid" 2>/dev/null
  kill -0 "$launch_pid" 2>/dev/null || return 0
  echo "soak.sh: stopping the run" >&2
  kill -TERM "$launch_pid" 2>/dev/null    # launch.sh stops its nodes
  for _ in $(seq 50); do kill -0 "$launch_pid" 2>/dev/null || return 0; sleep 0.1; done
  kill -KILL "$launch_pid" 2>/dev/null
  for f in "$run"/*.pid; do kill -KILL "$(cat "$f")" 2>/dev/null; done
}
trap cleanup EXIT
trap 'exit 130' INT TERM

now() { date +%s.%N; }
since() { awk -v a="$1" -v b="$(now)" 'BEGIN { printf "%.2f", b - a }'; }
step() { local s; s=$(cat "$run/step" 2>/dev/null); [[ "$s" =~ ^[0-9]+$ ]] && echo "$s" || echo 0; }
running() { kill -0 "$launch_pid" 2>/dev/null; }
count() { local c; c=$(grep -cE -- "$2" "$1" 2>/dev/null); echo "${c:-0}"; }   # FILE REGEX
wait_step() { # K: until the plant is at step >= K; fails if the run ended or stalled
  local k=$1 s seen=-1 moved=$SECONDS
  while s=$(step); [ "$s" -lt "$k" ]; do
    running || return 1
    [ "$s" != "$seen" ] && { seen=$s; moved=$SECONDS; }
    [ $((SECONDS - moved)) -lt "$stall" ] || return 1
    sleep 0.01
  done
}
wait_count() { # FILE PATTERN N [LIMIT]: until PATTERN occurs N times in FILE
  local limit=$((SECONDS + ${4:-$stall}))
  while [ "$(count "$1" "$2")" -lt "$3" ]; do
    running && [ "$SECONDS" -lt "$limit" ] || return 1
    sleep 0.02
  done
}
back_line() { # what NAME logs when it is back after a restart (a regex)
  case "$1" in
    recorder) echo "resuming the record of" ;;
    plant) echo "resuming the run from the checkpoint" ;;
    leader) echo "joined the run at step" ;;
    *) echo "joined the run at step|resuming from the checkpoint" ;;
  esac
}

# inject KIND TARGET: sets at (step), ended (step), lasted (s), rec (step), took (s), status
inject() {
  local kind=$1 target=$2 t0 n_restart n_back pid from to n_changed
  at=$(step) ended="" lasted="" rec="" took="" status=ok
  case "$kind" in
    kill)
      n_restart=$(count "$run/events.log" " restart $target\$")
      n_back=$(count "$out/logs/$target.log" "$(back_line "$target")")
      t0=$(now)
      bash "$root/launch_scripts/kill_agent.sh" "$out" "$target" 2>>"$log" || { status="kill failed"; return; }
      wait_count "$run/events.log" " restart $target\$" $((n_restart + 1)) || { status="not restarted"; return; }
      ended=$(step) lasted=$(since "$t0")
      wait_count "$out/logs/$target.log" "$(back_line "$target")" $((n_back + 1)) ||
        { status="restarted, never back"; return; } ;;
    stop)
      pid=$(cat "$run/$target.pid")
      t0=$(now)
      kill -STOP "$pid" || { status="SIGSTOP failed"; return; }
      stopped_pid=$pid; sleep "$stop_s"; kill -CONT "$pid"; stopped_pid=""
      ended=$(step) lasted=$(since "$t0") ;;
    drop)
      from=${target%->*} to=${target#*->}
      n_changed=$(count "$out/logs/follower_$to.log" "in-links changed")
      t0=$(now)
      bash "$root/launch_scripts/drop_link.sh" "$from" "$to" >>"$log" 2>&1 || { status="drop_link.sh failed"; return; }
      wait_count "$out/logs/follower_$to.log" "in-links changed" $((n_changed + 1)) 10 ||
        { status="follower_$to did not apply the drop"; return; }
      echo "soak.sh:   link $target dropped at step $(step), drop_link.sh took $(since "$t0") s (from step $at)" >&2
      t0=$(now) at=$(step)
      sleep "$hold"
      bash "$root/launch_scripts/drop_link.sh" "$from" "$to" --restore >>"$log" 2>&1 ||
        { status="drop_link.sh --restore failed"; return; }
      wait_count "$out/logs/follower_$to.log" "in-links changed" $((n_changed + 2)) 10 ||
        { status="follower_$to did not apply the restore"; return; }
      ended=$(step) lasted=$(since "$t0")
      echo "soak.sh:   link $target restored at step $ended, $lasted s after the drop (held $hold s)" >&2 ;;
  esac
  wait_step $(( $(step) + recover )) || { status="stuck at step $(step)"; return; }
  rec=$(step) took=$(since "$t0")
}

faults=$out/faults.tsv
printf 'n\tkind\ttarget\tscheduled\tat\tended\tlasted_s\trecovered\ttook_s\tstatus\n' >"$faults"
for i in "${!plan[@]}"; do
  read -r kind target <<<"${plan[$i]}"
  n=$((i + 1))
  if ! wait_step "${sched[$i]}"; then
    status="not injected: the run ended or stalled at step $(step)"
    at="" ended="" lasted="" rec="" took=""
  elif [ "$(step)" -ge "$quiet" ]; then
    status="not injected: step $(step) is in the fault-free tail (>= $quiet)"
    at="" ended="" lasted="" rec="" took=""
  else
    echo "soak.sh: [$n/${#plan[@]}] $kind $target at step $(step) (scheduled ${sched[$i]})" >&2
    inject "$kind" "$target"
  fi
  if [ "$status" = ok ]; then
    echo "soak.sh: [$n/${#plan[@]}] $kind $target: fault over after ${lasted} s (step $ended), recovered after ${took} s (step $rec)" >&2
  else
    echo "soak.sh: [$n/${#plan[@]}] $kind $target: $status" >&2
  fi
  printf '%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\t%s\n' "$n" "$kind" "$target" "${sched[$i]}" "$at" "$ended" \
    "$lasted" "$rec" "$took" "$status" >>"$faults"
  [[ "$status" == ok || "$status" == "not injected: step"* ]] || break
done

echo "soak.sh: faults done at step $(step); waiting for the end of the run" >&2
wait_step "$steps" || true
# The plant is done (or stuck). A recorder that was restarted cannot complete the rows of its
# outage: it closes its record only after its silence limit (timing.absent_timeout_s +
# discovery_timeout_s + 10 s under on_absent = "wait"); wait that long and a minute more.
linger=$(awk -v a="$(sed -n 's/^absent_timeout_s=//p' <<<"$info")" -v d="$(sed -n 's/^discovery_timeout_s=//p' <<<"$info")" \
  'BEGIN { printf "%d", a + d + 10 + 60 }')
running && echo "soak.sh: the plant is at step $(step); waiting up to $linger s for the recorder and launch.sh to finish" >&2
for _ in $(seq $((linger * 10))); do running || break; sleep 0.1; done
running && echo "soak.sh: launch.sh still running $linger s after the plant's last step $(step)" >&2
cleanup
wait "$launch_pid"; rc=$?
wall=$(since "$t_start")
echo "soak.sh: launch.sh exit status $rc after $wall s" >&2

# --- the report --------------------------------------------------------------------------------
"$MAS_BIN/mas" soak-report --scenario "$scenario" --set "timing.t_end=$t_end" --run "$out" --faults "$faults" \
  --seed "$seed" --domain "$ROS_DOMAIN_ID" --launch-rc "$rc" --wall-s "$wall"
