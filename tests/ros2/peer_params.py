#!/usr/bin/env python3
"""Client of a node's standard ROS 2 parameter services (rcl_interfaces), via rclpy.

    peer_params.py --node /follower_1 --list               names (+ values, descriptors)
    peer_params.py --node /follower_1 --get NAME [NAME...]  values
    peer_params.py --node /follower_1 --describe NAME [...] descriptors
    peer_params.py --node /follower_1 --set NAME VALUE_JSON [--type T]

It calls /<node>/list_parameters, get_parameters, describe_parameters and
set_parameters and prints one JSON object on stdout:

  --list:     {"node", "names": [...], "prefixes": [...], "values": {name: V},
               "descriptors": {name: D}}
  --get:      {"node", "values": {name: V}}          (V = null if not set)
  --describe: {"node", "descriptors": {name: D}}
  --set:      {"node", "results": [{"name", "successful", "reason"}], "value": V}

where V = {"type": "double", "value": 1.5} and D = {"type", "description",
"read_only", "dynamic_typing", "additional_constraints", "floating_point_range",
"integer_range"}. VALUE_JSON is JSON: true/false -> bool, 3 -> integer,
3.0 -> double, "s" -> string, [..] -> bool/integer/double/string array (a mix
of ints and floats is a double array); --type bool|integer|double|string|
byte_array|bool_array|integer_array|double_array|string_array forces the type
(e.g. --type double for 3).

Exit status: 0 ok (for --set: every result successful), 1 a set was rejected,
3 a service is unavailable or a call timed out (--timeout), 2 bad arguments.

    . tests/ros2/env.sh
    ROS_DOMAIN_ID=158 python3 tests/ros2/peer_params.py --node /follower_1 --set controller.nu 0.1
"""

import argparse
import json
import math
import sys
import time

TYPE_NAMES = {0: "not_set", 1: "bool", 2: "integer", 3: "double", 4: "string", 5: "byte_array",
              6: "bool_array", 7: "integer_array", 8: "double_array", 9: "string_array"}
FIELD_OF = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value", 5: "byte_array_value",
            6: "bool_array_value", 7: "integer_array_value", 8: "double_array_value", 9: "string_array_value"}
TYPE_IDS = {v: k for k, v in TYPE_NAMES.items()}


def jnum(v):
    v = float(v)
    if math.isfinite(v):
        return v
    return "nan" if math.isnan(v) else ("inf" if v > 0 else "-inf")


def value_to_json(pv):
    t = int(pv.type)
    name = TYPE_NAMES.get(t, f"unknown({t})")
    if t == 0:
        return {"type": name, "value": None}
    raw = getattr(pv, FIELD_OF[t]) if t in FIELD_OF else None
    if t == 3:
        val = jnum(raw)
    elif t == 8:
        val = [jnum(x) for x in raw]
    elif t == 5:
        val = [b if isinstance(b, int) else int.from_bytes(b, "little") for b in raw]
    elif t in (6, 7, 9):
        val = list(raw)
        if t == 6:
            val = [bool(x) for x in val]
        elif t == 7:
            val = [int(x) for x in val]
    else:
        val = raw
    return {"type": name, "value": val}


