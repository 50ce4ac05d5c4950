"""CPU per message of a subscriber node under three executors (not a test): rclpy's
SingleThreadedExecutor (what the safety monitor spun before), rclpy's EventsExecutor (the other
nodes) and dexrl_ros.nodes.direct_inputs.DirectInputExecutor (the monitor now).

Each run is a subscriber process shaped like the monitor (four subscriptions of 50-deep reliable
queues with message_lost events, three timers at 10, 5 and 1 Hz; the four subscriptions are its
direct inputs) and a publisher process sending one FingertipState on each of the four topics
every millisecond. The figure is the subscriber's whole CPU (user + system, all threads, from
getrusage) over --messages messages per topic, divided by the messages it received.

Last line: one JSON object {"us_per_message": {"single": .., "events": .., "direct": ..},
"messages": N}.

Usage: .venv/bin/python benchmarks/bench_executors.py [--messages N] [--executors single,events,direct]
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
TOPICS = [f"bench/in_{i}" for i in range(4)]


def _cpu_s():
    r = resource.getrusage(resource.RUSAGE_SELF)
    return r.ru_utime + r.ru_stime


def publisher(n):
    import rclpy

    from dexrl_msgs.msg import FingertipState
    from dexrl_ros.nodes import common

    rclpy.init()
    node = rclpy.create_node("bench_executors_pub")
    pubs = [node.create_publisher(FingertipState, t, common.QOS_STREAM) for t in TOPICS]
    end = time.monotonic() + 30
    while min(p.get_subscription_count() for p in pubs) < 1 and time.monotonic() < end:
        time.sleep(0.05)
    time.sleep(1.0)
    msg = FingertipState()
    for k in range(n):
        msg.seq = k
        for p in pubs:
            p.publish(msg)
        time.sleep(0.001)
    time.sleep(2.0)
    node.destroy_node()
    rclpy.try_shutdown()


def subscriber(kind, n):
    import rclpy
    from rclpy.event_handler import SubscriptionEventCallbacks
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.qos import QoSProfile, ReliabilityPolicy

    from dexrl_msgs.msg import FingertipState
    from dexrl_ros.nodes.common import DexrlNode
    from dexrl_ros.nodes.direct_inputs import DirectInputExecutor

    rclpy.init()
    node = DexrlNode("bench_executors_sub")
    got = [0]

    def on_msg(_):
        got[0] += 1

    qos = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)
    events = SubscriptionEventCallbacks(message_lost=lambda _: None)
    node.direct_inputs = [node.create_subscription(FingertipState, t, on_msg, qos, event_callbacks=events)
                          for t in TOPICS]
    for period in (0.1, 0.2, 1.0):
        node.create_timer(period, lambda: None)
    if kind == "events":
        from rclpy.experimental import EventsExecutor

        ex = EventsExecutor()
    else:
        ex = SingleThreadedExecutor() if kind == "single" else DirectInputExecutor()
    ex.add_node(node)
    cpu0 = n0 = None
    end = time.monotonic() + 60 + n / 500
    while got[0] < 4 * n and time.monotonic() < end:
        ex.spin_once(timeout_sec=0.1)
        if cpu0 is None and got[0] > 0:
            cpu0, n0 = _cpu_s(), got[0]
    cpu1, n1 = _cpu_s(), got[0]
    print(json.dumps({"executor": kind, "received": n1, "us_per_message": 1e6 * (cpu1 - cpu0) / max(n1 - n0, 1)}))
    node.destroy_node()
    rclpy.try_shutdown()


def run(kind, n, env):
    pub = subprocess.Popen([sys.executable, __file__, "--publisher", str(n)], env=env)
    try:
        out = subprocess.run([sys.executable, __file__, "--subscriber", kind, str(n)], env=env,
                             capture_output=True, text=True, timeout=120 + n / 200)
    finally:
        pub.wait(30)
    lines = [x for x in out.stdout.splitlines() if x.startswith("{")]
    if out.returncode != 0 or not lines:
        raise SystemExit(f"bench_executors: the {kind} subscriber failed: {out.stderr[-2000:]}")
    return json.loads(lines[-1])


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--publisher":
        return publisher(int(sys.argv[2]))
    if len(sys.argv) > 1 and sys.argv[1] == "--subscriber":
        return subscriber(sys.argv[2], int(sys.argv[3]))
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--messages", type=int, default=4000, help="messages per topic")
    ap.add_argument("--executors", default="single,events,direct")
    args = ap.parse_args()
    sys.path.insert(0, str(ROOT))
    from dexrl_ros.faults.domain import DomainLease

    lease = DomainLease()
    env = dict(os.environ, ROS_DOMAIN_ID=str(lease.domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST")
    env.pop("ROS_LOCALHOST_ONLY", None)
    try:
        res = {}
        for kind in args.executors.split(","):
            r = run(kind, args.messages, env)
            res[kind] = round(r["us_per_message"], 1)
            print(f"{kind:7s}: {r['us_per_message']:6.1f} us of CPU per message ({r['received']} received)",
                  flush=True)
        print(json.dumps({"us_per_message": res, "messages": args.messages}))
    finally:
        lease.release()


if __name__ == "__main__":
    main()
