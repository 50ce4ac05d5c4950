"""Bad input over DDS (issue 7 item 2), a few hypothesis examples each: malformed messages into a
real safety monitor, policy executor and learner. The monitor never crashes and fails safe
(stopped); the executor keeps its policy; the learner keeps learning and its checkpoint."""

import atexit
import math
import time

import numpy as np
import pytest
from geometry_msgs.msg import Point
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from sensor_msgs.msg import JointState
from std_srvs.srv import Trigger

from dexrl_msgs.msg import (BioTac, BioTacArray, EpisodeSamples, FingertipCommand, FingertipState, PolicyParams,
                            SafetyStatus)
from dexrl_ros.nodes import common, fleet_io
from graph_util import NodeProcess, Probe

NAMES = ["index", "middle", "ring", "thumb"]
DDS = settings(max_examples=6, deadline=None, derandomize=True,
               suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])
nasty = st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 1e6, -5.0])


def frame(seq, pdc=2100, n=4, pac=22, el=19, tips=None, stamp_sec=None):
    arr = BioTacArray(seq=seq, finger_names=NAMES[:n] if n <= 4 else NAMES + ["extra"] * (n - 4))
    if stamp_sec is not None:
        arr.header.stamp.sec = stamp_sec
    fingers = []
    for i in range(n):
        bt = BioTac(finger_name=arr.finger_names[i], pdc=pdc, tdc=2500, tac=2048)
        bt.pac = np.full(pac, 2048, np.uint16)
        bt.electrodes = np.full(el, 3000, np.uint16)
        fingers.append(bt)
    arr.fingers = fingers
    t = FingertipState(seq=seq, finger_names=list(NAMES))
    pos = tips if tips is not None else [(0.1, 0.03, 0.03), (0.1, 0.0, 0.03), (0.1, -0.03, 0.03), (0.1, 0.02, 0.0)]
    t.positions = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in pos]
    return arr, t


class MonitorRig:
    def __init__(self, probe, ros_env, tmp_path):
        self.probe = probe
        self.status = probe.subscribe(SafetyStatus, common.TOPIC_SAFETY, common.QOS_LATCHED)
        n = probe.node
        self.pub_t = n.create_publisher(BioTacArray, common.TOPIC_TACTILE, common.QOS_STREAM)
        self.pub_f = n.create_publisher(FingertipState, common.TOPIC_FINGERTIPS, common.QOS_STREAM)
        self.pub_j = n.create_publisher(JointState, common.TOPIC_JOINT_STATES, common.QOS_STREAM)
        self.pub_c = n.create_publisher(FingertipCommand, common.TOPIC_COMMAND, common.QOS_STREAM)
        me = probe.node.get_name()  # the rig plays the driver and the executor: the expected publishers
        self.proc = NodeProcess("safety_monitor", ros_env, tmp_path, "safety_monitor.yaml",
                                {"stale_timeout": 2.0, "check_joint_limits": False, "sensor_publishers": [me],
                                 "command_publishers": [me]})
        probe.wait_for(lambda: all(p.get_subscription_count() for p in (self.pub_t, self.pub_f, self.pub_j, self.pub_c))
                       and self.status, 30, "the monitor")
        self.seq = 0

    def send(self, t, f):
        self.pub_f.publish(f)
        self.pub_t.publish(t)

    def healthy(self):
        """Good frames, a reset: the monitor is running and not stopped."""
        assert self.proc.alive(), self.proc.output()[-2000:]
        for _ in range(3):
            self.seq += 1
            self.send(*frame(self.seq))
            self.pub_j.publish(JointState(name=[f"joint_{i}.0" for i in range(16)], position=[0.1] * 16))
            self.probe.spin_for(0.01)
        seq = self.seq
        self.probe.wait_for(lambda: self.status[-1][1].judged_seq >= seq, 5, "frames judged")
        if self.status[-1][1].stopped:
            res = self.probe.call(Trigger, common.SRV_SAFETY_RESET, Trigger.Request())
            assert res.success, res.message
        self.probe.wait_for(lambda: not self.status[-1][1].stopped, 5, "not stopped")

    def expect_stop(self, what):
        self.probe.wait_for(lambda: self.status[-1][1].stopped, 5, f"a stop on {what}")
        assert self.proc.alive(), self.proc.output()[-2000:]
        m = self.status[-1][1]
        assert m.reason != SafetyStatus.REASON_NONE and m.reason_text


_rig = {}  # one monitor process for all examples of one test run


def _stop_rig():
    # also when the test fails half-way: a monitor left running in a domain that is leased again
    # later would answer for another graph's frames
    if "rig" in _rig:
        _rig["rig"].proc.stop()
        _rig.clear()


atexit.register(_stop_rig)


