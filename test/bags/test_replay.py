"""The bag_replay node: original timing at rate 1.0 (inter-message gaps within a stated
tolerance), remapping, topic selection, byte-identical messages, exit when done."""

import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from dexrl_msgs.msg import BioTacArray, TaskState

from dexrl_ros.bags.writer import write_bag
from dexrl_ros.nodes.common import QOS_STREAM

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))
import synth  # noqa: E402

pytestmark = pytest.mark.timeout(90)

# stated tolerance for replay at rate 1.0 on this shared 2-core machine (inter-message gaps as
# received by a subscriber in another process, vs. the recorded gaps). Measured on a quiet
# machine: median 0.1-0.2 ms, p95 0.4-0.7 ms, max 1-2 ms; with the machine loaded far beyond its
# two cores (load average 6), single gaps reached 30 ms, hence the generous tail bounds.
GAP_MEDIAN_MS = 2.0
GAP_P90_MS = 8.0
GAP_MAX_MS = 60.0


def _bag(tmp_path):
    gaps_ms = [5, 15, 30, 10, 1, 20]
    t = 1_700_000_000_000_000_000
    msgs = []
    for i in range(90):
        t += gaps_ms[i % len(gaps_ms)] * 1_000_000
        if i % 3 == 2:
            msgs.append(("/task_state", t, synth.serialize_message(synth.task_state(0, i, t))))
        else:
            msgs.append(("/tactile", t, synth.serialize_message(synth.tactile(i, t))))
    msgs.append(("/joint_states", t + 1, synth.serialize_message(synth.joint_states(t))))  # not selected
    path = write_bag(tmp_path / "timing", msgs, {"/tactile": synth.TOPICS["/tactile"],
                                                 "/task_state": synth.TOPICS["/task_state"],
                                                 "/joint_states": synth.TOPICS["/joint_states"]})
    return path, msgs[:-1]


