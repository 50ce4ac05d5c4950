"""Rebuilding task states from the raw topics of a bag that has no task_state topic (e.g. one
recorded with ``ros2 bag record`` on a real hand): tactile (BioTacArray), fingertips
(FingertipState) and command (FingertipCommand), recomputing state, reward and termination with
the task functions of :mod:`dexrl_ros.sim.task` (the ones the executor uses).

Alignment: a command carries the sensor frame counter ``seq`` it was computed from, its
``episode_id`` and ``step``; tactile and fingertip frames of one instant share ``seq``. When the
frame counters are missing (all zero), frames are matched by header stamp instead (nearest
within half a control period). Per episode (commands grouped by episode_id, in step order):

- step k: the frame of command k gives s_k; a_k = command k's delta (MODE_RELATIVE only);
  r_k = task.reward(s_k, a_k); if the frame already meets a termination condition, s_k is
  terminal (r_k = task.terminal_reward(task.reward(s_k, 0), code), action 0);
- the frame after the last command (seq + 1, or the next frame in time) is the final state: if
  it meets a termination condition it is the terminal state (the last transition gets the
  terminal cost); otherwise the episode was truncated there, and since no command follows it
  the action a' of that state is unknown: the last transition is dropped (``no_next_action``)
  rather than bootstrapped with a made-up action.

The context dx_d is not on the raw topics: it is a parameter (default: ``task.dx_desired`` of
the sim configuration). The result goes through the same :func:`episode_transitions` as recorded
task states.
"""

from __future__ import annotations

import collections
from types import SimpleNamespace

import numpy as np

from .reader import BagError
from .transitions import Transitions, episode_transitions, match_topic

FINGER_ORDER = ("index", "middle", "ring", "thumb")
MODE_RELATIVE = 0


def _stamp(m):
    return int(m.header.stamp.sec) * 1_000_000_000 + int(m.header.stamp.nanosec)


def _ordered(names, values, what):
    idx = {str(n): i for i, n in enumerate(names)}
    missing = [f for f in FINGER_ORDER if f not in idx]
    if missing:
        raise ValueError(f"{what}: no finger(s) {', '.join(missing)}")
    return [values[idx[f]] for f in FINGER_ORDER]


def transitions_from_raw_topics(bag, report, tactile_topic="tactile", fingertips_topic="fingertips",
                                command_topic="command", dx_desired=None, sim_config=None):
    """Transitions of the episodes in ``bag`` (an open :class:`~dexrl_ros.bags.reader.Bag`)
    rebuilt from raw topics. Raises BagError naming what is missing."""
    from dexrl_ros.sim import task
    from dexrl_ros.sim.config import load_config

    cfg = load_config(sim_config)
    dxd = float(cfg["task"]["dx_desired"] if dx_desired is None else dx_desired)
    names = {"tactile": tactile_topic, "fingertips": fingertips_topic, "command": command_topic}
    topics = {k: match_topic(bag.topics, v) for k, v in names.items()}
    missing = [names[k] for k, v in topics.items() if v is None or bag.topics[v].count == 0]
    if missing:
        raise BagError(f"no task_state topic, and the raw-topic rebuild needs {', '.join(missing)} "
                       f"(have: {', '.join(sorted(bag.topics)) or 'nothing'}); skipped")
    frames_t, frames_f, cmds = {}, {}, []
    by_topic = {v: k for k, v in topics.items()}
    bad = collections.Counter()
    for rec in bag.records(list(by_topic)):
        kind, m = by_topic[rec.topic], rec.msg
        try:
            if kind == "tactile":
                pdc = _ordered(m.finger_names, [f.pdc for f in m.fingers], "tactile")
                frames_t.setdefault(int(m.seq), []).append((_stamp(m), np.asarray(pdc, float)))
            elif kind == "fingertips":
                pos = _ordered(m.finger_names, [(p.x, p.y, p.z) for p in m.positions], "fingertips")
                frames_f.setdefault(int(m.seq), []).append((_stamp(m), float(m.dx), np.asarray(pos, float)))
            else:
                cmds.append(m)
        except (ValueError, IndexError, AttributeError) as exc:
            bad["malformed_frame"] += 1
            report.warn(bag.path, f"{rec.topic}: malformed message skipped ({exc})")
    report.dropped.update(bad)
    use_stamps = (set(frames_t) == {0} or set(frames_f) == {0}) and len(cmds) > 1
    if use_stamps:
        report.warn(bag.path, "frame counters (seq) are all zero: aligning frames by header stamps")
    tact = _Frames(frames_t, use_stamps, cfg)
    tips = _Frames(frames_f, use_stamps, cfg)
    episodes = collections.OrderedDict()
    for c in cmds:
        episodes.setdefault(int(c.episode_id), []).append(c)
    parts = []
    for eid, cs in episodes.items():
        cs.sort(key=lambda c: int(c.step))
        states = []
        for c in cs:
            key = _stamp(c) if use_stamps else int(c.seq)
            ts = _task_state(eid, int(c.step), tact.get(key), tips.get(key), c, dxd, cfg, task)
            if ts is not None:
                states.append(ts)
            else:
                bad["missing_frame"] += 1
        last = cs[-1]
        nxt_key = tact.next_key(_stamp(last) if use_stamps else int(last.seq))
        if nxt_key is not None and tips.get(nxt_key) is not None:
            ts = _task_state(eid, int(last.step) + 1, tact.get(nxt_key), tips.get(nxt_key), None, dxd, cfg, task)
            if ts is not None and ts.terminal:
                states.append(ts)
            elif ts is not None:
                # a truncation state: no command follows it, so a' (the action the policy takes
                # there) is unknown; the transition into it is not formed
                bad["no_next_action"] += 1
                if states:
                    states[-1].truncated = True
                    states[-1].reason, states[-1].reason_text = 4, "timeout (rebuilt: last transition dropped)"
        part = episode_transitions(states, f"{bag.path} (rebuilt from raw topics)")
        parts.append(part)
    if bad:
        report.dropped.update({k: v for k, v in bad.items() if k in ("missing_frame", "no_next_action")})
        if bad["missing_frame"]:
            report.warn(bag.path, f"{bad['missing_frame']} command(s) without their tactile+fingertip frame")
    if not parts:
        raise BagError("no task_state topic and no commands to rebuild episodes from; skipped")
    return Transitions.concat(parts)


