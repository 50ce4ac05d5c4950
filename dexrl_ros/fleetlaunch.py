"""A fleet graph for ``dexrl launch`` / ``dexrl demo``: N hands and one learner from one graph file.

Fleet file format (see config/fleet.yaml)::

    fleet:
      graph: config/graph.yaml     # one hand's nodes and the learner, with their parameter files
      hands: 2                     # how many hands (dexrl launch --hands N overrides it)
      learner: learner             # the graph's node that runs once, in the namespace /fleet
      hand_namespace: /hand{i}     # {i}: the hand's number, 1..N
      per_hand:                    # ROS parameters per hand: {i} its number, {n} the number of hands,
                                   # or an integer expression of them, e.g. {2000//n}
        policy_executor: {seed: "{i}", samples_per_policy: "{2000//n}"}

Every node of the graph except the learner runs once per hand, in the hand's namespace, named
``hand<i>/<node>``; the learner runs once in ``/fleet``. Each hand's nodes remap the
learner-facing topics to the fleet-wide names (:data:`dexrl_ros.fleet.FLEET_REMAPS`):
``policy`` and ``learner/progress`` come from the learner, ``episode_samples`` goes to it. All
other topics and services stay inside the hand's namespace (``/clock`` too: each hand's lockstep
time is its own), so a hand's safety loop never depends on another host.
``select(graph, "learner,hand2")`` keeps only some of them -- the part of the fleet that runs on
one machine (README: several hosts).
"""

from __future__ import annotations

import ast
import dataclasses
import re
import sys
from pathlib import Path

import yaml

from dexrl_ros import fleet, graphfile
from dexrl_ros.graphfile import GraphError

_KEYS = {"graph", "hands", "learner", "hand_namespace", "per_hand"}
MAX_HANDS = 64


def load_fleet(path, data, hands=None):
    """Graph (see dexrl_ros.graphfile) of the fleet file ``path`` (``data``: its parsed YAML)."""
    path = Path(path)
    f = data.get("fleet")
    if not isinstance(f, dict):
        raise GraphError(f"{path}: expected a top-level 'fleet:' mapping")
    unknown = set(f) - _KEYS
    if unknown:
        raise GraphError(f"{path}: unknown key(s) under fleet: {', '.join(sorted(unknown))}")
    gfile = f.get("graph", "config/graph.yaml")
    if not isinstance(gfile, str):
        raise GraphError(f"{path}: fleet.graph must be a path, got {gfile!r}")
    graph = graphfile.load(graphfile.find(gfile, path, "fleet.graph "))
    n = f.get("hands", 1) if hands is None else hands
    if isinstance(n, bool) or not isinstance(n, int) or not 1 <= n <= MAX_HANDS:
        raise GraphError(f"{path}: the number of hands must be an integer in 1..{MAX_HANDS}, got {n!r}")
    learner = f.get("learner", "learner")
    if learner not in [s.name for s in graph.nodes]:
        raise GraphError(f"{path}: fleet.learner names {learner!r}, which is not a node of {gfile}")
    ns_tpl = f.get("hand_namespace", "/hand{i}")
    if not isinstance(ns_tpl, str) or "{i}" not in ns_tpl or not ns_tpl.startswith("/"):
        raise GraphError(f"{path}: fleet.hand_namespace must start with '/' and contain {{i}}, got {ns_tpl!r}")
    per_hand = f.get("per_hand") or {}
    names = {s.name for s in graph.nodes}
    if not isinstance(per_hand, dict) or not all(isinstance(v, dict) for v in per_hand.values()):
        raise GraphError(f"{path}: fleet.per_hand must map node names to {{parameter: value}} mappings")
    bad = set(per_hand) - names
    if bad:
        raise GraphError(f"{path}: fleet.per_hand names node(s) not in {gfile}: {', '.join(sorted(bad))}")
    return expand(graph, n, learner, ns_tpl, per_hand)


_TEMPLATE = re.compile(r"\{([^{}]*)\}")