def json_to_value(text, forced, ParameterValue):
    try:
        v = json.loads(text)
    except json.JSONDecodeError as e:
        raise ValueError(f"VALUE_JSON '{text}' is not JSON ({e}); strings need quotes, e.g. '\"abc\"'")
    if forced:
        t = TYPE_IDS[forced]
    elif isinstance(v, bool):
        t = 1
    elif isinstance(v, int):
        t = 2
    elif isinstance(v, float):
        t = 3
    elif isinstance(v, str):
        t = 4
    elif isinstance(v, list):
        if not v:
            raise ValueError("an empty list has no type: give --type")
        if all(isinstance(x, bool) for x in v):
            t = 6
        elif all(isinstance(x, int) and not isinstance(x, bool) for x in v):
            t = 7
        elif all(isinstance(x, (int, float)) and not isinstance(x, bool) for x in v):
            t = 8
        elif all(isinstance(x, str) for x in v):
            t = 9
        else:
            raise ValueError(f"mixed list {v}: elements must all be bools, numbers or strings")
    elif v is None:
        t = 0
    else:
        raise ValueError(f"cannot make a parameter value of {type(v).__name__} {v!r}")
    pv = ParameterValue(type=t)
    try:
        if t == 1:
            if not isinstance(v, bool):
                raise TypeError
            pv.bool_value = v
        elif t == 2:
            if isinstance(v, bool) or not (isinstance(v, int) or (isinstance(v, float) and v.is_integer())):
                raise TypeError
            pv.integer_value = int(v)
        elif t == 3:
            if isinstance(v, bool) or not isinstance(v, (int, float)):
                raise TypeError
            pv.double_value = float(v)
        elif t == 4:
            if not isinstance(v, str):
                raise TypeError
            pv.string_value = v
        elif t == 5:
            pv.byte_array_value = [bytes([int(x)]) for x in v]
        elif t == 6:
            pv.bool_array_value = [bool(x) for x in v]
        elif t == 7:
            pv.integer_array_value = [int(x) for x in v]
        elif t == 8:
            pv.double_array_value = [float(x) for x in v]
        elif t == 9:
            pv.string_array_value = [str(x) for x in v]
    except (TypeError, ValueError, AssertionError):
        raise ValueError(f"{v!r} is not a valid {TYPE_NAMES[t]}")
    return pv


def descriptor_to_json(d):
    return {"name": d.name, "type": TYPE_NAMES.get(int(d.type), str(d.type)), "description": d.description,
            "additional_constraints": d.additional_constraints, "read_only": bool(d.read_only),
            "dynamic_typing": bool(d.dynamic_typing),
            "floating_point_range": [{"from_value": jnum(r.from_value), "to_value": jnum(r.to_value),
                                      "step": jnum(r.step)} for r in d.floating_point_range],
            "integer_range": [{"from_value": r.from_value, "to_value": r.to_value, "step": r.step}
                              for r in d.integer_range]}


