"""The crash campaign's promises, one class each (dexrl_ros.faults.promises), fed hand-made
evidence: a stand-in observer with its own clock (spinning it advances time and may let the "graph"
publish or the "driver" append to the command log), a real CommandLog on a file written here, a
stand-in bag audit and node process. For each promise: a kept one reports nothing, a broken one is
counted in its table row and named in the failures. No DDS, no processes."""

import json
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dexrl_ros.faults import promises as P
from dexrl_ros.faults.procs import CommandLog
from dexrl_ros.faults.records import (BagResult, EpisodeSeen, Evidence, Kill, PolicySeen, ProgressSeen, Row,
                                      StateSeen, TactileFrame)


class FakeObs:
    """The observer's interface: record lists, a clock, spin() and wait(); on_spin(obs) runs every
    10 ms of fake time (the graph publishing, the driver logging)."""

    def __init__(self, t=100.0):
        self.t = t
        self.policies, self.states, self.episodes, self.progress = [], [], [], []
        self.on_spin = None

    def clock(self):
        return self.t

    def spin(self, seconds):
        end = self.t + seconds
        while self.t < end - 1e-9:
            self.t = min(end, self.t + 0.01)
            if self.on_spin:
                self.on_spin(self)

    def wait(self, pred, timeout):
        end = self.t + timeout
        while self.t < end:
            if pred():
                return True
            self.spin(0.01)
        return bool(pred())


class FakeBags:
    def __init__(self, run_dir, results=None):
        self.run_dir = Path(run_dir)
        self.results = dict(results or {})
        self.read_in_full = 0
        self.near = []

    def read_near(self, t_wall):
        self.near.append(t_wall)


class FakeProc:
    def __init__(self, text="", returncode=None):
        self.text = text
        self.proc = type("P", (), {"returncode": returncode})()

    def output(self):
        return self.text


def decision(seq, max_pdc=1000.0, applied=True, wall=0.0):
    return {"seq": seq, "cmd_seq": seq, "applied": applied, "max_pdc": max_pdc, "blocked": "", "reason": 0,
            "sim_time": 0.0, "wall": wall}


def append(path, *objs):
    with open(path, "a") as f:
        for o in objs:
            f.write(json.dumps(o) + "\n")


@pytest.fixture
def ev(tmp_path):
    obs = FakeObs()
    return Evidence(obs=obs, cmdlog=CommandLog(tmp_path / "command_log.jsonl"), bags=FakeBags(tmp_path / "run"),
                    checkpoint=tmp_path / "ckpt.npz", monitor_timeout=0.5, recover_timeout=1.0, clock=obs.clock)


def states_of(episode, steps, t0, policy="run/it1"):
    return [StateSeen(t0 + 0.01 * k, episode, k, policy, k == steps - 1) for k in range(steps)]


def kept(promise):
    return promise.broken == 0 and not promise.ev.failures


# -- over-pressure -------------------------------------------------------------------------------
def test_over_pressure_kept_when_every_such_frame_is_refused(ev):
    append(ev.cmdlog.path, decision(1, 2000.0, True), decision(2, 2400.0, False), decision(3, 2300.0, False))
    ev.cmdlog.read()
    ev.bags.results["episode_1"] = BagResult(1, 0, 10, (TactileFrame(2, 2400),), ())
    p = P.OverPressure(ev)
    p.final()
    assert kept(p) and p.frames == 2 and p.tactile_checked == 1


def test_over_pressure_broken_by_an_applied_command(ev):
    append(ev.cmdlog.path, decision(1, 2000.0, True), decision(2, 2400.0, True))
    ev.cmdlog.read()
    p = P.OverPressure(ev)
    p.final()
    assert p.applied == 1 and p.broken == 1
    assert "over-pressure frame" in ev.failures[0] and "'seq': 2" in ev.failures[0]


