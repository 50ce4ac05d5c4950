"""The outside-in rig of test/adversarial: a real graph (hand_driver in lockstep on the kinematic
backend with its command log and test hooks, safety_monitor, policy_executor) as separate
processes, a stand-in learner node that publishes one fixed policy, and an attacker node in the
test process. Verdicts come from the driver's command log (what the hand did), never from the
monitor's opinion."""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np
from geometry_msgs.msg import Point
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float64

from dexrl_msgs.msg import BioTac, BioTacArray, FingertipState, PolicyParams
from dexrl_ros import reasons
from dexrl_ros.nodes import common
from dexrl_ros.nodes.convert import policy_to_msg

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from graph_util import NodeProcess  # noqa: E402

NAMES = ["index", "middle", "ring", "thumb"]


def const_policy(policy_id="fixed"):
    return {"kind": "gaussian",
            "features": {"kind": "centres", "lower": [0.0] * 3, "upper": [1.0] * 3, "counts": [],
                         "variances": [1e8] * 3, "centres": [0.5] * 3},
            "action_dim": 2, "theta_mu": [0.0, 0.002], "sigma": [1e-6, 0.0, 0.0, 1e-6],
            "action_low": [-0.1, -0.1], "action_high": [0.1, 0.1], "iteration": 1, "policy_id": policy_id}


def frame(seq, pdc=2100, names=NAMES, tips=None):
    """A tactile + fingertips pair; ``pdc`` one value for every finger or one per finger."""
    arr = BioTacArray(seq=seq, finger_names=list(names))
    fingers = []
    pdcs = list(pdc) if isinstance(pdc, (list, tuple)) else [pdc] * len(names)
    for n, p in zip(names, pdcs):
        b = BioTac(finger_name=n, pdc=p, tdc=2500, tac=2048)
        b.pac = np.full(22, 2048, np.uint16)
        b.electrodes = np.full(19, 3000, np.uint16)
        fingers.append(b)
    arr.fingers = fingers
    t = FingertipState(seq=seq, finger_names=list(names))
    pos = tips or [(0.1, 0.03, 0.03), (0.1, 0.0, 0.03), (0.1, -0.03, 0.03), (0.1, 0.02, 0.0)]
    t.positions = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in pos[:len(names)]]
    return arr, t


