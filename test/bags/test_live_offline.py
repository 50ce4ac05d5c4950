"""Same data -> same answer: the live learner node, fed by the real sample_collector over DDS,
and `dexrl learn` on the collector's bags afterwards, with the same settings, end with the
same policy parameters (to 1e-9)."""

import json
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from dexrl_msgs.msg import EpisodeSummary, LearnerProgress, TaskState

from dexrl_ros import training
from dexrl_ros.nodes.common import QOS_EVENTS, QOS_SAMPLES

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
sys.path.insert(0, str(HERE))
import synth  # noqa: E402
from test_learn import SMALL  # noqa: E402

pytestmark = pytest.mark.timeout(120)


def _stop(proc):
    if proc.poll() is None:
        proc.send_signal(signal.SIGINT)
    try:
        return proc.communicate(timeout=20)[0]
    except subprocess.TimeoutExpired:
        proc.kill()
        return proc.communicate()[0]


def test_offline_learning_reproduces_live_learner(rclpy_context, ros_env, tmp_path):
    cfg = tmp_path / "learning.yaml"
    cfg.write_text(SMALL)  # 40 samples per iteration, 2x2x2 x 2x2 features
    node = Node("live_offline_test", context=rclpy_context)
    pub = node.create_publisher(TaskState, "/task_state", QOS_SAMPLES)
    summaries, progress = [], []
    node.create_subscription(EpisodeSummary, "/episodes", summaries.append, QOS_EVENTS)
    node.create_subscription(LearnerProgress, "/learner/progress", progress.append, QOS_EVENTS)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    exe = ROOT / ".venv/bin"
    collector = subprocess.Popen(
        [str(exe / "sample_collector"), "--ros-args", "-p", f"output_dir:={tmp_path}", "-p", "run_name:=live"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    learner = subprocess.Popen(
        [str(exe / "learner"), "--ros-args", "--params-file", str(ROOT / "config/learner.yaml"),
         "-p", f"learning_config:={cfg}", "-p", f"checkpoint:={tmp_path}/live.npz", "-p", "resume:=false",
         "-p", f"policy_out:={tmp_path}/live_policy.json", "-p", f"progress_csv:={tmp_path}/progress.csv",
         "-p", "run_id:=same",
         "-p", "stop_when_converged:=false"],
        env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    n_eps = 6
    try:
        def spin_until(cond, timeout):
            deadline = time.monotonic() + timeout
            while not cond() and time.monotonic() < deadline:
                if collector.poll() is not None or learner.poll() is not None:
                    break
                executor.spin_once(timeout_sec=0.02)
            return cond()

        assert spin_until(lambda: pub.get_subscription_count() > 0
                          and node.count_subscribers("/episodes") > 0, 40), "collector/learner not up"
        spin_until(lambda: False, 1.0)  # let the readers match us too
        for k in range(n_eps):
            end = "terminal" if k % 3 == 0 else "truncated"
            for topic, _, data in synth.episode_messages(k, 17, end, t0_ns=1_700_000_000_000_000_000 + k * 10**9):
                if topic == "/task_state":
                    pub.publish(data)
            assert spin_until(lambda: len(summaries) > k, 20), f"episode {k} not announced"
        # 6 x 16 = 96 samples -> 2 iterations at 40 samples each
        assert spin_until(lambda: len(progress) >= 2, 60), "learner did not iterate twice"
        spin_until(lambda: False, 0.5)
    finally:
        _, l_out = _stop(collector), _stop(learner)
        executor.shutdown()
        node.destroy_node()
    assert [p.iteration for p in progress] == [1, 2], l_out
    live = json.loads((tmp_path / "live_policy.json").read_text())
    # a fresh learner's run id is its own ("same-<time+random>"): the offline run names it
    run_id = training.read_order(tmp_path / "live.npz")[1]
    assert re.fullmatch(r"same-[0-9a-z]+", run_id), run_id
    # a separate process, like the learner: both import the learning code from disk at (nearly)
    # the same time (the core is being edited by others while tests run)
    off = subprocess.run([str(exe / "dexrl"), "learn", "--bags", str(tmp_path / "live"), "--config", str(cfg),
                          "--run-id", run_id, "--checkpoint", str(tmp_path / "offline.npz"),
                          "--policy-out", str(tmp_path / "offline.json")],
                         env=ros_env, capture_output=True, text=True, timeout=120)
    assert off.returncode == 0, off.stderr
    offline = json.loads((tmp_path / "offline.json").read_text())
    assert offline["policy_id"] == live["policy_id"] == f"{run_id}/it2", (off.stdout, l_out)
    np.testing.assert_allclose(offline["theta_mu"], live["theta_mu"], rtol=0, atol=1e-9)
    np.testing.assert_allclose(offline["sigma"], live["sigma"], rtol=0, atol=1e-9)
