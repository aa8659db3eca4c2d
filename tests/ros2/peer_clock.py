#!/usr/bin/env python3
"""rclpy node that drives our leader through /clock: it publishes rosgraph_msgs/Clock (sim time
t = k*dt, every --every steps) and records the /leader/state samples our leader sends back.

usage: peer_clock.py --dt DT --steps K [--every 10] [--period-ms 5] [--subscriptions 2]
                     [--timeout S] --out FILE.json

Our leader waits until /leader/state has as many matched readers as it has listeners (followers
with b_j > 0 plus the recorder: 2 in the paper's example), so this node opens --subscriptions
readers on it. It exits when it has received step K or on --timeout (after saying the end of
the run: /clock at (K + 1) * dt, as our plant does once step K is complete), and writes
{"received": {step: [x...]}, "ahead": max(step - clock step at receipt), "clock_published": n}.
Exit 0 when step K arrived, 3 on timeout.
"""

import argparse
import json
import sys
import time

import rclpy
from rclpy.qos import QoSProfile, ReliabilityPolicy, HistoryPolicy, DurabilityPolicy
from rosgraph_msgs.msg import Clock
from mas_msgs.msg import AgentState


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--dt", type=float, required=True)
    ap.add_argument("--steps", type=int, required=True)
    ap.add_argument("--every", type=int, default=10)
    ap.add_argument("--period-ms", type=float, default=5.0)
    ap.add_argument("--subscriptions", type=int, default=2)
    ap.add_argument("--timeout", type=float, default=60.0)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    rclpy.init()
    node = rclpy.create_node("plant")  # the node our leader takes /clock from
    reliable = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                          depth=1000, durability=DurabilityPolicy.VOLATILE)
    clock_qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                           depth=1, durability=DurabilityPolicy.VOLATILE)
    received, state = {}, {"clock_step": 0, "ahead": 0}

    def on_state(m):
        if m.step not in received:
            received[m.step] = list(m.x)
            state["ahead"] = max(state["ahead"], m.step - state["clock_step"])

    subs = [node.create_subscription(AgentState, "/leader/state", on_state, reliable) for _ in range(a.subscriptions)]
    pub = node.create_publisher(Clock, "/clock", clock_qos)
    start = time.monotonic()
    # wait for our leader on both topics
    while (pub.get_subscription_count() < 1 or subs[0].get_publisher_count() < 1) and time.monotonic() - start < a.timeout:
        rclpy.spin_once(node, timeout_sec=0.05)
    published = 0
    k = 0
    next_tick = time.monotonic()
    while a.steps not in received and time.monotonic() - start < a.timeout:
        if time.monotonic() >= next_tick and k <= a.steps:
            t = k * a.dt
            msg = Clock()
            msg.clock.sec = int(t)
            msg.clock.nanosec = int(round((t - int(t)) * 1e9))
            state["clock_step"] = k
            pub.publish(msg)
            published += 1
            k = min(k + a.every, a.steps) if k < a.steps else k + 1
            next_tick += a.period_ms / 1e3
        rclpy.spin_once(node, timeout_sec=0.001)
    # then the end of a lockstep run, as our plant says it: the clock past the last step
    # (t_end + dt), a few times (best effort), so the leader sees it and exits by itself
    for _ in range(20):
        t = (a.steps + 1) * a.dt
        msg = Clock()
        msg.clock.sec = int(t)
        msg.clock.nanosec = int(round((t - int(t)) * 1e9))
        pub.publish(msg)
        rclpy.spin_once(node, timeout_sec=0.02)
    ok = a.steps in received
    with open(a.out, "w", encoding="utf-8") as f:
        json.dump({"received": received, "ahead": state["ahead"], "clock_published": published, "complete": ok}, f)
    node.destroy_node()
    rclpy.shutdown()
    return 0 if ok else 3


if __name__ == "__main__":
    sys.exit(main())
