"""The fault campaign's own rclpy node: it records what the graph publishes as named records
(:mod:`dexrl_ros.faults.records`) and sets the driver's fault hook.

The one module of :mod:`dexrl_ros.faults` that imports rclpy and dexrl_msgs (the campaign imports
it only when a run starts, so the promises and their tests stay ROS-free).
"""

from __future__ import annotations

import time

import rclpy
from rclpy.context import Context
from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node
from std_msgs.msg import Float64

from dexrl_msgs.msg import EpisodeSummary, LearnerProgress, PolicyParams, TaskState
from dexrl_ros.faults.records import EpisodeSeen, PolicySeen, ProgressSeen, StateSeen
from dexrl_ros.nodes import common


class Observer:
    """Watches policies, task states, episodes and progress (each list stamped with
    time.monotonic() on arrival), and sets the driver's fault hook."""

    def __init__(self):
        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("fault_campaign", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.policies: list[PolicySeen] = []
        self.states: list[StateSeen] = []
        self.episodes: list[EpisodeSeen] = []
        self.progress: list[ProgressSeen] = []
        n = self.node
        n.create_subscription(PolicyParams, common.TOPIC_POLICY,
                              lambda m: self.policies.append(PolicySeen(time.monotonic(), m.policy_id, m.iteration)),
                              common.QOS_LATCHED)
        n.create_subscription(TaskState, common.TOPIC_TASK_STATE,
                              lambda m: self.states.append(StateSeen(time.monotonic(), m.episode_id, m.step,
                                                                     m.policy_id, m.terminal or m.truncated)),
                              common.QOS_STREAM)
        n.create_subscription(EpisodeSummary, common.TOPIC_EPISODES,
                              lambda m: self.episodes.append(EpisodeSeen(time.monotonic(), m.episode_id, m.steps,
                                                                         m.bag_path)),
                              common.QOS_EVENTS)
        n.create_subscription(LearnerProgress, common.TOPIC_PROGRESS,
                              lambda m: self.progress.append(ProgressSeen(time.monotonic(), m.iteration, m.samples)),
                              common.QOS_EVENTS)
        self._fault_pub = n.create_publisher(Float64, "test/fault_pdc_offset", common.QOS_STREAM)

    @staticmethod
    def clock():
        return time.monotonic()

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            self.executor.spin_once(timeout_sec=min(0.01, left))

    def wait(self, pred, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return bool(pred())

    def set_pdc_offset(self, value, timeout=3.0):
        """The driver's test hook (it must run with test_hooks:=true): publish the offset."""
        if not self.wait(lambda: self._fault_pub.get_subscription_count() > 0, timeout):
            return False
        self._fault_pub.publish(Float64(data=float(value)))
        return True

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()
