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
# Usage: launch_scripts/bench.sh [--t-end SECONDS]   (default 10; ROS_DOMAIN_ID 200..215 are used)
set -euo pipefail
cd "$(dirname "$0")/.."
t_end=10
while [ $# -gt 0 ]; do
  case "$1" in
    --t-end) t_end="${2:?}"; shift 2 ;;
    -h|--help) sed -n '2,16p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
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
steps=$(python3 -c "print(round($t_end / 1e-3))")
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

python3 - "$dir" "$sim_ns" "$t_end" <<'PY'
import csv, json, re, statistics as st, sys
d, sim_ns, t_end = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
txt = open(f"{d}/pingpong.txt").read()
rtt = float(re.search(r"median ([0-9.]+)", txt).group(1))
rtt_cpu = float(re.search(r"CPU us per round trip[^:]*: ([0-9.]+)", txt).group(1))
rtt99 = float(re.search(r"p99 ([0-9.]+)", txt).group(1))
def load(p):
    return {int(r["step"]): {k: int(v) for k, v in r.items()} for r in csv.DictReader(open(p))}
def rate(p):
    s = sorted(p)[100:]
    return (len(s) - 1) / ((p[s[-1]]["meas_pub_ns"] - p[s[0]]["meas_pub_ns"]) / 1e9), s
plant = load(f"{d}/lockstep/stats/plant.csv")
sc = open(f"{d}/lockstep/scenario.toml").read()
steps_s, steps = rate(plant)
fol = {j: load(f"{d}/lockstep/stats/follower_{j}.csv") for j in range(1, 5)}
med = lambda xs: st.median(xs) / 1e3
p2f = med([fol[j][k]["meas_recv_ns"] - plant[k]["meas_pub_ns"] for j in fol for k in steps])
# follower -> neighbours: from the neighbour's state publication to the input being ready
# (in the paper graph 2 -> 1, 2 -> 3, 3 -> 4)
links = [(2, 1), (2, 3), (3, 4)]
f2n = med([fol[j][k]["inputs_ready_ns"] - fol[i][k]["state_pub_ns"] for i, j in links for k in steps])
f2p = med([plant[k]["controls_done_ns"] - max(fol[j][k]["control_pub_ns"] for j in fol) for k in steps])
compute = med([fol[j][k]["control_pub_ns"] - fol[j][k]["inputs_ready_ns"] for j in fol for k in steps])
step_us = 1e6 / steps_s
rt = json.load(open(f"{d}/realtime/stats/plant.json"))
c16 = load(f"{d}/chain16/stats/plant.csv")
r16, _ = rate(c16)
sim_steps = t_end / 1e-3 + 1
ncpu = __import__("os").cpu_count()
def cpu_per_step(run):
    # us of CPU (all cores) per step, and the busy share, between 20 % and 80 % of the run
    try:
        a, b, k1, k2, t1, t2 = open(f"{d}/{run}.cpu").read().strip().split("|")
    except OSError:
        return None
    ja, jb = ([int(v) for v in x.split()[1:9]] for x in (a, b))
    busy = sum(jb[i] - ja[i] for i in (0, 1, 2, 5, 6, 7))
    total = busy + (jb[3] - ja[3]) + (jb[4] - ja[4])
    secs = (int(t2) - int(t1)) / 1e9
    return busy / total * ncpu * secs / (int(k2) - int(k1)) * 1e6, busy / total
