"""The bag_replay node: plays recorded bags back onto their topics with the original timing
(scaled by ``rate``; ``rate: 0.0`` = as fast as possible), optional topic selection and
remapping, start offset and loop; exits when done (unless ``loop``).

Messages are published as the recorded CDR bytes (no re-encoding), with the QoS the bag
recorded for the topic (its ``offered_qos_profiles``, as ``ros2 bag play`` does: reliability and
durability as recorded, so ``policy`` and ``safety/status`` are transient_local again); a topic
recorded without QoS (older bags, other recorders) gets the graph's profile for its type. Timing runs in a worker
thread that sleeps until each message is due (wall clock, monotonic); the achieved lateness is
logged at the end. Bag reading is :mod:`dexrl_ros.bags.reader` (MCAP, sqlite3, run folders,
truncated files).
"""

import importlib
import sys
import threading
import time

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import QosDurability, QosReliability

from dexrl_ros.nodes.common import (QOS_EVENTS, QOS_LATCHED, QOS_SAMPLES, QOS_STREAM, DexrlNode, Param, ParameterError,
                                    declare_params, run_node)

NODE_NAME = "bag_replay"

LATCHED_TYPES = {"dexrl_msgs/msg/SafetyStatus", "dexrl_msgs/msg/PolicyParams"}
EVENT_TYPES = {"dexrl_msgs/msg/EpisodeSummary", "dexrl_msgs/msg/LearnerProgress"}
TASK_STATE_TYPE = "dexrl_msgs/msg/TaskState"  # the recorder matches only TRANSIENT_LOCAL task states

PARAMS = (
    Param("bag", "", "Bag folder, run folder (all its episode bags in order), .mcap or .db3 to play.",
          read_only=True),
    Param("rate", 1.0, "Playback speed factor (2.0: twice as fast); 0.0: as fast as possible.", low=0.0,
          high=1000.0, read_only=True),
    Param("start_offset", 0.0, "Skip the first seconds of the recording.", low=0.0, read_only=True),
    Param("loop", False, "Start again at the end (never exits by itself).", read_only=True),
    Param("topics", "", "Comma-separated recorded topic names to play; empty: all.", read_only=True),
    Param("remap", "", "Comma-separated recorded:=published topic renames, e.g. "
          "'/tactile:=/replay/tactile'.", read_only=True),
    Param("wait_for_subscribers", 0, "Before playing, wait until every played topic has this many "
          "subscribers, then 1 s more for their side of the discovery (messages published before a "
          "match are lost).", low=0, high=1000, read_only=True),
    Param("wait_timeout", 10.0, "Longest wait for subscribers [s]; then play anyway (with a warning).",
          low=0.0, read_only=True),
)


def replay_profile(recorded, fallback):
    """The rclpy QoSProfile to publish a recorded topic with, as ``ros2 bag play`` chooses it:
    the recorded reliability and durability when all recorded offers agree on them (history
    KEEP_LAST with the largest recorded depth, at least 1); ``fallback`` when the bag recorded
    no QoS for the topic (older bags, other recorders) or the offers disagree, or a value is
    unknown / system default."""
    recorded = list(recorded or ())
    if not recorded:
        return fallback
    rel = {q.reliability for q in recorded}
    dur = {q.durability for q in recorded}
    if len(rel) != 1 or len(dur) != 1:
        return fallback
    (r,), (d,) = rel, dur
    if r not in (QosReliability.RELIABLE, QosReliability.BEST_EFFORT) or \
            d not in (QosDurability.VOLATILE, QosDurability.TRANSIENT_LOCAL):
        return fallback
    depth = max(int(q.depth) for q in recorded)
    return QoSProfile(
        history=HistoryPolicy.KEEP_LAST,
        depth=max(1, depth if depth > 0 else int(fallback.depth)),
        reliability=ReliabilityPolicy[r.name],
        durability=DurabilityPolicy[d.name],
    )


def _parse_remap(text):
    out = {}
    for item in filter(None, (x.strip() for x in text.split(","))):
        src, sep, dst = item.partition(":=")
        if not sep or not src or not dst:
            raise ParameterError(f"parameter 'remap': {item!r} is not of the form recorded:=published")
        out[src] = dst
    return out


def _msg_class(msgtype):
    pkg, kind, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.{kind}"), name)


