"""End to end through the real graph: learning raises the reward; the learner resumes from its
checkpoint after a crash; the executor keeps the last good policy while the learner is gone."""

import sys
from collections import defaultdict
from pathlib import Path

import numpy as np

from dexrl_msgs.msg import LearnerProgress, PolicyParams, TaskState
from dexrl_ros.nodes import common

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from graph_util import NodeProcess  # noqa: E402


def graph(procs, env, tmp, learner_params, backend="kinematic", wait_for_policies=True):
    spi = learner_params["samples_per_iteration"] if wait_for_policies else 0
    bags = tmp / "bags"
    procs.append(NodeProcess("safety_monitor", env, tmp, "safety_monitor.yaml"))
    procs.append(NodeProcess("hand_driver", env, tmp, "hand_driver.yaml", {"backend": backend, "seed": 1}))
    procs.append(NodeProcess("sample_collector", env, tmp, "sample_collector.yaml",
                             {"output_dir": str(bags), "run_name": "run"}))
    learner = NodeProcess("learner", env, tmp, "learner.yaml", dict(learner_params))
    procs.append(learner)
    procs.append(NodeProcess("policy_executor", env, tmp, "policy_executor.yaml",
                             {"seed": 2, "reset_seed": 5, "samples_per_policy": spi}))
    return learner


def test_three_iterations_raise_average_reward(procs, probe, ros_env, tmp_path):
    states = probe.subscribe(TaskState, common.TOPIC_TASK_STATE, common.QOS_STREAM)
    progress = probe.subscribe(LearnerProgress, common.TOPIC_PROGRESS, common.QOS_EVENTS)
    learner = graph(procs, ros_env, tmp_path, {
        "samples_per_iteration": 1500, "max_iterations": 3, "seed": 0,
        "checkpoint": str(tmp_path / "ck.npz"), "policy_out": str(tmp_path / "policy.json"),
        "progress_csv": str(tmp_path / "progress.csv")})
    probe.wait_for(lambda: not learner.alive(), 400, "the learner to converge after 3 iterations")
    assert learner.proc.returncode == 0, learner.output()[-3000:]
    assert [m.iteration for _, m in progress] == [1, 2, 3]
    probe.wait_for(lambda: sum(m.policy_id.endswith("/it3") for _, m in states) >= 1500, 200,
                   "samples under the learned policy")
    rewards = defaultdict(list)
    for _, m in states:
        if not m.truncated:
            rewards[m.policy_id.rsplit("/", 1)[-1]].append(m.reward)
    r0, r3 = np.mean(rewards["it0"]), np.mean(rewards["it3"])
    print(f"average reward per sample: random it0 {r0:.3f} ({len(rewards['it0'])}), "
          f"it3 {r3:.3f} ({len(rewards['it3'])})")
    assert r3 > r0 + 0.1, (r0, r3)
    assert (tmp_path / "policy.json").is_file() and (tmp_path / "progress.csv").read_text().count("\n") == 4


def test_learner_resumes_from_checkpoint_and_executor_keeps_policy(procs, probe, ros_env, tmp_path):
    progress = probe.subscribe(LearnerProgress, common.TOPIC_PROGRESS, common.QOS_EVENTS)
    probe.subscribe(PolicyParams, common.TOPIC_POLICY, common.QOS_LATCHED)
    states = probe.subscribe(TaskState, common.TOPIC_TASK_STATE, common.QOS_STREAM)
    params = {"samples_per_iteration": 300, "max_iterations": 50, "checkpoint": str(tmp_path / "ck.npz"),
              "progress_csv": str(tmp_path / "progress.csv"), "policy_out": ""}
    # the executor must not pause for a policy the dead learner cannot send
    learner = graph(procs, ros_env, tmp_path, params, wait_for_policies=False)
    probe.wait_for(lambda: any(m.iteration >= 2 for _, m in progress), 300, "two iterations")
    learner.kill()  # SIGKILL: no chance to write anything more
    # the checkpoint is written before the policy and the progress go out: it holds at least this
    done = max(m.iteration for _, m in progress)
    # the executor goes on with the last good policy it received (the learner may have died with
    # its newest policy still in flight, so that is iteration done or done - 1)
    # The probe may lag behind the lockstep graph (task states are keep-last: nothing slows the
    # executor down for a slow reader), so judge by the order of the samples, not by receive time:
    # after the kill the iterations never go back, and the executor settles on the last one.
    n_kill = len(states)
    probe.spin_for(3.0)
    after = [int(m.policy_id.rsplit("/it", 1)[1]) for _, m in states[n_kill:]]
    assert len(after) > 100, "the executor keeps running without the learner"
    assert after == sorted(after), "never back to an older policy"
    assert set(after[-50:]) == {after[-1]} and after[-1] in (done, done - 1), after[-60:]
    restarted = NodeProcess("learner", ros_env, tmp_path, "learner.yaml", params)
    procs.append(restarted)
    probe.wait_for(lambda: f"resumed from {tmp_path / 'ck.npz'}: iteration {done}," in restarted.output(), 60,
                   "the resume message")
    k = len(progress)
    probe.wait_for(lambda: len(progress) > k, 300, "the next iteration after the restart")
    assert progress[k][1].iteration == done + 1, "continues at the right iteration, not from scratch"
    assert progress[k][1].samples > progress[k - 1][1].samples
