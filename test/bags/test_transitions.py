"""Transition extraction: exactly the fixed contract on synthetic episodes."""

import math
import sys
from pathlib import Path

import numpy as np
import pytest

from dexrl_ros.bags.recorder import EpisodeRecorder
from dexrl_ros.bags.transitions import episode_transitions, transitions_from_bag, transitions_from_task_states

sys.path.insert(0, str(Path(__file__).resolve().parent))
import synth  # noqa: E402


def _episode(eid, n, end, **kw):
    return [synth.task_state(eid, k, 1_000_000 * k, end if k == n - 1 else None, **kw) for k in range(n)]


def _expected(eid, n, end):
    """The contract written out directly."""
    rows = []
    for i in range(n - 1):
        s, a = synth.state_of(eid, i)
        s2, a2 = synth.state_of(eid, i + 1)
        term = end == "terminal" and i + 1 == n - 1
        r = synth.TERMINAL_COST if term else synth.reward_of(s, a)
        rows.append((s, a, r, s2, [0.0, 0.0] if term else a2, term))
    return rows


@pytest.mark.parametrize("end", ["terminal", "truncated", None])
def test_contract(end):
    n = 12
    t = episode_transitions(_episode(3, n, end, policy_id="pX"))
    exp = _expected(3, n, end)
    assert len(t) == n - 1 == len(exp)
    assert t.s.shape == (n - 1, 3) and t.a.shape == (n - 1, 2) and t.r.shape == (n - 1,)
    assert t.s_next.shape == (n - 1, 3) and t.a_next.shape == (n - 1, 2) and t.terminal.dtype == bool
    for i, (s, a, r, s2, a2, term) in enumerate(exp):
        np.testing.assert_array_equal(t.s[i], s)
        np.testing.assert_array_equal(t.a[i], a)
        assert t.r[i] == r
        np.testing.assert_array_equal(t.s_next[i], s2)
        np.testing.assert_array_equal(t.a_next[i], a2)
        assert t.terminal[i] == term
    assert t.terminal.sum() == (1 if end == "terminal" else 0)
    if end == "terminal":
        assert t.r[-1] == synth.TERMINAL_COST and t.terminal[-1] and not t.a_next[-1].any()
    assert list(t.steps) == list(range(n - 1)) and set(t.policy_ids) == {"pX"} and set(t.episode_ids) == {3}
    assert not t.dropped
    assert t.episodes[0].end == (end or "none") and t.episodes[0].transitions == n - 1


def test_terminal_first_and_single_state_give_nothing():
    assert len(episode_transitions(_episode(0, 1, "terminal"))) == 0
    assert len(episode_transitions(_episode(0, 1, "truncated"))) == 0


def test_bad_data_is_dropped_and_counted():
    ep = _episode(1, 10, "truncated")
    ep[4].state = [math.nan, 0.0, 0.0]  # kills transitions 3->4 and 4->5
    del ep[7]  # gap 6 -> 8: transition 6->7 and 7->8 missing; pair (6, 8) dropped as a gap
    ep.insert(2, synth.task_state(1, 2, 5))  # duplicate of step 2
    ep[0], ep[1] = ep[1], ep[0]  # recorded out of order: re-sorted
    extra = synth.task_state(1, 10, 99)  # after the truncated end
    t = episode_transitions(ep + [extra])
    assert list(t.steps) == [0, 1, 2, 5, 8]
    assert t.dropped == {"nan": 2, "gap": 1, "duplicate_step": 1, "after_end": 1}
    assert any("out of step order" in w for w in t.warnings)
    assert any("jumps from 6 to 8" in w for w in t.warnings)


def test_nan_action_of_terminal_successor_is_fine():
    ep = _episode(2, 4, "terminal")
    ep[-1].action = [math.nan, math.nan]
    t = episode_transitions(ep)
    assert len(t) == 3 and t.terminal[-1] and not t.dropped


def test_episodes_grouped_and_bag_roundtrip(tmp_path):
    ep_a, ep_b = _episode(5, 6, "terminal"), _episode(6, 8, "truncated")
    direct = transitions_from_task_states(ep_a + ep_b)
    assert len(direct) == 5 + 7 and list(direct.episode_ids) == [5] * 5 + [6] * 7
    rec = EpisodeRecorder(tmp_path / "run", synth.TOPICS, "/task_state")
    for k, m in enumerate(ep_a + ep_b):
        rec.on_message("/task_state", synth.serialize_message(m), 1000 + k)
    # per bag (what the live learner does on each announcement) == the whole run (offline)
    per_bag = [transitions_from_bag(tmp_path / "run" / f"episode_00000{i}") for i in (5, 6)]
    whole = transitions_from_bag(tmp_path / "run")
    for k in ("s", "a", "r", "s_next", "a_next", "terminal"):
        np.testing.assert_array_equal(getattr(whole, k), np.concatenate([getattr(p, k) for p in per_bag]))
        np.testing.assert_array_equal(getattr(whole, k), getattr(direct, k))
    assert not whole.warnings and not whole.dropped


def test_fast_path_for_collector_bags_equals_the_general_reader(monkeypatch):
    """The learner's mcap fast path gives exactly what the rosbags path gives."""
    from dexrl_ros.bags import transitions as T

    ref = Path(__file__).resolve().parent.parent / "data" / "reference_run"
    bags = sorted(ref.glob("episode_*"))
    assert bags
    fast = [T._fast_episode_bag(b, "task_state") for b in bags]
    assert all(f is not None for f in fast), "collector bags take the fast path"
    monkeypatch.setattr(T, "_fast_episode_bag", lambda *a: None)
    for f, b in zip(fast, bags):
        g = T.transitions_from_bag(b)
        for x, y in zip(f.arrays(), g.arrays()):
            assert np.array_equal(x, y)
        assert list(f.policy_ids) == list(g.policy_ids) and f.dropped == g.dropped
        assert [(e.source, e.episode_return, e.end) for e in f.episodes] == \
               [(e.source, e.episode_return, e.end) for e in g.episodes]
