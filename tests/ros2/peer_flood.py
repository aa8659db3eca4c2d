#!/usr/bin/env python3
"""Hostile rclpy publisher: floods every topic of a run with messages our nodes must reject.

usage: peer_flood.py --followers N --order n --last-step K [--idle 3] [--max-s 120] --out FILE.json

It listens to the run (every /follower_j/measurement, /follower_j/state, /leader/state,
/follower_j/control, /follower_j/controller_state) to learn the current step, and once it has
seen genuine traffic it publishes, on every one of those topics and on /clock, in a loop:

  nan, +inf, 1e300          a value that is not finite or beyond every bound
  short, long               a vector of the wrong length
  wrong_agent, unknown_agent  agent id of another follower, and 99
  stale                     a genuine message of 50 or more steps ago, replayed
  stale_forged              step 0 with made-up values (once the run is past step 1000)
  repeated                  the newest genuine message of the topic, replayed
  beyond_last               step K+1 and 2^63 (after the run's last step)
  bad_stamp                 stamp.nanosec >= 10^9 (with a genuine step number)
  clock_*                   /clock beyond the run, backwards, and jumping 1 s ahead

Its publishers are on nodes named after each topic's owner (plant, leader, follower_j), so our
writer checks (they take a topic only from its owner's node) let it through, as they must for
a second node that claims a name (they report it). Nothing it sends is a well-formed message with made-up values for a step that may still be
to come: such a message is indistinguishable from the genuine one without DDS Security (see
README). Its own messages come back to its subscriptions; only well-formed ones for steps up to
the newest genuine one count as traffic, so it never runs ahead of the run. It stops once it
has seen step K (the run is over), after --idle seconds without genuine traffic (once it had
some; --idle 0: never) or after --max-s, or on SIGINT/SIGTERM, and writes
{"sent": {category: count}, "seen_steps": newest genuine step, "genuine": messages received,
 "rounds": rounds flooded, "taken": messages taken (ours coming back included)}.
After each round it takes what has arrived (its own messages may come back too) before the
next, so genuine traffic is never left unread behind its own: on a starved host it floods more
slowly, and it still sees the run.
Prints READY when its subscriptions exist. Exit 0 if it flooded, 3 if it never saw the run.
"""

import argparse
import json
import sys
import time

import rclpy
import rclpy.executors
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from builtin_interfaces.msg import Time
from mas_msgs.msg import AgentState, Control, ControllerState
from rosgraph_msgs.msg import Clock


