"""A restarted executor may reuse episode ids: the recorder never merges two episodes into one
bag, never drops the new one, never overwrites a finished bag."""

import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE))
import synth  # noqa: E402

from dexrl_ros.bags.recorder import EpisodeRecorder  # noqa: E402
from dexrl_ros.bags.transitions import transitions_from_bag  # noqa: E402


def _feed(rec, msgs):
    out = []
    for topic, t, data in msgs:
        out += rec.on_message(topic, data, t)
    return out


def test_reused_ids_get_bags_of_their_own(tmp_path):
    rec = EpisodeRecorder(tmp_path, synth.TOPICS, "/task_state")
    s1 = _feed(rec, synth.episode_messages(3, 10, "truncated"))
    # the same id again, finished (restart after the episode was closed)
    s2 = _feed(rec, synth.episode_messages(3, 8, "terminal", t0_ns=1_800_000_000_000_000_000))
    # the same id again while open: the first run of it has no end when the second starts
    s3 = _feed(rec, synth.episode_messages(4, 5, None, t0_ns=1_900_000_000_000_000_000))
    s3 += _feed(rec, synth.episode_messages(4, 6, "truncated", t0_ns=1_950_000_000_000_000_000))
    paths = [Path(s.bag_path).name for s in s1 + s2 + s3]
    assert paths == ["episode_000003", "episode_000003_r1", "episode_000004", "episode_000004_r1"]
    assert [s.steps for s in s1 + s2 + s3] == [10, 8, 5, 6], "no episode merged into another"
    assert rec.stats["reused_episode_id"] == 2
    for s, n in zip(s1 + s2 + s3, (9, 7, 4, 5)):
        assert len(transitions_from_bag(s.bag_path)) == n


def test_restarted_recorder_records_the_history_it_missed_once(tmp_path):
    """A collector killed during episode 2 and restarted: the executor's TRANSIENT_LOCAL history
    repeats episodes 1 and 2 and then 3 (run while no collector was up). Episode 1 is on disk
    already and is not recorded twice; 2 (open at the crash) and 3 are recorded whole."""
    first = EpisodeRecorder(tmp_path, synth.TOPICS, "/task_state")
    ep1 = synth.episode_messages(1, 10, "truncated")
    ep2 = synth.episode_messages(2, 10, "truncated", t0_ns=1_800_000_000_000_000_000)
    ep3 = synth.episode_messages(3, 7, "terminal", t0_ns=1_900_000_000_000_000_000)
    assert [s.episode_id for s in _feed(first, ep1 + ep2[:9])] == [1]  # killed with episode 2 open
    second = EpisodeRecorder(tmp_path, synth.TOPICS, "/task_state")
    assert second.on_disk_at_start == {1: tmp_path / "episode_000001"}
    done = _feed(second, ep1 + ep2 + ep3)  # the history, oldest first
    assert [(s.episode_id, s.steps, Path(s.bag_path).name) for s in done] == [
        (2, 10, "episode_000002"), (3, 7, "episode_000003")]
    n_task_states_ep1 = sum(1 for topic, _, _ in ep1 if topic == "/task_state")
    assert second.stats["already_on_disk"] == n_task_states_ep1
    assert len(transitions_from_bag(done[0].bag_path)) == 9
    # the crashed recorder's unfinished bag of episode 2 is kept aside, never deleted
    assert sorted(p.name for p in tmp_path.iterdir()) == [".episode_000002.crashed1.partial", "episode_000001",
                                                          "episode_000002", "episode_000003"]
    assert any((tmp_path / ".episode_000002.crashed1.partial").rglob("*.mcap"))
