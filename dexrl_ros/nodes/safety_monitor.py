"""safety_monitor: judges every sensor frame and command and latches an emergency stop.

Subscribes ``tactile`` (BioTacArray), ``fingertips`` (FingertipState), ``joint_states`` and
``command``; publishes ``safety/status`` (SafetyStatus, reliable + transient_local: late joiners
see the latest verdict; stamped with the wall clock, always) after every judged frame, on every
trip, and as a heartbeat at ``heartbeat_rate``; publishes ``/diagnostics`` at 1 Hz; serves
``safety/reset`` (std_srvs/Trigger), which clears the stop only when the condition has cleared.

``judged_seq`` in the status is the newest sensor frame whose tactile *and* fingertip parts
(when ``require_fingertips``) have both been judged: in lockstep mode the hand driver applies
the command computed from frame k only on a status with judged_seq == k and not stopped, so an
over-pressure state is never followed by another commanded step.

Messages are converted by the one converter :mod:`dexrl_ros.frames` (a frame that names an
unknown finger, lacks or repeats one, or has a field out of range is a stop with its own reason)
and judged by :class:`dexrl_ros.safety.SafetyJudge` (no ROS). Publishers of the input topics
are checked (:class:`dexrl_ros.nodes.common.PublisherGuard`): a foreign one is a stop, and no
reset succeeds while it is there. Live parameter changes may tighten the limits, never loosen
them below their start-up values (:meth:`dexrl_ros.safety.SafetyLimits.loosened`).

Floods (docs/faults.md, "Floods"). The node spins a wait-set executor (not the events executor
the other nodes use; :mod:`dexrl_ros.nodes.direct_inputs`, which takes the input messages
without rclpy's per-message machinery): it serves timers (heartbeat, watchdog, publisher checks)
and services between messages, and its backlog is bounded by the subscriptions' depth, so a
flood of its inputs cannot silence it. Each input is watched (:class:`dexrl_ros.safety.InputWatch`): more
than ``max_input_rate`` messages per second on one topic is a stop (INPUT_FLOOD), and so is not
keeping up with it (INPUT_OVERRUN: 50 messages taken in a row without the 50-deep queue running
dry, or messages DDS reports lost -- the queue is dropping messages unjudged, so the monitor
cannot vouch that it judged every frame); no reset succeeds while either lasts. To keep up
as long as it can, a callback takes the further queued messages of its subscription itself
(up to :data:`DRAIN_MAX` or :data:`DRAIN_BUDGET_S`, then timers and services get their turn),
and ``tactile`` is taken raw: its size is checked before it is decoded, and the converter's
result is memoised by the message's bytes apart from stamp and seq (:mod:`dexrl_ros.cdr_peek`,
a pre-filter only: every message is still judged), so a flood that repeats one frame costs a
look-up per message instead of a decode.
"""

import os
import sys
import threading
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.clock import Clock, ClockType
from rclpy.event_handler import SubscriptionEventCallbacks
from rclpy.qos import QoSProfile
from rclpy.serialization import deserialize_message
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from dexrl_msgs.msg import BioTacArray, FingertipCommand, FingertipState, SafetyStatus
from dexrl_ros import cdr_peek, frames, reasons, safety
from dexrl_ros.nodes import common
from dexrl_ros.nodes.common import Param
from dexrl_ros.nodes.direct_inputs import DirectInputExecutor

