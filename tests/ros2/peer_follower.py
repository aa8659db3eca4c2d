#!/usr/bin/env python3
"""rclpy node that plays follower J of a run from a recording: for every measurement our plant
sends on /follower_J/measurement it publishes, like our follower node does,

  /follower_J/state             mas_msgs/AgentState     the measured x (for J's out-neighbours)
  /follower_J/control           mas_msgs/Control        u_J(k) from the recording (to the plant)
  /follower_J/controller_state  mas_msgs/ControllerState z, alpha, zeta, chi_hat, u (to the recorder)

with the values of trajectories.csv (written by `mas simulate`: shortest round-trip floats, so
they parse back to the very doubles). If our nodes are right, the run equals the recording.

usage: peer_follower.py --index J --order n --csv trajectories.csv [--hears-leader] [--timeout 120]
(--hears-leader: subscribe /leader/state as follower J does when b_J > 0; our leader waits for
every listener before it starts. --readers S: before READY, wait until /follower_J/state has S
matched readers and controller_state one, so that Fast DDS knows its readers before the first
step: start our followers and recorder first, the plant after READY.)
Prints READY once its endpoints exist; exits 0 after the last step, 3 on timeout.
"""

import argparse
import csv
import sys
import time

import rclpy
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mas_msgs.msg import AgentState, Control, ControllerState


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--index", type=int, required=True)
    ap.add_argument("--order", type=int, required=True)
    ap.add_argument("--csv", required=True)
    ap.add_argument("--hears-leader", action="store_true")
    ap.add_argument("--readers", type=int, default=0)
    ap.add_argument("--timeout", type=float, default=120.0)
    a = ap.parse_args()
    j, n = a.index, a.order
    with open(a.csv, newline="") as f:
        rows = list(csv.DictReader(f))
    col = lambda r, name: float(r[name])  # noqa: E731
    last = len(rows) - 1

    rclpy.init()
    node = rclpy.create_node(f"follower_{j}")
    qos = QoSProfile(
        reliability=ReliabilityPolicy.RELIABLE,
        history=HistoryPolicy.KEEP_LAST,
        depth=1000,
        durability=DurabilityPolicy.VOLATILE,
    )
    state_pub = node.create_publisher(AgentState, f"/follower_{j}/state", qos)
    control_pub = node.create_publisher(Control, f"/follower_{j}/control", qos)
    cs_pub = node.create_publisher(ControllerState, f"/follower_{j}/controller_state", qos)
    done = [False]
    published = [0]

    def on_measurement(m):
        k = int(m.step)
        if k > last or int(m.agent) != j:
            return
        r = rows[k]
        s = AgentState()
        s.stamp, s.step, s.agent, s.x = m.stamp, m.step, m.agent, list(m.x)
        state_pub.publish(s)
        u = col(r, f"u{j}")
        c = Control()
        c.stamp, c.step, c.agent, c.u = m.stamp, m.step, m.agent, u
        control_pub.publish(c)
        cs = ControllerState()
        cs.stamp, cs.step, cs.agent = m.stamp, m.step, m.agent
        cs.z = [col(r, f"z{j}_{i}") for i in range(1, n + 1)]
        cs.alpha = [col(r, f"alpha{j}_{i}") for i in range(1, n)]
        cs.zeta = [col(r, f"zeta{j}_{i}") for i in range(1, n)]
        cs.chi_hat = [col(r, f"chi_hat{j}_{i}") for i in range(1, n + 1)]
        cs.u = u
        cs.active_links, cs.dropped_links, cs.deadline_misses = [], [], 0
        cs_pub.publish(cs)
        published[0] += 1
        if k == last:
            done[0] = True

    node.create_subscription(AgentState, f"/follower_{j}/measurement", on_measurement, qos)
    if a.hears_leader:
        # the recording already holds what this follower computed from the leader
        node.create_subscription(AgentState, "/leader/state", lambda m: None, qos)
    start = time.monotonic()
    while a.readers and rclpy.ok() and time.monotonic() - start < a.timeout:
        # (the control's reader is the plant, started after READY)
        if state_pub.get_subscription_count() >= a.readers and cs_pub.get_subscription_count() >= 1:
            break
        rclpy.spin_once(node, timeout_sec=0.05)
    print("READY", flush=True)
    while rclpy.ok() and not done[0] and time.monotonic() - start < a.timeout:
        rclpy.spin_once(node, timeout_sec=0.05)
    # let the reliable writers deliver the last samples
    end = time.monotonic() + 2.0
    while rclpy.ok() and time.monotonic() < end:
        rclpy.spin_once(node, timeout_sec=0.05)
    print(f"published {published[0]} steps", file=sys.stderr)
    node.destroy_node()
    rclpy.shutdown()
    return 0 if done[0] else 3


if __name__ == "__main__":
    sys.exit(main())
