"""hand_driver: the simulated Allegro hand with BioTac fingertips as a ROS 2 node.

Wraps a :mod:`dexrl_ros.sim` backend (``backend`` parameter: mujoco | kinematic) and publishes,
per control period, one sensor frame: ``joint_states`` (sensor_msgs/JointState, Allegro driver
joint names), ``tactile`` (BioTacArray) and ``fingertips`` (FingertipState), all with the same
``seq``; in lockstep mode also ``/clock`` (sim time). Accepts ``command`` (FingertipCommand) and
serves ``hand/reset`` (ResetEpisode).

Timing modes
    realtime  a wall-clock timer at ``rate`` Hz steps the hand with the newest command (zero
              action when none arrived in that period), as hardware does.
    lockstep  the hand advances one control period per command, as fast as the graph allows.
              The command computed from frame k is applied only after the safety monitor has
              judged frame k (a SafetyStatus with judged_seq >= k) and found it safe: an
              over-pressure state is never followed by another commanded step. While idle the
              last frame is re-sent every ``idle_republish`` s (same seq) as a heartbeat.

Safety (defence in depth)
    While the monitor reports a stop, or its status is older than ``monitor_timeout`` (a dead
    monitor: see :func:`status_age`), or the driver's own hard limits trip (``hard_pdc_limit``,
    the workspace box widened by ``hard_workspace_margin``), no command is applied: each period
    moves the hand towards the open, safe posture instead. The driver's own stop is cleared by
    the next episode reset.

``command_log`` (a path) makes the driver append one JSON line per control period: the frame the
decision was taken on (seq, max pdc), whether a command was applied, and why not, with the sim
time and the wall-clock time of the decision. The fault campaign checks it against the tactile
log.
"""

import json
import math
import sys
import time

import numpy as np
from geometry_msgs.msg import Point
from rclpy.node import Node
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState

from dexrl_msgs.msg import BioTac, BioTacArray, FingertipCommand, FingertipState, SafetyStatus
from dexrl_msgs.msg import HandDynamics
from dexrl_msgs.srv import ResetEpisode
from dexrl_ros.nodes import common
from dexrl_ros.nodes.common import Param
from dexrl_ros.sim import dynamics as sim_dynamics
from dexrl_ros.sim import hand_spec, task
from dexrl_ros.sim.backend import make_backend
from dexrl_ros.sim.config import load_config

PARAMS = (
    Param("backend", "mujoco", "Simulation backend.", choices=("mujoco", "kinematic"), read_only=True),
    Param("sim_config", "", "Path of a sim.yaml (hand, BioTac, object, task); empty: the package defaults.",
          read_only=True),
    Param("seed", 0, "Seed of the simulator's random stream.", 0, 2**31 - 1, read_only=True),
    Param("object_width", 0.0, "Object width [m]; 0: the sim config's width (or width_range when set).", 0.0, 0.06),
    Param("timing_mode", "lockstep", "realtime: fixed-rate wall-clock loop; lockstep: one period per command.",
          choices=("realtime", "lockstep"), read_only=True),
    Param("rate", 100.0, "Control rate in realtime mode [Hz] (the Allegro driver's 100 Hz).", 1.0, 1000.0, read_only=True),
    Param("publish_clock", True, "Publish /clock with the simulated time in lockstep mode.", read_only=True),
    Param("monitor_timeout", 0.5, "Treat the safety monitor as dead when its last status is older than this [s].",
          0.01, 60.0),
    Param("require_monitor", True, "Apply no command without a fresh, non-stopped safety status.", read_only=True),
    Param("hard_pdc_limit", 2350.0, "The driver's own pdc limit on any finger [raw counts] (above the monitor's).",
          1.0, 4095.0),
    Param("hard_workspace_margin", 0.01, "The driver's own workspace box is the task's widened by this [m].", 0.0, 0.1),
    Param("idle_republish", 0.05, "Lockstep: re-send the last frame after this long without a command [s].",
          0.001, 10.0),
    Param("frame_id", "palm", "frame_id of the published headers.", read_only=True),
    Param("command_log", "", "If set, append one JSON line per control period to this file.", read_only=True),
    Param("fault_pdc_offset", 0.0, "Test hook: counts added to every finger's pdc reading (sensor fault).",
          -4095.0, 4095.0),
)


