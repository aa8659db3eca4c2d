#!/usr/bin/env bash
# Distributed-system benchmark: prints one table, all figures measured in this run.
#  - ping-pong round trip of two plain ros2-client processes (the yardstick)
#  - lockstep steps/s of the paper's example (7 processes) and the per-step time split, and of
#    the same example written with expressions (paper_expr.toml)
#  - real time at dt = 1 ms: achieved rate, measurement-to-control latency and CPU per step, and
#    the transport alone doing the same: ping-pong on the clock, one ping to 4 (and 8) pongs
#    every 1 ms, best effort, placed as the plant and the followers are
#  - the same lockstep run with --no-pin (the kernel places every node), with --restart (the
#    plant and every follower checkpoint every step), and with --restart and two kills (the rate
#    after each restart against the rate before)
#  - lockstep steps/s with 16 and 32 generated followers (19 and 35 processes), and 32 across
#    four network-namespace hosts (tests/netns/hosts.sh; needs root, else the row says why)
#  - real time at dt = 1 ms with 8 and 16 generated followers
#  - lockstep steps/s secured (DDS Security, keystore.sh: signed, and --encrypt)
#  - `mas dst`: simulated fault schedules per second (paper example, 16 followers)
# The table is the product's (`mas bench-report`): printed as Markdown, one row per measure
# (measure | value | ratio); with --out DIR also DIR/bench.json (the rows) and DIR/bench.md.
# Usage: launch_scripts/bench.sh [--t-end SECONDS] [--out DIR]
#   (default 10 s; ROS_DOMAIN_ID 200..215 are used)
set -euo pipefail
cd "$(dirname "$0")/.."
t_end=10 keep=
while [ $# -gt 0 ]; do
  case "$1" in
    --t-end) t_end="${2:?}"; shift 2 ;;
    --out) keep="${2:?--out needs a directory}"; shift 2 ;;
    -h|--help) sed -n '2,20p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "bench.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
cargo build --release --workspace --bins >/dev/null 2>&1 || cargo build --release --workspace --bins
cargo build --release -p mas_node --example pingpong >/dev/null 2>&1
dir=$(mktemp -d)
netns=
# (under set -e a failing command would end the trap early: kill fails when no job is left)
trap 'kill $(jobs -p) 2>/dev/null || true; if [ -n "$netns" ]; then tests/netns/hosts.sh down "$netns" >/dev/null 2>&1 || true; fi; rm -rf "$dir"' EXIT

# The machine's CPU between 20 % and 80 % of a run's steps (DIR/run/step, the plant's progress),
# into DIR.cpu: the two /proc/stat lines, the two steps and the two times. Nothing else may run.
cpu_window() {
  local f=$1/run/step lo=$(($2 / 5)) hi=$(($2 * 4 / 5)) k=0 a b k1 t1
  until [ "$k" -ge "$lo" ]; do sleep 0.05; { read -r k <"$f"; } 2>/dev/null || k=0; done
  read -r a </proc/stat; k1=$k; t1=$(date +%s%N)
  until [ "$k" -ge "$hi" ]; do sleep 0.05; { read -r k <"$f"; } 2>/dev/null || k=0; done
  read -r b </proc/stat
  echo "$a|$b|$k1|$k|$t1|$(date +%s%N)" >"$1.cpu"
}
steps=$(target/release/mas info --set "timing.t_end=$t_end" --set timing.dt=1e-3 | sed -n 's/^steps=//p')
# cores and priorities as launch.sh gives them: on_core K, niced
pin=1
. launch_scripts/placement.sh

# 1. ping-pong yardstick
ROS_DOMAIN_ID=200 target/release/examples/pingpong --role pong --count 3000 >/dev/null 2>&1 &
ROS_DOMAIN_ID=200 target/release/examples/pingpong --role ping --count 3000 2>/dev/null >"$dir/pingpong.txt"
wait
# 2. lockstep, paper
cpu_window "$dir/lockstep" "$steps" &
ROS_DOMAIN_ID=201 launch_scripts/launch.sh launch_scripts/scenarios/paper.toml --out "$dir/lockstep" --stats \
  --set "timing.t_end=$t_end" >/dev/null 2>&1
