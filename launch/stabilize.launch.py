"""ROS 2 launch file of the stabilisation graph, for a full ROS 2 Jazzy install:

    ros2 launch dexrl_ros stabilize.launch.py [backend:=kinematic] [namespace:=/hand1]

It behaves like ``dexrl launch config/graph.yaml`` (which exists because the ``launch`` package
is not on PyPI), because it reads the same graph and ends it by the same rule:

- the nodes, their parameter files, extra ROS arguments, ``until`` and ``sigterm_timeout`` are
  the installed config/graph.yaml (``dexrl_ros.launcher.load_graph``), the package's one node list;
- every node exit goes through ``dexrl_ros.launcher.exit_decision``: the learner converging
  (exit 0) shuts the graph down and ``ros2 launch`` exits with 0; any node dying (non-zero exit,
  a signal, or exiting when it must run) shuts the graph down and ``ros2 launch`` exits with 1,
  its error line naming the node. launch only returns non-zero when an exception escapes an event
  handler (a ``Shutdown`` event always ends it with 0), so the handler raises :class:`NodeDied`
  for a failure; exits while the graph is already shutting down are expected and ignored;
- each node gets graph.yaml's ``sigterm_timeout`` (s from SIGINT to SIGTERM), which covers the
  measured worst shutdown of a node (launch's default, 5 s, did not under load).
"""

from launch import LaunchDescription
from launch.actions import DeclareLaunchArgument, EmitEvent, RegisterEventHandler
from launch.event_handlers import OnProcessExit
from launch.events import Shutdown
from launch.substitutions import LaunchConfiguration
from launch_ros.actions import Node

from dexrl_ros import launcher, resources


class NodeDied(RuntimeError):
    """A node of the graph ended unexpectedly (raised from the exit handler: ros2 launch logs it
    and exits with 1)."""


def exit_handler(graph, name):
    """The OnProcessExit callback of node ``name``: applies launcher.exit_decision."""

    def on_exit(event, context):
        decision = launcher.exit_decision(graph, name, event.returncode, shutting_down=context.is_shutdown)
        if not decision.shutdown:
            return None
        if decision.code != 0:
            raise NodeDied(decision.message)
        return [EmitEvent(event=Shutdown(reason=decision.message))]

    return on_exit


def generate_launch_description():
    graph = launcher.load_graph(resources.config_file("graph.yaml"))
    backend = LaunchConfiguration("backend")
    namespace = LaunchConfiguration("namespace")
    actions = [
        DeclareLaunchArgument("backend", default_value="mujoco", description="hand_driver backend: mujoco | kinematic"),
        DeclareLaunchArgument("namespace", default_value=graph.namespace, description="namespace of the whole graph"),
    ]
    for spec in graph.nodes:
        params = [str(spec.params_file)] if spec.params_file is not None else []
        if spec.executable == "hand_driver":
            params.append({"backend": backend})
        node = Node(package=resources.PACKAGE, executable=spec.executable, name=spec.name, namespace=namespace,
                    parameters=params, ros_arguments=list(spec.ros_args), output="screen",
                    sigterm_timeout=str(graph.sigterm_timeout))
        actions.append(node)
        actions.append(RegisterEventHandler(OnProcessExit(target_action=node, on_exit=exit_handler(graph, spec.name))))
    return LaunchDescription(actions)
