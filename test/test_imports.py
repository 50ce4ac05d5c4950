"""Which part of dexrl_ros may import which, read from the source with ``ast`` (nothing is imported,
so these checks need no ROS): the pure core stays ROS-free, imports point one way, no module grows
past 500 lines. The rules are the table RULES below; docs/architecture.md shows the same table
(test_the_architecture_page_shows_these_rules checks that it does).

Every ``import`` counts, also one inside a function (a lazy import is still a dependency: the
function fails without the module). String references (the gymnasium entry point, the CLI's
``importlib`` dispatch, ``ros2 run`` entry points) are not imports and are not checked.
"""

import ast
import re
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
PKG = ROOT / "dexrl_ros"
MAX_LINES = 500

#: group: (its modules, may it import ROS, the other groups it may import). Modules: "sim/" is the
#: folder (the package and every module in it), "frames.py" one top-level module. Every module of
#: dexrl_ros is in exactly one group; a module may always import its own group.
RULES = {
    "package": (["__init__.py"], False, {"sim"}),
    "base": (["reasons.py", "resources.py", "fileio.py", "blas.py", "cdr_peek.py", "integrity.py",
              "handshake.py", "fleet.py", "oscillation.py"], False, set()),
    "sim": (["sim/"], False, {"base"}),
    "core": (["frames.py", "safety.py", "safety_limits.py", "lockstep.py", "execution.py"], False, {"base", "sim"}),
    "learning": (["learning/"], False, {"base"}),
    "experiments": (["experiments/"], False, {"learning"}),
    "bags": (["bags/"], False, {"base", "sim", "core"}),
    "pipelines": (["training.py", "evaluate.py", "robustness.py", "robustness_plots.py", "plots.py"], False,
                  {"base", "sim", "core", "learning", "bags"}),
    "entry": (["cli.py", "demo.py", "launcher.py", "fleetlaunch.py", "graphfile.py"], False,
              {"base", "sim", "pipelines"}),
    "nodes": (["nodes/"], True, {"base", "sim", "core", "learning", "bags", "pipelines"}),
    "offline": (["offline/"], True, {"base", "bags", "pipelines", "nodes"}),
    "faults": (["faults/"], True, {"base", "bags", "nodes"}),
}

#: the modules issue 15 names as pure: they must stay in a ROS-free group
MUST_BE_PURE = ["sim/", "bags/", "safety.py", "safety_limits.py", "execution.py", "training.py", "learning/",
                "experiments/", "frames.py", "reasons.py", "lockstep.py", "handshake.py", "integrity.py"]

#: third-party modules allowed in named modules only. ament_index_python is a file lookup (no DDS,
#: no rclpy) that resources.py tries first and falls back from when it is absent.
ONLY_IN = {"ament_index_python": {"dexrl_ros.resources"}}

#: import cycles that are known and not yet broken (docs/architecture.md says how to break them).
#: A new cycle fails test_no_import_cycles, and so does an entry here that is no longer a cycle.
KNOWN_CYCLES = [
    # the factory make_backend in sim/backend.py imports the two backends lazily (mujoco only when
    # asked for), and they import their base class HandBackend from sim/backend.py
    ["dexrl_ros.sim.backend", "dexrl_ros.sim.kinematic", "dexrl_ros.sim.mujoco_backend"],
]

_ROS_NAMES = {"rclpy", "rcl_interfaces", "builtin_interfaces", "message_filters", "rosbag2_py"}
_ROS_PREFIXES = ("rcl", "rmw", "rosidl", "ros2", "rosbag2", "launch", "tf2")
_ROS_SUFFIXES = ("_msgs", "_srvs", "_interfaces")


def is_ros(top):
    """A top-level module name of ROS 2 itself (rclpy, the rcl/rmw/rosidl layers, launch, message
    packages such as std_msgs and dexrl_msgs). rosbags, the pure-Python bag library, is not."""
    return top in _ROS_NAMES or top.startswith(_ROS_PREFIXES) or top.endswith(_ROS_SUFFIXES)


def _modules():
    """{dotted name: path} of every module of dexrl_ros."""
    out = {}
    for path in sorted(PKG.rglob("*.py")):
        parts = list(path.relative_to(ROOT).with_suffix("").parts)
        if parts[-1] == "__init__":
            parts = parts[:-1]
        out[".".join(parts)] = path
    return out


