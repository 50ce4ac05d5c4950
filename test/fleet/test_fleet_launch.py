"""config/fleet.yaml -> the node list `dexrl launch --hands N` starts: one learner in /fleet,
every other node once per hand in /hand<i> with the learner-facing topics remapped, per-hand
files; --only keeps a part (one host's share); malformed fleet files are named."""

from pathlib import Path

import pytest
import yaml

from dexrl_ros import fleetlaunch, launcher
from dexrl_ros.cli import main as dexrl

ROOT = Path(__file__).resolve().parents[2]
FLEET = ROOT / "config" / "fleet.yaml"


def _args(spec):
    return spec.command("")[1:]


def test_fleet_file_expands_to_hands_and_one_learner():
    g = launcher.load_graph(FLEET, hands=3)
    names = [n.name for n in g.nodes]
    assert names.count("learner") == 1 and g.until == "learner"
    assert len(names) == 1 + 3 * 4
    assert {n.split("/")[0] for n in names if "/" in n} == {"hand1", "hand2", "hand3"}
    learner = next(n for n in g.nodes if n.name == "learner")
    assert "__ns:=/fleet" in _args(learner)
    ex2 = next(n for n in g.nodes if n.name == "hand2/policy_executor")
    a = _args(ex2)
    for rule in ("__ns:=/hand2", "policy:=/fleet/policy", "learner/progress:=/fleet/learner/progress",
                 "episode_samples:=/fleet/episode_samples", "/clock:=clock"):
        assert rule in a, rule
    assert "episode_id_file:=bags/hand2/policy_executor_episode_id.json" in a and "seed:=2" in a
    col3 = next(n for n in g.nodes if n.name == "hand3/sample_collector")
    assert "output_dir:=bags/hand3" in _args(col3)
    # files of different hands never coincide on one machine
    files = [x for n in g.nodes for x in _args(n) if x.startswith(("episode_id_file:=", "output_dir:="))]
    assert len(files) == len(set(files)) == 6


def test_only_selects_one_hosts_part():
    g = launcher.load_graph(FLEET, hands=3)
    h2 = fleetlaunch.select(g, "hand2")
    assert [n.name for n in h2.nodes] == [f"hand2/{x}" for x in
                                         ("hand_driver", "safety_monitor", "sample_collector", "policy_executor")]
    assert h2.until is None  # no learner here: runs until interrupted
    ln = fleetlaunch.select(g, "learner")
    assert [n.name for n in ln.nodes] == ["learner"] and ln.until == "learner"
    with pytest.raises(launcher.GraphError, match="no part"):
        fleetlaunch.select(g, "hand9")


def test_overrides_spread_to_every_hand():
    g = launcher.load_graph(FLEET, hands=2)
    o = fleetlaunch.overrides_for(g, {"hand_driver": ["-p", "backend:=kinematic"],
                                      "hand2/hand_driver": ["-p", "seed:=9"], "learner": ["-p", "seed:=1"]})
    assert o["hand1/hand_driver"] == ["-p", "backend:=kinematic"]
    assert o["hand2/hand_driver"] == ["-p", "backend:=kinematic", "-p", "seed:=9"]
    assert o["learner"] == ["-p", "seed:=1"]


@pytest.mark.parametrize("fields, text", [
    ({"hands": 0}, "integer in 1..64"),
    ({"hands": 2, "colour": "red"}, "unknown key(s) under fleet: colour"),
    ({"learner": "teacher"}, "fleet.learner names 'teacher'"),
    ({"hand_namespace": "hand"}, "must start with '/' and contain {i}"),
    ({"per_hand": {"gripper": {"a": 1}}}, "per_hand names node(s) not in"),
    ({"graph": "nowhere.yaml"}, "fleet.graph 'nowhere.yaml' not found"),
])
def test_malformed_fleet_files_are_named(tmp_path, fields, text):
    f = tmp_path / "f.yaml"
    f.write_text(yaml.safe_dump({"fleet": {"graph": str(ROOT / "config" / "graph.yaml"), **fields}}))
    with pytest.raises(launcher.GraphError) as exc:
        launcher.load_graph(f)
    assert text in str(exc.value)


