"""The fault campaign's evidence as named records, and the two containers its promises get:
:class:`Evidence` (shared by all promises) and :class:`Kill` (one kill). ROS-free: the standard
library only.

The observer (:mod:`dexrl_ros.faults.observer`) turns messages into these, the command-log reader
(:mod:`dexrl_ros.faults.procs`) turns the driver's JSON lines into :class:`Decision`, the bag audit
(:mod:`dexrl_ros.faults.bagcheck`) turns episode folders into :class:`BagResult`, and the promises
(:mod:`dexrl_ros.faults.promises`) read them by field name. Unit tests build them by hand.
"""

from __future__ import annotations

import math
import time
from dataclasses import dataclass, field
from pathlib import Path
from typing import NamedTuple

#: the graph's nodes, in the order of the campaign's table
NODES = ("hand_driver", "safety_monitor", "policy_executor", "sample_collector", "learner")

#: the safety monitor's over-pressure threshold (pdc counts): above it no command may be applied
PDC_EMERGENCY = 2280.0


class PolicySeen(NamedTuple):
    """A ``PolicyParams`` message the observer received."""

    t: float  # time.monotonic() of its arrival
    policy_id: str
    iteration: int


class StateSeen(NamedTuple):
    """A ``TaskState`` message (one task sample of the executor)."""

    t: float
    episode_id: int
    step: int
    policy_id: str
    done: bool  # terminal or truncated


class EpisodeSeen(NamedTuple):
    """An ``EpisodeSummary`` the collector announced (steps 0: the re-announcement of a bag)."""

    t: float
    episode_id: int
    steps: int
    bag_path: str


class ProgressSeen(NamedTuple):
    """A ``LearnerProgress`` message (one finished learner iteration)."""

    t: float
    iteration: int
    samples: int


class Decision(NamedTuple):
    """One line of the driver's command log: the decision of one control period."""

    end: int  # byte offset just past its line in the log file
    seq: int  # the sensor frame the decision was taken on
    max_pdc: float  # that frame's max pdc as published
    applied: bool
    wall: float  # time.time() of the decision
    raw: dict  # the whole JSON object (named in failure messages)

    @classmethod
    def from_json(cls, end: int, obj) -> "Decision":
        """Raises TypeError/ValueError for a line that is not a decision object."""
        if not isinstance(obj, dict):
            raise TypeError(f"not a JSON object: {obj!r}")
        return cls(end, int(obj.get("seq", -1)), float(obj.get("max_pdc", 0.0)), bool(obj.get("applied")),
                   float(obj.get("wall", -1.0)), obj)


class TactileFrame(NamedTuple):
    """An over-pressure ``/tactile`` frame recorded in a bag."""

    seq: int
    pdc: int  # its max pdc over the fingers


class BagResult(NamedTuple):
    """What the bag audit found in one finished episode folder."""

    episode_id: int  # from its metadata (-1: unknown)
    first_step: int | None  # its first task state's step (None: not read in full)
    steps: int  # task states, from its metadata
    overpressure: tuple  # TactileFrame of every over-pressure frame (bags read in full only)
    problems: tuple  # str; empty: readable and complete


class Row(NamedTuple):
    """One line of the campaign's promise table."""

    name: str
    broken: int
    note: str


@dataclass
class Evidence:
    """What the promises judge and probe, shared by all of them."""

    obs: object  # the Observer (or a stand-in): policies, states, episodes, progress; spin(s), wait(pred, timeout)
    cmdlog: object  # procs.CommandLog: entries, read(), size(), since(offset)
    bags: object  # bagcheck.BagAudit: run_dir, results, read_in_full, read_near(t_wall)
    checkpoint: Path | None = None  # the learner's checkpoint file
    monitor_timeout: float = 0.5  # the driver's heartbeat timeout (s)
    recover_timeout: float = 30.0  # s a restarted graph has to flow (and record) again
    clock: object = time.monotonic  # the observer's time base
    injections: int = 0  # over-pressure pulses the campaign injected
    failures: list = field(default_factory=list)  # texts of broken promises, in order


@dataclass
class Kill:
    """One kill of the campaign, filled in as it goes (times: ``Evidence.clock``)."""

    i: int  # 0-based cycle number
    victim: str
    proc: object  # procs.NodeProc (or a stand-in): output(), alive()
    t_kill: float = math.nan
    dead_until: float = math.nan  # the victim is restarted after this
    n_states: int = 0  # task states seen when it was restarted
    t_restart: float = math.nan
    t_restart_wall: float = math.nan  # time.time() of the restart
    t_ready: float = math.nan  # the restarted node logged that it is up


def episode_starts(states) -> tuple[dict, list]:
    """StateSeen list -> ({episode id: time of its first step 0}, [ids whose step 0 came again])."""
    started, again = {}, []
    for st in states:
        if st.step == 0:
            if st.episode_id in started:
                again.append(st.episode_id)
            started.setdefault(st.episode_id, st.t)
    return started, again
