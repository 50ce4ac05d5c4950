"""A fleet of hands feeding one learner (no ROS): names, episode keys, and the one converter of
dexrl_msgs/EpisodeSamples, the message that carries a finished episode's transitions from a hand's
sample collector to the learner over DDS.

Identity. A hand is a name unique in the fleet (by default its namespace without the leading
slash: ``/hand1`` -> ``hand1``). An episode is identified fleet-wide by its key
``<hand>/<run>/<bag folder>``, e.g. ``hand1/episodes/episode_000012``: the executor's uint32
episode id is unique per hand only (each hand keeps its own ``episode_id_file`` on its own host),
and the bag folder name already tells two bags of one reused id apart (``episode_000012_r1``). The
collector writes the key into the bag (metadata custom_data ``dexrl.fleet_key``), so offline
learning from the bags of all hosts finds the same keys the live learner used, in the order its
checkpoint lists.

:func:`encode` / :func:`decode` turn an episode into the message's fields and back; ``decode``
checks every length and dimension before it allocates anything and raises
:class:`EpisodeSamplesError` naming the field.
"""

from __future__ import annotations

import hashlib
import re
import socket
from dataclasses import dataclass

import numpy as np

STATE_DIM = 3
ACTION_DIM = 2
#: bounds a receiver enforces before it allocates (an episode of the executor's longest
#: episode_steps has at most this many transitions)
MAX_SAMPLES = 100_000
MAX_TEXT = 512
MAX_POLICY_RUNS = 10_000
#: the learner's EpisodeSamples reader depth (episodes): its default (samples_history 0), and the
#: most a fleet launch sets by itself (hands x the collectors' writer histories). One 100-step
#: episode is ~9.1 kB serialised (n x 11 float64 + strings): 5000 ~ 46 MB, 100 000 ~ 0.9 GB when full
DEFAULT_LEARNER_HISTORY = 5000
MAX_LEARNER_HISTORY = 100_000
#: the collector's writer history (its samples_history parameter's default)
DEFAULT_COLLECTOR_HISTORY = 1000

_HAND_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_.-]{0,62}$")
#: episode keys: the hand's characters plus the separators of ``<hand>/<run>/<bag>`` and of a
#: split bag's ``#episode=<id>`` -- no control characters, no commas (the learner's CSV files)
_KEY_RE = re.compile(r"^[A-Za-z0-9_][A-Za-z0-9_./#=-]*$")
_POLICY_RE = re.compile(r"(?:^|/)it(\d+)$")

#: fleet-wide topic names (absolute): the learner lives in the namespace /fleet
FLEET_NAMESPACE = "/fleet"
FLEET_REMAPS = {
    "policy": "/fleet/policy",
    "learner/progress": "/fleet/learner/progress",
    "episode_samples": "/fleet/episode_samples",
}
#: names a hand keeps to itself although the nodes use them absolute: each hand's simulated time
#: is its own (the drivers' lockstep clocks differ)
HAND_REMAPS = {"/clock": "clock"}


class EpisodeSamplesError(ValueError):
    """An EpisodeSamples message that cannot be used; the text names the field and the fault."""


def hand_name(namespace: str, fallback: str | None = None) -> str:
    """The hand's fleet name from its node namespace (``/hand1`` -> ``hand1``, ``/lab/hand1`` ->
    ``lab.hand1``); in the root namespace ``fallback`` or this host's name."""
    ns = (namespace or "/").strip("/")
    name = ns.replace("/", ".") if ns else (fallback or socket.gethostname() or "hand")
    name = re.sub(r"[^A-Za-z0-9_.-]", "_", name)
    if len(name) > 63:  # cut, two long namespaces could give one name: refused instead
        raise ValueError(f"hand name {name!r} (from namespace {namespace!r}): {len(name)} characters, at most 63; "
                         "set the collector's 'hand' parameter or use a shorter namespace")
    check_hand(name)
    return name


def check_hand(name: str) -> str:
    if not isinstance(name, str) or not _HAND_RE.match(name):
        raise ValueError(f"hand name {name!r}: 1..63 characters of A-Z a-z 0-9 _ . - (not starting with . or -)")
    return name


