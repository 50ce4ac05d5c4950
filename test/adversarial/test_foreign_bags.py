"""Bags written by another tool (issue 11, observations 8 and 9): raw topics only, CDR encoded by
hand here (not rclpy, not the project's writer or simulator), written with the ``mcap`` writer
and with rosbags' own Writer (sqlite3). Bad frames end their episode exactly as the executor ends
it; a bad bag is reported by file and reason and never discards the good ones; a truncated bag's
cut last episode is not used."""

import math
import struct
from pathlib import Path

import numpy as np
import pytest

from dexrl_ros.bags.reader import Report
from dexrl_ros.bags.transitions import transitions_from_bag

MSG = Path(__file__).resolve().parents[2] / "msg_defs" / "msg"
NAMES = ["index", "middle", "ring", "thumb"]
T0 = 1_700_000_000_000_000_000
TYPES = {"/tactile": "dexrl_msgs/msg/BioTacArray", "/fingertips": "dexrl_msgs/msg/FingertipState",
         "/command": "dexrl_msgs/msg/FingertipCommand"}


class CDR:
    """A little-endian CDR encoder (XCDR1 with the 4-byte encapsulation header)."""

    def __init__(self):
        self.b = bytearray(b"\x00\x01\x00\x00")

    def _align(self, n):
        while (len(self.b) - 4) % n:
            self.b.append(0)

    def u8(self, v):
        self.b += struct.pack("<B", v)

    def u16(self, v):
        self._align(2)
        self.b += struct.pack("<H", v)

    def u32(self, v):
        self._align(4)
        self.b += struct.pack("<I", v)

    def i32(self, v):
        self._align(4)
        self.b += struct.pack("<i", v)

    def u64(self, v):
        self._align(8)
        self.b += struct.pack("<Q", v)

    def f64(self, v):
        self._align(8)
        self.b += struct.pack("<d", v)

    def string(self, s):
        data = s.encode() + b"\x00"
        self.u32(len(data))
        self.b += data

    def header(self, t_ns):
        self.i32(t_ns // 1_000_000_000)
        self.u32(t_ns % 1_000_000_000)
        self.string("palm")


def tactile(seq, t, pdc, names=NAMES):
    c = CDR()
    c.header(t)
    c.u64(seq)
    c.u32(len(names))
    for n in names:
        c.string(n)
    c.u32(len(names))
    for i, n in enumerate(names):
        c.string(n)
        for v in (pdc + 10 * i, 2500, 2000):
            c.u16(v)
        for v in [2048] * 22 + [3000] * 19:
            c.u16(v)
        c.f64(1.0)
    return bytes(c.b)


def fingertips(seq, t, dx, x=0.1, names=NAMES):
    c = CDR()
    c.header(t)
    c.u64(seq)
    c.u32(len(names))
    for n in names:
        c.string(n)
    c.u32(len(names))
    for i in range(len(names)):
        for v in (x, 0.01 * i, 0.05):
            c.f64(v)
    for v in (dx, 0.0, 0.04):
        c.f64(v)
    return bytes(c.b)


def command(eid, step, seq, t, a):
    c = CDR()
    c.header(t)
    c.u64(seq)
    c.u32(eid)
    c.u32(step)
    c.u8(0)
    c.f64(a[0])
    c.f64(a[1])
    c.f64(0.0)
    c.f64(0.0)
    return bytes(c.b)


def episode(eid, n, t0, bad=None):
    """Raw topics of one episode of n commands (frame n follows the last command); ``bad`` =
    (step, kind) puts a bad frame at that step: 'nan', 'pdc65535', 'names'."""
    out = []
    for k in range(n + 1):
        t = t0 + k * 10_000_000
        seq = 10_000 * eid + k
        pdc, dx, names = 2090 + k, 0.002 * math.sin(k + eid), NAMES
        tips_names = NAMES
        if bad and bad[0] == k:
            if bad[1] == "nan":
                dx = math.nan
            elif bad[1] == "pdc65535":
                pdc = 65535 - 30
            else:
                names = ["Index", "middle", "ring", "thumb"]
        out.append(("/tactile", t, tactile(seq, t, pdc, names)))
        out.append(("/fingertips", t + 1000, fingertips(seq, t, dx, names=tips_names)))
        if k < n:
            out.append(("/command", t + 2000, command(eid, k, seq, t, (0.01 * math.cos(k), -0.005))))
    return out


def write_mcap(path, msgs, chunk_size=2048):
    from mcap.writer import CompressionType, Writer

    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=CompressionType.NONE)
        w.start(profile="ros2", library="foreign-test")
        ids = {}
        from dexrl_ros.bags.types import msgdef  # the interface definitions (with their dependencies)

        for topic, msgtype in TYPES.items():
            text = msgdef(msgtype)[0]
            sid = w.register_schema(name=msgtype, encoding="ros2msg", data=text.encode())
            ids[topic] = w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid)
        for i, (topic, t, data) in enumerate(msgs):
            w.add_message(ids[topic], log_time=t, publish_time=t, data=data, sequence=i)
        w.finish()
    return path


