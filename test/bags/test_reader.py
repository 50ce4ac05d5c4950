"""Reading bags: reference bag, crash safety, truncated .mcap, sqlite3, unknown types, NaN,
missing topics, and `dexrl bag info`."""

import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dexrl_ros.bags.reader import Bag, BagError, Report, find_bags, open_bags
from dexrl_ros.bags.transitions import transitions_from_bag
from dexrl_ros.bags.writer import write_bag
from dexrl_ros.cli import main as dexrl

HERE = Path(__file__).resolve().parent
ROOT = HERE.parents[1]
REFERENCE = ROOT / "test" / "data" / "reference_run"
sys.path.insert(0, str(HERE))
import synth  # noqa: E402


def _same(t1, t2):
    for k in ("s", "a", "r", "s_next", "a_next", "terminal"):
        np.testing.assert_array_equal(getattr(t1, k), getattr(t2, k), err_msg=k)


def test_reference_bag_info(capsys):
    assert dexrl(["bag", "info", str(REFERENCE)]) == 0
    out = capsys.readouterr().out
    assert "bags: 2   episodes: 2   samples (transitions): 48" in out
    lines = [ln.split() for ln in out.splitlines()]
    assert ["/task_state", "50", "dexrl_msgs/msg/TaskState"] in lines
    assert ["/tactile", "50", "dexrl_msgs/msg/BioTacArray"] in lines
    assert ["/command", "48", "dexrl_msgs/msg/FingertipCommand"] in lines
    assert ["0", "30", "29", "-54.9561", "terminal", "over_pressure", "it0"] in lines
    assert ["1", "20", "19", "-1.6291", "truncated", "timeout", "it0"] in lines
    assert "e-stops (safety monitor): 1" in out and "over_pressure: index.pdc = 3900 (limit 3800)" in out
    assert "warnings" not in out


def test_reference_bag_is_small_and_generated():
    size = sum(f.stat().st_size for f in REFERENCE.rglob("*") if f.is_file())
    assert size < 200_000
    assert (ROOT / "test" / "data" / "make_reference_bag.py").is_file()


def test_crash_loses_only_the_open_episode(tmp_path):
    script = f"""
import os, signal, sys
sys.path.insert(0, {str(HERE)!r})
import synth
from dexrl_ros.bags.recorder import EpisodeRecorder
rec = EpisodeRecorder({str(tmp_path / 'run')!r}, synth.TOPICS, "/task_state")
msgs = synth.run_messages([(0, 20, "terminal"), (1, 15, "truncated"), (2, 30, None)])
for i, (topic, t, data) in enumerate(msgs):
    rec.on_message(topic, data, t)
    if i == len(msgs) - 40:
        os.kill(os.getpid(), signal.SIGKILL)   # crash in the middle of episode 2
"""
    proc = subprocess.run([sys.executable, "-c", script], capture_output=True, text=True, timeout=60)
    assert proc.returncode == -9, proc.stderr
    run = tmp_path / "run"
    assert sorted(p.name for p in run.iterdir()) == [".episode_000002.partial", "episode_000000", "episode_000001"]
    report = Report()
    bags = find_bags(run, report)
    assert [b.name for b in bags] == ["episode_000000", "episode_000001"]
    assert any(".episode_000002.partial" in w and "ignored" in w for w in report.warnings)
    t = transitions_from_bag(run)
    assert len(t) == 19 + 14 and t.terminal.sum() == 1 and not t.dropped
    assert [e.episode_id for e in t.episodes] == [0, 1]


def test_truncated_mcap_yields_complete_episodes(tmp_path, capsys):
    msgs = synth.run_messages([(0, 30, "terminal"), (1, 30, "truncated"), (2, 30, "truncated")])
    full = synth.write_plain_mcap(tmp_path / "full.mcap", msgs)
    whole = transitions_from_bag(full)
    assert len(whole) == 29 * 3 and not whole.warnings
    # cut the file in the middle of episode 2's data (as a crash of the recorder would)
    data = full.read_bytes()
    cut_dir = tmp_path / "crashed"
    cut_dir.mkdir()
    cut = cut_dir / "crashed_0.mcap"  # a ros2 bag record folder whose metadata.yaml was never written
    cut.write_bytes(data[: int(len(data) * 0.8)])
    report = Report()
    t = transitions_from_bag(cut_dir, report=report)
    assert [e.episode_id for e in t.episodes if e.transitions] == [0, 1]
    _same(t, _first(whole, 58))
    assert t.dropped["incomplete_episode"] > 0 and t.dropped["truncated_file"] == 1
    assert any(str(cut) in w and "truncated" in w for w in t.warnings), t.warnings
    # the CLI: no traceback, the warning names the file
    assert dexrl(["bag", "info", str(cut)]) == 0
    out = capsys.readouterr().out
    assert "salvaged" in out and "truncated or corrupt .mcap" in out and str(cut) in out