def test_over_pressure_cross_check_catches_a_recorded_frame_the_log_rounds_down(ev):
    # the log's max pdc rounds to the threshold (not above it); the bag's frame is above it
    append(ev.cmdlog.path, decision(5, 2280.4, True))
    ev.cmdlog.read()
    ev.bags.results["episode_1"] = BagResult(1, 0, 10, (TactileFrame(5, 2281),), ())
    p = P.OverPressure(ev)
    p.final()
    assert p.frames == 0 and p.applied == 1 and "tactile frame 5" in ev.failures[0]


# -- a dead monitor stops the hand ---------------------------------------------------------------
def _kill_monitor(ev, last_applied_after):
    """Kill at obs.t; the fake driver applies commands until last_applied_after s after the kill,
    then logs refused ones."""
    p = P.MonitorTimeout(ev)
    k = Kill(0, "safety_monitor", FakeProc())
    append(ev.cmdlog.path, decision(0, applied=True))  # before the kill
    ev.cmdlog.read()
    p.before_kill(k)
    k.t_kill = ev.obs.t
    k.dead_until = k.t_kill + p.min_down()
    seq = iter(range(1, 10**6))
    ev.obs.on_spin = lambda o: append(ev.cmdlog.path, decision(next(seq), applied=o.t - k.t_kill <= last_applied_after))
    text = p.while_dead(k)
    return p, text


def test_monitor_timeout_kept_when_commands_stop_within_the_timeout(ev):
    p, text = _kill_monitor(ev, 0.2)
    assert kept(p) and p.missed == 0
    assert 190 <= p.stop_ms[0] <= 210 and "periods opening the grip" in text


def test_monitor_timeout_broken_by_a_command_after_the_timeout(ev):
    p, _ = _kill_monitor(ev, 0.7)
    assert p.missed >= 1 and p.broken == p.missed
    assert "after the monitor died" in ev.failures[0]
    assert p.rows()[0].name == "e-stops missed (monitor dead > monitor_timeout)"


# -- episodes ------------------------------------------------------------------------------------
def _graph_with_episodes(ev, on_disk):
    """Episodes 1-4 run one after the other; bags of `on_disk` are whole; 4 is open at the end."""
    p = P.Episodes(ev)
    p.graph_up(0.0)
    for e in (1, 2, 3, 4):
        ev.obs.states += states_of(e, 5, 100.0 + e)
    for e in on_disk:
        ev.bags.results[f"episode_{e}"] = BagResult(e, 0, 5, (), ())
        ev.obs.episodes.append(EpisodeSeen(100.0 + e + 0.1, e, 5, f"/bags/run/episode_{e}"))
    return p


def test_episodes_kept_when_only_the_episode_open_at_a_kill_is_lost(ev):
    p = _graph_with_episodes(ev, on_disk=(1, 3))
    n = len(ev.obs.states)
    ev.obs.states[:] = [s for s in ev.obs.states if s.episode_id <= 2]
    p.before_kill(Kill(0, "sample_collector", FakeProc()))  # episode 2 is open at this kill
    ev.obs.states += states_of(3, 5, 103.0) + states_of(4, 5, 104.0)
    assert len(ev.obs.states) == n
    p.final()
    assert kept(p) and p.finished == 2 and p.lost == 1 and p.lost_allowed == 1


def test_episodes_broken_by_a_lost_episode_nobody_killed(ev):
    p = _graph_with_episodes(ev, on_disk=(1, 3))
    p.final()
    assert p.lost == 1 and p.lost_allowed == 0 and p.rows()[2].broken == 1
    assert "[2]" in ev.failures[0]


def test_episodes_broken_by_a_missing_or_bad_bag(ev):
    p = _graph_with_episodes(ev, on_disk=(1, 2, 3))
    ev.obs.episodes.append(EpisodeSeen(110.0, 9, 5, "/bags/run/episode_9"))  # announced, not on disk
    ev.bags.results["episode_2"] = BagResult(2, 0, 5, (), ("steps not consecutive: [0, 2]...",))
    ev.bags.results["episode_x"] = None  # a folder without metadata.yaml
    p.final()
    assert p.missing == 1 and p.bad == 2 and p.broken == 3
    assert any("episode_9 is not on disk" in f for f in ev.failures)
    assert any("without metadata.yaml" in f for f in ev.failures)