def write_sqlite(folder, msgs):
    from rosbags.rosbag2 import StoragePlugin, Writer

    from dexrl_ros.bags.types import typestore

    store = typestore()
    with Writer(folder, version=8, storage_plugin=StoragePlugin.SQLITE3) as w:
        conns = {topic: w.add_connection(topic, msgtype, typestore=store) for topic, msgtype in TYPES.items()}
        for topic, t, data in msgs:
            w.write(conns[topic], t, data)
    return folder


def executor_reference(msgs):
    """What the executor's own logic publishes from the same frames and actions (the expectation)."""
    from types import SimpleNamespace

    from dexrl_ros.bags.episodes import episode_transitions
    from dexrl_ros.bags.types import typestore
    from dexrl_ros.execution import EpisodeRunner
    from dexrl_ros.sim.config import load_config

    store = typestore()
    dec = [(topic, store.deserialize_cdr(data, TYPES[topic])) for topic, _, data in msgs]
    tac = {int(m.seq): m for tp, m in dec if tp == "/tactile"}
    tips = {int(m.seq): m for tp, m in dec if tp == "/fingertips"}
    cmds = [m for tp, m in dec if tp == "/command"]
    by_ep = {}
    for c in cmds:
        by_ep.setdefault(int(c.episode_id), []).append(c)
    parts = []
    for eid, cs in by_ep.items():
        class P:
            policy_id = ""
            action = np.zeros(2)

            def sample(self, s, rng):
                return self.action[None]

            def mean(self, s):
                return self.action[None]

        r = EpisodeRunner(load_config(), episode_steps=len(cs), explore=False)
        p = P()
        r.set_policy(p)
        r.start_episode(eid)
        samples = []
        for k, c in enumerate(cs + [None]):
            seq = int(c.seq) if c is not None else int(cs[-1].seq) + 1
            p.action = np.asarray(c.delta, float) if c is not None else np.full(2, np.nan)
            out = r.on_messages(tac[seq], tips[seq])
            samples += out.samples
            if out.episode_over:
                break
        if samples and samples[-1].truncated and not np.all(np.isfinite(samples[-1].action)):
            samples = samples[:-1]
            if samples:
                samples[-1].truncated = True
        parts.append(episode_transitions([SimpleNamespace(**{**vars(s), "header": None}) for s in samples]))
    return parts


@pytest.mark.parametrize("bad", [None, (3, "nan"), (4, "pdc65535"), (2, "names")])
def test_foreign_raw_bag_gives_the_executors_transitions(tmp_path, bad):
    msgs = episode(0, 12, T0, bad) + episode(1, 8, T0 + 10**9)
    report = Report()
    t = transitions_from_bag(write_mcap(tmp_path / "foreign.mcap", msgs), report=report)
    ref = episode_transitions_concat(executor_reference(msgs))
    for k in ("s", "a", "r", "s_next", "a_next", "terminal"):
        np.testing.assert_allclose(getattr(t, k), getattr(ref, k), rtol=0, atol=1e-12, err_msg=k)
    assert np.all(np.isfinite(t.s)) and np.all(np.isfinite(t.r))
    if bad is not None:
        assert len([i for i in t.episode_ids if i == 0]) < bad[0], "the bad frame ended its episode"
        assert any("foreign.mcap" in w and "bad sensor frame" in w or "episode 0" in w for w in report.warnings), \
            report.warnings
        assert not t.terminal[t.episode_ids == 0].any(), "pdc 65535 is not learned as an over-pressure end"
    assert len([i for i in t.episode_ids if i == 1]) == 7, "the good episode is whole"


def episode_transitions_concat(parts):
    from dexrl_ros.bags.episodes import Transitions

    return Transitions.concat(parts)


def test_a_bad_bag_never_discards_the_good_ones(tmp_path):
    run = tmp_path / "run"
    for sub in "abc":
        (run / sub).mkdir(parents=True)
    write_mcap(run / "a" / "a_good.mcap", episode(0, 10, T0))
    write_mcap(run / "b" / "b_nan.mcap", episode(1, 10, T0, (3, "nan")))
    (run / "c" / "c_garbage.mcap").write_bytes(b"\x89MCAP0\r\n" + b"\x01" * 300)
    write_sqlite(run / "d_sqlite", episode(2, 10, T0))
    report = Report()
    t = transitions_from_bag(run, report=report)
    assert set(t.episode_ids.tolist()) >= {0, 2}, report.warnings
    assert any("c_garbage.mcap" in w for w in report.warnings), report.warnings
    assert any("b_nan.mcap" in w for w in report.warnings), report.warnings
    assert np.all(np.isfinite(t.s)) and np.all(np.isfinite(t.r))


def test_truncated_raw_bag_drops_its_cut_last_episode(tmp_path):
    path = write_mcap(tmp_path / "whole.mcap", episode(0, 10, T0) + episode(1, 30, T0 + 10**9), chunk_size=1024)
    data = path.read_bytes()
    cut = tmp_path / "cut.mcap"
    cut.write_bytes(data[: int(len(data) * 0.8)])
    report = Report()
    t = transitions_from_bag(cut, report=report)
    assert set(t.episode_ids.tolist()) == {0}, (set(t.episode_ids.tolist()), report.warnings)
    assert report.dropped["incomplete_episode"] > 0
    assert any("cut by the truncated file" in w for w in report.warnings)