PARAMS = (
    Param("pdc_emergency", 2280.0, "Emergency threshold on any checked finger's pdc [raw counts] "
          "(the simulated BioTac: baseline 2000 + the task's emergency pressure 280); at most pdc_ceiling.",
          1.0, 4095.0),
    Param("pdc_ceiling", 2350.0, "The driver's hard pdc limit: pdc_emergency may never be above it.", 1.0, 4095.0,
          read_only=True),
    Param("pressure_fingers", ["index", "middle", "ring", "thumb"], "Fingers whose pdc is checked (non-empty)."),
    Param("workspace_lower", [0.03, -0.03, -0.06], "Workspace box lower corner, palm frame [m].", length=3),
    Param("workspace_upper", [0.17, 0.09, 0.13], "Workspace box upper corner, palm frame [m].", length=3),
    Param("workspace_fingers", ["index", "middle", "thumb"], "Fingers whose fingertip must stay in the workspace box "
          "(non-empty)."),
    Param("action_lower", [-0.1, -0.1], "Lower bounds of a command's delta [normalised units].", length=2),
    Param("action_upper", [0.1, 0.1], "Upper bounds of a command's delta [normalised units].", length=2),
    Param("stale_timeout", 0.5, "Watchdog: trip when no tactile frame arrived for this long [s, wall clock].",
          0.01, 60.0),
    Param("check_joint_limits", True, "Trip when a joint leaves its range widened by joint_margin."),
    Param("joint_margin", 0.05, "Tolerance on the joint ranges [rad].", 0.0, 1.0),
    Param("require_fingertips", True, "A frame counts as judged only when its fingertip positions were judged too.",
          read_only=True),
    Param("start_stopped", True, "Start latched (reason STARTUP) until the first reset: a monitor restarted "
          "after a crash cannot know whether a stop was latched before.", read_only=True),
    Param("max_input_rate", 2500.0, "Input flood threshold: more messages per second than this on any one input "
          "topic is a stop (INPUT_FLOOD). The driver publishes each topic once per control period (at most 1 kHz); "
          "live changes may only lower it.", 1.0, safety.MAX_INPUT_RATE_CEILING),
    Param("input_check", "enforce", "What an input flood or lost input messages do: enforce (a stop; no reset while "
          "it lasts) or detect (logged only: benchmarks). Never settable live.", choices=("enforce", "detect"),
          read_only=True),
    Param("heartbeat_rate", 20.0, "Rate of periodic status messages and watchdog checks [Hz].", 1.0, 1000.0,
          read_only=True),
    common.PUBLISHER_CHECK_PARAM,
    Param("sensor_publishers", ["hand_driver"], "Nodes allowed to publish tactile, fingertips and joint_states "
          "(relative to this node's namespace, or absolute).", read_only=True),
    Param("command_publishers", ["policy_executor"], "Nodes allowed to publish command.", read_only=True),
)

#: sensor inputs: deep enough for lockstep (one frame at a time; the driver re-sends a frame it
#: got no command for), shallow enough that a flood cannot queue seconds of work ahead of a frame
QOS_SENSOR_IN = QoSProfile(depth=50, reliability=common.QOS_STREAM.reliability,
                           durability=common.QOS_STREAM.durability, history=common.QOS_STREAM.history)
#: inputs, in the order they are watched
INPUTS = (common.TOPIC_TACTILE, common.TOPIC_FINGERTIPS, common.TOPIC_JOINT_STATES, common.TOPIC_COMMAND)
#: a callback takes at most this many queued messages of its subscription in one go ...
DRAIN_MAX = 50
#: ... and for at most this long [s], then the executor serves timers, services, other topics
DRAIN_BUDGET_S = 0.005


def _verdict(exc: frames.FrameError) -> safety.Verdict:
    return safety.Verdict(exc.reason, exc.signal, exc.value, exc.threshold, exc.text)


