#!/usr/bin/env python3
"""Checks a run's bag (its run directory: metadata.yaml + run.mcap) against the recorder's
trajectories.csv, with two independent readers, as ROS users' tools read it.

usage: bag_check.py [--partial] RUN_DIR [TRAJECTORIES.csv]

With --partial (a run whose recorder was restarted: what it had not flushed when it was killed
is in one file only), a topic may have fewer messages than the CSV has samples, and messages of
steps the CSV lacks; every message of a step the CSV has must equal it.

Readers: `mcap` + `mcap-ros2-support` (the MCAP file, CDR decoded through the bag's own
`ros2msg` schemas) and `rosbags` (the rosbag2 directory: metadata.yaml, then the MCAP file).
No rclpy. The CSV is the recorder's: header `t,y0,` then per follower j `x{j}_1..n, z{j}_1..n,
alpha{j}_1..n-1, zeta{j}_1..n-1, chi_hat{j}_1..n, u{j}`, row k = step k, an empty cell = a
sample that never arrived.

Checks, for each reader, each counted once:
  * mcap: the header's profile is "ros2" and the file has a summary (it was finished), whose
    per-channel counts equal the messages found;
  * every topic of a run with N followers is in the bag, on one channel, with its type,
    "ros2msg" schema, "cdr" encoding, an `offered_qos_profiles` list (history, depth,
    reliability, durability, ...) and a type hash equal to the one rosidl generated for the type
    (share/<pkg>/msg/<Type>.json of the ROS 2 install);
  * per topic with a step (/leader/state, /follower_j/{state,measurement,control,
    controller_state}): as many messages as the CSV has samples of it, no duplicates, and each
    equal to the CSV bit for bit: agent id, stamp = the CSV's t as mas_msgs::Time::from_secs_f64
    converts it, log time (and for mcap, publish time) = the stamp, and the values: y0 = x[0] of
    the leader, x of a measurement or a follower's state, u of a control, z, alpha, zeta,
    chi_hat, u of a controller state;
  * /clock: at least one message, never going back (the plant repeats the end of the run), each the stamp of a step of the run or
    past its last; /parameter_events: every event decodes and names a node.
Prints "ok ..." or "MISMATCH ..." lines and per reader and topic "[reader] TOPIC: M messages,
S samples in the CSV, E equal", then "N passed, M failed"; exits 1 if anything failed, 2 on a
usage error or a malformed CSV.
"""

import csv
import glob
import json
import math
import os
import re
import struct
import sys
from collections import defaultdict

import yaml
from mcap.reader import make_reader
from mcap_ros2.decoder import DecoderFactory

AGENT_STATE = "mas_msgs/msg/AgentState"
CONTROL = "mas_msgs/msg/Control"
CONTROLLER_STATE = "mas_msgs/msg/ControllerState"
CLOCK = "rosgraph_msgs/msg/Clock"
PARAMETER_EVENT = "rcl_interfaces/msg/ParameterEvent"
LEADER = "/leader/state"
QOS_KEYS = {"history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
            "liveliness_lease_duration", "avoid_ros_namespace_conventions"}
# detail lines shown per topic before "... more"
SHOW = 10
I32_MAX = 2**31 - 1


class Malformed(Exception):
    pass


def columns(nf, n):
    """The recorder's header for nf followers of dimension n (agents::sim::columns)."""
    c = ["t", "y0"]
    for j in range(1, nf + 1):
        for name, count in (("x", n), ("z", n), ("alpha", n - 1), ("zeta", n - 1), ("chi_hat", n)):
            c += [f"{name}{j}_{i}" for i in range(1, count + 1)]
        c.append(f"u{j}")
    return c


def stamp_of(t):
    """(sec, nanosec) as mas_msgs::Time::from_secs_f64_clamped(t) gives it."""
    if math.isnan(t) or t < 0:
        return (0, 0)
    if math.isinf(t):
        return (I32_MAX, 999_999_999)
    whole = math.floor(t)
    frac = (t - whole) * 1e9  # same IEEE operations as the Rust code
    ns = math.floor(frac)
    if frac - ns >= 0.5:  # f64::round: half away from zero
        ns += 1
    if ns >= 1_000_000_000:
        whole += 1
        ns -= 1_000_000_000
    if whole > I32_MAX:
        return (I32_MAX, 999_999_999)
    return (int(whole), int(ns))