#: stamps within this of the wall clock are taken as wall-clock stamps (else: sim time)
_WALL_STAMP_WINDOW_S = 86400.0


def status_age(received_mono, now_mono, stamp_s, now_wall):
    """Age [s] of the newest safety status: the time since it was received and, when its header
    stamp is a wall-clock time, the time since the monitor published it, whichever is larger.

    Receive time alone is not enough: a driver stalled for a moment (a DDS write to a dead
    reader's shared-memory port can block for ~1 s) processes statuses queued before the monitor
    died as if they were new. Across hosts this needs synchronised clocks; a skew larger than
    monitor_timeout reads as a lost monitor (the safe side). Stamps in the future count as 0."""
    age = now_mono - received_mono
    if stamp_s > 0 and abs(now_wall - stamp_s) < _WALL_STAMP_WINDOW_S:
        age = max(age, now_wall - stamp_s)
    return age


class HandDriver(Node):
    def __init__(self):
        super().__init__("hand_driver")
        p = self.params = common.declare_params(self, PARAMS)
        common.live_params(self, PARAMS, p)
        try:
            self.sim_cfg = load_config(p["sim_config"] or None, backend=p["backend"], seed=p["seed"])
            self.hand = make_backend(p["backend"], self.sim_cfg)
        except (ValueError, OSError) as exc:
            raise common.ParameterError(f"cannot build the simulated hand: {exc}") from None
        self.thr = task.thresholds(self.sim_cfg)
        self.lockstep = p["timing_mode"] == "lockstep"
        self.dt = self.hand.control_dt
        self.sim_time = 0.0  # continuous over episodes
        # the frame counter starts at the wall clock in microseconds: a restarted driver's frames are
        # always newer than every frame of an earlier incarnation (with a restart at 0 the executor
        # ignored all new frames as old, and the monitor's judged_seq of the dead driver's frames
        # passed the lockstep gate for frames it had not judged)
        self.seq = time.time_ns() // 1000
        self.pending = None  # lockstep: command for the current frame
        self.pending_since = 0.0
        self.latest_cmd = None  # realtime: newest command
        self.status = None
        self.status_time = -math.inf  # monotonic time the newest status was received
        self.status_stamp = 0.0  # its header stamp [s]
        self.own_stop = ""  # reason text of the driver's own stop
        self.last_publish = time.monotonic()
        self.applied = 0
        self.refused = 0
        self._log = open(p["command_log"], "a", buffering=1) if p["command_log"] else None

        self.pub_js = self.create_publisher(JointState, common.TOPIC_JOINT_STATES, common.QOS_STREAM)
        self.pub_tac = self.create_publisher(BioTacArray, common.TOPIC_TACTILE, common.QOS_STREAM)
        self.pub_tips = self.create_publisher(FingertipState, common.TOPIC_FINGERTIPS, common.QOS_STREAM)
        self.pub_clock = (
            self.create_publisher(ClockMsg, "/clock", 10) if (self.lockstep and p["publish_clock"]) else None
        )
        self.pub_dynamics = self.create_publisher(HandDynamics, sim_dynamics.TOPIC, common.QOS_LATCHED)
        self.create_subscription(FingertipCommand, common.TOPIC_COMMAND, self._on_command, common.QOS_STREAM)
        self.create_subscription(SafetyStatus, common.TOPIC_SAFETY, self._on_status, common.QOS_LATCHED)
        self.create_service(ResetEpisode, common.SRV_HAND_RESET, self._on_reset)
        width = p["object_width"] or None
        self.obs = self.hand.reset(seed=p["seed"], object_width=width)
        if self.lockstep:
            self.create_timer(min(p["idle_republish"], p["monitor_timeout"] / 2), self._on_idle)
        else:
            self.create_timer(1.0 / p["rate"], self._on_tick)
        self._publish_frame()
        self._publish_dynamics(0)
        self.get_logger().info(
            f"hand driver up: backend={p['backend']}, {p['timing_mode']}, object width {self.obs.object_width * 1000:.1f} mm"
        )

    # -- safety gate ---------------------------------------------------------------------------
    def _blocked(self):
        """Why no command may be applied now ('' when one may)."""
        if self.own_stop:
            return self.own_stop
        if not self.params["require_monitor"]:
            return ""
        if self.status is None:
            return "no safety status yet"
        age = status_age(self.status_time, time.monotonic(), self.status_stamp, time.time())
        if age > self.params["monitor_timeout"]:
            return "safety monitor lost (no status within monitor_timeout)"
        if self.status.stopped:
            return f"safety stop: {self.status.reason_text}"
        return ""

    def _check_own_limits(self):
        o = self.obs
        pdc = o.pdc.astype(float) + self.params["fault_pdc_offset"]
        if np.max(pdc) > self.params["hard_pdc_limit"]:
            self.own_stop = f"driver hard limit: pdc {np.max(pdc):.0f} > {self.params['hard_pdc_limit']:.0f}"
        m = self.params["hard_workspace_margin"]
        lo, hi = self.thr["workspace_min"] - m, self.thr["workspace_max"] + m
        tips = o.fingertip_positions[list(task.WORKSPACE_FINGERS)]
        if not np.all(np.isfinite(tips)) or np.any(tips < lo) or np.any(tips > hi):
            self.own_stop = "driver hard limit: fingertip outside the workspace"
        if self.own_stop:
            self.get_logger().error(self.own_stop, throttle_duration_sec=1.0)

    # -- inputs --------------------------------------------------------------------------------
    def _on_status(self, msg):
        self.status = msg
        self.status_time = time.monotonic()
        self.status_stamp = msg.header.stamp.sec + msg.header.stamp.nanosec * 1e-9
        if self.lockstep:
            self._try_advance()

    def _on_command(self, msg):
        if self.lockstep:
            if msg.seq != self.seq:
                return  # computed from an older frame: the hand has moved on
            self.pending = msg
            self.pending_since = time.monotonic()
            self._try_advance()
        else:
            self.latest_cmd = msg

    def _try_advance(self):
        """Lockstep: advance one period once the command for frame seq is in and judged."""
        if self.pending is None:
            return
        blocked = self._blocked()
        if not blocked and self.status.judged_seq < self.seq:
            return  # the monitor has not judged this frame yet: wait
        if (blocked.startswith("safety stop") and self.status_time < self.pending_since
                and time.monotonic() - self.pending_since < self.params["monitor_timeout"]):
            return  # the stop may have been reset since: refuse only on a status newer than the command
        cmd, self.pending = self.pending, None
        self._advance(cmd, blocked)

    def _on_idle(self):
        """Lockstep heartbeat: while stopped keep opening the grip; otherwise re-send the frame."""
        if time.monotonic() - self.last_publish < self.params["idle_republish"]:
            return
        if self.pending is not None:
            self._try_advance()
            if self.pending is not None and time.monotonic() - self.pending_since > self.params["monitor_timeout"]:
                cmd, self.pending = self.pending, None
                self._advance(cmd, self._blocked() or "no verdict on this frame from the safety monitor")
            return
        blocked = self._blocked()
        if blocked and blocked != "no safety status yet":
            self._advance(None, blocked)
        else:
            self._publish_frame(new=False)

    def _on_tick(self):
        cmd, self.latest_cmd = self.latest_cmd, None
        self._advance(cmd, self._blocked())

    def _advance(self, cmd, blocked):
        decided_on = self.seq
        max_pdc = self._frame_max_pdc  # of the frame as published (the one the monitor judged)
        delta = None
        if cmd is not None and cmd.mode == FingertipCommand.MODE_RELATIVE:
            delta = np.asarray(cmd.delta, float)
            if delta.shape != (2,) or not np.all(np.isfinite(delta)):
                blocked = blocked or f"malformed command delta {delta.tolist()}"
        elif cmd is not None:
            blocked = blocked or "absolute commands are not supported by the simulated task"
        if blocked:
            self.obs = self.hand.open_grip()
            self.refused += cmd is not None
            applied = False
        else:
            self.obs = self.hand.step(delta if delta is not None else np.zeros(2))
            self.applied += cmd is not None
            applied = cmd is not None
        self.sim_time += self.dt
        if self._log:
            self._log.write(json.dumps({"seq": decided_on, "cmd_seq": None if cmd is None else int(cmd.seq),
                                        "applied": applied, "max_pdc": max_pdc, "blocked": blocked,
                                        "sim_time": round(self.sim_time, 6), "wall": round(time.time(), 6)}) + "\n")
        self._check_own_limits()
        self._publish_frame()

    def _on_reset(self, request, response):
        width = request.object_width if request.object_width > 0 else (self.params["object_width"] or None)
        seed = int(request.seed) if request.seed >= 0 else None
        try:
            self.obs = self.hand.reset(seed=seed, object_width=width)
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            return response
        self.own_stop = ""
        self._check_own_limits()
        self.pending = None
        self._publish_frame()
        self._publish_dynamics(request.episode_id)
        response.success = not self.own_stop
        response.message = self.own_stop or f"episode {request.episode_id}: reset"
        response.object_width = float(self.obs.object_width)
        response.seq = self.seq
        return response

    # -- outputs -------------------------------------------------------------------------------
    def _publish_dynamics(self, episode_id):
        """Latched hand/dynamics after a reset: the episode's dynamics (drawn when randomised)."""
        msg = sim_dynamics.fill_message(HandDynamics(), self.hand.dynamics, self.hand.name,
                                        self.hand.dynamics_randomised, episode_id, self.seq)
        msg.header.stamp, msg.header.frame_id = self._stamp(), self.params["frame_id"]
        self.pub_dynamics.publish(msg)

    def _stamp(self):
        if self.lockstep:
            return Time(nanoseconds=int(round(self.sim_time * 1e9))).to_msg()
        return self.get_clock().now().to_msg()

    def _publish_frame(self, new=True):
        """Publish a new frame of the current observation, or (new=False) re-send the last one
        unchanged: a seq always names the same content."""
        if not new and self._last_msgs is not None:
            for pub, msg in zip((self.pub_js, self.pub_tips, self.pub_tac), self._last_msgs):
                pub.publish(msg)
            self.last_publish = time.monotonic()
            return
        self.seq += 1
        o = self.obs
        stamp = self._stamp()
        fid = self.params["frame_id"]
        if self.pub_clock is not None:
            self.pub_clock.publish(ClockMsg(clock=stamp))
        js = JointState()
        js.header.stamp, js.header.frame_id = stamp, fid
        js.name = list(o.joint_names)
        js.position = o.joint_positions.astype(float).tolist()
        js.velocity = o.joint_velocities.astype(float).tolist()
        js.effort = o.joint_efforts.astype(float).tolist()
        self.pub_js.publish(js)
        tips = FingertipState()
        tips.header.stamp, tips.header.frame_id = stamp, fid
        tips.seq = self.seq
        tips.finger_names = list(hand_spec.FINGERS)
        tips.positions = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in o.fingertip_positions]
        tips.dx, tips.dz = float(o.relative_tip[0]), float(o.relative_tip[1])
        tips.object_width = float(o.object_width)
        self.pub_tips.publish(tips)
        off = self.params["fault_pdc_offset"]
        pdc = np.clip(np.rint(o.pdc + off), 0, 65535).astype(int) if off else o.pdc
        arr = BioTacArray()
        arr.header.stamp, arr.header.frame_id = stamp, fid
        arr.seq = self.seq
        arr.finger_names = list(hand_spec.FINGERS)
        fingers = []
        for i, name in enumerate(hand_spec.FINGERS):
            bt = BioTac(finger_name=name, pdc=int(pdc[i]), tdc=int(o.tdc[i]), tac=int(o.tac[i]),
                        contact_force=float(o.normal_force[i]))
            bt.pac = o.pac[i].astype(np.uint16)
            bt.electrodes = o.electrodes[i].astype(np.uint16)
            fingers.append(bt)
        arr.fingers = fingers
        self._frame_max_pdc = float(np.max(pdc))
        self.pub_tac.publish(arr)
        self._last_msgs = (js, tips, arr)
        self.last_publish = time.monotonic()

    _last_msgs = None
    _frame_max_pdc = 0.0

    def close(self):
        if self._log:
            self._log.close()
        self.hand.close()


def main(args=None):
    return common.run_node(HandDriver, args)


if __name__ == "__main__":
    sys.exit(main())
