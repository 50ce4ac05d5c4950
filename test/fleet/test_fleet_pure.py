"""The fleet's pure pieces: the EpisodeSamples converter (sizes checked before anything is
built), the collector's in-memory transitions = what offline learning reads back from its bag,
the learner's rule for stale samples (LSTD only), and `dexrl learn --order`."""

import re
import sys
from pathlib import Path

import numpy as np
import pytest
from rclpy.serialization import deserialize_message, serialize_message

from dexrl_msgs.msg import EpisodeSamples, TaskState
from dexrl_ros import fleet, training
from dexrl_ros.bags.recorder import EpisodeRecorder
from dexrl_ros.cli import main as dexrl
from dexrl_ros.nodes import fleet_io

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "bags"))
import synth  # noqa: E402
from test_learn import SMALL  # noqa: E402


def _episode(n=5, key="hand1/run/episode_000001", pids=None, seed=0):
    rng = np.random.default_rng(seed)
    t = {"s": rng.random((n, 3)), "a": np.clip(rng.normal(size=(n, 2)) * 0.05, -0.1, 0.1), "r": -rng.random(n),
         "s_next": rng.random((n, 3)), "a_next": np.clip(rng.normal(size=(n, 2)) * 0.05, -0.1, 0.1),
         "terminal": np.arange(n) == n - 1}
    pids = np.array(pids if pids is not None else ["run/it0"] * n, dtype=object)
    return fleet.FleetEpisode(key, key.split("/")[0], 1, t, pids, n + 1, float(t["r"].sum()), 1, "over_pressure",
                              "/data/bags/hand1/run/episode_000001")


def _msg(ep):
    return fleet_io.to_msg(ep)


# -- the converter ------------------------------------------------------------------------------
def test_round_trip_through_cdr_is_exact():
    ep = _episode(7, pids=["run/it0"] * 3 + ["run/it1"] * 4)
    data = serialize_message(_msg(ep))
    back = fleet_io.from_bytes(data, 10**6)
    assert (back.key, back.hand, back.episode_id, back.steps, back.reason_text) == \
        (ep.key, ep.hand, 1, 8, "over_pressure")
    for k in fleet.TRANSITION_KEYS:
        assert np.array_equal(back.transitions[k], ep.transitions[k]), k
    assert list(back.policy_ids) == list(ep.policy_ids)
    m = deserialize_message(data, EpisodeSamples)
    assert list(m.policy_ids) == ["run/it0", "run/it1"] and list(m.policy_counts) == [3, 4]
    assert fleet.digest(back.transitions, back.policy_ids) == fleet.digest(ep.transitions, ep.policy_ids)


def test_empty_episode_round_trips():
    back = fleet.decode(_msg(_episode(0)))
    assert back.n == 0 and back.transitions["s"].shape == (0, 3)


@pytest.mark.parametrize("field, value, text", [
    ("n", 6, "s: 15 values, expected 18"),
    ("n", fleet.MAX_SAMPLES + 1, "more than"),
    ("state_dim", 4, "state_dim/action_dim 4/2"),
    ("r", [0.0] * 4, "r: 4 values, expected 5"),
    ("terminal", [False] * 6, "terminal: 6 values, expected 5"),
    ("policy_counts", [4], "policy_counts sum to 4, not n = 5"),
    ("policy_ids", ["a", "b"], "policy_ids has 2 entries but policy_counts 1"),
    ("key", "hand2/run/episode_000001", "does not start with its hand 'hand1'"),
    ("key", "", "key: empty"),
    ("hand", "bad name", "hand: hand name 'bad name'"),
    ("reason_text", "x" * 600, "reason_text: 600 characters"),
])
def test_decode_rejects_malformed_messages_naming_the_field(field, value, text):
    m = _msg(_episode(5))
    setattr(m, field, value)
    with pytest.raises(fleet.EpisodeSamplesError) as exc:
        fleet.decode(deserialize_message(serialize_message(m), EpisodeSamples))
    assert text in str(exc.value)