def same(a, b):
    """Bit-exact float equality (NaN equals NaN)."""
    a, b = float(a), float(b)
    if math.isnan(a) and math.isnan(b):
        return True
    return struct.pack("<d", a) == struct.pack("<d", b)


def load_csv(path):
    """-> (nf, n, rows); rows[k] = (t, {topic: expected fields or None})."""
    with open(path, newline="") as f:
        lines = [r for r in csv.reader(f) if r]
    if not lines:
        raise Malformed(f"{path}: empty")
    header = lines[0]
    n = sum(1 for c in header if re.fullmatch(r"x1_\d+", c))
    nf = len({m.group(1) for c in header if (m := re.fullmatch(r"u(\d+)", c))})
    if n < 1 or header != columns(nf, n):
        raise Malformed(f"{path}: header is not the recorder's: {','.join(header)[:200]}")
    fw = 5 * n - 1
    rows = []
    for k, r in enumerate(lines[1:]):
        where = f"{path}: row {k + 2}"
        if len(r) != len(header):
            raise Malformed(f"{where}: {len(r)} cells, the header has {len(header)}")
        try:
            vals = [None if c == "" else float(c) for c in r]
        except ValueError as e:
            raise Malformed(f"{where}: {e}") from None
        if vals[0] is None:
            raise Malformed(f"{where}: empty t")

        def group(lo, hi, what):
            g = vals[lo:hi]
            if all(v is None for v in g):
                return None
            if any(v is None for v in g):
                raise Malformed(f"{where}: {what} is partly empty")
            return g

        exp = {LEADER: None if vals[1] is None else {"x0": vals[1]}}
        for j in range(1, nf + 1):
            b = 2 + (j - 1) * fw
            x = group(b, b + n, f"x{j}")
            exp[f"/follower_{j}/measurement"] = None if x is None else {"x": x}
            exp[f"/follower_{j}/state"] = None if x is None else {"x": x}
            g = group(b + n, b + fw, f"controller state of follower {j}")
            exp[f"/follower_{j}/controller_state"] = (
                None
                if g is None
                else {
                    "z": g[:n],
                    "alpha": g[n : 2 * n - 1],
                    "zeta": g[2 * n - 1 : 3 * n - 2],
                    "chi_hat": g[3 * n - 2 : 4 * n - 2],
                    "u": g[4 * n - 2],
                }
            )
            exp[f"/follower_{j}/control"] = None if g is None else {"u": g[4 * n - 2]}
        rows.append((vals[0], exp))
    return nf, n, rows


class Tally:
    def __init__(self):
        self.passed = 0
        self.failed = 0

    def ok(self, line=None):
        self.passed += 1
        if line:
            print(f"ok {line}")

    def fail(self, line, shown=True):
        self.failed += 1
        if shown:
            print(f"MISMATCH {line}")


class Channel:
    """One topic of a bag as a reader sees it."""

    def __init__(self, topic, msgtype, encoding, schema_encoding, qos, type_hash):
        self.topic, self.msgtype, self.encoding = topic, msgtype, encoding
        self.schema_encoding, self.qos, self.type_hash = schema_encoding, qos, type_hash
        self.messages = []  # (log_time, publish_time or None, decoded or exception)