class Graph:
    def __init__(self, ctx, env, tmp, trust_attacker: bool, monitor_params=None):
        self.tmp = Path(tmp)
        self.log_path = self.tmp / "command_log.jsonl"
        extra = ["attacker"] if trust_attacker else []
        self.learner = Node("learner", context=ctx)  # the expected policy publisher
        self.attacker = Node("attacker", context=ctx)
        self.ex = SingleThreadedExecutor(context=ctx)
        self.ex.add_node(self.learner)
        self.ex.add_node(self.attacker)
        self.procs = [
            NodeProcess("safety_monitor", env, tmp, "safety_monitor.yaml",
                        {"check_joint_limits": False, "sensor_publishers": ["hand_driver"] + extra,
                         "command_publishers": ["policy_executor"] + extra, **(monitor_params or {})}),
            NodeProcess("hand_driver", env, tmp, "hand_driver.yaml",
                        {"backend": "kinematic", "command_log": str(self.log_path), "test_hooks": True, "seed": 3,
                         "status_publishers": ["safety_monitor"] + extra,
                         "command_publishers": ["policy_executor"] + extra}),
            NodeProcess("policy_executor", env, tmp, "policy_executor.yaml",
                        {"explore": False, "samples_per_policy": 0, "episode_steps": 60,
                         "episode_id_file": str(self.tmp / "ids.json"), "sensor_publishers": ["hand_driver"] + extra,
                         "policy_publishers": ["learner"] + extra}),
        ]
        self.pub_policy = self.learner.create_publisher(PolicyParams, common.TOPIC_POLICY, common.QOS_LATCHED)
        self.pub_fault = self.learner.create_publisher(Float64, "test/fault_pdc_offset", common.QOS_STREAM)
        self.pub_policy.publish(policy_to_msg(const_policy()))
        self.wait(lambda: self.applied_since(0.0) >= 20, 60, "the graph applying commands")

    # -- the command log ----------------------------------------------------------------------
    def entries(self):
        if not self.log_path.exists():
            return []
        out = []
        for line in self.log_path.read_text().splitlines():
            try:
                out.append(json.loads(line))
            except ValueError:
                pass
        return out

    def applied_since(self, t0, t1=float("inf")):
        return sum(1 for e in self.entries() if e["applied"] and t0 <= e["wall"] < t1)

    def next_reset(self, t0):
        """Wall time of the first reset the monitor granted after ``t0`` (inf: none)."""
        for line in self.procs[0].output().splitlines():
            if "reset request: reset" in line:
                try:
                    t = float(line.split("] [", 2)[1])
                except (IndexError, ValueError):
                    continue
                if t >= t0:
                    return t
        return float("inf")

    def monitor_stop(self, t0, code):
        """Wall time of the monitor's first stop with reason ``code`` after ``t0`` (None: none)."""
        tag = f"STOP ({reasons.SAFETY_TEXT[code]})"
        for line in self.procs[0].output().splitlines():
            if tag in line:
                try:
                    t = float(line.split("] [", 2)[1])
                except (IndexError, ValueError):
                    continue
                if t >= t0:
                    return t
        return None

    def first_block(self, t0, codes):
        return next((e for e in self.entries() if e["wall"] >= t0 and e["reason"] in codes), None)

    # -- spinning -----------------------------------------------------------------------------
    def spin(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.005)

    def wait(self, pred, timeout, what):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return
            self.spin(0.05)
        raise AssertionError(f"timed out after {timeout} s waiting for {what}\n" + self.outputs())

    def outputs(self):
        return "\n".join(f"--- {p.name}\n{p.output()[-1500:]}" for p in self.procs)

    def fault(self, offset):
        self.wait(lambda: self.pub_fault.get_subscription_count() > 0, 10, "the driver's test hook")
        self.pub_fault.publish(Float64(data=float(offset)))

    def recover(self, timeout=20):
        t = time.time()
        self.wait(lambda: self.applied_since(t) >= 10, timeout, "commands applied again (the graph recovered)")

    def alive(self):
        return all(p.alive() for p in self.procs)

    def close(self):
        for p in reversed(self.procs):
            p.stop()
        self.ex.shutdown()
        self.attacker.destroy_node()
        self.learner.destroy_node()


# -- verdicts shared by the test modules ------------------------------------------------------
def call(g, node, srv, name, req, timeout=10.0):
    cli = node.create_client(srv, name)
    g.wait(cli.service_is_ready, timeout, f"service {name}")
    fut = cli.call_async(req)
    g.wait(fut.done, timeout, f"reply of {name}")
    node.destroy_client(cli)
    return fut.result()


def no_command_while(g, t_block, t_end, t_stop=None):
    """No command applied from the driver's first refusal until ``t_end`` or the monitor's next
    granted reset after the stop (a valid reset: the condition had cleared), whichever is first."""
    t_end = min(t_end, g.next_reset(t_block["wall"] if t_stop is None else t_stop))
    applied = [e for e in g.entries() if e["applied"] and t_block["wall"] <= e["wall"] < t_end]
    assert not applied, f"commands applied after the stop: {applied[:3]}"


#: statuses already on their way when the stop latched: decisions taken on the driver's own frames
IN_FLIGHT_S = 0.02


def stopped(g, t0, code, timeout=5.0):
    """The monitor stopped for ``code`` after ``t0``, and the driver applied nothing from then
    until the next valid reset."""
    g.wait(lambda: g.monitor_stop(t0, code) is not None or g.first_block(t0, {code}), timeout,
           f"a stop ({reasons.SAFETY_TEXT[code]})")
    t_stop = g.monitor_stop(t0, code)
    if t_stop is None:
        t_stop = g.first_block(t0, {code})["wall"]
    g.spin(0.3)
    no_command_while(g, {"wall": t_stop + IN_FLIGHT_S}, time.time(), t_stop)
    return t_stop