class Replay(DexrlNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        from dexrl_ros.bags.reader import BagError, Report, open_bags

        self.p = declare_params(self, PARAMS)
        if not self.p["bag"]:
            raise ParameterError("parameter 'bag' is required (a bag folder, run folder, .mcap or .db3)")
        self.remap = _parse_remap(self.p["remap"])
        wanted = {t.strip() for t in self.p["topics"].split(",") if t.strip()} or None
        self.report = Report()
        try:
            bags = open_bags(self.p["bag"], self.report)
        except BagError as exc:
            raise ParameterError(f"parameter 'bag': {exc}") from None
        for w in self.report.warnings:
            self.get_logger().warning(w)
        topics, recorded_qos = {}, {}
        for b in bags:
            for t, info in b.topics.items():
                if wanted is None or t in wanted:
                    topics.setdefault(t, info.msgtype)
                    recorded_qos.setdefault(t, []).extend(info.qos)
            b.close()
        if wanted:
            for t in sorted(wanted - set(topics)):
                self.get_logger().warning(f"topic {t} is not in the bag(s)")
        self.pubs, self.qos = {}, {}
        for topic, msgtype in sorted(topics.items()):
            try:
                cls = _msg_class(msgtype)
            except (ImportError, AttributeError, ValueError):
                self.get_logger().warning(f"topic {topic}: message type {msgtype} is not installed; not played")
                continue
            by_type = (QOS_LATCHED if msgtype in LATCHED_TYPES else QOS_EVENTS if msgtype in EVENT_TYPES else
                       QOS_SAMPLES if msgtype == TASK_STATE_TYPE else QOS_STREAM)
            qos = replay_profile(recorded_qos.get(topic), by_type)
            self.pubs[topic] = self.create_publisher(cls, self.remap.get(topic, topic), qos)
            self.qos[topic] = qos
        if not self.pubs:
            raise ParameterError(f"parameter 'bag': nothing to play in {self.p['bag']}")
        self.bag_paths = [b.path for b in bags]
        self._cache = None
        self.stop = threading.Event()
        self.lateness = []
        self.published = 0
        self.get_logger().info(
            f"playing {len(self.pubs)} topic(s) from {len(self.bag_paths)} bag(s) at rate "
            f"{self.p['rate'] or 'max'}: " + ", ".join(
                (f"{t}->{p.topic_name}" if p.topic_name != t else t)
                + f" ({self.qos[t].reliability.name.lower()}, {self.qos[t].durability.name.lower()})"
                for t, p in self.pubs.items()))
        self.worker = threading.Thread(target=self._run, name="bag_replay", daemon=True)
        self.worker.start()

    # -- playing -----------------------------------------------------------------------------------
    def _records(self):
        """All records, read before playing starts (opening a bag takes tens of ms, which would
        show up as a hiccup in the timing between episode bags)."""
        if self._cache is None:
            from dexrl_ros.bags.reader import Bag

            cache = []
            for path in self.bag_paths:
                try:
                    bag = Bag(path, self.report)
                except Exception as exc:
                    self.get_logger().warning(f"{path}: {exc}")
                    continue
                with bag:
                    cache.extend((r.t_ns, r.topic, r.data) for r in bag.records(list(self.pubs), decode=False))
            cache.sort(key=lambda r: r[0])
            self._cache = cache
        return self._cache

    def _wait_for_subscribers(self):
        n = self.p["wait_for_subscribers"]
        if n <= 0:
            return
        deadline = time.monotonic() + self.p["wait_timeout"]
        while not self.stop.is_set():
            if all(p.get_subscription_count() >= n for p in self.pubs.values()):
                self.stop.wait(1.0)  # discovery is asymmetric: let the readers match us too
                return
            if time.monotonic() > deadline:
                missing = [t for t, p in self.pubs.items() if p.get_subscription_count() < n]
                self.get_logger().warning(f"playing although {', '.join(missing)} have fewer than {n} subscriber(s)")
                return
            time.sleep(0.02)

    def _run(self):
        code = 0
        try:
            self._records()
            self._wait_for_subscribers()
            rate = self.p["rate"]
            offset_ns = int(self.p["start_offset"] * 1e9)
            while not self.stop.is_set():
                first = None
                t0 = time.monotonic()
                for t_ns, topic, data in self._records():
                    if self.stop.is_set():
                        break
                    if first is None:
                        first = t_ns
                    rel = t_ns - first - offset_ns
                    if rel < 0:
                        continue
                    if rate > 0:
                        due = t0 + rel / 1e9 / rate
                        delay = due - time.monotonic()
                        if delay > 0:
                            self.stop.wait(delay)
                        self.lateness.append(time.monotonic() - due)
                    self.pubs[topic].publish(data)
                    self.published += 1
                if not self.p["loop"] or first is None:
                    break
        except Exception as exc:  # never leave the node hanging on a failed thread
            self.get_logger().error(f"replay failed: {exc}")
            code = 1
        finally:
            self._finish(code)

    def _finish(self, exit_code):
        lat = sorted(self.lateness)
        if lat:
            self.get_logger().info(
                f"published {self.published} messages; lateness vs. schedule median "
                f"{lat[len(lat) // 2] * 1e3:.2f} ms, p99 {lat[int(len(lat) * 0.99)] * 1e3:.2f} ms, "
                f"max {lat[-1] * 1e3:.2f} ms")
        else:
            self.get_logger().info(f"published {self.published} messages")
        time.sleep(0.2)  # let reliable writers hand the last messages to the middleware
        self.request_shutdown(exit_code)

    def close(self):
        self.stop.set()
        if self.worker.is_alive():
            self.worker.join(timeout=2.0)


def main(args=None):
    return run_node(lambda: Replay(), args)


if __name__ == "__main__":
    sys.exit(main())
