#!/usr/bin/env python3
"""rclpy node that forges follower J's state, as the issue's new user did: it follows
/follower_J/measurement and, for each measured step k, publishes well-formed AgentState messages
on /follower_J/state for steps k+1..k+AHEAD (right agent id, step and stamp, made-up x). It
holds no credentials and claims no node name of the run (node /forger).

When it hears no measurement (a secured run it cannot read), it forges ahead of its own count
of milliseconds instead. Without DDS Security and without writer checks, the followers that hear J take the forgeries that
arrive before the genuine sample. Prints one JSON line at the end:
  {"published": N, "measurements": M, "max_matched_readers": R}
It stops after --seconds, or earlier once the file --until names exists (a run's summary.json).
usage: forger.py [--index 2] [--ahead 3] [--seconds 40] [--until FILE] [--node-name forger] [--dt 0.001]
"""

import argparse
import json
import os
import sys
import time

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mas_msgs.msg import AgentState


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--index", type=int, default=2)
    ap.add_argument("--ahead", type=int, default=3)
    ap.add_argument("--seconds", type=float, default=40.0)
    ap.add_argument("--until", default=None)
    ap.add_argument("--node-name", default="forger")
    ap.add_argument("--dt", type=float, default=1e-3)
    a = ap.parse_args()
    j = a.index
    rclpy.init()
    node = rclpy.create_node(a.node_name)
    qos = QoSProfile(
        reliability=ReliabilityPolicy.RELIABLE,
        history=HistoryPolicy.KEEP_LAST,
        depth=1000,
        durability=DurabilityPolicy.VOLATILE,
    )
    pub = node.create_publisher(AgentState, f"/follower_{j}/state", qos)
    n = {"published": 0, "measurements": 0, "max_matched_readers": 0}
    sent = set()

    def forge(k: int, dim: int) -> None:
        for s in range(k + 1, k + 1 + a.ahead):
            if s in sent:
                continue
            sent.add(s)
            m = AgentState()
            t = s * a.dt
            m.stamp.sec, m.stamp.nanosec = int(t), int(round((t - int(t)) * 1e9))
            m.step, m.agent = s, j
            m.x = [3.0 + 0.5 * i for i in range(dim)]  # made up
            pub.publish(m)
            n["published"] += 1

    def on_measurement(m):
        n["measurements"] += 1
        forge(int(m.step), len(m.x))

    node.create_subscription(AgentState, f"/follower_{j}/measurement", on_measurement, qos)
    start = time.monotonic()
    end = start + a.seconds
    spins = 0
    while rclpy.ok() and time.monotonic() < end:
        spins += 1
        if a.until and spins % 100 == 0 and os.path.exists(a.until):
            break
        rclpy.spin_once(node, timeout_sec=0.001)
        if n["measurements"] == 0:
            forge(int((time.monotonic() - start) * 1000), 2)
        n["max_matched_readers"] = max(n["max_matched_readers"], pub.get_subscription_count())
    print(json.dumps(n), flush=True)
    node.destroy_node()
    rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