@DDS
@given(case=st.one_of(
    st.tuples(st.just("fingers"), st.sampled_from([0, 1, 3, 5])),
    st.tuples(st.just("names"), st.sampled_from([["", "middle", "ring", "thumb"], ["Index", "middle", "ring", "thumb"],
                                                 ["index", "index", "ring", "thumb"]])),
    st.tuples(st.just("pac"), st.sampled_from([0, 5, 21, 23, 200])),
    st.tuples(st.just("pdc"), st.sampled_from([4096, 30000, 65535, 2281])),
    st.tuples(st.just("tips"), nasty),
    st.tuples(st.just("joints"), nasty),
    st.tuples(st.just("joints_len"), st.sampled_from([0, 3, 15, 17, 100])),
    st.tuples(st.just("command"), nasty),
    st.tuples(st.just("command_len"), st.sampled_from([0, 1, 3, 10])),
))
def test_monitor_never_crashes_and_fails_safe(rclpy_context, ros_env, tmp_path, case):
    rig = _shared_rig(rclpy_context, ros_env, tmp_path)
    rig.healthy()
    kind, v = case
    rig.seq += 1
    if kind == "fingers":
        rig.send(*frame(rig.seq, n=v))
    elif kind == "names":  # issue 11: unknown / repeated names used to switch the checks off
        t, f = frame(rig.seq, pdc=3777)
        t.finger_names = v
        for b, n in zip(t.fingers, v):
            b.finger_name = n
        rig.send(t, f)
    elif kind == "pac":
        rig.send(*frame(rig.seq, pac=v))
    elif kind == "pdc":
        rig.send(*frame(rig.seq, pdc=v))
    elif kind == "tips":
        rig.send(*frame(rig.seq, tips=[(0.1, 0.03, v), (0.1, 0.0, 0.03), (0.1, -0.03, 0.03), (0.1, 0.02, 0.0)]))
    elif kind in ("joints", "joints_len"):
        q = [0.1] * 16 if kind == "joints" else [0.1] * v
        if kind == "joints":
            q[5] = v
        rig.pub_j.publish(JointState(name=[f"joint_{i}.0" for i in range(len(q))], position=q))
    else:
        d = [0.0, v] if kind == "command" else [0.0] * v
        rig.pub_c.publish(FingertipCommand(seq=rig.seq, mode=0, delta=d))
    rig.expect_stop(case)
    # latched: more good frames do not clear it
    rig.seq += 1
    rig.send(*frame(rig.seq))
    rig.probe.spin_for(0.1)
    assert rig.status[-1][1].stopped


@pytest.mark.parametrize("field,finger,value", [("pac", 2, 4096), ("electrodes", 0, 65535), ("pac", 3, 4095)])
def test_monitor_checks_every_count_of_every_finger(rclpy_context, ros_env, tmp_path, field, finger, value):
    """One count inside one finger's array, over DDS: above the 12-bit range it is a stop for
    OUT_OF_RANGE (the converter checks all fingers at once, and names the field only then); at
    4095 the frame is good."""
    rig = _shared_rig(rclpy_context, ros_env, tmp_path)
    rig.healthy()
    rig.seq += 1
    t, f = frame(rig.seq)
    getattr(t.fingers[finger], field)[5] = value
    rig.send(t, f)
    if value > 4095:
        rig.expect_stop(f"{field}[5] = {value}")
        assert rig.status[-1][1].reason == SafetyStatus.REASON_OUT_OF_RANGE
        assert field in rig.status[-1][1].reason_text, rig.status[-1][1].reason_text
    else:
        seq = rig.seq
        rig.probe.wait_for(lambda: rig.status[-1][1].judged_seq >= seq, 5, "the frame judged")
        assert not rig.status[-1][1].stopped, rig.status[-1][1].reason_text


def _shared_rig(rclpy_context, ros_env, tmp_path):
    """The one monitor process of this module's rig tests (made again for a new rclpy context)."""
    key = id(rclpy_context)
    if _rig.get("key") != key:
        if "rig" in _rig:
            _rig["rig"].proc.stop()
        _rig.clear()
        _rig.update(key=key, probe=Probe(rclpy_context, "bad_input_probe"))
        _rig["rig"] = MonitorRig(_rig["probe"], ros_env, tmp_path)
    return _rig["rig"]


def test_monitor_judges_content_not_stamps(rclpy_context, ros_env, tmp_path):
    """Header stamps in the far past or future: the verdict depends on the content and the
    receive time only (lockstep stamps are sim time); the watchdog still trips on silence."""
    probe = Probe(rclpy_context, "stamp_probe")
    try:
        rig = MonitorRig(probe, ros_env, tmp_path)
        rig.healthy()
        for sec in (0, 1, 2**31 - 1, 12345):
            rig.seq += 1
            rig.send(*frame(rig.seq, stamp_sec=sec))
        seq = rig.seq
        probe.wait_for(lambda: rig.status[-1][1].judged_seq >= seq, 5, "judged")
        assert not rig.status[-1][1].stopped
        rig.seq += 1
        rig.send(*frame(rig.seq, pdc=2400, stamp_sec=0))
        rig.expect_stop("over-pressure with a stamp of 1970")
        assert rig.status[-1][1].reason == SafetyStatus.REASON_OVER_PRESSURE
        rig.healthy()
        t0 = time.monotonic()
        probe.wait_for(lambda: rig.status[-1][1].stopped, 5, "the watchdog")
        assert rig.status[-1][1].reason == SafetyStatus.REASON_STALE and time.monotonic() - t0 >= 1.9
    finally:
        if "rig" in locals():
            rig.proc.stop()
        probe.close()


