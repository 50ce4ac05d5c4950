"""The sample_collector node: records the graph's topics and writes each episode as a rosbag2
bag in MCAP storage under ``<output_dir>/<run_name>/episode_<id>/``, then announces it on
``episodes`` (dexrl_msgs/EpisodeSummary, QOS_EVENTS).

All subscriptions are ``raw=True``: the CDR bytes go straight into the bag (a few µs per
message). Only TaskState messages are decoded (episode id, end flags, reward). Episode logic and
bag writing live in :mod:`dexrl_ros.bags.recorder` / :mod:`dexrl_ros.bags.writer`.

An empty topic-name parameter disables recording of that topic (task_state cannot be disabled).

Episodes to the learner: once an episode's bag is finished, its transitions -- built from the
task states decoded while recording it (:func:`dexrl_ros.training.recorded_episodes`; the bag is
read back with :func:`dexrl_ros.training.bag_episodes` only when a task state could not be
decoded, or when republishing after a restart), the same transitions ``dexrl learn`` reads from
the bag offline -- go out as one dexrl_msgs/EpisodeSamples message on ``samples_topic`` (reliable, transient_local,
keep-last ``samples_history``; see :mod:`dexrl_ros.nodes.fleet_io`), keyed fleet-wide
``<hand>/<run>/<bag folder>`` (:mod:`dexrl_ros.fleet`). The learner reads no files. After a restart
into an existing run folder the newest ``republish_on_start`` finished bags are published again,
so a learner that missed them catches up (it skips the keys it has used).
"""

import sys
import time

from dexrl_msgs.msg import EpisodeSamples
from dexrl_ros import fleet, training
from dexrl_ros.nodes import fleet_io

from dexrl_ros.nodes.common import (QOS_EVENTS, QOS_LATCHED, QOS_SAMPLES, QOS_STREAM, TOPIC_COMMAND,
                                    TOPIC_EPISODES, TOPIC_FINGERTIPS, TOPIC_JOINT_STATES, TOPIC_POLICY, TOPIC_SAFETY,
                                    TOPIC_TACTILE, TOPIC_TASK_STATE, DexrlNode, Param, ParameterError,
                                    declare_params, run_node)

NODE_NAME = "sample_collector"
# republishing the bags on disk after a restart: at most this much work per tick (at least one
# bag), one tick per period, so that it takes at most ~1/10 of the collector's time
REPUBLISH_BUDGET_S = 0.02
REPUBLISH_PERIOD_S = 0.2

# parameter name -> (default topic, message type, latched)
TOPIC_PARAMS = {
    "tactile_topic": (TOPIC_TACTILE, "dexrl_msgs/msg/BioTacArray", False),
    "fingertips_topic": (TOPIC_FINGERTIPS, "dexrl_msgs/msg/FingertipState", False),
    "joint_states_topic": (TOPIC_JOINT_STATES, "sensor_msgs/msg/JointState", False),
    "command_topic": (TOPIC_COMMAND, "dexrl_msgs/msg/FingertipCommand", False),
    "task_state_topic": (TOPIC_TASK_STATE, "dexrl_msgs/msg/TaskState", False),
    "safety_topic": (TOPIC_SAFETY, "dexrl_msgs/msg/SafetyStatus", True),
    "policy_topic": (TOPIC_POLICY, "dexrl_msgs/msg/PolicyParams", True),
    "hand_dynamics_topic": ("hand/dynamics", "dexrl_msgs/msg/HandDynamics", True),  # dexrl_ros.sim.dynamics.TOPIC
}

