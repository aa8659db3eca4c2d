#!/usr/bin/env python3
"""Watches which nodes subscribe to some topics, as `ros2 topic info -v` reports them.

Every --every seconds (default 0.05) it asks rclpy (Fast DDS) for the subscriptions of each
--topics name (get_subscriptions_info_by_topic, what `ros2 topic info -v` prints) and keeps a
change: the time and the sorted node names, per topic. It prints READY once it spins, and
stops after --duration seconds or once --stop-file exists (then --linger seconds more), and
writes FILE.json:

  {"changes": {topic: [[t_s, [node, ...]], ...]}, "polls": n}

Exit status 0; 2 on bad arguments.

    . tests/ros2/env.sh
    ROS_DOMAIN_ID=157 python3 tests/ros2/peer_topic_watch.py --topics /follower_1/state,/leader/state \\
        --duration 30 --out watch.json
"""

import argparse
import json
import os
import sys
import time


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--topics", required=True, help="comma-separated topic names (e.g. /leader/state)")
    ap.add_argument("--duration", type=float, required=True, help="seconds to watch at most")
    ap.add_argument("--every", type=float, default=0.05, help="seconds between looks (default 0.05)")
    ap.add_argument("--stop-file", default="", help="stop once this file exists")
    ap.add_argument("--linger", type=float, default=0.5, help="seconds to watch after --stop-file appears")
    ap.add_argument("--out", required=True, help="JSON file to write")
    args = ap.parse_args()
    topics = [t.strip() for t in args.topics.split(",") if t.strip()]
    if not topics or any(not t.startswith("/") for t in topics):
        ap.error("--topics: absolute topic names, e.g. /leader/state")
    if args.duration <= 0 or args.every <= 0 or args.linger < 0:
        ap.error("--duration and --every must be > 0, --linger >= 0")
    try:
        import rclpy
        from rclpy.executors import SingleThreadedExecutor
    except ImportError as e:
        print(f"peer_topic_watch: cannot import rclpy ({e}); source tests/ros2/env.sh first", file=sys.stderr)
        return 2
    rclpy.init()
    node = rclpy.create_node("rclpy_topic_watch")
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    changes = {t: [] for t in topics}
    t0 = time.monotonic()
    end = t0 + args.duration
    polls = 0
    print("READY", flush=True)
    try:
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=args.every)
            now = round(time.monotonic() - t0, 3)
            for t in topics:
                subs = sorted(
                    (i.node_namespace.rstrip("/") + "/" + i.node_name)
                    for i in node.get_subscriptions_info_by_topic(t)
                    if i.node_name != node.get_name()
                )
                if not changes[t] or changes[t][-1][1] != subs:
                    changes[t].append([now, subs])
            polls += 1
            if args.stop_file and os.path.exists(args.stop_file):
                end = min(end, time.monotonic() + args.linger)
                args.stop_file = ""
    except KeyboardInterrupt:
        pass
    with open(args.out, "w") as f:
        json.dump({"changes": changes, "polls": polls}, f, indent=1)
    node.destroy_node()
    rclpy.try_shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
