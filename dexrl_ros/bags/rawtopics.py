"""Rebuilding task states from the raw topics of a bag that has no task_state topic (e.g. one
recorded with ``ros2 bag record`` on a real hand): tactile (BioTacArray), fingertips
(FingertipState) and command (FingertipCommand), plus the safety status when it is there.

The samples are computed by the policy executor's own logic, :class:`dexrl_ros.execution.
EpisodeRunner` (which uses the task functions of :mod:`dexrl_ros.sim.task`), driven with the
recorded commands instead of a policy. The rebuilt task states are therefore the ones the
executor would have published: r_k is eq 4.2 on the state s_{k+1} that a_k led to (with a_k's
cost); a frame that ends the episode (over-pressure, workspace exit, contact lost, safety stop)
gives a terminal sample with r_k minus the terminal cost.

Alignment: a command carries the sensor frame counter ``seq`` it was computed from, its
``episode_id`` and ``step``; tactile and fingertip frames of one instant share ``seq``. When the
frame counters are all zero, frames are matched by header stamp (nearest within half a control
period) and taken in stamp order. Per episode (commands grouped by episode_id, in step order)
the runner sees the frames of the commands and then the frame after the last command. If that
frame does not end the episode, the episode was truncated there, and the action the policy
would have taken (a', which the executor records but does not command) is not on the raw topics:
the last transition is then dropped (``no_next_action``) rather than bootstrapped with an
invented action. The context dx_d is not on the raw topics either: it is a parameter
(default ``task.dx_desired`` of the sim configuration).
"""

from __future__ import annotations

import bisect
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


class _RecordedActions:
    """A 'policy' that returns the recorded command of the current frame."""

    policy_id = ""

    def __init__(self):
        self.action = np.full(2, np.nan)

    def sample(self, states, rng):
        return self.action[None, :]

    def mean(self, states):
        return self.action[None, :]


def transitions_from_raw_topics(bag, report, tactile_topic="tactile", fingertips_topic="fingertips",
                                command_topic="command", safety_topic="safety/status", dx_desired=None,
                                sim_config=None):
    """Transitions of the episodes in ``bag`` (an open :class:`~dexrl_ros.bags.reader.Bag`)
    rebuilt from raw topics. Raises BagError naming what is missing."""
    from dexrl_ros.execution import EpisodeRunner, Observation
    from dexrl_ros.sim.config import load_config

    cfg = load_config(sim_config)
    names = {"tactile": tactile_topic, "fingertips": fingertips_topic, "command": command_topic}
    topics = {k: match_topic(bag.topics, v) for k, v in names.items()}
    missing = [names[k] for k, v in topics.items() if v is None or bag.topics[v].count == 0]
    if missing:
        raise BagError(f"no task_state topic, and the raw-topic rebuild needs {', '.join(missing)} "
                       f"(have: {', '.join(sorted(bag.topics)) or 'nothing'}); skipped")
    safety = match_topic(bag.topics, safety_topic)
    tact, tips, cmds, stops = {}, {}, [], []
    by_topic = {v: k for k, v in topics.items()}
    if safety:
        by_topic[safety] = "safety"
    bad = collections.Counter()
    for rec in bag.records(list(by_topic)):
        kind, m = by_topic[rec.topic], rec.msg
        try:
            if kind == "tactile":
                pdc = _ordered(m.finger_names, [f.pdc for f in m.fingers], "tactile")
                tact.setdefault(int(m.seq), []).append((_stamp(m), rec.t_ns, np.asarray(pdc, float)))
            elif kind == "fingertips":
                pos = _ordered(m.finger_names, [(p.x, p.y, p.z) for p in m.positions], "fingertips")
                tips.setdefault(int(m.seq), []).append((_stamp(m), float(m.dx), np.asarray(pos, float)))
            elif kind == "command":
                cmds.append(m)
            else:
                stops.append((rec.t_ns, bool(m.stopped), str(m.reason_text)))
        except (ValueError, IndexError, AttributeError) as exc:
            bad["malformed_frame"] += 1
            report.warn(bag.path, f"{rec.topic}: malformed message skipped ({exc})")
    frames = _Frames(tact, tips, cmds, cfg, report, bag.path)
    stop_times = [t for t, _, _ in stops]
    episodes = collections.OrderedDict()
    for c in cmds:
        episodes.setdefault(int(c.episode_id), []).append(c)
    parts = []
    for eid, cs in episodes.items():
        cs.sort(key=lambda c: int(c.step))
        runner = EpisodeRunner(cfg, episode_steps=len(cs), explore=False, dx_desired=dx_desired)
        policy = _RecordedActions()
        runner.set_policy(policy)
        runner.start_episode(eid)
        samples = []
        keys = [frames.key_of(c) for c in cs]
        last = keys[-1]
        keys.append(frames.next_key(last) if last is not None else None)
        for k, (key, c) in enumerate(zip(keys, cs + [None])):
            frame = frames.get(key)
            if frame is None:
                bad["missing_frame"] += 1
                samples.extend(runner.abort("frame missing"))
                break
            t_bag, pdc, dx, pos = frame
            stopped, stop_text = False, ""
            j = bisect.bisect_right(stop_times, t_bag) - 1
            if j >= 0:
                _, stopped, stop_text = stops[j]
            if c is None:
                policy.action = np.full(2, np.nan)  # a' of a truncation state: not recorded
            elif int(c.mode) == MODE_RELATIVE:
                policy.action = np.asarray(c.delta, float)
            else:
                policy.action = np.full(2, np.nan)  # absolute targets are not task actions
                bad["absolute_command"] += 1
            out = runner.on_frame(Observation(seq=key, pdc=pdc, tips=pos, dx=dx, safety_stopped=stopped,
                                              safety_text=stop_text))
            samples.extend(out.samples)
            if out.episode_over:
                break
        if samples and samples[-1].truncated and not np.all(np.isfinite(samples[-1].action)):
            # the truncation state without its a': the transition into it cannot be formed
            bad["no_next_action"] += 1
            samples = samples[:-1]
            if samples:
                _mark_end(samples[-1])
        parts.append(episode_transitions([_as_msg(s) for s in samples], f"{bag.path} (rebuilt from raw topics)"))
    counts = {k: v for k, v in bad.items() if v}
    report.dropped.update({k: v for k, v in counts.items() if k != "absolute_command"})
    if counts.get("missing_frame"):
        report.warn(bag.path, f"{counts['missing_frame']} episode(s) cut short: a command without its "
                              "tactile+fingertip frame")
    if counts.get("absolute_command"):
        report.warn(bag.path, f"{counts['absolute_command']} absolute-mode command(s): not task actions, "
                              "their transitions are dropped")
    if not parts:
        raise BagError("no task_state topic and no commands to rebuild episodes from; skipped")
    return Transitions.concat(parts)