class SafetyMonitor(common.DexrlNode):
    def __init__(self):
        super().__init__("safety_monitor")
        p = self.params = common.declare_params(self, PARAMS)
        from dexrl_ros.sim.hand_spec import joint_ranges  # the Allegro joint ranges (no ROS, no physics)

        ranges = joint_ranges()
        self.joint_range = (ranges[:, 0], ranges[:, 1])
        try:
            self.floor = self._limits(p)  # the start-up limits: live changes may only tighten them
        except ValueError as exc:
            raise common.ParameterError(str(exc)) from None
        self.judge = safety.SafetyJudge(self._limits(p))
        self.wall = Clock(clock_type=ClockType.SYSTEM_TIME)
        self.pairs = frames.FramePairs(capacity=64)  # tactile / fingertip parts waiting for their other half
        self.status_seq = 0
        # names this monitor's status stream: the driver refuses commands for a while whenever the
        # stream switches incarnation (a second live monitor in the domain, or a restart)
        self.incarnation = int.from_bytes(os.urandom(8), "little") or 1
        self._publish_lock = threading.Lock()
        self.judged = -1  # newest frame whose parts have all been judged
        self.trip_stamp = None  # wall-clock stamp of the latched trip (None: not stopped)
        if p["start_stopped"]:
            self.judge.start_stopped(time.monotonic())
        common.live_params(self, PARAMS, p, lambda *_: self._update_limits(), validate=self._validate)
        self.status_pub = self.create_publisher(SafetyStatus, common.TOPIC_SAFETY, common.QOS_LATCHED)
        self.diag_pub = self.create_publisher(DiagnosticArray, common.TOPIC_DIAGNOSTICS, 10)
        self.inputs = {t: safety.InputWatch(t, p["max_input_rate"], depth=QOS_SENSOR_IN.depth) for t in INPUTS}
        self._input_reason = {}  # topic -> reason code of its newest input verdict (for the log)
        self.memo = cdr_peek.ConvertMemo(capacity=16)  # the converter's results of recent tactile bytes
        self._input(BioTacArray, common.TOPIC_TACTILE, self._on_tactile, raw=True)
        self._input(FingertipState, common.TOPIC_FINGERTIPS, self._on_tips)
        self._input(JointState, common.TOPIC_JOINT_STATES, self._on_joints)
        self._input(FingertipCommand, common.TOPIC_COMMAND, self._on_command)
        self.create_service(Trigger, common.SRV_SAFETY_RESET, self._on_reset)
        self.guard = common.PublisherGuard(
            self, {common.TOPIC_TACTILE: p["sensor_publishers"], common.TOPIC_FINGERTIPS: p["sensor_publishers"],
                   common.TOPIC_JOINT_STATES: p["sensor_publishers"], common.TOPIC_COMMAND: p["command_publishers"]},
            self._on_publishers)
        self.create_timer(1.0 / p["heartbeat_rate"], self._on_heartbeat)
        self.create_timer(1.0, self._on_diagnostics)
        self._publish()
        self.get_logger().info(
            f"safety monitor up: pdc_emergency={p['pdc_emergency']:.0f}, workspace "
            f"{p['workspace_lower']}..{p['workspace_upper']} m, watchdog {p['stale_timeout']} s"
        )

    def _limits(self, p):
        jlo, jhi = self.joint_range
        return safety.SafetyLimits(
            pdc_emergency=p["pdc_emergency"],
            pdc_ceiling=p["pdc_ceiling"],
            workspace_lower=tuple(p["workspace_lower"]),
            workspace_upper=tuple(p["workspace_upper"]),
            workspace_fingers=tuple(p["workspace_fingers"]),
            pressure_fingers=tuple(p["pressure_fingers"]),
            action_lower=tuple(p["action_lower"]),
            action_upper=tuple(p["action_upper"]),
            stale_timeout=p["stale_timeout"],
            joint_lower=tuple(jlo) if p["check_joint_limits"] else None,
            joint_upper=tuple(jhi) if p["check_joint_limits"] else None,
            joint_margin=p["joint_margin"],
            max_input_rate=p["max_input_rate"],
        )

    def _validate(self, candidate):
        """On-set check of a live change: consistent, and nothing looser than at start-up."""
        try:
            limits = self._limits(candidate)
        except ValueError as exc:
            return f"refused: {exc}"
        weaker = limits.loosened(self.floor)
        return "refused: a live change may only tighten the limits: " + "; ".join(weaker) if weaker else ""

    def _update_limits(self):
        self.judge.limits = self._limits(self.params)  # validated in _validate
        for watch in self.inputs.values():
            watch.max_rate = self.judge.limits.max_input_rate

    # -- inputs --------------------------------------------------------------------------------
    def _on_publishers(self, topic, ok, text):
        if not ok:
            self.get_logger().error(text + ("" if self.params["publisher_check"] == "enforce"
                                            else " (publisher_check: detect only)"))
        if self.params["publisher_check"] != "enforce":
            return
        was = self.judge.stopped
        v = safety.OK if ok else safety.Verdict(reasons.FOREIGN_PUBLISHER, f"{topic}.publishers", 0.0, 0.0, text)
        self.judge.set_publishers(topic, v, time.monotonic())
        if self.judge.stopped and not was:
            self._publish()

    def _frame_part(self, part, frame, seq, key=None):
        """A converted part of frame ``seq``: judge it; publish when the frame is complete or on a trip."""
        was_stopped = self.judge.stopped
        self.judge.on_frame(frame, time.monotonic(), key=key)
        complete = part == "tactile" and not self.params["require_fingertips"]
        if not complete:
            complete = self.pairs.add(part, seq, True) is not None
        if complete:
            self.judged = seq
        if complete or (self.judge.stopped and not was_stopped):
            self._publish()

    def _invalid(self, part, exc):
        self.judge.on_invalid(part, _verdict(exc), time.monotonic())
        if part == "tactile":
            self.judge.last_frame_time = time.monotonic()  # data is arriving: the stop says why it is bad
        self._publish()

    def _input(self, msg_type, topic, on_msg, raw=False):
        """Subscribe ``topic``, watched (rate, overruns, lost messages); a callback drains the queue."""
        watch = self.inputs[topic]
        box = []

        def on_lost(info):
            watch.lost(time.monotonic(), int(info.total_count_change))
            self._input_verdict(topic)

        def callback(msg):
            sub = box[0]
            end = time.monotonic() + DRAIN_BUDGET_S
            n = 0
            while True:
                now = time.monotonic()
                if watch.taken(now):
                    self._input_verdict(topic)
                on_msg(msg)
                n += 1
                if n >= DRAIN_MAX or now > end:
                    return  # the rest on the executor's next round (timers and services first)
                try:
                    with sub.handle:  # what the executor does; taking here saves its wait-set round
                        got = sub.handle.take_message(sub.msg_type, sub.raw)
                except Exception:  # the subscription is being destroyed
                    return
                if got is None:
                    watch.drained()
                    return
                msg = got[0]

        box.append(self.create_subscription(msg_type, topic, callback, QOS_SENSOR_IN, raw=raw,
                                            event_callbacks=SubscriptionEventCallbacks(message_lost=on_lost)))
        self.direct_inputs.append(box[0])  # taken by the executor itself (DirectInputExecutor)

    def _input_verdict(self, topic):
        now = time.monotonic()
        v = self.inputs[topic].verdict(now)
        enforce = self.params["input_check"] == "enforce"
        if v.reason != self._input_reason.get(topic, reasons.NONE):  # log each change once
            self._input_reason[topic] = v.reason
            if v.ok:
                self.get_logger().info(f"{topic}: input rate and queue normal again")
            else:
                self.get_logger().error(v.text + ("" if enforce else " (input_check: detect only)"))
        if not enforce:
            return
        was = self.judge.stopped
        self.judge.set_input(topic, v, now)
        if self.judge.stopped and not was:
            self._publish()

    def _on_tactile(self, raw):
        """A serialised BioTacArray: size checked, then converted (memoised by its bytes apart from
        stamp and seq, :mod:`dexrl_ros.cdr_peek`) and judged."""
        if len(raw) > cdr_peek.MAX_TACTILE_BYTES:
            return self._invalid("tactile", frames.FrameError(
                reasons.OUT_OF_RANGE, "tactile.size", f"tactile message of {len(raw)} bytes, above "
                f"{cdr_peek.MAX_TACTILE_BYTES} (no hand's frame is that large): not decoded",
                len(raw), cdr_peek.MAX_TACTILE_BYTES))
        pk = cdr_peek.peek_tactile(raw)
        t = self.memo.get(pk.key) if pk is not None else None
        if t is None:
            try:
                t = frames.tactile(deserialize_message(raw, BioTacArray))
            except frames.FrameError as exc:
                t = exc
            except Exception as exc:  # bytes that do not decode as a BioTacArray
                t = frames.FrameError(reasons.OUT_OF_RANGE, "tactile", f"tactile message does not decode: {exc}")
            if pk is not None:
                self.memo.put(pk.key, t)
        if isinstance(t, frames.FrameError):
            return self._invalid("tactile", t)
        f = safety.Frame.from_tactile(t)
        f.seq = t.seq if pk is None else pk.seq  # a memo hit: this message's own seq
        self._frame_part("tactile", f, f.seq, key=None if pk is None else pk.key)

    def _on_tips(self, msg):
        try:
            t = frames.tips(msg)
        except frames.FrameError as exc:
            return self._invalid("tips", exc)
        self._frame_part("tips", safety.Frame.from_tips(t), t.seq)

    def _on_joints(self, msg):
        was = self.judge.stopped
        self.judge.on_frame(safety.Frame(seq=max(self.judged, 0), joints=np.asarray(msg.position, float)),
                            time.monotonic())
        if self.judge.stopped and not was:
            self._publish()

    def _on_command(self, msg):
        was = self.judge.stopped
        self.judge.on_command(np.asarray(msg.delta, float), time.monotonic())
        if self.judge.stopped and not was:
            self._publish()

    def _on_reset(self, request, response):
        ok, text = self.judge.reset(time.monotonic())
        response.success, response.message = ok, text
        if ok:
            self.get_logger().info(f"reset request: {text}")
        else:
            self.get_logger().warning(f"reset request: {text}")
        self._publish()
        return response

    def _on_heartbeat(self):
        for topic in INPUTS:  # also clears an input verdict once its hold has passed
            self._input_verdict(topic)
        was = self.judge.stopped
        self.judge.check_stale(time.monotonic())
        if self.judge.stopped and not was:
            self.get_logger().error(f"STOP: {self.judge.trip.text}")
        self._publish()

    # -- outputs -------------------------------------------------------------------------------
    def _publish(self):
        with self._publish_lock:  # seq counts up on the wire, also if callbacks run in threads (lockstep.py)
            self._publish_locked()

    def _publish_locked(self):
        j = self.judge
        self.status_seq += 1
        msg = SafetyStatus()
        msg.header.stamp = self.wall.now().to_msg()  # wall clock, also with use_sim_time: the driver ages it
        msg.seq = self.status_seq
        msg.incarnation = self.incarnation
        msg.judged_seq = max(self.judged, 0)
        msg.stopped = j.stopped
        if j.stopped:
            t = j.trip
            msg.reason, msg.reason_text, msg.signal = t.reason, t.text, t.signal
            msg.value, msg.threshold = float(t.value), float(t.threshold)
            if self.trip_stamp is None:
                self.trip_stamp = msg.header.stamp
                self.get_logger().error(f"STOP ({safety.REASON_NAMES[t.reason]}): {t.text}")
            msg.tripped_at = self.trip_stamp
        else:
            self.trip_stamp = None
        self.status_pub.publish(msg)

    def _on_diagnostics(self):
        j = self.judge
        st = DiagnosticStatus(name="dexrl_ros/safety_monitor", hardware_id="allegro_biotac")
        st.level = DiagnosticStatus.ERROR if j.stopped else DiagnosticStatus.OK
        st.message = j.trip.text if j.stopped else "ok"
        st.values = [
            KeyValue(key="stopped", value=str(j.stopped)),
            KeyValue(key="reason", value=safety.REASON_NAMES[j.trip.reason] if j.stopped else "none"),
            KeyValue(key="judged_seq", value=str(self.judged)),
            KeyValue(key="trips", value=str(j.trips)),
            KeyValue(key="tactile_memo_hits", value=str(self.memo.hits)),
        ]
        for topic, w in self.inputs.items():
            st.values += [KeyValue(key=f"{topic}.taken", value=str(w.taken_total)),
                          KeyValue(key=f"{topic}.lost", value=str(w.lost_total)),
                          KeyValue(key=f"{topic}.overruns", value=str(w.overruns))]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.wall.now().to_msg()
        self.diag_pub.publish(arr)


def main(args=None):
    return common.run_node(SafetyMonitor, args, executor_factory=DirectInputExecutor)


if __name__ == "__main__":
    sys.exit(main())
