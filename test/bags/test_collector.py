"""The sample_collector node over DDS: a synthetic episode published from the test process is
written as a bag that reads back with rosbags and with the mcap reader; the summary is announced."""

import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from dexrl_msgs.msg import (BioTacArray, EpisodeSummary, FingertipCommand, FingertipState, PolicyParams,
                            SafetyStatus, TaskState)
from sensor_msgs.msg import JointState

from dexrl_ros.bags.reader import Bag, Report
from dexrl_ros.nodes.common import QOS_EVENTS, QOS_LATCHED, QOS_SAMPLES, QOS_STREAM

sys.path.insert(0, str(Path(__file__).resolve().parent))
import synth  # noqa: E402

ROOT = Path(__file__).resolve().parents[2]
TYPES = {"/tactile": BioTacArray, "/fingertips": FingertipState, "/joint_states": JointState,
         "/command": FingertipCommand, "/task_state": TaskState, "/safety/status": SafetyStatus,
         "/policy": PolicyParams}
LATCHED = {"/safety/status", "/policy"}

pytestmark = pytest.mark.timeout(90)


def _spin_until(executor, cond, timeout, proc=None):
    deadline = time.monotonic() + timeout
    while not cond() and time.monotonic() < deadline:
        if proc is not None and proc.poll() is not None:
            break
        executor.spin_once(timeout_sec=0.02)
    return cond()


