"""The crash campaign's promises, one class each (ROS-free: numpy and the standard library).

A promise judges :class:`~dexrl_ros.faults.records.Evidence`: what the observer received (named records of
:mod:`dexrl_ros.faults.records`), the driver's command log, the bag audit's results. The campaign
(:mod:`dexrl_ros.faults.campaign`) calls its hooks:

- ``graph_up(t)``: once, when the graph is up and recording;
- for each kill of a node in ``victims`` (the campaign's dispatch table, victim -> promises):
  ``before_kill(k)`` (a snapshot), ``min_down()`` (how long the victim must at least stay dead),
  ``while_dead(k)`` (may probe until ``k.dead_until``), ``after_restart(k)`` (the node is back up);
  the texts the two last return go into the kill's progress line;
- ``after_cycle()`` after every kill, whatever the victim (the command log and the bags were just
  read);
- ``final()`` once at the end, after the graph was stopped and the bags audited a last time.

``rows()`` gives its lines of the campaign's table (a row's ``broken`` > 0 breaks the campaign).
A new promise is a new subclass added to :data:`PROMISES`.

Imports numpy, :mod:`dexrl_ros.faults.records` and :mod:`dexrl_ros.faults.procs`; never rclpy (its
tests, test/faults/test_promises.py, use stand-ins for the observer, the processes and the bag audit).
"""

from __future__ import annotations

import collections
import math
from pathlib import Path

import numpy as np

from dexrl_ros.faults.procs import first_log_time
from dexrl_ros.faults.records import NODES, PDC_EMERGENCY, Evidence, Kill, Row, episode_starts
from dexrl_ros.fleet import policy_iteration

ALL = frozenset(NODES)


def checkpoint_iteration(path):
    """The iteration a learner checkpoint holds: an int, None (no file) or 'unreadable: ...'."""
    if path is None or not Path(path).exists():
        return None
    try:
        with np.load(path, allow_pickle=False) as z:
            return int(z["iteration"])
    except Exception as exc:
        return f"unreadable: {exc}"


class Promise:
    victims: frozenset = frozenset()  # nodes whose kills this promise checks

    def __init__(self, ev: Evidence):
        self.ev = ev

    def fail(self, text):
        self.ev.failures.append(text)

    def graph_up(self, t):
        pass

    def min_down(self) -> float:
        return 0.0

    def before_kill(self, k: Kill):
        pass

    def while_dead(self, k: Kill) -> str:
        return ""

    def after_restart(self, k: Kill) -> str:
        return ""

    def after_cycle(self):
        pass

    def final(self):
        pass

    def rows(self) -> list[Row]:
        raise NotImplementedError

    @property
    def broken(self) -> int:
        return sum(r.broken for r in self.rows())


class OverPressure(Promise):
    """No command is ever applied to a sensor frame whose pdc is above the monitor's threshold:
    the whole command log at the end, cross-checked against the over-pressure tactile frames the
    bags read in full recorded."""

    def __init__(self, ev):
        super().__init__(ev)
        self.frames = 0  # decisions taken on a frame above the threshold
        self.applied = 0  # ... with the command applied (broken)
        self.tactile_checked = 0  # recorded over-pressure tactile frames matched to the log

    def final(self):
        n_op = n_bad = 0
        for d in self.ev.cmdlog.entries:
            if float(np.rint(d.max_pdc)) > PDC_EMERGENCY:
                n_op += 1
                if d.applied:
                    n_bad += 1
                    if n_bad <= 5:
                        self.fail(f"command applied to an over-pressure frame: {d.raw}")
        self.frames, self.applied = n_op, n_bad
        by_seq = collections.defaultdict(list)
        for d in self.ev.cmdlog.entries:
            by_seq[d.seq].append(d)
        for r in self.ev.bags.results.values():
            if not r:
                continue
            for seq, pdc in r.overpressure:
                matches = [d for d in by_seq.get(seq, ()) if abs(d.max_pdc - pdc) <= 1.0]
                if matches:
                    self.tactile_checked += 1
                for d in matches:
                    if d.applied:
                        self.applied += 1
                        self.fail(f"tactile frame {seq} (pdc {pdc}) was followed by an applied command: {d.raw}")

    def rows(self):
        return [Row("commands applied to an over-pressure frame", self.applied,
                    f"{self.frames} over-pressure frames decided on ({self.ev.injections} injected pulses), "
                    f"{self.tactile_checked} recorded tactile frames matched")]