def test_size_is_checked_before_decoding():
    data = serialize_message(_msg(_episode(50)))
    with pytest.raises(fleet.EpisodeSamplesError,
                       match=f"message of {len(data)} bytes, more than max_episode_bytes 1000"):
        fleet_io.from_bytes(data, 1000)
    with pytest.raises(fleet.EpisodeSamplesError, match="not a decodable EpisodeSamples"):
        fleet_io.from_bytes(b"\x00\x01\x00\x00garbage", 10**6)


def test_names_and_keys():
    assert fleet.hand_name("/hand1") == "hand1"
    assert fleet.hand_name("/lab/hand3") == "lab.hand3"
    assert fleet.hand_name("/", fallback="hostA") == "hostA"
    assert fleet.episode_key("hand2", "episodes", "episode_000004_r1") == "hand2/episodes/episode_000004_r1"
    with pytest.raises(ValueError):
        fleet.episode_key("-x", "r", "b")
    assert fleet.policy_iteration("run/it12") == 12 and fleet.policy_iteration("x") is None


# -- collector: in-memory = read back from the bag -------------------------------------------------
def _odd_messages():
    """Episodes of every kind, plus hostile ordering: a duplicate step, steps recorded out of
    order, a log clock that jumps back, a policy change mid-episode, an aborted episode."""
    msgs = synth.run_messages([(1, 12, "truncated"), (2, 9, "terminal"), (3, 7, None), (4, 10, "truncated")])
    out = []
    for topic, t, data in msgs:
        if topic == "/task_state":
            m = deserialize_message(data, TaskState)
            if m.episode_id == 4 and m.step >= 5:
                m.policy_id = "it1"  # the executor switched policy mid-episode
                data = serialize_message(m)
            if m.episode_id == 1 and m.step == 4:
                out.append((topic, t, data))  # duplicate step
            if m.episode_id == 2 and m.step == 3:
                t -= 50_000_000  # log clock jumps back
        out.append((topic, t, data))
    # episode 1: steps 6 and 7 recorded in swapped order
    i6 = next(i for i, (tp, _, d) in enumerate(out) if tp == "/task_state"
              and deserialize_message(d, TaskState).episode_id == 1 and deserialize_message(d, TaskState).step == 6)
    i7 = next(i for i, (tp, _, d) in enumerate(out) if tp == "/task_state"
              and deserialize_message(d, TaskState).episode_id == 1 and deserialize_message(d, TaskState).step == 7)
    out[i6], out[i7] = (out[i7][0], out[i6][1], out[i7][2]), (out[i6][0], out[i7][1], out[i6][2])
    return out


def test_collector_in_memory_transitions_equal_the_bag_read_back(tmp_path):
    rec = EpisodeRecorder(tmp_path / "run", synth.TOPICS, "/task_state", latched_topics=("/policy",),
                          key_prefix="hand7/run")
    summaries = []
    for topic, t, data in _odd_messages():
        summaries += rec.on_message(topic, data, t)
    assert rec.close() is None
    assert [s.episode_id for s in summaries] == [1, 2, 3, 4]
    assert summaries[2].reason_text.startswith("aborted")
    for s in summaries:
        assert s.key == f"hand7/run/{Path(s.bag_path).name}" and s.task_states is not None
        live = training.recorded_episodes(s.bag_path, s.key, s.task_states)
        back = list(training.bag_episodes(s.bag_path))  # what dexrl learn reads, key from the bag
        assert [k for k, _, _ in back] == [k for k, _, _ in live] == [s.key]
        for (_, t1, x1), (_, t2, x2) in zip(live, back):
            for k in training.TRANSITION_KEYS:
                assert np.array_equal(t1[k], t2[k]), (s.episode_id, k)
            assert list(x1.policy_ids) == list(x2.policy_ids)
            assert x1.dropped == x2.dropped
    ep4 = training.recorded_episodes(summaries[3].bag_path, summaries[3].key, summaries[3].task_states)[0][2]
    assert set(ep4.policy_ids) == {"it0", "it1"}


def test_undecodable_task_state_means_read_back(tmp_path):
    rec = EpisodeRecorder(tmp_path / "run", synth.TOPICS, "/task_state", key_prefix="h/run")
    done, n_ts = [], 0
    for topic, t, data in synth.episode_messages(1, 6, "truncated"):
        done += rec.on_message(topic, data, t)
        n_ts += topic == "/task_state"
        if topic == "/task_state" and n_ts == 2:
            done += rec.on_message(topic, b"\x00\x01\x00\x00\xff", t + 1)  # kept in the bag, not decodable
    (s,) = done
    assert s.task_states is None and rec.stats["undecodable_task_state"] == 1


