#!/usr/bin/env python3
"""Checks a run's MCAP bag against the recorder's trajectories.csv, with an independent reader.

usage: mcap_check.py RUN.mcap TRAJECTORIES.csv

The bag is read with the PyPI packages `mcap` and `mcap-ros2-support` (CDR decoded through the
bag's own `ros2msg` schemas; no rclpy, no env.sh needed). The CSV is the recorder's: header
`t,y0,` then per follower j `x{j}_1..n, z{j}_1..n, alpha{j}_1..n-1, zeta{j}_1..n-1,
chi_hat{j}_1..n, u{j}`, row k = step k, an empty cell = a sample that never arrived.

Checks, each counted once:
  * the bag's header has profile "ros2", and the bag has a summary section (it was finished);
  * per topic /leader/state, /follower_{j}/measurement (mas_msgs/msg/AgentState) and
    /follower_{j}/controller_state (mas_msgs/msg/ControllerState): the channel exists with that
    schema ("ros2msg") and message encoding "cdr"; its message count equals the number of steps
    whose sample is in the CSV (no duplicates, none extra); the summary's count for the channel
    equals the messages found;
  * per message: step within the run and its sample in the CSV, agent id (0 = leader, j),
    stamp = the CSV's t converted as mas_msgs::Time::from_secs_f64 does, log time = publish
    time = stamp in ns, and the values equal the CSV exactly (bit for bit; CSV cells are
    shortest round-trip decimals): y0 = x[0] for the leader, x for a measurement, z, alpha,
    zeta, chi_hat, u for a controller state, with the CSV's lengths.
Other topics in the bag (/clock, /follower_{j}/control, ...) are listed and not checked.

Prints "ok ..." or "MISMATCH ..." lines, then "N passed, M failed"; exits 1 if anything failed,
2 on a usage error or a malformed CSV.
"""

import csv
import math
import re
import struct
import sys
from collections import defaultdict

from mcap.reader import NonSeekingReader, make_reader
from mcap_ros2.decoder import DecoderFactory

AGENT_STATE = "mas_msgs/msg/AgentState"
CONTROLLER_STATE = "mas_msgs/msg/ControllerState"
LEADER = "/leader/state"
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
            t = float(r[0])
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

        exp = {LEADER: None if vals[1] is None else {"y0": vals[1]}}
        for j in range(1, nf + 1):
            b = 2 + (j - 1) * fw
            x = group(b, b + n, f"x{j}")
            exp[f"/follower_{j}/measurement"] = None if x is None else {"x": x}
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
        rows.append((t, exp))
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


def read_bag(path, tally):
    """-> (header, summary or None, [(channel, schema, message, decoded or exception)])."""
    out = []
    factory = DecoderFactory()
    decoders = {}

    def decode(schema, channel, message):
        key = channel.id
        if key not in decoders:
            try:
                decoders[key] = factory.decoder_for(channel.message_encoding, schema)
            except Exception as e:  # schema that does not parse
                decoders[key] = e
        d = decoders[key]
        if d is None:
            return ValueError(f"no ros2 decoder for encoding {channel.message_encoding!r}")
        if isinstance(d, Exception):
            return d
        try:
            return d(message.data)
        except Exception as e:
            return e

    with open(path, "rb") as f:
        reader = make_reader(f)
        header = reader.get_header()
        try:
            summary = reader.get_summary()
        except Exception as e:
            summary = None
            why = type(e).__name__
            tally.fail(f"{path}: no readable summary section ({why}: the bag was not finished?)")
        if summary is not None:
            nc, ns = len(summary.channels), len(summary.schemas)
            tally.ok(f"{path}: summary section ({nc} channels, {ns} schemas)")
            it = reader.iter_messages(log_time_order=False)
        else:
            f.seek(0)
            it = NonSeekingReader(f, record_size_limit=None).iter_messages(log_time_order=False)
        try:
            for schema, channel, message in it:
                out.append((channel, schema, message, decode(schema, channel, message)))
        except Exception as e:
            tally.fail(f"{path}: reading stopped after {len(out)} messages: {type(e).__name__} {e}")
    return header, summary, out


def channel_key(channel, schema):
    """What a channel is, comparable across the summary and the data section."""
    if schema is None:
        return (channel.id, channel.message_encoding, None, None)
    return (channel.id, channel.message_encoding, schema.name, schema.encoding)


def check_message(topic, k, msg, message, t, exp, j):
    """-> list of differences (empty: equal)."""
    d = []

    def field(name):
        try:
            return getattr(msg, name)
        except AttributeError:
            d.append(f"no field {name}")
            return None

    agent = field("agent")
    if agent != j:
        d.append(f"agent {agent}, expected {j}")
    stamp = field("stamp")
    want = stamp_of(t)
    if stamp is not None:
        got = (stamp.sec, stamp.nanosec)
        if got != want:
            d.append(f"stamp {got[0]}.{got[1]:09d}, expected {want[0]}.{want[1]:09d} (t={t!r})")
    ns = want[0] * 1_000_000_000 + want[1]
    if message.log_time != ns or message.publish_time != ns:
        d.append(f"log/publish time {message.log_time}/{message.publish_time} ns, expected {ns}")

    def seq(name, want_vals, prefix_only=False):
        got = field(name)
        if got is None:
            return
        got = list(got)
        if prefix_only:
            if not got:
                d.append(f"{name} is empty")
                return
            got = got[: len(want_vals)]
        elif len(got) != len(want_vals):
            d.append(f"{name} has {len(got)} elements, the CSV {len(want_vals)}")
            return
        for i, (a, b) in enumerate(zip(got, want_vals)):
            if not same(a, b):
                d.append(f"{name}[{i}] bag={a!r} csv={b!r}")

    if topic == LEADER:
        seq("x", [exp["y0"]], prefix_only=True)
    elif topic.endswith("/measurement"):
        seq("x", exp["x"])
    else:
        for name in ("z", "alpha", "zeta", "chi_hat"):
            seq(name, exp[name])
        u = field("u")
        if u is not None and not same(u, exp["u"]):
            d.append(f"u bag={u!r} csv={exp['u']!r}")
    return d


