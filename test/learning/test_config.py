import copy

import pytest
import yaml

from dexrl_ros.learning.config import DEFAULT_PATH, learner_config, load_config, validate_config


def test_default_config_loads_with_thesis_values():
    cfg = load_config()
    pi = cfg["toy_policy_iteration"]
    assert pi["learner"]["state_grid"] == [3, 3] and pi["learner"]["bandwidth"] == 3.0
    assert pi["learner"]["gamma"] == 0.7 and pi["learner"]["kl_bound"] == 0.1
    assert pi["samples_per_iteration"] == 30 and pi["steps_per_episode"] == 5 and pi["eval_steps"] == 50
    ds = cfg["toy_lstd_data_size"]
    assert ds["state_grid"] + ds["action_grid"] == [5, 5, 5] and ds["validation_size"] == 100000
    st = cfg["stabilisation"]
    assert st["learner"]["state_grid"] == [5, 5, 3] and st["learner"]["action_grid"] == [3, 3]
    assert st["samples_per_iteration"] == 2000 and st["steps_per_episode"] == 100


@pytest.mark.parametrize("key,where", [("W_s", "task.w_state"), ("W_a", "task.w_action")])
def test_stabilisation_reward_weights_are_sim_yaml_s(key, where):
    """The chapter-4 reward is computed from sim.yaml's weights; learning.yaml must not pretend
    to set them (an edit there would change nothing), and the error says where they live."""
    with open(DEFAULT_PATH) as f:
        d = yaml.safe_load(f)
    assert key not in d["stabilisation"]
    d["stabilisation"][key] = 1.0
    with pytest.raises(ValueError, match=rf"stabilisation\.{key}: .*sim\.yaml's {where}"):
        validate_config(d)
    # the toy system's own reward (eq 2.2) keeps its W_s / W_a: they are read there
    assert "W_s" in load_config()["toy_policy_iteration"]


@pytest.mark.parametrize("path,value,match", [
    (("toy_policy_iteration", "learner", "gamma"), 1.5, "learner.gamma"),
    (("toy_policy_iteration", "learner", "kl_bound"), 0.0, "kl_bound"),
    (("toy_policy_iteration", "learner", "state_grid"), [3, "x"], r"state_grid\[1\]"),
    (("toy_policy_iteration", "learner", "improvement"), "softmax", "improvement"),
    (("toy_policy_iteration", "samples_per_iteration"), 2.5, "samples_per_iteration"),
    (("toy_lstd_data_size", "noise_variances"), [-1.0], "noise_variances"),
    (("stabilisation", "learner", "lambda_log10_bounds"), [4.0, -6.0], "lambda_log10_bounds"),
    (("stabilisation", "learner", "action_upper"), [0.1], "action_grid"),
])
def test_bad_values_are_named(path, value, match):
    with open(DEFAULT_PATH) as f:
        d = yaml.safe_load(f)
    node = d
    for p in path[:-1]:
        node = node[p]
    node[path[-1]] = value
    with pytest.raises(ValueError, match=match):
        validate_config(d)


def test_unknown_and_missing_keys():
    with open(DEFAULT_PATH) as f:
        d = yaml.safe_load(f)
    bad = copy.deepcopy(d)
    bad["toy_policy_iteration"]["learner"]["gama"] = 0.7
    with pytest.raises(ValueError, match="gama"):
        validate_config(bad)
    bad = copy.deepcopy(d)
    del bad["toy_lstd_data_size"]["train_sizes"]
    with pytest.raises(ValueError, match="train_sizes"):
        validate_config(bad)
    with pytest.raises(ValueError, match="foo"):
        validate_config({"foo": {}})
    cfg = learner_config({"state_lower": [0], "state_upper": [1], "state_grid": [3],
                          "action_lower": [-1], "action_upper": [1], "action_grid": [3]})
    assert cfg["gamma"] == 0.7 and cfg["regularisation"] == "fixed"