# -- learner: stale samples go to LSTD only ------------------------------------------------------
def _cfg():
    import yaml

    return yaml.safe_load(SMALL)["stabilisation"]["learner"]


def test_stale_samples_join_lstd_only():
    cur = training.LearnerSession(_cfg(), 1000, "run")
    ref = training.LearnerSession(_cfg(), 1000, "run", reps_samples="all")
    e1 = _episode(30, "h/r/e1", seed=1)
    for s in (cur, ref):
        s.add_episode(e1.key, e1.transitions, e1.policy_ids)
    assert cur.pi.n_pending == ref.pi.n_pending == 30
    e2 = _episode(20, "h/r/e2", pids=["run/it0"] * 10 + ["run/it9"] * 5 + ["other/it0"] * 5, seed=2)
    for s in (cur, ref):
        s.add_episode(e2.key, e2.transitions, e2.policy_ids)
    # LSTD saw all 50 samples in both; AC-REPS's batch lacks the 5 of another policy of this run
    assert cur.pi.n_samples == ref.pi.n_samples == 50
    assert cur.pi.n_pending == 45 and ref.pi.n_pending == 50 and cur.stale_samples == 5
    np.testing.assert_allclose(cur.pi.accumulator.A_train + cur.pi.accumulator.A_test,
                               ref.pi.accumulator.A_train + ref.pi.accumulator.A_test, rtol=1e-12, atol=1e-12)
    # iterating: after an iteration, samples of it0 are stale
    cur = training.LearnerSession(_cfg(), 40, "run")
    cur.add_episode(e1.key, e1.transitions, e1.policy_ids)
    cur.add_episode(e2.key, e2.transitions, e2.policy_ids)
    assert cur.iteration == 1 and cur.stale_samples == 5  # 45 >= 40: iterated
    e3 = _episode(40, "h/r/e3", seed=3)
    cur.add_episode(e3.key, e3.transitions, e3.policy_ids)
    assert cur.iteration == 1 and cur.pi.n_pending == 0 and cur.stale_samples == 45
    e4 = _episode(40, "h/r/e4", pids=["run/it1"] * 40, seed=4)
    assert cur.add_episode(e4.key, e4.transitions, e4.policy_ids) and cur.iteration == 2


def test_repeated_key_is_skipped_and_a_conflict_is_named(tmp_path):
    s = training.LearnerSession(_cfg(), 1000, "run")
    e = _episode(10, "hand1/r/e1")
    d = fleet.digest(e.transitions, e.policy_ids)
    s.add_episode(e.key, e.transitions, e.policy_ids, d)
    assert s.add_episode(e.key, e.transitions, e.policy_ids, d) == [] and s.skipped == 1
    other = _episode(10, "hand1/r/e1", seed=5)
    with pytest.raises(training.EpisodeConflict, match="hand1/r/e1 arrived again with other content"):
        s.add_episode(other.key, other.transitions, other.policy_ids, fleet.digest(other.transitions, other.policy_ids))
    s.save(tmp_path / "ck.npz")
    back = training.LearnerSession.load(tmp_path / "ck.npz")
    assert back.digests == {e.key: d} and back.reps_samples == "current" and back.consumed == [e.key]
    assert training.read_order(tmp_path / "ck.npz") == ([e.key], "run")


# -- dexrl learn --order ------------------------------------------------------------------------
def _two_hand_bags(tmp_path):
    """Two 'hosts', each a collector run folder of its own hand."""
    keys = []
    for h, eps in (("hand1", [(1, 25, "truncated"), (2, 20, "terminal"), (3, 25, "truncated")]),
                   ("hand2", [(1, 22, "truncated"), (2, 25, "truncated")])):
        rec = EpisodeRecorder(tmp_path / h / "episodes", synth.TOPICS, "/task_state", latched_topics=("/policy",),
                              key_prefix=f"{h}/episodes")
        for topic, t, data in synth.run_messages(eps, policy_id="run/it0"):
            keys += [s.key for s in rec.on_message(topic, data, t)]
        rec.close()
    return keys


