"""The fault campaign's bag audit (ROS-free: yaml and :mod:`dexrl_ros.bags`).

Every finished ``episode_*`` folder of the run gets the quick structural check; those finished near
a collector kill, plus a few random others per cycle, are read back in full with the project's bag
reader. The audit only gathers :class:`~dexrl_ros.faults.records.BagResult`; the promises
(:mod:`dexrl_ros.faults.promises`) judge them.

Imports yaml, :mod:`dexrl_ros.bags` and :mod:`dexrl_ros.faults.records`.
"""

from __future__ import annotations

import random
from pathlib import Path

from dexrl_ros.faults.records import PDC_EMERGENCY, BagResult, TactileFrame

_MCAP_MAGIC = b"\x89MCAP0\r\n"


def quick_check(d: Path):
    """metadata.yaml parses and agrees with itself, every storage file is whole (MCAP footer
    magic), and the episode's task-state count equals its recorded step count.
    Returns (problems, episode id, steps)."""
    import yaml

    loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
    info = yaml.load((d / "metadata.yaml").read_text(), Loader=loader)["rosbag2_bagfile_information"]
    problems = []
    for rel in info["relative_file_paths"]:
        f = d / rel
        with open(f, "rb") as fh:
            fh.seek(-8, 2)
            if fh.read(8) != _MCAP_MAGIC:
                problems.append(f"{rel} is not a whole MCAP file")
    counts = {t["topic_metadata"]["name"]: int(t["message_count"]) for t in info["topics_with_message_count"]}
    if sum(counts.values()) != int(info["message_count"]):
        problems.append("message counts disagree")
    custom = info.get("custom_data") or {}
    steps = int(custom.get("dexrl.steps", -1))
    if counts.get("/task_state", 0) != steps:
        problems.append(f"{counts.get('/task_state', 0)} task states, metadata says {steps}")
    return problems, int(custom.get("dexrl.episode_id", -1)), steps


def full_check(d: Path):
    """Read the bag back with dexrl_ros.bags (reader + transitions): consecutive steps, an end flag
    or an 'aborted' close, transitions. Returns (problems, first step, over-pressure frames)."""
    from dexrl_ros.bags.reader import Bag, Report
    from dexrl_ros.bags.transitions import transitions_from_task_states

    report = Report()
    with Bag(d, report) as bag:
        recs = list(bag.records(["/task_state", "/tactile"]))
        reason = str(bag.custom_data.get("dexrl.reason_text", ""))
        salvaged = bag.salvaged
    ts = [r.msg for r in recs if r.topic == "/task_state"]
    tac = [r.msg for r in recs if r.topic == "/tactile"]
    steps = [int(m.step) for m in ts]
    problems = []
    if salvaged:
        problems.append("salvaged (truncated mcap)")
    if not ts:
        problems.append("no task states")
    elif steps != list(range(steps[0], steps[0] + len(steps))):
        problems.append(f"steps not consecutive: {steps[:5]}...")
    if ts and not (ts[-1].terminal or ts[-1].truncated) and "aborted" not in reason:
        problems.append(f"last task state has no end flag (end {reason!r})")
    t = transitions_from_task_states(ts, str(d))
    if len(ts) > 2 and len(t) == 0:
        problems.append("no transitions")
    op = [TactileFrame(int(m.seq), max(int(f.pdc) for f in m.fingers)) for m in tac if m.fingers]
    return problems, (steps[0] if steps else None), [x for x in op if x.pdc > PDC_EMERGENCY]


class BagAudit:
    """Checks each finished episode folder of ``run_dir`` once (``update()``); ``results`` maps its
    name to a BagResult, or to None for a folder without metadata.yaml."""

    #: finished bags read back in full per update besides those near a collector kill (all bags get
    #: the quick structural check); reading one costs ~50-100 ms on this machine
    FULL_READS_PER_CYCLE = 8
    #: bags whose mtime is this close (s) to a collector kill are read in full
    NEAR_KILL_S = 10.0

    def __init__(self, run_dir, seed):
        self.run_dir = Path(run_dir)
        self._rng = random.Random(seed)  # which bags are read in full (timing-dependent)
        self.results: dict[str, BagResult | None] = {}
        self.read_in_full = 0
        self._near = []  # time.time() of collector kills

    def read_near(self, t_wall):
        """Read the bags finished within NEAR_KILL_S of this wall time in full (a collector kill)."""
        self._near.append(t_wall)

    def update(self):
        if not self.run_dir.is_dir():
            return
        new = [d for d in sorted(self.run_dir.iterdir())
               if not d.name.startswith(".") and d.name not in self.results and d.is_dir()]
        full = {d.name for d in new if any(abs(d.stat().st_mtime - t) < self.NEAR_KILL_S for t in self._near)}
        rest = [d.name for d in new if d.name not in full]
        full |= set(self._rng.sample(rest, min(len(rest), self.FULL_READS_PER_CYCLE)))
        for d in new:
            if not (d / "metadata.yaml").is_file():
                self.results[d.name] = None
                continue
            first_step, op = None, []
            try:
                problems, eid, steps = quick_check(d)
                if d.name in full:
                    more, first_step, op = full_check(d)
                    problems += more
                    self.read_in_full += 1
            except Exception as exc:
                problems, eid, steps = [f"unreadable: {type(exc).__name__}: {exc}"], -1, 0
            self.results[d.name] = BagResult(eid, first_step, steps, tuple(op), tuple(problems))