def read_mcap(path, tally):
    """-> {topic: [Channel]} read with mcap + mcap-ros2-support."""
    factory = DecoderFactory()
    decoders = {}
    chans = {}
    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        if header.profile == "ros2":
            tally.ok(f"[mcap] {path}: profile ros2, library {header.library!r}")
        else:
            tally.fail(f"[mcap] {path}: profile {header.profile!r}, expected 'ros2'")
        try:
            summary = reader.get_summary()
        except Exception as e:
            tally.fail(f"[mcap] {path}: no readable summary ({type(e).__name__}: not finished?)")
            return {}
        for cid, c in summary.channels.items():
            sc = summary.schemas.get(c.schema_id)
            chans[cid] = Channel(
                c.topic, sc.name if sc else None, c.message_encoding, sc.encoding if sc else None,
                c.metadata.get("offered_qos_profiles"), c.metadata.get("topic_type_hash"))
        try:
            for schema, channel, message in reader.iter_messages(log_time_order=False):
                if channel.id not in decoders:
                    try:
                        decoders[channel.id] = factory.decoder_for(channel.message_encoding, schema)
                    except Exception as e:
                        decoders[channel.id] = e
                d = decoders[channel.id]
                try:
                    m = d if isinstance(d, Exception) else d(message.data)
                except Exception as e:
                    m = e
                chans[channel.id].messages.append((message.log_time, message.publish_time, m))
        except Exception as e:
            tally.fail(f"[mcap] {path}: reading stopped: {type(e).__name__} {e}")
        counts = summary.statistics.channel_message_counts if summary.statistics else {}
        for cid, c in chans.items():
            if counts.get(cid, 0) == len(c.messages):
                tally.ok()
            else:
                tally.fail(f"[mcap] {c.topic}: summary counts {counts.get(cid, 0)}, found {len(c.messages)}")
    out = defaultdict(list)
    for c in chans.values():
        out[c.topic].append(c)
    return out


def read_rosbags(path, tally):
    """-> {topic: [Channel]} read with rosbags (the rosbag2 directory)."""
    from rosbags.rosbag2 import Reader
    from rosbags.typesys import Stores, get_types_from_msg, get_typestore

    out = defaultdict(list)
    with Reader(path) as r:
        store = get_typestore(Stores.EMPTY)
        types = {}
        for c in r.connections:
            types.update(get_types_from_msg(c.msgdef.data, c.msgtype))
        store.register(types)
        by_id = {}
        for c in r.connections:
            qos = [q._asdict() for q in c.ext.offered_qos_profiles]
            ch = Channel(c.topic, c.msgtype, c.ext.serialization_format, c.msgdef.format.name.lower()
                         if hasattr(c.msgdef.format, "name") else str(c.msgdef.format), qos, c.digest)
            ch.count = c.msgcount
            by_id[c.id] = ch
            out[c.topic].append(ch)
        for c, t, raw in r.messages():
            try:
                m = store.deserialize_cdr(raw, c.msgtype)
            except Exception as e:
                m = e
            by_id[c.id].messages.append((t, None, m))
    for chans in out.values():
        for ch in chans:
            if ch.count == len(ch.messages):
                tally.ok()
            else:
                tally.fail(f"[rosbags] {ch.topic}: metadata.yaml counts {ch.count}, found {len(ch.messages)}")
    return out


def rosidl_hash(msgtype):
    """The type hash rosidl generated (share/<pkg>/msg/<Type>.json on AMENT_PREFIX_PATH)."""
    pkg, _, name = msgtype.split("/")
    for prefix in os.environ.get("AMENT_PREFIX_PATH", sys.prefix).split(os.pathsep) + [sys.prefix]:
        for f in glob.glob(os.path.join(prefix, "share", pkg, "msg", f"{name}.json")):
            with open(f) as fh:
                return json.load(fh)["type_hashes"][0]["hash_string"]
    return None


def qos_list(qos):
    """The offered profiles as a list of dicts (mcap: a YAML string; rosbags: parsed)."""
    if isinstance(qos, str):
        try:
            qos = yaml.safe_load(qos)
        except yaml.YAMLError as e:
            return f"not YAML: {e}"
    return qos