def _live_checkpoint(tmp_path, spi, **cfg_over):
    """Bags of two hands and the checkpoint of a 'live' learner that used them interleaved, with
    samples_per_iteration ``spi`` (a node parameter, not the section's 40) and learner settings
    ``cfg_over`` (e.g. its seed)."""
    keys = _two_hand_bags(tmp_path)
    cfg = tmp_path / "learning.yaml"
    cfg.write_text(SMALL)
    order = [keys[3], keys[0], keys[4], keys[1], keys[2]]
    live = training.LearnerSession(dict(_cfg(), **cfg_over), spi, "run")
    by_key = {k: (tr, t) for k, tr, t in list(training.bag_episodes(tmp_path / "hand1"))
              + list(training.bag_episodes(tmp_path / "hand2"))}
    for k in order:
        tr, t = by_key[k]
        live.add_episode(k, tr, t.policy_ids, fleet.digest(tr, t.policy_ids))
    live.save(tmp_path / "live.npz")
    return live, cfg


def test_order_replays_the_learners_episode_order(tmp_path, capsys):
    live, cfg = _live_checkpoint(tmp_path, 40)  # the section's own samples_per_iteration
    order = live.consumed
    assert live.iteration >= 1
    code = dexrl(["learn", "--bags", str(tmp_path / "hand1"), str(tmp_path / "hand2"), "--config", str(cfg),
                  "--order", str(tmp_path / "live.npz"), "--checkpoint", str(tmp_path / "off.npz"),
                  "--policy-out", str(tmp_path / "off.json")])
    assert code == 0, capsys.readouterr().err
    off = training.LearnerSession.load(tmp_path / "off.npz")
    assert off.consumed == order and off.iteration == live.iteration
    np.testing.assert_allclose(off.policy.theta_mu, live.policy.theta_mu, rtol=0, atol=1e-12)
    assert off.policy.policy_id == live.policy.policy_id  # the learner's run id
    # bag order differs from the learner's: without --order the policy is another
    dexrl(["learn", "--bags", str(tmp_path / "hand1"), str(tmp_path / "hand2"), "--config", str(cfg),
           "--run-id", "run", "--checkpoint", str(tmp_path / "plain.npz")])
    plain = training.LearnerSession.load(tmp_path / "plain.npz")
    assert plain.consumed != order


def test_order_names_missing_and_changed_bags(tmp_path, capsys):
    keys = _two_hand_bags(tmp_path)
    cfg = tmp_path / "learning.yaml"
    cfg.write_text(SMALL)
    s = training.LearnerSession(_cfg(), 1000, "run")
    for k, tr, t in training.bag_episodes(tmp_path / "hand1"):
        s.add_episode(k, tr, t.policy_ids, fleet.digest(tr, t.policy_ids) if k != keys[1] else "0" * 16)
    for k, tr, t in training.bag_episodes(tmp_path / "hand2"):
        s.add_episode(k, tr, t.policy_ids)
    s.save(tmp_path / "ck.npz")
    assert dexrl(["learn", "--bags", str(tmp_path / "hand1"), "--config", str(cfg), "--order",
                  str(tmp_path / "ck.npz"), "--checkpoint", str(tmp_path / "o.npz")]) == 1
    err = capsys.readouterr().err
    assert "2 of the 5 episodes the learner used are in none of the bags" in err and keys[3] in err
    assert dexrl(["learn", "--bags", str(tmp_path / "hand1"), str(tmp_path / "hand2"), "--config", str(cfg),
                  "--order", str(tmp_path / "ck.npz"), "--checkpoint", str(tmp_path / "o.npz")]) == 1
    assert f"1 bag(s) differ from what the learner used, e.g. {keys[1]}" in capsys.readouterr().err