def _mark_end(sample):
    """The sample before a truncation state whose a' is unknown: it ends the usable episode."""
    sample.truncated = True
    sample.reason_text = (sample.reason_text or "") + " (raw rebuild: last transition dropped, a' unknown)"
    return sample


def _as_msg(s):
    return SimpleNamespace(episode_id=s.episode_id, step=s.step, state=s.state, action=s.action, reward=s.reward,
                           terminal=s.terminal, truncated=s.truncated, reason=s.reason, reason_text=s.reason_text,
                           policy_id=s.policy_id, dx_desired=s.dx_desired, header=None)


class _Frames:
    """Tactile + fingertip frames by key: the frame counter seq, or (counters all zero) the
    position in header-stamp order."""

    def __init__(self, tact, tips, cmds, cfg, report, path):
        self.by_stamp = (set(tact) == {0} or set(tips) == {0}) and len(cmds) > 1
        if not self.by_stamp:
            self.map = {}
            for seq, lst in tact.items():
                if seq in tips:
                    st, t_bag, pdc = lst[0]
                    _, dx, pos = tips[seq][0]
                    self.map[seq] = (t_bag, pdc, dx, pos)
            return
        report.warn(path, "frame counters (seq) are all zero: aligning frames by header stamps")
        tol = int(0.5 * float(cfg["control_dt"]) * 1e9)
        t_items = sorted(v for lst in tact.values() for v in lst)
        f_items = sorted(v for lst in tips.values() for v in lst)
        f_stamps = [v[0] for v in f_items]
        self.stamps, self.vals = [], []
        for st, t_bag, pdc in t_items:
            j = _nearest(f_stamps, st, tol)
            if j is not None:
                _, dx, pos = f_items[j]
                self.stamps.append(st)
                self.vals.append((t_bag, pdc, dx, pos))
        self.tol = tol

    def key_of(self, cmd):
        if not self.by_stamp:
            return int(cmd.seq)
        return _nearest(self.stamps, _stamp(cmd), self.tol)

    def next_key(self, key):
        return key + 1

    def get(self, key):
        if key is None:
            return None
        if not self.by_stamp:
            return self.map.get(key)
        return self.vals[key] if 0 <= key < len(self.vals) else None


def _nearest(sorted_keys, key, tol):
    i = bisect.bisect_left(sorted_keys, key)
    best = None
    for j in (i - 1, i):
        if 0 <= j < len(sorted_keys) and abs(sorted_keys[j] - key) <= tol:
            if best is None or abs(sorted_keys[j] - key) < abs(sorted_keys[best] - key):
                best = j
    return best
