"""safety_monitor: judges every sensor frame and command and latches an emergency stop.

Subscribes ``tactile`` (BioTacArray), ``fingertips`` (FingertipState), ``joint_states`` and
``command``; publishes ``safety/status`` (SafetyStatus, reliable + transient_local: late joiners
see the latest verdict) after every judged frame, on every trip, and as a heartbeat at
``heartbeat_rate``; publishes ``/diagnostics`` at 1 Hz; serves ``safety/reset``
(std_srvs/Trigger), which clears the stop only when the condition has cleared.

``judged_seq`` in the status is the newest sensor frame whose tactile *and* fingertip parts
(when ``require_fingertips``) have both been judged: in lockstep mode the hand driver applies
the command computed from frame k only after it has seen a status with judged_seq >= k and not
stopped, so an over-pressure state is never followed by another commanded step.

The judgement itself is :class:`dexrl_ros.safety.SafetyJudge` (no ROS).
"""

import sys
import time

import numpy as np
from diagnostic_msgs.msg import DiagnosticArray, DiagnosticStatus, KeyValue
from rclpy.node import Node
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from dexrl_msgs.msg import BioTacArray, FingertipCommand, FingertipState, SafetyStatus
from dexrl_ros import safety
from dexrl_ros.nodes import common
from dexrl_ros.nodes.common import Param

PARAMS = (
    Param("pdc_emergency", 2280.0, "Emergency threshold on any checked finger's pdc [raw counts] "
          "(the simulated BioTac: baseline 2000 + the task's emergency pressure 280).", 1.0, 4095.0),
    Param("pressure_fingers", ["index", "middle", "ring", "thumb"], "Fingers whose pdc is checked."),
    Param("workspace_lower", [0.03, -0.03, -0.06], "Workspace box lower corner, palm frame [m].", length=3),
    Param("workspace_upper", [0.17, 0.09, 0.13], "Workspace box upper corner, palm frame [m].", length=3),
    Param("workspace_fingers", ["index", "middle", "thumb"], "Fingers whose fingertip must stay in the workspace box."),
    Param("action_lower", [-0.1, -0.1], "Lower bounds of a command's delta [normalised units].", length=2),
    Param("action_upper", [0.1, 0.1], "Upper bounds of a command's delta [normalised units].", length=2),
    Param("stale_timeout", 0.5, "Watchdog: trip when no tactile frame arrived for this long [s, wall clock].", 0.01, 60.0),
    Param("check_joint_limits", True, "Trip when a joint leaves its range widened by joint_margin."),
    Param("joint_margin", 0.05, "Tolerance on the joint ranges [rad].", 0.0, 1.0),
    Param("require_fingertips", True, "A frame counts as judged only when its fingertip positions were judged too.",
          read_only=True),
    Param("start_stopped", True, "Start latched (reason STARTUP) until the first reset: a monitor restarted "
          "after a crash cannot know whether a stop was latched before.", read_only=True),
    Param("heartbeat_rate", 20.0, "Rate of periodic status messages and watchdog checks [Hz].", 1.0, 1000.0, read_only=True),
    Param("expected_fingers", 4, "Number of fingers in a tactile frame.", 1, 8, read_only=True),
)


def tactile_frame(msg: BioTacArray) -> safety.Frame:
    """BioTacArray -> Frame (no validation beyond shapes; the judge checks values)."""
    fingers = msg.fingers
    names = list(msg.finger_names) if len(msg.finger_names) == len(fingers) else [b.finger_name for b in fingers]
    n = len(fingers)
    pac = [np.asarray(b.pac, float) for b in fingers]
    el = [np.asarray(b.electrodes, float) for b in fingers]
    pac_arr = np.stack(pac) if n and all(p.shape == pac[0].shape for p in pac) else np.full((n, 0), 0.0)
    el_arr = np.stack(el) if n and all(e.shape == el[0].shape for e in el) else np.full((n, 0), 0.0)
    return safety.Frame(
        seq=int(msg.seq),
        finger_names=names,
        pdc=np.array([b.pdc for b in fingers], float),
        tdc=np.array([b.tdc for b in fingers], float),
        tac=np.array([b.tac for b in fingers], float),
        pac=pac_arr.reshape(n, -1),
        electrodes=el_arr.reshape(n, -1),
    )


def tips_frame(msg: FingertipState) -> safety.Frame:
    tips = np.array([[p.x, p.y, p.z] for p in msg.positions], float).reshape(-1, 3)
    return safety.Frame(seq=int(msg.seq), tips=tips, tip_names=list(msg.finger_names), finger_names=None)


