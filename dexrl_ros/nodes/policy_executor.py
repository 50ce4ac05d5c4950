"""policy_executor: runs the Gaussian policy on the hand, one action per sensor frame.

Receives ``policy`` (PolicyParams, transient_local: the latest policy arrives on start) and
rebuilds the policy from it alone; a malformed or unsafe one (wrong dimensions, non-finite,
Sigma not positive definite, features of the wrong dimension) is rejected with a logged reason
and the old policy stays in force. For every sensor frame (``tactile`` + ``fingertips`` with the
same seq) it computes the task state and reward with :mod:`dexrl_ros.sim.task`, publishes
``task_state`` samples, and sends ``command`` (sampled action, or the mean when ``explore`` is
false). Episodes of ``episode_steps`` actions; between them it calls ``hand/reset`` and, when
the safety monitor is stopped and ``auto_reset_safety`` is set, ``safety/reset``. The context
dx_d is the live parameter ``dx_desired``, or sampled per episode (``sample_dx_desired``).

The episode logic is :class:`dexrl_ros.execution.EpisodeRunner`, the reset handshake and the
choice of frames to act on are :mod:`dexrl_ros.handshake` (all without ROS); frames go through the
one converter :mod:`dexrl_ros.frames`. A frame with an odd counter is ignored (it cannot stall
the graph: a running episode without a usable frame for ``frame_timeout`` is ended and reset);
buffers of unpaired frame parts are bounded. Publishers of ``tactile``, ``fingertips``,
``safety/status`` and ``policy`` are checked: a foreign one is named in the log, and while one
is on ``policy`` no new policy is taken.
"""

import collections
import sys
import time

import numpy as np
from rclpy.serialization import deserialize_message
from std_srvs.srv import Trigger

from dexrl_msgs.msg import (BioTacArray, EpisodeSummary, FingertipCommand, FingertipState, LearnerProgress,
                            PolicyParams, SafetyStatus, TaskState)
from dexrl_msgs.srv import ResetEpisode
from dexrl_ros import cdr_peek, frames
from dexrl_ros.execution import EpisodeRunner
from dexrl_ros.fileio import EpisodeIdError, EpisodeIdRecord
from dexrl_ros.handshake import FrameGate, ResetHandshake
from dexrl_ros.learning.policy import GaussianPolicy
from dexrl_ros.nodes import common
from dexrl_ros.nodes.common import Param
from dexrl_ros.nodes.convert import msg_to_policy_dict
from dexrl_ros.sim.config import load_config

#: the largest policy the executor takes (features): a bigger FeatureSpec is refused before any
#: array of its size is allocated (the thesis's grid has 75 state features)
MAX_POLICY_FEATURES = 10_000
#: a reset or safety-reset call unanswered this long [s] is given up and retried: a request to a
#: server that died (kill -9 of the driver or the monitor) is never answered
CALL_TIMEOUT = 2.0
#: this many hand resets unanswered in a row (about 20 s) is reported as an error, and again every
#: as many more: the driver's service is matched but its replies do not arrive (a half-open DDS
#: connection after kill -9s, docs/faults.md "Known limits", which a restart of this node cleared)
UNANSWERED_RESETS_ERROR = 10