MODULES = _modules()


def _imports(name, path):
    """(dexrl_ros modules, other top-level modules) that ``name`` imports, at any level."""
    ours, others = set(), set()
    is_pkg = path.name == "__init__.py"
    for node in ast.walk(ast.parse(path.read_text(), str(path))):
        if isinstance(node, ast.Import):
            targets = [a.name for a in node.names]
        elif isinstance(node, ast.ImportFrom):
            if node.level:
                base = name.split(".") if is_pkg else name.split(".")[:-1]
                base = base[: len(base) - (node.level - 1)]
                prefix = ".".join(base + ([node.module] if node.module else []))
            else:
                prefix = node.module
            targets = [f"{prefix}.{a.name}" if f"{prefix}.{a.name}" in MODULES else prefix for a in node.names]
        else:
            continue
        for t in targets:
            if t.split(".")[0] != "dexrl_ros":
                others.add(t.split(".")[0])
                continue
            while t not in MODULES:  # dexrl_ros.sim.config.load_config -> dexrl_ros.sim.config
                t = t.rsplit(".", 1)[0]
            if t != name:
                ours.add(t)
    return ours, others


GRAPH = {}
EXTERNAL = {}
for _n, _p in MODULES.items():
    GRAPH[_n], EXTERNAL[_n] = _imports(_n, _p)


def _members(pattern):
    if pattern == "__init__.py":
        return {"dexrl_ros"}
    if pattern.endswith("/"):
        pkg = "dexrl_ros." + pattern.rstrip("/").replace("/", ".")
        return {m for m in MODULES if m == pkg or m.startswith(pkg + ".")}
    return {"dexrl_ros." + pattern[: -len(".py")].replace("/", ".")}


def _group_of():
    """{module: group}; the most specific pattern wins (a file's pattern over its folder's)."""
    best = {}
    for group, (patterns, _, _) in RULES.items():
        for pattern in patterns:
            for m in _members(pattern):
                specificity = 0 if pattern.endswith("/") else 1
                if m not in best or specificity > best[m][1]:
                    best[m] = (group, specificity)
    return {m: g for m, (g, _) in best.items()}


GROUP = _group_of()


def test_every_module_is_in_one_group():
    missing = sorted(set(MODULES) - set(GROUP))
    assert not missing, f"modules in no group (add them to RULES here and to docs/architecture.md): {missing}"
    for group, (patterns, _, _) in RULES.items():
        for pattern in patterns:
            assert _members(pattern), f"RULES[{group!r}] names {pattern}, which is not a module of dexrl_ros"


def test_imports_follow_the_rules():
    bad = []
    for m, deps in sorted(GRAPH.items()):
        g = GROUP[m]
        allowed = RULES[g][2] | {g}
        for d in sorted(deps):
            if GROUP[d] not in allowed:
                bad.append(f"{MODULES[m].relative_to(ROOT)} ({g}) imports {d} ({GROUP[d]}); {g} may import "
                           f"{', '.join(sorted(allowed))}")
    assert not bad, "\n".join(bad)


def test_pure_modules_import_no_ros_directly():
    bad = []
    for m, ext in sorted(EXTERNAL.items()):
        if not RULES[GROUP[m]][1]:
            where = f"{MODULES[m].relative_to(ROOT)} ({GROUP[m]}, ROS-free)"
            bad += [f"{where} imports {e}" for e in sorted(ext) if is_ros(e)]
    assert not bad, "\n".join(bad)


def test_pure_modules_reach_no_ros_module_through_others():
    """Transitively: a pure module imports no module that (through any chain) imports ROS."""
    touches = {m for m, ext in EXTERNAL.items() if any(is_ros(e) for e in ext)}
    bad = []
    for m in sorted(MODULES):
        if RULES[GROUP[m]][1]:
            continue
        seen, stack, parent = {m}, [m], {}
        while stack:
            cur = stack.pop()
            for d in GRAPH[cur]:
                if d not in seen:
                    seen.add(d)
                    parent[d] = cur
                    stack.append(d)
        for t in sorted(seen & touches):
            chain = [t]
            while chain[-1] != m:
                chain.append(parent[chain[-1]])
            bad.append(" -> ".join(reversed(chain)) + " (imports ROS)")
    assert not bad, "\n".join(bad)