def test_replay_keeps_timing(rclpy_context, ros_env, tmp_path):
    path, msgs = _bag(tmp_path)
    node = Node("replay_test_listener", context=rclpy_context)
    got = []
    for topic, cls in (("/replay/tactile", BioTacArray), ("/task_state", TaskState)):
        node.create_subscription(cls, topic, lambda d, topic=topic: got.append((time.monotonic(), topic, d)),
                                 QOS_STREAM, raw=True)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    proc = subprocess.Popen(
        [str(ROOT / ".venv/bin/bag_replay"), "--ros-args", "--params-file", str(ROOT / "config/bag_replay.yaml"),
         "-p", f"bag:={path}", "-p", "rate:=1.0", "-p", "topics:=/tactile,/task_state",
         "-p", "remap:=/tactile:=/replay/tactile", "-p", "wait_for_subscribers:=1"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 40
        while proc.poll() is None and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.001)
        end = time.monotonic() + 0.5
        while time.monotonic() < end:
            executor.spin_once(timeout_sec=0.01)
    finally:
        if proc.poll() is None:
            proc.kill()
        out = proc.communicate(timeout=10)[0]
        executor.shutdown()
        node.destroy_node()
    assert proc.returncode == 0, out
    assert len(got) == len(msgs), out
    # DDS orders messages per topic, not across topics: compare each topic's sequence, and align
    # every received message with its recorded one to compare the timing
    recv_by_topic = {}
    for t, tp, d in got:
        recv_by_topic.setdefault("/tactile" if tp == "/replay/tactile" else tp, []).append((t, bytes(d)))
    orig_by_topic = {}
    for tp, t, d in msgs:
        orig_by_topic.setdefault(tp, []).append(d)
    assert {tp: [d for _, d in v] for tp, v in recv_by_topic.items()} == orig_by_topic
    cursor = {tp: 0 for tp in recv_by_topic}
    recv = []
    for tp, _, _ in msgs:
        recv.append(recv_by_topic[tp][cursor[tp]][0])
        cursor[tp] += 1
    recv = np.array(recv)
    orig = np.array([t for _, t, _ in msgs]) / 1e9
    err_ms = np.abs(np.diff(recv) - np.diff(orig)) * 1e3
    span_err_ms = abs((recv.max() - recv.min()) - (orig[-1] - orig[0])) * 1e3
    print(f"gap error median {np.median(err_ms):.2f} ms, p95 {np.percentile(err_ms, 95):.2f} ms, "
          f"max {err_ms.max():.2f} ms; span error {span_err_ms:.2f} ms\n{out}")
    assert np.median(err_ms) <= GAP_MEDIAN_MS
    assert np.percentile(err_ms, 90) <= GAP_P90_MS
    assert err_ms.max() <= GAP_MAX_MS
    assert span_err_ms <= 30.0


def test_replay_as_fast_as_possible_and_bad_bag(ros_env, tmp_path):
    # recorded an hour apart: replayed at the recorded pace this would take two hours, and the
    # run below would hit its timeout; rate 0 ignores the gaps (no timing asserted)
    t = 1_700_000_000_000_000_000
    hour = 3600 * 1_000_000_000
    msgs = [("/tactile", t + k * hour, synth.serialize_message(synth.tactile(k, t + k * hour))) for k in range(3)]
    path = write_bag(tmp_path / "hours", msgs, {"/tactile": synth.TOPICS["/tactile"]})
    proc = subprocess.run([str(ROOT / ".venv/bin/bag_replay"), "--ros-args", "-p", f"bag:={path}", "-p", "rate:=0.0"],
                          env=ros_env, capture_output=True, text=True, timeout=60)
    assert proc.returncode == 0, proc.stderr
    assert f"published {len(msgs)} messages" in proc.stderr
    bad = subprocess.run([str(ROOT / ".venv/bin/bag_replay"), "--ros-args", "-p", f"bag:={tmp_path}/missing"],
                         env=ros_env, capture_output=True, text=True, timeout=60)
    assert bad.returncode == 2 and "missing: no such file or folder" in bad.stderr and "Traceback" not in bad.stderr


def test_replay_over_pressure_episode_trips_safety_monitor(rclpy_context, ros_env):
    """The reference bag's episode 0 ends in over-pressure (pdc 2400 > 2280): replayed into the
    real safety monitor, the monitor latches an over-pressure stop."""
    from dexrl_msgs.msg import SafetyStatus

    from dexrl_ros.nodes.common import QOS_LATCHED

    node = Node("replay_safety_listener", context=rclpy_context)
    got = []
    node.create_subscription(SafetyStatus, "/safety/status", got.append, QOS_LATCHED)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    monitor = subprocess.Popen([str(ROOT / ".venv/bin/safety_monitor"), "--ros-args", "--params-file",
                                str(ROOT / "config/safety_monitor.yaml"), "-p", "check_joint_limits:=false",
                                # not latched at start-up: the first stop must be the replayed over-pressure
                                "-p", "start_stopped:=false",
                                # bag_replay plays the driver's topics: it is the expected publisher here
                                "-p", "sensor_publishers:=[bag_replay]"],
                               env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    replay = None
    try:
        deadline = time.monotonic() + 30
        while not got and time.monotonic() < deadline and monitor.poll() is None:
            executor.spin_once(timeout_sec=0.05)  # the monitor's first status: it is up
        assert got and not got[-1].stopped
        replay = subprocess.Popen(
            [str(ROOT / ".venv/bin/bag_replay"), "--ros-args", "-p",
             f"bag:={ROOT / 'test/data/reference_run/episode_000000'}", "-p", "topics:=/tactile,/fingertips",
             "-p", "wait_for_subscribers:=1"],
            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
        deadline = time.monotonic() + 30
        while not any(m.stopped for m in got) and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
        replay_out = replay.communicate(timeout=30)[0]
    finally:
        for p in (replay, monitor):
            if p is not None and p.poll() is None:
                p.terminate()
        mon_out = monitor.communicate(timeout=20)[0]
        executor.shutdown()
        node.destroy_node()
    stops = [m for m in got if m.stopped]
    assert stops, f"{replay_out}\n{mon_out}"
    first = stops[0]
    assert first.reason == SafetyStatus.REASON_OVER_PRESSURE, (first, mon_out)
    assert first.value == 2400.0 or first.value > 2280.0
    assert replay.returncode == 0, replay_out
