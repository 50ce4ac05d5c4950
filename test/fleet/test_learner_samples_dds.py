"""The learner node against episode-samples messages nobody here wrote well: a publisher on the
learner's topic sends a good episode, then wrong lengths, NaN, an oversized message, bytes that
are no EpisodeSamples, a repeat, a conflicting repeat, an action no executor sends and a key with
a comma. The learner uses the good one once, names every rejection, and keeps running. And a
publisher that is no collector: while it is there the learner takes nothing, and afterwards it
catches up from the collector's history."""

import sys
from pathlib import Path

import numpy as np
from rclpy.serialization import serialize_message

from dexrl_ros import fleet
from dexrl_ros.nodes import fleet_io

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent))
sys.path.insert(0, str(HERE))
from graph_util import NodeProcess, Probe  # noqa: E402
from fleet_run import small_learning  # noqa: E402


def _ep(key="handx/run/episode_000001", n=20, seed=0):
    rng = np.random.default_rng(seed)
    t = {"s": rng.random((n, 3)), "a": np.clip(rng.normal(size=(n, 2)) * 0.05, -0.1, 0.1), "r": -rng.random(n),
         "s_next": rng.random((n, 3)), "a_next": np.clip(rng.normal(size=(n, 2)) * 0.05, -0.1, 0.1),
         "terminal": np.zeros(n, bool)}
    return fleet.FleetEpisode(key, key.split("/")[0], 1, t, np.array(["run/it0"] * n, dtype=object), n + 1)


def test_learner_uses_good_episodes_once_and_names_bad_ones(rclpy_context, ros_env, tmp_path):
    from dexrl_msgs.msg import EpisodeSamples

    cfg = small_learning(tmp_path / "learning.yaml", 1000, 5)
    learner = NodeProcess("learner", ros_env, tmp_path, "learner.yaml", {
        "learning_config": str(cfg), "checkpoint": str(tmp_path / "ck.npz"), "resume": False, "policy_out": "",
        "progress_csv": "", "episodes_csv": str(tmp_path / "episodes.csv"), "max_episode_bytes": 20000,
        "samples_publishers": ["/probe"]})  # the probe plays the collector
    probe = Probe(rclpy_context)
    try:
        pub = probe.node.create_publisher(EpisodeSamples, "/episode_samples", fleet_io.samples_qos(100))
        probe.wait_for(lambda: pub.get_subscription_count() > 0, 60, "the learner's samples subscription")
        good = _ep()
        pub.publish(fleet_io.to_msg(good))
        short = fleet_io.to_msg(_ep("handx/run/episode_000002"))
        short.r = short.r[:-1]
        pub.publish(short)
        nan = _ep("handx/run/episode_000003")
        nan.transitions["r"][4] = np.nan
        pub.publish(fleet_io.to_msg(nan))
        pub.publish(fleet_io.to_msg(_ep("handx/run/episode_000004", n=400)))  # ~38 kB > 20000 bytes
        pub.publish(b"\x00\x01\x00\x00" + b"\xff" * 64)  # not an EpisodeSamples
        pub.publish(fleet_io.to_msg(good))  # a repeat: skipped
        pub.publish(fleet_io.to_msg(_ep(seed=9)))  # the same key, other content: a conflict
        wild = _ep("handx/run/episode_000006")
        wild.transitions["a"][3, 0] = 1e200  # finite, but no executor's action (they are clipped to +-0.1)
        pub.publish(fleet_io.to_msg(wild))
        pub.publish(fleet_io.to_msg(_ep("handx/run/episode,7")))  # a comma would break episodes.csv
        later = _ep("handx/run/episode_000005", seed=5)
        pub.publish(fleet_io.to_msg(later))
        probe.wait_for(lambda: "episode_000005" in (tmp_path / "episodes.csv").read_text()
                       if (tmp_path / "episodes.csv").exists() else False, 60, "the last good episode")
        probe.spin_for(0.5)
        assert learner.alive()
    finally:
        probe.close()
        learner.stop()
    log = learner.log_path.read_text()
    rows = (tmp_path / "episodes.csv").read_text().splitlines()[1:]
    assert [r.split(",")[1] for r in rows] == ["handx/run/episode_000001", "handx/run/episode_000005"]
    assert "r: 19 values, expected 20 (n = 20)" in log
    assert "handx/run/episode_000003 not used: transitions of handx/run/episode_000003: r has non-finite values" in log
    assert "more than max_episode_bytes 20000" in log
    assert "not a decodable EpisodeSamples message" in log
    assert "handx/run/episode_000001 arrived again with other content" in log
    assert "handx/run/episode_000006 not used: transitions of handx/run/episode_000006: a row 3 = [1e+200" in log
    assert "outside the action bounds" in log
    assert "key 'handx/run/episode,7'" in log
    assert len(serialize_message(fleet_io.to_msg(_ep(n=400)))) > 20000


