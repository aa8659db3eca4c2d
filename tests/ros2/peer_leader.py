#!/usr/bin/env python3
"""rclpy stand-in for the Rust `leader` node in lockstep mode (leader/src/node.rs).

Node /leader publishes mas_msgs/msg/AgentState on /leader/state (reliable,
keep-last --depth, volatile; agent 0) and follows /clock (best effort,
keep-last 1, volatile), which the plant publishes:

  * the message of step k: stamp = t_k = k*dt (float64) as sec/nanosec, the
    fraction rounded to the nearest ns (half away from zero, like
    mas_msgs::Time::from_secs_f64), x = (y0, y0', ..., y0^(n-1)) at t_k of
    y0 = offset + sum of terms (default -cos(1.5 t) + sin(0.5 t)), computed
    in the same order as leader::Trajectory::state;
  * first it waits until its publisher has --expect-subscribers matched
    subscriptions (followers with b_j > 0 plus the recorder; default 2), and,
    with --peers, until those nodes are seen subscribing /leader/state;
  * then it publishes steps 0..W at once, and on every /clock sample up to
    clock step + W (clock step = round(t/dt), never decreasing), where
    W = 2*round(clock_period/dt) + 2 by default;
  * it exits 0 once the clock reaches the last step round(t_end/dt), 1 if
    /clock stays silent for --idle seconds (after the first one) or --timeout
    is reached, 2 on bad arguments.

A JSON summary goes to stdout at the end.

    . tests/ros2/env.sh
    ROS_DOMAIN_ID=160 python3 tests/ros2/peer_leader.py --scenario-dt 1e-3 --t-end 10 --order 2
"""

import argparse
import json
import math
import os
import sys
import time


def round_half_away(x: float) -> int:
    """Rust's f64::round for x >= 0 (Python's round() rounds half to even)."""
    r = math.floor(x)
    if x - r >= 0.5:
        r += 1
    return int(r)


def stamp_of(t: float):
    """mas_msgs::Time::from_secs_f64_clamped for finite t >= 0: (sec, nanosec)."""
    if not math.isfinite(t) or t < 0:
        return 0, 0
    whole = math.floor(t)
    ns = float(round_half_away((t - whole) * 1e9))
    if ns >= 1e9:
        whole += 1.0
        ns -= 1e9
    if whole > 2**31 - 1:
        return 2**31 - 1, 999_999_999
    return int(whole), int(ns)


def parse_term(text: str):
    """KIND:AMPLITUDE:OMEGA[:PHASE] with KIND sin or cos."""
    parts = text.split(":")
    if len(parts) not in (3, 4) or parts[0] not in ("sin", "cos"):
        raise argparse.ArgumentTypeError(f"'{text}': expected KIND:AMPLITUDE:OMEGA[:PHASE], KIND sin or cos")
    try:
        amp, omega = float(parts[1]), float(parts[2])
        phase = float(parts[3]) if len(parts) == 4 else 0.0
    except ValueError:
        raise argparse.ArgumentTypeError(f"'{text}': amplitude, omega and phase must be numbers")
    if not (math.isfinite(amp) and math.isfinite(omega) and omega >= 0 and math.isfinite(phase)):
        raise argparse.ArgumentTypeError(f"'{text}': need finite amplitude/phase and finite omega >= 0")
    return parts[0], amp, omega, phase


def leader_state(offset: float, terms, t: float, n: int):
    """leader::Trajectory::state, operation for operation (so the floats are the same)."""
    out = [0.0] * n
    out[0] = offset
    for kind, amp, omega, phase in terms:
        arg = omega * t + phase
        s, c = math.sin(arg), math.cos(arg)
        cycle = (s, c, -s, -c) if kind == "sin" else (c, -s, -c, s)
        scale = amp
        for d in range(n):
            out[d] += scale * cycle[d % 4]
            scale *= omega
    return out