def test_collector_writes_episode_bags(rclpy_context, ros_env, tmp_path):
    node = Node("collector_test_publisher", context=rclpy_context)
    pubs = {t: node.create_publisher(cls, t, QOS_LATCHED if t in LATCHED else
                                     QOS_SAMPLES if t == "/task_state" else QOS_STREAM)
            for t, cls in TYPES.items()}
    summaries = []
    node.create_subscription(EpisodeSummary, "/episodes", summaries.append, QOS_EVENTS)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    # latched state first: transient_local delivers it to the collector when it joins
    pubs["/policy"].publish(synth.serialize_message(synth.policy("p7")))
    pubs["/safety/status"].publish(synth.serialize_message(synth.safety()))
    proc = subprocess.Popen(
        [str(ROOT / ".venv/bin/sample_collector"), "--ros-args", "--params-file",
         str(ROOT / "config/sample_collector.yaml"), "-p", f"output_dir:={tmp_path}", "-p", "run_name:=run1"],
        env=ros_env, cwd=tmp_path, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert _spin_until(executor, lambda: all(p.get_subscription_count() > 0 for p in pubs.values()),
                           30, proc), "collector did not subscribe to all topics"
        _spin_until(executor, lambda: node.count_publishers("/episodes") > 0, 10, proc)
        # discovery is asymmetric: the collector's readers may match a little after our writers
        # see them; give the transient_local history (policy, safety status) time to arrive
        _spin_until(executor, lambda: False, 1.5)
        ep0 = synth.episode_messages(0, 40, "terminal", policy_id="p7")
        ep1 = synth.episode_messages(1, 25, None, policy_id="p7", t0_ns=1_700_000_010_000_000_000)
        ep2 = synth.episode_messages(2, 10, None, policy_id="p7", t0_ns=1_700_000_020_000_000_000)
        for i, (topic, _, data) in enumerate(ep0 + ep1 + ep2):
            pubs[topic].publish(data)
            if i % 5 == 4:
                executor.spin_once(timeout_sec=0.001)  # ~1000-2000 messages/s
        assert _spin_until(executor, lambda: len(summaries) >= 2, 20, proc), "episode summaries not announced"
        time.sleep(0.5)  # let the collector take in the rest of episode 2
    finally:
        proc.send_signal(signal.SIGINT)
        try:
            out = proc.communicate(timeout=20)[0]
        except subprocess.TimeoutExpired:
            proc.kill()
            out = proc.communicate()[0]
        executor.spin_once(timeout_sec=0.1)
        executor.shutdown()
        node.destroy_node()
    assert proc.returncode == 0, out
    s0, s1 = summaries[0], summaries[1]
    assert (s0.episode_id, s0.steps, s0.reason, s0.policy_id) == (0, 40, TaskState.REASON_OVER_PRESSURE, "p7"), out
    expected_return = sum(synth.reward_of(*synth.state_of(0, k)) for k in range(39)) + synth.TERMINAL_COST
    assert s0.episode_return == pytest.approx(expected_return, rel=1e-12)
    assert (s1.episode_id, s1.steps, s1.reason) == (1, 25, TaskState.REASON_ABORTED), out
    run = tmp_path / "run1"
    assert Path(s0.bag_path) == run / "episode_000000"
    # episode 2 was open at shutdown: finished as aborted, complete
    bags = sorted(p.name for p in run.iterdir())
    assert bags == ["episode_000000", "episode_000001", "episode_000002"], bags
    # DDS does not order messages across topics: only the task states (which cut the episodes)
    # have exact per-episode counts; every other message is in exactly one bag
    published = {}
    for topic, _, _ in ep0 + ep1 + ep2:
        published[topic] = published.get(topic, 0) + 1
    report = Report()
    totals = {}
    for name in bags:
        with Bag(run / name, report) as bag:
            for t, i in bag.topics.items():
                totals[t] = totals.get(t, 0) + i.count
            assert bag.topics["/policy"].count == 1 and bag.topics["/safety/status"].count == 1, name
    assert report.warnings == []
    # hand/dynamics: recorded (a channel in every bag), nothing was published on it here
    assert totals == dict(published, **{"/policy": 3, "/safety/status": 3, "/hand/dynamics": 0})
    # rosbags
    with Bag(run / "episode_000000", report) as bag:
        ts = [r.msg for r in bag.records(["/task_state"])]
        assert [m.step for m in ts] == list(range(40)) and ts[-1].terminal
        n0 = {t: i.count for t, i in bag.topics.items()}
    # mcap + mcap_ros2 decoder
    from mcap.reader import make_reader
    from mcap_ros2.decoder import DecoderFactory

    counts = {}
    last = None
    with open(run / "episode_000000" / "episode_000000.mcap", "rb") as f:
        for _, channel, _, msg in make_reader(f, decoder_factories=[DecoderFactory()]).iter_decoded_messages():
            counts[channel.topic] = counts.get(channel.topic, 0) + 1
            if channel.topic == "/task_state":
                last = msg
    assert counts == {t: n for t, n in n0.items() if n} and counts["/task_state"] == 40
    assert last.terminal and last.reward == synth.TERMINAL_COST
    # the metadata.yaml a `ros2 bag info` reads
    meta = (run / "episode_000000" / "metadata.yaml").read_text()
    assert "storage_identifier: mcap" in meta and f"message_count: {sum(n0.values())}" in meta
    with Bag(run / "episode_000001") as bag:
        assert bag.topics["/task_state"].count == 25
    print(out)
    assert "us/message" in out


def _kill_with_episode_1_open(executor, summaries, run, proc):
    """Wait until episode 0 is announced and episode 1's bag is being written, then kill -9."""
    try:
        assert _spin_until(executor, lambda: len(summaries) >= 1, 20, proc)
        assert _spin_until(executor, lambda: (run / ".episode_000001.partial").exists(), 10, proc)
        _spin_until(executor, lambda: False, 0.3)
    finally:
        proc.kill()
        proc.communicate(timeout=20)


def test_collector_killed_mid_episode(rclpy_context, ros_env, tmp_path):
    """SIGKILL while an episode is open: the finished episode is complete and readable, the
    open one is left as a .partial folder that readers ignore (with a warning)."""
    from dexrl_ros.bags.transitions import transitions_from_bag

    node = Node("collector_kill_test", context=rclpy_context)
    pub = node.create_publisher(TaskState, "/task_state", QOS_SAMPLES)
    tact = node.create_publisher(BioTacArray, "/tactile", QOS_STREAM)
    summaries = []
    node.create_subscription(EpisodeSummary, "/episodes", summaries.append, QOS_EVENTS)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    proc = subprocess.Popen([str(ROOT / ".venv/bin/sample_collector"), "--ros-args", "-p", f"output_dir:={tmp_path}",
                             "-p", "run_name:=run"], env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    run = tmp_path / "run"
    try:
        assert _spin_until(executor, lambda: pub.get_subscription_count() > 0 and tact.get_subscription_count() > 0,
                           30, proc)
        _spin_until(executor, lambda: False, 1.0)
        msgs = synth.episode_messages(0, 20, "terminal") + synth.episode_messages(1, 30, None, t0_ns=2 * 10**18)
        for topic, _, data in msgs[: len(msgs) - 60]:
            if topic in ("/task_state", "/tactile"):
                (pub if topic == "/task_state" else tact).publish(data)
    finally:
        _kill_with_episode_1_open(executor, summaries, run, proc)
        executor.shutdown()
        node.destroy_node()
    assert sorted(p.name for p in run.iterdir()) == [".episode_000001.partial", "episode_000000"]
    report = Report()
    t = transitions_from_bag(run, report=report)
    assert len(t) == 19 and t.terminal[-1] and [e.episode_id for e in t.episodes] == [0]
    assert any(".episode_000001.partial" in w for w in report.warnings)


def test_restarted_collector_records_what_it_missed(rclpy_context, ros_env, tmp_path):
    """kill -9 of the collector with episode 1 open; episode 1 goes on and episode 2 runs while
    no collector is up. The restarted collector gets them from the publisher's TRANSIENT_LOCAL
    history and records both whole, without writing episode 0 (already on disk) again."""
    node = Node("collector_restart_test", context=rclpy_context)
    pub = node.create_publisher(TaskState, "/task_state", QOS_SAMPLES)
    summaries = []
    node.create_subscription(EpisodeSummary, "/episodes", summaries.append, QOS_EVENTS)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    cmd = [str(ROOT / ".venv/bin/sample_collector"), "--ros-args", "-p", f"output_dir:={tmp_path}",
           "-p", "run_name:=run"]

    def states(eid, n, end, t0):
        return [d for topic, _, d in synth.episode_messages(eid, n, end, t0_ns=t0) if topic == "/task_state"]

    ep0, ep1, ep2 = states(0, 20, "terminal", 10**18), states(1, 30, "truncated", 2 * 10**18), \
        states(2, 15, "terminal", 3 * 10**18)
    proc = subprocess.Popen(cmd, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    run = tmp_path / "run"
    try:
        assert _spin_until(executor, lambda: pub.get_subscription_count() > 0, 30, proc)
        for d in ep0 + ep1[:10]:
            pub.publish(d)
    finally:
        _kill_with_episode_1_open(executor, summaries, run, proc)
    for d in ep1[10:] + ep2:  # nobody records these live
        pub.publish(d)
    _spin_until(executor, lambda: False, 0.3)
    n0 = len(summaries)
    proc = subprocess.Popen(cmd, env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        assert _spin_until(executor, lambda: {s.episode_id for s in summaries[n0:]} >= {1, 2}, 30, proc)
    finally:
        proc.terminate()
        out = proc.communicate(timeout=20)[0]
        executor.shutdown()
        node.destroy_node()
    got = {s.episode_id: s.steps for s in summaries[n0:] if s.steps > 0}
    assert got == {1: 30, 2: 15}, out
    assert sorted(p.name for p in run.iterdir()) == [".episode_000001.crashed1.partial", "episode_000000",
                                                     "episode_000001", "episode_000002"]
    with Bag(run / "episode_000000") as bag:
        assert bag.topics["/task_state"].count == 20, "episode 0 was not written again"
    from dexrl_ros.bags.transitions import transitions_from_bag

    t = transitions_from_bag(run / "episode_000001")
    assert len(t) == 29 and t.steps[0] == 0


def test_collector_records_nothing_after_a_clean_shutdown(rclpy_context, ros_env, tmp_path):
    """Issue 11, observation 9: after close() the collector spun 0.2 s more with live
    subscriptions, and a task state arriving then opened an episode nobody finished (demo runs left
    a .partial folder). Short episodes keep starting right through a single SIGINT: the episodes
    on disk are exactly those close() counted, and each of them is a finished bag."""
    import re

    node = Node("collector_shutdown_test", context=rclpy_context)
    pub = node.create_publisher(TaskState, "/task_state", QOS_SAMPLES)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    proc = subprocess.Popen([str(ROOT / ".venv/bin/sample_collector"), "--ros-args", "-p", f"output_dir:={tmp_path}",
                             "-p", "run_name:=run"], env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT,
                            text=True)
    run = tmp_path / "run"
    sent_after_signal = 0
    try:
        assert _spin_until(executor, lambda: pub.get_subscription_count() > 0, 30, proc), "collector not subscribed"
        _spin_until(executor, lambda: False, 0.5)
        t_signal, signalled, k = time.monotonic() + 1.0, False, 0
        deadline = t_signal + 20.0
        while proc.poll() is None and time.monotonic() < deadline:
            eid, step = divmod(k, 10)  # a new episode every 10 task states
            m = TaskState(episode_id=eid, step=step, policy_id="p", truncated=step == 9, reward=-1.0)
            m.state, m.state_raw, m.action = [0.1, 0.2, 0.0], [0.0, 0.0, 0.0], [0.0, 0.0]
            pub.publish(m)
            k += 1
            sent_after_signal += signalled
            if not signalled and time.monotonic() >= t_signal:
                proc.send_signal(signal.SIGINT)  # once: a second signal would cut the shutdown short
                signalled = True
            executor.spin_once(timeout_sec=0.0005)
        out = proc.communicate(timeout=20)[0]
    finally:
        if proc.poll() is None:
            proc.kill()
            proc.communicate(timeout=20)
        executor.shutdown()
        node.destroy_node()
    assert proc.returncode == 0, out[-2000:]
    assert sent_after_signal > 50, "task states must keep coming during the whole shutdown"
    left = sorted(p.name for p in run.iterdir())
    partial = [n for n in left if n.endswith(".partial")]
    assert not partial, f"episodes opened after close and never finished: {partial}\n{out[-1500:]}"
    counted = re.findall(r"messages received, \d+ written, (\d+) episodes", out)
    assert counted and int(counted[-1]) > 0, out[-1500:]
    assert len(left) == int(counted[-1]), (f"close() counted {counted[-1]} episodes, {len(left)} are on disk: "
                                           f"recorded after close\n{out[-1500:]}")