def check_channel(reader, tp, chans, want_type, tally):
    if len(chans) != 1:
        tally.fail(f"[{reader}] {tp}: {len(chans)} channels in the bag, expected 1")
        return None
    c = chans[0]
    got = (c.msgtype, c.encoding, c.schema_encoding)
    if got == (want_type, "cdr", "ros2msg") or (reader == "rosbags" and got[:2] == (want_type, "cdr")):
        tally.ok()
    else:
        tally.fail(f"[{reader}] {tp}: type, encoding, schema encoding {got}, expected {want_type}, cdr, ros2msg")
    q = qos_list(c.qos)
    if isinstance(q, list) and q and all(isinstance(p, dict) and QOS_KEYS <= set(p) for p in q):
        tally.ok()
    else:
        tally.fail(f"[{reader}] {tp}: offered_qos_profiles {q!r:.200}, expected a list of profiles")
    want = rosidl_hash(want_type)
    if want is not None and c.type_hash == want:
        tally.ok()
    else:
        tally.fail(f"[{reader}] {tp}: type hash {c.type_hash}, rosidl's {want}")
    return c


def differences(tp, msg, log_time, publish_time, t, exp, j):
    """-> list of differences between a decoded message and the CSV's step (empty: equal)."""
    d = []

    def field(name):
        v = getattr(msg, name, None)
        if v is None:
            d.append(f"no field {name}")
        return v

    if field("agent") != j:
        d.append(f"agent {getattr(msg, 'agent', None)}, expected {j}")
    want = stamp_of(t)
    stamp = field("stamp")
    if stamp is not None and (stamp.sec, stamp.nanosec) != want:
        d.append(f"stamp {stamp.sec}.{stamp.nanosec:09d}, expected {want[0]}.{want[1]:09d} (t={t!r})")
    ns = want[0] * 1_000_000_000 + want[1]
    if log_time != ns or publish_time not in (None, ns):
        d.append(f"log/publish time {log_time}/{publish_time} ns, expected {ns}")
    for name, want_vals in exp.items():
        if name == "x0":
            got = field("x")
            got = None if got is None else list(got)[:1]
            want_vals = [want_vals]
        elif name == "u":
            got, want_vals = field("u"), None
            if got is not None and not same(got, exp["u"]):
                d.append(f"u bag={got!r} csv={exp['u']!r}")
            continue
        else:
            got = field(name)
            got = None if got is None else list(got)
        if got is None:
            continue
        if len(got) != len(want_vals):
            d.append(f"{name} has {len(got)} elements, the CSV {len(want_vals)}")
            continue
        for i, (a, b) in enumerate(zip(got, want_vals)):
            if not same(a, b):
                d.append(f"{name}[{i}] bag={a!r} csv={b!r}")
    return d


def check_steps(reader, tp, c, rows, j, tally, partial):
    expected = [k for k, (_, exp) in enumerate(rows) if exp[tp] is not None]
    seen, shown, equal, unchecked = set(), 0, 0, 0

    def bad(line):
        nonlocal shown
        tally.fail(f"[{reader}] {tp} {line}", shown < SHOW)
        shown += 1

    for log_time, publish_time, m in c.messages:
        if isinstance(m, Exception):
            bad(f"undecodable: {type(m).__name__} {m}")
            continue
        k = getattr(m, "step", None)
        if not isinstance(k, int) or k < 0 or k >= len(rows):
            bad(f"step {k}: outside the run (0..{len(rows) - 1})")
            continue
        if k in seen:
            bad(f"step {k}: duplicate")
            continue
        seen.add(k)
        t, exp = rows[k]
        if exp[tp] is None:
            if partial:
                unchecked += 1
            else:
                bad(f"step {k}: in the bag but missing in the CSV")
            continue
        diffs = differences(tp, m, log_time, publish_time, t, exp[tp], j)
        if diffs:
            bad(f"step {k}: " + "; ".join(diffs))
        else:
            equal += 1
            tally.ok()
    if shown > SHOW:
        print(f"MISMATCH [{reader}] {tp}: ... {shown - SHOW} more")
    if len(c.messages) == len(expected) or (partial and len(c.messages) == equal + unchecked and equal > 0):
        tally.ok()
    else:
        absent = [k for k in expected if k not in seen][:8]
        tally.fail(f"[{reader}] {tp}: {len(c.messages)} messages, the CSV has {len(expected)} samples"
                   + (f", not in the bag: steps {absent} ..." if absent else ""))
    more = f", {unchecked} of steps the CSV does not have" if unchecked else ""
    print(f"[{reader}] {tp}: {len(c.messages)} messages, {len(expected)} samples in the CSV, {equal} equal{more}")