def writer_profile_file(heartbeat_ms: float) -> str:
    """A Fast DDS XML file: the current FASTDDS_DEFAULT_PROFILES_FILE (the localhost profile of
    env.sh) plus a default <data_writer> profile whose reliable heartbeat period is heartbeat_ms.

    Why: Fast DDS counts a RustDDS reader as matched as soon as it has the reader's SEDP
    announcement, while the RustDDS side matches our writer only when it has processed OUR
    announcement, a few ms later. Samples sent in between are dropped by RustDDS and repaired
    only on the writer's next periodic HEARTBEAT: 3 s by default, far beyond the followers'
    500 ms deadline."""
    import tempfile
    ns = int(round(heartbeat_ms * 1e6))
    writer = (f'<data_writer profile_name="peer_leader_writer" is_default_profile="true"><times>'
              f'<heartbeat_period><sec>{ns // 1_000_000_000}</sec><nanosec>{ns % 1_000_000_000}</nanosec>'
              f'</heartbeat_period></times></data_writer>')
    base = os.environ.get("FASTDDS_DEFAULT_PROFILES_FILE", "")
    text = None
    if base and os.path.isfile(base):
        with open(base) as f:
            text = f.read()
        if "</profiles>" in text:
            text = text.replace("</profiles>", writer + "\n</profiles>", 1)
        else:
            print(f"peer_leader: {base} has no </profiles>; using only the writer profile", file=sys.stderr)
            text = None
    if text is None:
        text = ('<?xml version="1.0" encoding="UTF-8" ?>\n<profiles xmlns="http://www.eprosima.com">'
                + writer + "</profiles>\n")
    fd, path = tempfile.mkstemp(prefix="peer_leader_", suffix=".xml")
    with os.fdopen(fd, "w") as f:
        f.write(text)
    return path


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--scenario-dt", type=float, required=True, help="timing.dt [s]")
    ap.add_argument("--t-end", type=float, required=True, help="timing.t_end [s]")
    ap.add_argument("--order", type=int, required=True, help="state dimension n (>= 1; len(x))")
    ap.add_argument("--window", type=int, default=None,
                    help="steps published ahead of /clock (default 2*round(clock_period/dt)+2)")
    ap.add_argument("--clock-period", type=float, default=0.01, help="timing.clock_period_s (default 0.01)")
    ap.add_argument("--expect-subscribers", type=int, default=2,
                    help="matched subscriptions of /leader/state to wait for (default 2: one follower + recorder)")
    ap.add_argument("--peers", default="",
                    help="comma-separated node names (e.g. /follower_2,/recorder) that must also be seen "
                         "subscribing /leader/state in the ROS graph before publishing")
    ap.add_argument("--offset", type=float, default=0.0, help="leader.offset (default 0)")
    ap.add_argument("--term", type=parse_term, action="append", default=None, metavar="KIND:AMP:OMEGA[:PHASE]",
                    help="leader term, repeatable, in scenario order (default cos:-1:1.5 sin:1:0.5)")
    ap.add_argument("--depth", type=int, default=1000, help="keep-last depth of /leader/state (default 1000)")
    ap.add_argument("--heartbeat-ms", type=float, default=20.0,
                    help="Fast DDS heartbeat period of the /leader/state writer [ms] (default 20; 0 keeps Fast "
                         "DDS's 3 s); see writer_profile_file()")
    ap.add_argument("--settle", type=float, default=0.0,
                    help="extra seconds to wait after the subscribers matched, before step 0 (default 0)")
    ap.add_argument("--discovery-timeout", type=float, default=30.0,
                    help="max seconds to wait for the subscribers (default 30)")
    ap.add_argument("--idle", type=float, default=10.0,
                    help="fail when /clock is silent this long once it has started (default 10)")
    ap.add_argument("--timeout", type=float, default=300.0, help="overall limit in seconds (default 300)")
    ap.add_argument("--name", default="leader", help="node name (default leader: the followers wait for /leader)")
    args = ap.parse_args()

    dt, t_end = args.scenario_dt, args.t_end
    if not (math.isfinite(dt) and dt > 0):
        ap.error("--scenario-dt must be a finite number > 0")
    if not (math.isfinite(t_end) and t_end > 0) or dt > t_end:
        ap.error("--t-end must be a finite number >= --scenario-dt")
    if args.order < 1:
        ap.error("--order must be >= 1")
    if not (math.isfinite(args.clock_period) and args.clock_period > 0):
        ap.error("--clock-period must be > 0")
    if args.window is not None and args.window < 0:
        ap.error("--window must be >= 0")
    if args.expect_subscribers < 0 or args.depth < 1 or args.timeout <= 0 or args.idle <= 0:
        ap.error("--expect-subscribers >= 0, --depth >= 1, --timeout > 0, --idle > 0 required")
    if not math.isfinite(args.offset):
        ap.error("--offset must be finite")
    terms = args.term if args.term is not None else [("cos", -1.0, 1.5, 0.0), ("sin", 1.0, 0.5, 0.0)]
    peers = [p if p.startswith("/") else "/" + p for p in args.peers.split(",") if p.strip()]
    last = round_half_away(t_end / dt)
    clock_every = max(1, round_half_away(args.clock_period / dt))
    window = args.window if args.window is not None else 2 * clock_every + 2

    if not (math.isfinite(args.heartbeat_ms) and args.heartbeat_ms >= 0) or not args.settle >= 0:
        ap.error("--heartbeat-ms and --settle must be >= 0")
    t0 = time.monotonic()
    deadline = t0 + args.timeout
    profile = None
    if args.heartbeat_ms > 0:
        profile = writer_profile_file(args.heartbeat_ms)
        os.environ["FASTDDS_DEFAULT_PROFILES_FILE"] = profile  # read by Fast DDS at rclpy.init()
    try:
        import rclpy
        from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
        from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
        from builtin_interfaces.msg import Time
        from mas_msgs.msg import AgentState
        from rosgraph_msgs.msg import Clock
    except ImportError as e:
        print(f"peer_leader: cannot import rclpy / mas_msgs ({e}); source tests/ros2/env.sh first", file=sys.stderr)
        return 2

    def log(msg):
        print(f"peer_leader [{time.monotonic() - t0:7.3f}s]: {msg}", file=sys.stderr, flush=True)

    state_qos = QoSProfile(reliability=ReliabilityPolicy.RELIABLE, history=HistoryPolicy.KEEP_LAST,
                           depth=args.depth, durability=DurabilityPolicy.VOLATILE)
    clock_qos = QoSProfile(reliability=ReliabilityPolicy.BEST_EFFORT, history=HistoryPolicy.KEEP_LAST,
                           depth=1, durability=DurabilityPolicy.VOLATILE)
    rclpy.init()
    node = rclpy.create_node(args.name)
    if profile:
        os.unlink(profile)  # already parsed
    pub = node.create_publisher(AgentState, "/leader/state", state_qos)
    st = {"clock_step": 0, "next": 0, "clock_count": 0, "last_clock": None, "first_clock": None}

    def publish_up_to(upto):
        upto = min(upto, last)
        while st["next"] <= upto:
            k = st["next"]
            t = float(k) * dt
            sec, ns = stamp_of(t)
            pub.publish(AgentState(stamp=Time(sec=sec, nanosec=ns), step=k, agent=0,
                                   x=leader_state(args.offset, terms, t, args.order)))
            st["next"] = k + 1

    started = [False]

    def on_clock(msg):
        now = time.monotonic()
        st["clock_count"] += 1
        st["last_clock"] = now
        if st["first_clock"] is None:
            st["first_clock"] = now
        t = msg.clock.sec + msg.clock.nanosec * 1e-9
        k = round_half_away(t / dt) if (math.isfinite(t) and t > 0) else 0
        st["clock_step"] = max(st["clock_step"], k)
        if started[0]:
            publish_up_to(st["clock_step"] + window)

    node.create_subscription(Clock, "/clock", on_clock, clock_qos)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    log(f"/{args.name} on ROS_DOMAIN_ID={os.environ.get('ROS_DOMAIN_ID', '0')}: dt={dt} t_end={t_end} "
        f"last step {last}, window {window}, waiting for {args.expect_subscribers} subscriber(s)"
        + (f" incl. {peers}" if peers else ""))

    result = {"ok": False, "node": "/" + args.name, "last_step": last, "window": window, "order": args.order}
    rc = 1
    try:
        # 1. discovery: matched subscriptions of /leader/state (+ named peers in the graph)
        disc_deadline = min(deadline, t0 + args.discovery_timeout)
        seen = []
        while True:
            executor.spin_once(timeout_sec=0.02)
            count = pub.get_subscription_count()
            if peers:
                infos = node.get_subscriptions_info_by_topic("/leader/state")
                seen = sorted({(i.node_namespace.rstrip("/") + "/" + i.node_name) for i in infos})
            if count >= args.expect_subscribers and all(p in seen for p in peers):
                break
            if time.monotonic() >= disc_deadline:
                raise TimeoutError(f"/leader/state has {count} matched subscription(s), need "
                                   f"{args.expect_subscribers}" + (f"; graph shows subscribers {seen}, need {peers}"
                                                                   if peers else "")
                                   + f" (after {time.monotonic() - t0:.1f} s)")
        result["matched_subscribers"] = count
        result["subscriber_nodes"] = seen if peers else sorted(
            {(i.node_namespace.rstrip("/") + "/" + i.node_name) for i in node.get_subscriptions_info_by_topic(
                "/leader/state")})
        result["discovery_s"] = round(time.monotonic() - t0, 3)
        log(f"{count} subscription(s) matched {result['subscriber_nodes']}; publishing steps 0..{min(window, last)}")
        settle_end = time.monotonic() + args.settle
        while time.monotonic() < settle_end:
            executor.spin_once(timeout_sec=0.01)
        # 2. lockstep
        started[0] = True
        publish_up_to(max(window, st["clock_step"] + window))
        wait_start = time.monotonic()
        while st["clock_step"] < last:
            now = time.monotonic()
            if now >= deadline:
                raise TimeoutError(f"--timeout {args.timeout} s reached at clock step {st['clock_step']} of {last}")
            silent_since = st["last_clock"] if st["last_clock"] is not None else wait_start
            limit = args.idle if st["last_clock"] is not None else max(args.idle, args.discovery_timeout)
            if now - silent_since > limit:
                raise TimeoutError(f"no /clock for {limit:.1f} s (clock step {st['clock_step']} of {last}, "
                                   f"{st['clock_count']} /clock samples)")
            executor.spin_once(timeout_sec=0.05)
        result["ok"] = True
        rc = 0
        log(f"clock reached step {last}; published {st['next']} states")
    except TimeoutError as e:
        result["error"] = str(e)
        log(f"ERROR: {e}")
    except (KeyboardInterrupt, ExternalShutdownException):
        result["error"] = "interrupted"
        log("interrupted")
    result.update(published=st["next"], clock_step=st["clock_step"], clock_count=st["clock_count"],
                  elapsed_s=round(time.monotonic() - t0, 3),
                  run_s=None if st["first_clock"] is None else round(time.monotonic() - st["first_clock"], 3))
    print(json.dumps(result), flush=True)
    executor.shutdown(timeout_sec=1.0)
    node.destroy_node()
    if rclpy.ok():
        rclpy.shutdown()
    return rc


if __name__ == "__main__":
    sys.exit(main())
