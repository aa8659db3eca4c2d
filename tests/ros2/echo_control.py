#!/usr/bin/env python3
"""rclpy stand-in for `pingpong --role pong`: echoes mas_msgs/msg/Control.

Subscribes /pingpong/ping and republishes every message unchanged on
/pingpong/pong, both with reliable / keep-last 16 / volatile QoS (the Rust
side's qos::lockstep). The node is named "pong" because the Rust ping waits
for a peer node called /pong. It exits after the ping's stop message
(step == 2**64 - 1), after --idle seconds without a ping, or on Ctrl-C.

    . tests/ros2/env.sh
    ROS_DOMAIN_ID=88 python3 tests/ros2/echo_control.py &
    ROS_DOMAIN_ID=88 target/release/examples/pingpong --role ping --count 200
"""

import argparse
import sys
import time

import rclpy
from rclpy.executors import ExternalShutdownException
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from mas_msgs.msg import Control

PING_TOPIC = "/pingpong/ping"
PONG_TOPIC = "/pingpong/pong"
STOP_STEP = 2**64 - 1


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--name", default="pong", help="node name (default pong, what the Rust ping waits for)")
    ap.add_argument("--idle", type=float, default=60.0, help="exit after this many seconds without a ping (default 60)")
    args = ap.parse_args()

    qos = QoSProfile(
        reliability=ReliabilityPolicy.RELIABLE,
        history=HistoryPolicy.KEEP_LAST,
        depth=16,
        durability=DurabilityPolicy.VOLATILE,
    )
    rclpy.init()
    node = rclpy.create_node(args.name)
    pub = node.create_publisher(Control, PONG_TOPIC, qos)
    state = {"answered": 0, "stop": False, "last": time.monotonic()}

    def on_ping(msg: Control) -> None:
        state["last"] = time.monotonic()
        if msg.step == STOP_STEP:
            state["stop"] = True
            return
        pub.publish(msg)
        state["answered"] += 1

    node.create_subscription(Control, PING_TOPIC, on_ping, qos)
    print(f"echo_control: node /{args.name} echoing {PING_TOPIC} -> {PONG_TOPIC}", file=sys.stderr, flush=True)
    rc = 0
    try:
        while rclpy.ok() and not state["stop"]:
            rclpy.spin_once(node, timeout_sec=0.5)
            if time.monotonic() - state["last"] > args.idle:
                print(f"echo_control: no ping for {args.idle} s, giving up", file=sys.stderr)
                rc = 1
                break
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    print(f"echo_control: {state['answered']} messages echoed" + (", stop received" if state["stop"] else ""),
          file=sys.stderr, flush=True)
    node.destroy_node()
    if rclpy.ok():
        rclpy.shutdown()
    return rc


if __name__ == "__main__":
    sys.exit(main())
