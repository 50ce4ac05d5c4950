"""Loading and validating the learning hyper-parameters (config/learning.yaml).

``load_config(path=None)`` returns the validated sections; ``learner_config(d)`` fills the defaults
of a :class:`~dexrl_ros.learning.iteration.PolicyIteration` config. Any unknown key, wrong type or
out-of-range value raises ValueError naming the key.

``path=None`` reads the package's shipped config/learning.yaml, found by
:func:`dexrl_ros.resources.config_file` (the ament index, or the source tree of an editable
install), so it works the same from a source checkout and from a colcon install space.
"""

from __future__ import annotations

import copy
import math

import yaml


def default_path():
    """The shipped config/learning.yaml (FileNotFoundError naming where it looked)."""
    from dexrl_ros.resources import config_file

    return str(config_file("learning.yaml"))


def __getattr__(name):  # DEFAULT_PATH, looked up when asked for (not at import)
    if name == "DEFAULT_PATH":
        return default_path()
    raise AttributeError(f"module {__name__!r} has no attribute {name!r}")


def _num(kind, lo=None, hi=None, lo_open=False, hi_open=False):
    def check(key, v):
        if kind is int:
            ok = isinstance(v, int) and not isinstance(v, bool)
        else:
            ok = isinstance(v, (int, float)) and not isinstance(v, bool) and math.isfinite(v)
        if not ok:
            raise ValueError(f"{key}: expected {kind.__name__}, got {v!r}")
        if lo is not None and (v < lo or (lo_open and v == lo)):
            raise ValueError(f"{key}: must be {'>' if lo_open else '>='} {lo}, got {v!r}")
        if hi is not None and (v > hi or (hi_open and v == hi)):
            raise ValueError(f"{key}: must be {'<' if hi_open else '<='} {hi}, got {v!r}")
        return float(v) if kind is float else v
    return check


def _list(item, length=None, nonempty=True):
    def check(key, v):
        if not isinstance(v, (list, tuple)) or (nonempty and len(v) == 0):
            raise ValueError(f"{key}: expected a non-empty list, got {v!r}")
        if length is not None and len(v) != length:
            raise ValueError(f"{key}: expected {length} entries, got {len(v)}")
        return [item(f"{key}[{i}]", x) for i, x in enumerate(v)]
    return check


def _choice(*options):
    def check(key, v):
        if v not in options:
            raise ValueError(f"{key}: must be one of {options}, got {v!r}")
        return v
    return check


def _optional(check):
    return lambda key, v: None if v is None else check(key, v)


POS = _num(float, 0.0, lo_open=True)
NONNEG = _num(float, 0.0)
POSINT = _num(int, 1)

LEARNER_SCHEMA = {
    # key: (checker, default or REQUIRED)
    "state_lower": (_list(_num(float)), "required"),
    "state_upper": (_list(_num(float)), "required"),
    "action_lower": (_list(_num(float)), "required"),
    "action_upper": (_list(_num(float)), "required"),
    "state_grid": (_list(POSINT), "required"),
    "action_grid": (_list(POSINT), "required"),
    "bandwidth": (POS, 3.0),
    "bandwidth_reading": (_choice("variance", "std"), "variance"),
    "gamma": (_num(float, 0.0, 1.0, lo_open=True), 0.7),
    "kl_bound": (POS, 0.1),
    "improvement": (_choice("acreps", "epsilon_greedy", "greedy"), "acreps"),
    "epsilon_greedy": (_num(float, 0.0, 1.0), 0.1),
    "regularisation": (_choice("fixed", "search"), "fixed"),
    "lambda_fixed": (NONNEG, 1e-6),
    "lambda_log10_bounds": (_list(_num(float), 2), [-8.0, 4.0]),
    "lambda_grid": (_num(int, 2), 9),
    "test_fraction": (_num(float, 0.0, 1.0, lo_open=True, hi_open=True), 0.5),
    "lambda_heldout": (_choice("all", "newest"), "all"),
    "initial_std": (_optional(_list(POS)), None),
    "max_iterations": (POSINT, 30),
    "sigma_trace_tol": (NONNEG, 1e-6),
    "reps_max_samples": (POSINT, 20000),
    "reps_data": (_choice("latest", "window"), "latest"),
    "ridge": (NONNEG, 1e-6),
    "min_variance": (NONNEG, 1e-12),
    "greedy_grid_points": (_num(int, 2), 21),
    "chunk_size": (POSINT, 4096),
    "seed": (_num(int, 0), 0),
}

