#!/usr/bin/env python3
"""Dumps the ROS 2 graph as rclpy (Fast DDS) sees it, once the expected nodes are visible.

Waits until every name of --expect-nodes (e.g. leader,follower_1,/plant; a
name without a leading "/" is in the root namespace) is in
get_node_names_and_namespaces(), spins --settle seconds more so the endpoints
of those nodes are discovered too, then writes FILE.json:

  {"nodes": [[name, namespace], ...],
   "topics": [[topic, [type, ...]], ...],
   "subscriptions_by_node": {"/follower_1": [[topic, [type, ...]], ...], ...},
   "publishers_by_node": {...},
   "endpoints": {topic: {"publishers": [{node, type, reliability, durability,
                 history, depth}], "subscriptions": [...]}},
   "complete": bool, "missing": [...], "waited_s": s}

Node names come from ros_discovery_info (which ros2-client publishes); DDS
endpoints that no node claims show up under "_CREATED_BY_BARE_DDS_APP_".
Exit status 0 when all nodes were seen, 3 on timeout (the JSON is written
either way), 2 on bad arguments.

    . tests/ros2/env.sh
    ROS_DOMAIN_ID=157 python3 tests/ros2/peer_graph.py --expect-nodes leader,plant --timeout 20 --out graph.json
"""

import argparse
import json
import os
import sys
import time


def full_name(name: str, ns: str) -> str:
    return (ns.rstrip("/") + "/" + name) if ns else "/" + name


def reference_hash(ty):
    """RIHS01 hash rosidl wrote for type PKG/msg/NAME, or None if its package is not installed."""
    try:
        from ament_index_python.packages import get_package_share_directory
        pkg, _, name = ty.split("/")
        with open(os.path.join(get_package_share_directory(pkg), "msg", name + ".json")) as f:
            for h in json.load(f)["type_hashes"]:
                if h["type_name"] == ty:
                    return h["hash_string"]
    except Exception:
        return None
    return None


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--expect-nodes", default="",
                    help="comma-separated node names to wait for (e.g. /leader,/follower_1); empty: only --settle")
    ap.add_argument("--timeout", type=float, required=True, help="max seconds to wait for the nodes")
    ap.add_argument("--out", required=True, help="JSON file to write")
    ap.add_argument("--settle", type=float, default=1.0,
                    help="seconds to keep spinning after the nodes appeared, for their endpoints (default 1)")
    ap.add_argument("--name", default="rclpy_graph", help="name of this node (default rclpy_graph)")
    ap.add_argument("--include-self", action="store_true", help="keep this node in the dump")
    args = ap.parse_args()
    if args.timeout <= 0 or args.settle < 0:
        ap.error("--timeout must be > 0 and --settle >= 0")
    expected = []
    for n in args.expect_nodes.split(","):
        n = n.strip()
        if n:
            expected.append(n if n.startswith("/") else "/" + n)
    out_dir = os.path.dirname(os.path.abspath(args.out))
    if not os.path.isdir(out_dir):
        ap.error(f"--out: directory {out_dir} does not exist")

    t0 = time.monotonic()
    try:
        import rclpy
        from rclpy.executors import ExternalShutdownException, SingleThreadedExecutor
    except ImportError as e:
        print(f"peer_graph: cannot import rclpy ({e}); source tests/ros2/env.sh first", file=sys.stderr)
        return 2
    rclpy.init()
    node = rclpy.create_node(args.name)
    executor = SingleThreadedExecutor()
    executor.add_node(node)
    me = full_name(node.get_name(), node.get_namespace())

    def visible():
        return {full_name(n, ns) for n, ns in node.get_node_names_and_namespaces()}

    missing = list(expected)
    first_seen = {}
    interrupted = False
    try:
        deadline = t0 + args.timeout
        while time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            seen = visible()
            for n in expected:
                if n in seen and n not in first_seen:
                    first_seen[n] = round(time.monotonic() - t0, 3)
            missing = [n for n in expected if n not in seen]
            if not missing:
                break
        if not missing:
            end = time.monotonic() + args.settle
            while time.monotonic() < end:
                executor.spin_once(timeout_sec=0.05)
    except (KeyboardInterrupt, ExternalShutdownException):
        interrupted = True
    waited = round(time.monotonic() - t0, 3)

    def qos_of(info):
        q = info.qos_profile
        return {"reliability": q.reliability.name, "durability": q.durability.name, "history": q.history.name,
                "depth": q.depth}

    result = {"complete": not missing and not interrupted, "missing": missing, "expected": expected,
              "first_seen_s": first_seen, "waited_s": waited,
              "domain": os.environ.get("ROS_DOMAIN_ID", "0")}
    try:
        nodes = [[n, ns] for n, ns in node.get_node_names_and_namespaces()
                 if args.include_self or full_name(n, ns) != me]
        result["nodes"] = sorted(nodes)
        topics = node.get_topic_names_and_types()
        result["topics"] = sorted([t, list(ty)] for t, ty in topics)
        subs, pubs = {}, {}
        for n, ns in result["nodes"]:
            key = full_name(n, ns)
            for table, fn in ((subs, node.get_subscriber_names_and_types_by_node),
                              (pubs, node.get_publisher_names_and_types_by_node)):
                try:
                    table[key] = sorted([t, list(ty)] for t, ty in fn(n, ns))
                except Exception as e:  # NodeNameNonExistentError if it vanished meanwhile
                    table[key] = {"error": f"{type(e).__name__}: {e}"}
        result["subscriptions_by_node"] = subs
        result["publishers_by_node"] = pubs
        endpoints = {}
        for t, _ in result["topics"]:
            endpoints[t] = {
                side: sorted(({"node": full_name(i.node_name, i.node_namespace), "type": i.topic_type,
                               "type_hash": str(i.topic_type_hash), **qos_of(i)}
                              for i in fn(t) if args.include_self or full_name(i.node_name, i.node_namespace) != me),
                             key=lambda d: d["node"])
                for side, fn in (("publishers", node.get_publishers_info_by_topic),
                                 ("subscriptions", node.get_subscriptions_info_by_topic))}
        result["endpoints"] = endpoints
        # what rosidl computed for each type seen (share/PKG/msg/NAME.json), the reference
        refs = {}
        for _, types in result["topics"]:
            for ty in types:
                refs[ty] = reference_hash(ty)
        result["reference_hashes"] = refs
    except Exception as e:
        result["error"] = f"{type(e).__name__}: {e}"
    try:
        with open(args.out, "w") as f:
            json.dump(result, f, indent=1)
    except OSError as e:
        print(f"peer_graph: cannot write {args.out}: {e}", file=sys.stderr)
        return 2
    finally:
        executor.shutdown(timeout_sec=1.0)
        node.destroy_node()
        if rclpy.ok():
            rclpy.shutdown()
    print(json.dumps({k: result.get(k) for k in ("complete", "missing", "first_seen_s", "waited_s", "nodes")}
                     | {"out": args.out}), flush=True)
    if missing:
        print(f"peer_graph: timeout after {args.timeout} s; not visible: {missing}", file=sys.stderr)
        return 3
    return 0 if not interrupted else 3


if __name__ == "__main__":
    sys.exit(main())
