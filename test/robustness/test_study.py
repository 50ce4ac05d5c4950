"""The robustness study's pieces (dexrl_ros.robustness): the calibration claim of the oscillation
measure, the held-out conditions lying outside the training ranges, the result cells and verdicts,
the commands. The full study is no test (docs/results.md, `dexrl robustness`)."""

import json

import numpy as np

from dexrl_ros import oscillation, robustness
from dexrl_ros.cli import build_parser, main
from dexrl_ros.evaluate import load_policy
from dexrl_ros.sim.config import latency_periods, load_config
from dexrl_ros.sim.dynamics import write_randomised_config


def test_calibration_high_gain_oscillates_damped_does_not():
    cal = robustness.calibrate(4)
    hg, dp = cal["high_gain"], cal["damped"]
    assert hg["oscillating"] == 4 and dp["oscillating"] == 0
    assert hg["rms_hp_min"] > oscillation.THRESHOLD_RMS > dp["rms_hp_max"]
    assert hg["sign_changes_per_s"] > 10 * max(dp["sign_changes_per_s"], 0.5)


def test_held_out_conditions_lie_outside_the_training_ranges():
    cfg = load_config()
    r = cfg["randomise"]
    c = robustness.CONDITIONS
    assert c["stick_slip"]["mujoco"]["joint_friction"] > r["joint_friction"][1]
    assert c["stick_slip"]["mujoco"]["joint_friction_static"] > r["joint_friction_static"][1]
    assert latency_periods(cfg, c["latency_30ms"]["command_latency"]) > latency_periods(cfg, r["command_latency"][1])
    assert c["gains_2x"]["mujoco"]["kp"] / cfg["mujoco"]["kp"] > r["gain_scale"][1]
    assert c["pdc_lag"]["biotac"]["pdc_tau"] > r["pdc_tau"][1]
    combined = load_config(c["combined"])
    for part in ("stick_slip", "latency_30ms", "gains_2x", "pdc_lag"):
        one = load_config(c[part])
        for sec in ("mujoco", "biotac"):
            for k, v in one[sec].items():
                if v != cfg[sec][k]:
                    assert combined[sec][k] == v, (part, k)
    assert combined["command_latency"] == 0.03
    for over in c.values():
        assert not load_config(over)["randomise"]["enabled"]


def test_cells_and_verdicts_of_an_evaluation():
    policy = load_policy("random")
    conds = {k: robustness.CONDITIONS[k] for k in ("nominal", "latency_30ms")}
    rows = robustness.evaluate_policies({"randomised": policy, "kinematic": policy}, 2, conds)
    res = {p: {c: robustness.cell(r) for c, r in row.items()} for p, row in rows.items()}
    json.loads(json.dumps(res))  # one JSON object
    for row in res.values():
        for cell in row.values():
            assert {"terminations", "oscillating", "reward", "abs_p", "episodes", "estops"} <= set(cell)
            assert cell["episodes"] == 2 and 0 <= cell["terminations"] <= 2
    # the same episodes for every policy: same policy, same numbers
    assert res["randomised"] == res["kinematic"]
    v = robustness.verdicts(res)
    assert set(v["randomised_holds"]) == set(conds)
    # (the initial policy's mean action is zero: it just holds the start grip)
    bad = any(c["terminations"] or c["oscillating"] for c in res["kinematic"].values())
    assert bad == bool(v["kinematic_fails_on"])


def test_verdict_rules():
    ok = {"terminations": 0, "oscillating": 0, "abs_p": 0.05}
    res = {"randomised": {"a": ok, "b": dict(ok, abs_p=0.2), "c": dict(ok, oscillating=1)},
           "kinematic": {"a": ok, "b": dict(ok, terminations=3)}}
    v = robustness.verdicts(res)
    assert v == {"randomised_holds": {"a": True, "b": False, "c": False}, "kinematic_fails_on": ["b"]}


def test_commands_are_registered(tmp_path):
    parser = build_parser()
    a = parser.parse_args(["robustness", "--quick", "--seed", "3"])
    assert a.quick and a.seed == 3 and a.func is robustness._cmd
    d = parser.parse_args(["demo", "--randomise"])
    assert d.randomise
    # the config dexrl demo --randomise hands to the driver
    path = write_randomised_config(tmp_path / "sim_randomised.yaml")
    cfg = load_config(path)
    assert cfg["randomise"]["enabled"]
    base = load_config()
    base["randomise"]["enabled"] = True
    assert cfg == base


def test_evaluate_command_sets_dynamics(capsys):
    code = main(["evaluate", "--policy", "random", "--backend", "mujoco", "--episodes", "1",
                 "--set", "command_latency=0.03", "--set", "mujoco.kp=20"])
    out = capsys.readouterr().out
    assert code == 0 and "oscillating" in out and "rms_hp" in out
    assert main(["evaluate", "--policy", "random", "--episodes", "1", "--set", "command_latency=0.015"]) == 2
    assert "whole number of control periods" in capsys.readouterr().err


def test_evaluate_records_the_episode_dynamics():
    from dexrl_ros.evaluate import evaluate

    row = evaluate(load_policy("random"), "mujoco", episodes=2, seed=3, keep_episodes=True,
                   sim_config={"randomise": {"enabled": True}})[0]
    recs = row["episode_records"]
    assert recs[0]["dynamics"] != recs[1]["dynamics"]
    assert all(np.isfinite(r["reward"]) for r in recs)


def test_train_policy_takes_the_batch_size_it_is_given():
    # the variants of docs/results.md ("more samples per iteration") go through this argument: an
    # iteration must come after the given number of samples, not config/learning.yaml's 2000
    calls = []

    def count(state, prev):
        calls.append(1)
        return state

    _, hist = robustness.train_policy("kinematic", {}, seed=5, max_iterations=1, samples_per_iteration=150,
                                      state_transform=count)
    assert len(hist) == 1
    # one call per reset and per step: >= 150 steps in >= 2 episodes, far below the default 2000
    assert 150 + 2 <= len(calls) < 600