def test_cli_refuses_hands_with_a_plain_graph_and_unknown_parts(capsys):
    assert dexrl(["launch", str(ROOT / "config" / "graph.yaml"), "--hands", "2"]) == 2
    assert "--hands needs a fleet file" in capsys.readouterr().err
    assert dexrl(["launch", str(FLEET), "--only", "hand7"]) == 2
    assert "no part(s) hand7" in capsys.readouterr().err
    assert dexrl(["launch", str(FLEET), "--set", "gripper:x:=1"]) == 2
    assert "--set names node(s) not in the graph: gripper" in capsys.readouterr().err


def test_per_hand_values_may_use_the_hand_count():
    for n, share in ((1, 2000), (3, 666), (4, 500)):
        g = launcher.load_graph(FLEET, hands=n)
        ex = next(s for s in g.nodes if s.name == f"hand{n}/policy_executor")
        assert f"samples_per_policy:={share}" in _args(ex) and f"seed:={n}" in _args(ex)
    assert fleetlaunch._fmt("x{i}y{n*2+1}", 3, 5) == "x3y11"
    for bad in ("{__import__('os')}", "{n/2}", "{2000//0}", "{m}"):
        with pytest.raises(launcher.GraphError, match="fleet.per_hand value"):
            fleetlaunch._fmt(bad, 1, 2)


def test_long_or_duplicate_hand_names_are_refused(monkeypatch):
    graph = launcher.load_graph(FLEET, hands=1)
    long_ns = "/" + "h" * 70 + "{i}"
    with pytest.raises(launcher.GraphError, match=r"hand 1: hand name 'h{70}1' \(from namespace '/h{70}1'\): "
                       "71 characters, at most 63"):
        fleetlaunch.load_fleet(FLEET, {"fleet": {"graph": str(ROOT / "config" / "graph.yaml"), "hands": 2,
                                                 "hand_namespace": long_ns}})
    monkeypatch.setattr(fleetlaunch, "hand_namespaces", lambda n, tpl: ["/lab/a", "/lab.a"][:n])
    with pytest.raises(launcher.GraphError, match=r"hands 1 \(/lab/a\) and 2 \(/lab.a\) get the same hand name "
                       "'lab.a'"):
        fleetlaunch.expand(graph, 2)


def _history_of(g):
    return [a for a in _args(g.spec("learner")) if a.startswith("samples_history:=")]


def test_learner_reader_holds_every_hands_collector_history(tmp_path):
    # config/learner.yaml leaves it to the launch (0); collectors keep 1000 episodes each
    assert _history_of(launcher.load_graph(FLEET, hands=2)) == ["samples_history:=5000"]  # at least the default
    assert _history_of(launcher.load_graph(FLEET, hands=8)) == ["samples_history:=8000"]
    # a per-hand collector history counts per hand; the depth has an upper bound, with a warning
    graph = launcher.load_graph(ROOT / "config" / "graph.yaml")
    notes = []
    g = fleetlaunch.expand(graph, 3, per_hand={"sample_collector": {"samples_history": "{i}0000"}}, warn=notes.append)
    assert _history_of(g)[-1] == "samples_history:=60000" and notes == []
    g = fleetlaunch.expand(graph, 40, per_hand={"sample_collector": {"samples_history": "5000"}}, warn=notes.append)
    assert _history_of(g)[-1] == "samples_history:=100000"
    assert notes and "together hold 200000 episodes, more than the learner's samples_history is set to by itself " \
        "(100000" in notes[0]


def test_a_smaller_learner_history_set_by_the_user_is_kept_with_a_warning(tmp_path):
    graph = launcher.load_graph(ROOT / "config" / "graph.yaml")
    spec = graph.spec("learner")
    graph.nodes[graph.nodes.index(spec)] = type(spec)(spec.executable, spec.name, spec.params_file,
                                                      ["-p", "samples_history:=3000"])
    notes = []
    g = fleetlaunch.expand(graph, 4, warn=notes.append)
    assert _history_of(g) == ["samples_history:=3000"]
    assert notes == ["the learner's samples_history 3000 is smaller than the 4 hands' collector histories together "
                     "(4000 episodes): a restarted learner catching up with all of them may drop episodes; set it to "
                     "4000 or more (~9.1 kB per 100-step episode)"]
    notes.clear()
    fleetlaunch.expand(graph, 3, warn=notes.append)
    assert notes == []
