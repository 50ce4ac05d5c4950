import argparse
import csv

import numpy as np
import pytest
import yaml

from dexrl_ros.experiments import commands
from dexrl_ros.learning.config import DEFAULT_PATH


def parse(argv):
    parser = argparse.ArgumentParser(prog="dexrl")
    commands.register(parser.add_subparsers(dest="command"))
    return parser.parse_args(argv)


def small_config(tmp_path):
    with open(DEFAULT_PATH) as f:
        d = yaml.safe_load(f)
    d["toy_lstd_data_size"]["validation_size"] = 2000
    d["toy_lstd_data_size"]["eval_episodes"] = 10
    d["toy_policy_iteration"]["eval_episodes"] = 3
    path = tmp_path / "learning.yaml"
    path.write_text(yaml.safe_dump(d))
    return str(path)


def test_policy_iteration_command_writes_csv_and_png(tmp_path):
    out = tmp_path / "pi"
    args = parse(["experiment", "policy-iteration", "--seed", "1", "--repetitions", "2", "--out", str(out),
                  "--iterations", "3", "--config", small_config(tmp_path), "--no-progress"])
    assert args.func(args) == 0
    rows = list(csv.DictReader(open(out / "policy_iteration.csv")))
    assert len(rows) == 2 * 2 * 4  # repetitions x methods x (initial + 3 iterations)
    assert {r["method"] for r in rows} == {"acreps", "epsilon_greedy"}
    assert (out / "policy_iteration.png").stat().st_size > 1000


def test_lstd_data_size_command_writes_csv_and_png(tmp_path):
    out = tmp_path / "ls"
    args = parse(["experiment", "lstd-data-size", "--repetitions", "1", "--out", str(out), "--sizes", "50", "200",
                  "--config", small_config(tmp_path), "--no-progress"])
    assert args.func(args) == 0
    rows = list(csv.DictReader(open(out / "lstd_data_size.csv")))
    assert len(rows) == 2 * 2 * 2  # noise levels x sizes x methods
    assert (out / "lstd_data_size_noise0.png").exists() and (out / "lstd_data_size_noise1.png").exists()


def test_bad_repetitions_is_rejected(tmp_path, capsys):
    args = parse(["experiment", "policy-iteration", "--repetitions", "0", "--out", str(tmp_path)])
    assert args.func(args) == 2
    assert "--repetitions" in capsys.readouterr().err


def _rows(values_by_rep, method="acreps"):
    return [{"repetition": rep, "method": method, "iteration": it, "n_samples": 30 * it, "eval_reward": v,
             "eval_reward_mean": v, "batch_reward": v, "trace_sigma": 1.0 / (it + 1), "kl": 0.1, "lam": 1e-6}
            for rep, vals in values_by_rep.items() for it, v in enumerate(vals)]


def test_summary_carries_an_early_converged_run_forward():
    from dexrl_ros.experiments.policy_iteration import FINAL_WINDOW, summarise

    # run 0 converged after 2 iterations with a poor policy; run 1 went on to iteration 7
    rows = _rows({0: [-0.2, -0.1, -0.09], 1: [-0.2, -0.05, -0.03, -0.02, -0.02, -0.01, -0.01, -0.01]})
    c = summarise(rows)["acreps"]
    assert c["iterations"] == list(range(8)) and c["converged_early"] == 1
    assert c["eval_reward"][-1] == pytest.approx((-0.09 - 0.01) / 2)  # not -0.01 (run 1 alone)
    assert c["trace_sigma"][-1] == pytest.approx((1 / 3 + 1 / 8) / 2)
    rows = _rows({0: [-0.2, -0.1, -0.09], 1: [-0.2, -0.05, -0.03, -0.02]}, method="epsilon_greedy")
    for r in rows:
        r["trace_sigma"] = 0.04 if r["iteration"] == 0 else float("nan")  # no Sigma after iteration 0
    eg = summarise(rows)["epsilon_greedy"]
    assert eg["trace_sigma"][0] == pytest.approx(0.04) and np.isnan(eg["trace_sigma"][1:]).all()
    per_rep = c["final_reward"]["per_repetition"]
    assert per_rep[0] == pytest.approx(-0.09)
    assert per_rep[1] == pytest.approx(np.mean([-0.02, -0.02, -0.01, -0.01, -0.01][-FINAL_WINDOW:]))


def test_compare_pairs_runs_by_repetition(tmp_path, capsys):
    from dexrl_ros.experiments import write_csv
    from dexrl_ros.experiments.policy_iteration import FIELDS, compare

    base = {rep: [-0.2] + [-0.02 - 0.01 * rep] * 6 for rep in range(4)}
    other = {rep: [-0.2] + [-0.03 - 0.01 * rep] * 6 for rep in range(4)}  # 0.01 worse in every run
    for name, vals in (("a", base), ("b", other)):
        (tmp_path / name).mkdir()
        write_csv(_rows(vals), tmp_path / name / "policy_iteration.csv", FIELDS)
    res = compare([str(tmp_path / "a"), str(tmp_path / "b")])
    assert res[0]["diff"] is None and res[1]["repetitions"] == 4
    assert res[1]["diff"] == pytest.approx(-0.01) and res[1]["diff_se"] == pytest.approx(0.0, abs=1e-12)
    assert res[1]["se"] > 0.004  # the unpaired spread is much larger than the paired one
    args = parse(["experiment", "compare", str(tmp_path / "a"), str(tmp_path / "b")])
    assert args.func(args) == 0
    assert res[1]["worse"] == 4 and res[1]["paired"] == 4 and res[1]["median"] == pytest.approx(-0.045)
    assert "diff -0.0100 +- 0.0000, worse in 4 of 4" in capsys.readouterr().out
    args = parse(["experiment", "compare", str(tmp_path / "a"), str(tmp_path / "b"), "--plot", str(tmp_path / "c.png"),
                  "--labels", "base", "worse"])
    assert args.func(args) == 0 and (tmp_path / "c.png").stat().st_size > 1000
    args = parse(["experiment", "compare", str(tmp_path / "a"), str(tmp_path / "b"), "--labels", "one"])
    assert args.func(args) == 2 and "--labels" in capsys.readouterr().err
    args = parse(["experiment", "compare", str(tmp_path / "a"), str(tmp_path / "missing")])
    assert args.func(args) == 2 and "missing" in capsys.readouterr().err


def test_one_method_and_overrides_reach_the_learner(tmp_path, capsys):
    import json

    out = tmp_path / "pi"
    args = parse(["experiment", "policy-iteration", "--repetitions", "1", "--out", str(out), "--iterations", "2",
                  "--methods", "acreps", "--ridge", "1e-8", "--lambda-fixed", "1e-7",
                  "--config", small_config(tmp_path), "--no-progress"])
    assert args.func(args) == 0
    rows = list(csv.DictReader(open(out / "policy_iteration.csv")))
    assert {r["method"] for r in rows} == {"acreps"} and {float(r["lam"]) for r in rows[1:]} == {1e-7}
    summary = json.loads((out / "policy_iteration_summary.json").read_text())
    assert summary["settings"]["learner_overrides"] == {"max_iterations": 2, "ridge": 1e-8, "lambda_fixed": 1e-7}
    args = parse(["experiment", "policy-iteration", "--repetitions", "1", "--out", str(out), "--ridge", "-1"])
    assert args.func(args) == 2 and "ridge" in capsys.readouterr().err
