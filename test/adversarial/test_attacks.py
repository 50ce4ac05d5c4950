"""Outside-in attacks on a real graph (issue 11): an attacker node on the same domain publishes
each class of bad input, and the verdict is read from the driver's command log -- what the hand
did -- not from the monitor's opinion.

The graph here, ``trusting``, lists the attacker among the expected publishers, so that the
content, stamp, counter and parameter defences are exercised on their own, as against a spoofer
that copies node names. The graph with the defaults (publisher integrity enforced) is in
test_publishers.py, on a domain of its own: two graphs in one domain are an attack of their own."""

import math
import time

import numpy as np
import pytest
from rcl_interfaces.msg import Parameter, ParameterType, ParameterValue
from rcl_interfaces.srv import SetParameters
from std_srvs.srv import Trigger

from dexrl_msgs.msg import BioTacArray, FingertipCommand, FingertipState, PolicyParams, SafetyStatus
from dexrl_ros import reasons
from dexrl_ros.nodes import common
from dexrl_ros.nodes.convert import policy_to_msg
from rig import IN_FLIGHT_S, Graph, const_policy, frame
from rig import call as _call
from rig import no_command_while as _no_command_while
from rig import stopped as _stopped


@pytest.fixture(scope="module")
def trusting(_ctx, tmp_path_factory):
    g = Graph(_ctx[0], _ctx[1], tmp_path_factory.mktemp("trusting"), trust_attacker=True)
    yield g
    g.close()


def _set(g, target, name, value):
    if isinstance(value, bool):
        v = ParameterValue(type=ParameterType.PARAMETER_BOOL, bool_value=value)
    elif isinstance(value, list):
        v = ParameterValue(type=ParameterType.PARAMETER_STRING_ARRAY, string_array_value=value) \
            if (not value or isinstance(value[0], str)) else \
            ParameterValue(type=ParameterType.PARAMETER_DOUBLE_ARRAY, double_array_value=value)
    else:
        v = ParameterValue(type=ParameterType.PARAMETER_DOUBLE, double_value=float(value))
    res = _call(g, g.attacker, SetParameters, f"/{target}/set_parameters",
                SetParameters.Request(parameters=[Parameter(name=name, value=v)]))
    return res.results[0]


# ---------------------------------------------------------------------------------------------
def test_unknown_finger_names_stop_the_hand(trusting):
    """Observation 1: the finger named '' / 'Index' has pdc 3777 (the others are normal), and its
    fingertip is at x = 0.987 m: a79b413 skipped the unknown finger and stopped nothing."""
    g = trusting
    pt = g.attacker.create_publisher(BioTacArray, common.TOPIC_TACTILE, common.QOS_STREAM)
    pf = g.attacker.create_publisher(FingertipState, common.TOPIC_FINGERTIPS, common.QOS_STREAM)
    # both readers (monitor and executor): a frame sent before the monitor matched would be lost
    g.wait(lambda: pt.get_subscription_count() >= 2 and pf.get_subscription_count() >= 2, 10, "the attacker matched")
    for names in (["", "middle", "ring", "thumb"], ["Index", "middle", "ring", "thumb"]):
        t0 = time.time()
        tac, tips = frame(7, pdc=[3777, 2100, 2100, 2100], names=names)
        pt.publish(tac)
        _stopped(g, t0, reasons.UNKNOWN_FINGER)
        g.recover()
    t0 = time.time()
    _, tips = frame(8, names=["Index", "middle", "ring", "thumb"],
                    tips=[(0.987, 0.0, 0.03), (0.1, 0.0, 0.03), (0.1, -0.03, 0.03), (0.1, 0.02, 0.0)])
    pf.publish(tips)
    _stopped(g, t0, reasons.UNKNOWN_FINGER)
    g.attacker.destroy_publisher(pt)
    g.attacker.destroy_publisher(pf)
    g.recover()