PARAMS = (
    Param("output_dir", "bags", "Folder that holds the run folders.", read_only=True),
    Param("run_name", "", "Run folder name under output_dir; empty: run_<UTC timestamp>.", read_only=True),
    Param("compression", True, "zstd chunk compression of the MCAP storage (a plain .mcap either way).",
          read_only=True),
    Param("preroll_max_messages", 5000, "Messages kept while no episode is open (they go into the next "
          "episode's bag; the sensor frame of step 0 precedes its task state).", low=0, high=10_000_000,
          read_only=True),
    Param("episodes_topic", TOPIC_EPISODES, "Where finished episodes are announced.", read_only=True),
    Param("samples_topic", "episode_samples", "Where each finished episode's transitions go to the learner "
          "(dexrl_msgs/EpisodeSamples; a fleet remaps it to /fleet/episode_samples); empty: not published.",
          read_only=True),
    Param("hand", "", "This hand's name in the fleet (unique; part of every episode key); empty: the node's "
          "namespace without the leading slash, or the host name in the root namespace.", read_only=True),
    Param("samples_history", fleet.DEFAULT_COLLECTOR_HISTORY, "Episodes the samples writer keeps for late or "
          "restarted learners "
          "(transient_local keep-last depth; ~10 kB each at 100 steps).", low=1, high=100_000, read_only=True),
    Param("republish_on_start", 100, "After a restart into an existing run folder, publish the samples of its "
          "newest N finished bags again (0: none).", low=0, high=100_000, read_only=True),
) + tuple(
    Param(name, default, f"Topic recorded ({msgtype}); empty: not recorded.", read_only=True)
    for name, (default, msgtype, _) in TOPIC_PARAMS.items()
)


def _import_type(msgtype):
    import importlib

    pkg, _, name = msgtype.split("/")
    return getattr(importlib.import_module(f"{pkg}.msg"), name)