def main() -> int:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--followers", type=int, required=True)
    ap.add_argument("--order", type=int, required=True)
    ap.add_argument("--last-step", type=int, required=True)
    ap.add_argument("--dt", type=float, default=1e-3)
    ap.add_argument("--idle", type=float, default=3.0)
    ap.add_argument("--max-s", type=float, default=120.0)
    ap.add_argument("--out", required=True)
    a = ap.parse_args()
    n, nf, last = a.order, a.followers, a.last_step

    rclpy.init()
    node = rclpy.create_node("flood")
    qos = QoSProfile(
        reliability=ReliabilityPolicy.RELIABLE,
        history=HistoryPolicy.KEEP_LAST,
        depth=1000,
        durability=DurabilityPolicy.VOLATILE,
    )
    clock_qos = QoSProfile(
        reliability=ReliabilityPolicy.BEST_EFFORT,
        history=HistoryPolicy.KEEP_LAST,
        depth=1,
        durability=DurabilityPolicy.VOLATILE,
    )
    newest = [-1]
    genuine = [0]
    taken = [0]
    last_genuine = [0.0]
    copies = {}  # topic -> newest genuine message
    history = {}  # topic -> {step: genuine message}, the last 200 steps

    def well_formed(m, agent):
        vals = list(m.x) if hasattr(m, "x") else [m.u]
        if hasattr(m, "z"):
            vals += list(m.z) + list(m.alpha) + list(m.zeta) + list(m.chi_hat)
        ok_len = len(m.x) == n if hasattr(m, "x") else (len(m.z) == n if hasattr(m, "z") else True)
        return (
            int(m.agent) == agent
            and ok_len
            and int(m.step) <= last
            and m.stamp.nanosec < 1_000_000_000
            and all(v == v and abs(v) < 1e6 for v in vals)
        )

    def heard(topic, agent):
        def cb(m):
            taken[0] += 1
            if not well_formed(m, agent):
                return  # one of ours coming back
            step = int(m.step)
            h = history.setdefault(topic, {})
            if step in h:
                return  # a replay (ours) of a step already seen
            h[step] = m
            for old in [s for s in h if s < step - 200]:
                del h[old]
            genuine[0] += 1
            last_genuine[0] = time.monotonic()
            newest[0] = max(newest[0], step)
            if topic not in copies or int(copies[topic].step) < step:
                copies[topic] = m

        return cb

    # (topic, type, agent) of every topic we flood
    targets = [("/leader/state", AgentState, 0)]
    for j in range(1, nf + 1):
        targets += [
            (f"/follower_{j}/measurement", AgentState, j),
            (f"/follower_{j}/state", AgentState, j),
            (f"/follower_{j}/control", Control, j),
            (f"/follower_{j}/controller_state", ControllerState, j),
        ]
    subs = [node.create_subscription(ty, topic, heard(topic, agent), qos) for topic, ty, agent in targets]
    # each topic is published by a node named after its owner (our nodes take a topic's samples
    # only from a writer of its owner's node: /plant's measurements, /follower_j's state, ...),
    # so the flood gets past that check and tests what comes after it; our nodes report the
    # second claim of each name
    owners = {}

    def owner_node(topic):
        name = "plant" if topic.endswith("/measurement") or topic == "/clock" else topic.split("/")[1]
        if name not in owners:
            owners[name] = rclpy.create_node(name)
        return owners[name]

    pubs = {topic: owner_node(topic).create_publisher(ty, topic, qos) for topic, ty, _ in targets}
    clock_pub = owner_node("/clock").create_publisher(Clock, "/clock", clock_qos)
    print("READY", flush=True)

    sent = {}

    def count(cat):
        sent[cat] = sent.get(cat, 0) + 1

    def stamp(step, nanosec=None):
        t = step * a.dt
        s = Time()
        s.sec = int(t)
        s.nanosec = int((t - int(t)) * 1e9) if nanosec is None else nanosec
        return s

    def make(ty, agent, step, vals, length=None, nanosec=None):
        m = ty()
        m.stamp = stamp(step, nanosec)
        m.step = step
        m.agent = agent
        if ty is AgentState:
            m.x = list(vals)[: length if length is not None else n] + [0.0] * max(0, (length or n) - len(vals))
        elif ty is Control:
            m.u = vals[0]
        else:
            k = length if length is not None else n
            m.z = [vals[0]] + [0.0] * (k - 1)
            m.alpha = [0.0] * (n - 1)
            m.zeta = [0.0] * (n - 1)
            m.chi_hat = [0.0] * n
            m.u = vals[0]
        return m

    executor = rclpy.executors.SingleThreadedExecutor()
    executor.add_node(node)

    def take_arrived(limit):
        # until a call takes nothing (or another entity's callback ran), at most `limit` calls
        for _ in range(limit):
            before = taken[0]
            executor.spin_once(timeout_sec=0)
            if taken[0] == before:
                return

    start = time.monotonic()
    flooding = False
    rounds = 0
    try:
        while rclpy.ok():
            executor.spin_once(timeout_sec=0.0005)
            before_round = sum(sent.values())
            now = time.monotonic()
            if now - start > a.max_s:
                break
            if newest[0] < 0:
                continue
            if flooding and ((a.idle > 0 and now - last_genuine[0] > a.idle) or newest[0] >= a.last_step):
                break  # the run paused too long, or it is over
            flooding = True
            rounds += 1
            k = newest[0]
            for topic, ty, agent in targets:
                p = pubs[topic]
                for cat, vals in (("nan", [float("nan")] * n), ("inf", [float("inf")] * n), ("1e300", [1e300] * n)):
                    p.publish(make(ty, agent, k + 1, vals))
                    count(cat)
                if ty is not Control:
                    p.publish(make(ty, agent, k + 1, [0.5] * n, length=n - 1))
                    count("short")
                    p.publish(make(ty, agent, k + 1, [0.5] * n, length=n + 1))
                    count("long")
                other = 1 + (agent % nf) if agent != 0 else 1
                p.publish(make(ty, other, k + 1, [0.5] * n))
                count("wrong_agent")
                p.publish(make(ty, 99, k + 1, [0.5] * n))
                count("unknown_agent")
                h = history.get(topic, {})
                old = [s for s in h if s <= k - 50]
                if old:
                    p.publish(h[min(old)])
                    count("stale")
                if k > 1000:
                    p.publish(make(ty, agent, 0, [0.5] * n))
                    count("stale_forged")
                for s in (last + 1, 2**63):
                    p.publish(make(ty, agent, s, [0.5] * n))
                    count("beyond_last")
                p.publish(make(ty, agent, k + 1, [0.5] * n, nanosec=1_500_000_000))
                count("bad_stamp")
                c = copies.get(topic)
                if c is not None:
                    p.publish(c)
                    count("repeated")
            for cat, t in (("clock_beyond", (last + 1000) * a.dt), ("clock_backwards", 0.0), ("clock_jump", k * a.dt + 1.0)):
                m = Clock()
                m.clock.sec = int(t)
                m.clock.nanosec = int((t - int(t)) * 1e9)
                clock_pub.publish(m)
                count(cat)
            take_arrived(2 * (sum(sent.values()) - before_round) + 64)
            time.sleep(0.002)
    except (Exception, KeyboardInterrupt) as e:  # noqa: BLE001 - e.g. the context shut down by a signal: report anyway
        print(f"flood stopped: {e!r}", file=sys.stderr)
    with open(a.out, "w") as f:
        json.dump({"sent": sent, "seen_steps": newest[0], "genuine": genuine[0], "rounds": rounds, "taken": taken[0]}, f)
    try:
        node.destroy_node()
        rclpy.shutdown()
    except Exception:  # noqa: BLE001
        pass
    return 0 if sent else 3


if __name__ == "__main__":
    sys.exit(main())
