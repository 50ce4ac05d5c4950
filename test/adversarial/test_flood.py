"""Floods of the safety monitor's input (issue 11, observation 7), against a real graph.

An attacker process (flooder.py) publishes valid tactile frames on ``tactile`` as fast as it can.
Its node is one the graph trusts, so that publisher integrity stays quiet and only the flood
rules and the judging are exercised (as against a spoofer that copies node names). Verdicts come
from the driver's command log -- what the hand did -- and from the statuses the monitor keeps
publishing:

- with the defaults the flood itself is a stop (INPUT_FLOOD / INPUT_OVERRUN), no reset succeeds
  while it lasts, and the graph runs again after it;
- with ``input_check: detect`` (the flood rules only log) a real over-pressure of the driver's own
  frames during the flood is still judged: the monitor's status names the over-pressure frame,
  no command is applied on an over-pressure frame, and the hand stops.

Before the fix (events executor, no flood rules) the monitor went seconds without a status and
never judged the over-pressure frames under such a flood."""

import json
import os
import select
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from std_srvs.srv import Trigger

from dexrl_msgs.msg import SafetyStatus
from dexrl_ros import reasons
from dexrl_ros.nodes import common
from rig import IN_FLIGHT_S, Graph, call, no_command_while

FLOODER = Path(__file__).resolve().parent / "flooder.py"
PDC_EMERGENCY = 2280.0  # config/safety_monitor.yaml
FLOOD_CODES = {reasons.INPUT_FLOOD, reasons.INPUT_OVERRUN}


class Flooder:
    """flooder.py as a process; ``onset`` is the wall time of its first publish (after it matched
    the monitor, the executor and this test's status probe are not tactile readers)."""

    def __init__(self, env, name="attacker", min_subscribers=2):
        self.proc = subprocess.Popen([sys.executable, str(FLOODER), "--name", name, "--min-subscribers",
                                      str(min_subscribers)], env=env, stdout=subprocess.PIPE, text=True,
                                     start_new_session=True)
        ready = select.select([self.proc.stdout], [], [], 40.0)[0]
        line = self.proc.stdout.readline() if ready else ""
        if not line:
            self.stop()
            raise AssertionError("the flooder did not start")
        self.onset = json.loads(line)["first_publish_wall"]

    def stop(self):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, signal.SIGTERM)
        try:
            out = self.proc.communicate(timeout=15)[0]
        except subprocess.TimeoutExpired:
            os.killpg(self.proc.pid, signal.SIGKILL)
            out = self.proc.communicate()[0]
        try:
            return json.loads(out.strip().splitlines()[-1])
        except (ValueError, IndexError):
            return {}


def _statuses(g):
    got = []
    sub = g.attacker.create_subscription(SafetyStatus, common.TOPIC_SAFETY, lambda m: got.append((time.time(), m)),
                                         common.QOS_LATCHED)
    return got, sub


def _kept_publishing(got, t0, t1, what):
    walls = [w for w, _ in got if t0 <= w <= t1]
    gaps = np.diff([t0] + walls + [t1])
    # the heartbeat is 20 Hz; the observation was 4.6-8.6 s without any status
    assert len(walls) >= 5 and gaps.max() < 2.0, \
        f"{what}: {len(walls)} statuses in {t1 - t0:.1f} s, largest gap {gaps.max():.2f} s"


# one graph at a time in this module's domain (two graphs in one domain judge each other's frames)
@pytest.fixture
def enforcing(_ctx, tmp_path):
    g = Graph(_ctx[0], _ctx[1], tmp_path, trust_attacker=True)
    yield g
    g.close()


@pytest.fixture
def detecting(_ctx, tmp_path):
    g = Graph(_ctx[0], _ctx[1], tmp_path, trust_attacker=True, monitor_params={"input_check": "detect"})
    yield g
    g.close()


def test_a_tactile_flood_is_itself_a_stop_and_the_monitor_keeps_publishing(enforcing, _ctx):
    g = enforcing
    got, sub = _statuses(g)
    g.spin(0.5)
    fl = Flooder(_ctx[1])
    try:
        g.wait(lambda: g.first_block(fl.onset, FLOOD_CODES), 10, "the driver refusing for the flood")
        t_stop = g.monitor_stop(fl.onset, reasons.INPUT_FLOOD) or g.monitor_stop(fl.onset, reasons.INPUT_OVERRUN)
        assert t_stop is not None, g.outputs()
        res = call(g, g.attacker, Trigger, common.SRV_SAFETY_RESET, Trigger.Request())
        assert not res.success and ("input flood on" in res.message or "input overrun on" in res.message), res.message
        g.spin(1.5)
    finally:
        t_end = time.time()
        rate = fl.stop()
    no_command_while(g, {"wall": t_stop + IN_FLIGHT_S}, t_end, t_stop)
    _kept_publishing(got, fl.onset, t_end, f"under a flood of {rate.get('rate', 0):.0f} msg/s")
    assert g.next_reset(t_stop) >= t_end, "no reset was granted while the flood lasted"
    g.attacker.destroy_subscription(sub)
    g.recover(30)


def test_an_over_pressure_under_a_flood_is_judged_and_stops_the_hand(detecting, _ctx):
    g = detecting
    got, sub = _statuses(g)
    fl = Flooder(_ctx[1])
    try:
        g.spin(1.0)  # the flood established
        t_fault = time.time()
        g.fault(600.0)  # the driver's own published pdc goes over the threshold (its hard limit stays quiet)

        def over():
            return [e for e in g.entries() if e["wall"] >= t_fault and e["max_pdc"] > PDC_EMERGENCY]

        g.wait(lambda: over(), 10, "a decision on an over-pressure frame")
        k = over()[0]["seq"]
        g.wait(lambda: any(w >= t_fault and m.stopped and m.judged_seq >= k for w, m in got), 10,
               f"a stopped status that judged the over-pressure frame {k}")
        g.spin(0.5)
    finally:
        t_end = time.time()
        rate = fl.stop()
        g.fault(0.0)
    ents = [e for e in g.entries() if t_fault <= e["wall"] < t_end]
    bad = [e for e in ents if e["max_pdc"] > PDC_EMERGENCY]
    assert bad and not any(e["applied"] for e in bad), f"a command applied on an over-pressure frame: {bad[:3]}"
    no_command_while(g, bad[0], t_end)
    _kept_publishing(got, fl.onset, t_end, f"under a flood of {rate.get('rate', 0):.0f} msg/s")
    assert "input flood on tactile" in g.procs[0].output(), "the flood was heavy enough to be seen as one"
    g.attacker.destroy_subscription(sub)
    g.recover(30)