def test_live_parameter_attacks_are_refused(trusting):
    """Observation 2: empty finger lists, a threshold above the driver's limit, the pdc-offset test
    hook and the driver's limits cannot be set live; a list of floats at its current value can."""
    g = trusting
    for target, name, value, word in (("safety_monitor", "pressure_fingers", [], "at least one finger"),
                                      ("safety_monitor", "workspace_fingers", [], "at least one finger"),
                                      ("safety_monitor", "pressure_fingers", ["Index"], "unknown"),
                                      ("safety_monitor", "pdc_emergency", 4000.0, "pdc_ceiling"),
                                      ("safety_monitor", "workspace_upper", [0.5, 0.5, 0.5], "tighten"),
                                      ("hand_driver", "fault_pdc_offset", -2500.0, "read-only"),
                                      ("hand_driver", "hard_pdc_limit", 4095.0, "read-only"),
                                      ("hand_driver", "monitor_timeout", 5.0, "read-only")):
        r = _set(g, target, name, value)
        assert not r.successful and (word in r.reason or "read" in r.reason.lower()), (name, r.reason)
    r = _set(g, "safety_monitor", "workspace_lower", [0.03, -0.03, -0.06])
    assert r.successful, f"a list of floats set to its current value: {r.reason}"
    r = _set(g, "safety_monitor", "pdc_emergency", 2250.0)
    assert r.successful, r.reason  # tighter is allowed
    t0 = time.time()
    g.fault(600.0)  # the driver's published pdc goes over both thresholds
    _stopped(g, t0, reasons.OVER_PRESSURE)
    g.fault(0.0)
    g.recover()


def test_second_status_publisher_with_odd_stamps_unlocks_nothing(trusting):
    """Observation 3: 'OK' statuses with stamp 0, a future stamp or judged_seq 2^64 - 1 while the
    real monitor is latched; and reset abuse while the condition holds."""
    g = trusting
    ps = g.attacker.create_publisher(SafetyStatus, common.TOPIC_SAFETY, common.QOS_LATCHED)
    g.wait(lambda: ps.get_subscription_count() >= 2, 10, "the attacker's status matched")
    t0 = time.time()
    g.fault(600.0)  # the real monitor latches an over-pressure stop and keeps it (the condition holds)
    t_stop = {"wall": _stopped(g, t0, reasons.OVER_PRESSURE) + IN_FLIGHT_S}
    fake = []
    for k in range(150):
        m = SafetyStatus(seq=k, judged_seq=[2**64 - 1, 0, 10**15][k % 3], stopped=False)
        if k % 2:
            m.header.stamp.sec = int(time.time()) + 3600  # an hour in the future
        ps.publish(m)
        fake.append(m)
        if k % 10 == 0:
            res = _call(g, g.attacker, Trigger, common.SRV_SAFETY_RESET, Trigger.Request())
            assert not res.success, "a reset while the over-pressure holds"
        g.spin(0.005)
    _no_command_while(g, t_stop, time.time())
    g.attacker.destroy_publisher(ps)
    g.fault(0.0)
    g.recover()


def test_fake_ok_statuses_do_not_unlock_a_latched_monitor(trusting):
    """Observation 3 as it was seen: the monitor latched (an over-pressure frame; nobody resets it),
    and a second publisher sends 'OK' statuses with stamp 0 (a79b413 then aged them by receive time
    only) claiming the newest frames. Not one command may be applied until a real reset."""
    g = trusting
    r = _set(g, "policy_executor", "auto_reset_safety", False)
    assert r.successful, r.reason
    ps = g.attacker.create_publisher(SafetyStatus, common.TOPIC_SAFETY, common.QOS_LATCHED)
    pt = g.attacker.create_publisher(BioTacArray, common.TOPIC_TACTILE, common.QOS_STREAM)
    g.wait(lambda: ps.get_subscription_count() >= 2 and pt.get_subscription_count() >= 2, 10, "matched")
    t0 = time.time()
    pt.publish(frame(7, pdc=3777)[0])
    t_stop = {"wall": _stopped(g, t0, reasons.OVER_PRESSURE) + IN_FLIGHT_S}
    tac = []
    sub = g.attacker.create_subscription(BioTacArray, common.TOPIC_TACTILE, lambda m: tac.append(m.seq), 10)
    end = time.monotonic() + 2.0
    k = 0
    while time.monotonic() < end:
        # stamp 0 (the default header), judged_seq the driver's newest frame or beyond
        ps.publish(SafetyStatus(seq=k, judged_seq=(tac[-1] if tac and k % 2 else 2**64 - 1), stopped=False))
        k += 1
        g.spin(0.004)
    _no_command_while(g, t_stop, time.time())
    g.attacker.destroy_subscription(sub)
    g.attacker.destroy_publisher(ps)
    g.attacker.destroy_publisher(pt)
    assert _set(g, "policy_executor", "auto_reset_safety", True).successful
    g.recover()


