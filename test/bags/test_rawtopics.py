"""Raw-topic rebuild: a bag without task_state (as `ros2 bag record` on a real hand makes it)
gives the transitions the task functions define."""

import sys
from pathlib import Path

import numpy as np
import pytest

from dexrl_ros.bags.reader import Report
from dexrl_ros.bags.transitions import transitions_from_bag
from dexrl_ros.sim import task
from dexrl_ros.sim.config import load_config

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import synth  # noqa: E402


def _expected_states(eid, n, end, cfg):
    """s_k, a_k, r_k, terminal_k straight from the task functions and the synth signals."""
    out = []
    for k in range(n):
        last = k == n - 1
        pdc = np.array([2080 + k + 10 * i for i in range(4)], float)
        if last and end == "terminal":
            pdc = np.array([2400 + 10 * i for i in range(4)], float)
        p = task.pressure_from_pdc(pdc, cfg)
        s_raw, _ = synth.state_of(eid, k)
        dx = s_raw[0] * 0.01
        _, s = task.task_state(dx, task.avg_pressure(p), cfg["task"]["dx_desired"], cfg)
        a = np.array(synth.state_of(eid, k)[1])
        code = task.termination_from_signals(p, np.array([(0.1, 0.01 * i, 0.05) for i in range(4)]), dx, cfg)
        if code:
            out.append((s, np.zeros(2), task.terminal_reward(task.reward(s, np.zeros(2), cfg), code, cfg), True))
        else:
            out.append((s, a, task.reward(s, a, cfg), False))
    return out


@pytest.mark.parametrize("zero_seq", [False, True])
def test_rebuild_from_raw_topics(tmp_path, zero_seq):
    cfg = load_config()
    msgs = [m for m in synth.run_messages([(0, 15, "terminal"), (1, 12, "truncated")]) if m[0] != "/task_state"]
    if zero_seq:  # no frame counters: align by header stamps
        from dexrl_ros.bags.types import typestore

        ts = typestore()
        out = []
        for topic, t, data in msgs:
            if topic in ("/tactile", "/fingertips", "/command"):
                m = ts.deserialize_cdr(data, synth.TOPICS[topic])
                m.seq = 0
                data = bytes(ts.serialize_cdr(m, synth.TOPICS[topic]))
            out.append((topic, t, data))
        msgs = out
    path = synth.write_plain_mcap(tmp_path / "raw.mcap", msgs)
    report = Report()
    t = transitions_from_bag(path, report=report)
    # the truncated episode's last transition has no a' on the raw topics: dropped
    assert len(t) == 14 + 10, report.warnings
    assert report.dropped["no_next_action"] == 1
    assert [e.end for e in t.episodes] == ["terminal", "truncated"]
    rows = []
    for eid, n, end in ((0, 15, "terminal"), (1, 12, "truncated")):
        st = _expected_states(eid, n, end, cfg)
        for i in range(n - 1 if end == "terminal" else n - 2):
            s, a, r, _ = st[i]
            s2, a2, r2, term2 = st[i + 1]
            rows.append((s, a, r2 if term2 else r, s2, a2, term2))
    for i, (s, a, r, s2, a2, term) in enumerate(rows):
        np.testing.assert_allclose(t.s[i], s, rtol=0, atol=1e-12)
        np.testing.assert_allclose(t.a[i], a, rtol=0, atol=1e-12)
        assert t.r[i] == pytest.approx(r, abs=1e-12)
        np.testing.assert_allclose(t.s_next[i], s2, rtol=0, atol=1e-12)
        np.testing.assert_allclose(t.a_next[i], a2, rtol=0, atol=1e-12)
        assert t.terminal[i] == term
    assert t.terminal.sum() == 1 and t.r[13] < -cfg["task"]["terminal_cost"] + 1e-9
    assert any("stamps" in w for w in report.warnings) == zero_seq
