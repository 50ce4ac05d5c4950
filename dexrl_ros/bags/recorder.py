"""Episode segmentation for the sample collector (plain Python, no rclpy).

:class:`EpisodeRecorder` receives every recorded message as raw CDR bytes and writes one bag per
episode (see :mod:`dexrl_ros.bags.writer`). Episode boundaries come from the task-state topic:

- the first TaskState with a new ``episode_id`` opens episode ``episode_id`` (its bag
  ``episode_<id>``); messages of other topics received while no episode was open (the sensor
  frame of step 0 arrives before the task state computed from it) are kept in a bounded pre-roll
  buffer and written into that bag first; the latest message of each latched topic (policy,
  safety status) is written at the start of every episode, so each bag is self-contained;
- a TaskState with ``terminal`` or ``truncated`` set ends the episode: the bag is closed and moved
  to its final path, and a summary is returned;
- a TaskState of another episode while one is open ends the open one as REASON_ABORTED;
- messages of other topics go to the episode that is open when they arrive;
- task states of an episode whose finished bag was already in ``run_dir`` when the recorder
  started are dropped (counted as ``already_on_disk``): a restarted collector first receives the
  executor's task-state history (TRANSIENT_LOCAL), which repeats the episodes the crashed
  collector had finished. Episodes it had not finished (the open one, those run while no collector
  was up) are recorded from that history.

With ``key_prefix`` (``<hand>/<run>``, see :mod:`dexrl_ros.fleet`) every bag carries its fleet key
``<key_prefix>/<bag folder>`` in its metadata (custom_data ``dexrl.fleet_key``), and the summary
names it: the learner's episode key, which offline learning finds again in the bag.
"""

from __future__ import annotations

import collections
import math
import time
from dataclasses import dataclass, field
from pathlib import Path

from .types import TASK_STATE, typestore
from .writer import BagWriter, episode_name

REASON_NONE = 0
REASON_TIMEOUT = 4
REASON_ABORTED = 6
REASON_TEXT = {
    0: "none",
    1: "over_pressure",
    2: "workspace_exit",
    3: "contact_lost",
    4: "timeout",
    5: "safety_stop",
    6: "aborted",
}


@dataclass
class EpisodeSummary:
    episode_id: int
    steps: int
    episode_return: float
    reason: int
    reason_text: str
    policy_id: str
    bag_path: str
    message_counts: dict = field(default_factory=dict)
    key: str = ""  # fleet key (with key_prefix), else ""
    #: the episode's decoded task states in the order a reader of the bag gets them (log time,
    #: then write order), or None when the bag holds some this recorder could not decode (then
    #: only reading the bag back gives what offline learning sees)
    task_states: list | None = None


def decode_task_state(data):
    """Default TaskState decoder (rosbags CDR; ~25 us)."""
    return typestore().deserialize_cdr(bytes(data), TASK_STATE)


class _Episode:
    def __init__(self, episode_id, writer):
        self.id = episode_id
        self.writer = writer
        self.steps = 0
        self.ret = 0.0
        self.policy_id = ""
        self.nonfinite_rewards = 0
        self.last_step = -1
        self.key = ""
        self.task_states = []  # (log time, write index, decoded TaskState)
        self.undecodable = 0


