"""Same data -> same answer: `dexrl learn` on the collector's bags of a live run, with the live
learner's settings, reproduces the live learner's policy parameters."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np

from dexrl_msgs.msg import LearnerProgress
from dexrl_ros.nodes import common

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from graph_util import NodeProcess, Probe  # noqa: E402

BIN = Path(sys.executable).parent


def test_offline_learning_reproduces_live_policy(procs, rclpy_context, ros_env, tmp_path):
    probe = Probe(rclpy_context)
    progress = probe.subscribe(LearnerProgress, common.TOPIC_PROGRESS, common.QOS_EVENTS)
    spi, iters, seed = 400, 3, 7
    procs.append(NodeProcess("safety_monitor", ros_env, tmp_path, "safety_monitor.yaml"))
    procs.append(NodeProcess("hand_driver", ros_env, tmp_path, "hand_driver.yaml", {"backend": "kinematic"}))
    procs.append(NodeProcess("sample_collector", ros_env, tmp_path, "sample_collector.yaml",
                             {"output_dir": str(tmp_path), "run_name": "live"}))
    learner = NodeProcess("learner", ros_env, tmp_path, "learner.yaml", {
        "samples_per_iteration": spi, "max_iterations": iters, "seed": seed, "checkpoint": str(tmp_path / "ck.npz"),
        "policy_out": str(tmp_path / "live_policy.json"), "progress_csv": ""})
    procs.append(learner)
    procs.append(NodeProcess("policy_executor", ros_env, tmp_path, "policy_executor.yaml",
                             {"samples_per_policy": spi, "seed": 3}))
    try:
        probe.wait_for(lambda: not learner.alive(), 300, "the live learner to finish")
    finally:
        probe.close()
    assert learner.proc.returncode == 0, learner.output()[-2000:]
    assert [m.iteration for _, m in progress] == [1, 2, 3]
    live = json.loads((tmp_path / "live_policy.json").read_text())
    r = subprocess.run([str(BIN / "dexrl"), "learn", "--bags", str(tmp_path / "live"), "--samples-per-iteration",
                        str(spi), "--max-iterations", str(iters), "--seed", str(seed), "--policy-out",
                        str(tmp_path / "offline_policy.json"), "--checkpoint", str(tmp_path / "off.npz")],
                       capture_output=True, text=True, timeout=300)
    assert r.returncode == 0, r.stdout + r.stderr
    off = json.loads((tmp_path / "offline_policy.json").read_text())
    assert off["iteration"] == live["iteration"] == iters
    for key in ("theta_mu", "sigma"):
        a, b = np.array(live[key]), np.array(off[key])
        assert a.shape == b.shape
        assert np.max(np.abs(a - b)) <= 1e-9, (key, np.max(np.abs(a - b)))