def _eval(expr, names):
    """An integer expression of ``names`` (i, n), integers and + - * // ( ) -- nothing else."""
    def ev(node):
        if isinstance(node, ast.Expression):
            return ev(node.body)
        if isinstance(node, ast.Constant) and isinstance(node.value, int) and not isinstance(node.value, bool):
            return node.value
        if isinstance(node, ast.Name) and node.id in names:
            return names[node.id]
        if isinstance(node, ast.BinOp) and isinstance(node.op, (ast.Add, ast.Sub, ast.Mult, ast.FloorDiv)):
            a, b = ev(node.left), ev(node.right)
            if isinstance(node.op, ast.FloorDiv):
                if b == 0:
                    raise ValueError("division by zero")
                return a // b
            return a + b if isinstance(node.op, ast.Add) else a - b if isinstance(node.op, ast.Sub) else a * b
        raise ValueError(f"only integers, {', '.join(names)} and + - * // are allowed")

    return ev(ast.parse(expr.strip(), mode="eval"))


def _fmt(v, i, n=1):
    """A per-hand value: '{i}' is the hand's number, '{n}' the number of hands, and an integer
    expression of them such as '{2000//n}' (each hand's share of an iteration) is evaluated."""
    if isinstance(v, bool):
        return "true" if v else "false"

    def sub(m):
        try:
            return str(_eval(m.group(1), {"i": i, "n": n}))
        except (SyntaxError, ValueError) as exc:
            raise GraphError(f"fleet.per_hand value {v!r}: {{{m.group(1)}}}: {exc}") from None

    return _TEMPLATE.sub(sub, str(v))


def hand_namespaces(n, ns_tpl="/hand{i}"):
    return [ns_tpl.replace("{i}", str(i)) for i in range(1, n + 1)]


def param_value(spec, name):
    """The value node ``spec`` gets for ROS parameter ``name`` as written in the graph: the last
    ``-p name:=value`` of its ros_args, else its params file's (any section), else None."""
    for i in range(len(spec.ros_args) - 1, 0, -1):
        if spec.ros_args[i - 1] == "-p" and str(spec.ros_args[i]).startswith(f"{name}:="):
            return yaml.safe_load(str(spec.ros_args[i]).split(":=", 1)[1])
    if spec.params_file is not None and Path(spec.params_file).is_file():
        data = yaml.safe_load(Path(spec.params_file).read_text()) or {}
        for section in data.values() if isinstance(data, dict) else ():
            params = (section or {}).get("ros__parameters") if isinstance(section, dict) else None
            if isinstance(params, dict) and name in params:
                return params[name]
    return None


def _history(v, what):
    if isinstance(v, bool) or not isinstance(v, int) or v < 0:
        raise GraphError(f"{what}: samples_history must be an integer >= 0, got {v!r}")
    return v


def learner_history(learner_spec, collector_specs):
    """(ros_args to add to the learner, warning or None): the learner's samples reader must hold
    the writer histories of all hands at once (a restarted learner catching up with every hand;
    beyond its depth, acknowledged episodes are dropped without a trace). Unless the graph sets the
    learner's samples_history (nonzero), it becomes the sum of the collectors' histories, at least
    fleet.DEFAULT_LEARNER_HISTORY and at most fleet.MAX_LEARNER_HISTORY; a set value smaller than
    that sum is kept, with a warning naming both numbers."""
    need = sum(_history(param_value(c, "samples_history") or fleet.DEFAULT_COLLECTOR_HISTORY, c.name)
               for c in collector_specs)
    have = _history(param_value(learner_spec, "samples_history") or 0, learner_spec.name)
    if have:
        if have < need:
            return [], (f"the learner's samples_history {have} is smaller than the {len(collector_specs)} hands' "
                        f"collector histories together ({need} episodes): a restarted learner catching up with "
                        f"all of them may drop episodes; set it to {need} or more (~9.1 kB per 100-step episode)")
        return [], None
    depth = min(max(need, fleet.DEFAULT_LEARNER_HISTORY), fleet.MAX_LEARNER_HISTORY)
    note = None
    if depth < need:
        note = (f"the {len(collector_specs)} hands' collector histories together hold {need} episodes, more than "
                f"the learner's samples_history is set to by itself ({fleet.MAX_LEARNER_HISTORY}, ~0.9 GB at 100 "
                "steps): lower the collectors' samples_history or set the learner's explicitly")
    return ["-p", f"samples_history:={depth}"], note


