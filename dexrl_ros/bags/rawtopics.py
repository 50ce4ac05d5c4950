"""Rebuilding task states from the raw topics of a bag that has no task_state topic (e.g. one
recorded with ``ros2 bag record`` on a real hand): tactile (BioTacArray), fingertips
(FingertipState) and command (FingertipCommand), plus the safety status when it is there.

The samples are computed by the policy executor's own logic, :meth:`dexrl_ros.execution.
EpisodeRunner.on_messages` (the one frame converter :mod:`dexrl_ros.frames`, then the task
functions of :mod:`dexrl_ros.sim.task`), driven with the recorded commands instead of a policy. A
frame the converter rejects (an unknown or missing finger, pdc above 4095, NaN positions, ...)
ends its episode there exactly as it ends it in the executor (REASON_BAD_FRAME). The rebuilt task
states are therefore the ones the executor would have published: r_k is eq 4.2 on the state
s_{k+1} that a_k led to (with a_k's cost); a frame that ends the episode (over-pressure,
workspace exit, contact lost, safety stop) gives a terminal sample with r_k minus the terminal
cost.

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

Two steps: :func:`decode` reads the bag's raw messages, :func:`replay` drives the runner over
them. In a truncated bag (salvaged by the reader) the last episode is cut: it is not used unless
it ended in a terminal frame (``incomplete_episode``).
"""

from __future__ import annotations

import bisect
import collections
from dataclasses import dataclass, field
from types import SimpleNamespace

import numpy as np

from .episodes import Transitions, episode_transitions, match_topic
from .reader import BagError

MODE_RELATIVE = 0


def _stamp(m):
    return int(m.header.stamp.sec) * 1_000_000_000 + int(m.header.stamp.nanosec)


class _RecordedActions:
    """A 'policy' that returns the recorded command of the current frame."""

    policy_id = ""

    def __init__(self):
        self.action = np.full(2, np.nan)

    def sample(self, states, rng):
        return self.action[None, :]

    def mean(self, states):
        return self.action[None, :]


@dataclass
class RawTopics:
    """The raw messages of one bag: frame parts by seq (stamp, bag time, message), the commands,
    the safety stops (bag time, stopped, text)."""

    path: str
    salvaged: bool = False
    tactile: dict = field(default_factory=dict)
    tips: dict = field(default_factory=dict)
    commands: list = field(default_factory=list)
    stops: list = field(default_factory=list)
    malformed: int = 0


def decode(bag, report, tactile_topic="tactile", fingertips_topic="fingertips", command_topic="command",
           safety_topic="safety/status") -> RawTopics:
    """The raw topics of ``bag`` (an open :class:`~dexrl_ros.bags.reader.Bag`); BagError naming
    what is missing. Frames are kept as decoded: the converter judges them in :func:`replay`."""
    names = {"tactile": tactile_topic, "fingertips": fingertips_topic, "command": command_topic}
    topics = {k: match_topic(bag.topics, v) for k, v in names.items()}
    missing = [names[k] for k, v in topics.items() if v is None or bag.topics[v].count == 0]
    if missing:
        raise BagError(f"no task_state topic, and the raw-topic rebuild needs {', '.join(missing)} "
                       f"(have: {', '.join(sorted(bag.topics)) or 'nothing'}); skipped")
    raw = RawTopics(str(bag.path), bool(getattr(bag, "salvaged", False)))
    by_topic = {v: k for k, v in topics.items()}
    safety = match_topic(bag.topics, safety_topic)
    if safety:
        by_topic[safety] = "safety"
    for rec in bag.records(list(by_topic)):
        kind, m = by_topic[rec.topic], rec.msg
        try:
            if kind == "tactile":
                raw.tactile.setdefault(int(m.seq), []).append((_stamp(m), rec.t_ns, m))
            elif kind == "fingertips":
                raw.tips.setdefault(int(m.seq), []).append((_stamp(m), rec.t_ns, m))
            elif kind == "command":
                raw.commands.append(m)
            else:
                raw.stops.append((rec.t_ns, bool(m.stopped), str(m.reason_text)))
        except (ValueError, TypeError, AttributeError) as exc:
            raw.malformed += 1
            report.warn(bag.path, f"{rec.topic}: malformed message skipped ({exc})")
    return raw