class SafetyMonitor(Node):
    def __init__(self):
        super().__init__("safety_monitor")
        p = self.params = common.declare_params(self, PARAMS)
        from dexrl_ros.sim.hand_spec import joint_ranges  # the Allegro joint ranges (no ROS, no physics)

        ranges = joint_ranges()
        self._joint_range = (ranges[:, 0], ranges[:, 1])
        try:
            self.judge = safety.SafetyJudge(self._limits(p, *self._joint_range))
        except ValueError as exc:
            raise common.ParameterError(str(exc)) from None
        if p["start_stopped"]:
            self.judge.start_stopped(time.monotonic())
        common.live_params(self, PARAMS, p, lambda *_: self._update_limits())
        self._parts = {}  # seq -> set of judged parts
        self._seq = 0
        self.status_pub = self.create_publisher(SafetyStatus, common.TOPIC_SAFETY, common.QOS_LATCHED)
        self.diag_pub = self.create_publisher(DiagnosticArray, common.TOPIC_DIAGNOSTICS, 10)
        self.create_subscription(BioTacArray, common.TOPIC_TACTILE, self._on_tactile, common.QOS_STREAM)
        self.create_subscription(FingertipState, common.TOPIC_FINGERTIPS, self._on_tips, common.QOS_STREAM)
        self.create_subscription(JointState, common.TOPIC_JOINT_STATES, self._on_joints, common.QOS_STREAM)
        self.create_subscription(FingertipCommand, common.TOPIC_COMMAND, self._on_command, common.QOS_STREAM)
        self.create_service(Trigger, common.SRV_SAFETY_RESET, self._on_reset)
        self.create_timer(1.0 / p["heartbeat_rate"], self._on_heartbeat)
        self.create_timer(1.0, self._on_diagnostics)
        self._publish()
        self.get_logger().info(
            f"safety monitor up: pdc_emergency={p['pdc_emergency']:.0f}, workspace "
            f"{p['workspace_lower']}..{p['workspace_upper']} m, watchdog {p['stale_timeout']} s"
        )

    @staticmethod
    def _limits(p, jlo, jhi):
        return safety.SafetyLimits(
            pdc_emergency=p["pdc_emergency"],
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
            expected_fingers=p["expected_fingers"],
        )

    def _update_limits(self):
        try:
            self.judge.limits = self._limits(self.params, *self._joint_range)
        except ValueError as exc:  # e.g. lower above upper after a live change
            self.get_logger().error(f"inconsistent limits, stopping: {exc}")
            self.judge.manual_stop(time.monotonic(), f"inconsistent limits: {exc}")
            self._publish()

    # -- inputs --------------------------------------------------------------------------------
    def _judge(self, part, build, msg):
        now = time.monotonic()
        was_stopped = self.judge.stopped
        try:
            frame = build(msg)
        except Exception as exc:  # malformed message: fail safe
            self.judge.on_invalid(part, safety.Verdict(safety.OUT_OF_RANGE, part, 0.0, 0.0, f"malformed {part} message: {exc}"), now)
            self._publish()
            return
        self.judge.on_frame(frame, now)
        seq = frame.seq
        parts = self._parts.setdefault(seq, set())
        parts.add(part)
        if len(self._parts) > 64:
            for old in sorted(self._parts)[:-32]:
                del self._parts[old]
        complete = "tactile" in parts and ("tips" in parts or not self.params["require_fingertips"])
        if complete:
            self._judged = seq
            self._parts.pop(seq, None)
        if complete or (self.judge.stopped and not was_stopped):
            self._publish()

    def _on_tactile(self, msg):
        self._judge("tactile", tactile_frame, msg)

    def _on_tips(self, msg):
        self._judge("tips", tips_frame, msg)

    def _on_joints(self, msg):
        self._judge("joints", lambda m: safety.Frame(seq=self.judge.judged_seq, joints=np.asarray(m.position, float)), msg)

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
        was = self.judge.stopped
        self.judge.check_stale(time.monotonic())
        if self.judge.stopped and not was:
            self.get_logger().error(f"STOP: {self.judge.trip.text}")
        self._publish()

    # -- outputs -------------------------------------------------------------------------------
    _judged = -1

    def _publish(self):
        j = self.judge
        self._seq += 1
        msg = SafetyStatus()
        msg.header.stamp = self.get_clock().now().to_msg()
        msg.seq = self._seq
        msg.judged_seq = max(self._judged, 0)
        msg.stopped = j.stopped
        if j.stopped:
            t = j.trip
            msg.reason, msg.reason_text, msg.signal = t.reason, t.text, t.signal
            msg.value, msg.threshold = float(t.value), float(t.threshold)
            msg.tripped_at = msg.header.stamp if not self._trip_stamp else self._trip_stamp
            if self._trip_stamp is None:
                self._trip_stamp = msg.tripped_at
                self.get_logger().error(f"STOP ({safety.REASON_NAMES[t.reason]}): {t.text}")
        else:
            self._trip_stamp = None
        self.status_pub.publish(msg)

    _trip_stamp = None

    def _on_diagnostics(self):
        j = self.judge
        st = DiagnosticStatus(name="dexrl_ros/safety_monitor", hardware_id="allegro_biotac")
        st.level = DiagnosticStatus.ERROR if j.stopped else DiagnosticStatus.OK
        st.message = j.trip.text if j.stopped else "ok"
        st.values = [
            KeyValue(key="stopped", value=str(j.stopped)),
            KeyValue(key="reason", value=safety.REASON_NAMES[j.trip.reason] if j.stopped else "none"),
            KeyValue(key="judged_seq", value=str(self._judged)),
            KeyValue(key="trips", value=str(j.trips)),
        ]
        arr = DiagnosticArray(status=[st])
        arr.header.stamp = self.get_clock().now().to_msg()
        self.diag_pub.publish(arr)


def main(args=None):
    return common.run_node(SafetyMonitor, args)


if __name__ == "__main__":
    sys.exit(main())
