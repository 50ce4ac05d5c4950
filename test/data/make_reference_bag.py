"""Generate test/data/reference_run/: a small run folder of two episode bags as the
sample_collector writes them (all graph topics, each with the QoS profile the collector
subscribes with as its offered_qos_profiles; episode 0 ends terminal with an over-pressure
e-stop, episode 1 truncated by its length). Run from the repository root:

    .venv/bin/python test/data/make_reference_bag.py
"""

import shutil
import sys
from pathlib import Path

HERE = Path(__file__).resolve().parent
sys.path.insert(0, str(HERE.parent / "bags"))

import synth  # noqa: E402

from dexrl_ros.bags.recorder import EpisodeRecorder  # noqa: E402
from dexrl_ros.nodes.common import QOS_LATCHED, QOS_SAMPLES, QOS_STREAM  # noqa: E402

OUT = HERE / "reference_run"
EPISODES = ((0, 30, "terminal"), (1, 20, "truncated"))
LATCHED = ("/policy", "/safety/status")
#: as the sample_collector subscribes: latched state, the transient_local task states, the stream
QOS = {t: QOS_LATCHED if t in LATCHED else QOS_SAMPLES if t == "/task_state" else QOS_STREAM for t in synth.TOPICS}


def main():
    if OUT.exists():
        shutil.rmtree(OUT)
    rec = EpisodeRecorder(OUT, synth.TOPICS, "/task_state", latched_topics=LATCHED,
                          custom_data={"dexrl.run": "reference_run"}, qos=QOS)
    msgs = []
    for k, (eid, steps, end) in enumerate(EPISODES):
        msgs += synth.episode_messages(eid, steps, end, t0_ns=1_700_000_000_000_000_000 + k * 1_000_000_000,
                                       policy_id="it0", with_latched=k == 0, estop=end == "terminal")
    for topic, t, data in msgs:
        for s in rec.on_message(topic, data, t):
            print(f"episode {s.episode_id}: {s.steps} steps, return {s.episode_return:.4f}, {s.reason_text}")
    size = sum(f.stat().st_size for f in OUT.rglob("*") if f.is_file())
    print(f"wrote {OUT} ({size} bytes)")


if __name__ == "__main__":
    main()