def test_the_modules_named_pure_are_in_ros_free_groups():
    for pattern in MUST_BE_PURE:
        for m in _members(pattern):
            assert not RULES[GROUP[m]][1], f"{m} must be ROS-free but is in group {GROUP[m]!r}"


def test_restricted_third_party_modules():
    for top, where in ONLY_IN.items():
        users = {m for m, ext in EXTERNAL.items() if top in ext}
        assert users <= where, f"{top} is imported by {sorted(users - where)}; allowed only in {sorted(where)}"


def _cycles():
    """Strongly connected components of more than one module (Tarjan)."""
    index, low, on, stack, out, counter = {}, {}, set(), [], [], [0]

    def visit(v):
        index[v] = low[v] = counter[0]
        counter[0] += 1
        stack.append(v)
        on.add(v)
        for w in GRAPH[v]:
            if w not in index:
                visit(w)
                low[v] = min(low[v], low[w])
            elif w in on:
                low[v] = min(low[v], index[w])
        if low[v] == index[v]:
            comp = set()
            while True:
                w = stack.pop()
                on.discard(w)
                comp.add(w)
                if w == v:
                    break
            if len(comp) > 1:
                out.append(sorted(comp))

    for v in sorted(GRAPH):
        if v not in index:
            visit(v)
    return sorted(out)


def test_no_import_cycles():
    found = _cycles()
    new = [c for c in found if c not in KNOWN_CYCLES]
    assert not new, f"import cycles (lazy imports included): {new}"
    gone = [c for c in KNOWN_CYCLES if c not in found]
    assert not gone, f"no longer cycles: remove them from KNOWN_CYCLES and docs/architecture.md: {gone}"


def test_the_graph_reader_sees_imports():
    """The checks above would pass vacuously on a reader that finds nothing: known edges exist."""
    assert "dexrl_ros.bags.episodes" in GRAPH["dexrl_ros.bags.rawtopics"]
    assert "dexrl_ros.execution" in GRAPH["dexrl_ros.bags.rawtopics"]  # a lazy import, in _replay_episode()
    assert {"dexrl_ros.bags.episodes", "dexrl_ros.bags.rawtopics"} <= GRAPH["dexrl_ros.bags.transitions"]
    assert "dexrl_ros.bags.reader" in GRAPH["dexrl_ros.nodes.bag_replay"]
    assert "rclpy" in EXTERNAL["dexrl_ros.nodes.bag_replay"] and is_ros("dexrl_msgs") and not is_ros("rosbags")


def test_bags_point_one_way():
    """issue 15: data model -> rebuild -> extraction (episodes -> rawtopics -> transitions)."""
    assert "dexrl_ros.bags.rawtopics" not in GRAPH["dexrl_ros.bags.episodes"]
    assert "dexrl_ros.bags.transitions" not in GRAPH["dexrl_ros.bags.episodes"]
    assert "dexrl_ros.bags.transitions" not in GRAPH["dexrl_ros.bags.rawtopics"]


def test_no_module_over_500_lines():
    sizes = {str(p.relative_to(ROOT)): len(p.read_text().splitlines()) for p in PKG.rglob("*.py")}
    long = {path: n for path, n in sorted(sizes.items()) if n > MAX_LINES}
    assert not long, f"modules over {MAX_LINES} lines (split them by responsibility): {long}"


def test_the_architecture_page_shows_these_rules():
    """docs/architecture.md has one row per group: | `group` | modules | ROS | may import |."""
    text = (ROOT / "docs" / "architecture.md").read_text()
    rows = {}
    for line in text.splitlines():
        m = re.match(r"^\|\s*`(\w+)`\s*\|([^|]*)\|([^|]*)\|([^|]*)\|\s*$", line)
        if m:
            ros = m.group(3).strip().lower().startswith("yes")
            rows[m.group(1)] = (ros, set(re.findall(r"`(\w+)`", m.group(4))))
    assert set(rows) == set(RULES), (sorted(rows), sorted(RULES))
    for group, (_, ros, allowed) in RULES.items():
        assert rows[group] == (ros, allowed), (group, rows[group], (ros, allowed))