def _used(tmp_path):
    f = tmp_path / "episodes.csv"
    return [r.split(",")[1] for r in f.read_text().splitlines()[1:]] if f.exists() else []


def test_learner_takes_samples_only_while_every_publisher_is_a_collector(rclpy_context, ros_env, tmp_path):
    """Defaults: any node named sample_collector may publish samples. A foreign publisher appears:
    the learner names it and takes nothing, not even the real collector's episode sent meanwhile;
    once it is gone the learner subscribes again and gets that episode from the collector's
    history (the one it had used is skipped, the intruder's never used)."""
    from rclpy.node import Node

    from dexrl_msgs.msg import EpisodeSamples

    cfg = small_learning(tmp_path / "learning.yaml", 1000, 5)
    learner = NodeProcess("learner", ros_env, tmp_path, "learner.yaml", {
        "learning_config": str(cfg), "checkpoint": str(tmp_path / "ck.npz"), "resume": False, "policy_out": "",
        "progress_csv": "", "episodes_csv": str(tmp_path / "episodes.csv")})
    probe = Probe(rclpy_context)
    collector = Node("sample_collector", namespace="/hand1", context=rclpy_context)
    intruder = Node("intruder", context=rclpy_context)
    probe.executor.add_node(collector)
    probe.executor.add_node(intruder)
    try:
        pub = collector.create_publisher(EpisodeSamples, "/episode_samples", fleet_io.samples_qos(100))
        probe.wait_for(lambda: pub.get_subscription_count() > 0, 60, "the learner's samples subscription")
        pub.publish(fleet_io.to_msg(_ep("hand1/run/episode_000001")))
        probe.wait_for(lambda: _used(tmp_path) == ["hand1/run/episode_000001"], 30, "the first episode used")
        bad = intruder.create_publisher(EpisodeSamples, "/episode_samples", fleet_io.samples_qos(100))
        probe.wait_for(lambda: "foreign publisher(s) on /episode_samples: /intruder" in learner.output(), 15,
                       "the learner naming the intruder")
        probe.wait_for(lambda: pub.get_subscription_count() == 0, 10, "the learner dropping its subscription")
        bad.publish(fleet_io.to_msg(_ep("intruder/run/episode_000001", seed=3)))
        pub.publish(fleet_io.to_msg(_ep("hand1/run/episode_000002", seed=2)))
        probe.spin_for(1.0)
        assert _used(tmp_path) == ["hand1/run/episode_000001"]  # nothing taken while the intruder is there
        intruder.destroy_publisher(bad)
        probe.wait_for(lambda: "hand1/run/episode_000002" in _used(tmp_path), 30,
                       "the collector's episode from its history, after the intruder left")
        probe.spin_for(0.5)
        assert learner.alive()
    finally:
        collector.destroy_node()
        intruder.destroy_node()
        probe.close()
        learner.stop()
    assert _used(tmp_path) == ["hand1/run/episode_000001", "hand1/run/episode_000002"]
    log = learner.log_path.read_text()
    assert "subscribed again" in log
    assert "1 repeats skipped" in log, log[-1500:]
