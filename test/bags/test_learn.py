"""`dexrl learn`: a raw-topics-only bag (no task_state, written with rosbags directly) learns a
policy; the run folder and its episode bags one by one give the same policy."""

import json
import sys
from pathlib import Path

import numpy as np

from dexrl_ros.bags.writer import write_bag
from dexrl_ros.cli import main as dexrl
from dexrl_ros.training import LearnerSession

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import synth  # noqa: E402

SMALL = """
stabilisation:
  learner:
    state_lower: [0.0, 0.0, 0.0]
    state_upper: [1.0, 1.0, 1.0]
    action_lower: [-0.1, -0.1]
    action_upper: [0.1, 0.1]
    state_grid: [2, 2, 2]
    action_grid: [2, 2]
    bandwidth: 3.0
    gamma: 0.7
    kl_bound: 0.1
    regularisation: fixed
    lambda_fixed: 1.0e-6
    max_iterations: 5
  steps_per_episode: 30
  samples_per_iteration: 40
"""


def _learn(tmp_path, bags, name, capsys):
    cfg = tmp_path / "learning.yaml"
    cfg.write_text(SMALL)
    ck, pol = tmp_path / f"{name}.npz", tmp_path / f"{name}.json"
    code = dexrl(["learn", "--bags", *map(str, bags), "--config", str(cfg), "--checkpoint", str(ck),
                  "--policy-out", str(pol)])
    out = capsys.readouterr()
    assert code == 0, out.err
    return LearnerSession.load(ck), json.loads(pol.read_text()), out


def test_learn_from_raw_topics_only(tmp_path, capsys):
    eps = [(k, 30, "terminal" if k % 3 == 0 else "truncated") for k in range(6)]
    msgs = [m for m in synth.run_messages(eps) if m[0] != "/task_state"]
    topics = {t: v for t, v in synth.TOPICS.items() if t != "/task_state"}
    bag = write_bag(tmp_path / "recorded_on_hand", msgs, topics, storage="sqlite3")
    session, policy, out = _learn(tmp_path, [bag], "raw", capsys)
    assert session.iteration >= 2
    assert "iteration   1  samples" in out.out and "6 episode(s)" in out.out
    assert "no_next_action 4" in out.err  # the 4 truncated episodes' last transitions
    assert np.all(np.isfinite(policy["theta_mu"])) and policy["policy_id"] == f"offline/it{session.iteration}"


def test_run_folder_equals_episode_bags(tmp_path, capsys):
    from dexrl_ros.bags.recorder import EpisodeRecorder

    rec = EpisodeRecorder(tmp_path / "run", synth.TOPICS, "/task_state", latched_topics=("/policy",))
    for topic, t, data in synth.run_messages([(k, 25, "truncated") for k in range(5)]):
        rec.on_message(topic, data, t)
    bags = sorted((tmp_path / "run").iterdir())
    s1, p1, _ = _learn(tmp_path, [tmp_path / "run"], "run", capsys)
    s2, p2, _ = _learn(tmp_path, bags, "each", capsys)
    assert s1.iteration == s2.iteration >= 2
    np.testing.assert_allclose(p1["theta_mu"], p2["theta_mu"], rtol=0, atol=1e-12)
    np.testing.assert_allclose(p1["sigma"], p2["sigma"], rtol=0, atol=1e-12)


def test_learn_bad_paths(tmp_path, capsys):
    assert dexrl(["learn", "--bags", str(tmp_path / "nope")]) == 1
    err = capsys.readouterr().err
    assert "nope: no such file or folder" in err and "Traceback" not in err


def test_learn_publishes_policy(rclpy_context, ros_env, tmp_path):
    import subprocess
    import time

    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from dexrl_msgs.msg import PolicyParams
    from dexrl_ros.nodes.common import QOS_LATCHED

    cfg = tmp_path / "learning.yaml"
    cfg.write_text(SMALL)
    node = Node("learn_publish_listener", context=rclpy_context)
    got = []
    node.create_subscription(PolicyParams, "/policy", got.append, QOS_LATCHED)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    ref = HERE.parents[1] / "test" / "data" / "reference_run"
    proc = subprocess.Popen([str(HERE.parents[1] / ".venv/bin/dexrl"), "learn", "--bags", str(ref),
                             "--config", str(cfg),
                             "--checkpoint", str(tmp_path / "ck.npz"), "--publish", "--publish-wait", "20"],
                            env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    try:
        deadline = time.monotonic() + 60
        while not got and time.monotonic() < deadline:
            executor.spin_once(timeout_sec=0.05)
            if proc.poll() is not None:  # publisher gone: a last chance for data on the way
                end = time.monotonic() + 1.0
                while not got and time.monotonic() < end:
                    executor.spin_once(timeout_sec=0.05)
                break
    finally:
        out = proc.communicate(timeout=30)[0]
        executor.shutdown()
        node.destroy_node()
    assert proc.returncode == 0, out
    assert got and got[-1].policy_id == "offline/it1" and got[-1].action_dim == 2, out