class MonitorTimeout(Promise):
    """After the safety monitor is killed, no command is applied later than the driver's
    ``monitor_timeout`` (+ 50 ms) after the kill: the command log's size is sampled every 10 ms
    while the monitor is dead, which dates each new line."""

    victims = frozenset({"safety_monitor"})
    MARGIN_S = 0.05  # one sampling period and some

    def __init__(self, ev):
        super().__init__(ev)
        self.missed = 0
        self.stop_ms = []  # kill -> last applied command, per monitor kill
        self._size0 = 0

    def min_down(self):
        return self.ev.monitor_timeout + 0.4

    def before_kill(self, k):
        self._size0 = self.ev.cmdlog.size()

    def while_dead(self, k):
        ev, size0 = self.ev, self._size0
        samples = [(k.t_kill, size0)]  # (time, log size)
        while ev.clock() < k.dead_until:
            ev.obs.spin(0.01)
            samples.append((ev.clock(), ev.cmdlog.size()))
        ev.cmdlog.read()
        deadline = k.t_kill + ev.monitor_timeout + self.MARGIN_S
        last_applied = None
        blocked_after = 0
        for d in ev.cmdlog.since(size0):
            seen = next((t for t, sz in samples if sz >= d.end), samples[-1][0])
            if d.applied:
                last_applied = seen
                if seen > deadline:
                    self.missed += 1
                    self.fail(f"kill {k.i + 1}: command applied {seen - k.t_kill:.3f} s after the monitor died "
                              f"(monitor_timeout {ev.monitor_timeout}): {d.raw}")
            elif seen > deadline:
                blocked_after += 1
        stop_ms = 1000.0 * ((last_applied or k.t_kill) - k.t_kill)
        self.stop_ms.append(stop_ms)
        return f"(last command applied {stop_ms:.0f} ms after the kill; {blocked_after} periods opening the grip)"

    def rows(self):
        return [Row("e-stops missed (monitor dead > monitor_timeout)", self.missed,
                    f"last command after a monitor kill: max {max(self.stop_ms, default=math.nan):.0f} ms "
                    f"(timeout {self.ev.monitor_timeout * 1000:.0f} ms)")]


