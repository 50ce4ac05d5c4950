"""Parameter files and declarations agree; bad parameter files give one clear line, not a
traceback; the launcher's graph file is validated."""

import importlib
import os
import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from rcl_interfaces.msg import SetParametersResult

from dexrl_ros import launcher
from dexrl_ros.nodes.common import Param, ParameterError

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
NODES = ["hand_driver", "safety_monitor", "policy_executor", "sample_collector", "learner", "bag_replay"]


def _params(node):
    mod = importlib.import_module(f"dexrl_ros.nodes.{node}")
    specs = mod.PARAMS
    return {p.name: p for p in specs}


@pytest.mark.parametrize("node", NODES)
def test_params_file_matches_declarations(node):
    data = yaml.safe_load((ROOT / "config" / f"{node}.yaml").read_text())
    assert list(data) == [f"/**/{node}"], "one section, for the node in any namespace"
    values = data[f"/**/{node}"]["ros__parameters"]
    specs = _params(node)
    assert set(values) == set(specs), f"file vs declared: {set(values) ^ set(specs)}"
    for name, value in values.items():
        specs[name].check(value)  # raises if the file's value is of the wrong type / out of range
        assert specs[name].description


def test_monitor_thresholds_match_the_task():
    from dexrl_ros.sim import task
    from dexrl_ros.sim.config import load_config

    thr = task.thresholds(load_config())
    mon = yaml.safe_load((ROOT / "config/safety_monitor.yaml").read_text())["/**/safety_monitor"]["ros__parameters"]
    assert mon["pdc_emergency"] == thr["pdc_baseline"] + thr["emergency_pressure"]
    assert mon["workspace_lower"] == list(thr["workspace_min"])
    assert mon["workspace_upper"] == list(thr["workspace_max"])
    assert mon["action_upper"] == [thr["action_bound"]] * 2


def test_param_checks_name_the_problem():
    p = Param("rate", 100.0, "Rate.", 1.0, 1000.0)
    assert p.check(50) == 50.0
    with pytest.raises(ParameterError, match="'rate'.*above its maximum"):
        p.check(5000.0)
    with pytest.raises(ParameterError, match="'rate' must be of type float"):
        p.check("fast")
    with pytest.raises(ParameterError, match="finite"):
        p.check(float("nan"))
    q = Param("box", [0.0, 0.0, 0.0], "Box.", length=3)
    with pytest.raises(ParameterError, match="3 entries"):
        q.check([1.0, 2.0])
    c = Param("mode", "lockstep", "Mode.", choices=("realtime", "lockstep"))
    with pytest.raises(ParameterError, match="one of"):
        c.check("fast")


