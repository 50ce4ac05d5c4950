"""learner: policy iteration (LSTD + AC-REPS) on the episodes the sample collector finished.

For every ``episodes`` announcement (EpisodeSummary) it reads that episode's bag, rebuilds the
transitions (s, a, r, s', a') with :mod:`dexrl_ros.bags.transitions` -- the same code ``dexrl
learn`` uses offline, so live and offline learning see identical data -- and adds them to a
:class:`dexrl_ros.training.LearnerSession`. Whenever ``samples_per_iteration`` new samples are in
it runs one policy-iteration step, publishes the new policy on ``policy`` (transient_local),
the progress on ``learner/progress`` and as one log line, and writes the checkpoint atomically.
On start it resumes from ``checkpoint`` if that file exists (``resume``), else it publishes the
initial policy N(0, Sigma_0). With ``stop_when_converged`` it exits (code 0) once tr(Sigma) is
below the tolerance or the iteration cap is reached; the launcher then shuts the graph down.

``offline_bags`` (paths of bags or run folders) are learned from at start, before live episodes.
"""

import sys
import time
from pathlib import Path

from rclpy.node import Node

from dexrl_msgs.msg import EpisodeSummary, LearnerProgress, PolicyParams
from dexrl_ros import training
from dexrl_ros.fileio import write_json_atomic
from dexrl_ros.nodes import common
from dexrl_ros.nodes.common import Param
from dexrl_ros.nodes.convert import policy_to_msg

PARAMS = (
    Param("learning_config", "", "Path of a learning.yaml; empty: the package's config/learning.yaml.", read_only=True),
    Param("section", "stabilisation", "Section of learning.yaml with the learner settings.", read_only=True),
    Param("samples_per_iteration", 0, "New samples per policy-iteration step (0: the section's value).", 0, 10**8,
          read_only=True),
    Param("max_iterations", 0, "Iteration cap (0: the section's max_iterations).", 0, 10**6, read_only=True),
    Param("seed", 0, "Seed of the learner (held-out split of the lambda search).", 0, 2**31 - 1, read_only=True),
    Param("checkpoint", "bags/learner_checkpoint.npz", "Checkpoint file, written after every iteration.",
          read_only=True),
    Param("resume", True, "Resume from the checkpoint when it exists.", read_only=True),
    Param("run_id", "run", "Prefix of the policy ids this learner publishes.", read_only=True),
    Param("offline_bags", [""], "Bags or run folders to learn from at start ([''] : none).", read_only=True),
    Param("stop_when_converged", True, "Exit once converged (tr(Sigma) < tolerance or iteration cap)."),
    Param("policy_out", "", "If set, the newest policy is also written to this JSON file (atomically).",
          read_only=True),
    Param("progress_csv", "", "If set, one CSV line per iteration is appended to this file.", read_only=True),
)


class Learner(Node):
    def __init__(self):
        super().__init__("learner")
        p = self.params = common.declare_params(self, PARAMS)
        common.live_params(self, PARAMS, p)
        try:
            cfg, spi, _ = training.learner_settings(p["learning_config"] or None, p["section"])
        except (ValueError, OSError) as exc:
            raise common.ParameterError(f"learning_config: {exc}") from None
        cfg = dict(cfg, seed=p["seed"])
        if p["max_iterations"]:
            cfg["max_iterations"] = p["max_iterations"]
        spi = p["samples_per_iteration"] or spi
        ckpt = Path(p["checkpoint"])
        self.session = None
        if p["resume"] and ckpt.exists():
            try:
                self.session = training.LearnerSession.load(ckpt)
            except training.CheckpointError as exc:
                raise common.ParameterError(f"cannot resume: {exc} (move it away or set resume:=false)") from None
            self.get_logger().info(f"resumed from {ckpt}: iteration {self.session.iteration}, "
                                   f"{self.session.pi.n_samples} samples, {len(self.session.consumed)} episodes")
        else:
            self.session = training.LearnerSession(cfg, spi, p["run_id"])
        self.ckpt = ckpt
        self.pub_policy = self.create_publisher(PolicyParams, common.TOPIC_POLICY, common.QOS_LATCHED)
        self.pub_progress = self.create_publisher(LearnerProgress, common.TOPIC_PROGRESS, common.QOS_EVENTS)
        self._publish_policy()
        for path in [x for x in p["offline_bags"] if x]:
            self._learn_offline(path)
        self.create_subscription(EpisodeSummary, common.TOPIC_EPISODES, self._on_episode, common.QOS_EVENTS)
        self.get_logger().info(
            f"learner up: {self.session.samples_per_iteration} samples per iteration, "
            f"iteration {self.session.iteration}, checkpoint {ckpt}"
        )
        self._check_done()

    def _publish_policy(self):
        policy = self.session.policy
        self.pub_policy.publish(policy_to_msg(policy.to_dict(), self.get_clock().now().to_msg()))
        if self.params["policy_out"]:
            write_json_atomic(self.params["policy_out"], policy.to_dict())

    def _learn(self, path, what):
        from dexrl_ros.bags.reader import Report

        report = Report()
        try:
            for key, trans, _ in training.bag_episodes(path, report):
                self._add(key, trans)
        except Exception as exc:  # unreadable bag: report it, keep learning from the others
            self.get_logger().error(f"{what}: cannot read {path}: {exc}")
        for w in report.warnings:
            self.get_logger().warning(w)
        if report.dropped:
            self.get_logger().warning(f"{what}: dropped samples: {dict(report.dropped)}")

    def _learn_offline(self, path):
        self._learn(path, "offline bags")

    def _on_episode(self, msg):
        if self.session.converged:
            return
        self._learn(msg.bag_path, f"episode {msg.episode_id}")
        self._check_done()

    def _add(self, key, trans):
        t0 = time.perf_counter()
        for report, _policy in self.session.add_episode(key, trans):
            self.session.save(self.ckpt)
            self._publish_policy()
            report["time_s"] = time.perf_counter() - t0
            self._progress(report)

    def _progress(self, r):
        m = LearnerProgress(iteration=r["iteration"], samples=r["n_samples"], average_reward=r["average_reward"],
                            regularization=r["lam"], kl=r["kl"], trace_sigma=r["trace_sigma"],
                            duration_s=r["time_s"], converged=r["converged"], policy_id=r["policy_id"])
        m.header.stamp = self.get_clock().now().to_msg()
        self.pub_progress.publish(m)
        self.get_logger().info(
            f"iteration {r['iteration']:3d}  samples {r['n_samples']:7d}  avg reward {r['average_reward']:9.4f}  "
            f"lambda {r['lam']:.2e}  KL {r['kl']:.4f}  tr(Sigma) {r['trace_sigma']:.3e}  {r['time_s']:.2f} s"
            + ("  converged" if r["converged"] else "")
        )
        if self.params["progress_csv"]:
            path = Path(self.params["progress_csv"])
            new = not path.exists()
            with open(path, "a") as f:
                if new:
                    f.write("iteration,samples,episodes,average_reward,lambda,kl,trace_sigma,time_s,policy_id\n")
                f.write(f"{r['iteration']},{r['n_samples']},{r['episodes']},{r['average_reward']!r},{r['lam']!r},"
                        f"{r['kl']!r},{r['trace_sigma']!r},{r['time_s']:.4f},{r['policy_id']}\n")

    def _check_done(self):
        if self.session.converged and self.params["stop_when_converged"]:
            self.get_logger().info(f"converged after {self.session.iteration} iterations; learner exits")
            self.shutdown_requested = True


def main(args=None):
    return common.run_node(Learner, args)


if __name__ == "__main__":
    sys.exit(main())
