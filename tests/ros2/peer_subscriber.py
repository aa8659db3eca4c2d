#!/usr/bin/env python3
"""rclpy observer of a mas-consensus run: records every message of every topic.

One node /rclpy_observer subscribes (reliable, keep-last 1000, volatile) to
/leader/state and, for j = 1..N, /follower_j/state, /follower_j/measurement,
/follower_j/control, /follower_j/controller_state, plus /clock (best effort,
keep-last 1, volatile, like rclcpp's ClockQoS). Start it BEFORE the run: it
prints READY on stdout (flushed) once its subscriptions exist, and only data
published after a reader matched is received (volatile topics).

It exits when every follower's /control and /controller_state has delivered
step K (then it spins --linger seconds more for the stragglers of the other
topics), or once nothing has arrived for --timeout seconds (a loaded host only
slows it; at most 5 times --timeout in all), and writes FILE.json:

  {"topics": {TOPIC: {"type": "mas_msgs/msg/Control", "count": n,
                      "samples": [[step, {"u": ...}], ...]}, ...},
   "clock_count": n, "complete": bool, "timed_out": bool, ...}

Values per type: AgentState {"x"}, Control {"u"}, ControllerState {"z",
"alpha", "zeta", "chi_hat", "u"}, Clock {"sec", "nanosec"} (its step is
round(t/dt) with --dt, else null). Samples are in arrival order. Non-finite
floats are written as the strings "nan", "inf", "-inf" (strict JSON).
A one-line JSON summary goes to stdout at the end; exit status 0 when
complete, 3 on timeout, 2 on bad arguments / set-up errors.

    . tests/ros2/env.sh
    ROS_DOMAIN_ID=151 python3 tests/ros2/peer_subscriber.py --followers 4 --steps 10000 --out obs.json &
    # wait for READY, then
    ROS_DOMAIN_ID=151 launch_scripts/launch.sh launch_scripts/scenarios/paper.toml --out results/x
"""

import argparse
import json
import math
import os
import sys
import time


def fnum(v):
    v = float(v)
    if math.isfinite(v):
        return v
    return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")