def check_key(key: str) -> str:
    """``key`` if it is a usable episode key: 1..MAX_TEXT characters of A-Z a-z 0-9 _ . - / # =,
    not starting with one of . - / # =; else ValueError naming it (repr)."""
    if not isinstance(key, str) or not key or len(key) > MAX_TEXT or not _KEY_RE.match(key):
        raise ValueError(f"key {key!r}: 1..{MAX_TEXT} characters of A-Z a-z 0-9 _ . - / # = "
                         "(not starting with . - / # =)")
    return key


def episode_key(hand: str, run: str, bag_name: str) -> str:
    """The fleet-unique key of one episode bag."""
    return check_key(f"{check_hand(hand)}/{run}/{bag_name}")


def policy_iteration(policy_id: str):
    """The iteration a policy id names (``run/it7`` -> 7), or None."""
    m = _POLICY_RE.search(str(policy_id))
    return int(m.group(1)) if m else None


# -- run-length coding of per-transition policy ids -------------------------------------------
def policy_runs(policy_ids) -> tuple[list, list]:
    """(ids, counts): consecutive equal policy ids collapsed."""
    ids, counts = [], []
    for p in policy_ids:
        p = str(p)
        if ids and ids[-1] == p:
            counts[-1] += 1
        else:
            ids.append(p)
            counts.append(1)
    return ids, counts


def expand_runs(ids, counts, n: int) -> np.ndarray:
    if len(ids) != len(counts):
        raise EpisodeSamplesError(f"policy_ids has {len(ids)} entries but policy_counts {len(counts)}")
    if len(ids) > MAX_POLICY_RUNS:
        raise EpisodeSamplesError(f"policy_ids: {len(ids)} runs, more than {MAX_POLICY_RUNS}")
    total = sum(int(c) for c in counts)
    if total != n:
        raise EpisodeSamplesError(f"policy_counts sum to {total}, not n = {n}")
    if any(int(c) <= 0 for c in counts):
        raise EpisodeSamplesError("policy_counts: every run must count at least one transition")
    for p in ids:
        if len(p) > MAX_TEXT:
            raise EpisodeSamplesError(f"policy_ids: an id of {len(p)} characters (at most {MAX_TEXT})")
    out = np.empty(n, dtype=object)
    i = 0
    for p, c in zip(ids, counts):
        out[i:i + int(c)] = str(p)
        i += int(c)
    return out


# -- the episode -------------------------------------------------------------------------------
TRANSITION_KEYS = ("s", "a", "r", "s_next", "a_next", "terminal")


@dataclass
class FleetEpisode:
    """One finished episode as the learner needs it."""

    key: str
    hand: str
    episode_id: int
    transitions: dict  # TRANSITION_KEYS -> arrays
    policy_ids: np.ndarray  # (n,) object: the policy that chose each transition's action
    steps: int = 0
    episode_return: float = 0.0
    reason: int = 0
    reason_text: str = ""
    bag_path: str = ""

    @property
    def n(self) -> int:
        return int(np.asarray(self.transitions["r"]).size)


def digest(transitions: dict, policy_ids) -> str:
    """A short content hash: the same key arriving with other content is a conflict (two hands
    under one name), the same content again a repeat."""
    h = hashlib.sha1()
    for k in TRANSITION_KEYS:
        x = np.ascontiguousarray(transitions[k], dtype=bool if k == "terminal" else np.float64)
        h.update(k.encode())
        h.update(str(x.shape).encode())
        h.update(x.tobytes())
    for p in policy_ids:
        h.update(str(p).encode() + b"\0")
    return h.hexdigest()[:16]


