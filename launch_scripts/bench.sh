#!/usr/bin/env bash
# Distributed-system benchmark: prints one table, all figures measured in this run.
#  - ping-pong round trip of two plain ros2-client processes (the yardstick)
#  - lockstep steps/s of the paper's example (7 processes) and the per-step time split, and of
#    the same example written with expressions (paper_expr.toml)
#  - real time at dt = 1 ms: achieved rate and measurement-to-control latency
#  - lockstep steps/s with 16 generated followers (19 processes)
#  - lockstep steps/s secured (DDS Security, keystore.sh: signed, and --encrypt)
# Usage: launch_scripts/bench.sh [--t-end SECONDS]   (default 10; ROS_DOMAIN_ID 200..207 are used)
set -euo pipefail
cd "$(dirname "$0")/.."
t_end=10
while [ $# -gt 0 ]; do
  case "$1" in
    --t-end) t_end="${2:?}"; shift 2 ;;
    -h|--help) sed -n '2,8p' "$0" | sed 's/^# \{0,1\}//'; exit 0 ;;
    *) echo "bench.sh: unknown argument '$1'" >&2; exit 2 ;;
  esac
done
cargo build --release --workspace --bins >/dev/null 2>&1 || cargo build --release --workspace --bins
cargo build --release -p mas_msgs --example pingpong >/dev/null 2>&1
dir=$(mktemp -d)
trap 'kill $(jobs -p) 2>/dev/null; rm -rf "$dir"' EXIT

# 1. ping-pong yardstick
ROS_DOMAIN_ID=200 target/release/examples/pingpong --role pong --count 3000 >/dev/null 2>&1 &
ROS_DOMAIN_ID=200 target/release/examples/pingpong --role ping --count 3000 2>/dev/null >"$dir/pingpong.txt"
wait
# 2. lockstep, paper
ROS_DOMAIN_ID=201 launch_scripts/launch.sh launch_scripts/scenarios/paper.toml --out "$dir/lockstep" --stats \
  --set "timing.t_end=$t_end" >/dev/null 2>&1
# 2b. lockstep, the paper example written with expressions (plant and leader)
ROS_DOMAIN_ID=207 launch_scripts/launch.sh launch_scripts/scenarios/paper_expr.toml --out "$dir/lockstep_expr" --stats \
  --set "timing.t_end=$t_end" >/dev/null 2>&1
# 3. real time, dt = 1 ms
ROS_DOMAIN_ID=202 launch_scripts/launch.sh launch_scripts/scenarios/paper.toml --out "$dir/realtime" --stats \
  --set 'timing.mode="realtime"' --set "timing.t_end=$t_end" >/dev/null 2>&1 || true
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
target/release/mas generate --followers 16 --t-end 3 --out "$dir/chain16.toml"
ROS_DOMAIN_ID=203 launch_scripts/launch.sh "$dir/chain16.toml" --out "$dir/chain16" --stats >/dev/null 2>&1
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

python3 - "$dir" "$sim_ns" "$t_end" <<'PY'
import csv, json, re, statistics as st, sys
d, sim_ns, t_end = sys.argv[1], int(sys.argv[2]), float(sys.argv[3])
txt = open(f"{d}/pingpong.txt").read()
rtt = float(re.search(r"median ([0-9.]+)", txt).group(1))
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
print()
print(f"{'measure':<58} | {'value':>12} | ratio")
print("-" * 59 + "+" + "-" * 14 + "+" + "-" * 32)
print(f"{'ping-pong round trip, 2 ros2-client processes (median)':<58} | {rtt:>9.1f} us | 1 (yardstick); p99 {rtt99:.1f} us")
print(f"{'lockstep, paper example, 7 processes':<58} | {steps_s:>7.0f} st/s | step = {step_us / rtt:.1f} x RTT ({step_us:.0f} us)")
expr_s, _ = rate(load(f"{d}/lockstep_expr/stats/plant.csv"))
print(f"{'lockstep, paper_expr.toml (plant, leader as expressions)':<58} | {expr_s:>7.0f} st/s | {expr_s / steps_s:.3f} x the built-in model's rate")
print(f"{'  plant -> follower (measurement, median)':<58} | {p2f:>9.1f} us | {p2f / (rtt / 2):.1f} x one-way (RTT/2)")
print(f"{'  follower -> neighbours (state, median)':<58} | {f2n:>9.1f} us | {f2n / (rtt / 2):.1f} x one-way")
print(f"{'  follower -> plant (last control, median)':<58} | {f2p:>9.1f} us | {f2p / (rtt / 2):.1f} x one-way")
print(f"{'  follower compute + publish (median)':<58} | {compute:>9.1f} us | {compute / step_us * 100:.1f} % of a step")
print(f"{'in-process simulator, same scenario':<58} | {sim_steps / (sim_ns / 1e9):>7.0f} st/s | {sim_steps / (sim_ns / 1e9) / steps_s:.0f} x lockstep (incl. start-up, CSV)")
lat = rt["meas_to_control_us"]
print(f"{'real time dt = 1 ms: achieved rate':<58} | {rt['achieved_rate_hz']:>7.1f} Hz  | {rt['achieved_rate_hz'] / rt['target_rate_hz']:.4f} of target")
print(f"{'  measurement -> control latency p50 / p90 / p99':<58} | {lat['p50']:>9.0f} us | p90 {lat['p90']:.0f}, p99 {lat['p99']:.0f}, max {lat['max']:.0f} us")
print(f"{'  controls received / expected':<58} | {rt['controls_received']:>12} | of {rt['controls_expected']}")
print(f"{'lockstep, 16 followers (19 processes)':<58} | {r16:>7.0f} st/s | {r16 / steps_s:.2f} x the 4-follower rate")
for name, label in (("signed", "signed (AES-GMAC)"), ("encrypted", "encrypted (AES-GCM)")):
    r, _ = rate(load(f"{d}/{name}/stats/plant.csv"))
    print(f"{'lockstep, paper example, DDS Security ' + label:<58} | {r:>7.0f} st/s | {r / steps_s:.2f} x plain")
PY
