"""ROS 2 launch file of the stabilisation graph, for a full ROS 2 Jazzy install:

    ros2 launch dexrl_ros stabilize.launch.py [backend:=kinematic] [namespace:=/hand1]

It starts the same nodes with the same parameter files as ``dexrl launch config/graph.yaml``
(which exists because the ``launch`` package is not on PyPI) and shuts the graph down when the
learner exits after converging.
"""

import os

from ament_index_python.packages import get_package_share_directory
from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

NODES = ("hand_driver", "safety_monitor", "sample_collector", "learner", "policy_executor")


def generate_launch_description():
    config = os.path.join(get_package_share_directory("dexrl_ros"), "config")
    backend = LaunchConfiguration("backend")
    namespace = LaunchConfiguration("namespace")
    nodes = {}
    for name in NODES:
        params = [os.path.join(config, f"{name}.yaml")]
        if name == "hand_driver":
            params.append({"backend": backend})
        nodes[name] = Node(package="dexrl_ros", executable=name, name=name, namespace=namespace,
                           parameters=params, output="screen")
    return LaunchDescription([
        DeclareLaunchArgument("backend", default_value="mujoco", description="mujoco | kinematic"),
        DeclareLaunchArgument("namespace", default_value="", description="namespace of the whole graph"),
        *nodes.values(),
        RegisterEventHandler(OnProcessExit(target_action=nodes["learner"],
                                           on_exit=[EmitEvent(event=Shutdown(reason="learner finished"))])),
    ])