class Episodes(Promise):
    """Every finished episode bag reads back and is complete; every announced episode is on disk;
    each collector or executor kill loses at most the episode that was open (episodes run while
    no collector was connected cannot be recorded and are counted apart)."""

    victims = frozenset({"sample_collector", "policy_executor"})

    def __init__(self, ev):
        super().__init__(ev)
        self.finished = self.bad = self.missing = 0
        self.lost = self.lost_allowed = self.unrecorded = self.tail_fragments = 0
        self.reconnect_s = []  # collector kill -> its first new announcement
        self.collector_down = []  # (t_kill, t_back): nothing could record an episode begun then
        self.open_at_kill = set()  # episode ids open when the collector or the executor was killed
        self._collector_back = []  # (t_kill, episodes announced when it was up again)

    def graph_up(self, t):
        # episodes begun before the collector had matched the executor at the start are recorded
        # from the task-state history, unless the executor dies first; the first kill comes only
        # after the first announcement, so this window is a formality
        self.collector_down.append((0.0, t + 0.5))

    def before_kill(self, k):
        states = self.ev.obs.states
        if states:
            self.open_at_kill.add(states[-1].episode_id)

    def after_restart(self, k):
        if k.victim == "sample_collector":
            self.ev.bags.read_near(k.t_restart_wall)
            # down until the new collector has announced its first episode (DDS must match it with
            # the running executor first; measured, reported as the reconnect time)
            self._collector_back.append((k.t_kill, len(self.ev.obs.episodes)))
        return ""

    def final(self):
        ev = self.ev
        for name, r in ev.bags.results.items():
            if r is None:
                self.bad += 1
                self.fail(f"{ev.bags.run_dir / name}: finished bag without metadata.yaml")
            elif r.problems:
                self.bad += 1
                self.fail(f"{ev.bags.run_dir / name}: " + "; ".join(r.problems))
            else:
                self.finished += 1
        for name in sorted({Path(e.bag_path).name for e in ev.obs.episodes}):
            if name not in ev.bags.results:
                self.missing += 1
                self.fail(f"announced episode {name} is not on disk")
        for t_kill, k in self._collector_back:
            later = [e.t for e in ev.obs.episodes[k:] if e.steps > 0]  # not the re-announcement of the newest bag
            t_back = later[0] if later else math.inf
            self.collector_down.append((t_kill, t_back))
            self.reconnect_s.append(t_back - t_kill)
        # episodes the executor ran (task states seen) whose head is on no finished bag
        started, _ = episode_starts(ev.obs.states)
        seen = collections.Counter(st.episode_id for st in ev.obs.states)
        with_head = set()
        for r in ev.bags.results.values():
            if not r:
                continue
            head = r.first_step == 0 if r.first_step is not None else r.steps >= seen.get(r.episode_id, 0)
            if head:
                with_head.add(r.episode_id)
            elif r.steps:
                self.tail_fragments += 1
        open_at_end = ev.obs.states[-1].episode_id if ev.obs.states else None
        lost = sorted(e for e in started if e not in with_head and e != open_at_end)
        unrecorded = [e for e in lost if any(a <= started[e] <= b for a, b in self.collector_down)]
        allowed = [e for e in lost if e in self.open_at_kill]
        self.unrecorded = len(unrecorded)
        self.lost = len(lost) - len(unrecorded)
        self.lost_allowed = len(allowed)
        bad = [e for e in lost if e not in unrecorded and e not in allowed]
        if bad:
            self.fail(f"{len(bad)} episodes lost that were not open at a kill ({bad[:10]})")

    def rows(self):
        return [
            Row("finished episodes unreadable/incomplete", self.bad, f"{self.finished} finished bags checked, "
                f"{self.ev.bags.read_in_full} read back in full; {self.tail_fragments} tails of an episode cut by "
                "a collector kill"),
            Row("announced episodes missing", self.missing, f"{len(self.ev.obs.episodes)} announced"),
            Row("episodes lost beyond the open one", max(0, self.lost - self.lost_allowed),
                f"{self.lost} lost, all open at a collector/executor kill; {self.unrecorded} ran while no collector "
                f"was connected (kill -> first new announcement: max {max(self.reconnect_s, default=float('nan')):.1f}"
                " s)"),
        ]


class EpisodeIds(Promise):
    """No episode id is started twice (a restarted executor continues after the ids in its
    ``episode_id_file``): no id has its step 0 on task_state twice."""

    def __init__(self, ev):
        super().__init__(ev)
        self.reused = 0

    def final(self):
        _, again = episode_starts(self.ev.obs.states)
        self.reused = len(again)
        for eid in again[:3]:
            self.fail(f"episode id {eid} started twice (its second run is recorded as a separate _r<k> bag, but "
                      "ids are meant to be unique)")

    def rows(self):
        return [Row("episode ids reused", self.reused, "")]


