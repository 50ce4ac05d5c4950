"""Transitions (s, a, r, s', a', terminal) from bags -- the one function the live learner and
offline ``dexrl learn`` both use, so that they see identical data: :func:`transitions_from_bag`,
with the learner's fast path for finished collector bags (:func:`_fast_episode_bag`).

The data model and the per-episode contract are in :mod:`dexrl_ros.bags.episodes` (re-exported
here); bags without task states are rebuilt by :mod:`dexrl_ros.bags.rawtopics`. Imports point one
way: episodes -> rawtopics -> transitions.

A bag that cannot be read, or whose rebuild fails in any way, is reported by file and reason and
skipped: it never discards the other bags of a folder.
"""

from __future__ import annotations

from .episodes import (ACTION_DIM, STATE_DIM, EpisodeInfo, Transitions, episode_transitions,  # noqa: F401
                       match_topic, transitions_from_task_states)
from .rawtopics import transitions_from_raw_topics
from .reader import BagError, Report, open_bags


def _fast_episode_bag(path, task_state_topic):
    """The live learner's hot path: a finished collector episode bag (one folder, one complete
    .mcap with its summary) read with the mcap library directly. rosbags' reader would parse
    metadata.yaml and every topic's QoS YAML first (~60 ms a bag, 2/3 of the learner's CPU per
    episode). Returns None -- take the general path -- for anything else or on any problem;
    the messages and their order are the same as the general path's."""
    from pathlib import Path

    from mcap.reader import make_reader

    from .types import TASK_STATE, typestore

    if isinstance(path, (list, tuple)):
        return None
    folder = Path(path)
    if not folder.is_dir() or not (folder / "metadata.yaml").is_file():
        return None
    files = list(folder.glob("*.mcap"))
    if len(files) != 1:
        return None
    try:
        with open(files[0], "rb") as f:
            reader = make_reader(f)
            summary = reader.get_summary()
            if summary is None or summary.statistics is None:
                return None
            channels = {c.topic: c for c in summary.channels.values()}
            topic = match_topic(channels, task_state_topic)
            if topic is None or channels[topic].message_encoding != "cdr":
                return None
            count = summary.statistics.channel_message_counts.get(channels[topic].id, 0)
            if count == 0:
                return None
            store = typestore()
            ts = [store.deserialize_cdr(bytes(m.data), TASK_STATE)
                  for _, _, m in reader.iter_messages(topics=[topic], log_time_order=True)]
    except Exception:
        return None
    if len(ts) != count:
        return None
    return transitions_from_task_states(ts, str(folder), complete_only=False)


def transitions_from_bag(path, task_state_topic="task_state", report: Report | None = None, raw_topics=None):
    """Transitions of every episode under ``path`` (an episode bag folder as announced in
    EpisodeSummary.bag_path, a run folder, a .mcap or .db3 file, or a list of those), in bag order.

    Uses the task-state topic; a bag without it is rebuilt from the raw topics (tactile,
    fingertips, command; see :mod:`dexrl_ros.bags.rawtopics`) when that is possible, otherwise
    reported and skipped. Never raises for bad data; raises BagError only when ``path`` holds no
    readable bag at all. Warnings and dropped counts are in the result (and in ``report``).
    """
    fast = _fast_episode_bag(path, task_state_topic)
    if fast is not None:
        return fast
    local = Report()
    parts = []
    bags = open_bags(path, local)
    for bag in bags:
        with bag:
            try:
                parts.append(_one_bag(bag, local, task_state_topic, raw_topics))
            except Exception as exc:  # whatever is wrong with one bag, the others are still used
                local.warn(bag.path, f"skipped: {type(exc).__name__}: {exc}")
                local.drop("bad_bag")
    out = Transitions.concat(parts)
    out.warnings = list(dict.fromkeys(local.warnings + out.warnings))
    out.dropped.update(local.dropped)
    if report is not None:
        for w in out.warnings:
            if w not in report.warnings:
                report.warnings.append(w)
        report.dropped.update(out.dropped)
    return out


def _one_bag(bag, report, task_state_topic, raw_topics):
    topic = match_topic(bag.topics, task_state_topic)
    if topic is None or bag.topics[topic].count == 0:
        return _from_raw(bag, report, raw_topics)
    ts = [r.msg for r in bag.records([topic])]
    return transitions_from_task_states(ts, str(bag.path), complete_only=bag.salvaged)


def _from_raw(bag, report, raw_topics):
    try:
        return transitions_from_raw_topics(bag, report, **(raw_topics or {}))
    except BagError as exc:
        report.warn(bag.path, str(exc))
        return Transitions.empty()