# 2a. the same, every node placed by the kernel
ROS_DOMAIN_ID=208 launch_scripts/launch.sh launch_scripts/scenarios/paper.toml --out "$dir/nopin" --stats --no-pin \
  --set "timing.t_end=$t_end" >/dev/null 2>&1
# 2c. the same with --restart: the plant and every follower checkpoint each step
ROS_DOMAIN_ID=214 launch_scripts/launch.sh launch_scripts/scenarios/paper.toml --out "$dir/restart" --stats --restart \
  --set "timing.t_end=$t_end" >/dev/null 2>&1
# 2d. the same with --restart, follower_1 killed at 30 % of the run and the plant at 60 %: the
# rate between the restarts and after the last one, against the rate before the first kill
# (from follower_4, which runs throughout)
at_step() { until [ "$(cat "$1/run/step" 2>/dev/null || echo 0)" -ge "$2" ]; do sleep 0.02; done; }
( at_step "$dir/killed" $((steps * 3 / 10)); launch_scripts/kill_agent.sh "$dir/killed" follower_1
  at_step "$dir/killed" $((steps * 6 / 10)); launch_scripts/kill_agent.sh "$dir/killed" plant ) >/dev/null 2>&1 &
killer=$!
ROS_DOMAIN_ID=215 launch_scripts/launch.sh launch_scripts/scenarios/paper.toml --out "$dir/killed" --stats --restart \
  --set "timing.t_end=$t_end" >/dev/null 2>&1 || true
kill "$killer" 2>/dev/null || true; wait "$killer" 2>/dev/null || true
# 2b. lockstep, the paper example written with expressions (plant and leader)
ROS_DOMAIN_ID=207 launch_scripts/launch.sh launch_scripts/scenarios/paper_expr.toml --out "$dir/lockstep_expr" --stats \
  --set "timing.t_end=$t_end" >/dev/null 2>&1
# 3. real time, dt = 1 ms
cpu_window "$dir/realtime" "$steps" &
ROS_DOMAIN_ID=202 launch_scripts/launch.sh launch_scripts/scenarios/paper.toml --out "$dir/realtime" --stats \
  --set 'timing.mode="realtime"' --set "timing.t_end=$t_end" >/dev/null 2>&1 || true
# 3a. the transport alone in the real-time pattern: a ping (the plant's core) sends a round to
# n pongs (the followers' cores) every 1 ms; each pong echoes it at once
for n in 4 8; do
  pp=target/release/examples/pingpong
  for i in $(seq 1 "$n"); do
    ROS_DOMAIN_ID=213 $(on_core "$i") $pp --role pong --id "$i" --qos best_effort >/dev/null 2>&1 &
  done
  mkdir -p "$dir/fan$n/run"
  cpu_window "$dir/fan$n" "$steps" &
  ROS_DOMAIN_ID=213 $(on_core 0) $pp --role ping --fanout "$n" --period-us 1000 --count "$steps" --warmup 100 \
    --qos best_effort --progress "$dir/fan$n/run/step" 2>/dev/null >"$dir/fan$n.txt" || true
  # a pong whose stop was lost, or the CPU window of a ping that failed early, would wait on
  kill $(jobs -p) 2>/dev/null || true; wait
done
# 4. 16 followers: 19 participants on one host. RustDDS finds at most 12 same-host peers by
# unicast; beyond that discovery needs multicast on the loopback interface.
if ! ip link show lo | grep -q MULTICAST; then
  if [ "$(id -u)" = 0 ]; then
    echo "bench.sh: enabling multicast on lo (ip link set lo multicast on) for the 19-process run" >&2
    ip link set lo multicast on
  else
    echo "bench.sh: lo has no MULTICAST flag and we are not root: run 'sudo ip link set lo multicast on'" >&2
    exit 2
  fi