def main(argv):
    if len(argv) != 3:
        print(__doc__.split("\n\n")[1], file=sys.stderr)
        return 2
    bag_path, csv_path = argv[1], argv[2]
    try:
        nf, n, rows = load_csv(csv_path)
    except (OSError, Malformed) as e:
        print(f"error: {e}", file=sys.stderr)
        return 2
    tally = Tally()
    try:
        header, summary, msgs = read_bag(bag_path, tally)
    except Exception as e:
        tally.fail(f"{bag_path}: cannot read: {type(e).__name__} {e}")
        print(f"{tally.passed} passed, {tally.failed} failed")
        return 1
    if header.profile == "ros2":
        tally.ok(f"{bag_path}: profile ros2, library {header.library!r}")
    else:
        tally.fail(f"{bag_path}: profile {header.profile!r}, expected 'ros2'")

    topics = [LEADER]
    agent_of = {LEADER: 0}
    type_of = {LEADER: AGENT_STATE}
    for j in range(1, nf + 1):
        for suffix, ty in (("measurement", AGENT_STATE), ("controller_state", CONTROLLER_STATE)):
            tp = f"/follower_{j}/{suffix}"
            topics.append(tp)
            agent_of[tp] = j
            type_of[tp] = ty
    print(f"{csv_path}: {len(rows)} steps, {nf} followers, n = {n}")

    by_topic = defaultdict(list)
    channels = {}
    for channel, schema, message, decoded in msgs:
        by_topic[channel.topic].append((message, decoded))
        channels.setdefault(channel.topic, set()).add(channel_key(channel, schema))
    if summary is not None:
        for c in summary.channels.values():
            channels.setdefault(c.topic, set()).add(channel_key(c, summary.schemas.get(c.schema_id)))
    others = sorted(set(channels) - set(topics))
    if others:
        print(f"not checked: {', '.join(f'{tp} ({len(by_topic[tp])})' for tp in others)}")

    for tp in topics:
        want_type = type_of[tp]
        chans = channels.get(tp, set())
        if len(chans) != 1:
            tally.fail(f"{tp}: {len(chans)} channels in the bag, expected 1")
        else:
            got = next(iter(chans))[1:]
            if got == ("cdr", want_type, "ros2msg"):
                tally.ok()
            else:
                want = ("cdr", want_type, "ros2msg")
                tally.fail(f"{tp}: message encoding, schema, schema encoding {got}, expected {want}")

        expected_steps = [k for k, (_, exp) in enumerate(rows) if exp[tp] is not None]
        seen = {}
        shown = 0
        msg_ok = 0
        msg_failed = 0

        def bad(line):
            nonlocal shown, msg_failed
            msg_failed += 1
            tally.fail(f"{tp} {line}", shown < SHOW)
            shown += 1

        for message, decoded in by_topic.get(tp, []):
            if isinstance(decoded, Exception):
                why = f"{type(decoded).__name__} {decoded}"
                bad(f"(sequence {message.sequence}): undecodable: {why}")
                continue
            k = getattr(decoded, "step", None)
            if not isinstance(k, int) or k < 0 or k >= len(rows):
                bad(f"step {k}: outside the run (0..{len(rows) - 1})")
                continue
            if k in seen:
                bad(f"step {k}: duplicate")
                continue
            seen[k] = True
            t, exp = rows[k]
            if exp[tp] is None:
                bad(f"step {k}: in the bag but missing in the CSV")
                continue
            diffs = check_message(tp, k, decoded, message, t, exp[tp], agent_of[tp])
            if diffs:
                bad(f"step {k}: " + "; ".join(diffs))
            else:
                msg_ok += 1
                tally.ok()
        if shown > SHOW:
            print(f"MISMATCH {tp}: ... {shown - SHOW} more")

        count = len(by_topic.get(tp, []))
        if count == len(expected_steps):
            tally.ok()
        else:
            absent = [k for k in expected_steps if k not in seen]
            more = ""
            if absent:
                etc = " ..." if len(absent) > 8 else ""
                more = f", in the CSV but not in the bag: steps {absent[:8]}{etc}"
            tally.fail(f"{tp}: {count} messages, the CSV has {len(expected_steps)} samples{more}")

        if summary is not None and summary.statistics is not None and len(chans) == 1:
            cid = next(iter(chans))[0]
            counted = summary.statistics.channel_message_counts.get(cid, 0)
            if counted == count:
                tally.ok()
            else:
                tally.fail(f"{tp}: summary counts {counted} messages, the bag has {count}")
        print(f"{tp}: {count} messages, {len(expected_steps)} samples in the CSV, {msg_ok} equal")

    print(f"{tally.passed} passed, {tally.failed} failed")
    return 1 if tally.failed else 0


if __name__ == "__main__":
    sys.exit(main(sys.argv))
