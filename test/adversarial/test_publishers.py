"""Publisher integrity on a real graph with the defaults (issue 11): the attacker is no expected
publisher. A foreign publisher on a safety topic stops the hand and blocks resets; a second graph's
monitor in the same domain (same node name, inside the publisher check's duplicate grace) unlocks
nothing. Verdicts come from the driver's command log.

This graph has a domain of its own (conftest ``_ctx`` is per module): when it shared the domain of
test_attacks.py's graph, that graph's monitor -- not stopped, judging this driver's frames too --
made this driver apply commands while its own monitor was stopped (the gap closed by the status
stream rule of dexrl_ros.lockstep)."""

import time

import pytest
from std_srvs.srv import Trigger

from dexrl_msgs.msg import BioTacArray, SafetyStatus
from dexrl_ros import reasons
from dexrl_ros.nodes import common
from graph_util import NodeProcess
from rig import IN_FLIGHT_S, Graph, call, frame, no_command_while, stopped


@pytest.fixture(scope="module")
def strict(_ctx, tmp_path_factory):
    g = Graph(_ctx[0], _ctx[1], tmp_path_factory.mktemp("strict"), trust_attacker=False)
    g.env = _ctx[1]
    yield g
    g.close()


def test_foreign_publishers_stop_the_hand_and_block_resets(strict):
    """A second status publisher and a foreign tactile publisher are named and stop the hand; no
    reset succeeds while the foreign tactile publisher is there."""
    g = strict
    t0 = time.time()
    ps = g.attacker.create_publisher(SafetyStatus, common.TOPIC_SAFETY, common.QOS_LATCHED)
    g.wait(lambda: g.first_block(t0, {reasons.FOREIGN_PUBLISHER}), 8, "the driver naming the foreign status")
    e = g.first_block(t0, {reasons.FOREIGN_PUBLISHER})
    assert "/attacker" in e["blocked"] and "safety/status" in e["blocked"]
    g.spin(0.5)
    no_command_while(g, e, time.time())
    g.attacker.destroy_publisher(ps)
    g.recover()
    t0 = time.time()
    pt = g.attacker.create_publisher(BioTacArray, common.TOPIC_TACTILE, common.QOS_STREAM)
    stopped(g, t0, reasons.FOREIGN_PUBLISHER, timeout=8)
    good, _ = frame(5)
    for _ in range(5):
        pt.publish(good)
        g.spin(0.05)
    res = call(g, g.attacker, Trigger, common.SRV_SAFETY_RESET, Trigger.Request())
    assert not res.success and "foreign" in res.message, res.message
    no_command_while(g, {"wall": g.monitor_stop(t0, reasons.FOREIGN_PUBLISHER) + IN_FLIGHT_S}, time.time())
    g.attacker.destroy_publisher(pt)
    g.recover(30)
    assert g.alive()


def test_a_second_graphs_monitor_unlocks_nothing(strict):
    """Another graph's safety monitor joins the domain: same node name, not stopped, and it judges
    this driver's frames as well (it trusts the attacker). The driver names the second status
    stream and applies nothing while both monitors live -- also while its own monitor is stopped
    by a foreign tactile publisher and the other one keeps saying OK. Once the other monitor is
    gone, the graph recovers."""
    g = strict
    t0 = time.time()
    # the other graph's monitor says OK whatever it gets: it also takes the frames queued before
    # its first spin without calling that an input overrun (input_check detect), which a monitor
    # started into a running graph otherwise does, for a 1 s hold
    other = NodeProcess("safety_monitor", g.env, g.tmp, "safety_monitor.yaml",
                        {"check_joint_limits": False, "start_stopped": False, "input_check": "detect",
                         "sensor_publishers": ["hand_driver", "attacker"],
                         "command_publishers": ["policy_executor", "attacker"]})
    try:
        def switch():
            return next((e for e in g.entries() if e["wall"] >= t0 and "incarnation" in e["blocked"]), None)

        g.wait(switch, 15, "the driver naming a second safety status stream")
        e = switch()
        assert e["reason"] == reasons.FOREIGN_PUBLISHER and not e["applied"], e
        g.spin(1.0)
        no_command_while(g, e, time.time())  # two live monitors: nothing, whatever they say
        t1 = time.time()
        pt = g.attacker.create_publisher(BioTacArray, common.TOPIC_TACTILE, common.QOS_STREAM)
        g.wait(lambda: g.monitor_stop(t1, reasons.FOREIGN_PUBLISHER) is not None, 8, "our monitor's stop")
        g.spin(2.5)
        no_command_while(g, e, time.time())
        assert "STOP" not in other.output(), "the other monitor was not saying OK: the test proves nothing"
        assert other.alive()
        g.attacker.destroy_publisher(pt)
    finally:
        other.stop()
    g.recover(30)
    assert g.alive()
