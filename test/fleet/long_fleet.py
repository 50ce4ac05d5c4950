"""Long forms of the multi-host fleet tests (`make faults`; not collected by `make test`: run
them by path, `pytest test/fleet/long_fleet.py`). Same hosts as test_netns_fleet.py.

- a partition of 60 s, longer than the DDS participant lease (20 s): the learner forgets the
  cut-off collector and must rediscover it and receive its history again;
- the learner host killed with -9 three times, at different moments; offline = live at the end;
- a hand host killed with -9 mid-episode and restarted: its collector publishes its bags again
  (the learner skips those it used), its executor continues its episode ids, nothing conflicts;
- four hand hosts learn the thesis's chapter-4 setting (5x5x3 x 3x3 features, 2000 samples per
  iteration) until the learner has converged; offline = live.
"""

import json
import time

import numpy as np
import pytest

from fleet_run import FleetRun, host_env

pytestmark = pytest.mark.timeout(1500)


@pytest.fixture
def env(ros_env):
    return host_env(ros_env)


def _stop_all(run):
    for h in run.hands.values():
        h.stop()
    run.learner_host.stop()


def _offline_equals_live(run, tmp_path):
    live = json.loads((run.learner_host.workdir / "policy.json").read_text())
    off, _ = run.offline_policy(tmp_path / "offline_policy.json")
    assert off["policy_id"] == live["policy_id"]
    for k in ("theta_mu", "sigma"):
        assert np.max(np.abs(np.array(off[k]) - np.array(live[k]))) <= 1e-9, k


def _nothing_lost_or_twice(run, names, before):
    ck = run.checkpoint()
    assert len(ck.consumed) == len(set(ck.consumed)), "an episode counted twice"
    made = {k for h in names for k, t in run.bags(h).items() if t < before}
    missing = made - set(ck.consumed)
    assert not missing, sorted(missing)[:10]
    assert "arrived again with other content" not in run.log(run.learner_host)


def test_partition_longer_than_the_dds_lease(lab, env, tmp_path):
    run = FleetRun(lab, env, tmp_path, spi=300, max_iterations=200)
    run.start_learner()
    run.start_hand(1)
    run.start_hand(2)
    try:
        run.wait(lambda: run.iterations() >= 1 and any(u[2] == "hand2" for u in run.used()), 300, "a start")
        t_down = time.time()
        lab.link(run.hands["hand2"], up=False)
        time.sleep(60.0)
        lab.link(run.hands["hand2"], up=True)
        t_up = time.time()
        cut = {k for k, t in run.bags("hand2").items() if t < t_up}
        run.wait(lambda: cut <= {u[1] for u in run.used()}, 120, "hand2's episodes after the partition")
        during = [u for u in run.used() if t_down + 0.5 < u[0] < t_up]
    finally:
        _stop_all(run)
    assert any(u[2] == "hand1" for u in during) and not [u for u in during if u[2] == "hand2"]
    assert {k for k, t in run.bags("hand2").items() if t_down < t < t_up}, "hand2 stopped on its own"
    _nothing_lost_or_twice(run, ("hand1", "hand2"), t_up)
    window = [x for x in run.driver_log("hand2") if t_down < x["wall"] < t_up]
    assert not [x for x in window if "monitor lost" in x["blocked"]]
    assert not [x for x in window if x["applied"] and x["max_pdc"] > 2280]


def test_learner_host_killed_three_times(lab, env, tmp_path):
    run = FleetRun(lab, env, tmp_path, spi=300, max_iterations=200)
    run.start_learner()
    run.start_hand(1)
    run.start_hand(2)
    try:
        for k, (wait_it, down) in enumerate([(2, 3.0), (None, 8.0), (None, 1.0)]):
            if wait_it is not None:
                run.wait(lambda: run.iterations() >= wait_it, 300, f"iteration {wait_it}")
            else:  # mid-batch: a few episodes after the last checkpoint
                n = len(run.used())
                run.wait(lambda: len(run.used()) >= n + 3, 200, "episodes after the restart")
            done = run.checkpoint().iteration
            run.learner_host.kill()
            time.sleep(down)
            run.start_learner()
            run.wait(lambda: run.log(run.learner_host).count(f"resumed from ck.npz: iteration {done},") >= 1, 90,
                     f"resume {k + 1}")
            run.wait(lambda: run.iterations() > done, 200, f"an iteration after restart {k + 1}")
        t_end = time.time()
        run.wait(lambda: {k for h in ("hand1", "hand2") for k, t in run.bags(h).items() if t < t_end - 2}
                 <= {u[1] for u in run.used()}, 120, "catching up")
    finally:
        _stop_all(run)
    _nothing_lost_or_twice(run, ("hand1", "hand2"), t_end - 2)
    its = [int(r["iteration"]) for r in run.progress()]
    assert its == sorted(its)
    _offline_equals_live(run, tmp_path)


def test_hand_host_killed_and_restarted(lab, env, tmp_path):
    run = FleetRun(lab, env, tmp_path, spi=300, max_iterations=200)
    run.start_learner()
    run.start_hand(1)
    run.start_hand(2)
    try:
        run.wait(lambda: sum(1 for u in run.used() if u[2] == "hand2") >= 5, 300, "episodes of hand2")
        run.hands["hand2"].kill()
        before = set(run.bags("hand2"))
        time.sleep(5.0)
        run.start_hand(2)
        run.wait(lambda: "published again" in run.log(run.hands["hand2"]), 120, "the republished bags")
        run.wait(lambda: len(set(run.bags("hand2")) - before) >= 3, 120, "new episodes of hand2")
        new = set(run.bags("hand2")) - before
        run.wait(lambda: new <= {u[1] for u in run.used()}, 120, "hand2's new episodes at the learner")
        t_end = time.time()
    finally:
        _stop_all(run)
    _nothing_lost_or_twice(run, ("hand1", "hand2"), t_end - 2)
    ids = sorted(int(k.rsplit("_", 1)[-1]) for k in new if "_r" not in k)
    assert ids and min(ids) > max(int(k.rsplit("_", 1)[-1]) for k in before if "_r" not in k), \
        "the restarted executor did not continue its episode ids"


def test_four_hands_learn_the_thesis_setting_until_converged(lab, env, tmp_path):
    run = FleetRun(lab, env, tmp_path, spi=2000, max_iterations=0, hands=4, thesis_grid=True)
    run.start_learner()
    for k in (1, 2, 3, 4):
        run.start_hand(k)
    t0 = time.time()
    try:
        run.wait(lambda: not run.learner_host.pids() and run.progress(), 1200, "the learner to converge")
    finally:
        _stop_all(run)
    rows = run.progress()
    assert "converged after" in run.log(run.learner_host)
    print(f"4 hand hosts: converged after {rows[-1]['iteration']} iterations, {rows[-1]['samples']} samples, "
          f"{time.time() - t0:.0f} s, average reward {float(rows[-1]['average_reward']):.3f}")
    assert float(rows[-1]["average_reward"]) > float(rows[0]["average_reward"]) + 0.5
    assert {u[2] for u in run.used()} == {"hand1", "hand2", "hand3", "hand4"}
    _offline_equals_live(run, tmp_path)