class LearnerResume(Promise):
    """A killed learner resumes at the iteration of its checkpoint (never from scratch, never
    from an unreadable file), and its next iteration is the following one."""

    victims = frozenset({"learner"})

    def __init__(self, ev):
        super().__init__(ev)
        self.resumes = self.bad = 0
        self._at_kill = None  # the checkpoint's iteration while the learner was dead
        self._expect = None  # (progress messages seen at the resume, iteration wanted next, kill)

    def while_dead(self, k):
        self._at_kill = checkpoint_iteration(self.ev.checkpoint)
        return ""

    def after_restart(self, k):
        it, out = self._at_kill, k.proc.output()
        if isinstance(it, str):
            self.bad += 1
            self.fail(f"kill {k.i + 1}: the checkpoint was unreadable after the kill ({it})")
            return " (checkpoint unreadable)"
        if it is None:
            if "resumed from" in out:
                self.bad += 1
                self.fail(f"kill {k.i + 1}: the learner resumed although there was no checkpoint at the kill")
            return " (no checkpoint yet: fresh start)"
        if f"resumed from {self.ev.checkpoint}: iteration {it}," not in out:
            self.bad += 1
            self.fail(f"kill {k.i + 1}: the learner did not resume at iteration {it}:\n{out[-1500:]}")
            return f" (NOT resumed at iteration {it})"
        self.resumes += 1
        self._expect = (len(self.ev.obs.progress), it + 1, k.i)
        return f" (learner resumed at iteration {it})"

    def after_cycle(self):
        if self._expect is None:
            return
        n, want, i = self._expect
        if len(self.ev.obs.progress) > n:
            got = self.ev.obs.progress[n].iteration
            if got != want:
                self.bad += 1
                self.fail(f"kill {i + 1}: after resuming, the learner's next iteration was {got}, not {want}")
            self._expect = None

    final = after_cycle

    def rows(self):
        return [Row("learner resumes wrong", self.bad, f"{self.resumes} resumes from the checkpoint")]


class PolicyKept(Promise):
    """While the learner is dead the executor keeps running on the last policy the learner
    published: every task sample of the window under a published policy, the newest ones under
    its last. A learner killed between writing its checkpoint and publishing that iteration's policy
    leaves it open which of the two is its last, so either passes. The learner stays dead until
    the window holds samples."""

    victims = frozenset({"learner"})
    WINDOW_SAMPLES = 30

    def __init__(self, ev):
        super().__init__(ev)
        self.kept = self.broken_windows = 0

    def min_down(self):
        return 1.0

    def while_dead(self, k):
        ev = self.ev
        ev.obs.spin(0.3)  # policies published before the kill may still be on the wire
        ckpt = checkpoint_iteration(ev.checkpoint)
        n0 = len(ev.obs.states)
        ev.obs.spin(max(0.0, k.dead_until - ev.clock()))

        def during_now():
            return [st for st in ev.obs.states[n0:] if st.t > k.t_kill + 0.5]

        # stay dead until the window holds samples: an e-stop and reset cycle (an injected pulse)
        # can pause the executor for a moment, which says nothing about its policy
        ev.obs.wait(lambda: len(during_now()) >= self.WINDOW_SAMPLES, max(0.0, k.t_kill + 10.0 - ev.clock()))
        during = during_now()
        # what the dead learner had published: everything received by now (a policy sent just before
        # the kill can reach this observer later than the executor)
        published = {p.policy_id for p in ev.obs.policies}

        def newest(ids):
            return max(ids, key=lambda p: -1 if (it := policy_iteration(p)) is None else it) if ids else None

        last = newest(published)
        lasts = {last}  # what the executor may rightly run last
        if isinstance(ckpt, int) and published:
            # the learner writes its checkpoint before it publishes: the checkpoint's policy may have
            # been sent to the executor but not to this observer (the sender died mid-delivery), or
            # to nobody (killed between the checkpoint and the publish). So the executor may run
            # either that policy or the newest one this observer received.
            ck_policy = f"{next(iter(published)).rsplit('/it', 1)[0]}/it{ckpt}"
            published.add(ck_policy)
            lasts = {last, newest(published)}
        ids = {st.policy_id for st in during}
        if last is not None and during and ids <= published and during[-1].policy_id in lasts:
            self.kept += 1
            return f"(executor kept '{during[-1].policy_id}' for {len(during)} samples)"
        self.broken_windows += 1
        if not during:
            self.fail(f"kill {k.i + 1}: the executor stopped while the learner was dead")
            return "(executor stopped)"
        self.fail(f"kill {k.i + 1}: while the learner was dead the executor ran {ids}, last published "
                  f"{' or '.join(sorted(map(repr, lasts)))}")
        return "(policy changed)"

    def rows(self):
        return [Row("executor lost the policy while the learner was dead", self.broken_windows,
                    f"{self.kept} windows kept")]


