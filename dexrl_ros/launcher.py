"""``dexrl launch GRAPH.yaml``: start the node graph as subprocesses.

There is no ``launch`` package on PyPI, so this starts the same nodes as
``launch/stabilize.launch.py`` does on a full ROS 2 install -- both read the graph from
config/graph.yaml, and both end it by :func:`exit_decision`: each node executable with
``--ros-args --params-file <file>`` (plus a namespace and extra ROS arguments), its output
prefixed with its name. It shuts all nodes down cleanly (SIGINT, then after ``sigterm_timeout``
SIGTERM, then SIGKILL) on Ctrl-C, when the node named by ``until`` exits with code 0 (the
learner, once converged), or when any node dies unexpectedly -- then it exits non-zero, naming
the node and its exit code.

The graph file format is in :mod:`dexrl_ros.graphfile` (see config/graph.yaml).

"""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import threading
import time
from dataclasses import dataclass
from pathlib import Path

from dexrl_ros import fleetlaunch, graphfile
from dexrl_ros.graphfile import NODE_EXECUTABLES, Graph, GraphError, NodeSpec  # noqa: F401 (re-exported)

@dataclass(frozen=True)
class ExitDecision:
    """What a node's exit means for the graph: ``shutdown`` it or not, with the graph's exit
    ``code`` (0: done, 1: failed) and a one-line ``message`` naming the node."""

    shutdown: bool
    code: int = 0
    message: str = ""


def exit_decision(graph: Graph, name: str, returncode, shutting_down: bool = False) -> ExitDecision:
    """The one rule for a node exit, used by ``dexrl launch`` and launch/stabilize.launch.py:

    - while the graph is shutting down, exits are expected: nothing more to decide;
    - the ``until`` node exiting with 0 (the learner converged) ends the graph with 0;
    - a ``may_exit`` node exiting with 0 is fine; the graph goes on;
    - any other exit (non-zero, killed by a signal, or a node that must run exiting with 0) ends
      the graph with 1, naming the node and its exit code.
    """
    if shutting_down:
        return ExitDecision(False)
    spec = graph.spec(name)
    if returncode == 0 and name == graph.until:
        return ExitDecision(True, 0, f"{name} finished; shutting the graph down")
    if returncode == 0 and spec.may_exit:
        return ExitDecision(False, 0, f"{name} exited with 0")
    signalled = isinstance(returncode, int) and returncode < 0
    how = f"killed by signal {-returncode}" if signalled else f"exit code {returncode}"
    return ExitDecision(True, 1, f"node {name} died unexpectedly ({how}); shutting the graph down")


def load_graph(path, hands=None) -> Graph:
    """The Graph of a graph file, or of a fleet file (``fleet:``, :mod:`dexrl_ros.fleetlaunch`)
    with ``hands`` overriding its number of hands."""
    path = Path(path)
    data = graphfile.read(path)
    if isinstance(data, dict) and "fleet" in data:  # N hands + one learner (dexrl_ros.fleetlaunch)
        return fleetlaunch.load_fleet(path, data, hands)
    if hands is not None:
        raise GraphError(f"{path}: --hands needs a fleet file (e.g. config/fleet.yaml), not a graph file")
    return graphfile.parse(path, data)


