"""Publisher integrity without DDS Security (no ROS): who may publish on a topic.

The PyPI FastDDS build has no security plugins, so nothing authenticates a publisher. What rclpy
does give is graph introspection: ``node.get_publishers_info_by_topic(topic)`` lists every
publisher with its node name, namespace and GID. A node polls it (a few times a second, ~40 µs a
call) and feeds the list to a :class:`PublisherCheck`, which says whether every publisher is the
node this graph expects there:

- a publisher of any other node (another name, another namespace) is **foreign**, at once; one
  whose node name DDS has not announced yet is foreign once it stayed nameless for
  ``unknown_grace`` seconds (rmw announces names within about a second; a raw DDS writer never);
- a second publisher of the expected node itself (two graphs in one domain, or a copy started by
  hand) is reported at once and becomes foreign once it has been there ``duplicate_grace``
  seconds: a node killed with -9 and restarted leaves its old endpoint in the graph until the DDS
  participant lease ends (measured here: 20 s), and that must not stop the hand for good.

An expected name may be a pattern (``fnmatch``: ``*`` also matches ``/``): the learner expects
``/*/sample_collector`` and ``/sample_collector``, every hand's collector however many hands join.
Each node a pattern matches is checked for duplicates on its own.

What it cannot do: tell a deliberate spoofer that names its node like ours (and kills or
outlives ours) from the real node. Network isolation is the boundary (README "Threat model").
"""

from __future__ import annotations

from dataclasses import dataclass, field
from fnmatch import fnmatchcase

#: the name rmw reports for an endpoint whose node has not been announced yet
UNKNOWN_NODE = "_NODE_NAME_UNKNOWN_"
#: longer than the DDS participant lease (20 s): a killed node's endpoint is gone by then
DUPLICATE_GRACE_S = 30.0
#: rmw announces a new node's name within about a second (measured here: 0.95 s)
UNKNOWN_GRACE_S = 3.0


def fqn(namespace: str, name: str) -> str:
    ns = namespace.rstrip("/")
    return f"{ns}/{name}" if ns else f"/{name}"


def is_pattern(name: str) -> bool:
    return any(c in name for c in "*?[")


def resolve(names, own_namespace: str) -> frozenset:
    """Expected node names or patterns: absolute ('/learner', '/*/sample_collector') or relative
    to the checking node's namespace."""
    out = set()
    for n in names:
        n = str(n).strip()
        if not n:
            continue
        out.add(n if n.startswith("/") else fqn(own_namespace, n))
    return frozenset(out)


@dataclass
class Endpoint:
    node: str  # fully qualified node name ('/hand1/hand_driver'), or UNKNOWN_NODE
    gid: tuple


@dataclass
class PublisherCheck:
    topic: str
    expected: frozenset
    duplicate_grace: float = DUPLICATE_GRACE_S
    unknown_grace: float = UNKNOWN_GRACE_S
    _first_seen: dict = field(default_factory=dict)  # gid -> time first seen
    foreign: list = field(default_factory=list)  # node names, newest evaluation
    duplicates: list = field(default_factory=list)  # expected nodes with more than one publisher

    def is_expected(self, node: str) -> bool:
        if node in self.expected:
            return True
        return node != UNKNOWN_NODE and any(fnmatchcase(node, p) for p in self.expected if is_pattern(p))

    def update(self, endpoints, now: float) -> tuple:
        """Evaluate the current publishers; returns (ok, text naming the offenders)."""
        gids = {e.gid for e in endpoints}
        for gid in list(self._first_seen):
            if gid not in gids:
                del self._first_seen[gid]
        for e in endpoints:
            self._first_seen.setdefault(e.gid, now)
        foreign, by_node = [], {}
        for e in endpoints:
            if self.is_expected(e.node):
                by_node.setdefault(e.node, []).append(e)
            elif e.node != UNKNOWN_NODE:
                foreign.append(e.node)
            elif now - self._first_seen[e.gid] >= self.unknown_grace:
                foreign.append(f"a publisher whose node stayed unnamed for {self.unknown_grace:g} s")
        dups, dup_foreign = [], []
        for node, eps in by_node.items():
            if len(eps) > 1:
                # the oldest endpoint is the original; the others count from when they appeared
                eps = sorted(eps, key=lambda e: self._first_seen[e.gid])
                dups.append(f"{node} x{len(eps)}")
                if any(now - self._first_seen[e.gid] >= self.duplicate_grace for e in eps[1:]):
                    dup_foreign.append(f"{node} (twice for {self.duplicate_grace:g} s)")
        self.foreign = sorted(set(foreign)) + dup_foreign
        self.duplicates = dups
        if self.foreign:
            return False, (f"foreign publisher(s) on {self.topic}: {', '.join(self.foreign)} "
                           f"(expected only {', '.join(sorted(self.expected)) or 'none'})")
        return True, ""

    def note(self) -> str:
        """A text for the log while a duplicate is in its grace period ('' otherwise)."""
        if self.duplicates and not self.foreign:
            return (f"{self.topic}: more than one publisher of the expected node ({', '.join(self.duplicates)}): "
                    f"an earlier incarnation's endpoint until the DDS lease ends, or a second graph in this domain; "
                    f"a stop if it stays {self.duplicate_grace:g} s")
        return ""