def encode(ep: FleetEpisode) -> dict:
    """The EpisodeSamples fields (except header) of ``ep``: set them with setattr."""
    t = ep.transitions
    n = ep.n
    s, a = np.asarray(t["s"], np.float64), np.asarray(t["a"], np.float64)
    s = s.reshape(n, s.shape[1] if s.ndim == 2 else STATE_DIM)
    a = a.reshape(n, a.shape[1] if a.ndim == 2 else ACTION_DIM)
    ids, counts = policy_runs(ep.policy_ids)
    return {
        "hand": ep.hand, "key": ep.key, "episode_id": int(ep.episode_id), "steps": int(ep.steps),
        "episode_return": float(ep.episode_return), "reason": int(ep.reason), "reason_text": str(ep.reason_text),
        "bag_path": str(ep.bag_path), "state_dim": int(s.shape[1]), "action_dim": int(a.shape[1]), "n": n,
        "s": s.ravel(), "a": a.ravel(), "r": np.asarray(t["r"], np.float64).ravel(),
        "s_next": np.asarray(t["s_next"], np.float64).ravel(), "a_next": np.asarray(t["a_next"], np.float64).ravel(),
        "terminal": [bool(x) for x in np.asarray(t["terminal"]).ravel()],
        "policy_ids": ids, "policy_counts": [int(c) for c in counts],
    }


def _text(msg, name):
    v = getattr(msg, name)
    if not isinstance(v, str):
        raise EpisodeSamplesError(f"{name}: not a string")
    if len(v) > MAX_TEXT:
        raise EpisodeSamplesError(f"{name}: {len(v)} characters (at most {MAX_TEXT})")
    return v


def decode(msg, state_dim=STATE_DIM, action_dim=ACTION_DIM, max_samples=MAX_SAMPLES) -> FleetEpisode:
    """FleetEpisode from an EpisodeSamples message (or any object with its fields). Checks the
    dimensions and every array length against n (and n against ``max_samples``) before building
    arrays; raises EpisodeSamplesError naming the field. Values (NaN, inf, actions outside the
    learner's bounds, states far outside its feature grid) are checked by
    :meth:`dexrl_ros.training.LearnerSession.add_episode` before anything is added."""
    key, hand = _text(msg, "key"), _text(msg, "hand")
    if not key:
        raise EpisodeSamplesError("key: empty")
    try:
        check_hand(hand)
    except ValueError as exc:
        raise EpisodeSamplesError(f"hand: {exc}") from None
    try:
        check_key(key)
    except ValueError as exc:
        raise EpisodeSamplesError(str(exc)) from None
    if not key.startswith(hand + "/"):
        raise EpisodeSamplesError(f"key {key!r} does not start with its hand {hand!r}")
    n = int(msg.n)
    if not 0 <= n <= max_samples:
        raise EpisodeSamplesError(f"n = {n}: more than {max_samples} transitions")
    if int(msg.state_dim) != state_dim or int(msg.action_dim) != action_dim:
        raise EpisodeSamplesError(f"state_dim/action_dim {int(msg.state_dim)}/{int(msg.action_dim)}: "
                                  f"the learner needs {state_dim}/{action_dim}")
    want = {"s": n * state_dim, "a": n * action_dim, "r": n, "s_next": n * state_dim,
            "a_next": n * action_dim, "terminal": n}
    for name, size in want.items():
        got = len(getattr(msg, name))
        if got != size:
            raise EpisodeSamplesError(f"{name}: {got} values, expected {size} (n = {n})")
    ids = list(msg.policy_ids)
    counts = [int(c) for c in msg.policy_counts]
    pids = expand_runs(ids, counts, n)
    trans = {
        "s": np.asarray(msg.s, np.float64).reshape(n, state_dim),
        "a": np.asarray(msg.a, np.float64).reshape(n, action_dim),
        "r": np.asarray(msg.r, np.float64).reshape(n),
        "s_next": np.asarray(msg.s_next, np.float64).reshape(n, state_dim),
        "a_next": np.asarray(msg.a_next, np.float64).reshape(n, action_dim),
        "terminal": np.asarray(msg.terminal, dtype=bool).reshape(n),
    }
    return FleetEpisode(key, hand, int(msg.episode_id), trans, pids, int(msg.steps), float(msg.episode_return),
                        int(msg.reason), _text(msg, "reason_text"), _text(msg, "bag_path"))