class Unavailable(Exception):
    pass


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--node", required=True, help="fully qualified node name, e.g. /follower_1")
    g = ap.add_mutually_exclusive_group(required=True)
    g.add_argument("--list", action="store_true", help="list names, with values and descriptors")
    g.add_argument("--get", nargs="+", metavar="NAME", help="get these parameters")
    g.add_argument("--describe", nargs="+", metavar="NAME", help="describe these parameters")
    g.add_argument("--set", nargs=2, metavar=("NAME", "VALUE_JSON"), help="set one parameter")
    ap.add_argument("--type", choices=[n for n in TYPE_IDS if n != "not_set"], help="force the type of --set")
    ap.add_argument("--names-only", action="store_true", help="--list: only call list_parameters")
    ap.add_argument("--timeout", type=float, default=10.0,
                    help="seconds for discovering the services and each call (default 10)")
    args = ap.parse_args()
    if args.timeout <= 0:
        ap.error("--timeout must be > 0")
    if args.type and not args.set:
        ap.error("--type only goes with --set")
    target = args.node if args.node.startswith("/") else "/" + args.node
    target = target.rstrip("/")
    if not target or "//" in target:
        ap.error(f"--node: bad node name '{args.node}'")

    try:
        import rclpy
        from rcl_interfaces.msg import Parameter, ParameterValue
        from rcl_interfaces.srv import DescribeParameters, GetParameters, ListParameters, SetParameters
    except ImportError as e:
        print(f"peer_params: cannot import rclpy / rcl_interfaces ({e}); source tests/ros2/env.sh first",
              file=sys.stderr)
        return 2
    set_value = None
    if args.set:
        try:
            set_value = json_to_value(args.set[1], args.type, ParameterValue)
        except ValueError as e:
            ap.error(f"--set: {e}")

    rclpy.init()
    node = rclpy.create_node("rclpy_param_client")
    clients = {}

    def call(srv_type, srv_name, request):
        full = f"{target}/{srv_name}"
        cli = clients.get(full)
        if cli is None:
            cli = clients[full] = node.create_client(srv_type, full)
        t0 = time.monotonic()
        if not cli.wait_for_service(timeout_sec=args.timeout):
            ns, _, base = target.rpartition("/")
            nodes = {(n, s_) for n, s_ in node.get_node_names_and_namespaces()}
            known = (base, ns or "/") in nodes
            seen = []
            if known:
                try:
                    seen = sorted(n for n, _ in node.get_service_names_and_types_by_node(base, ns or "/"))
                except Exception:
                    seen = []
            if not known:
                hint = f"node {target} is not in the graph (nodes: {sorted(set((s_.rstrip('/') + '/' + n) for n, s_ in nodes))})"
            elif seen:
                hint = f"services of {target}: {seen}"
            else:
                hint = f"node {target} is visible but serves no services (parameter services off?)"
            raise Unavailable(f"service {full} not available after {args.timeout} s; {hint}")
        fut = cli.call_async(request)
        rclpy.spin_until_future_complete(node, fut, timeout_sec=max(0.1, args.timeout - (time.monotonic() - t0)))
        if not fut.done():
            cli.remove_pending_request(fut)
            raise Unavailable(f"no reply from {full} within {args.timeout} s")
        if fut.exception() is not None:
            raise Unavailable(f"{full} failed: {fut.exception()}")
        return fut.result()

    def get_values(names):
        resp = call(GetParameters, "get_parameters", GetParameters.Request(names=list(names)))
        vals = list(resp.values)
        if len(vals) == len(names):
            return {n: (None if int(v.type) == 0 else value_to_json(v)) for n, v in zip(names, vals)}
        if len(names) == 1:
            # rclpy answers an empty list when a name is not declared (rclcpp too); ros2-client may differ
            return {names[0]: None}
        out = {}
        for n in names:  # find out which one is undeclared
            out.update(get_values([n]))
        return out

    def describe(names):
        resp = call(DescribeParameters, "describe_parameters", DescribeParameters.Request(names=list(names)))
        return {n: descriptor_to_json(d) for n, d in zip(names, resp.descriptors)}

    out = {"node": target}
    rc = 0
    try:
        if args.list:
            resp = call(ListParameters, "list_parameters", ListParameters.Request(prefixes=[], depth=0))
            names = list(resp.result.names)
            out.update(names=names, prefixes=list(resp.result.prefixes))
            if not args.names_only and names:
                out["values"] = get_values(names)
                out["descriptors"] = describe(names)
        elif args.get:
            out["values"] = get_values(args.get)
        elif args.describe:
            out["descriptors"] = describe(args.describe)
        else:
            name = args.set[0]
            if not args.type and int(set_value.type) in (2, 7):
                # an integer JSON value for a double parameter: send it as a double (rclpy/rclcpp reject
                # a type change unless dynamic_typing)
                try:
                    d = describe([name]).get(name, {})
                except Unavailable:
                    d = {}
                if d.get("type") in ("double", "double_array"):
                    set_value = json_to_value(args.set[1], d["type"], ParameterValue)
            req = SetParameters.Request(parameters=[Parameter(name=name, value=set_value)])
            resp = call(SetParameters, "set_parameters", req)
            out["requested"] = {"name": name, **value_to_json(set_value)}
            out["results"] = [{"name": name, "successful": bool(r.successful), "reason": r.reason}
                              for r in resp.results]
            if len(out["results"]) != 1 or not all(r["successful"] for r in out["results"]):
                rc = 1
            try:
                out["value"] = get_values([name])[name]  # what the node holds now
            except Unavailable as e:
                out["value_error"] = str(e)
    except Unavailable as e:
        out["error"] = str(e)
        print(f"peer_params: {e}", file=sys.stderr)
        rc = 3
    except KeyboardInterrupt:
        out["error"] = "interrupted"
        rc = 3
    print(json.dumps(out), flush=True)
    node.destroy_node()
    if rclpy.ok():
        rclpy.shutdown()
    return rc


if __name__ == "__main__":
    sys.exit(main())
