"""Topic-level integration tests of the node graph: real node processes, each test in its own
ROS_DOMAIN_ID, localhost only. The kinematic backend keeps them fast; the MuJoCo backend runs
in test_graph_mujoco.py."""

import json
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from rclpy.qos import DurabilityPolicy, QoSProfile, ReliabilityPolicy
from sensor_msgs.msg import JointState
from std_msgs.msg import Float64
from std_srvs.srv import Trigger

from dexrl_msgs.msg import (BioTac, BioTacArray, FingertipCommand, FingertipState, PolicyParams, SafetyStatus,
                            TaskState)
from dexrl_msgs.srv import ResetEpisode
from dexrl_ros.nodes import common
from dexrl_ros.nodes.convert import policy_to_msg

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from graph_util import NodeProcess  # noqa: E402

KIN = {"backend": "kinematic"}
#: the status as a log: transient_local like the monitor's, but deep, so no verdict is overwritten
STATUS_LOG_QOS = QoSProfile(depth=1000, reliability=ReliabilityPolicy.RELIABLE,
                            durability=DurabilityPolicy.TRANSIENT_LOCAL)


def set_param(probe, node, name, value):
    v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
    res = probe.call(SetParameters, f"/{node}/set_parameters",
                     SetParameters.Request(parameters=[Parameter(name=name, value=v)]))
    assert res.results[0].successful, res.results[0].reason


def start(procs, *args, **kw):
    p = NodeProcess(*args, **kw)
    procs.append(p)
    return p


def test_driver_publishes_at_configured_rate_in_realtime(procs, probe, ros_env, tmp_path):
    # 40 Hz, not the default 100: a driver that ignored the parameter would fail. The bounds are
    # wide (a loaded machine delays a timer; it never runs one faster): the test is about the
    # parameter being honoured, not about timing precision
    js = probe.subscribe(JointState, common.TOPIC_JOINT_STATES, common.QOS_STREAM)
    tac = probe.subscribe(BioTacArray, common.TOPIC_TACTILE, common.QOS_STREAM)
    start(procs, "hand_driver", ros_env, tmp_path, "hand_driver.yaml",
          dict(KIN, timing_mode="realtime", rate=40.0, require_monitor=False))
    probe.wait_for(lambda: len(tac) > 10, 20, "tactile frames")
    js.clear(), tac.clear()
    probe.spin_for(2.0)
    for box in (js, tac):
        t = np.array([x[0] for x in box])
        rate = (len(t) - 1) / (t[-1] - t[0])
        assert 28.0 < rate < 46.0, f"{rate:.1f} Hz"
    m = js[-1][1]
    assert list(m.name) == [f"joint_{i}.0" for i in range(16)] and len(m.position) == 16
    frame = tac[-1][1]
    assert list(frame.finger_names) == ["index", "middle", "ring", "thumb"]
    assert all(len(f.pac) == 22 and len(f.electrodes) == 19 for f in frame.fingers)
    seqs = [x[1].seq for x in tac]
    assert np.all(np.diff(seqs) == 1), "realtime frames are consecutive"


