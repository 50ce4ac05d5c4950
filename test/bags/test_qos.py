"""Bags carry their QoS the way rosbag2 Jazzy records it, and bag_replay publishes with it.

The expected format is rosbag2 Jazzy's metadata version 9 (rosbag2_storage's YAML encoding of
rclcpp::QoS for version >= 9): per topic a list ``offered_qos_profiles`` of mappings with
history / reliability / durability / liveliness as lower-case policy names and deadline /
lifespan / liveliness_lease_duration as {sec, nsec}. The checks read metadata.yaml with plain
PyYAML and the .mcap with the mcap library, not with the project's reader.
"""

import sys
import time
from pathlib import Path

import pytest
import yaml
from mcap.reader import make_reader

from dexrl_ros.bags import qos as bagqos
from dexrl_ros.nodes.bag_replay import replay_profile
from dexrl_ros.bags.writer import write_bag
from dexrl_ros.nodes.common import QOS_EVENTS, QOS_LATCHED, QOS_SAMPLES, QOS_STREAM

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))
sys.path.insert(0, str(ROOT / "test"))
import synth  # noqa: E402
from graph_util import NodeProcess, Probe  # noqa: E402

REFERENCE = ROOT / "test" / "data" / "reference_run"
JAZZY_FIELDS = {"history", "depth", "reliability", "durability", "deadline", "lifespan", "liveliness",
                "liveliness_lease_duration", "avoid_ros_namespace_conventions"}
NAMES = {
    "history": {"system_default", "keep_last", "keep_all", "unknown"},
    "reliability": {"system_default", "reliable", "best_effort", "best_available", "unknown"},
    "durability": {"system_default", "transient_local", "volatile", "best_available", "unknown"},
    "liveliness": {"system_default", "automatic", "manual_by_topic", "best_available", "unknown"},
}
#: what the graph offers on each recorded topic (the collector subscribes with the same)
EXPECTED = {
    "/tactile": ("reliable", "volatile", 1000), "/fingertips": ("reliable", "volatile", 1000),
    "/joint_states": ("reliable", "volatile", 1000), "/command": ("reliable", "volatile", 1000),
    "/task_state": ("reliable", "transient_local", 10000),
    "/policy": ("reliable", "transient_local", 1), "/safety/status": ("reliable", "transient_local", 1),
}


def _check_profile(p):
    assert set(p) == JAZZY_FIELDS, p
    for k, names in NAMES.items():
        assert p[k] in names, (k, p[k])
    for k in ("deadline", "lifespan", "liveliness_lease_duration"):
        assert set(p[k]) == {"sec", "nsec"} and all(isinstance(v, int) and v >= 0 for v in p[k].values())
    assert isinstance(p["depth"], int) and isinstance(p["avoid_ros_namespace_conventions"], bool)


def _metadata_qos(bag_dir):
    meta = yaml.safe_load((bag_dir / "metadata.yaml").read_text())["rosbag2_bagfile_information"]
    assert meta["version"] == 9
    return {t["topic_metadata"]["name"]: t["topic_metadata"]["offered_qos_profiles"]
            for t in meta["topics_with_message_count"]}


@pytest.mark.parametrize("episode", ["episode_000000", "episode_000001"])
def test_reference_bag_records_each_topics_qos_in_rosbag2_jazzy_format(episode):
    bag = REFERENCE / episode
    got = _metadata_qos(bag)
    assert set(got) == set(EXPECTED)
    for topic, profiles in got.items():
        assert isinstance(profiles, list) and len(profiles) == 1, (topic, profiles)
        p = profiles[0]
        _check_profile(p)
        assert (p["reliability"], p["durability"], p["depth"]) == EXPECTED[topic], topic
        assert p["history"] == "keep_last"
    # the MCAP channels carry the same list (as rosbag2's MCAP storage writes it), as YAML text
    with (bag / f"{episode}.mcap").open("rb") as f:
        channels = make_reader(f).get_summary().channels.values()
        for ch in channels:
            assert yaml.safe_load(ch.metadata["offered_qos_profiles"]) == got[ch.topic], ch.topic


