"""A custom message published by one OS process is received by another over DDS."""

import subprocess
import sys
import time
from pathlib import Path

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

from dexrl_msgs.msg import PolicyParams

HERE = Path(__file__).resolve().parent


def test_policy_params_between_processes(rclpy_context, ros_env):
    node = Node("dds_listener", context=rclpy_context)
    got = []
    node.create_subscription(PolicyParams, "/dds_test/policy", got.append, 10)
    talker = subprocess.Popen([sys.executable, str(HERE / "dds_talker.py"), "/dds_test/policy", "20"],
                              env=ros_env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True)
    executor = SingleThreadedExecutor(context=rclpy_context)
    executor.add_node(node)
    deadline = time.monotonic() + 30.0
    try:
        while len(got) < 20 and time.monotonic() < deadline and talker.poll() is None:
            executor.spin_once(timeout_sec=0.05)
        executor.spin_once(timeout_sec=0.2)
    finally:
        out = talker.communicate(timeout=30)[0]
        executor.shutdown()
        node.destroy_node()
    assert talker.returncode == 0, out
    assert [m.iteration for m in got] == list(range(20)), out
    assert got[-1].policy_id == "talker-19"
    assert list(got[-1].theta_mu) == [19.0] * 150
