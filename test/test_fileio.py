"""The atomic writer and the executor's episode-id record (no ROS)."""

import json
import os

import pytest

from dexrl_ros.fileio import EpisodeIdError, EpisodeIdRecord, write_atomic


def test_write_atomic_replaces_and_leaves_no_temporaries(tmp_path):
    p = tmp_path / "sub" / "f.bin"
    write_atomic(p, b"one")
    write_atomic(p, b"two")
    assert p.read_bytes() == b"two"
    assert os.listdir(p.parent) == ["f.bin"]


def test_write_atomic_keeps_the_old_file_when_writing_fails(tmp_path, monkeypatch):
    p = tmp_path / "f.bin"
    write_atomic(p, b"old")

    def boom(fd):
        raise OSError("disk full")

    monkeypatch.setattr(os, "fsync", boom)
    with pytest.raises(OSError, match="disk full"):
        write_atomic(p, b"new")
    assert p.read_bytes() == b"old"
    assert os.listdir(tmp_path) == ["f.bin"]


def test_episode_id_record_continues_across_instances(tmp_path):
    p = tmp_path / "ids.json"
    r = EpisodeIdRecord(p)
    assert r.last == 0 and not p.exists()
    r.store(5)
    r.store(3)  # never goes back
    assert json.loads(p.read_text()) == {"last_episode_id": 5}
    assert EpisodeIdRecord(p).last == 5


def test_episode_id_record_without_a_file_keeps_nothing(tmp_path):
    r = EpisodeIdRecord("")
    r.store(7)
    assert r.last == 7 and r.path is None


@pytest.mark.parametrize("text, fault", [
    ("{not json", "unreadable"),
    ('{"last_episode_id": "7"}', "'7'"),
    ('{"last_episode_id": 4294967296}', "4294967296"),
    ('{"last_episode_id": true}', "True"),
    ("[1]", "None"),
])
def test_episode_id_record_names_a_bad_file(tmp_path, text, fault):
    p = tmp_path / "ids.json"
    p.write_text(text)
    with pytest.raises(EpisodeIdError) as e:
        EpisodeIdRecord(p)
    assert str(p) in str(e.value) and fault in str(e.value) and "delete" in str(e.value)
    assert p.read_text() == text


def test_episode_id_beyond_uint32_is_refused(tmp_path):
    with pytest.raises(EpisodeIdError, match="uint32"):
        EpisodeIdRecord(tmp_path / "ids.json").store(2**32)
