"""The data model of learning from bags: :class:`Transitions` (s, a, r, s', a', terminal) and
how an episode's TaskState messages become them (:func:`episode_transitions`). No bag I/O here:
:mod:`dexrl_ros.bags.rawtopics` rebuilds task states from raw topics with it, and
:mod:`dexrl_ros.bags.transitions` reads bags with both (imports point one way: episodes ->
rawtopics -> transitions).

Contract (per episode; its TaskState messages in step order s_0..s_T, each carrying the state,
the action taken there, the reward r(s, a) of eq 4.2 and the terminal/truncated flags):

- transitions i = 0..T-1 are (s_i, a_i, r_i, s_{i+1}, a_{i+1}, terminal_i) with r_i = reward of
  s_i and terminal_i = False;
- if s_{i+1} is terminal: r_i := reward field of that terminal TaskState (the high terminal cost
  of thesis §4.3), terminal_i = True and a' = 0 (no bootstrapping); nothing follows a terminal;
- the last TaskState of a truncated episode (or of an episode without an end) has no successor
  and yields no transition.

Bad data never raises: a pair that cannot form a transition is dropped and counted by reason
(counts are in transitions): ``nan`` (non-finite state/reward, or action of a non-terminal
successor), ``gap`` (step numbering jumps), ``duplicate_step``, ``after_end`` (task states after
the terminal/truncated one), ``incomplete_episode`` (the unfinished last episode of a truncated
file). Task states recorded out of step order are re-sorted by step; header stamps that go
backwards while the step increases are reported (``out_of_order_stamps``) but not dropped.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np


STATE_DIM = 3
ACTION_DIM = 2


@dataclass
class EpisodeInfo:
    source: str
    episode_id: int
    task_states: int
    transitions: int
    episode_return: float  # sum of the reward fields (as the collector announces it)
    end: str  # "terminal", "truncated" or "none"
    reason: int
    reason_text: str
    policy_ids: tuple


@dataclass
class Transitions:
    """Arrays for ``PolicyIteration.add_samples(t.s, t.a, t.r, t.s_next, t.a_next, t.terminal)``.

    s, s_next (N, 3) float64; a, a_next (N, 2) float64; r (N,) float64; terminal (N,) bool;
    policy_ids (N,) object (policy that chose a); episode_ids (N,) int64; steps (N,) int64 (i).
    """

    s: np.ndarray
    a: np.ndarray
    r: np.ndarray
    s_next: np.ndarray
    a_next: np.ndarray
    terminal: np.ndarray
    policy_ids: np.ndarray
    episode_ids: np.ndarray
    steps: np.ndarray
    episodes: list = field(default_factory=list)
    dropped: collections.Counter = field(default_factory=collections.Counter)
    warnings: list = field(default_factory=list)

    def __len__(self):
        return int(self.r.shape[0])

    @classmethod
    def empty(cls):
        return cls(np.zeros((0, STATE_DIM)), np.zeros((0, ACTION_DIM)), np.zeros(0), np.zeros((0, STATE_DIM)),
                   np.zeros((0, ACTION_DIM)), np.zeros(0, dtype=bool), np.zeros(0, dtype=object),
                   np.zeros(0, dtype=np.int64), np.zeros(0, dtype=np.int64))

    @classmethod
    def concat(cls, parts):
        parts = list(parts)
        if not parts:
            return cls.empty()
        out = cls(*(np.concatenate([getattr(p, k) for p in parts]) for k in
                    ("s", "a", "r", "s_next", "a_next", "terminal", "policy_ids", "episode_ids", "steps")))
        for p in parts:
            out.episodes.extend(p.episodes)
            out.dropped.update(p.dropped)
            out.warnings.extend(w for w in p.warnings if w not in out.warnings)
        return out

    def by_episode(self):
        """[(episode_id, Transitions)] in order -- to feed a multi-episode bag (e.g. one made by
        ``ros2 bag record``) to the learner episode by episode."""
        out = []
        if len(self) == 0:
            return out
        ids = self.episode_ids
        starts = [0] + [i for i in range(1, len(ids)) if ids[i] != ids[i - 1]] + [len(ids)]
        for a, b in zip(starts[:-1], starts[1:]):
            part = Transitions(*(getattr(self, k)[a:b] for k in
                                 ("s", "a", "r", "s_next", "a_next", "terminal", "policy_ids", "episode_ids", "steps")))
            part.episodes = [e for e in self.episodes if e.episode_id == int(ids[a])][:1]
            out.append((int(ids[a]), part))
        return out

    def arrays(self):
        """(s, a, r, s_next, a_next, terminal)."""
        return self.s, self.a, self.r, self.s_next, self.a_next, self.terminal


def _vec(x, n):
    v = np.asarray(x, dtype=np.float64).ravel()
    if v.size != n:
        raise ValueError(f"expected {n} values, got {v.size}")
    return v


def _stamp_ns(m):
    try:
        st = m.header.stamp
        return int(st.sec) * 1_000_000_000 + int(st.nanosec)
    except AttributeError:
        return None


def episode_transitions(task_states, source="", complete_only=False):
    """Transitions of ONE episode from its TaskState messages (any objects with the TaskState
    fields), given in recorded order. ``complete_only``: an episode without a terminal or
    truncated TaskState yields nothing (counted as ``incomplete_episode``)."""
    dropped = collections.Counter()
    warnings = []
    msgs = list(task_states)
    if not msgs:
        return _build([], source, None, dropped, warnings, info=None)
    eid = int(msgs[0].episode_id)
    where = f"{source}: episode {eid}" if source else f"episode {eid}"
    # recorded order vs step order
    steps_rec = [int(m.step) for m in msgs]
    reordered = sum(1 for i in range(1, len(steps_rec)) if steps_rec[i] < max(steps_rec[:i]))
    order = sorted(range(len(msgs)), key=lambda i: steps_rec[i])
    if reordered:
        warnings.append(f"{where}: {reordered} task state(s) recorded out of step order (re-sorted by step)")
    seen, seq = set(), []
    for i in order:
        k = steps_rec[i]
        if k in seen:
            dropped["duplicate_step"] += 1
            continue
        seen.add(k)
        seq.append(msgs[i])
    # parse and validate
    rows = []
    for m in seq:
        try:
            s = _vec(m.state, STATE_DIM)
            a = _vec(m.action, ACTION_DIM)
            r = float(m.reward)
        except (ValueError, TypeError) as exc:
            warnings.append(f"{where} step {int(m.step)}: malformed task state ({exc})")
            s, a, r = np.full(STATE_DIM, np.nan), np.full(ACTION_DIM, np.nan), math.nan
        rows.append((int(m.step), s, a, r, bool(m.terminal), bool(m.truncated), m))
    stamps = [_stamp_ns(m) for m in seq]
    back = sum(1 for i in range(1, len(stamps)) if stamps[i] is not None and stamps[i - 1] is not None
               and stamps[i] < stamps[i - 1])
    if back:
        warnings.append(f"{where}: {back} header stamp(s) go backwards while the step increases (kept)")
    # the end of the episode
    end_idx = next((i for i, row in enumerate(rows) if row[4] or row[5]), None)
    if end_idx is not None and end_idx + 1 < len(rows):
        dropped["after_end"] += len(rows) - end_idx - 1
        warnings.append(f"{where}: {len(rows) - end_idx - 1} task state(s) after the episode's end ignored")
        rows = rows[: end_idx + 1]
    end_row = rows[end_idx] if end_idx is not None else None
    end = "none" if end_row is None else ("terminal" if end_row[4] else "truncated")
    ret = float(sum(row[3] for row in rows if math.isfinite(row[3])))
    pids = tuple(dict.fromkeys(str(row[6].policy_id) for row in rows))
    info = EpisodeInfo(source, eid, len(rows), 0, ret, end,
                       int(end_row[6].reason) if end_row else 0,
                       str(end_row[6].reason_text) if end_row else "", pids)
    if complete_only and end_row is None:
        dropped["incomplete_episode"] += max(0, len(rows) - 1)
        warnings.append(f"{where}: unfinished (file truncated): its {len(rows)} task state(s) are not used")
        return _build([], source, eid, dropped, warnings, info)

    def ok_current(row):
        return bool(np.all(np.isfinite(row[1])) and np.all(np.isfinite(row[2])) and math.isfinite(row[3]))

    def ok_successor(row):
        if row[4]:  # terminal: its state and (cost) reward are used, its action is not
            return bool(np.all(np.isfinite(row[1])) and math.isfinite(row[3]))
        return bool(np.all(np.isfinite(row[1])) and np.all(np.isfinite(row[2])))

    out = []
    nan_rows = sum(1 for row in rows if not (ok_successor(row) if row[4] else ok_current(row)))
    if nan_rows:
        warnings.append(f"{where}: {nan_rows} task state(s) with NaN/inf values")
    for i in range(len(rows) - 1):
        cur, nxt = rows[i], rows[i + 1]
        if cur[4] or cur[5]:
            break
        if nxt[0] != cur[0] + 1:
            dropped["gap"] += 1
            warnings.append(f"{where}: step numbering jumps from {cur[0]} to {nxt[0]}")
            continue
        if not ok_current(cur) or not ok_successor(nxt):
            dropped["nan"] += 1
            continue
        term = nxt[4]
        r = nxt[3] if term else cur[3]
        a2 = np.zeros(ACTION_DIM) if term else nxt[2]
        out.append((cur[1], cur[2], r, nxt[1], a2, term, str(cur[6].policy_id), eid, cur[0]))
    info.transitions = len(out)
    return _build(out, source, eid, dropped, warnings, info)


def _build(rows, source, eid, dropped, warnings, info):
    t = Transitions.empty()
    if rows:
        cols = list(zip(*rows))
        t = Transitions(np.array(cols[0], dtype=np.float64).reshape(-1, STATE_DIM),
                        np.array(cols[1], dtype=np.float64).reshape(-1, ACTION_DIM),
                        np.array(cols[2], dtype=np.float64),
                        np.array(cols[3], dtype=np.float64).reshape(-1, STATE_DIM),
                        np.array(cols[4], dtype=np.float64).reshape(-1, ACTION_DIM),
                        np.array(cols[5], dtype=bool), np.array(cols[6], dtype=object),
                        np.array(cols[7], dtype=np.int64), np.array(cols[8], dtype=np.int64))
    t.dropped = collections.Counter({k: v for k, v in dropped.items() if v})
    t.warnings = list(warnings)
    if info is not None:
        t.episodes = [info]
    return t


_FIELDS = ("episode_id", "step", "state", "action", "reward", "terminal", "truncated", "reason", "reason_text",
           "policy_id")


def transitions_from_task_states(task_states, source="", complete_only=False):
    """Transitions of any number of episodes: TaskStates grouped by episode_id (episodes in the
    order of their first message). Messages lacking TaskState fields (a different definition
    under the same name) are dropped as ``malformed``."""
    task_states = list(task_states)
    groups = collections.OrderedDict()
    malformed = 0
    for m in task_states:
        if not all(hasattr(m, f) for f in _FIELDS):
            malformed += 1
            continue
        try:
            groups.setdefault(int(m.episode_id), []).append(m)
        except (TypeError, ValueError):
            malformed += 1
    out = Transitions.concat(episode_transitions(g, source, complete_only) for g in groups.values())
    if malformed:
        out.dropped["malformed"] += malformed
        missing = [f for f in _FIELDS if not hasattr(task_states[0], f)]
        out.warnings.append(f"{source or 'task states'}: {malformed} task state(s) without the TaskState fields "
                            f"({', '.join(missing) or 'bad values'}) dropped")
    return out


def match_topic(topics, name):
    """The topic of ``topics`` meant by ``name``: exact for an absolute name; for a relative name
    '/name' or else any '<namespace>/name' (the first, sorted)."""
    if name in topics:
        return name
    if not name.startswith("/"):
        if "/" + name in topics:
            return "/" + name
        cands = sorted(t for t in topics if t.endswith("/" + name))
        if cands:
            return cands[0]
    return None