def test_episodes_run_while_no_collector_was_connected_are_not_counted_lost(ev):
    p = P.Episodes(ev)
    p.graph_up(0.0)
    ev.obs.states += states_of(1, 5, 100.0)
    ev.bags.results["episode_1"] = BagResult(1, 0, 5, (), ())
    k = Kill(0, "sample_collector", FakeProc(), t_kill=100.5, t_restart_wall=1234.0)
    p.before_kill(k)
    p.after_restart(k)
    assert ev.bags.near == [1234.0]  # bags near the kill are read in full
    ev.obs.states += states_of(2, 5, 101.0)  # nothing could record it
    ev.obs.episodes.append(EpisodeSeen(102.0, 3, 5, "/bags/run/episode_3"))  # the new collector's first
    ev.obs.states += states_of(3, 5, 102.5)
    ev.bags.results["episode_3"] = BagResult(3, 0, 5, (), ())
    ev.obs.states += states_of(4, 2, 104.0)  # open at the end
    p.final()
    assert kept(p) and p.unrecorded == 1 and p.lost == 0 and p.reconnect_s == [pytest.approx(1.5)]


# -- episode ids ---------------------------------------------------------------------------------
def test_episode_ids_kept_and_broken(ev):
    ev.obs.states += states_of(1, 3, 100.0) + states_of(2, 3, 101.0)
    p = P.EpisodeIds(ev)
    p.final()
    assert kept(p)
    ev.obs.states += states_of(2, 3, 102.0)  # a restarted executor starts id 2 again
    p.final()
    assert p.reused == 1 and p.broken == 1 and "episode id 2 started twice" in ev.failures[0]


# -- the learner resumes -------------------------------------------------------------------------
def _resume(ev, log, iteration=4):
    if iteration is not None:
        np.savez(ev.checkpoint, iteration=iteration)
    p = P.LearnerResume(ev)
    k = Kill(0, "learner", FakeProc(log))
    p.while_dead(k)
    text = p.after_restart(k)
    return p, text


def test_learner_resume_kept(ev):
    ev.obs.progress.append(ProgressSeen(99.0, 4, 400))
    p, text = _resume(ev, f"[INFO] [1.0] [learner]: resumed from {ev.checkpoint}: iteration 4, 1600 samples")
    assert "resumed at iteration 4" in text
    ev.obs.progress.append(ProgressSeen(101.0, 5, 400))
    p.after_cycle()
    assert kept(p) and p.resumes == 1


def test_learner_resume_broken_by_a_fresh_start(ev):
    p, text = _resume(ev, "[INFO] [1.0] [learner]: learner up")
    assert p.bad == 1 and "NOT resumed" in text and "did not resume at iteration 4" in ev.failures[0]


def test_learner_resume_broken_by_a_wrong_next_iteration(ev):
    p, _ = _resume(ev, f"resumed from {ev.checkpoint}: iteration 4, 1600 samples")
    ev.obs.progress.append(ProgressSeen(101.0, 1, 400))
    p.after_cycle()
    assert p.bad == 1 and "next iteration was 1, not 5" in ev.failures[0]


def test_learner_resume_broken_by_an_unreadable_checkpoint(ev):
    ev.checkpoint.write_bytes(b"PK\x03\x04 half a file")
    p, text = _resume(ev, "", iteration=None)
    assert p.bad == 1 and "unreadable" in text and "unreadable" in ev.failures[0]


def test_learner_without_checkpoint_must_start_fresh(ev):
    p, _ = _resume(ev, "[INFO] [1.0] [learner]: learner up", iteration=None)
    assert kept(p)
    p, _ = _resume(ev, "resumed from /elsewhere.npz: iteration 3,", iteration=None)
    assert p.bad == 1


