"""learner: policy iteration (LSTD + AC-REPS) on the episodes the hands' sample collectors finished.

Each finished episode arrives over DDS as one dexrl_msgs/EpisodeSamples message on
``samples_topic`` (``episode_samples``; ``/fleet/episode_samples`` in a fleet): its transitions
(s, a, r, s', a') and the policy that chose each action, built by the collector from the task
states it decoded while recording the episode's bag (:func:`dexrl_ros.training.recorded_episodes`;
the bag is read back with :func:`dexrl_ros.training.bag_episodes` only when a task state could
not be decoded) -- the same transitions ``dexrl learn`` reads from the bag offline. The learner
reads no files of the hands. It adds each episode whole to a
:class:`dexrl_ros.training.LearnerSession`, at most once per fleet-wide key
(``<hand>/<run>/<bag>``), and whenever ``samples_per_iteration`` new samples drawn from the current
policy are in (``reps_samples: current``; older samples go to LSTD only) it runs one
policy-iteration step, publishes the new policy on ``policy`` (transient_local), the progress on
``learner/progress`` and as one log line, and writes the checkpoint atomically (it lists the
episode keys in the order used: ``dexrl learn --order`` replays it).

On start it resumes from ``checkpoint`` if that file exists (``resume``), else it publishes the
initial policy N(0, Sigma_0). The samples subscription is transient_local: a learner that starts
late or restarts receives each collector's recent history and skips the keys it has used. With
``stop_when_converged`` it exits (code 0) once tr(Sigma) is below the tolerance or the iteration
cap is reached; the launcher then shuts the graph down.

Publisher integrity: samples are taken only while every publisher of ``samples_topic`` is one of
``samples_publishers`` (by default any node named ``sample_collector``, in any namespace;
:mod:`dexrl_ros.integrity`). While another node publishes there the learner has no subscription
and logs that node's name; once it is gone the learner subscribes again, and the collectors'
transient_local histories bring the episodes it missed meanwhile (those of the newest 1000 per
collector; older ones stay in the bags).

``offline_bags`` (paths of bags or run folders) are learned from at start, before live episodes.
A malformed samples message (sizes, dimensions, non-finite values, actions outside the learner's
bounds, states far outside its feature grid, too large) is rejected with a logged reason naming
the field (and the row and value); nothing of it is added and the learner goes on. An iteration
that fails keeps nothing of the episode that completed its batch (logged as not used).
"""

import sys
import time
from pathlib import Path

from dexrl_msgs.msg import EpisodeSamples, LearnerProgress, PolicyParams
from dexrl_ros import blas, fleet, training
from dexrl_ros.fileio import write_json_atomic
from dexrl_ros.nodes import common, fleet_io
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
    Param("run_id", "run", "Prefix of the run id of a fresh session: <run_id>-<time+random suffix>, its policies "
          "<run id>/it<k>; a resumed session keeps its checkpoint's run id.", read_only=True),
    Param("offline_bags", [""], "Bags or run folders to learn from at start ([''] : none).", read_only=True),
    Param("stop_when_converged", True, "Exit once converged (tr(Sigma) < tolerance or iteration cap)."),
    Param("policy_out", "", "If set, the newest policy is also written to this JSON file (atomically).",
          read_only=True),
    Param("progress_csv", "", "If set, one CSV line per iteration is appended to this file.", read_only=True),
    Param("episodes_csv", "", "If set, one CSV line per episode used (time, key, hand, samples, of which drawn "
          "from the current policy, iteration) is appended to this file.", read_only=True),
    Param("samples_topic", "episode_samples", "Finished episodes' transitions (dexrl_msgs/EpisodeSamples) from "
          "the collectors.", read_only=True),
    Param("samples_publishers", ["/*/sample_collector", "/sample_collector"], "Nodes allowed to publish on "
          "samples_topic (absolute names or fnmatch patterns): while any other node publishes there, the "
          "learner takes no samples; once it is gone it subscribes again and receives the collectors' "
          "histories (docs/graph.md 'Fleet').", read_only=True),
    Param("samples_history", 0, "Depth of the samples reader (transient_local keep-last): room for the "
          "histories of all hands at once when the learner (re)starts (~9.1 kB per 100-step episode); 0: "
          f"{fleet.DEFAULT_LEARNER_HISTORY}, and in a fleet launch hands x the collectors' samples_history "
          f"(at most {fleet.MAX_LEARNER_HISTORY}).", 0, 1_000_000, read_only=True),
    Param("max_episode_bytes", 16_000_000, "Samples messages larger than this are rejected before decoding.",
          1000, 2**31 - 1, read_only=True),
    Param("blas_threads", 1, "BLAS threads while episodes are added (more only spin: docs/graph.md 'Fleet'); "
          "0: the library's default.", 0, 256, read_only=True),
    Param("iterate_threads", 0, "BLAS threads for an iteration's solves; 0: the library's default (one per core).",
          0, 256, read_only=True),
    Param("reps_samples", "current", "Samples AC-REPS uses: 'current' -- drawn from the current policy (older "
          "ones go to LSTD only); 'all' -- every new sample.", choices=training.REPS_SAMPLES, read_only=True),
)


