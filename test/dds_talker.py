"""Helper process for test_dds.py: publishes dexrl_msgs/PolicyParams until a subscriber has
matched and then some, then exits. Usage: python dds_talker.py TOPIC COUNT"""

import sys
import time

import rclpy
from rclpy.node import Node

from dexrl_msgs.msg import PolicyParams


def main():
    topic, count = sys.argv[1], int(sys.argv[2])
    rclpy.init()
    node = Node("dds_talker")
    pub = node.create_publisher(PolicyParams, topic, 10)
    deadline = time.monotonic() + 20.0
    while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
        time.sleep(0.02)
    for i in range(count):
        msg = PolicyParams(policy_id=f"talker-{i}", iteration=i, action_dim=2)
        msg.theta_mu = [float(i)] * 150
        msg.sigma = [1.0, 0.0, 0.0, 1.0]
        pub.publish(msg)
        time.sleep(0.01)
    time.sleep(0.5)
    node.destroy_node()
    rclpy.shutdown()


if __name__ == "__main__":
    main()
