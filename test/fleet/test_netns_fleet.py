"""A fleet on real hosts: each hand and the learner in a network namespace of its own (test-made:
veth pairs into a bridge), DDS discovery over that subnet, each host with its own working
directory (no shared files), every part started with `dexrl launch config/fleet.yaml --only
<part>` as the README says.

- 2 hand hosts + the learner host learn 3 iterations; the bags of both hand hosts, learned
  offline in the learner's episode order, give the live policy to 1e-9.
- Partition: a hand host's cable is pulled for 10 s mid-episode and plugged back: no episode is
  lost or used twice, the other hand keeps the learner going, and the cut-off hand goes on
  safely on its own (its monitor judges every frame locally).
- The learner host is killed with -9 and restarted: it resumes from its checkpoint and catches up
  on the episodes the hands finished meanwhile.
- A third hand host joins mid-run and its episodes are used (discovery by static peers here:
  unicast to the listed addresses, no multicast).
"""

import json
import re
import time

import numpy as np
import pytest

from fleet_run import FleetRun, host_env

pytestmark = pytest.mark.timeout(300)


@pytest.fixture
def env(ros_env):
    return host_env(ros_env)


def _start(run, hands=(1, 2), learner=True):
    if learner:
        run.start_learner()
    for k in hands:
        run.start_hand(k)


def _stop_all(run):
    for h in run.hands.values():
        h.stop()
    run.learner_host.stop()


def test_two_hand_hosts_and_a_learner_host_learn_three_iterations(lab, env, tmp_path):
    run = FleetRun(lab, env, tmp_path, spi=300, max_iterations=3)
    _start(run)
    try:
        run.wait(lambda: run.iterations() >= 3, 200, "3 iterations")
        run.wait(lambda: not run.learner_host.pids(), 30, "the learner host's launcher to end (converged)")
    finally:
        _stop_all(run)
    assert [int(r["iteration"]) for r in run.progress()] == [1, 2, 3]
    assert "converged after 3 iterations" in run.log(run.learner_host)
    used = run.used()
    hands = {u[2] for u in used}
    assert hands == {"hand1", "hand2"}, used
    ck = run.checkpoint()
    assert len(ck.consumed) == len(set(ck.consumed)) == len(used)
    # every key the learner used is a finished bag on the disk of the hand that ran it
    on_disk = {**run.bags("hand1"), **run.bags("hand2")}
    assert set(ck.consumed) <= set(on_disk)
    # offline = live, in the learner's order, from the hosts' own bags
    live = json.loads((run.learner_host.workdir / "policy.json").read_text())
    off, _ = run.offline_policy(tmp_path / "offline_policy.json")
    assert off["policy_id"] == live["policy_id"] and re.fullmatch(r"run-[0-9a-z]+/it3", live["policy_id"]), live
    for k in ("theta_mu", "sigma"):
        assert np.max(np.abs(np.array(off[k]) - np.array(live[k]))) <= 1e-9, k


def _mid_episode(run, name):
    """The hand is stepping right now (its driver applied a command in the last 0.3 s)."""
    log = run.driver_log(name)
    return bool(log) and log[-1]["applied"] and time.time() - log[-1]["wall"] < 0.3


def test_partition_of_a_hand_host_loses_nothing_and_the_cut_off_hand_stays_safe(lab, env, tmp_path):
    run = FleetRun(lab, env, tmp_path, spi=300, max_iterations=40)
    _start(run)
    try:
        run.wait(lambda: run.iterations() >= 1 and any(u[2] == "hand2" for u in run.used()), 200,
                 "an iteration and an episode of hand2 at the learner")
        run.wait(lambda: _mid_episode(run, "hand2"), 60, "hand2 in the middle of an episode")
        it_down = run.iterations()
        t_down = time.time()
        lab.link(run.hands["hand2"], up=False)
        time.sleep(10.0)
        lab.link(run.hands["hand2"], up=True)
        t_up = time.time()
        cut = {k for k, t in run.bags("hand2").items() if t < t_up}
        run.wait(lambda: cut <= {u[1] for u in run.used()}, 60,
                 "every episode hand2 finished before the link came back at the learner")
        during = [u for u in run.used() if t_down + 0.5 < u[0] < t_up]
        it_up = run.iterations()
        time.sleep(2.0)
    finally:
        _stop_all(run)
    # the other hand kept the learner going; nothing of the cut-off hand got through meanwhile
    assert any(u[2] == "hand1" for u in during), "no episode of hand1 during the partition"
    assert not [u for u in during if u[2] == "hand2"], "hand2's episodes crossed a pulled cable"
    assert it_up > it_down, (it_down, it_up)
    # hand2 went on recording on its own disk, and nothing was lost or used twice
    made_during = {k for k, t in run.bags("hand2").items() if t_down < t < t_up}
    assert made_during, "hand2 finished no episode during the partition"
    used_keys = [u[1] for u in run.used()]
    assert len(used_keys) == len(set(used_keys)), "an episode was used twice"
    ck = run.checkpoint()
    assert len(ck.consumed) == len(set(ck.consumed)) and set(cut) <= set(ck.consumed)
    # the cut-off hand was safe on its own: its monitor judged every frame locally
    window = [x for x in run.driver_log("hand2") if t_down < x["wall"] < t_up]
    assert any(x["applied"] for x in window), "hand2 did not move during the partition"
    lost = [x for x in window if "monitor lost" in x["blocked"] or "no verdict" in x["blocked"]]
    assert not lost, lost[:3]
    assert not [x for x in window if x["applied"] and x["max_pdc"] > 2280], "a command applied over the e-stop pressure"