_TOY_LSTD_SCHEMA = {
    "state_lower": (_list(_num(float)), "required"),
    "state_upper": (_list(_num(float)), "required"),
    "action_lower": (_list(_num(float)), "required"),
    "action_upper": (_list(_num(float)), "required"),
    "state_grid": (_list(POSINT), "required"),
    "action_grid": (_list(POSINT), "required"),
    "bandwidth": (POS, "required"),
    "bandwidth_reading": (_choice("variance", "std"), "variance"),
    "gamma": (_num(float, 0.0, 1.0, lo_open=True), "required"),
    "steps_per_episode": (POSINT, "required"),
    "validation_size": (POSINT, "required"),
    "W_s": (NONNEG, 1.0),
    "W_a": (NONNEG, 1.0),
    "noise_variances": (_list(NONNEG), [0.0]),
    "train_sizes": (_list(POSINT), "required"),
    "lambda_fixed": (NONNEG, 1e-6),
    "lambda_log10_bounds": (_list(_num(float), 2), [-8.0, 4.0]),
    "eval_episodes": (POSINT, 100),
    "repetitions": (POSINT, 20),
}

_TOY_PI_SCHEMA = {
    "learner": ("learner", "required"),
    "steps_per_episode": (POSINT, "required"),
    "samples_per_iteration": (POSINT, "required"),
    "eval_steps": (POSINT, 50),
    "eval_episodes": (POSINT, 20),
    "noise_variance": (NONNEG, 0.0),
    "W_s": (NONNEG, 1.0),
    "W_a": (NONNEG, 1.0),
    "repetitions": (POSINT, 50),
}

_STAB_SCHEMA = {
    "learner": ("learner", "required"),
    "steps_per_episode": (POSINT, "required"),
    "samples_per_iteration": (POSINT, "required"),
}
#: keys that used to be in a section and now live elsewhere: the error says where
_MOVED = {
    "stabilisation.W_s": "the pinch task's reward weights are sim.yaml's task.w_state (W_s diagonal)",
    "stabilisation.W_a": "the pinch task's reward weights are sim.yaml's task.w_action (W_a diagonal)",
}

SECTIONS = {"toy_lstd_data_size": _TOY_LSTD_SCHEMA, "toy_policy_iteration": _TOY_PI_SCHEMA,
            "stabilisation": _STAB_SCHEMA}


def _validate(d, schema, prefix):
    if not isinstance(d, dict):
        raise ValueError(f"{prefix or 'config'}: expected a mapping, got {type(d).__name__}")
    unknown = sorted(set(d) - set(schema))
    if unknown:
        moved = _MOVED.get(prefix + unknown[0])
        if moved:
            raise ValueError(f"{prefix}{unknown[0]}: not a learning parameter any more; {moved}")
        raise ValueError(f"{prefix}{unknown[0]}: unknown key")
    out = {}
    for key, (check, default) in schema.items():
        name = prefix + key
        if key not in d:
            if default == "required":
                raise ValueError(f"{name}: missing required key")
            out[key] = copy.deepcopy(default)
            continue
        if check == "learner":
            out[key] = learner_config(d[key], prefix=name + ".")
        else:
            out[key] = check(name, d[key])
    return out


def learner_config(d, prefix=""):
    """Validate a PolicyIteration config dict, filling defaults. Raises ValueError naming the key."""
    cfg = _validate(d, LEARNER_SCHEMA, prefix)
    for side in ("state", "action"):
        lo, hi, grid = cfg[f"{side}_lower"], cfg[f"{side}_upper"], cfg[f"{side}_grid"]
        if not (len(lo) == len(hi) == len(grid)):
            raise ValueError(f"{prefix}{side}_grid: {side}_lower/{side}_upper/{side}_grid lengths differ")
        if any(h <= low for low, h in zip(lo, hi)):
            raise ValueError(f"{prefix}{side}_upper: must be > {side}_lower in every dimension")
    lb = cfg["lambda_log10_bounds"]
    if not lb[0] < lb[1]:
        raise ValueError(f"{prefix}lambda_log10_bounds: need lo < hi, got {lb}")
    if cfg["initial_std"] is not None and len(cfg["initial_std"]) != len(cfg["action_lower"]):
        raise ValueError(f"{prefix}initial_std: need one std per action dimension")
    return cfg


def validate_config(d):
    """Validate a whole learning config (all sections optional, none unknown)."""
    if not isinstance(d, dict):
        raise ValueError("config: expected a mapping at the top level")
    unknown = sorted(set(d) - set(SECTIONS))
    if unknown:
        raise ValueError(f"{unknown[0]}: unknown section")
    return {name: _validate(sec, SECTIONS[name], name + ".") for name, sec in d.items()}


def load_config(path=None):
    """Read and validate the shipped config/learning.yaml (or ``path``)."""
    with open(path or default_path()) as f:
        d = yaml.safe_load(f)
    return validate_config(d)
