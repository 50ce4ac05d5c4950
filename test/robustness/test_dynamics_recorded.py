"""Domain randomisation is recorded in each episode's bag, end to end through real processes: a
hand_driver with a randomising sim config publishes the drawn dynamics (hand/dynamics) after
every reset, the sample_collector writes it into the episode's bag, and the `dexrl bag info`
command shows it. The values are checked against an independent draw of the pure code."""

import subprocess
import sys
from pathlib import Path

import pytest
import yaml

from dexrl_msgs.msg import HandDynamics, TaskState
from dexrl_msgs.srv import ResetEpisode

ROOT = Path(__file__).resolve().parents[2]
sys.path.insert(0, str(ROOT / "test"))
sys.path.insert(0, str(ROOT / "test" / "bags"))
import synth  # noqa: E402
from graph_util import NodeProcess, Probe  # noqa: E402

from dexrl_ros.bags.reader import Bag, Report  # noqa: E402
from dexrl_ros.nodes.common import QOS_LATCHED, QOS_SAMPLES, SRV_HAND_RESET  # noqa: E402
from dexrl_ros.sim import dynamics as dyn  # noqa: E402
from dexrl_ros.sim.config import load_config  # noqa: E402

pytestmark = pytest.mark.timeout(120)

SIM = {"randomise": {"enabled": True}, "object": {"width_range": [0.025, 0.035]}}


def _episode(probe, pub, eid, steps, end):
    for k in range(steps):
        m = synth.task_state(eid, k, 1_700_000_000_000_000_000 + (eid * 100 + k) * 10_000_000,
                             end=end if k == steps - 1 else None)
        pub.publish(m)
        probe.spin_for(0.005)


def test_randomised_dynamics_are_in_every_bag_and_in_bag_info(rclpy_context, ros_env, tmp_path):
    sim_yaml = tmp_path / "sim_randomised.yaml"
    sim_yaml.write_text(yaml.safe_dump(SIM))
    driver = NodeProcess("hand_driver", ros_env, tmp_path, "hand_driver.yaml",
                         {"sim_config": str(sim_yaml), "require_monitor": False, "seed": 3})
    collector = NodeProcess("sample_collector", ros_env, tmp_path, "sample_collector.yaml",
                            {"output_dir": str(tmp_path), "run_name": "run1"})
    probe = Probe(rclpy_context, "dynamics_probe")
    try:
        got = probe.subscribe(HandDynamics, dyn.TOPIC, QOS_LATCHED)
        pub = probe.node.create_publisher(TaskState, "task_state", QOS_SAMPLES)
        probe.wait_for(lambda: pub.get_subscription_count() > 0, 40, "the collector's task_state reader")
        probe.wait_for(lambda: probe.node.count_subscribers(dyn.TOPIC) > 0, 20, "the collector's hand/dynamics reader")
        sent = {}
        for eid, seed, end in ((1, 11, "truncated"), (2, 12, "terminal")):
            resp = probe.call(ResetEpisode, SRV_HAND_RESET, ResetEpisode.Request(episode_id=eid, seed=seed), 20)
            assert resp.success, resp.message
            probe.wait_for(lambda: any(m.episode_id == eid for _, m in got), 10, f"hand/dynamics of episode {eid}")
            msg = [m for _, m in got if m.episode_id == eid][-1]
            sent[eid] = (dyn.from_message(msg), resp)
            # the collector's reader has it too before the episode opens (0.3 s was too short once
            # at load average 8-11 on the 2-core machine: episode 1's bag had no hand/dynamics)
            probe.spin_for(1.0)
            _episode(probe, pub, eid, 6, end)
        probe.wait_for(lambda: (tmp_path / "run1" / "episode_000002").is_dir(), 20, "episode 2's bag")
    finally:
        probe.close()
        assert collector.stop() == 0, collector.output()
        driver.stop()

    cfg = load_config(SIM)
    for eid, seed in ((1, 11), (2, 12)):
        values, resp = sent[eid]
        # what the driver drew is what the pure code draws for that reset seed
        expected = dict(dyn.draw(cfg, dyn.episode_rng(seed, None)), object_width=resp.object_width)
        assert values == expected
        assert values["kp"] != cfg["mujoco"]["kp"] and 0.025 <= values["object_width"] <= 0.035
        report = Report()
        with Bag(tmp_path / "run1" / f"episode_{eid:06d}", report) as bag:
            recs = [r.msg for r in bag.records(["/hand/dynamics"])]
            assert recs, f"episode {eid}: no hand/dynamics in its bag"
            own = [m for m in recs if m.episode_id == eid]
            assert own and dyn.from_message(own[-1]) == values
            assert own[-1].randomised and own[-1].backend == "mujoco" and own[-1].units[0] == "N m/rad"
        assert report.warnings == []
    assert sent[1][0] != sent[2][0]

    out = subprocess.run([str(ROOT / ".venv/bin/dexrl"), "bag", "info", str(tmp_path / "run1")],
                         capture_output=True, text=True, timeout=60)
    assert out.returncode == 0, out.stderr
    text = out.stdout
    assert "hand dynamics per episode (hand/dynamics):" in text, text
    for eid in (1, 2):
        line = next(ln for ln in text.splitlines() if ln.strip().startswith(f"{eid} randomised:"))
        v = sent[eid][0]
        assert f"kp = {v['kp']:.6g} N m/rad" in line and f"command_latency = {v['command_latency']:.6g} s" in line
        assert f"object_mass = {v['object_mass']:.6g} kg" in line


def test_bag_info_without_dynamics_says_nothing_of_them(tmp_path):
    """Bags from before the topic existed (the reference run) show no dynamics section."""
    from dexrl_ros.bags.info import bag_info, format_info

    info = bag_info(ROOT / "test" / "data" / "reference_run")
    assert info["episodes"] and all(e["dynamics"] is None for e in info["episodes"])
    assert "hand dynamics" not in format_info(info)