print()
print(f"{'measure':<58} | {'value':>12} | ratio")
print("-" * 59 + "+" + "-" * 14 + "+" + "-" * 32)
print(f"{'ping-pong round trip, 2 ros2-client processes (median)':<58} | {rtt:>9.1f} us | 1 (yardstick); p99 {rtt99:.1f} us")
print(f"{'  CPU per round trip of one side (writes 1, takes 1 sample)':<58} | {rtt_cpu:>9.1f} us | {rtt_cpu / rtt:.2f} x RTT")
print(f"{'lockstep, paper example, 7 processes':<58} | {steps_s:>7.0f} st/s | step = {step_us / rtt:.1f} x RTT ({step_us:.0f} us)")
nopin_s, _ = rate(load(f"{d}/nopin/stats/plant.csv"))
print(f"{'  the same, --no-pin (the kernel places every node)':<58} | {nopin_s:>7.0f} st/s | {nopin_s / steps_s:.2f} x pinned; step = {1e6 / nopin_s / rtt:.1f} x RTT")
restart_s, _ = rate(load(f"{d}/restart/stats/plant.csv"))
print(f"{'  the same, --restart (plant, followers checkpoint each step)':<58} | {restart_s:>7.0f} st/s | {restart_s / steps_s:.2f} x without --restart")
def window_rate(p, a, b):
    s = [k for k in sorted(p) if a <= k < b]
    return (len(s) - 1) / ((p[s[-1]]["meas_recv_ns"] - p[s[0]]["meas_recv_ns"]) / 1e9)