def _run(exe, *args, tmp_path=None, timeout=30):
    env = dict(os.environ, ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", ROS_DOMAIN_ID="0")
    return subprocess.run([str(BIN / exe), "--ros-args", *args], capture_output=True, text=True, timeout=timeout,
                          env=env)


@pytest.mark.parametrize("case,content,expect", [
    ("unknown", "safety_monitor:\n  ros__parameters:\n    pdc_emergncy: 2000.0\n", "no parameter(s) 'pdc_emergncy'"),
    ("type", "safety_monitor:\n  ros__parameters:\n    pdc_emergency: high\n", "pdc_emergency"),
    ("range", "safety_monitor:\n  ros__parameters:\n    pdc_emergency: 9999.0\n", "out of range"),
    ("yaml", "safety_monitor:\n  ros__parameters:\n    pdc_emergency: [1, 2\n", "Couldn't parse params file"),
    ("inconsistent", "safety_monitor:\n  ros__parameters:\n    workspace_lower: [1.0, 1.0, 1.0]\n",
     "workspace_lower"),
])
def test_bad_params_file_is_one_clear_line(tmp_path, case, content, expect):
    f = tmp_path / f"{case}.yaml"
    f.write_text(content)
    r = _run("safety_monitor", "--params-file", str(f))
    assert r.returncode == 2, r.stderr
    assert expect in r.stderr
    assert "Traceback" not in r.stderr


def test_missing_params_file(tmp_path):
    r = _run("hand_driver", "--params-file", str(tmp_path / "nope.yaml"))
    assert r.returncode == 2 and "Couldn't parse params file" in r.stderr and "Traceback" not in r.stderr


def test_bad_backend_choice():
    r = _run("hand_driver", "-p", "backend:=bullet")
    assert r.returncode == 2 and "'backend'" in r.stderr and "mujoco" in r.stderr


# -- the launcher -----------------------------------------------------------------------------

def test_graph_file_of_the_package_loads():
    g = launcher.load_graph(ROOT / "config/graph.yaml")
    assert [n.executable for n in g.nodes] == ["hand_driver", "safety_monitor", "sample_collector", "learner",
                                              "policy_executor"]
    assert g.until == "learner"
    assert all(n.params_file.is_file() for n in g.nodes)


@pytest.mark.parametrize("text,expect", [
    ("nodes: []\n", "top-level 'graph:'"),
    ("graph:\n  nodes: []\n", "non-empty list"),
    ("graph:\n  nodes:\n    - executable: rm\n", "is not one of"),
    ("graph:\n  nodes:\n    - executable: learner\n      params_file: nowhere.yaml\n", "not found"),
    ("graph:\n  until: x\n  nodes:\n    - executable: learner\n", "not a node of the graph"),
    ("graph:\n  nodes:\n    - executable: learner\n      colour: red\n", "unknown key"),
    ("graph: [\n", "not valid YAML"),
])
def test_bad_graph_file(tmp_path, text, expect):
    f = tmp_path / "g.yaml"
    f.write_text(text)
    with pytest.raises(launcher.GraphError, match=expect):
        launcher.load_graph(f)


def test_launcher_exits_nonzero_when_a_node_dies(tmp_path, ros_env):
    bad = tmp_path / "bad.yaml"
    bad.write_text("safety_monitor:\n  ros__parameters:\n    pdc_emergency: 9999.0\n")
    g = tmp_path / "g.yaml"
    g.write_text(f"graph:\n  nodes:\n    - executable: hand_driver\n      params_file: {ROOT}/config/hand_driver.yaml\n"
                 f"      ros_args: ['-p', 'backend:=kinematic']\n"
                 f"    - executable: safety_monitor\n      params_file: {bad}\n")
    r = subprocess.run([str(BIN / "dexrl"), "launch", str(g)], capture_output=True, text=True, timeout=60, env=ros_env)
    assert r.returncode == 1, r.stdout + r.stderr
    assert "node safety_monitor died unexpectedly (exit code 2)" in r.stdout
    assert "[safety_monitor]" in r.stdout and "out of range" in r.stdout


# -- live parameters: validate in the on-set callback, apply in the post-set one ---------------

LIVE_SPECS = (
    Param("limit", 10.0, "A limit that live changes may only lower.", 0.0, 100.0),
    Param("mode", "a", "A choice.", choices=("a", "b")),
    Param("box", [0.0, 1.0], "A list.", length=2),
    Param("fixed", 1, "Read-only.", 0, 10, read_only=True),
)


def _live(ctx, refuse_after=False):
    """A DexrlNode with LIVE_SPECS declared and live; ``log`` records, in order, what the
    validator saw (the stored values and rclpy's parameter at that moment) and each on_change.
    ``refuse_after``: one more on-set callback that refuses every change and that rclpy calls
    after ours (rclpy calls the newest first, so it is added before live_params)."""
    from dexrl_ros.nodes import common

    node = common.DexrlNode("live_params_test", context=ctx)
    values = common.declare_params(node, LIVE_SPECS)
    log = []
    if refuse_after:
        node.add_on_set_parameters_callback(
            lambda params: SetParametersResult(successful=False, reason="later callback says no"))

    def validate(candidate):
        log.append(("validate", dict(values), node.get_parameter("limit").value, dict(candidate)))
        return "" if candidate["limit"] <= 10.0 else f"limit {candidate['limit']:g} above its start-up value 10"

    def on_change(name, value):
        log.append(("on_change", name, value, node.get_parameter(name).value))

    common.live_params(node, LIVE_SPECS, values, on_change, validate=validate)
    return node, values, log


@pytest.fixture
def live_node(rclpy_context):
    node, values, log = _live(rclpy_context)
    yield node, values, log
    node.destroy_node()


def _set(node, name, value):
    from rclpy.parameter import Parameter as RclParameter

    return node.set_parameters([RclParameter(name, value=value)])[0]


def test_live_param_accepted_is_applied_only_after_the_set(live_node):
    node, values, log = live_node
    res = _set(node, "limit", 5.0)
    assert res.successful, res.reason
    assert values["limit"] == 5.0
    (v_kind, seen_values, seen_param, candidate), (c_kind, name, value, stored) = log
    assert v_kind == "validate" and c_kind == "on_change"
    # while validating, neither our values nor rclpy's parameter had the new value yet ...
    assert seen_values["limit"] == 10.0 and seen_param == 10.0 and candidate["limit"] == 5.0
    # ... on_change ran once rclpy had stored it
    assert (name, value, stored) == ("limit", 5.0, 5.0)
    res = _set(node, "box", [2.0, 3.0])  # rclpy hands the value over as array('d'): stored as a list
    assert res.successful and values["box"] == [2.0, 3.0] and isinstance(values["box"], list)


@pytest.mark.parametrize("name,value,reason", [
    ("limit", 20.0, "above its start-up value"),  # the node's cross-parameter rule (validate)
    ("mode", "c", "one of"),  # Param.check in the on-set callback (choices are not in the descriptor)
    ("limit", 500.0, "out of range"),  # rclpy's own range check, before any callback
    ("fixed", 2, "read-only"),  # rclpy: read_only
])
def test_live_param_refused_is_never_applied(live_node, name, value, reason):
    node, values, log = live_node
    before = dict(values)
    res = _set(node, name, value)
    assert not res.successful
    assert reason in res.reason
    assert values == before
    assert node.get_parameter(name).value == before[name]
    assert not [e for e in log if e[0] == "on_change"]


def test_live_param_refused_by_a_later_callback_is_not_applied(rclpy_context):
    """Our on-set callback accepts the value, but a later one refuses it: the set fails, so
    nothing may have been applied (a node that applied in the on-set callback would have)."""
    node, values, log = _live(rclpy_context, refuse_after=True)
    res = _set(node, "limit", 5.0)
    assert not res.successful and res.reason == "later callback says no"
    assert [e[0] for e in log] == ["validate"]  # ours ran and accepted ...
    assert values["limit"] == 10.0 and node.get_parameter("limit").value == 10.0  # ... nothing applied
    node.destroy_node()