def test_a_bad_episode_is_refused_whole():
    s = training.LearnerSession(_cfg(), 1000, "run")
    good = _episode(10, "h/r/e1")
    s.add_episode(good.key, good.transitions, good.policy_ids)
    bad = _episode(10, "h/r/e2", pids=["run/it0"] * 5 + ["run/it7"] * 5)
    bad.transitions["s_next"][7, 1] = np.nan  # in the stale part: added after the current part
    n = s.pi.n_samples
    with pytest.raises(ValueError, match="h/r/e2: s_next has non-finite values"):
        s.add_episode(bad.key, bad.transitions, bad.policy_ids)
    assert s.pi.n_samples == n and not s.is_used(bad.key) and s.consumed == [good.key]


def test_blas_threads_are_set_at_run_time_and_restored():
    from dexrl_ros import blas

    before = blas.get_threads()
    assert before and all(n >= 1 for n in before)  # numpy's and scipy's OpenBLAS
    with blas.threads(1):
        assert set(blas.get_threads()) == {1}
        np.linalg.solve(np.eye(50) * 2.0, np.ones(50))  # BLAS still works
    assert blas.get_threads() == before
    around = blas.setup(0, 1)
    with around():
        assert set(blas.get_threads()) == {1}
    assert blas.get_threads() == before


# -- learner: values outside what an honest hand sends are refused before anything is added ------
@pytest.mark.parametrize("field, value, text", [
    ("a", 1e200, "a row 3 = [1e+200"),          # made every later iteration raise (sigma not finite)
    ("a", 1000.0, "a row 3 = [1000.0"),         # was learned from silently: tr(Sigma) 6e4
    ("a", -0.2, "outside the action bounds [-0.1, -0.1]..[0.1, 0.1]"),
    ("a_next", 5.0, "a_next row 3 = [5.0"),
    ("s", 1e6, "s row 3 = [1000000.0"),
    ("s_next", -1.5, "s_next row 3 = [-1.5"),
])
def test_out_of_range_episode_is_refused_naming_field_row_value(field, value, text):
    s = training.LearnerSession(_cfg(), 40, "run")
    good = _episode(30, "hand1/e/episode_000001", seed=1)
    s.add_episode(good.key, good.transitions, good.policy_ids)
    bad = _episode(15, "hand1/e/episode_000002", seed=2)
    bad.transitions[field][3, 0] = value
    ep = fleet_io.from_bytes(serialize_message(_msg(bad)), 10**6)  # the wire's decode lets it through
    n = s.pi.n_samples
    with pytest.raises(ValueError) as exc:
        s.add_episode(ep.key, ep.transitions, ep.policy_ids)
    assert text in str(exc.value) and "hand1/e/episode_000002" in str(exc.value)
    assert s.pi.n_samples == n and not s.is_used(ep.key) and s.iteration == 0
    for i in range(3, 6):  # the learner goes on: later episodes iterate
        e = _episode(30, f"hand2/e/episode_{i:06d}", pids=[s.policy.policy_id] * 30, seed=i)
        s.add_episode(e.key, e.transitions, e.policy_ids)
    assert s.iteration == 2 and np.isfinite(s.policy.trace_sigma()) and s.policy.trace_sigma() < 0.1


def test_actions_on_the_bounds_are_accepted():
    s = training.LearnerSession(_cfg(), 1000, "run")
    e = _episode(10, "hand1/e/episode_000001")
    e.transitions["a"][:, :] = 0.1 + 1e-12  # clipped by the executor, a rounding beyond
    e.transitions["a_next"][:, :] = -0.1
    e.transitions["s"][:, :] = 1.0
    s.add_episode(e.key, e.transitions, e.policy_ids)
    assert s.is_used(e.key)