def _policy_msg(policy_id, **change):
    from builtin_interfaces.msg import Time

    from dexrl_ros.learning.features import RBFFeatures
    from dexrl_ros.learning.policy import GaussianPolicy
    from dexrl_ros.nodes.convert import policy_to_msg

    p = GaussianPolicy.initial(RBFFeatures.grid([0, 0, 0], [1, 1, 1], [2, 2, 2], 3.0), [-0.1, -0.1], [0.1, 0.1])
    d = p.to_dict()
    d.update(change, policy_id=policy_id)
    return policy_to_msg(d, Time())


def test_executor_and_learner_reject_bad_messages(rclpy_context, ros_env, tmp_path):
    """A few malformed policies into the executor, malformed episode samples into the learner:
    both log a rejection, stay alive, keep their state (the executor its policy, the learner its
    checkpoint and iteration)."""
    probe = Probe(rclpy_context, "bad_msgs_probe")
    procs = []
    try:
        pub_p = probe.node.create_publisher(PolicyParams, common.TOPIC_POLICY, common.QOS_LATCHED)
        pub_e = probe.node.create_publisher(EpisodeSamples, "/bad/episode_samples", fleet_io.samples_qos(100))
        # latched before the executor starts: it arrives with discovery, usually before the executor's
        # first look-up of the policy publishers, so it is "not taken" and must be delivered again
        pub_p.publish(_policy_msg("good"))
        ex = NodeProcess("policy_executor", ros_env, tmp_path, "policy_executor.yaml",
                         {"policy_publishers": ["bad_msgs_probe"]})
        procs.append(ex)
        ck = tmp_path / "ck.npz"
        ln = NodeProcess("learner", ros_env, tmp_path, "learner.yaml",
                         {"checkpoint": str(ck), "policy_out": "", "progress_csv": "", "stop_when_converged": False,
                          "samples_publishers": ["/bad_msgs_probe"]},
                         ros_args=["-r", "episode_samples:=/bad/episode_samples", "-r", "policy:=/learner_policy"])
        procs.append(ln)
        probe.wait_for(lambda: pub_p.get_subscription_count() and pub_e.get_subscription_count(), 30, "nodes")
        probe.wait_for(lambda: "in force" in ex.output(), 15, "the good policy in force")
        bad = [
            _policy_msg("nan", theta_mu=[math.nan] * 16),
            _policy_msg("short", theta_mu=[0.0] * 3),
            _policy_msg("not_pd", sigma=[1.0, 2.0, 2.0, 1.0]),
            _policy_msg("wide", action_low=[-5.0, -5.0], action_high=[5.0, 5.0]),
            _policy_msg("inf_sigma", sigma=[math.inf, 0.0, 0.0, 1e-4]),
        ]
        for m in bad:
            pub_p.publish(m)
            probe.wait_for(lambda m=m: f"rejected policy '{m.policy_id}'" in ex.output(), 10,
                           f"rejection of {m.policy_id}")
        assert ex.alive() and ex.output().count("in force") == 1, ex.output()[-2000:]
        # episodes reach the learner as EpisodeSamples (no files): wrong sizes, NaN, a huge n, no message
        for m in (EpisodeSamples(hand="h", key="h/r/e1", n=5, state_dim=3, action_dim=2),
                  EpisodeSamples(hand="h", key="h/r/e2", n=4294967295, state_dim=3, action_dim=2),
                  EpisodeSamples(hand="h", key="other/r/e3", n=0, state_dim=3, action_dim=2),
                  EpisodeSamples(hand="h", key="h/r/e4", n=1, state_dim=3, action_dim=2, s=[math.nan] * 3,
                                 a=[0.0] * 2, r=[0.0], s_next=[0.0] * 3, a_next=[0.0] * 2, terminal=[False],
                                 policy_ids=["x"], policy_counts=[1])):
            pub_e.publish(m)
        pub_e.publish(b"\x00\x01\x00\x00" + b"\xfe" * 40)
        probe.wait_for(lambda: ln.output().count("rejected an episode") + ln.output().count("not used") >= 5, 20,
                       "the learner's rejections")
        probe.spin_for(0.5)
        assert ln.alive(), ln.output()[-2000:]
        assert "Traceback" not in ln.output() and "Traceback" not in ex.output()
        assert not ck.exists(), "no iteration, no checkpoint from garbage"
    finally:
        for p in procs:
            p.stop()
        probe.close()


def test_zz_monitor_rig_teardown():
    if "rig" in _rig:
        assert _rig["rig"].proc.alive(), "the monitor survived every malformed message"
    _stop_rig()