try:
    f4, n = load(f"{d}/killed/stats/follower_4.csv"), max(steps) + 1
    before = window_rate(f4, n // 10, n * 3 // 10)
    between, after = window_rate(f4, n * 4 // 10, n * 6 // 10), window_rate(f4, n * 7 // 10, n)
    print(f"{'  the same, --restart, follower_1 killed at 30 %, plant at 60 %':<58} | {before:>7.0f} st/s | before the kills; {between / before:.2f} x between, {after / before:.2f} x after")
except (OSError, KeyError, ValueError, ZeroDivisionError, IndexError) as e:
    print(f"{'  the same, --restart, follower_1 and plant killed':<58} | {'failed':>12} | {type(e).__name__}")
expr_s, _ = rate(load(f"{d}/lockstep_expr/stats/plant.csv"))
print(f"{'lockstep, paper_expr.toml (plant, leader as expressions)':<58} | {expr_s:>7.0f} st/s | {expr_s / steps_s:.3f} x the built-in model's rate")
print(f"{'  plant -> follower (measurement, median)':<58} | {p2f:>9.1f} us | {p2f / (rtt / 2):.1f} x one-way (RTT/2)")
print(f"{'  follower -> neighbours (state, median)':<58} | {f2n:>9.1f} us | {f2n / (rtt / 2):.1f} x one-way")
print(f"{'  follower -> plant (last control, median)':<58} | {f2p:>9.1f} us | {f2p / (rtt / 2):.1f} x one-way")
print(f"{'  follower compute + publish (median)':<58} | {compute:>9.1f} us | {compute / step_us * 100:.1f} % of a step")
for run, label in (("lockstep", "7 processes"), ("chain16", "19 processes")):
    c = cpu_per_step(run)
    if c:
        print(f"{f'  CPU per step, all {label} (20-80 % of the run)':<58} | {c[0]:>9.0f} us | busy {c[1] * 100:.0f} % of {ncpu} cores; floor = CPU / {ncpu} cores = {c[0] / ncpu / rtt:.1f} x RTT")
print(f"{'in-process simulator, same scenario':<58} | {sim_steps / (sim_ns / 1e9):>7.0f} st/s | {sim_steps / (sim_ns / 1e9) / steps_s:.0f} x lockstep (incl. start-up, CSV)")
for name, label in [("paper", "4 followers x 101 steps"), ("chain16", "16 followers x 51 steps")]:
    m = re.search(r"dst: (\d+) schedules \((\d+) failed\).* ([0-9.]+) schedules/s", open(f"{d}/dst_{name}.txt").read())
    if m:
        print(f"{f'mas dst, {label}, all faults':<58} | {float(m.group(3)):>7.0f} /s   | schedules per second, one core; {m.group(2)} of {m.group(1)} failed")
    else:
        print(f"{f'mas dst, {label}':<58} | {'failed':>12} |")
def tracks(run):
    # did every follower enter the band and stay in it for the last second? else why not
    try:
        s = json.load(open(f"{d}/{run}/summary.json"))
        end = s["scenario"]["timing"]["t_end"]
        ok = all((f["settling_time_s"] is not None and f["settling_time_s"] <= end - 1) for f in s["followers"])
        return "tracks (all in the band)" if ok else "does not track (a follower out of the band)"
    except (OSError, KeyError, TypeError):
        log = open(f"{d}/{run}/logs/plant.log").read() if __import__("os").path.exists(f"{d}/{run}/logs/plant.log") else ""
        m = re.search(r"diverged: (follower \d+ at t = [0-9.]+ s)", log)
        return f"diverged: {m.group(1)}" if m else "failed (see the plant's log)"
lat = rt["meas_to_control_us"]
print(f"{'real time dt = 1 ms: achieved rate':<58} | {rt['achieved_rate_hz']:>7.1f} Hz  | {rt['achieved_rate_hz'] / rt['target_rate_hz']:.4f} of target")
print(f"{'  measurement -> control latency p50 / p90 / p99':<58} | {lat['p50']:>9.0f} us | p90 {lat['p90']:.0f}, p99 {lat['p99']:.0f}, max {lat['max']:.0f} us")
print(f"{'  controls received / expected':<58} | {rt['controls_received']:>12} | of {rt['controls_expected']}")
print(f"{'  tracking, 4 followers':<58} | {'':>12} | {tracks('realtime')}")
c = cpu_per_step("realtime")
if c:
    print(f"{'  CPU per step, all 7 processes (20-80 % of the run)':<58} | {c[0]:>9.0f} us | busy {c[1] * 100:.0f} % of {ncpu} cores")
# the transport alone in the same pattern: its p99 is what the control path cannot beat
for n in (4, 8):
    try:
        f = open(f"{d}/fan{n}.txt").read()
        g = lambda k: float(re.search(k + r" ([0-9.]+)", f).group(1))
        back = re.search(r"echoes: (\d+) of (\d+)", f)
        c = cpu_per_step(f"fan{n}")
        cpu = f"; CPU {c[0]:.0f} us per round, busy {c[1] * 100:.0f} %" if c else ""
        print(f"{f'  transport alone: 1 ping -> {n} pongs every 1 ms, p50 / p99':<58} | {g('median'):>9.0f} us | p99 {g('p99'):.0f} us = {g('p99') / rtt:.1f} x RTT; echoes {back.group(1)} of {back.group(2)}{cpu}")
    except (OSError, AttributeError):
        print(f"{f'  transport alone: 1 ping -> {n} pongs every 1 ms':<58} | {'failed':>12} |")
print(f"{'lockstep, 16 followers (19 processes)':<58} | {r16:>7.0f} st/s | {r16 / steps_s:.2f} x the 4-follower rate")
r32, _ = rate(load(f"{d}/chain32/stats/plant.csv"))
print(f"{'lockstep, 32 followers (35 processes)':<58} | {r32:>7.0f} st/s | {r32 / steps_s:.2f} x the 4-follower rate")
try:
    h32, _ = rate(load(f"{d}/hosts32/stats/plant.csv"))
    print(f"{'lockstep, 32 followers on four netns hosts':<58} | {h32:>7.0f} st/s | {h32 / steps_s:.2f} x the 4-follower rate")
except (OSError, KeyError, IndexError, ZeroDivisionError) as e:
    print(f"{'lockstep, 32 followers on four netns hosts':<58} | {'not run':>12} | needs root and iproute2 ({type(e).__name__})")
for n in (8, 16):
    try:
        r = json.load(open(f"{d}/rt{n}/stats/plant.json"))
        l = r["meas_to_control_us"]
        print(f"{f'real time dt = 1 ms, {n} followers: rate, p99 latency':<58} | {r['achieved_rate_hz']:>7.1f} Hz  | p50 {l['p50']:.0f}, p99 {l['p99']:.0f} us; controls {r['controls_received']} of {r['controls_expected']}; {tracks(f'rt{n}')}")
    except OSError:
        print(f"{f'real time dt = 1 ms, {n} followers':<58} | {'failed':>12} | {tracks(f'rt{n}')}")
for name, label in (("signed", "signed (AES-GMAC)"), ("encrypted", "encrypted (AES-GCM)")):
    r, _ = rate(load(f"{d}/{name}/stats/plant.csv"))
    print(f"{'lockstep, paper example, DDS Security ' + label:<58} | {r:>7.0f} st/s | {r / steps_s:.2f} x plain")
PY