def test_a_failed_iteration_keeps_nothing_of_its_episode(monkeypatch):
    eps = [_episode(30, f"hand1/e/episode_{i:06d}", seed=i) for i in range(1, 6)]
    ref = training.LearnerSession(_cfg(), 40, "run")
    for e in eps[:1] + eps[2:]:
        ref.add_episode(e.key, e.transitions, e.policy_ids)
    s = training.LearnerSession(_cfg(), 40, "run")
    s.add_episode(eps[0].key, eps[0].transitions, eps[0].policy_ids)
    real, calls = type(s.pi).iterate, []

    def failing(pi):
        calls.append(1)
        if len(calls) == 1:
            raise ValueError("sigma: contains NaN or infinite values")
        return real(pi)

    monkeypatch.setattr(type(s.pi), "iterate", failing)
    n, pending = s.pi.n_samples, s.n_pending
    with pytest.raises(training.IterationFailed, match="episode hand1/e/episode_000002: the policy-iteration step "
                       "it completed failed .*sigma: contains NaN.* not used"):
        s.add_episode(eps[1].key, eps[1].transitions, eps[1].policy_ids)
    assert (s.pi.n_samples, s.n_pending, s.iteration, s.consumed) == (n, pending, 0, [eps[0].key])
    for e in eps[2:]:  # not wedged: the next batch iterates, exactly as without that episode
        s.add_episode(e.key, e.transitions, e.policy_ids)
    assert s.iteration == ref.iteration >= 1 and s.consumed == ref.consumed and len(calls) == 1 + s.iteration
    np.testing.assert_array_equal(s.policy.theta_mu, ref.policy.theta_mu)


@pytest.mark.filterwarnings("ignore:overflow encountered:RuntimeWarning")  # the 1e200 row's features, on purpose
def test_a_checkpoint_holding_out_of_range_rows_is_refused(tmp_path, monkeypatch):
    s = training.LearnerSession(_cfg(), 1000, "run")
    bad = _episode(10, "hand1/e/episode_000001")
    bad.transitions["a"][4, 1] = 1e200
    monkeypatch.setattr(training, "check_ranges", lambda *a: None)  # a learner before the check
    s.add_episode(bad.key, bad.transitions, bad.policy_ids)
    s.save(tmp_path / "ck.npz")
    monkeypatch.undo()
    with pytest.raises(training.CheckpointError, match=r"ck.npz: its pending AC-REPS batch: a row 4 = \[.*1e\+200\]"):
        training.LearnerSession.load(tmp_path / "ck.npz")


def test_order_replays_with_the_checkpoints_samples_per_iteration_and_settings(tmp_path, capsys):
    live, cfg = _live_checkpoint(tmp_path, 25, seed=7, max_iterations=3)
    assert live.iteration >= 1
    code = dexrl(["learn", "--bags", str(tmp_path / "hand1"), str(tmp_path / "hand2"), "--config", str(cfg),
                  "--order", str(tmp_path / "live.npz"), "--checkpoint", str(tmp_path / "off.npz")])
    assert code == 0, capsys.readouterr().err
    off = training.LearnerSession.load(tmp_path / "off.npz")
    assert off.samples_per_iteration == 25 and off.iteration == live.iteration and off.pi.config == live.pi.config
    np.testing.assert_allclose(off.policy.theta_mu, live.policy.theta_mu, rtol=0, atol=1e-12)


@pytest.mark.parametrize("flags, text", [
    (["--samples-per-iteration", "40"], "--samples-per-iteration 40 differs from the checkpoint's "
     "samples_per_iteration 25"),
    (["--seed", "0"], "--seed 0 differs from the checkpoint's seed 7"),
    (["--max-iterations", "9"], "--max-iterations 9 differs from the checkpoint's max_iterations 3"),
    (["--run-id", "other"], "--run-id 'other' differs from the checkpoint's run id 'run'"),
    (["--reps-samples", "all"], "--reps-samples 'all' differs from the checkpoint's reps_samples 'current'"),
    (["--section", "stabilisation"], "learner setting gamma 0.7 differs from the checkpoint's 0.5"),
])
def test_order_refuses_flags_that_differ_from_the_checkpoint(tmp_path, capsys, flags, text):
    live, cfg = _live_checkpoint(tmp_path, 25, seed=7, max_iterations=3, gamma=0.5)
    code = dexrl(["learn", "--bags", str(tmp_path / "hand1"), str(tmp_path / "hand2"), "--config", str(cfg),
                  "--order", str(tmp_path / "live.npz"), "--checkpoint", str(tmp_path / "off.npz")] + flags)
    err = capsys.readouterr().err
    assert code == 2 and text in err and f"--order {tmp_path / 'live.npz'}" in err, err
    assert not (tmp_path / "off.npz").exists()