class Collector(DexrlNode):
    def __init__(self):
        super().__init__(NODE_NAME)
        from dexrl_msgs.msg import EpisodeSummary

        from dexrl_ros.bags.recorder import EpisodeRecorder
        from dexrl_ros.bags.types import msgdef, typestore

        self.p = declare_params(self, PARAMS)
        if not self.p["task_state_topic"]:
            raise ParameterError("parameter 'task_state_topic' must not be empty: episodes are cut on it")
        run = self.p["run_name"] or time.strftime("run_%Y%m%d_%H%M%S", time.gmtime())
        if "/" in run or run.startswith("."):
            raise ParameterError(f"parameter 'run_name' must be a plain folder name, got {run!r}")
        typestore()  # build the type definitions now, not in the first callback
        self._Summary = EpisodeSummary
        topics, latched, wanted = {}, [], []
        task_topic = None
        for pname, (_, msgtype, is_latched) in TOPIC_PARAMS.items():
            if not self.p[pname]:
                continue
            msgdef(msgtype)
            topic = self.resolve_topic_name(self.p[pname])  # fully qualified (namespace, remapping)
            topics[topic] = msgtype
            wanted.append((topic, msgtype, is_latched))
            if is_latched:
                latched.append(topic)
            if pname == "task_state_topic":
                task_topic = topic
        self.run_dir = f"{self.p['output_dir']}/{run}"
        try:
            self.hand = fleet.check_hand(self.p["hand"]) if self.p["hand"] else fleet.hand_name(self.get_namespace())
        except ValueError as exc:
            raise ParameterError(f"parameter 'hand': {exc}") from None
        try:  # the learner refuses keys with other characters (fleet.decode): refuse them here, at start
            fleet.check_key(f"{self.hand}/{run}/episode_000000")
        except ValueError as exc:
            raise ParameterError(f"parameter 'run_name' {run!r}: episode keys would be unusable: {exc}") from None
        # the QoS each topic is subscribed with (= what the graph's publishers offer): recorded
        # in the bags as the topic's offered_qos_profiles
        qos = {topic: QOS_LATCHED if is_latched else (QOS_SAMPLES if topic == task_topic else QOS_STREAM)
               for topic, _, is_latched in wanted}
        self.recorder = EpisodeRecorder(self.run_dir, topics, task_topic, latched_topics=latched,
                                        compress=self.p["compression"],
                                        preroll_max=self.p["preroll_max_messages"],
                                        clock=self._now_ns if self._sim_time() else time.time_ns,
                                        custom_data={"dexrl.run": run, "dexrl.hand": self.hand}, qos=qos,
                                        key_prefix=f"{self.hand}/{run}")
        self.cb_ns = 0
        self.closed = False  # close() ran: record nothing more (run_node spins a little after it)
        self.announce_ns = 0  # of cb_ns: announcing finished episodes (their samples included)
        self.subs = [
            self.create_subscription(_import_type(msgtype), topic, self._make_callback(topic), qos[topic], raw=True)
            for topic, msgtype, is_latched in wanted
        ]
        self.pub = self.create_publisher(EpisodeSummary, self.p["episodes_topic"], QOS_EVENTS)
        self.pub_samples = None
        self.samples_ns = 0  # time spent rebuilding and publishing episode samples
        self.samples_sent = 0
        if self.p["samples_topic"]:
            self.pub_samples = self.create_publisher(EpisodeSamples, self.p["samples_topic"],
                                                     fleet_io.samples_qos(self.p["samples_history"]))
        self._announce_newest_on_disk()
        self._republish = self._bags_to_republish()
        # None: nothing to republish; else cancelled once the last bag is out
        self._republish_timer = (self.create_timer(REPUBLISH_PERIOD_S, self._on_republish) if self._republish
                                 else None)
        self.get_logger().info(f"recording {len(topics)} topics into {self.run_dir}/ "
                               f"(episodes cut on {task_topic}); hand '{self.hand}'"
                               + (f", episode samples on {self.pub_samples.topic_name}" if self.pub_samples else ""))

    def _sim_time(self):
        try:
            return bool(self.get_parameter("use_sim_time").value)
        except Exception:
            return False

    def _now_ns(self):  # ~11 us with rclpy; only used on sim time (wall time: time.time_ns)
        return self.get_clock().now().nanoseconds

    def _make_callback(self, topic):
        def callback(data):
            if self.closed:
                return  # a message delivered after close() would open an episode nobody finishes
            t0 = time.perf_counter_ns()
            try:
                done = self.recorder.on_message(topic, data)
            except Exception as exc:  # a failing disk must not kill the graph's recorder silently
                self.get_logger().error(f"cannot record a message on {topic}: {exc}")
                return
            t1 = time.perf_counter_ns()
            for summary in done:
                self._announce(summary)
            t2 = time.perf_counter_ns()
            self.cb_ns += t2 - t0
            self.announce_ns += t2 - t1

        return callback

    def _announce_newest_on_disk(self):
        """After a restart into an existing run folder, announce its newest finished episode again:
        a restarted executor continues its episode ids after it (reused ids would be refused, the
        collector never overwrites a finished bag). A learner skips an episode it has used."""
        from dexrl_ros.bags.recorder import EpisodeSummary as Summary

        on_disk = self.recorder.on_disk_at_start
        if on_disk:
            eid = max(on_disk)
            self._announce(Summary(eid, 0, 0.0, 6, "on disk before this collector started", "", str(on_disk[eid])))

    def _bags_to_republish(self):
        n = self.p["republish_on_start"]
        if self.pub_samples is None or not n:
            return []
        on_disk = self.recorder.on_disk_at_start
        return [on_disk[eid] for eid in sorted(on_disk)[-n:]]

    def _on_republish(self):
        """Old bags within a time budget per tick, so that recording goes on meanwhile: the
        subscriptions share this executor, and a tick that ran back to back with the next one
        (five bags of ~20 ms every 50 ms) let their queues overflow, so that no episode of the
        restarted graph was complete for the first ~18 s after a restart into 826 bags."""
        t_end = time.perf_counter() + REPUBLISH_BUDGET_S
        while time.perf_counter() < t_end:
            if not self._republish:
                self._republish_timer.cancel()
                self.get_logger().info(f"samples of the finished bags on disk published again "
                                       f"({self.samples_sent} episodes)")
                return
            bag = self._republish.pop(0)
            # the key the bag carries; a bag written before keys existed gets this hand's
            key = training.bag_fleet_key(bag) or f"{self.recorder.key_prefix}/{bag.name}"
            self._publish_samples(str(bag), key)

    def _publish_samples(self, bag_path, key="", task_states=None):
        """The finished bag's transitions as ``dexrl learn`` reads them, published: from the task
        states decoded while recording (``task_states``), else read back from the bag."""
        from dexrl_ros.bags.reader import Report

        if self.pub_samples is None:
            return
        t0 = time.perf_counter_ns()
        report = Report()
        try:
            if task_states is not None and key:
                eps = training.recorded_episodes(bag_path, key, task_states)
            else:
                eps = list(training.bag_episodes(bag_path, report, self.p["task_state_topic"] or "task_state",
                                                 key=key or None))
        except Exception as exc:
            self.get_logger().error(f"cannot rebuild the transitions of {bag_path} for the learner: {exc}")
            return
        for _, _, t in eps:
            report.warnings.extend(w for w in t.warnings if w not in report.warnings)
        for w in report.warnings:
            self.get_logger().warning(f"{bag_path}: {w}")
        for k, trans, t in eps:
            info = t.episodes[0] if t.episodes else None
            ep = fleet.FleetEpisode(k, self.hand, info.episode_id if info else 0, trans, t.policy_ids,
                                    info.task_states if info else 0, info.episode_return if info else 0.0,
                                    info.reason if info else 0, info.reason_text if info else "", str(bag_path))
            try:
                self.pub_samples.publish(fleet_io.to_msg(ep, self.get_clock().now().to_msg()))
                self.samples_sent += 1
            except Exception as exc:  # context already shut down (SIGTERM)
                self.get_logger().warning(f"samples of {k} not published: {exc}")
        self.samples_ns += time.perf_counter_ns() - t0

    def _announce(self, s):
        if s.bag_path and s.steps:
            self._publish_samples(s.bag_path, s.key, s.task_states)
        m = self._Summary()
        m.header.stamp = self.get_clock().now().to_msg()
        m.episode_id = int(s.episode_id)
        m.steps = int(s.steps)
        m.episode_return = float(s.episode_return)
        m.reason = int(s.reason)
        m.reason_text = s.reason_text
        m.policy_id = s.policy_id
        m.bag_path = s.bag_path
        try:
            self.pub.publish(m)
        except Exception as exc:  # context already shut down (SIGTERM)
            self.get_logger().warning(f"episode {s.episode_id} finished but not announced: {exc}")
        self.get_logger().info(f"episode {s.episode_id}: {s.steps} steps, return {s.episode_return:.3f}, "
                               f"end {s.reason_text} -> {s.bag_path}")

    def close(self):
        if self.closed:
            return
        rec = self.recorder
        self.closed = True
        for sub in self.subs:  # no message may reach the recorder after it closed (a .partial was left)
            self.destroy_subscription(sub)
        self.subs = []
        io_in_callbacks = rec.episode_io_ns
        try:
            s = rec.close()
        except Exception as exc:
            self.get_logger().error(f"cannot finish the open episode: {exc}")
            s = None
        if s is not None:
            self._announce(s)
        n = rec.stats["received"]
        if n:
            eps = max(1, rec.stats["episodes"])
            self.get_logger().info(
                f"{n} messages received, {rec.stats['written']} written, {rec.stats['episodes']} episodes; "
                f"{(self.cb_ns - io_in_callbacks - self.announce_ns) / n / 1e3:.1f} us/message in callbacks "
                f"({rec.write_ns / max(1, rec.stats['written']) / 1e3:.1f} us of it in bag writes), "
                f"{rec.episode_io_ns / eps / 1e6:.1f} ms per episode to open+finish its bag, "
                f"{self.samples_ns / max(1, self.samples_sent) / 1e6:.1f} ms to publish its samples "
                f"({self.samples_sent} published)")


def main(args=None):
    return run_node(lambda: Collector(), args)


if __name__ == "__main__":
    sys.exit(main())
