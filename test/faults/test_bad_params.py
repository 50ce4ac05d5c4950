"""Malformed parameter and graph files (issue 7 item 2): the launcher's graph loader (hypothesis,
pure), the common Param validation (hypothesis, pure) and every node started with a bad
parameter file (a few real processes): a clear one-line error and exit code 2, never a
traceback, and nothing already recorded is touched."""

import subprocess
import sys
from pathlib import Path

import pytest
import yaml
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dexrl_ros import launcher
from dexrl_ros.nodes.common import Param, ParameterError

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent

yaml_scalars = st.one_of(st.none(), st.booleans(), st.integers(-10**6, 10**6), st.floats(allow_nan=True),
                         st.text(max_size=12))
yaml_values = st.recursive(yaml_scalars,
                           lambda kids: st.one_of(st.lists(kids, max_size=4),
                                                  st.dictionaries(st.text(max_size=10), kids, max_size=4)),
                           max_leaves=12)
node_entry = st.fixed_dictionaries({}, optional={
    "executable": st.one_of(st.sampled_from(launcher.NODE_EXECUTABLES), yaml_scalars),
    "name": yaml_values, "params_file": yaml_values, "ros_args": yaml_values, "may_exit": yaml_values,
    "bogus": yaml_values})
graph_doc = st.one_of(
    yaml_values,
    st.fixed_dictionaries({"graph": st.one_of(yaml_values, st.fixed_dictionaries({}, optional={
        "namespace": yaml_values, "until": yaml_values,
        "nodes": st.one_of(yaml_values, st.lists(node_entry, max_size=4)),
        "extra": yaml_values}))}),
)


@settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture,
                                                                   HealthCheck.too_slow])
@given(doc=graph_doc)
def test_graph_loader_only_raises_graph_error(tmp_path, doc):
    path = tmp_path / "graph.yaml"
    path.write_text(yaml.safe_dump(doc, allow_unicode=True))
    try:
        g = launcher.load_graph(path)
    except launcher.GraphError as exc:
        assert str(exc).startswith(str(path))  # names the file, then the problem
    else:
        assert g.nodes and all(n.executable in launcher.NODE_EXECUTABLES for n in g.nodes)


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(text=st.text(max_size=200))
def test_graph_loader_bad_yaml_text(tmp_path, text):
    path = tmp_path / "graph.yaml"
    path.write_text(text)
    try:
        launcher.load_graph(path)
    except launcher.GraphError:
        pass


PARAMS = [Param("f", 1.0, "a float", 0.0, 10.0), Param("i", 3, "an int", 1, 5), Param("b", True, "a bool"),
          Param("s", "a", "a choice", choices=("a", "b")), Param("l", [0.0, 1.0], "a list", length=2),
          Param("names", ["x"], "strings")]


@settings(max_examples=200, deadline=None)
@given(spec=st.sampled_from(PARAMS), value=yaml_values)
def test_param_check_clear_error_or_valid(spec, value):
    try:
        v = spec.check(value)
    except ParameterError as exc:
        assert f"'{spec.name}'" in str(exc)
        return
    kind = type(spec.default)
    assert isinstance(v, kind)
    if kind is float:
        assert 0.0 <= v <= 10.0
    if kind is list and spec.length:
        assert len(v) == spec.length


# ---------------------------------------------------------------------------------------------
# real node processes with malformed parameter files
# ---------------------------------------------------------------------------------------------
BAD_FILES = [
    ("safety_monitor", "safety_monitor:\n  ros__parameters:\n    pdc_emergency: 99999.0\n", "pdc_emergency"),
    ("safety_monitor", "safety_monitor:\n  ros__parameters:\n    pdc_emergency: hot\n", "pdc_emergency"),
    ("safety_monitor", "safety_monitor:\n  ros__parameters:\n    workspace_lower: [0.3, 0.0, 0.0]\n", "workspace"),
    ("safety_monitor", "safety_monitor:\n  ros__parameters:\n    workspace_lower: [0.0, 0.0]\n", "workspace_lower"),
    ("safety_monitor", "safety_monitor:\n  ros__parameters:\n    pdc_emergancy: 2000.0\n", "pdc_emergancy"),
    ("safety_monitor", "safety_monitor:\n  ros__parameters:\n    pdc_emergency: [2280.0\n", ""),
    ("hand_driver", "hand_driver:\n  ros__parameters:\n    backend: bullet\n", "backend"),
    ("hand_driver", "hand_driver:\n  ros__parameters:\n    monitor_timeout: -1.0\n", "monitor_timeout"),
    ("policy_executor", "policy_executor:\n  ros__parameters:\n    episode_steps: 0\n", "episode_steps"),
    ("policy_executor", "policy_executor:\n  ros__parameters:\n    require_policy_dims: [3]\n", "require_policy_dims"),
    ("learner", "learner:\n  ros__parameters:\n    samples_per_iteration: -5\n", "samples_per_iteration"),
    ("learner", "learner:\n  ros__parameters:\n    learning_config: /nonexistent/learning.yaml\n", "learning_config"),
    ("sample_collector", "sample_collector:\n  ros__parameters:\n    run_name: ../escape\n", "run_name"),
    ("sample_collector", "sample_collector:\n  ros__parameters:\n    task_state_topic: ''\n", "task_state_topic"),
    ("sample_collector", "sample_collector: [not, a, mapping\n", ""),
]


@pytest.mark.parametrize("node,text,word", BAD_FILES, ids=[f"{n}-{i}" for i, (n, _, _) in enumerate(BAD_FILES)])
def test_node_rejects_bad_params_file(ros_env, tmp_path, node, text, word):
    pf = tmp_path / "bad.yaml"
    pf.write_text(text)
    (tmp_path / "bags").mkdir()
    keep = tmp_path / "bags" / "episode_000001"
    keep.mkdir()
    (keep / "metadata.yaml").write_text("recorded: yes\n")
    proc = subprocess.run([str(BIN / node), "--ros-args", "--params-file", str(pf)], env=ros_env, cwd=tmp_path,
                          capture_output=True, text=True, timeout=60)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2, out[-2000:]
    assert "Traceback" not in out, out[-2000:]
    err = [line for line in out.splitlines() if line.startswith("error:")]
    assert err, out[-2000:]
    assert word in err[0], err[0]
    assert (keep / "metadata.yaml").read_text() == "recorded: yes\n", "data already recorded is untouched"


def test_learner_refuses_a_damaged_checkpoint_clearly(ros_env, tmp_path):
    ck = tmp_path / "ck.npz"
    ck.write_bytes(b"PK\x03\x04 not really a zip")
    proc = subprocess.run([str(BIN / "learner"), "--ros-args", "-p", f"checkpoint:={ck}"], env=ros_env,
                          capture_output=True, text=True, timeout=60)
    out = proc.stdout + proc.stderr
    assert proc.returncode == 2 and "Traceback" not in out, out[-2000:]
    assert "cannot resume" in out and str(ck) in out
    assert ck.read_bytes() == b"PK\x03\x04 not really a zip", "the damaged checkpoint is left for inspection"


def test_dexrl_launch_rejects_bad_graph(tmp_path):
    g = tmp_path / "graph.yaml"
    g.write_text("graph:\n  nodes:\n    - executable: hand_driver\n      params_file: nowhere.yaml\n")
    proc = subprocess.run([str(BIN / "dexrl"), "launch", str(g)], capture_output=True, text=True, timeout=60)
    assert proc.returncode == 2 and "nowhere.yaml" in proc.stderr and "Traceback" not in proc.stderr