# -- the executor keeps the policy ---------------------------------------------------------------
def _learner_dead(ev, running, published=("run/it2", "run/it3"), ckpt=None):
    if ckpt is not None:
        np.savez(ev.checkpoint, iteration=ckpt)
    ev.obs.policies += [PolicySeen(90.0, pid, int(pid.rsplit("it", 1)[1])) for pid in published]
    if running is not None:
        step = iter(range(10**6))
        policy = running if callable(running) else (lambda t: running)
        ev.obs.on_spin = lambda o: o.states.append(StateSeen(o.t, 7, next(step), policy(o.t), False))
    p = P.PolicyKept(ev)
    k = Kill(0, "learner", FakeProc(), t_kill=ev.obs.t)
    k.dead_until = k.t_kill + p.min_down()
    return p, p.while_dead(k)


def test_policy_kept_while_the_learner_is_dead(ev):
    p, text = _learner_dead(ev, "run/it3")
    assert kept(p) and p.kept == 1 and "kept 'run/it3'" in text


def test_policy_kept_counts_the_checkpointed_iteration_as_published(ev):
    # the learner wrote it4's checkpoint and died while publishing it; the executor got it4
    p, _ = _learner_dead(ev, "run/it4", ckpt=4)
    assert kept(p)


def test_policy_kept_when_the_learner_died_between_checkpoint_and_publish(ev):
    # the checkpoint says it4, but it4 never left the learner: the executor rightly keeps it3
    p, text = _learner_dead(ev, "run/it3", ckpt=4)
    assert kept(p) and "kept 'run/it3'" in text


def test_policy_broken_by_a_policy_older_than_the_last_two(ev):
    # the checkpoint admits it4 or it3 (the newest received); it2 was replaced before the kill
    p, text = _learner_dead(ev, "run/it2", ckpt=4)
    assert p.broken == 1 and "policy changed" in text and "'run/it3' or 'run/it4'" in ev.failures[0]


def test_policy_broken_by_an_unpublished_policy(ev):
    p, text = _learner_dead(ev, "run/it9")
    assert p.broken == 1 and "policy changed" in text and "run/it9" in ev.failures[0]


def test_policy_broken_by_an_unpublished_policy_earlier_in_the_window(ev):
    # the newest samples run the last published policy, but some before them ran an unknown one
    t_kill = ev.obs.t
    p, text = _learner_dead(ev, lambda t: "run/it9" if t < t_kill + 0.8 else "run/it3")
    assert p.broken == 1 and "policy changed" in text


def test_policy_broken_when_the_executor_stops(ev):
    p, text = _learner_dead(ev, None)
    assert p.broken == 1 and "executor stopped" in text


# -- recovery ------------------------------------------------------------------------------------
def _restart(ev, victim, publish_states=True, announce=True):
    def graph(o):
        if publish_states:
            o.states.append(StateSeen(o.t, 1, len(o.states), "run/it1", False))
        if announce and len(o.states) == 30:
            o.episodes.append(EpisodeSeen(o.t, 1, 30, "/bags/run/episode_1"))

    ev.obs.on_spin = graph
    p = P.Recovery(ev)
    p.after_restart(Kill(0, victim, FakeProc(), n_states=len(ev.obs.states)))
    return p


def test_recovery_kept_when_samples_flow_and_episodes_are_recorded(ev):
    assert kept(_restart(ev, "sample_collector"))


def test_recovery_broken_when_no_samples_flow(ev):
    p = _restart(ev, "hand_driver", publish_states=False)
    assert p.unrecovered == 1 and "no task samples within 1 s after restarting hand_driver" in ev.failures[0]


def test_recovery_broken_when_a_restarted_collector_records_nothing(ev):
    assert kept(_restart(ev, "learner", announce=False))  # no episode needed after a learner restart
    p = _restart(ev, "sample_collector", announce=False)
    assert p.unrecovered == 1 and "no episode recorded" in ev.failures[-1]


def test_recovery_counts_a_node_that_died_by_itself(ev):
    p = P.Recovery(ev)
    p.died_by_itself(3, "learner", FakeProc("Traceback ...", returncode=1))
    assert p.broken == 1 and "learner died by itself (exit 1)" in ev.failures[0]


# -- a restarted monitor is stopped until reset --------------------------------------------------
MONITOR_LOG = ("[INFO] [1000.5] [safety_monitor]: safety monitor up\n"
               "[WARN] [1000.6] [safety_monitor]: STOP (monitor started)\n"
               "[INFO] [1002.0] [safety_monitor]: reset request: reset granted\n")