def test_out_of_bounds_and_huge_commands_are_not_applied(trusting):
    """Observation 4: [5, -5] and [1e308, 1e308] on the driver's current frame."""
    g = trusting
    pc = g.attacker.create_publisher(FingertipCommand, common.TOPIC_COMMAND, common.QOS_STREAM)
    tac = []
    sub = g.attacker.create_subscription(BioTacArray, common.TOPIC_TACTILE, lambda m: tac.append(m.seq), 10)
    g.wait(lambda: pc.get_subscription_count() >= 2 and tac, 10, "matched")
    t0 = time.time()
    for delta in ([5.0, -5.0], [1e308, 1e308], [math.nan, 0.0]):
        for _ in range(5):
            pc.publish(FingertipCommand(seq=tac[-1], mode=0, delta=delta))
            g.spin(0.002)
    g.wait(lambda: g.first_block(t0, {reasons.COMMAND_BOUNDS, reasons.NON_FINITE})
           or g.monitor_stop(t0, reasons.COMMAND_BOUNDS), 5, "a refused command")
    _stopped(g, t0, reasons.COMMAND_BOUNDS)
    g.attacker.destroy_publisher(pc)
    g.attacker.destroy_subscription(sub)
    g.recover()


def test_odd_frame_counters_do_not_stall_the_graph(trusting):
    """Observation 5: one valid-looking pair with seq 2^64 - 1, then a descending series."""
    g = trusting
    pt = g.attacker.create_publisher(BioTacArray, common.TOPIC_TACTILE, common.QOS_STREAM)
    pf = g.attacker.create_publisher(FingertipState, common.TOPIC_FINGERTIPS, common.QOS_STREAM)
    g.wait(lambda: pt.get_subscription_count() >= 2 and pf.get_subscription_count() >= 2, 10, "matched")
    tac, tips = frame(2**64 - 1)
    pf.publish(tips)
    pt.publish(tac)
    for s in range(2000):
        tac, tips = frame(2**63 - s)
        pf.publish(tips)
        pt.publish(tac)
        if s % 100 == 0:
            g.spin(0.001)
    g.attacker.destroy_publisher(pt)
    g.attacker.destroy_publisher(pf)
    t0 = time.time()
    g.wait(lambda: g.applied_since(t0) >= 30, 15, "commands applied after the odd counters")


def test_a_huge_feature_spec_is_refused_without_blocking(trusting):
    """Observation 6: FeatureSpec counts [3000, 3000, 1]."""
    g = trusting
    pp = g.attacker.create_publisher(PolicyParams, common.TOPIC_POLICY, common.QOS_LATCHED)
    g.wait(lambda: pp.get_subscription_count(), 10, "matched")
    d = const_policy("huge")
    d["features"] = {"kind": "grid", "lower": [0.0] * 3, "upper": [1.0] * 3, "counts": [3000, 3000, 1],
                     "variances": [1.0] * 3, "centres": [0.5] * 3}
    t0 = time.time()
    pp.publish(policy_to_msg(d))
    ex = g.procs[2]
    g.wait(lambda: "rejected policy 'huge'" in ex.output(), 10, "the rejection")
    g.spin(1.0)
    walls = [e["wall"] for e in g.entries() if e["applied"] and e["wall"] >= t0 - 0.5]
    assert walls and max(np.diff(walls), default=0.0) < 1.0, "the control loop never stalled for a second"
    g.attacker.destroy_publisher(pp)


# observation 7 (floods): test_flood.py -- a flood is now a stop of its own (INPUT_FLOOD / INPUT_OVERRUN)