def replay(raw: RawTopics, cfg, report, dx_desired=None) -> Transitions:
    """Transitions of the episodes in ``raw``: per episode (commands grouped by episode_id, in
    step order) the executor's runner sees the frames of the commands, then the frame after the
    last command (:func:`_replay_episode`)."""
    frames = _Frames(raw.tactile, raw.tips, raw.commands, cfg, report, raw.path)
    episodes = collections.OrderedDict()
    for c in raw.commands:
        episodes.setdefault(int(c.episode_id), []).append(c)
    bad = collections.Counter(malformed_frame=raw.malformed)
    parts = []
    stop_times = [t for t, _, _ in raw.stops]  # bag times of the safety statuses, for bisect
    for n, (eid, cs) in enumerate(episodes.items()):
        cs.sort(key=lambda c: int(c.step))
        samples = _replay_episode(eid, cs, frames, raw, stop_times, cfg, dx_desired, bad, report)
        last = n == len(episodes) - 1
        if raw.salvaged and last and not (samples and samples[-1].terminal):
            bad["incomplete_episode"] += max(0, len(samples) - 1)
            report.warn(raw.path, f"episode {eid}: cut by the truncated file: its {len(samples)} rebuilt task "
                                  "state(s) are not used")
            continue
        parts.append(episode_transitions([_as_msg(s) for s in samples], f"{raw.path} (rebuilt from raw topics)"))
    counts = {k: v for k, v in bad.items() if v}
    report.dropped.update({k: v for k, v in counts.items() if k != "absolute_command"})
    if counts.get("missing_frame"):
        report.warn(raw.path, f"{counts['missing_frame']} episode(s) cut short: a command without its "
                              "tactile+fingertip frame")
    if counts.get("absolute_command"):
        report.warn(raw.path, f"{counts['absolute_command']} absolute-mode command(s): not task actions, "
                              "their transitions are dropped")
    if not episodes:
        raise BagError("no task_state topic and no commands to rebuild episodes from; skipped")
    return Transitions.concat(parts)


def _replay_episode(eid, cs, frames, raw, stop_times, cfg, dx_desired, bad, report):
    """The rebuilt task states of episode ``eid`` (its commands ``cs``, in step order): the
    executor's EpisodeRunner driven with the recorded commands over the recorded frames and
    safety stops (``stop_times``: their bag times). Counts what it drops in ``bad``."""
    from dexrl_ros.execution import EpisodeRunner

    runner = EpisodeRunner(cfg, episode_steps=len(cs), explore=False, dx_desired=dx_desired)
    policy = _RecordedActions()
    runner.set_policy(policy)
    runner.start_episode(eid)
    samples = []
    keys = [frames.key_of(c) for c in cs]
    keys.append(frames.next_key(keys[-1]) if keys[-1] is not None else None)
    for key, c in zip(keys, cs + [None]):
        frame = frames.get(key)
        if frame is None:
            bad["missing_frame"] += 1
            samples.extend(runner.abort("frame missing"))
            break
        t_bag, tac, tips = frame
        stopped, stop_text = False, ""
        j = bisect.bisect_right(stop_times, t_bag) - 1
        if j >= 0:
            _, stopped, stop_text = raw.stops[j]
        if c is None:
            policy.action = np.full(2, np.nan)  # a' of a truncation state: not recorded
        elif int(c.mode) == MODE_RELATIVE:
            policy.action = np.asarray(c.delta, float)
        else:
            policy.action = np.full(2, np.nan)  # absolute targets are not task actions
            bad["absolute_command"] += 1
        out = runner.on_messages(tac, tips, stopped, stop_text)
        if out.error:
            bad["bad_frame"] += 1
            report.warn(raw.path, f"episode {eid}: {out.error}: the episode ends there (as in the executor)")
        samples.extend(out.samples)
        if out.episode_over:
            break
    if samples and samples[-1].truncated and not np.all(np.isfinite(samples[-1].action)):
        # the truncation state without its a': the transition into it cannot be formed
        bad["no_next_action"] += 1
        samples = samples[:-1]
        if samples:
            _mark_end(samples[-1])
    return samples


def transitions_from_raw_topics(bag, report, tactile_topic="tactile", fingertips_topic="fingertips",
                                command_topic="command", safety_topic="safety/status", dx_desired=None,
                                sim_config=None):
    """Transitions of the episodes in ``bag`` (an open :class:`~dexrl_ros.bags.reader.Bag`)
    rebuilt from raw topics (:func:`decode`, then :func:`replay`). Raises BagError naming what
    is missing."""
    from dexrl_ros.sim.config import load_config

    raw = decode(bag, report, tactile_topic, fingertips_topic, command_topic, safety_topic)
    return replay(raw, load_config(sim_config), report, dx_desired)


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
    """Tactile + fingertip messages by key: the frame counter seq, or (counters all zero) the
    position in header-stamp order. A frame is (bag time, tactile message, fingertips message)."""

    def __init__(self, tact, tips, cmds, cfg, report, path):
        self.by_stamp = (set(tact) == {0} or set(tips) == {0}) and len(cmds) > 1
        if not self.by_stamp:
            self.map = {}
            for seq, lst in tact.items():
                if seq in tips:
                    _, t_bag, tac = lst[0]
                    self.map[seq] = (t_bag, tac, tips[seq][0][2])
            return
        report.warn(path, "frame counters (seq) are all zero: aligning frames by header stamps")
        tol = int(0.5 * float(cfg["control_dt"]) * 1e9)
        t_items = sorted((v for lst in tact.values() for v in lst), key=lambda v: (v[0], v[1]))
        f_items = sorted((v for lst in tips.values() for v in lst), key=lambda v: (v[0], v[1]))
        f_stamps = [v[0] for v in f_items]
        self.stamps, self.vals = [], []
        for st, t_bag, tac in t_items:
            j = _nearest(f_stamps, st, tol)
            if j is not None:
                self.stamps.append(st)
                self.vals.append((t_bag, tac, f_items[j][2]))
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
