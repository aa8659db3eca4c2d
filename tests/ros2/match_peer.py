#!/usr/bin/env python3
"""rclpy (Fast DDS) peer for tests/ros2/match_times.sh: when does it match our endpoints?

One node (--name, default match_peer) with
- a reliable, volatile reader of every topic of a paper run (/leader/state, and for
  j = 1..N /follower_j/{state,measurement,control,controller_state}) and a best-effort
  /clock reader: it records the wall time (time.time()) of the first sample of each topic
  that is not its own;
- every 10 ms it reads its ROS graph (rclpy get_publishers_info_by_topic /
  get_subscriptions_info_by_topic on those 18 topics) and records, for every endpoint of
  another participant, the wall time it first appeared: that is when Fast DDS processed
  the endpoint's SEDP announcement, i.e. matched it (an endpoint whose announcement Fast
  DDS drops never appears);
- a reliable, volatile writer on every topic our nodes read (the same 17 topics, plus
  /clock, which our leader reads): our readers match it, which match_times.sh reads from
  our nodes' logs (RustDDS's "Matched new remote writer"). Every --period seconds it
  publishes one sample per mas topic with agent id 99, which our nodes reject as an
  "unexpected agent id" (counted, logged, harmless; see peer_flood.py). /clock is never
  written: a foreign clock would be a real input to our leader.

It prints READY (flushed) once its entities exist, runs --duration seconds (or until
SIGTERM/SIGINT), then writes
--out (JSON): {"ready_wall": t, "first_sample_wall": {topic: t or null}, "name": ...,
"own_prefix": hex, "endpoints": [{"topic", "kind": "writer"|"reader", "gid": hex (GUID, 16
bytes), "node": name, "first_seen_wall": t}, ...]}.

    . tests/ros2/env.sh
    ROS_DOMAIN_ID=60 python3 tests/ros2/match_peer.py --followers 4 --duration 10 --out peer.json
"""

import argparse
import json
import signal
import sys
import time


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--followers", type=int, default=4)
    ap.add_argument("--duration", type=float, required=True, help="seconds to run after READY")
    ap.add_argument("--out", required=True)
    ap.add_argument("--name", default="match_peer")
    ap.add_argument("--period", type=float, default=0.25, help="seconds between bogus samples (default 0.25)")
    ap.add_argument("--order", type=int, default=2, help="state dimension n (default 2)")
    a = ap.parse_args()
    try:
        import rclpy
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from mas_msgs.msg import AgentState, Control, ControllerState
        from rosgraph_msgs.msg import Clock
    except ImportError as e:
        print(f"match_peer: cannot import rclpy / mas_msgs ({e}); source tests/ros2/env.sh first", file=sys.stderr)
        return 2

    reliable = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST, depth=100,
                          durability=DurabilityPolicy.VOLATILE)
    best_effort = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST, depth=1,
                             durability=DurabilityPolicy.VOLATILE)
    rclpy.init()
    node = rclpy.create_node(a.name)
    topics = [("/leader/state", AgentState)]
    for j in range(1, a.followers + 1):
        topics += [(f"/follower_{j}/state", AgentState), (f"/follower_{j}/measurement", AgentState),
                   (f"/follower_{j}/control", Control), (f"/follower_{j}/controller_state", ControllerState)]
    first = {t: None for t, _ in topics}
    first["/clock"] = None

    def cb(topic):
        def f(msg):
            if first[topic] is None and getattr(msg, "agent", None) != 99:  # not our own bogus sample
                first[topic] = time.time()
        return f

    subs = [node.create_subscription(ty, t, cb(t), reliable) for t, ty in topics]
    subs.append(node.create_subscription(Clock, "/clock", cb("/clock"), best_effort))
    pubs = [(node.create_publisher(ty, t, reliable), ty) for t, ty in topics]
    clock_pub = node.create_publisher(Clock, "/clock", reliable)  # matched by our leader, never written

    def bogus(ty):
        m = ty()
        m.step = 1
        m.agent = 99  # no such agent: rejected as "unexpected agent id"
        if ty is AgentState:
            m.x = [0.0] * a.order
        elif ty is ControllerState:
            m.z = [0.0] * a.order
            m.alpha = [0.0] * a.order
            m.zeta = [0.0] * a.order
            m.chi_hat = [0.0]
        return m

    seen = {}  # (topic, kind, gid) -> {"node", "first_seen_wall"}
    own = [None]

    def poll_graph():
        now = time.time()
        for t in [t for t, _ in topics] + ["/clock"]:
            for kind, infos in (("writer", node.get_publishers_info_by_topic(t)),
                                ("reader", node.get_subscriptions_info_by_topic(t))):
                for i in infos:
                    gid = bytes(i.endpoint_gid[:16]).hex()
                    if i.node_name == a.name and i.node_namespace == "/":
                        own[0] = gid[:24]
                        continue
                    key = (t, kind, gid)
                    if key not in seen:
                        seen[key] = {"node": i.node_namespace.rstrip("/") + "/" + i.node_name, "first_seen_wall": now}

    ready = time.time()
    print("READY", flush=True)
    next_poll = time.monotonic()
    next_pub = time.monotonic()
    end = time.monotonic() + a.duration
    stop = [False]
    signal.signal(signal.SIGTERM, lambda *_: stop.__setitem__(0, True))
    try:
        while rclpy.ok() and time.monotonic() < end and not stop[0]:
            if time.monotonic() >= next_pub:
                for p, ty in pubs:
                    p.publish(bogus(ty))
                next_pub += a.period
            if time.monotonic() >= next_poll:
                poll_graph()
                next_poll += 0.01
            rclpy.spin_once(node, timeout_sec=0.002)
    except KeyboardInterrupt:
        pass
    out = {"name": a.name, "ready_wall": ready, "first_sample_wall": first, "own_prefix": own[0],
           "endpoints": [{"topic": t, "kind": k, "gid": g, **v} for (t, k, g), v in sorted(seen.items())]}
    with open(a.out, "w") as f:
        json.dump(out, f)
    del subs, clock_pub
    node.destroy_node()
    if rclpy.ok():
        rclpy.shutdown()
    return 0


if __name__ == "__main__":
    sys.exit(main())