class Learner(common.DexrlNode):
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
        if p["resume"] and ckpt.exists():
            try:
                self.session = training.LearnerSession.load(ckpt)
            except training.CheckpointError as exc:
                raise common.ParameterError(f"cannot resume: {exc} (move it away or set resume:=false)") from None
            self.get_logger().info(f"resumed from {ckpt}: iteration {self.session.iteration}, "
                                   f"{self.session.pi.n_samples} samples, {len(self.session.consumed)} episodes, "
                                   f"run id {self.session.run_id}")
            ignored = training.ignored_on_resume(self.session, cfg, spi, p["run_id"], p["reps_samples"])
            if ignored:
                self.get_logger().warning(
                    f"resumed from {ckpt}: these settings (parameters, {p['learning_config'] or 'learning.yaml'} "
                    f"section {p['section']}) differ from the checkpoint's and are ignored: " + "; ".join(ignored)
                    + " (resume:=false to start afresh with them)")
        else:
            # a run id of its own: policies of an earlier session under the same run_id (whose
            # episodes may still be in the collectors' histories) are not this session's
            self.session = training.LearnerSession(cfg, spi, training.unique_run_id(p["run_id"]), p["reps_samples"],
                                                   run_base=p["run_id"])
        self.session.around_iterate = blas.setup(p["blas_threads"], p["iterate_threads"])
        self.ckpt = ckpt
        self.unsaved = False  # episodes added since the last checkpoint
        self.rejected = 0
        self.by_hand = {}  # hand -> episodes used
        self.pub_policy = self.create_publisher(PolicyParams, common.TOPIC_POLICY, common.QOS_LATCHED)
        self.pub_progress = self.create_publisher(LearnerProgress, common.TOPIC_PROGRESS, common.QOS_EVENTS)
        self._publish_policy()
        for path in [x for x in p["offline_bags"] if x]:
            self._learn_offline(path)
        # the samples are taken only while every publisher of the topic is an expected collector:
        # the subscription is made after the first check, dropped while a foreign publisher is there
        # and made again once it is gone (its transient_local history then arrives again)
        self.sub = None
        self.blocked = None  # why samples are not taken, or None
        self.guard = common.PublisherGuard(self, {p["samples_topic"]: p["samples_publishers"]}, self._on_publishers)
        self.get_logger().info(
            f"learner up: {self.session.samples_per_iteration} samples per iteration, "
            f"iteration {self.session.iteration}, checkpoint {ckpt}, "
            f"episodes from {self.resolve_topic_name(p['samples_topic'])}"
        )
        self._check_done()

    def _on_publishers(self, topic, ok, text):
        if not ok:
            self.blocked = text
            if self.sub is not None:
                self.destroy_subscription(self.sub)
                self.sub = None
            self.get_logger().error(f"{text}: no samples are taken while it is there")
            return
        if self.sub is None:
            p = self.params
            self.sub = self.create_subscription(
                EpisodeSamples, p["samples_topic"], self._on_samples,
                fleet_io.samples_qos(p["samples_history"] or fleet.DEFAULT_LEARNER_HISTORY), raw=True)
            if self.blocked:
                self.get_logger().info(f"{topic}: only expected publishers again; subscribed again (the "
                                       "collectors' histories arrive again, episodes already used are skipped)")
            self.blocked = None

    def _publish_policy(self):
        policy = self.session.policy
        self.pub_policy.publish(policy_to_msg(policy.to_dict(), self.get_clock().now().to_msg()))
        if self.params["policy_out"]:
            write_json_atomic(self.params["policy_out"], policy.to_dict())

    def _learn_offline(self, path):
        from dexrl_ros.bags.reader import Report

        report = Report()
        try:
            for key, trans, t in training.bag_episodes(path, report):
                self._add(key, trans, t.policy_ids, fleet.digest(trans, t.policy_ids))
        except Exception as exc:  # unreadable bag: report it, keep learning from the others
            self.get_logger().error(f"offline bags: cannot read {path}: {exc}")
        for w in report.warnings:
            self.get_logger().warning(w)
        if report.dropped:
            self.get_logger().warning(f"offline bags: dropped samples: {dict(report.dropped)}")

    def _on_samples(self, data):
        if self.session.converged:
            return
        try:
            ep = fleet_io.from_bytes(data, self.params["max_episode_bytes"])
        except fleet.EpisodeSamplesError as exc:
            self._reject(f"rejected an episode samples message ({self.rejected + 1} so far): {exc}")
            return
        stale0, iteration = self.session.stale_samples, self.session.iteration
        if self._add(ep.key, ep.transitions, ep.policy_ids, fleet.digest(ep.transitions, ep.policy_ids)):
            self.by_hand[ep.hand] = self.by_hand.get(ep.hand, 0) + 1
            if self.params["episodes_csv"]:
                self._episode_line(ep, ep.n - (self.session.stale_samples - stale0), iteration)
        self._check_done()

    def _episode_line(self, ep, current, iteration):
        path = Path(self.params["episodes_csv"])
        new = not path.exists()
        with open(path, "a") as f:
            if new:
                f.write("time,key,hand,samples,current_samples,iteration\n")
            f.write(f"{time.time():.3f},{ep.key},{ep.hand},{ep.n},{current},{iteration}\n")

    def _add(self, key, trans, policy_ids=None, digest=None):
        """Add one episode; True when it was new and used (a repeat is skipped, a bad one logged)."""
        t0 = time.perf_counter()
        before = len(self.session.consumed)
        try:
            done = self.session.add_episode(key, trans, policy_ids, digest)
        except ValueError as exc:  # values out of range, wrong shapes, a key conflict, a failed
            # iteration (rolled back): this episode only, nothing of it was added
            self._reject(f"episode {key} not used: {exc}")
            return False
        added = len(self.session.consumed) > before
        self.unsaved = self.unsaved or added
        for report, _policy in done:
            self.session.save(self.ckpt)
            self.unsaved = False
            self._publish_policy()
            report["time_s"] = time.perf_counter() - t0
            self._progress(report)
        return added

    def _reject(self, text):
        self.rejected += 1
        if self.rejected <= 20 or self.rejected % 100 == 0:  # every reason named, a flood bounded
            self.get_logger().error(text)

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

    def close(self):
        """On a clean shutdown, checkpoint the episodes added since the last iteration too."""
        if self.unsaved:
            try:
                self.session.save(self.ckpt)
            except OSError as exc:
                self.get_logger().error(f"cannot write the checkpoint {self.ckpt}: {exc}")
        s = self.session
        hands = ", ".join(f"{h} {n}" for h, n in sorted(self.by_hand.items())) or "none live"
        self.get_logger().info(f"{len(s.consumed)} episodes used ({hands}), {s.skipped} repeats skipped, "
                               f"{s.stale_samples} samples of an older policy (LSTD only), "
                               f"{self.rejected} rejected")

    def _check_done(self):
        if self.session.converged and self.params["stop_when_converged"]:
            self.get_logger().info(f"converged after {self.session.iteration} iterations; learner exits")
            self.request_shutdown()


def main(args=None):
    return common.run_node(Learner, args)


if __name__ == "__main__":
    sys.exit(main())