def test_learner_host_killed_and_restarted_resumes_and_catches_up(lab, env, tmp_path):
    run = FleetRun(lab, env, tmp_path, spi=300, max_iterations=40)
    _start(run)
    try:
        run.wait(lambda: run.iterations() >= 2, 200, "2 iterations")
        run.learner_host.kill()  # the host dies: kill -9 of every process on it
        t_kill = time.time()
        done = run.checkpoint().iteration
        assert done >= 2
        time.sleep(6.0)  # the hands go on meanwhile, on the last policy they had
        made_while_down = {k for h in ("hand1", "hand2") for k, t in run.bags(h).items() if t > t_kill}
        assert made_while_down, "the hands stopped while the learner was dead"
        run.start_learner()
        t_restart = time.time()
        run.wait(lambda: f"resumed from ck.npz: iteration {done}," in run.log(run.learner_host), 60, "the resume")
        before = {k for h in ("hand1", "hand2") for k, t in run.bags(h).items() if t < t_restart}
        run.wait(lambda: before <= {u[1] for u in run.used()}, 90,
                 "the restarted learner to catch up on every episode finished before its restart")
        run.wait(lambda: run.iterations() > done, 120, "an iteration after the restart")
    finally:
        _stop_all(run)
    ck = run.checkpoint()
    assert len(ck.consumed) == len(set(ck.consumed)), "an episode counted twice"
    assert before <= set(ck.consumed) and made_while_down <= set(ck.consumed)
    its = [int(r["iteration"]) for r in run.progress()]
    assert its == sorted(its) and its[-1] > done
    # the learner's episode order, across its crash, still reproduces its policy offline
    live = json.loads((run.learner_host.workdir / "policy.json").read_text())
    off, _ = run.offline_policy(tmp_path / "offline_policy.json")
    assert off["policy_id"] == live["policy_id"]
    for k in ("theta_mu", "sigma"):
        assert np.max(np.abs(np.array(off[k]) - np.array(live[k]))) <= 1e-9, k


def test_a_third_hand_host_joins_mid_run_and_is_used(lab, ros_env, tmp_path):
    # discovery by static peers this time (no multicast): every host lists the fleet's addresses,
    # the third hand's too before it exists
    env = host_env(ros_env, static_peers=[f"{lab.subnet}.{k}" for k in range(1, 5)])
    run = FleetRun(lab, env, tmp_path, spi=300, max_iterations=40)
    _start(run)
    try:
        run.wait(lambda: run.iterations() >= 1, 200, "an iteration with two hands")
        run.start_hand(3)
        run.wait(lambda: sum(1 for u in run.used() if u[2] == "hand3" and u[4] > 0) >= 3, 120,
                 "three episodes of hand3 drawn from the current policy at the learner")
        it3 = min(u[5] for u in run.used() if u[2] == "hand3")
        run.wait(lambda: run.iterations() > it3, 120, "an iteration after hand3's first episode")
    finally:
        _stop_all(run)
    used = run.used()
    assert {u[2] for u in used} == {"hand1", "hand2", "hand3"}
    h3 = [u for u in used if u[2] == "hand3"]
    assert sum(u[4] for u in h3) > 0 and set(u[1] for u in h3) <= set(run.bags("hand3"))
    assert min(u[0] for u in h3) > min(u[0] for u in used if u[2] == "hand1")