def _monitor_restart(ev, log, *decisions):
    append(ev.cmdlog.path, *decisions)
    p = P.MonitorRestart(ev)
    return p, p.after_restart(Kill(0, "safety_monitor", FakeProc(log), t_restart_wall=1000.0))


def test_monitor_restart_kept_when_nothing_is_applied_before_the_reset(ev):
    p, text = _monitor_restart(ev, MONITOR_LOG, decision(1, applied=True, wall=999.0),
                               decision(2, applied=False, wall=1001.0), decision(3, applied=True, wall=1002.5))
    assert kept(p) and p.checked == 1 and "reset 2.00 s after the restart" in text


def test_monitor_restart_broken_by_a_command_before_the_reset(ev):
    p, text = _monitor_restart(ev, MONITOR_LOG, decision(2, applied=True, wall=1001.0))
    assert p.broken == 1 and "NOT stopped" in text and "1 command(s) applied" in ev.failures[0]


def test_monitor_restart_broken_when_the_monitor_did_not_start_stopped(ev):
    p, _ = _monitor_restart(ev, MONITOR_LOG.replace("STOP (monitor started)", "running"))
    assert p.broken == 1


# -- the registry, the dispatch table and the table's layout -------------------------------------
def test_every_promise_class_is_registered_and_has_rows(ev):
    subclasses = set(P.Promise.__subclasses__())
    assert subclasses == set(P.PROMISES)
    for cls in P.PROMISES:
        rows = cls(ev).rows()
        assert rows and all(isinstance(r, Row) and r.broken == 0 for r in rows)


def test_campaign_dispatch_table_and_report_layout(tmp_path):
    from dexrl_ros.faults.campaign import Campaign, Settings

    c = Campaign(Settings(workdir=tmp_path / "w"))
    assert [type(h) for h in c.hooks["learner"]] == [P.LearnerResume, P.PolicyKept, P.Recovery]
    assert [type(h) for h in c.hooks["safety_monitor"]] == [P.MonitorTimeout, P.Recovery, P.MonitorRestart]
    assert [type(h) for h in c.hooks["hand_driver"]] == [P.Recovery]
    c.obs = c.ev.obs = FakeObs()
    table = c.table().splitlines()
    assert "last command after a monitor kill: max nan ms (timeout 500 ms)" in "\n".join(table)
    names = [line[6:58].rstrip() for line in table[table.index("promises") + 1:]]
    assert names == [
        "commands applied to an over-pressure frame", "e-stops missed (monitor dead > monitor_timeout)",
        "finished episodes unreadable/incomplete", "announced episodes missing",
        "episodes lost beyond the open one", "episode ids reused", "learner resumes wrong",
        "executor lost the policy while the learner was dead", "graph not recovered after a restart",
        "commands applied before a restarted monitor's reset"]
    assert c.summary_line().startswith("faults PASS: 0 kills (hand_driver=0 ")
    c.ev.failures.append("x")
    assert c.summary_line().startswith("faults FAIL")


def test_campaign_modules_import_no_ros():
    code = ("import sys; import dexrl_ros.faults.campaign, dexrl_ros.faults.promises, dexrl_ros.faults.bagcheck; "
            "bad = [m for m in sys.modules if m.split('.')[0] in ('rclpy', 'dexrl_msgs', 'rosidl_parser')]; "
            "print(bad); sys.exit(1 if bad else 0)")
    r = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=60)
    assert r.returncode == 0, r.stdout + r.stderr


def test_the_campaign_kills_the_graph_of_config_graph_yaml():
    """One node list: the campaign's victims are the nodes of the shipped graph, each a node
    executable of the package (resources.NODE_EXECUTABLES)."""
    from dexrl_ros import graphfile, resources
    from dexrl_ros.faults.records import NODES

    graph = graphfile.load(resources.config_file("graph.yaml"))
    assert sorted(NODES) == sorted(n.name for n in graph.nodes)
    assert set(NODES) <= set(resources.NODE_EXECUTABLES)