PARAMS = (
    Param("task_config", "", "Path of a sim.yaml whose 'task' and 'biotac' sections define the task; "
          "empty: the package defaults.", read_only=True),
    Param("episode_steps", 100, "Actions per episode.", 1, 100000),
    Param("episodes", 0, "Stop after this many episodes (0: run until shut down).", 0, 10**9),
    Param("explore", True, "Sample actions from the policy (true) or take its mean (false)."),
    Param("dx_desired", 0.0, "Context dx_d [m] when not sampled per episode (live).", -0.05, 0.05),
    Param("sample_dx_desired", False, "Sample dx_d per episode from the task's dx_desired_range."),
    Param("seed", 0, "Seed of the action sampling and context sampling.", 0, 2**31 - 1, read_only=True),
    Param("reset_seed", -1, "Seed passed to each hand reset is reset_seed + episode id (-1: none).", -1, 2**31 - 1),
    Param("auto_reset_safety", True, "After an episode reset, ask the safety monitor to clear its stop."),
    Param("require_policy_dims", [3, 2], "Expected (state dim, action dim) of a received policy.", length=2,
          read_only=True),
    Param("reset_retry", 0.2, "Retry period of a failed or unanswered reset [s].", 0.01, 10.0),
    Param("samples_per_policy", 0, "After this many samples under one policy, wait for the learner's next policy "
          "before the next episode (the thesis's collect -> evaluate -> improve cycle); 0: never wait. "
          "Set it to the learner's samples_per_iteration.", 0, 10**8),
    Param("episode_id_file", "bags/policy_executor_episode_id.json",
          "Record of the last episode id started (written atomically before each episode); a restarted "
          "executor continues after it, so no id is ever used twice. Empty: keep none (ids start at 1).",
          read_only=True),
    Param("policy_wait_timeout", 60.0, "Go on with the current policy after waiting this long for a new one [s].",
          0.1, 86400.0),
    Param("frame_timeout", 2.0, "End and reset a running episode that got no usable frame for this long [s].",
          0.1, 600.0, read_only=True),
    common.PUBLISHER_CHECK_PARAM,
    Param("sensor_publishers", ["hand_driver"], "Nodes allowed to publish tactile and fingertips.", read_only=True),
    Param("status_publishers", ["safety_monitor"], "Nodes allowed to publish safety/status.", read_only=True),
    Param("policy_publishers", ["learner"], "Nodes allowed to publish policy (absolute, e.g. /learner, when the "
          "learner runs outside this namespace).", read_only=True),
)


