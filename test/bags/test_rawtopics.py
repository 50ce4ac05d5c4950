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


def _expected(eid, n, end, cfg):
    """The executor's samples (dexrl_ros.execution convention) written out from the task
    functions: r_k = eq 4.2 on s_{k+1} with a_k's cost; a terminal s_T gets r_{T-1} - cost."""
    states = []
    for k in range(n):
        pdc = np.array([2080 + k + 10 * i for i in range(4)], float)
        if k == n - 1 and end == "terminal":
            pdc = np.array([2400 + 10 * i for i in range(4)], float)
        p = task.pressure_from_pdc(pdc, cfg)
        dx = synth.state_of(eid, k)[0][0] * 0.01
        _, s = task.task_state(dx, task.avg_pressure(p), cfg["task"]["dx_desired"], cfg)
        code = task.termination_from_signals(p, np.array([(0.1, 0.01 * i, 0.05) for i in range(4)]), dx, cfg)
        states.append((s, np.array(synth.state_of(eid, k)[1]), code))
    rows = []
    last = n - 1 if end == "terminal" else n - 2  # truncated: the last transition has no a'
    for k in range(last):
        s, a, _ = states[k]
        s2, a2, code2 = states[k + 1]
        r = task.reward(s2, a, cfg)
        term = code2 != task.NONE
        rows.append((s, a, r - cfg["task"]["terminal_cost"] if term else r, s2, np.zeros(2) if term else a2, term))
    return rows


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
    rows = _expected(0, 15, "terminal", cfg) + _expected(1, 12, "truncated", cfg)
    assert len(rows) == len(t)
    for i, (s, a, r, s2, a2, term) in enumerate(rows):
        np.testing.assert_allclose(t.s[i], s, rtol=0, atol=1e-12)
        np.testing.assert_allclose(t.a[i], a, rtol=0, atol=1e-12)
        assert t.r[i] == pytest.approx(r, abs=1e-12)
        np.testing.assert_allclose(t.s_next[i], s2, rtol=0, atol=1e-12)
        np.testing.assert_allclose(t.a_next[i], a2, rtol=0, atol=1e-12)
        assert t.terminal[i] == term
    assert t.terminal.sum() == 1 and t.terminal[13] and t.r[13] < -cfg["task"]["terminal_cost"]
    assert any("stamps" in w for w in report.warnings) == zero_seq


def test_raw_rebuild_equals_the_executors_task_states(tmp_path):
    """Drive the executor's EpisodeRunner over synthetic frames, record what it publishes
    (task states, commands) next to the frames, and compare: the raw-topic rebuild gives the
    same transitions as the recorded task states (except the truncated episode's last one,
    whose a' only the task state carries)."""
    from dexrl_ros.execution import EpisodeRunner, Observation

    cfg = load_config()

    class Wobble:
        policy_id = "wobble"

        def sample(self, s, rng=None):
            return np.array([[0.05 * np.sin(7 * s[0, 0]), -0.02 + 0.01 * s[0, 1]]])

        def mean(self, s):
            return self.sample(s)

    msgs = []
    ends = {}
    for eid, n_frames, blow_up in ((0, 12, True), (1, 9, False)):
        runner = EpisodeRunner(cfg, episode_steps=7, explore=False)
        runner.set_policy(Wobble())
        runner.start_episode(eid)
        for k in range(n_frames):
            t = 1_700_000_000_000_000_000 + eid * 10**9 + k * 10**7
            seq = 1000 * eid + k
            pdc = 2400 if (blow_up and k == 5) else 2090 + 3 * k
            dx = 0.002 * np.sin(k + eid)
            msgs.append(("/tactile", t, synth.serialize_message(synth.tactile(seq, t, pdc))))
            msgs.append(("/fingertips", t + 1, synth.serialize_message(synth.fingertips(seq, t, dx=dx))))
            out = runner.on_frame(Observation(seq=seq, pdc=np.array([pdc + 10 * i for i in range(4)], float),
                                              tips=np.array([(0.1, 0.01 * i, 0.05) for i in range(4)]), dx=dx))
            for smp in out.samples:
                m = synth.task_state(eid, smp.step, t + 2, None, "wobble", smp.seq, state=list(smp.state),
                                     reward=smp.reward)
                m.action = list(smp.action)
                m.terminal, m.truncated, m.reason = smp.terminal, smp.truncated, smp.reason
                msgs.append(("/task_state", t + 2, synth.serialize_message(m)))
            if out.action is not None:
                cmd = synth.command(eid, runner.step - 1, seq, t, out.action)
                msgs.append(("/command", t + 3, synth.serialize_message(cmd)))
            if out.episode_over:
                ends[eid] = "terminal" if out.samples[-1].terminal else "truncated"
                break
    assert ends == {0: "terminal", 1: "truncated"}
    recorded = transitions_from_bag(synth.write_plain_mcap(tmp_path / "graph.mcap", msgs))
    raw = transitions_from_bag(synth.write_plain_mcap(tmp_path / "raw.mcap",
                                                      [m for m in msgs if m[0] != "/task_state"]))
    keep = np.ones(len(recorded), bool)
    keep[-1] = False  # the truncated episode's last transition (a' only in the task state)
    assert len(raw) == len(recorded) - 1 == 5 + 6
    for k in ("s", "a", "r", "s_next", "a_next", "terminal"):
        np.testing.assert_allclose(getattr(raw, k), getattr(recorded, k)[keep], rtol=0, atol=1e-12, err_msg=k)
