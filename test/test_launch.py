"""launch/stabilize.launch.py and ``dexrl launch`` start the same graph and end it by the same rule.

The ``launch`` / ``launch_ros`` packages are not on PyPI, so the launch file is loaded against
small stand-in modules that record what it builds: the nodes (from config/graph.yaml, the one
node list), their parameter files and ``sigterm_timeout``, one OnProcessExit handler per node,
and what each handler does for each kind of exit. The rule itself (``launcher.exit_decision``)
is tested directly, and ``dexrl launch`` is run for real in test_node_params.py (a dying node
fails it, naming the node).
"""

import importlib.util
import sys
import types

import pytest

from dexrl_ros import launcher, resources

#: worst SIGINT -> exit time of a graph node, measured (config/graph.yaml says how): under upstream
#: ros2 launch with the machine heavily loaded; sigterm_timeout must cover it with a margin
MEASURED_WORST_SHUTDOWN_S = 9.8


class _Recorded:
    def __init__(self, *args, **kwargs):
        self.args, self.kwargs = args, kwargs

    def __repr__(self):
        return f"{type(self).__name__}({self.args}, {self.kwargs})"


def _stub_modules():
    """Fake launch / launch_ros modules: every class records its arguments."""
    names = {
        "launch": ["LaunchDescription"],
        "launch.actions": ["DeclareLaunchArgument", "EmitEvent", "RegisterEventHandler"],
        "launch.event_handlers": ["OnProcessExit"],
        "launch.events": ["Shutdown"],
        "launch.substitutions": ["LaunchConfiguration"],
        "launch_ros": [],
        "launch_ros.actions": ["Node"],
    }
    mods = {}
    for mod, classes in names.items():
        m = types.ModuleType(mod)
        for c in classes:
            setattr(m, c, type(c, (_Recorded,), {}))
        mods[mod] = m
    return mods


@pytest.fixture
def described(monkeypatch):
    mods = _stub_modules()
    for name, m in mods.items():
        monkeypatch.setitem(sys.modules, name, m)
    path = resources.launch_file("stabilize.launch.py")
    spec = importlib.util.spec_from_file_location("stabilize_launch", path)
    module = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(module)
    ld = module.generate_launch_description()
    return module, mods, ld.args[0]


def _ctx(shutting_down=False):
    return types.SimpleNamespace(is_shutdown=shutting_down)


def _event(rc):
    return types.SimpleNamespace(returncode=rc)


def test_launch_file_starts_the_graph_yaml_nodes(described):
    module, mods, actions = described
    graph = launcher.load_graph(resources.config_file("graph.yaml"))
    nodes = [a for a in actions if isinstance(a, mods["launch_ros.actions"].Node)]
    assert [n.kwargs["executable"] for n in nodes] == [s.executable for s in graph.nodes]
    assert [n.kwargs["name"] for n in nodes] == [s.name for s in graph.nodes]
    assert {n.kwargs["executable"] for n in nodes} <= set(resources.NODE_EXECUTABLES)
    for n, s in zip(nodes, graph.nodes):
        assert n.kwargs["package"] == "dexrl_ros"
        files = [p for p in n.kwargs["parameters"] if isinstance(p, str)]
        assert files == [str(s.params_file)] and s.params_file.is_file()
        assert n.kwargs["ros_arguments"] == s.ros_args
        assert float(n.kwargs["sigterm_timeout"]) == graph.sigterm_timeout
    assert graph.sigterm_timeout >= 2 * MEASURED_WORST_SHUTDOWN_S
    driver = nodes[[s.executable for s in graph.nodes].index("hand_driver")]
    overrides = [p for p in driver.kwargs["parameters"] if isinstance(p, dict)]
    assert overrides and overrides[0]["backend"].args == ("backend",)
    declared = [a.args[0] for a in actions if isinstance(a, mods["launch.actions"].DeclareLaunchArgument)]
    assert declared == ["backend", "namespace"]