class Launcher:
    """Runs a Graph; ``run()`` returns the exit code."""

    def __init__(self, graph: Graph, overrides: dict | None = None, out=sys.stdout, env=None):
        self.graph = graph
        self.overrides = overrides or {}
        self.out = out
        self.env = dict(os.environ if env is None else env)
        self.env.setdefault("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
        self.env["PYTHONUNBUFFERED"] = "1"
        self.procs: dict[str, subprocess.Popen] = {}
        self._lock = threading.Lock()
        self._stop = threading.Event()
        self.width = max(len(n.name) for n in graph.nodes)

    def _pump(self, name, stream):
        for line in iter(stream.readline, ""):
            with self._lock:
                self.out.write(f"[{name.ljust(self.width)}] {line}")
                self.out.flush()
        stream.close()

    def start(self):
        for spec in self.graph.nodes:
            cmd = spec.command(self.graph.namespace, self.overrides.get(spec.name, ()))
            p = subprocess.Popen(cmd, env=self.env, stdout=subprocess.PIPE, stderr=subprocess.STDOUT, text=True,
                                 start_new_session=True)
            self.procs[spec.name] = p
            threading.Thread(target=self._pump, args=(spec.name, p.stdout), daemon=True).start()

    def shutdown(self, grace=None):
        grace = self.graph.sigterm_timeout if grace is None else grace
        for sig, wait in ((signal.SIGINT, grace), (signal.SIGTERM, 2.0), (signal.SIGKILL, 1.0)):
            alive = [p for p in self.procs.values() if p.poll() is None]
            if not alive:
                return
            for p in alive:
                try:
                    os.killpg(p.pid, sig)
                except ProcessLookupError:
                    pass
            deadline = time.monotonic() + wait
            while time.monotonic() < deadline and any(p.poll() is None for p in alive):
                time.sleep(0.05)

    def _say(self, text):
        with self._lock:
            self.out.write(f"[{'launch'.ljust(self.width)}] {text}\n")
            self.out.flush()

    def run(self) -> int:
        self.start()
        code = 0
        try:
            while not self._stop.is_set():
                for name, p in self.procs.items():
                    rc = p.poll()
                    if rc is None:
                        continue
                    decision = exit_decision(self.graph, name, rc)
                    if not decision.shutdown:
                        continue
                    self._say(decision.message)
                    code = decision.code
                    self._stop.set()
                    break
                time.sleep(0.1)
        except KeyboardInterrupt:
            self._say("interrupted; shutting the graph down")
            code = 130
        finally:
            self.shutdown()
        time.sleep(0.2)  # let the output threads drain
        return code


def register(subparsers):
    p = subparsers.add_parser("launch", help="start the node graph described by a graph file")
    p.add_argument("graph", help="graph file, e.g. config/graph.yaml")
    p.add_argument("--set", action="append", default=[], metavar="NODE:NAME:=VALUE",
                   help="override one parameter of one node, e.g. --set hand_driver:backend:=kinematic")
    p.add_argument("--hands", type=int, default=None, metavar="N",
                   help="fleet file: start N hands (namespaces /hand1../handN) and the learner")
    p.add_argument("--only", default=None, metavar="PARTS",
                   help="fleet file: start only these parts, e.g. 'learner' or 'hand2' (the rest runs on other hosts)")
    p.set_defaults(func=_cmd_launch)


def parse_overrides(items):
    out = {}
    for item in items:
        node, sep, rest = item.partition(":")
        if not sep or ":=" not in rest:
            raise GraphError(f"--set {item!r}: expected NODE:NAME:=VALUE")
        out.setdefault(node, []).extend(["-p", rest])
    return out


def _cmd_launch(args):
    try:
        graph = load_graph(args.graph, args.hands)
        if args.only:
            graph = fleetlaunch.select(graph, args.only)
        overrides = parse_overrides(args.set)
        names = {n.name for n in graph.nodes} | {n.name.split("/", 1)[-1] for n in graph.nodes}
        unknown = set(overrides) - names
        if unknown:
            raise GraphError(f"--set names node(s) not in the graph: {', '.join(sorted(unknown))}")
        if any("/" in n.name for n in graph.nodes):  # a fleet: --set policy_executor:... sets every hand's
            overrides = fleetlaunch.overrides_for(graph, overrides)
    except GraphError as exc:
        print(f"dexrl launch: {exc}", file=sys.stderr)
        return 2
    launcher = Launcher(graph, overrides)
    signal.signal(signal.SIGTERM, lambda *_: launcher._stop.set())
    return launcher.run()
