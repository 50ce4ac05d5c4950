import argparse
import csv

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