fi
t16=3
target/release/mas generate --followers 16 --t-end "$t16" --out "$dir/chain16.toml"
cpu_window "$dir/chain16" "$((t16 * 1000))" &
ROS_DOMAIN_ID=203 launch_scripts/launch.sh "$dir/chain16.toml" --out "$dir/chain16" --stats >/dev/null 2>&1
target/release/mas generate --followers 32 --t-end 2 --out "$dir/chain32.toml"
ROS_DOMAIN_ID=209 launch_scripts/launch.sh "$dir/chain32.toml" --out "$dir/chain32" --stats >/dev/null 2>&1
# 4a. 32 followers across four hosts (network namespaces on a bridge, discovery by multicast):
# plant and recorder on h1, leader on h2, followers 1-32 round robin over h1-h4; cores and
# priorities as launch.sh gives them
if [ "$(id -u)" = 0 ] && tests/netns/hosts.sh up "bn$$" 4 78 >/dev/null 2>&1; then
  netns="bn$$"
  on() { local h=$1; shift; ip netns exec "$netns-h$h" env ROS_AUTOMATIC_DISCOVERY_RANGE=SUBNET ROS_DOMAIN_ID=210 "$@"; }
  mkdir -p "$dir/hosts32/stats"; b=target/release; sc32="$dir/chain32.toml"
  on 1 $b/recorder --scenario "$sc32" --out "$dir/hosts32" $(niced) >/dev/null 2>&1 & rec=$!
  on 2 $b/leader --scenario "$sc32" >/dev/null 2>&1 &
  for j in $(seq 1 32); do
    on $(( (j - 1) % 4 + 1 )) $(on_core "$j") $b/follower --scenario "$sc32" --index "$j" --stats="$dir/hosts32/stats/follower_$j.csv" >/dev/null 2>&1 &
  done
  on 1 $(on_core 0) $b/plant --scenario "$sc32" --stats="$dir/hosts32/stats/plant.csv" >/dev/null 2>"$dir/hosts32.log" || true
  wait "$rec" || true
  wait
fi
# 4b. real time at 1 kHz with more followers
for n in 8 16; do
  target/release/mas generate --followers "$n" --t-end 3 --out "$dir/rt$n.toml"
  ROS_DOMAIN_ID=$((210 + n / 8)) launch_scripts/launch.sh "$dir/rt$n.toml" --out "$dir/rt$n" --stats \
    --set 'timing.mode="realtime"' >/dev/null 2>&1 || true
done
# 5. secured lockstep, paper: data and metadata signed (AES-GMAC), then encrypted (AES-GCM)
launch_scripts/keystore.sh launch_scripts/scenarios/paper.toml "$dir/ks_sign" --domain 205 2>/dev/null
ROS_DOMAIN_ID=205 launch_scripts/launch.sh launch_scripts/scenarios/paper.toml --out "$dir/signed" --stats \
  --secure "$dir/ks_sign" --set "timing.t_end=$t_end" >/dev/null 2>&1
launch_scripts/keystore.sh launch_scripts/scenarios/paper.toml "$dir/ks_enc" --domain 206 --encrypt 2>/dev/null
ROS_DOMAIN_ID=206 launch_scripts/launch.sh launch_scripts/scenarios/paper.toml --out "$dir/encrypted" --stats \
  --secure "$dir/ks_enc" --set "timing.t_end=$t_end" >/dev/null 2>&1
# 6. the in-process simulator on the same scenario, for scale
start=$(date +%s%N)
target/release/mas simulate --no-plots --set "timing.t_end=$t_end" --out "$dir/sim" >/dev/null
sim_ns=$(( $(date +%s%N) - start ))
# 7. the deterministic simulation: schedules per second, paper example (101 steps) and the
#    16-follower chain (51 steps), every fault kind
target/release/mas dst --seeds 2000 --set timing.t_end=0.1 >"$dir/dst_paper.txt" 2>&1 || true
target/release/mas generate --followers 16 --topology chain --seed 5 --t-end 0.05 --out "$dir/chain16_dst.toml"
target/release/mas dst --scenario "$dir/chain16_dst.toml" --seeds 300 >"$dir/dst_chain16.txt" 2>&1 || true

# the table: the product's (`mas bench-report`), DIR/bench.json and the Markdown DIR/bench.md
echo
target/release/mas bench-report --dir "$dir" --sim-ns "$sim_ns" --t-end "$t_end"
if [ -n "$keep" ]; then mkdir -p "$keep" && cp "$dir/bench.json" "$dir/bench.md" "$keep/"; fi