class _Frames:
    def __init__(self, frames, use_stamps, cfg):
        if use_stamps:
            items = sorted((st, v) for lst in frames.values() for v in lst for st in [v[0]])
            self.keys = [k for k, _ in items]
            self.vals = [v for _, v in items]
            self.tol = int(0.5 * float(cfg["control_dt"]) * 1e9)
        else:
            self.map = {k: lst[0] for k, lst in frames.items()}
        self.use_stamps = use_stamps

    def _index(self, key):
        import bisect

        i = bisect.bisect_left(self.keys, key)
        best = None
        for j in (i - 1, i):
            if 0 <= j < len(self.keys) and abs(self.keys[j] - key) <= self.tol:
                if best is None or abs(self.keys[j] - key) < abs(self.keys[best] - key):
                    best = j
        return best

    def get(self, key):
        if not self.use_stamps:
            return self.map.get(key)
        j = self._index(key)
        return None if j is None else self.vals[j]

    def next_key(self, key):
        if not self.use_stamps:
            return key + 1 if key + 1 in self.map else None
        j = self._index(key)
        return self.keys[j + 1] if j is not None and j + 1 < len(self.keys) else None


def _task_state(eid, step, tactile, tips, cmd, dxd, cfg, task):
    if tactile is None or tips is None:
        return None
    _, pdc = tactile
    _, dx, pos = tips
    pressure = task.pressure_from_pdc(pdc, cfg)
    try:
        raw, s = task.task_state(dx, task.avg_pressure(pressure), dxd, cfg)
    except ValueError:
        raw, s = np.full(3, np.nan), np.full(3, np.nan)
    code = task.termination_from_signals(pressure, pos, dx, cfg)
    if code != task.NONE:
        a = np.zeros(2)
        r = task.terminal_reward(task.reward(s, a, cfg), code, cfg) if np.all(np.isfinite(s)) else np.nan
    else:
        if cmd is None:
            a = np.zeros(2)
        elif int(cmd.mode) == MODE_RELATIVE:
            a = np.asarray(cmd.delta, float)
        else:
            a = np.full(2, np.nan)  # absolute targets are not actions of the task
        r = task.reward(s, a, cfg) if np.all(np.isfinite(s)) and np.all(np.isfinite(a)) else np.nan
    return SimpleNamespace(
        episode_id=eid, step=step, state=s, action=a, reward=float(r), terminal=code != task.NONE,
        truncated=False, reason=int(code), reason_text=task.REASONS.get(code, "") if code else "",
        policy_id="", header=SimpleNamespace(stamp=SimpleNamespace(sec=tactile[0] // 1_000_000_000,
                                                                   nanosec=tactile[0] % 1_000_000_000)))