class PolicyExecutor(common.DexrlNode):
    def __init__(self):
        super().__init__("policy_executor")
        p = self.params = common.declare_params(self, PARAMS)
        common.live_params(self, PARAMS, p, self._on_param)
        try:
            self.task_cfg = load_config(p["task_config"] or None)
        except (ValueError, OSError) as exc:
            raise common.ParameterError(f"task_config: {exc}") from None
        self.runner = EpisodeRunner(self.task_cfg, p["episode_steps"], p["explore"], p["seed"], p["dx_desired"],
                                    p["sample_dx_desired"])
        try:
            self.id_record = EpisodeIdRecord(p["episode_id_file"])
            self.id_record.store(self.id_record.last)  # fail now, not at the first episode, if it cannot be written
        except (EpisodeIdError, OSError) as exc:
            raise common.ParameterError(f"episode_id_file: {exc}") from None
        self.episode_id = self.id_record.last  # the next episode is last + 1
        self.episodes_done = 0
        self.safety = None  # newest SafetyStatus
        self.pairs = frames.FramePairs(capacity=64)  # tactile / fingertips messages waiting for their other half
        self.ready = collections.deque(maxlen=4)  # complete frames that arrived while no episode ran
        self.frames = FrameGate(frame_timeout=p["frame_timeout"])
        self.handshake = ResetHandshake(CALL_TIMEOUT, p["auto_reset_safety"])
        self.reset_future = None
        self.safety_future = None
        self.rejected = 0
        self.samples_not_sent = 0
        self.samples_under_policy = 0
        self.waiting_since = None  # monotonic time since when the executor waits for a new policy
        self.learner_converged = False
        # policies are taken only while the publisher check of `policy` is clear ('' ) -- not before its
        # first look-up either; when it clears, the subscription is made anew, so that the latched
        # policy of the expected learner is delivered again (transient_local)
        self.foreign_policy = "publishers of policy not checked yet"
        # second guard against reused ids (an executor without an id file, or a fresh file on another
        # machine): ids also continue after the newest episode the collector announced (its
        # transient_local history)
        self.max_announced = -1

        self.pub_state = self.create_publisher(TaskState, common.TOPIC_TASK_STATE, common.QOS_SAMPLES)
        self.pub_cmd = self.create_publisher(FingertipCommand, common.TOPIC_COMMAND, common.QOS_STREAM)
        self.sub_policy = self.create_subscription(PolicyParams, common.TOPIC_POLICY, self._on_policy,
                                                   common.QOS_LATCHED)
        self.create_subscription(LearnerProgress, common.TOPIC_PROGRESS, self._on_progress, common.QOS_EVENTS)
        self.create_subscription(EpisodeSummary, common.TOPIC_EPISODES, self._on_announced, common.QOS_EVENTS)
        self.create_subscription(SafetyStatus, common.TOPIC_SAFETY, self._on_safety, common.QOS_LATCHED)
        self.create_subscription(BioTacArray, common.TOPIC_TACTILE, self._on_tactile, common.QOS_STREAM, raw=True)
        self.create_subscription(FingertipState, common.TOPIC_FINGERTIPS, self._on_tips, common.QOS_STREAM)
        self.cli_reset = self.create_client(ResetEpisode, common.SRV_HAND_RESET)
        self.cli_safety = self.create_client(Trigger, common.SRV_SAFETY_RESET)
        self.guard = common.PublisherGuard(
            self, {common.TOPIC_TACTILE: p["sensor_publishers"], common.TOPIC_FINGERTIPS: p["sensor_publishers"],
                   common.TOPIC_SAFETY: p["status_publishers"], common.TOPIC_POLICY: p["policy_publishers"]},
            self._on_publishers)
        self.create_timer(p["reset_retry"], self._on_timer)
        self.get_logger().info("policy executor up; waiting for a policy and the hand")

    # -- parameters ----------------------------------------------------------------------------
    def _on_param(self, name, value):
        if name == "dx_desired":
            self.runner.fixed_dx_desired = value
            if not self.runner.sample_ctx:
                self.runner.dx_desired = value  # takes effect on the next step
        elif name == "sample_dx_desired":
            self.runner.sample_ctx = value
        elif name == "explore":
            self.runner.explore = value
        elif name == "episode_steps":
            self.runner.episode_steps = value
        elif name == "auto_reset_safety":
            self.handshake.auto_reset_safety = value

    def _on_publishers(self, topic, ok, text):
        if not ok:
            self.get_logger().error(text)
        if topic == common.TOPIC_POLICY:
            was = self.foreign_policy
            self.foreign_policy = "" if ok or self.params["publisher_check"] != "enforce" else text
            if was and not self.foreign_policy:
                self.destroy_subscription(self.sub_policy)
                self.sub_policy = self.create_subscription(PolicyParams, common.TOPIC_POLICY, self._on_policy,
                                                           common.QOS_LATCHED)

    # -- policy --------------------------------------------------------------------------------
    def _on_policy(self, msg):
        if self.foreign_policy:
            self.get_logger().warning(f"policy '{msg.policy_id}' not taken while {self.foreign_policy}",
                                      throttle_duration_sec=5.0)
            return
        try:
            d = msg_to_policy_dict(msg)
            policy = GaussianPolicy.from_dict(d, max_features=MAX_POLICY_FEATURES)
            ds, da = self.params["require_policy_dims"]
            if policy.features.dim != ds or policy.action_dim != da:
                raise ValueError(f"policy has state dim {policy.features.dim} and action dim "
                                 f"{policy.action_dim}, the task needs {ds} and {da}")
            bound = float(self.task_cfg["task"]["action_bound"])
            if np.any(policy.action_low < -bound - 1e-12) or np.any(policy.action_high > bound + 1e-12):
                # its (clipped) actions could leave the task's action box: every such command trips the monitor
                raise ValueError(f"policy action bounds {policy.action_low.tolist()}..{policy.action_high.tolist()} "
                                 f"exceed the task's +-{bound:g}")
        except Exception as exc:  # any malformed policy: keep the old one
            self.rejected += 1
            old = self.runner.policy.policy_id if self.runner.policy is not None else None
            self.get_logger().error(f"rejected policy '{msg.policy_id}' (iteration {msg.iteration}): {exc}; "
                                    f"keeping '{old}'")
            return
        first = self.runner.policy is None
        self.runner.set_policy(policy)
        self.samples_under_policy = 0
        self.get_logger().info(f"policy '{policy.policy_id}' (iteration {policy.iteration}, "
                               f"tr(Sigma)={policy.trace_sigma():.3g}) in force")
        if first or self.waiting_since is not None:
            self.waiting_since = None
            self._begin_reset()

    def _on_announced(self, msg):
        self.max_announced = max(self.max_announced, int(msg.episode_id))

    def _on_progress(self, msg):
        if msg.converged:
            self.learner_converged = True
            if self.waiting_since is not None:
                self.waiting_since = None
                self._begin_reset()

    def _status(self):
        st = self.safety
        return (bool(st.stopped), int(st.judged_seq)) if st is not None else (False, -1)

    def _on_safety(self, msg):
        self.safety = msg
        self._act(self.handshake.on_status(*self._status(), time.monotonic()))

    # -- frames --------------------------------------------------------------------------------
    def _on_tactile(self, raw):
        """Taken raw: while an episode runs, a frame no newer than the last one stepped on (the
        frame gate ignores it anyway: a re-send, or a flood of old frames) is dropped without being
        decoded (:mod:`dexrl_ros.cdr_peek`, a pre-filter only; docs/faults.md, "Floods")."""
        pk = cdr_peek.peek_tactile(raw)
        last = self.frames.last
        if (pk is not None and last is not None and pk.seq <= last and self.runner.active
                and not self.handshake.active):
            return
        try:
            msg = deserialize_message(raw, BioTacArray)
        except Exception as exc:  # bytes that do not decode as a BioTacArray
            self.get_logger().error(f"tactile message does not decode: {exc}", throttle_duration_sec=5.0)
            return
        self._on_part("tactile", msg)

    def _on_tips(self, msg):
        self._on_part("tips", msg)

    def _on_part(self, kind, msg):
        try:
            seq = int(msg.seq)
        except (TypeError, ValueError):
            return
        pair = self.pairs.add(kind, seq, msg)
        if pair is None:
            return
        if self.handshake.active or not self.runner.active:
            self.ready.append((seq, pair))  # it may become step 0 of the next episode
            return
        self._step(seq, *pair)

    def _step(self, seq, tac, tips):
        if not self.frames.accept(seq, time.monotonic()):
            return  # old, re-sent, or an implausible counter
        st = self.safety
        stopped = bool(st is not None and st.stopped)
        res = self.runner.on_messages(tac, tips, stopped, st.reason_text if stopped else "")
        if res.error:
            self.get_logger().error(f"frame {seq} unusable, ending the episode: {res.error}")
        self.samples_under_policy += sum(1 for s in res.samples if not (s.terminal or s.truncated))
        if res.action is not None:
            cmd = FingertipCommand(seq=seq, episode_id=self.runner.episode_id, step=self.runner.step - 1,
                                   mode=FingertipCommand.MODE_RELATIVE)
            cmd.header.stamp = tac.header.stamp
            cmd.delta = res.action.astype(float)
            self.pub_cmd.publish(cmd)
        for s in res.samples:
            self._publish_sample(s, tac.header.stamp)
        if res.episode_over:
            self._episode_over()

    def _publish_sample(self, s, stamp=None):
        m = TaskState(seq=s.seq, episode_id=s.episode_id, step=s.step, dx_desired=s.dx_desired, reward=s.reward,
                      terminal=s.terminal, truncated=s.truncated, reason=s.reason, reason_text=s.reason_text,
                      policy_id=s.policy_id)
        if stamp is not None:
            m.header.stamp = stamp
        m.state_raw = np.asarray(s.state_raw, float)
        m.state = np.asarray(s.state, float)
        m.action = np.asarray(s.action, float)
        try:
            self.pub_state.publish(m)
        except Exception as exc:  # rclpy RCLError: a KEEP_ALL reader that died (kill -9) blocks, then fails
            self.samples_not_sent += 1
            self.get_logger().error(f"task state of step {s.step} not sent ({self.samples_not_sent} so far): "
                                    f"{str(exc).splitlines()[0]}", throttle_duration_sec=1.0)

    # -- episodes ------------------------------------------------------------------------------
    def _episode_over(self):
        self.episodes_done += 1
        n = self.params["episodes"]
        if n and self.episodes_done >= n:
            self.get_logger().info(f"{self.episodes_done} episodes done; stopping")
            self.request_shutdown()
            return
        spp = self.params["samples_per_policy"]
        if spp and self.samples_under_policy >= spp and not self.learner_converged:
            self.waiting_since = time.monotonic()
            self.get_logger().info(f"{self.samples_under_policy} samples under '{self.runner.policy.policy_id}': "
                                   "waiting for the learner's next policy")
            return
        self._begin_reset()

    def _begin_reset(self):
        if self.handshake.active:
            return
        self.episode_id += 1
        self._act(self.handshake.begin(time.monotonic()))

    def _act(self, actions):
        for a in actions:
            if a == "call_hand":
                self._send_reset()
            elif a == "call_safety":
                self._send_safety_reset()
            elif a == "drop_hand":
                self._drop(self.cli_reset, self.reset_future, "hand reset")
                self.reset_future = None
                n = self.handshake.hand_unanswered
                if n % UNANSWERED_RESETS_ERROR == 0:
                    self.get_logger().error(
                        f"hand reset: {n} calls in a row got no answer although {self.cli_reset.service_name} is "
                        "matched: the connection to the driver looks half open (docs/faults.md, 'Known limits'); "
                        "the hand stays idle; restarting this node cleared it")
            elif a == "drop_safety":
                self._drop(self.cli_safety, self.safety_future, "safety reset")
                self.safety_future = None
            elif a == "start":
                self._start()

    def _drop(self, client, fut, what):
        if fut is not None:
            client.remove_pending_request(fut)  # a late answer is dropped, not handled twice
        self.get_logger().warning(f"{what}: no answer in time; retrying")

    def _send_reset(self):
        if not self.cli_reset.service_is_ready():
            self.handshake.hand_call_failed()  # the timer retries
            return
        seed = self.params["reset_seed"]
        # a retry after a refused reset must not repeat the same random start
        attempt = self.handshake.attempt - 1
        seed = (seed + self.episode_id + 1_000_003 * attempt) % 2**31 if seed >= 0 else -1
        req = ResetEpisode.Request(episode_id=self.episode_id, object_width=0.0, seed=seed)
        self.reset_future = self.cli_reset.call_async(req)
        self.reset_future.add_done_callback(self._on_reset_done)

    def _on_reset_done(self, fut):
        if fut is not self.reset_future:
            return  # an answer to a call given up on
        self.reset_future = None
        try:
            res = fut.result()
        except Exception as exc:
            self.get_logger().warning(f"hand reset failed: {exc}; retrying")
            self.handshake.hand_call_failed()
            return
        if not res.success:
            self.get_logger().warning(f"hand reset refused: {res.message}; retrying")
        self._act(self.handshake.on_hand_reply(bool(res.success), int(res.seq), time.monotonic(), *self._status()))

    def _send_safety_reset(self):
        if not self.cli_safety.service_is_ready():
            self.handshake.safety_call_failed()
            return
        self.safety_future = self.cli_safety.call_async(Trigger.Request())
        self.safety_future.add_done_callback(self._on_safety_done)

    def _on_safety_done(self, fut):
        if fut is not self.safety_future:
            return
        self.safety_future = None
        try:
            res = fut.result()
        except Exception as exc:
            self.get_logger().warning(f"safety reset failed: {exc}")
            self.handshake.safety_call_failed()
            return
        if not res.success:
            self.get_logger().warning(f"safety reset refused: {res.message}", throttle_duration_sec=2.0)
        self._act(self.handshake.on_safety_reply(bool(res.success)))

    def _start(self):
        # without an id record, the first episode after a (re)start skips max_announced + 1: an earlier
        # executor may have died in it, and it may still be open in the collector
        floor = self.max_announced + (2 if self.episodes_done == 0 and self.id_record.path is None else 1)
        if self.max_announced >= 0 and self.episode_id < floor:
            self.get_logger().info(f"episode ids continue after the recorded episode {self.max_announced}")
            self.episode_id = floor
        try:
            self.id_record.store(self.episode_id)  # on disk before any sample of the episode is published
        except OSError as exc:  # keep running (and recording); only a restart could then repeat ids
            self.get_logger().error(f"cannot write episode_id_file {self.id_record.path}: {exc}",
                                    throttle_duration_sec=10.0)
        self.runner.start_episode(self.episode_id)
        now = time.monotonic()
        self.frames.anchor(self.handshake.min_seq, now)
        # the newest frame (the reset's) is step 0: it may already be here
        waiting = sorted(self.ready, key=lambda x: x[0])
        self.ready.clear()
        for seq, (tac, tips) in waiting:
            if self.runner.active and seq >= self.handshake.min_seq:
                self._step(seq, tac, tips)

    def _on_timer(self):
        now = time.monotonic()
        if self.waiting_since is not None and now - self.waiting_since > self.params["policy_wait_timeout"]:
            self.get_logger().warning("no new policy in time; going on with the current one")
            self.waiting_since = None
            self.samples_under_policy = 0
            self._begin_reset()
        if self.runner.active and not self.handshake.active and self.frames.stalled(now):
            self.get_logger().warning(f"no usable frame for {self.params['frame_timeout']:g} s "
                                      f"({self.frames.ignored} ignored); ending the episode and resetting")
            for s in self.runner.abort("no usable sensor frame in time"):
                self._publish_sample(s)
            self._episode_over()
        self._act(self.handshake.tick(now, 5 * self.params["reset_retry"], *self._status()))


def main(args=None):
    return common.run_node(PolicyExecutor, args)


if __name__ == "__main__":
    sys.exit(main())
