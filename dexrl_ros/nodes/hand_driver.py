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
              judged frame k (a SafetyStatus with judged_seq == k) and found it safe: an
              over-pressure state is never followed by another commanded step. While idle the
              last frame is re-sent every ``idle_republish`` s (same seq) as a heartbeat.

Safety (defence in depth; the rules are :mod:`dexrl_ros.lockstep`, docs/graph.md "Fail-closed rules")
    While the monitor reports a stop, or its status is not fresh (by receive time and by its
    wall-clock stamp: a zero or future stamp is never fresh), or claims a frame newer than the
    driver's, or a foreign publisher is on ``safety/status`` or ``command``, or the status stream
    switched monitor incarnation less than 2 s ago (a second live monitor in the domain, or a
    restart; also the first status after start), or the driver's own
    hard limits trip (``hard_pdc_limit`` on the TRUE simulated pdc, the workspace box widened by
    ``hard_workspace_margin``), or the command itself is outside the action bounds, no command is
    applied: each period moves the hand towards the open, safe posture instead. The driver's
    own stop is cleared by the next episode reset. Its limits are read-only (start-up values).

Test hooks exist only with the read-only start-up flag ``test_hooks`` (never on a real hand):
then ``test/fault_pdc_offset`` (std_msgs/Float64) adds that many counts to every published pdc
reading, a sensor fault the monitor must catch (the fault campaign's over-pressure pulses). The
driver's own hard limit keeps acting on the true pressure.

``command_log`` (a path) makes the driver append one JSON line per control period: the frame the
decision was taken on (seq, max pdc as published), whether a command was applied, and why not
(``blocked`` text and its ``reason`` code, dexrl_ros.reasons), with the sim time and the
wall-clock time of the decision. The fault campaign and test/adversarial read it.
"""

import json
import sys
import time

import numpy as np
from geometry_msgs.msg import Point
from rclpy.clock import Clock, ClockType
from rclpy.time import Time
from rosgraph_msgs.msg import Clock as ClockMsg
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64

from dexrl_msgs.msg import BioTac, BioTacArray, FingertipCommand, FingertipState, SafetyStatus
from dexrl_msgs.msg import HandDynamics
from dexrl_msgs.srv import ResetEpisode
from dexrl_ros import lockstep, reasons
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
    Param("rate", 100.0, "Control rate in realtime mode [Hz] (the Allegro driver's 100 Hz).", 1.0, 1000.0,
          read_only=True),
    Param("publish_clock", True, "Publish /clock with the simulated time in lockstep mode.", read_only=True),
    Param("monitor_timeout", 0.5, "Treat the safety monitor as dead when its last status is older than this [s].",
          0.01, 5.0, read_only=True),
    Param("require_monitor", True, "Apply no command without a fresh, non-stopped safety status.", read_only=True),
    Param("hard_pdc_limit", 2350.0, "The driver's own limit on the true pdc of any finger [raw counts] (above the "
          "monitor's; the monitor's pdc_ceiling must equal it).", 1.0, 4095.0, read_only=True),
    Param("hard_workspace_margin", 0.01, "The driver's own workspace box is the task's widened by this [m].", 0.0, 0.1,
          read_only=True),
    Param("idle_republish", 0.05, "Lockstep: re-send the last frame after this long without a command [s].",
          0.001, 10.0),
    Param("frame_id", "palm", "frame_id of the published headers.", read_only=True),
    Param("command_log", "", "If set, append one JSON line per control period to this file.", read_only=True),
    common.PUBLISHER_CHECK_PARAM,
    Param("status_publishers", ["safety_monitor"], "Nodes allowed to publish safety/status (relative to this "
          "node's namespace, or absolute).", read_only=True),
    Param("command_publishers", ["policy_executor"], "Nodes allowed to publish command.", read_only=True),
    Param("test_hooks", False, "Test-only fault injection (test/fault_pdc_offset). Never on a real hand.",
          read_only=True),
    Param("fault_pdc_offset", 0.0, "Test hook (needs test_hooks): counts added to every published pdc reading "
          "from the start; changed only through test/fault_pdc_offset.", -4095.0, 4095.0, read_only=True),
)


TOPIC_FAULT_PDC = "test/fault_pdc_offset"  # std_msgs/Float64, only with test_hooks


class HandDriver(common.DexrlNode):
    def __init__(self):
        super().__init__("hand_driver")
        p = self.params = common.declare_params(self, PARAMS)
        common.live_params(self, PARAMS, p)
        if p["fault_pdc_offset"] and not p["test_hooks"]:
            raise common.ParameterError("parameter 'fault_pdc_offset' is a test hook: it needs test_hooks:=true")
        try:
            self.sim_cfg = load_config(p["sim_config"] or None, backend=p["backend"], seed=p["seed"])
            self.hand = make_backend(p["backend"], self.sim_cfg)
        except (ValueError, OSError) as exc:
            raise common.ParameterError(f"cannot build the simulated hand: {exc}") from None
        self.thr = task.thresholds(self.sim_cfg)
        self.lockstep = p["timing_mode"] == "lockstep"
        self.dt = self.hand.control_dt
        self.sim_time = 0.0  # continuous over episodes
        self.wall = Clock(clock_type=ClockType.SYSTEM_TIME)
        # the frame counter starts at the wall clock in microseconds: a restarted driver's frames are
        # always newer than every frame of an earlier incarnation (with a restart at 0 the executor
        # ignored all new frames as old, and the monitor's judged_seq of the dead driver's frames
        # passed the lockstep gate for frames it had not judged)
        self.seq = time.time_ns() // 1000
        self.gate = lockstep.CommandGate(p["monitor_timeout"], float(self.thr["action_bound"]),
                                         p["require_monitor"], self.lockstep)
        self.fault_pdc_offset = float(p["fault_pdc_offset"])
        self.last_publish = time.monotonic()
        self.applied = 0
        self.refused = 0
        self.last_msgs = None  # (joint_states, fingertips, tactile) of the newest frame
        self.frame_max_pdc = 0.0  # of the newest frame as published (the one the monitor judged)
        self.log = open(p["command_log"], "a", buffering=1) if p["command_log"] else None

        self.pub_js = self.create_publisher(JointState, common.TOPIC_JOINT_STATES, common.QOS_STREAM)
        self.pub_tac = self.create_publisher(BioTacArray, common.TOPIC_TACTILE, common.QOS_STREAM)
        self.pub_tips = self.create_publisher(FingertipState, common.TOPIC_FINGERTIPS, common.QOS_STREAM)
        self.pub_clock = (
            self.create_publisher(ClockMsg, "/clock", 10) if (self.lockstep and p["publish_clock"]) else None
        )
        self.pub_dynamics = self.create_publisher(HandDynamics, sim_dynamics.TOPIC, common.QOS_LATCHED)
        self.create_subscription(FingertipCommand, common.TOPIC_COMMAND, self._on_command, common.QOS_STREAM)
        self.create_subscription(SafetyStatus, common.TOPIC_SAFETY, self._on_status, common.QOS_LATCHED)
        if p["test_hooks"]:
            self.create_subscription(Float64, TOPIC_FAULT_PDC, self._on_fault_pdc, common.QOS_STREAM)
            self.get_logger().warning("TEST HOOKS ON (test_hooks:=true): sensor faults can be injected")
        self.create_service(ResetEpisode, common.SRV_HAND_RESET, self._on_reset)
        self.guard = common.PublisherGuard(self, {common.TOPIC_SAFETY: p["status_publishers"],
                                                  common.TOPIC_COMMAND: p["command_publishers"]}, self._on_publishers)
        width = p["object_width"] or None
        self.obs = self.hand.reset(seed=p["seed"], object_width=width)
        if self.lockstep:
            self.create_timer(min(p["idle_republish"], p["monitor_timeout"] / 2), self._on_idle)
        else:
            self.create_timer(1.0 / p["rate"], self._on_tick)
        self._publish_frame()
        self._publish_dynamics(0)
        self.get_logger().info(
            f"hand driver up: backend={p['backend']}, {p['timing_mode']}, "
            f"object width {self.obs.object_width * 1000:.1f} mm"
        )

    # -- safety gate ---------------------------------------------------------------------------
    def _now(self):
        return time.monotonic(), self.wall.now().nanoseconds * 1e-9

    def _own_limits(self):
        """The driver's hard limits on the TRUE simulated state (not the published reading)."""
        m = self.params["hard_workspace_margin"]
        block = lockstep.hard_limit(self.obs.pdc, self.obs.fingertip_positions[list(task.WORKSPACE_FINGERS)],
                                    self.params["hard_pdc_limit"], self.thr["workspace_min"] - m,
                                    self.thr["workspace_max"] + m)
        if block is not None:
            self.get_logger().error(block.text, throttle_duration_sec=1.0)
        return block

    def _on_publishers(self, topic, ok, text):
        enforce = self.params["publisher_check"] == "enforce"
        if not ok:
            self.get_logger().error(text + ("" if enforce else " (publisher_check: detect only)"))
        elif topic in self.gate.foreign:
            self.get_logger().info(f"{topic}: only the expected publishers again")
        if enforce:
            self.gate.set_foreign(topic, None if ok else lockstep.Block(reasons.FOREIGN_PUBLISHER, text))

    # -- inputs --------------------------------------------------------------------------------
    def _on_fault_pdc(self, msg):
        self.fault_pdc_offset = float(np.clip(msg.data, -4095.0, 4095.0)) if np.isfinite(msg.data) else 0.0

    def _on_status(self, msg):
        st = msg.header.stamp
        switch = self.gate.stream_switch
        self.gate.on_status(lockstep.Status(bool(msg.stopped), int(msg.judged_seq), int(msg.reason),
                                            str(msg.reason_text), st.sec + st.nanosec * 1e-9, time.monotonic(),
                                            int(msg.seq), int(msg.incarnation)))
        if self.gate.stream_switch is not switch and self.gate.stream_switch.reason == reasons.FOREIGN_PUBLISHER:
            self.get_logger().error(self.gate.stream_switch.text, throttle_duration_sec=2.0)
        if self.lockstep:
            self._run(self.gate.poll(*self._now()))

    def _on_command(self, msg):
        cmd = lockstep.Command(int(msg.seq), int(msg.mode), tuple(msg.delta), time.monotonic())
        if self.gate.on_command(cmd) and self.lockstep:
            self._run(self.gate.poll(*self._now()))

    def _on_idle(self):
        """Lockstep heartbeat: while stopped keep opening the grip; otherwise re-send the frame."""
        if time.monotonic() - self.last_publish < self.params["idle_republish"]:
            return
        self._run(self.gate.idle(*self._now()))

    def _on_tick(self):
        self._run(self.gate.tick(*self._now()))

    def _run(self, d):
        if d is None:
            return
        if d.kind == "republish":
            self._publish_frame(new=False)
            return
        cmd = d.command
        if d.applied:
            self.obs = self.hand.step(np.asarray(cmd.delta, float) if cmd is not None else np.zeros(2))
            self.applied += cmd is not None
        else:
            self.obs = self.hand.open_grip()
            self.refused += cmd is not None
        self.sim_time += self.dt
        if self.log:
            self.log.write(json.dumps({
                "seq": self.seq, "cmd_seq": None if cmd is None else cmd.seq,
                "applied": bool(d.applied and cmd is not None),
                "max_pdc": self.frame_max_pdc, "blocked": "" if d.block is None else d.block.text,
                "reason": 0 if d.block is None else d.block.reason,
                "sim_time": round(self.sim_time, 6), "wall": round(time.time(), 6)}) + "\n")
        self.gate.set_own_stop(self._own_limits())
        self._publish_frame()

    def _on_reset(self, request, response):
        width = request.object_width if request.object_width > 0 else (self.params["object_width"] or None)
        seed = int(request.seed) if request.seed >= 0 else None
        try:
            self.obs = self.hand.reset(seed=seed, object_width=width)
        except ValueError as exc:
            response.success, response.message = False, str(exc)
            return response
        block = self._own_limits()
        self.gate.reset_episode(block)
        self._publish_frame()
        self._publish_dynamics(request.episode_id)
        response.success = block is None
        response.message = block.text if block else f"episode {request.episode_id}: reset"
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
        if not new and self.last_msgs is not None:
            for pub, msg in zip((self.pub_js, self.pub_tips, self.pub_tac), self.last_msgs):
                pub.publish(msg)
            self.last_publish = time.monotonic()
            return
        self.seq += 1
        self.gate.new_frame(self.seq)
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
        off = self.fault_pdc_offset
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
        self.frame_max_pdc = float(np.max(pdc))
        self.pub_tac.publish(arr)
        self.last_msgs = (js, tips, arr)
        self.last_publish = time.monotonic()

    def close(self):
        log, self.log = self.log, None  # run_node spins a little after close(): decisions then are not logged
        if log:
            log.close()
        self.hand.close()


def main(args=None):
    return common.run_node(HandDriver, args)


if __name__ == "__main__":
    sys.exit(main())