def _first(t, n):
    from dexrl_ros.bags.transitions import Transitions

    return Transitions(*(getattr(t, k)[:n] for k in ("s", "a", "r", "s_next", "a_next", "terminal", "policy_ids",
                                                      "episode_ids", "steps")))


def test_sqlite3_storage_reads(tmp_path):
    msgs = synth.run_messages([(0, 12, "terminal"), (1, 9, "truncated")])
    db = write_bag(tmp_path / "old_bag", msgs, synth.TOPICS, storage="sqlite3")
    mc = write_bag(tmp_path / "new_bag", msgs, synth.TOPICS, storage="mcap")
    assert list(db.glob("*.db3")) and list(mc.glob("*.mcap"))
    with Bag(db) as bag:
        assert bag.storage == "sqlite3"
        assert bag.topics["/task_state"].count == 21 and bag.topics["/tactile"].count == 21
    t_db, t_mc = transitions_from_bag(db), transitions_from_bag(mc)
    assert len(t_db) == 11 + 8
    _same(t_db, t_mc)
    # the bare .db3 file too
    _same(transitions_from_bag(next(db.glob("*.db3"))), t_mc)


def test_unknown_type_nan_and_missing_topic(tmp_path, capsys):
    msgs = synth.run_messages([(0, 10, "truncated")])
    bad = synth.task_state(0, 4, 0)
    bad.reward = float("nan")
    msgs = [m if not (m[0] == "/task_state" and _step(m) == 4)
            else (m[0], m[1], synth.serialize_message(bad)) for m in msgs]
    msgs.append(("/mystery", msgs[-1][1] + 1, b"\x00\x01\x00\x00\x01\x02\x03\x04"))
    path = synth.write_plain_mcap(tmp_path / "odd.mcap", msgs,
                                  extra_schemas={"/mystery": ("mystery_msgs/msg/Thing", "")})
    report = Report()
    t = transitions_from_bag(path, report=report)
    # NaN reward at step 4: 4->5 is lost; 3->4 stands (a successor's reward is not used)
    assert len(t) == 9 - 1 and t.dropped["nan"] == 1
    assert any("mystery_msgs/msg/Thing" in w and "unknown message type" in w and str(path) in w
               for w in report.warnings), report.warnings
    assert any("NaN" in w for w in report.warnings)
    # missing task_state (and no raw rebuild possible: only joint states)
    only_js = synth.write_plain_mcap(tmp_path / "js.mcap", [m for m in msgs if m[0] == "/joint_states"])
    r2 = Report()
    t2 = transitions_from_bag(only_js, report=r2)
    assert len(t2) == 0 and any(str(only_js) in w for w in r2.warnings)
    assert dexrl(["bag", "info", str(path)]) == 0
    out = capsys.readouterr().out
    assert "dropped:" in out and "nan 1" in out and "unknown message type" in out


def _step(m):
    from dexrl_ros.bags.types import typestore

    return typestore().deserialize_cdr(m[2], "dexrl_msgs/msg/TaskState").step


def test_no_bag_is_a_clear_error(tmp_path, capsys):
    (tmp_path / "empty").mkdir()
    with pytest.raises(BagError, match="no bags found"):
        open_bags(tmp_path / "empty")
    (tmp_path / "junk.mcap").write_bytes(b"not an mcap at all")
    assert dexrl(["bag", "info", str(tmp_path / "nothing")]) == 1
    assert dexrl(["bag", "info", str(tmp_path / "junk.mcap")]) == 1
    err = capsys.readouterr().err
    assert "nothing: no such file or folder" in err
    assert "junk.mcap: not a readable MCAP file (InvalidMagic" in err and "Traceback" not in err


def test_bag_plot(tmp_path, capsys):
    out = tmp_path / "ep1.png"
    assert dexrl(["bag", "plot", str(REFERENCE), "--episode", "1", "--out", str(out)]) == 0
    assert out.read_bytes()[:8] == b"\x89PNG\r\n\x1a\n" and out.stat().st_size > 20_000
    assert dexrl(["bag", "plot", str(REFERENCE), "--episode", "7", "--out", str(tmp_path / "x.png")]) == 1
    assert "no episode 7 found" in capsys.readouterr().err
    assert not (tmp_path / "x.png").exists()


def test_task_state_of_another_definition(tmp_path, capsys):
    """A bag whose 'TaskState' has a different (old) definition: dropped as malformed, no crash."""
    import struct

    msgs = [("/task_state", 1000 + k, b"\x00\x01\x00\x00" + struct.pack("<II", 3, k)) for k in range(5)]
    path = synth.write_plain_mcap(tmp_path / "old.mcap", msgs, topics={},
                                  extra_schemas={"/task_state": ("dexrl_msgs/msg/TaskState",
                                                                  "uint32 episode_id\nuint32 step\n")})
    t = transitions_from_bag(path)
    assert len(t) == 0 and t.dropped["malformed"] == 5
    assert any("without the TaskState fields" in w for w in t.warnings)
    assert dexrl(["bag", "info", str(path)]) == 0
    assert "malformed 5" in capsys.readouterr().out
