#!/usr/bin/env python3
"""Match times of one or more tries of tests/ros2/match_times.sh (see there).

    match_times.py [--limit 1.0] TRY_DIR...

Each TRY_DIR holds early.json and late.json (tests/ros2/match_peer.py) and run/ (launch.sh
--out: logs/NAME.log, run/events.log). For every endpoint of ours and each peer it takes
  t_both  = the later of: the peer's READY, and the time our node was ready to create
            endpoints (its "joined the DDS domain" log line, else its start in events.log);
  t_match = our writers and readers: when the peer's graph first listed them (Fast DDS
            processed their SEDP announcement);
            our readers of the peer's writers: our node's RustDDS log line "Matched new
            remote writer" naming a writer of the peer (RUST_LOG must enable
            rustdds::rtps::reader=info);
and prints the distribution of t_match - t_both per peer and direction, and "k/n within
LIMIT s" per peer over all tries (an endpoint that never matched counts as not within).
Exit status 0 when every endpoint matched within the limit, else 1.
"""

import argparse
import datetime as dt
import glob
import json
import os
import re
import statistics
import sys

NODES = ["recorder", "leader", "follower_1", "follower_2", "follower_3", "follower_4", "plant"]


def iso(ts):
    return dt.datetime.strptime(ts.rstrip("Z")[:26], "%Y-%m-%dT%H:%M:%S.%f").replace(
        tzinfo=dt.timezone.utc).timestamp()


def node_times(run):
    """node -> wall time it was ready to create endpoints."""
    day = None
    starts = {}
    for line in open(os.path.join(run, "run", "events.log")):
        m = re.match(r"(\d\d):(\d\d):(\d\d\.\d+) step=\S+ start (\S+) pid=", line)
        if m and m.group(4) not in starts:
            starts[m.group(4)] = (int(m.group(1)), int(m.group(2)), float(m.group(3)))
    out = {}
    for n in NODES:
        log = os.path.join(run, "logs", f"{n}.log")
        t = None
        if os.path.exists(log):
            for line in open(log, errors="replace"):
                if "joined the DDS domain" in line:
                    t = iso(line.split()[0])
                    day = day or dt.datetime.fromtimestamp(t, dt.timezone.utc).date()
                    break
        if t is None and n in starts:
            h, mi, s = starts[n]
            d = day or dt.datetime.fromtimestamp(os.path.getmtime(log), dt.timezone.utc).date()
            t = dt.datetime(d.year, d.month, d.day, h, mi, int(s), int((s % 1) * 1e6), dt.timezone.utc).timestamp()
        out[n] = t
    return out


GUID_RE = re.compile(r"Matched new remote writer on topic=\"rt(\S+?)\" writer=(.*)$")


def prefix_of_debug(s):
    """The GUID prefix (hex) in a RustDDS GUID Debug string."""
    m = re.search(r"prefix: GuidPrefix\(([0-9a-fA-F]{24})\)", s) or re.search(r"([0-9a-f]{24})", s.replace(" ", ""))
    return m.group(1).lower() if m else None


def one_try(d):
    peers = {k: json.load(open(os.path.join(d, f"{k}.json"))) for k in ("early", "late")
             if os.path.exists(os.path.join(d, f"{k}.json"))}
    t_ready = node_times(os.path.join(d, "run"))
    # which participant prefix is which node: the writer of a topic only that node publishes
    owner_topic = {"leader": "/leader/state", "plant": "/follower_1/measurement"}
    for j in range(1, 5):
        owner_topic[f"follower_{j}"] = f"/follower_{j}/state"
    prefix_node = {}
    ours = {}  # (topic, kind, gid) of our endpoints, from any peer's graph
    for p in peers.values():
        for e in p["endpoints"]:
            if e["gid"].startswith("0112"):  # RustDDS vendor id 01.12
                ours[(e["topic"], e["kind"], e["gid"])] = True
                for n, t in owner_topic.items():
                    if e["topic"] == t and e["kind"] == "writer":
                        prefix_node[e["gid"][:24]] = n
    for (t, k, g) in ours:
        prefix_node.setdefault(g[:24], "recorder")  # the only node without a writer of its own topics
    res = {}
    for name, p in peers.items():
        seen = {(e["topic"], e["kind"], e["gid"]): e["first_seen_wall"] for e in p["endpoints"]}
        rows = []
        for key in sorted(ours):
            node = prefix_node.get(key[2][:24], "?")
            t_both = max(p["ready_wall"], t_ready.get(node) or p["ready_wall"])
            t = seen.get(key)
            rows.append(("ours->peer " + key[1], f"{node}:{key[0]}", None if t is None else max(0.0, t - t_both)))
        # our readers of the peer's writers
        logs = {n: os.path.join(d, "run", "logs", f"{n}.log") for n in NODES}
        own = p.get("own_prefix")
        for (t, k, g) in sorted(ours):
            if k != "reader":
                continue
            node = prefix_node.get(g[:24], "?")
            t_both = max(p["ready_wall"], t_ready.get(node) or p["ready_wall"])
            got = None
            if own and os.path.exists(logs.get(node, "")):
                for line in open(logs[node], errors="replace"):
                    m = GUID_RE.search(line)
                    if m and m.group(1) == t and prefix_of_debug(m.group(2)) == own:
                        got = iso(line.split()[0])
                        break
            rows.append(("peer->ours", f"{node}:{t}", None if got is None else max(0.0, got - t_both)))
        res[name] = rows
    return res


def pct(xs, q):
    xs = sorted(xs)
    return xs[min(len(xs) - 1, max(0, int(round(q * (len(xs) - 1)))))]


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--limit", type=float, default=1.0)
    ap.add_argument("tries", nargs="+")
    a = ap.parse_args()
    per = {}  # (peer, direction) -> [times or None]
    worst = {}  # (peer, try) -> max time or None
    missing = []
    for d in a.tries:
        for peer, rows in one_try(d).items():
            w = 0.0
            for direction, what, t in rows:
                per.setdefault((peer, direction), []).append(t)
                if t is None:
                    missing.append(f"{os.path.basename(d)} {peer}: {direction} {what} never matched")
                    w = None
                elif w is not None:
                    w = max(w, t)
            worst[(peer, d)] = w
    ok_all = True
    print(f"{'peer':6} {'direction':18} {'n':>5} {'min':>7} {'median':>7} {'p90':>7} {'max':>7}  never")
    for (peer, direction), ts in sorted(per.items()):
        got = [t for t in ts if t is not None]
        never = len(ts) - len(got)
        if got:
            print(f"{peer:6} {direction:18} {len(ts):5d} {min(got):7.3f} {statistics.median(got):7.3f} "
                  f"{pct(got, 0.9):7.3f} {max(got):7.3f}  {never}")
        else:
            print(f"{peer:6} {direction:18} {len(ts):5d} {'-':>7} {'-':>7} {'-':>7} {'-':>7}  {never}")
    for peer in ("early", "late"):
        tries = [w for (p, _), w in worst.items() if p == peer]
        if not tries:
            continue
        k = sum(1 for w in tries if w is not None and w <= a.limit)
        ok_all &= k == len(tries)
        print(f"{peer} peer (started {'before' if peer == 'early' else 'during'} the run): "
              f"{k}/{len(tries)} tries with every endpoint matched within {a.limit:g} s")
    for m in missing[:30]:
        print("  " + m)
    if len(missing) > 30:
        print(f"  ... and {len(missing) - 30} more")
    return 0 if ok_all else 1


if __name__ == "__main__":
    sys.exit(main())