class LockstepClient:
    """The test plays the executor: a zero command for every new frame, once the monitor has
    judged it (as the executor's handshake does): answering faster lets the kinematic driver
    step at ~500 frames/s while its commands are held, and the monitor, three inputs at that
    rate on a loaded machine, stops the hand for an input overrun."""

    def __init__(self, probe):
        self.probe = probe
        self.tac = probe.subscribe(BioTacArray, common.TOPIC_TACTILE, common.QOS_STREAM)
        self.status = probe.subscribe(SafetyStatus, common.TOPIC_SAFETY, STATUS_LOG_QOS)
        self.pub = probe.node.create_publisher(FingertipCommand, common.TOPIC_COMMAND, common.QOS_STREAM)
        self.sent = set()

    def pump(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.probe.executor.spin_once(timeout_sec=0.01)
            if self.tac:
                seq = self.tac[-1][1].seq
                judged = self.status[-1][1].judged_seq if self.status else -1
                if seq not in self.sent and judged >= seq:
                    self.sent.add(seq)
                    self.pub.publish(FingertipCommand(seq=seq, mode=0))


def read_log(path):
    return [json.loads(line) for line in Path(path).read_text().splitlines() if line.strip()]


def test_injected_over_pressure_latches_stop_and_blocks_commands(procs, probe, ros_env, tmp_path):
    log = tmp_path / "cmd.jsonl"
    client = LockstepClient(probe)
    # the probe plays the executor: it is the expected command publisher here
    start(procs, "safety_monitor", ros_env, tmp_path, "safety_monitor.yaml", {"command_publishers": ["probe"]})
    start(procs, "hand_driver", ros_env, tmp_path, "hand_driver.yaml",
          dict(KIN, command_log=str(log), test_hooks=True, command_publishers=["probe"]))
    fault = probe.node.create_publisher(Float64, "test/fault_pdc_offset", common.QOS_STREAM)
    probe.wait_for(lambda: client.status and client.tac and fault.get_subscription_count(), 20, "driver and monitor")
    client.pump(0.5)
    first = client.status[0][1]
    assert first.stopped and first.reason == SafetyStatus.REASON_STARTUP, "a monitor starts stopped"
    assert not [e for e in read_log(log) if e["applied"]], "nothing is applied before the first reset"
    # a monitor that starts while the driver already publishes takes the frames queued meanwhile in
    # one run: an input overrun, which refuses resets for its 1 s hold (the executor retries, so
    # do we; any other refusal fails)
    res = probe.call(Trigger, common.SRV_SAFETY_RESET, Trigger.Request())
    end = time.monotonic() + 5.0
    while not res.success and "input overrun" in res.message and time.monotonic() < end:
        client.pump(0.2)
        res = probe.call(Trigger, common.SRV_SAFETY_RESET, Trigger.Request())
    assert res.success, res.message
    # the driver holds commands for 2 s after the first status of a monitor incarnation (the
    # status-stream rule, docs/graph.md): lockstep advances once that hold is over
    end = time.monotonic() + 6.0
    while len([e for e in read_log(log) if e["applied"]]) <= 20 and time.monotonic() < end:
        client.pump(0.2)
    n_before = len([e for e in read_log(log) if e["applied"]])
    assert n_before > 20, "lockstep advanced with commands"
    assert not client.status[-1][1].stopped
    t_fault = time.time()
    fault.publish(Float64(data=600.0))  # the test hook: every published pdc reading now > 2280
    client.pump(1.0)
    _, first_bad = next((t, m) for t, m in client.tac if max(f.pdc for f in m.fingers) > 2280)
    stopped = [(t, m) for t, m in client.status if m.stopped and t > t_fault]
    assert stopped, "the monitor latched a stop"
    t_stop, trip = stopped[0]
    assert trip.reason == SafetyStatus.REASON_OVER_PRESSURE and trip.value > 2280 and trip.threshold == 2280
    assert trip.judged_seq in (first_bad.seq - 1, first_bad.seq), "tripped on the first over-pressure frame"
    # how fast the stop is on the wire is a benchmark (benchmarks/bench_graph.py), not asserted here:
    # what must hold is the order (judged on the first bad frame, no command applied after it)
    entries = read_log(log)
    assert not [e for e in entries if e["applied"] and e["seq"] >= first_bad.seq], "no command after over-pressure"
    assert [e for e in entries if e["seq"] >= first_bad.seq], "the driver kept opening the grip"
    res = probe.call(Trigger, common.SRV_SAFETY_RESET, Trigger.Request())
    assert not res.success and "still holds" in res.message
    fault.publish(Float64(data=0.0))
    client.pump(0.5)
    res = probe.call(Trigger, common.SRV_SAFETY_RESET, Trigger.Request())
    assert res.success, res.message
    probe.wait_for(lambda: not client.status[-1][1].stopped, 5, "status cleared")
    # the driver's own hard limit acts on the TRUE pressure: a sensor fault does not trip it
    assert not any("driver hard limit" in (e["blocked"] or "") for e in read_log(log))
    res = probe.call(ResetEpisode, common.SRV_HAND_RESET, ResetEpisode.Request(episode_id=1, seed=3))
    assert res.success, res.message
    client.pump(0.5)
    later = [e for e in read_log(log) if e["applied"] and e["seq"] > first_bad.seq]
    assert later, "commands are applied again after both resets"


def _frame(seq, pdc=2100):
    arr = BioTacArray(seq=seq, finger_names=["index", "middle", "ring", "thumb"])
    fingers = []
    for name in arr.finger_names:
        bt = BioTac(finger_name=name, pdc=pdc, tdc=2500, tac=2048)
        bt.pac = np.full(22, 2048, np.uint16)
        bt.electrodes = np.full(19, 3000, np.uint16)
        fingers.append(bt)
    arr.fingers = fingers
    tips = FingertipState(seq=seq, finger_names=list(arr.finger_names))
    from geometry_msgs.msg import Point

    tips.positions = [Point(x=0.1, y=0.03, z=0.03), Point(x=0.1, y=0.0, z=0.03), Point(x=0.1, y=-0.03, z=0.03),
                      Point(x=0.1, y=0.02, z=0.0)]
    return arr, tips


def test_stale_sensor_trips_watchdog(procs, probe, ros_env, tmp_path):
    status = probe.subscribe(SafetyStatus, common.TOPIC_SAFETY, common.QOS_LATCHED)
    pub_t = probe.node.create_publisher(BioTacArray, common.TOPIC_TACTILE, common.QOS_STREAM)
    pub_f = probe.node.create_publisher(FingertipState, common.TOPIC_FINGERTIPS, common.QOS_STREAM)
    start(procs, "safety_monitor", ros_env, tmp_path, "safety_monitor.yaml",
          {"stale_timeout": 0.3, "sensor_publishers": ["probe"]})
    probe.wait_for(lambda: pub_t.get_subscription_count() and pub_f.get_subscription_count() and status, 20, "monitor")

    def frames(seqs):
        for seq in seqs:
            t, f = _frame(seq)
            pub_f.publish(f), pub_t.publish(t)
            t_sent = time.time()
            probe.spin_for(0.01)
        probe.wait_for(lambda: status[-1][1].judged_seq == seqs[-1], 5, "frames judged")
        return t_sent

    frames(range(1, 11))
    assert status[-1][1].stopped and status[-1][1].reason == SafetyStatus.REASON_STARTUP
    res = probe.call(Trigger, common.SRV_SAFETY_RESET, Trigger.Request())  # frames keep coming: not stale
    assert res.success, res.message
    t_last = frames(range(11, 21))
    assert not status[-1][1].stopped
    probe.wait_for(lambda: status[-1][1].stopped, 5, "watchdog")
    stop_t, msg = next((t, m) for t, m in status if m.stopped and t > t_last)
    assert msg.reason == SafetyStatus.REASON_STALE
    # not before the timeout; that it trips at all (within 5 s) is the wait above; how soon after
    # the timeout is a speed figure, not asserted
    assert stop_t - t_last >= 0.3, "no stale stop before the 0.3 s timeout"
    probe.spin_for(0.3)
    assert status[-1][1].stopped, "latched"


def _const_policy(mean, policy_id, std=1e-3):
    """A policy whose mean is (almost exactly) ``mean`` everywhere: one very wide RBF."""
    return {
        "kind": "gaussian",
        "features": {"kind": "centres", "lower": [0.0, 0.0, 0.0], "upper": [1.0, 1.0, 1.0], "counts": [],
                     "variances": [1e8, 1e8, 1e8], "centres": [0.5, 0.5, 0.5]},
        "action_dim": 2, "theta_mu": list(mean), "sigma": [std**2, 0.0, 0.0, std**2],
        "action_low": [-0.1, -0.1], "action_high": [0.1, 0.1], "iteration": 1, "policy_id": policy_id,
    }


def test_executor_switches_policy_and_rejects_malformed(procs, probe, ros_env, tmp_path):
    states = probe.subscribe(TaskState, common.TOPIC_TASK_STATE, common.QOS_STREAM)
    cmds = probe.subscribe(FingertipCommand, common.TOPIC_COMMAND, common.QOS_STREAM)
    pub = probe.node.create_publisher(PolicyParams, common.TOPIC_POLICY, common.QOS_LATCHED)
    start(procs, "safety_monitor", ros_env, tmp_path, "safety_monitor.yaml")
    # realtime (100 Hz): the probe keeps up with it, so "after the switch" by receive time is exact
    # (a lockstep graph outruns a Python probe, whose queue then lags by more than a step)
    start(procs, "hand_driver", ros_env, tmp_path, "hand_driver.yaml", dict(KIN, timing_mode="realtime"))
    ex = start(procs, "policy_executor", ros_env, tmp_path, "policy_executor.yaml",
               {"explore": False, "policy_publishers": ["probe"]})
    pub.publish(policy_to_msg(_const_policy([0.0, 0.001], "A")))
    probe.wait_for(lambda: len(states) > 30, 30, "samples under policy A")
    assert {m.policy_id for _, m in states} == {"A"}
    assert np.allclose([m.delta[1] for _, m in cmds], 0.001, atol=1e-6)
    t_switch = time.time()
    pub.publish(policy_to_msg(_const_policy([0.0, -0.001], "B")))
    probe.wait_for(lambda: any(m.policy_id == "B" for _, m in states), 10, "policy B in force")
    after = [m for t, m in cmds if t > t_switch]
    i = next(k for k, m in enumerate(after) if m.delta[1] < 0)
    assert all(m.delta[1] < 0 for m in after[i:]), "once switched, every command is B's"
    assert i <= 2, "the switch happens on the next step (allowing for commands in flight)"
    bad = policy_to_msg(_const_policy([0.0, 0.001], "C"))
    bad.sigma = [1.0, 2.0, 2.0, 1.0]  # symmetric but not positive definite
    pub.publish(bad)
    wrong_dims = policy_to_msg(_const_policy([0.0, 0.001], "D"))
    wrong_dims.theta_mu = [0.0, 0.001, 0.5]
    probe.spin_for(0.2)
    pub.publish(wrong_dims)
    n = len(states)
    probe.spin_for(1.5)
    assert len(states) > n + 20
    assert {m.policy_id for _, m in states[n:]} == {"B"}, "malformed policies leave B in force"
    out = ex.output()
    assert "rejected policy 'C'" in out and "not positive definite" in out
    assert "rejected policy 'D'" in out and "theta_mu" in out


def test_namespaces_keep_two_hands_apart(procs, probe, ros_env, tmp_path):
    one = probe.subscribe(BioTacArray, "/hand1/tactile", common.QOS_STREAM)
    two = probe.subscribe(BioTacArray, "/hand2/tactile", common.QOS_STREAM)
    bare = probe.subscribe(BioTacArray, "/tactile", common.QOS_STREAM)
    for ns, width in (("/hand1", 0.025), ("/hand2", 0.035)):
        start(procs, "hand_driver", ros_env, tmp_path, "hand_driver.yaml",
              dict(KIN, timing_mode="realtime", require_monitor=False, object_width=width),
              ros_args=["-r", f"__ns:={ns}"])
    for ns in ("/hand1", "/hand2"):
        probe.subscribe(FingertipState, f"{ns}/fingertips", common.QOS_STREAM)
    probe.wait_for(lambda: len(one) > 10 and len(two) > 10, 20, "both hands")
    probe.spin_for(0.3)
    assert not bare, "nothing on the un-namespaced topic"
    for ns, width in (("/hand1", 0.025), ("/hand2", 0.035)):
        assert probe.inbox[f"{ns}/fingertips"][-1][1].object_width == pytest.approx(width)


def test_dx_desired_is_a_live_parameter(procs, probe, ros_env, tmp_path):
    states = probe.subscribe(TaskState, common.TOPIC_TASK_STATE, common.QOS_STREAM)
    pub = probe.node.create_publisher(PolicyParams, common.TOPIC_POLICY, common.QOS_LATCHED)
    start(procs, "safety_monitor", ros_env, tmp_path, "safety_monitor.yaml")
    # realtime: the probe keeps up, so the samples it has are the newest (see the policy switch test)
    start(procs, "hand_driver", ros_env, tmp_path, "hand_driver.yaml", dict(KIN, timing_mode="realtime"))
    start(procs, "policy_executor", ros_env, tmp_path, "policy_executor.yaml",
          {"explore": False, "policy_publishers": ["probe"]})
    pub.publish(policy_to_msg(_const_policy([0.0, 0.0], "Z")))
    probe.wait_for(lambda: len(states) > 10, 30, "samples")
    assert {m.dx_desired for _, m in states} == {0.0}
    set_param(probe, "policy_executor", "dx_desired", 0.004)
    n = len(states)
    probe.wait_for(lambda: len(states) > n + 10, 10, "more samples")
    later = [m for _, m in states[n + 3:]]
    assert later and all(m.dx_desired == pytest.approx(0.004) for m in later)
    assert all(m.state_raw[2] == pytest.approx(0.004) for m in later)


def test_restarted_executor_never_repeats_an_episode_id(procs, probe, ros_env, tmp_path):
    """kill -9 of the executor mid-episode, with no collector running (so no announcement history
    to continue from): the restarted executor continues after the ids in its episode_id_file."""
    states = probe.subscribe(TaskState, common.TOPIC_TASK_STATE, common.QOS_STREAM)
    pub = probe.node.create_publisher(PolicyParams, common.TOPIC_POLICY, common.QOS_LATCHED)
    start(procs, "safety_monitor", ros_env, tmp_path, "safety_monitor.yaml")
    start(procs, "hand_driver", ros_env, tmp_path, "hand_driver.yaml", KIN)
    pub.publish(policy_to_msg(_const_policy([0.0, 0.0], "Z")))
    params = {"explore": False, "episode_steps": 10, "samples_per_policy": 0, "policy_publishers": ["probe"]}
    ex = start(procs, "policy_executor", ros_env, tmp_path, "policy_executor.yaml", params)
    probe.wait_for(lambda: len({m.episode_id for _, m in states}) >= 3, 30, "three episodes")
    ex.kill()
    # the probe takes messages only while it spins: states the dead executor sent before the kill
    # may still wait in its reader queue, and would count as "after the restart"
    probe.spin_for(1.0)
    first = {m.episode_id for _, m in states}
    record = json.loads((tmp_path / "bags" / "policy_executor_episode_id.json").read_text())
    assert record["last_episode_id"] == max(first), "the default record (relative to the cwd) holds the last id"
    n = len(states)
    start(procs, "policy_executor", ros_env, tmp_path, "policy_executor.yaml", params)
    probe.wait_for(lambda: len({m.episode_id for _, m in states[n:]}) >= 2, 30, "episodes after the restart")
    second = [m.episode_id for _, m in states[n:]]
    assert min(second) == max(first) + 1, "ids continue right after the last one started"
    assert second == sorted(second)


def test_executor_refuses_a_corrupt_episode_id_file(procs, ros_env, tmp_path):
    bad = tmp_path / "ids.json"
    bad.write_text('{"last_episode_id": -3}')
    ex = start(procs, "policy_executor", ros_env, tmp_path, "policy_executor.yaml", {"episode_id_file": str(bad)})
    assert ex.proc.wait(20) == 2
    out = ex.output()
    assert "episode_id_file" in out and str(bad) in out and "-3" in out
    assert bad.read_text() == '{"last_episode_id": -3}', "the file is left for the user to look at"