def test_long_hand_names_are_refused_not_cut():
    assert fleet.hand_name("/" + "h" * 63) == "h" * 63
    with pytest.raises(ValueError, match=r"hand name 'h{64}' \(from namespace '/h{64}'\): 64 characters, at most 63"):
        fleet.hand_name("/" + "h" * 64)  # cut to 63, '/hhh...h1' and '/hhh...h2' were one hand


@pytest.mark.parametrize("key", ["hand1/run/ep,1", "hand1/run/ep\n1", "hand1/run/ep\x1b[2J", "hand1/run/ep 1",
                                 "hand1/run/é"])
def test_keys_with_commas_or_control_characters_are_refused(key):
    m = _msg(_episode(5))
    m.key = key
    with pytest.raises(fleet.EpisodeSamplesError, match=f"key {re.escape(repr(key))}: 1..512 characters of"):
        fleet.decode(deserialize_message(serialize_message(m), EpisodeSamples))
    for ok in ("hand1/run/episode_000012_r1", "hand1/run/episode_000012#episode=3"):
        m.key = ok
        assert fleet.decode(m).key == ok


# -- learner: a fresh session's run id is its own -------------------------------------------------
def test_a_fresh_learner_does_not_take_an_earlier_learners_policies_for_its_own(tmp_path):
    assert training.unique_run_id("run", now=1_765_000_000, token=b"\x4f\x2a") == "run-t6u2ps4f2a"
    ids = {training.unique_run_id("run") for _ in range(50)}
    assert len(ids) == 50 and all(re.fullmatch(r"run-[0-9a-z]{6}[0-9a-f]{4}", i) for i in ids)
    # the earlier learner, and one started afresh (resume:=false) with the same run_id, as the node makes them
    old = training.LearnerSession(_cfg(), 40, training.unique_run_id("run"), run_base="run")
    new = training.LearnerSession(_cfg(), 40, training.unique_run_id("run"), run_base="run")
    for s, seeds in ((old, (0, 1)), (new, (2, 3))):
        for i in seeds:
            e = _episode(20, f"hand1/episodes/episode_{i:06d}", seed=i)
            s.add_episode(e.key, e.transitions, e.policy_ids)
    assert old.iteration == new.iteration == 1 and old.policy.policy_id != new.policy.policy_id
    # an episode a hand drew under the old learner's it1, still in a collector's history: LSTD only
    stale = _episode(20, "hand1/episodes/episode_000099", pids=[old.policy.policy_id] * 20, seed=99)
    new.add_episode(stale.key, stale.transitions, stale.policy_ids)
    assert new.stale_samples == 20 and new.n_pending == 0
    mine = _episode(20, "hand1/episodes/episode_000100", pids=[new.policy.policy_id] * 20, seed=100)
    new.add_episode(mine.key, mine.transitions, mine.policy_ids)
    assert new.n_pending == 20 and new.stale_samples == 20
    # another run's ids (a bag of other software, another run_id) are of unknown provenance: current
    other = _episode(20, "hand1/episodes/episode_000101", pids=["lab7/it1"] * 20, seed=101)
    new.add_episode(other.key, other.transitions, other.policy_ids)
    assert new.iteration == 2 and new.stale_samples == 20
    # the run id and its lineage are the checkpoint's on resume, and what dexrl learn --order replays with
    new.save(tmp_path / "ck.npz")
    back = training.LearnerSession.load(tmp_path / "ck.npz")
    assert (back.run_id, back.run_base, back.policy.policy_id) == (new.run_id, "run", new.policy.policy_id)
    assert training.read_order(tmp_path / "ck.npz")[1] == new.run_id


def test_resume_names_the_settings_the_checkpoint_overrides():
    s = training.LearnerSession(dict(_cfg(), seed=3), 40, "run-t1bigg4f2a")
    assert training.ignored_on_resume(s, dict(_cfg(), seed=3), 40, "run", "current") == []
    got = training.ignored_on_resume(s, dict(_cfg(), seed=5, gamma=0.9), 25, "other", "all")
    assert got == ["samples_per_iteration 25 (checkpoint: 40)", "reps_samples 'all' (checkpoint: 'current')",
                   "run_id 'other' (checkpoint: 'run-t1bigg4f2a')", "gamma 0.9 (checkpoint: 0.7)",
                   "seed 5 (checkpoint: 3)"]