def _stderr(text):
    print(f"dexrl launch: warning: {text}", file=sys.stderr)


def expand(graph, n, learner="learner", ns_tpl="/hand{i}", per_hand=None, warn=_stderr):
    """The fleet Graph: the learner once in /fleet, every other node once per hand. The learner's
    samples_history is set from the hands' collector histories (:func:`learner_history`); a
    warning goes to ``warn``."""
    per_hand = per_hand or {}
    remaps = [x for k, v in {**fleet.FLEET_REMAPS, **fleet.HAND_REMAPS}.items() for x in ("-r", f"{k}:={v}")]
    if graph.namespace:
        raise GraphError("a fleet's graph must not set graph.namespace (each hand gets its own)")
    nodes, seen = [], {}
    for spec in graph.nodes:
        if spec.name == learner:
            ns = ["-r", f"__ns:={fleet.FLEET_NAMESPACE}"]
            nodes.append(dataclasses.replace(spec, ros_args=ns + list(spec.ros_args)))
    namespaces = hand_namespaces(n, ns_tpl)
    for i, ns in enumerate(namespaces, start=1):
        try:
            hand = fleet.hand_name(ns)
        except ValueError as exc:
            raise GraphError(f"fleet.hand_namespace {ns_tpl!r}: hand {i}: {exc}") from None
        if hand in seen:  # one name for two hands: their episode keys would collide at the learner
            raise GraphError(f"fleet.hand_namespace {ns_tpl!r}: hands {seen[hand]} ({namespaces[seen[hand] - 1]}) "
                             f"and {i} ({ns}) get the same hand name {hand!r}")
        seen[hand] = i
        for spec in graph.nodes:
            if spec.name == learner:
                continue
            params = [x for k, v in (per_hand.get(spec.name) or {}).items() for x in ("-p", f"{k}:={_fmt(v, i, n)}")]
            nodes.append(dataclasses.replace(spec, name=f"{hand}/{spec.name}",
                                             ros_args=["-r", f"__ns:={ns}"] + remaps + list(spec.ros_args) + params))
    learners = [i for i, s in enumerate(nodes) if s.name == learner]
    collectors = [s for s in nodes if s.executable == "sample_collector"]
    if learners and collectors:
        extra, note = learner_history(nodes[learners[0]], collectors)
        if extra:
            nodes[learners[0]] = dataclasses.replace(nodes[learners[0]], ros_args=list(nodes[learners[0]].ros_args)
                                                     + extra)
        if note and warn is not None:
            warn(note)
    return dataclasses.replace(graph, nodes=nodes)


def parts(graph):
    """{part name: [node names]}: 'learner' and one entry per hand."""
    out = {}
    for s in graph.nodes:
        part = s.name.split("/", 1)[0] if "/" in s.name else "learner"
        out.setdefault(part, []).append(s.name)
    return out


def select(graph, only: str):
    """Keep the parts named in ``only`` (comma-separated: 'learner', 'hand2', ...). Without the
    learner the graph has no ``until``: it runs until interrupted."""
    want = [x.strip() for x in only.split(",") if x.strip()]
    have = parts(graph)
    bad = [w for w in want if w not in have]
    if bad or not want:
        raise GraphError(f"--only {only!r}: no part(s) {', '.join(bad) or '(none given)'}; the fleet has "
                           f"{', '.join(have)}")
    keep = {name for w in want for name in have[w]}
    nodes = [s for s in graph.nodes if s.name in keep]
    until = graph.until if graph.until in keep else None
    return dataclasses.replace(graph, nodes=nodes, until=until)


def overrides_for(graph, per_node: dict) -> dict:
    """Spread overrides given per base node name (``policy_executor``) to every copy of that
    node (``hand1/policy_executor``, ...); names of single nodes pass through."""
    out = {}
    for name in [s.name for s in graph.nodes]:
        base = name.split("/", 1)[1] if "/" in name else name
        vals = list(per_node.get(base, ())) + (list(per_node.get(name, ())) if name != base else [])
        if vals:
            out[name] = vals
    return out
