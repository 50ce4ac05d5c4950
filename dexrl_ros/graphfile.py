"""The graph file of ``dexrl launch`` and launch/stabilize.launch.py: its data model
(:class:`NodeSpec`, :class:`Graph`, :class:`GraphError`) and the parser of a plain graph file.

A fleet file (``fleet:``, :mod:`dexrl_ros.fleetlaunch`) expands one plain graph file per hand;
:func:`dexrl_ros.launcher.load_graph` reads either. Imports point one way: graphfile <-
fleetlaunch <- launcher.

Graph file format (see config/graph.yaml)::

    graph:
      namespace: ""                   # optional, e.g. /hand1
      until: learner                  # optional: the graph ends when this node exits with 0
      sigterm_timeout: 10.0           # optional: s between SIGINT and SIGTERM at shutdown
      nodes:
        - executable: hand_driver     # console script of dexrl_ros
          name: hand_driver           # optional, default = executable (the prefix of its output)
          params_file: config/hand_driver.yaml
          ros_args: ["-p", "backend:=mujoco"]     # optional extra ROS arguments
          may_exit: false             # optional: exiting with 0 is not a failure

A relative parameter file is looked up in the graph file's folder, in its parent, in the current
directory and then in the package's share directory (:func:`dexrl_ros.resources.find_file`), so
``config/hand_driver.yaml`` is the shipped file wherever the graph file is read from. A
malformed graph file is rejected with a message naming the problem.
"""

from __future__ import annotations

from dataclasses import dataclass, field
from pathlib import Path

import yaml

from dexrl_ros import resources

NODE_EXECUTABLES = tuple(resources.NODE_EXECUTABLES)
#: launch's default grace between SIGINT and SIGTERM; graph.yaml's sigterm_timeout overrides it
DEFAULT_SIGTERM_TIMEOUT = 5.0


class GraphError(ValueError):
    """The graph file is malformed."""


@dataclass
class NodeSpec:
    executable: str
    name: str
    params_file: Path | None
    ros_args: list = field(default_factory=list)
    may_exit: bool = False

    def command(self, namespace="", overrides=()):
        try:
            exe = str(resources.executable(self.executable))  # as ros2 run finds it
        except FileNotFoundError:
            exe = self.executable  # Popen then fails with a message naming it
        cmd = [exe, "--ros-args"]
        if self.params_file is not None:
            cmd += ["--params-file", str(self.params_file)]
        if namespace:
            cmd += ["-r", f"__ns:={namespace}"]
        return cmd + list(self.ros_args) + list(overrides)


@dataclass
class Graph:
    nodes: list
    namespace: str = ""
    until: str | None = None
    sigterm_timeout: float = DEFAULT_SIGTERM_TIMEOUT

    def spec(self, name):
        for n in self.nodes:
            if n.name == name:
                return n
        raise KeyError(name)


def find(name: str, beside: Path, what: str) -> Path:
    """The file ``name`` that graph or fleet file ``beside`` refers to: found next to it, one
    folder up, in the working directory or among the package's shipped files (the package's one
    lookup, :func:`dexrl_ros.resources.find_file`); GraphError naming ``what`` if not found."""
    try:
        return resources.find_file(name, search=(beside.parent, beside.parent.parent, Path.cwd()))
    except FileNotFoundError as exc:
        raise GraphError(f"{beside}: {what}{exc}") from None


def read(path) -> object:
    """The parsed YAML of the graph or fleet file ``path``; GraphError if unreadable."""
    path = Path(path)
    try:
        data = yaml.safe_load(path.read_text())
    except OSError as exc:
        raise GraphError(f"cannot read graph file {path}: {exc.strerror}") from None
    except yaml.YAMLError as exc:
        raise GraphError(f"{path}: not valid YAML: {exc}") from None
    return data


def load(path) -> Graph:
    """The Graph of the plain graph file ``path`` (``graph:``; not a fleet file)."""
    return parse(Path(path), read(path))


def parse(path: Path, data) -> Graph:
    """The Graph of a plain graph file's parsed YAML ``data``; GraphError naming what is wrong."""
    if not isinstance(data, dict) or not isinstance(data.get("graph"), dict):
        raise GraphError(f"{path}: expected a top-level 'graph:' mapping")
    g = data["graph"]
    unknown = set(g) - {"namespace", "until", "nodes", "sigterm_timeout"}
    if unknown:
        raise GraphError(f"{path}: unknown key(s) under graph: {', '.join(sorted(unknown))}")
    nodes_in = g.get("nodes")
    if not isinstance(nodes_in, list) or not nodes_in:
        raise GraphError(f"{path}: graph.nodes must be a non-empty list")
    nodes = []
    for i, n in enumerate(nodes_in):
        where = f"{path}: graph.nodes[{i}]"
        if not isinstance(n, dict):
            raise GraphError(f"{where}: expected a mapping")
        unknown = set(n) - {"executable", "name", "params_file", "ros_args", "may_exit"}
        if unknown:
            raise GraphError(f"{where}: unknown key(s) {', '.join(sorted(unknown))}")
        exe = n.get("executable")
        if exe not in NODE_EXECUTABLES:
            raise GraphError(f"{where}: executable {exe!r} is not one of {', '.join(NODE_EXECUTABLES)}")
        ros_args = n.get("ros_args", [])
        if not isinstance(ros_args, list) or not all(isinstance(a, str) for a in ros_args):
            raise GraphError(f"{where}: ros_args must be a list of strings")
        pf = n.get("params_file")
        nodes.append(NodeSpec(exe, str(n.get("name", exe)), find(pf, path, "params_file ") if pf else None, ros_args,
                              bool(n.get("may_exit", False))))
    names = [n.name for n in nodes]
    if len(set(names)) != len(names):
        raise GraphError(f"{path}: node names must be unique, got {names}")
    until = g.get("until")
    if until is not None and until not in names:
        raise GraphError(f"{path}: graph.until names {until!r}, which is not a node of the graph")
    ns = g.get("namespace", "") or ""
    if not isinstance(ns, str) or (ns and not ns.startswith("/")):
        raise GraphError(f"{path}: graph.namespace must start with '/', got {ns!r}")
    sigterm = g.get("sigterm_timeout", DEFAULT_SIGTERM_TIMEOUT)
    if isinstance(sigterm, bool) or not isinstance(sigterm, (int, float)) or not 0.0 < sigterm <= 600.0:
        raise GraphError(f"{path}: graph.sigterm_timeout must be a number of seconds in (0, 600], got {sigterm!r}")
    return Graph(nodes, ns, until, float(sigterm))