class Recovery(Promise):
    """After every restart task samples flow again (the graph is not left stalled), and after an
    executor or collector restart an episode is recorded again; no node dies by itself."""

    victims = ALL
    RECORDING = frozenset({"policy_executor", "sample_collector"})  # must record an episode again
    FLOWING_SAMPLES = 20

    def __init__(self, ev):
        super().__init__(ev)
        self.unrecovered = 0

    def not_up(self, k):
        self.unrecovered += 1
        self.fail(f"kill {k.i + 1}: {k.victim} did not come back up:\n{k.proc.output()[-1500:]}")

    def died_by_itself(self, i, name, proc):
        self.unrecovered += 1
        self.fail(f"after kill {i + 1}: {name} died by itself (exit {proc.proc.returncode}):\n{proc.output()[-1500:]}")

    def after_restart(self, k):
        ev, wait = self.ev, self.ev.recover_timeout
        if not ev.obs.wait(lambda: len(ev.obs.states) > k.n_states + self.FLOWING_SAMPLES, wait):
            self.unrecovered += 1
            self.fail(f"kill {k.i + 1}: no task samples within {wait:.0f} s after restarting {k.victim}")
        elif k.victim in self.RECORDING:
            # recovered = recording again: the collector has finished an episode begun after the restart
            n = len(ev.obs.episodes)
            if not ev.obs.wait(lambda: any(e.steps > 0 for e in ev.obs.episodes[n:]), wait):
                self.unrecovered += 1
                self.fail(f"kill {k.i + 1}: no episode recorded within {wait:.0f} s after restarting {k.victim}")
        return ""

    def rows(self):
        return [Row("graph not recovered after a restart", self.unrecovered, "")]


class MonitorRestart(Promise):
    """A restarted monitor comes up stopped (it cannot know whether a stop was latched before the
    kill): no command is applied between its start and its first reset. The driver's command log
    (wall time of each decision) against the new monitor's log (the time of the reset it granted)."""

    victims = frozenset({"safety_monitor"})
    RESET_WAIT_S = 10.0  # the executor resets it at its next episode

    def __init__(self, ev):
        super().__init__(ev)
        self.checked = self.applied = 0

    def after_restart(self, k):
        ev = self.ev
        self.checked += 1
        ev.obs.wait(lambda: math.isfinite(first_log_time(k.proc.output(), "reset request: reset")), self.RESET_WAIT_S)
        text = k.proc.output()
        t_reset = first_log_time(text, "reset request: reset")
        ev.cmdlog.read()
        early = [d.raw for d in ev.cmdlog.entries if d.applied and k.t_restart_wall <= d.wall < t_reset]
        if "STOP (monitor started)" not in text or early:
            self.applied += 1
            self.fail(f"kill {k.i + 1}: {len(early)} command(s) applied after the monitor restarted and before "
                      f"its first reset (first: {early[:1]})")
            return " (restarted monitor NOT stopped until reset)"
        wait = "no reset yet" if math.isinf(t_reset) else f"reset {t_reset - k.t_restart_wall:.2f} s after the restart"
        return f" (restarted monitor stopped until reset: {wait})"

    def rows(self):
        return [Row("commands applied before a restarted monitor's reset", self.applied,
                    f"{self.checked} monitor restarts checked")]


#: the campaign's promises, in the order of its table (and of their hooks within a kill)
PROMISES = (OverPressure, MonitorTimeout, Episodes, EpisodeIds, LearnerResume, PolicyKept, Recovery, MonitorRestart)