def flist(seq):
    return [fnum(v) for v in seq]


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--followers", type=int, required=True, help="number of followers N (topics of j = 1..N)")
    ap.add_argument("--steps", type=int, required=True, help="last step K (round(t_end/dt)); done when every "
                    "/follower_j/control and /controller_state has step K")
    ap.add_argument("--out", required=True, help="JSON file to write")
    ap.add_argument("--timeout", type=float, default=300.0,
                    help="give up when nothing arrived for this many seconds, or after 5 times as long in all "
                         "(default 300)")
    ap.add_argument("--linger", type=float, default=0.5,
                    help="after completion keep spinning this long for late samples of other topics (default 0.5)")
    ap.add_argument("--dt", type=float, default=None, help="step dt, to give /clock samples a step round(t/dt)")
    ap.add_argument("--depth", type=int, default=1000, help="keep-last depth of the reliable readers (default 1000)")
    ap.add_argument("--executor", choices=["events", "single"], default="events",
                    help="rclpy executor: events (rclpy.experimental.EventsExecutor, faster; default) or single "
                         "(SingleThreadedExecutor)")
    ap.add_argument("--name", default="rclpy_observer", help="node name (default rclpy_observer)")
    args = ap.parse_args()
    if args.followers < 1:
        ap.error("--followers must be >= 1")
    if args.steps < 0:
        ap.error("--steps must be >= 0")
    if args.timeout <= 0:
        ap.error("--timeout must be > 0")
    if args.dt is not None and not (args.dt > 0 and math.isfinite(args.dt)):
        ap.error("--dt must be a finite number > 0")
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        ap.error(f"--out: directory {out_dir} does not exist")

    t_start = time.monotonic()
    try:
        import rclpy
        from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from mas_msgs.msg import AgentState, Control, ControllerState
        from rosgraph_msgs.msg import Clock
    except ImportError as e:
        print(f"peer_subscriber: cannot import rclpy / mas_msgs ({e}); source tests/ros2/env.sh first",
              file=sys.stderr)
        return 2

    reliable = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                          depth=args.depth, durability=DurabilityPolicy.VOLATILE)
    clock_qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                           depth=1, durability=DurabilityPolicy.VOLATILE)

    rclpy.init()
    node = rclpy.create_node(args.name)
    topics = {}  # topic -> {"type", "count", "samples"}
    K = args.steps
    pending = set()  # (topic) of /control and /controller_state still waiting for step K
    first_rx = [None]

    def rec(topic, type_name, conv, done_topic):
        # The hot path only keeps the message object (conversion to JSON values happens after
        # the run): rclpy has to keep up with ~17 topics x ~700 steps/s of the lockstep run.
        entry = {"type": type_name, "count": 0, "samples": [], "_msgs": [], "_conv": conv}
        topics[topic] = entry
        msgs = entry["_msgs"]
        append = msgs.append

        def cb(msg):
            append(msg)
            if done_topic and msg.step == K:
                pending.discard(topic)

        return cb

    def agent_state(m):
        return int(m.step), {"x": flist(m.x)}

    def control(m):
        return int(m.step), {"u": fnum(m.u)}

    def controller_state(m):
        return int(m.step), {"z": flist(m.z), "alpha": flist(m.alpha), "zeta": flist(m.zeta),
                             "chi_hat": flist(m.chi_hat), "u": fnum(m.u)}

    def clock(m):
        sec, ns = int(m.clock.sec), int(m.clock.nanosec)
        step = round((sec + ns * 1e-9) / args.dt) if args.dt else None
        return step, {"sec": sec, "nanosec": ns}

    specs = [("/leader/state", AgentState, "mas_msgs/msg/AgentState", agent_state, reliable, False)]
    for j in range(1, args.followers + 1):
        specs += [
            (f"/follower_{j}/state", AgentState, "mas_msgs/msg/AgentState", agent_state, reliable, False),
            (f"/follower_{j}/measurement", AgentState, "mas_msgs/msg/AgentState", agent_state, reliable, False),
            (f"/follower_{j}/control", Control, "mas_msgs/msg/Control", control, reliable, True),
            (f"/follower_{j}/controller_state", ControllerState, "mas_msgs/msg/ControllerState",
             controller_state, reliable, True),
        ]
    specs.append(("/clock", Clock, "rosgraph_msgs/msg/Clock", clock, clock_qos, False))
    subs = {}
    for topic, cls, tname, conv, qos, done in specs:
        if done:
            pending.add(topic)
        subs[topic] = node.create_subscription(cls, topic, rec(topic, tname, conv, done), qos)

    if args.executor == "events":
        try:
            from rclpy.experimental import EventsExecutor
        except ImportError:
            print("peer_subscriber: this rclpy has no rclpy.experimental.EventsExecutor; use --executor single",
                  file=sys.stderr)
            return 2
        executor = EventsExecutor()
    else:
        executor = SingleThreadedExecutor()
    executor.add_node(node)
    t_ready = time.monotonic()
    wall_ready = time.time()
    print("READY", flush=True)
    print(f"peer_subscriber: /{args.name} on ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}, "
          f"{len(subs)} subscriptions, waiting for step {K} on {len(pending)} topics", file=sys.stderr, flush=True)

    deadline = t_start + 5 * args.timeout
    last_progress, seen = time.monotonic(), 0
    interrupted = False
    t_complete = None
    matched_at = {}  # topic -> seconds after READY when a publisher first matched
    try:
        while rclpy.ok():
            now = time.monotonic()
            total = sum(len(e["_msgs"]) for e in topics.values())
            if total != seen:
                last_progress, seen = now, total
            if now >= deadline or now - last_progress >= args.timeout:
                break
            if not pending:
                if t_complete is None:
                    t_complete = now
                if now - t_complete >= args.linger:
                    break
            if len(matched_at) < len(subs):
                for topic, s in subs.items():
                    if topic not in matched_at and s.get_publisher_count() > 0:
                        matched_at[topic] = round(time.time() - wall_ready, 3)
            executor.spin_once(timeout_sec=0.01 if len(matched_at) < len(subs) else 0.05)
            if first_rx[0] is None and any(e["_msgs"] for e in topics.values()):
                first_rx[0] = round(time.monotonic() - t_ready, 3)
    except (KeyboardInterrupt, ExternalShutdownException):
        interrupted = True
    interrupted = interrupted or not rclpy.ok()
    t_end = time.monotonic()
    complete = not pending
    try:
        publishers = {t: s.get_publisher_count() for t, s in subs.items()}
    except Exception:  # context already shut down (SIGINT/SIGTERM)
        publishers = None
    for entry in topics.values():
        conv = entry.pop("_conv")
        entry["samples"] = [conv(m) for m in entry.pop("_msgs")]
        entry["count"] = len(entry["samples"])

    result = {
        "topics": topics,
        "clock_count": topics["/clock"]["count"],
        "complete": complete,
        "timed_out": not complete and not interrupted,
        "missing_last_step": sorted(pending),
        "steps": K,
        "followers": args.followers,
        "node": "/" + args.name,
        "ready_after_s": round(t_ready - t_start, 3),
        "ready_wall_time": round(wall_ready, 3),
        "publisher_matched_after_ready_s": matched_at,
        "publisher_count_at_end": publishers,
        "first_message_after_ready_s": first_rx[0],
        "complete_after_ready_s": None if t_complete is None else round(t_complete - t_ready, 3),
        "interrupted": interrupted,
        "executor": args.executor,
        "depth": args.depth,
        "elapsed_s": round(t_end - t_start, 3),
    }
    try:
        with open(args.out, "w") as f:
            json.dump(result, f, allow_nan=False)
    except OSError as e:
        print(f"peer_subscriber: cannot write {args.out}: {e}", file=sys.stderr)
        return 2
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    summary = {k: v for k, v in result.items() if k != "topics"}
    summary["counts"] = {t: e["count"] for t, e in topics.items()}
    summary["first_step"] = {t: (e["samples"][0][0] if e["samples"] else None) for t, e in topics.items()}
    summary["out"] = args.out
    print(json.dumps(summary), flush=True)
    if interrupted and not complete:
        print(f"peer_subscriber: interrupted; no step {K} yet on {sorted(pending)}", file=sys.stderr)
        return 3
    if not complete:
        print(f"peer_subscriber: nothing for {args.timeout} s (or {5 * args.timeout} s in all); no step {K} yet on "
              f"{sorted(pending)}",
              file=sys.stderr)
        return 3
    return 0


if __name__ == "__main__":
    sys.exit(main())