class EpisodeRecorder:
    """Segment a message stream into episode bags under ``run_dir``.

    topics: {topic: msgtype} of everything recorded (must include ``task_state_topic``);
    latched_topics: topics whose latest message is repeated at the start of each episode;
    qos: {topic: the QoS profile it is received with}, recorded as the topic's offered_qos_profiles
    (:class:`~dexrl_ros.bags.writer.BagWriter`).
    ``on_message`` returns the list of :class:`EpisodeSummary` of the episodes it finished.
    """

    def __init__(self, run_dir, topics, task_state_topic, latched_topics=(), compress=True,
                 preroll_max=5000, decode=decode_task_state, clock=time.time_ns, custom_data=None,
                 qos=None, key_prefix=""):
        self.run_dir = Path(run_dir)
        self.run_dir.mkdir(parents=True, exist_ok=True)
        self.topics = dict(topics)
        if task_state_topic not in self.topics:
            raise ValueError(f"task_state_topic {task_state_topic!r} is not among the recorded topics")
        self.task_state_topic = task_state_topic
        self.latched_topics = set(latched_topics)
        self.compress = compress
        self.decode = decode
        self.clock = clock
        self.custom_data = dict(custom_data or {})
        self.qos = qos
        self.key_prefix = str(key_prefix)
        self.preroll = collections.deque(maxlen=int(preroll_max))
        self.latched = {}
        self.episode = None
        self.finished_ids = set()
        self.on_disk_at_start = self.finished_on_disk()
        self.stats = collections.Counter()
        self.write_ns = 0  # time spent in writer.write, for the µs/message figure
        self.episode_io_ns = 0  # time spent opening and finishing episode bags

    def finished_on_disk(self) -> dict:
        """{episode id: bag folder} of the finished bags in run_dir (``episode_<id>`` and
        ``episode_<id>_r<k>``; of several bags of one id, the last by name)."""
        found = {}
        for d in sorted(self.run_dir.glob("episode_*")):
            if d.is_dir():
                try:
                    found[int(d.name.split("_")[1])] = d
                except (IndexError, ValueError):
                    continue
        return found

    # -- input ---------------------------------------------------------------------------------
    def on_message(self, topic, data, t_ns=None):
        t = self.clock() if t_ns is None else int(t_ns)
        self.stats["received"] += 1
        if topic == self.task_state_topic:
            return self._on_task_state(data, t)
        if topic in self.latched_topics:
            self.latched[topic] = (t, data)
        if self.episode is not None:
            self._write(topic, t, data)
        elif topic not in self.latched_topics:
            if len(self.preroll) == self.preroll.maxlen:
                self.stats["preroll_dropped"] += 1
            self.preroll.append((topic, t, data))
        return []

    def _on_task_state(self, data, t):
        done = []
        try:
            ts = self.decode(data)
        except Exception:  # undecodable: keep it in the open episode, if any
            self.stats["undecodable_task_state"] += 1
            if self.episode is not None:
                self._write(self.task_state_topic, t, data)
                self.episode.undecodable += 1
            return done
        eid = int(ts.episode_id)
        step = int(ts.step)
        if eid in self.on_disk_at_start:
            self.stats["already_on_disk"] += 1  # history repeating an episode recorded before this start
            return done
        if self.episode is not None and eid != self.episode.id:
            done.append(self._finish(REASON_ABORTED, "aborted: next episode started without an end"))
        elif self.episode is not None and step == 0 and self.episode.last_step >= 0:
            # the same id starts again (a restarted executor reusing ids): never merge two episodes
            done.append(self._finish(REASON_ABORTED, "aborted: its episode id started again"))
        if self.episode is None:
            if eid in self.finished_ids and step != 0:
                self.stats["late_task_state"] += 1  # a task state of an episode already closed
                return done
            if eid in self.finished_ids:
                self.stats["reused_episode_id"] += 1  # a new episode under a used id: a bag of its own
            self._open(eid, t)
        ep = self.episode
        ep.last_step = max(ep.last_step, step)
        self._write(self.task_state_topic, t, data)
        ep.task_states.append((t, len(ep.task_states), ts))
        ep.steps += 1
        r = float(ts.reward)
        if math.isfinite(r):
            ep.ret += r
        else:
            ep.nonfinite_rewards += 1
        if not ep.policy_id and ts.policy_id:
            ep.policy_id = str(ts.policy_id)
        if ts.terminal or ts.truncated:
            text = str(ts.reason_text) or REASON_TEXT.get(int(ts.reason), str(int(ts.reason)))
            done.append(self._finish(int(ts.reason), text))
        return done

    # -- episodes ------------------------------------------------------------------------------
    def _open(self, eid, t):
        t0 = time.perf_counter_ns()
        name = episode_name(eid)
        k = 0
        while (self.run_dir / name).exists():
            k += 1  # an id used before (restarted executor): episode_<id>_r<k>, never overwrite or merge
            name = f"{episode_name(eid)}_r{k}"
        writer = BagWriter(self.run_dir / name, self.topics, compress=self.compress, qos=self.qos)
        writer.set_custom_data("dexrl.episode_id", eid)
        for k, v in self.custom_data.items():
            writer.set_custom_data(k, v)
        self.episode = _Episode(eid, writer)
        if self.key_prefix:
            self.episode.key = f"{self.key_prefix}/{name}"
            writer.set_custom_data("dexrl.fleet_key", self.episode.key)
        for topic, (_, data) in sorted(self.latched.items()):
            self._write(topic, t, data)  # the latched state in force at the start
        while self.preroll:
            topic, tp, data = self.preroll.popleft()
            self._write(topic, tp, data)
        self.episode_io_ns += time.perf_counter_ns() - t0

    def _write(self, topic, t, data):
        t0 = time.perf_counter_ns()
        self.episode.writer.write(topic, t, data)
        self.write_ns += time.perf_counter_ns() - t0
        self.stats["written"] += 1

    def _finish(self, reason, reason_text):
        t0 = time.perf_counter_ns()
        ep, self.episode = self.episode, None
        w = ep.writer
        w.set_custom_data("dexrl.steps", ep.steps)
        w.set_custom_data("dexrl.episode_return", repr(ep.ret))
        w.set_custom_data("dexrl.reason", reason)
        w.set_custom_data("dexrl.reason_text", reason_text)
        w.set_custom_data("dexrl.policy_id", ep.policy_id)
        path = w.close()
        self.finished_ids.add(ep.id)
        self.stats["episodes"] += 1
        self.episode_io_ns += time.perf_counter_ns() - t0
        states = None if ep.undecodable else [m for _, _, m in sorted(ep.task_states, key=lambda x: x[:2])]
        return EpisodeSummary(ep.id, ep.steps, ep.ret, reason, reason_text, ep.policy_id, str(path),
                              dict(w.counts), ep.key, states)

    def close(self, reason=REASON_ABORTED, reason_text="aborted: recorder shut down"):
        """Finish the open episode (if any); returns its summary or None."""
        if self.episode is None:
            return None
        return self._finish(reason, reason_text)

    def abandon(self):
        """Drop the open episode without finishing it (its .partial folder is removed)."""
        if self.episode is not None:
            self.episode.writer.abort()
            self.episode = None