def test_profiles_convert_both_ways():
    for profile in (QOS_LATCHED, QOS_STREAM, QOS_SAMPLES, QOS_EVENTS):
        q = bagqos.to_bag(profile)
        assert q.reliability.name == profile.reliability.name
        assert q.durability.name == profile.durability.name
        assert (q.history.name, q.depth) == (profile.history.name, profile.depth)
        back = replay_profile([q], fallback=QOS_STREAM)
        assert ((back.reliability, back.durability, back.depth)
                == (profile.reliability, profile.durability, profile.depth))
    # as metadata.yaml writes it
    meta = {"history": "unknown", "depth": 0, "reliability": "best_effort", "durability": "transient_local",
            "deadline": {"sec": 9223372036, "nsec": 854775807}, "lifespan": {"sec": 0, "nsec": 0},
            "liveliness": "automatic", "liveliness_lease_duration": {"sec": 0, "nsec": 0},
            "avoid_ros_namespace_conventions": False}
    q = bagqos.to_bag(meta)
    assert q.deadline.sec == 9223372036 and q.reliability.name == "BEST_EFFORT"
    p = replay_profile([q], fallback=QOS_STREAM)
    assert p.reliability.name == "BEST_EFFORT" and p.durability.name == "TRANSIENT_LOCAL"
    assert p.depth == QOS_STREAM.depth
    # no recorded QoS, disagreeing offers, or unknown policies: the fallback (as ros2 bag play)
    assert replay_profile([], QOS_LATCHED) is QOS_LATCHED
    assert replay_profile([bagqos.to_bag(QOS_LATCHED), bagqos.to_bag(QOS_STREAM)], QOS_EVENTS) is QOS_EVENTS
    assert replay_profile([bagqos.to_bag(dict(meta, reliability="unknown"))], QOS_EVENTS) is QOS_EVENTS
    with pytest.raises(ValueError, match="durability"):
        bagqos.to_bag(dict(meta, durability="sticky"))


def test_live_collector_records_the_qos_it_subscribes_with(rclpy_context, ros_env, tmp_path):
    """A real sample_collector over DDS: the bag's offered_qos_profiles are the graph's profiles."""
    probe = Probe(rclpy_context, "qos_probe")
    pub_ts = probe.node.create_publisher(synth.TaskState, "/task_state", QOS_SAMPLES)
    pub_pol = probe.node.create_publisher(synth.PolicyParams, "/policy", QOS_LATCHED)
    pub_pol.publish(synth.policy("q1"))
    collector = NodeProcess("sample_collector", ros_env, tmp_path, "sample_collector.yaml",
                            {"output_dir": str(tmp_path), "run_name": "qos"})
    bag = tmp_path / "qos" / "episode_000000"
    try:
        probe.wait_for(lambda: pub_ts.get_subscription_count() > 0 and pub_pol.get_subscription_count() > 0,
                       30, "the collector's subscriptions")
        probe.spin_for(1.0)  # discovery is asymmetric: let its readers match us too
        t = time.time_ns()
        pub_ts.publish(synth.task_state(0, 0, t))
        pub_ts.publish(synth.task_state(0, 1, t + 10_000_000, end="terminal"))
        probe.wait_for(lambda: (bag / "metadata.yaml").exists(), 20, "the episode bag")
    finally:
        rc = collector.stop()
        probe.close()
    assert rc == 0, collector.log_path.read_text()
    got = _metadata_qos(bag)
    # the live collector also records the hand's dynamics (latched, newer than the reference bag)
    expected = dict(EXPECTED, **{"/hand/dynamics": ("reliable", "transient_local", 1)})
    assert set(got) == set(expected)
    for topic, (rel, dur, depth) in expected.items():
        (p,) = got[topic]
        _check_profile(p)
        assert (p["reliability"], p["durability"], p["depth"]) == (rel, dur, depth), topic


def test_bag_replay_publishes_with_the_recorded_qos(rclpy_context, ros_env, tmp_path):
    """A topic recorded transient_local is replayed transient_local even where the graph's
    profile for its type is volatile: a subscriber that asks for transient_local matches only
    then (a volatile writer and a transient_local reader are incompatible in DDS)."""
    from dexrl_msgs.msg import BioTacArray
    from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

    t0 = 1_700_000_000_000_000_000
    msgs = [("/tactile", t0 + k * 10_000_000, synth.serialize_message(synth.tactile(k, t0 + k * 10_000_000)))
            for k in range(20)]
    recorded = {"history": "keep_last", "depth": 50, "reliability": "reliable", "durability": "transient_local"}
    path = write_bag(tmp_path / "latched_tactile", msgs, {"/tactile": synth.TOPICS["/tactile"]},
                     qos={"/tactile": recorded})
    probe = Probe(rclpy_context, "replay_qos_probe")
    box = probe.subscribe(BioTacArray, "/tactile", QoSProfile(depth=100, history=HistoryPolicy.KEEP_LAST,
                                                               reliability=ReliabilityPolicy.RELIABLE,
                                                               durability=DurabilityPolicy.TRANSIENT_LOCAL))
    replay = NodeProcess("bag_replay", ros_env, tmp_path, "bag_replay.yaml",
                         {"bag": str(path), "rate": 0.0, "wait_for_subscribers": 1, "wait_timeout": 4.0})
    try:
        probe.wait_for(lambda: replay.proc.poll() is not None, 40, "bag_replay to finish")
        probe.spin_for(0.5)
    finally:
        rc = replay.stop()
        probe.close()
    out = replay.log_path.read_text()
    assert rc == 0, out
    assert "/tactile (reliable, transient_local)" in out, out
    assert len(box) == len(msgs), out
