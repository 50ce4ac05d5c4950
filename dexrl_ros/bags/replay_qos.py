"""The QoS a replayed topic is published with: the one module of ``bags/`` that imports rclpy.

It is a helper of the bag_replay node (and imported only by nodes; test/test_imports.py), kept
apart from :mod:`dexrl_ros.bags.qos` so that the bag reader and writer stay ROS-free.
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy
from rosbags.interfaces import QosDurability, QosReliability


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