def check_clock(reader, c, rows, tally):
    stamps = {stamp_of(t) for t, _ in rows}
    last = max(stamps)
    prev, bad = None, []
    for _, _, m in c.messages:
        if isinstance(m, Exception):
            bad.append(f"undecodable: {m}")
            continue
        s = (m.clock.sec, m.clock.nanosec)
        if prev is not None and s < prev:
            bad.append(f"{s} after {prev}: went back")
        if s not in stamps and s <= last:
            bad.append(f"{s} is no step's time")
        prev = s
    if c.messages and not bad:
        tally.ok()
    else:
        tally.fail(f"[{reader}] /clock: {len(c.messages)} messages; {len(bad)} bad: {bad[:4]}")
    print(f"[{reader}] /clock: {len(c.messages)} messages, {len(c.messages) - len(bad)} at a step's time")


def parameter_value(v):
    """rcl_interfaces/ParameterValue as text: a string as it is, a number, a list."""
    field = {1: "bool_value", 2: "integer_value", 3: "double_value", 4: "string_value",
             5: "byte_array_value", 6: "bool_array_value", 7: "integer_array_value",
             8: "double_array_value", 9: "string_array_value"}.get(v.type)
    if field is None:
        return "(not set)"
    x = getattr(v, field)
    return str(x) if v.type <= 4 else str([y.item() if hasattr(y, "item") else y for y in x])


def check_parameter_events(reader, c, tally):
    nodes, changed = set(), []
    for _, _, m in c.messages:
        if isinstance(m, Exception) or not str(getattr(m, "node", "")).startswith("/"):
            tally.fail(f"[{reader}] /parameter_events: {m!r:.200}")
            return
        nodes.add(m.node)
        changed += [f"{m.node} {p.name}={parameter_value(p.value)}" for p in m.changed_parameters
                    if p.name != "use_sim_time"]
    tally.ok()
    print(f"[{reader}] /parameter_events: {len(c.messages)} messages, from {', '.join(sorted(nodes))}")
    print(f"[{reader}] /parameter_events changed: {'; '.join(changed) if changed else '(nothing)'}")


def check(reader, bag, nf, rows, tally, partial):
    types = {LEADER: (AGENT_STATE, 0), "/clock": (CLOCK, None), "/parameter_events": (PARAMETER_EVENT, None)}
    for j in range(1, nf + 1):
        for leaf, ty in (("state", AGENT_STATE), ("measurement", AGENT_STATE), ("control", CONTROL),
                         ("controller_state", CONTROLLER_STATE)):
            types[f"/follower_{j}/{leaf}"] = (ty, j)
    extra = sorted(set(bag) - set(types))
    if extra:
        tally.fail(f"[{reader}] topics that are not the run's: {extra}")
    for tp, (ty, j) in sorted(types.items()):
        c = check_channel(reader, tp, bag.get(tp, []), ty, tally)
        if c is None:
            continue
        if tp == "/clock":
            check_clock(reader, c, rows, tally)
        elif tp == "/parameter_events":
            check_parameter_events(reader, c, tally)
        else:
            check_steps(reader, tp, c, rows, j, tally, partial)


def main(argv):
    partial = "--partial" in argv
    argv = [a for a in argv if a != "--partial"]
    if len(argv) not in (2, 3):
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    run = argv[1]
    csv_path = argv[2] if len(argv) == 3 else os.path.join(run, "trajectories.csv")
    try:
        nf, n, rows = load_csv(csv_path)
    except (OSError, Malformed) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    print(f"{csv_path}: {len(rows)} steps, {nf} followers, n = {n}")
    tally = Tally()
    for reader, read, where in (("mcap", read_mcap, os.path.join(run, "run.mcap")), ("rosbags", read_rosbags, run)):
        try:
            bag = read(where, tally)
        except Exception as e:
            tally.fail(f"[{reader}] {where}: cannot read: {type(e).__name__} {e}")
            continue
        check(reader, bag, nf, rows, tally, partial)
    print(f"{tally.passed} passed, {tally.failed} failed")
    return 1 if tally.failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