def test_each_node_has_an_exit_handler_applying_the_rule(described):
    module, mods, actions = described
    nodes = [a for a in actions if isinstance(a, mods["launch_ros.actions"].Node)]
    handlers = [a.args[0] for a in actions if isinstance(a, mods["launch.actions"].RegisterEventHandler)]
    assert all(isinstance(h, mods["launch.event_handlers"].OnProcessExit) for h in handlers)
    by_target = {id(h.kwargs["target_action"]): h.kwargs["on_exit"] for h in handlers}
    assert set(by_target) == {id(n) for n in nodes}  # one handler per node, none for anything else
    on_exit = {n.kwargs["name"]: by_target[id(n)] for n in nodes}

    # the learner converging ends the graph with 0: a Shutdown event, no exception
    out = on_exit["learner"](_event(0), _ctx())
    assert len(out) == 1 and isinstance(out[0], mods["launch.actions"].EmitEvent)
    shutdown = out[0].kwargs["event"]
    assert isinstance(shutdown, mods["launch.events"].Shutdown) and "learner" in shutdown.kwargs["reason"]
    # a node killed, a crash, a node that must run exiting with 0, the learner failing: ros2 launch
    # fails (an exception escaping the handler is launch's only non-zero exit), naming the node
    for name, rc, text in (("hand_driver", -9, "hand_driver died unexpectedly (killed by signal 9)"),
                           ("learner", 1, "learner died unexpectedly (exit code 1)"),
                           ("safety_monitor", 0, "safety_monitor died unexpectedly (exit code 0)"),
                           ("policy_executor", 2, "policy_executor died unexpectedly (exit code 2)")):
        with pytest.raises(module.NodeDied, match=text.replace("(", r"\(").replace(")", r"\)")):
            on_exit[name](_event(rc), _ctx())
    # while the graph shuts down (after the learner finished, or Ctrl-C), exits are expected
    for name in on_exit:
        assert on_exit[name](_event(-15), _ctx(shutting_down=True)) is None
        assert on_exit[name](_event(0), _ctx(shutting_down=True)) is None


def _graph(**kw):
    nodes = [launcher.NodeSpec("hand_driver", "hand_driver", None),
             launcher.NodeSpec("learner", "learner", None),
             launcher.NodeSpec("bag_replay", "replay", None, may_exit=True)]
    return launcher.Graph(nodes, until="learner", **kw)


@pytest.mark.parametrize("name,rc,shutting_down,expect", [
    ("learner", 0, False, (True, 0)),        # converged: the graph is done
    ("learner", 1, False, (True, 1)),        # the learner failing is a failure
    ("learner", -11, False, (True, 1)),
    ("hand_driver", 0, False, (True, 1)),    # a node that must run has no business exiting
    ("hand_driver", -9, False, (True, 1)),
    ("hand_driver", 143, False, (True, 1)),
    ("replay", 0, False, (False, 0)),        # may_exit: fine, the graph goes on
    ("replay", 3, False, (True, 1)),
    ("hand_driver", -2, True, (False, 0)),   # exits during a shutdown are expected
    ("learner", 1, True, (False, 0)),
])
def test_exit_decision(name, rc, shutting_down, expect):
    d = launcher.exit_decision(_graph(), name, rc, shutting_down)
    assert (d.shutdown, d.code) == expect
    if d.shutdown:
        assert name in d.message


def test_exit_decision_without_until_never_ends_with_zero():
    g = launcher.Graph([launcher.NodeSpec("learner", "learner", None)])
    assert launcher.exit_decision(g, "learner", 0) == launcher.ExitDecision(
        True, 1, "node learner died unexpectedly (exit code 0); shutting the graph down")


def test_launcher_and_launch_file_read_one_node_list():
    """setup.py, tools/ament_layout.py, the launcher and the launch file take the executables
    from dexrl_ros.resources; graph.yaml's nodes are all among them."""
    import runpy
    from pathlib import Path

    root = Path(__file__).resolve().parent.parent
    assert launcher.NODE_EXECUTABLES == tuple(resources.NODE_EXECUTABLES)
    assert runpy.run_path(str(root / "tools" / "ament_layout.py"))["EXECUTABLES"] == tuple(resources.EXECUTABLES)
    graph = launcher.load_graph(root / "config" / "graph.yaml")
    assert {s.executable for s in graph.nodes} <= set(resources.NODE_EXECUTABLES)
    for path in ("setup.py", "launch/stabilize.launch.py", "dexrl_ros/launcher.py", "tools/ament_layout.py"):
        text = (root / path).read_text()
        assert '"safety_monitor"' not in text, f"{path} names a node itself instead of reading the one list"


def test_graph_sigterm_timeout_is_validated(tmp_path):
    for bad in ("0", "-1", "true", "'x'", "1000"):
        g = tmp_path / "g.yaml"
        g.write_text(f"graph:\n  sigterm_timeout: {bad}\n  nodes:\n    - executable: learner\n")
        with pytest.raises(launcher.GraphError, match="sigterm_timeout"):
            launcher.load_graph(g)
