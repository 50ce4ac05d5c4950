"""Configuration of the simulated hand and the task: defaults, merging and validation.

``load_config(source)`` takes ``None`` (the package's shipped ``config/sim.yaml``, found by
:func:`dexrl_ros.resources.config_file`), a dict (``config/sim.yaml``-shaped, possibly partial,
over the built-in defaults) or a path to such a YAML file, and returns a complete, validated,
deep-copied dict.
Every bad value raises ``ValueError`` naming the parameter, e.g. ``object.width``.
"""

import copy
import math
import os

DEFAULTS = {
    "backend": "mujoco",
    "seed": 0,
    "control_dt": 0.01,
    "command_latency": 0.0,
    "task": {
        "episode_steps": 100,
        "p_desired": 100.0,
        "emergency_pressure": 280.0,
        "contact_lost_pressure": 5.0,
        "terminal_cost": 10.0,
        "w_state": [1.0, 1.0],
        "w_action": [100.0, 100.0],
        "action_bound": 0.1,
        "action_scale": 0.005,
        "dx_range": [-0.02, 0.02],
        "dx_desired": 0.0,
        "sample_dx_desired": False,
        "dx_desired_range": [-0.008, 0.008],
        "workspace_min": [0.03, -0.03, -0.06],
        "workspace_max": [0.17, 0.09, 0.13],
        "reset_dx_range": [-0.008, 0.008],
        "reset_pressure_range": [40.0, 160.0],
    },
    "object": {
        "shape": "box",
        "width": 0.03,
        "width_range": None,
        "depth": 0.024,
        "length": 0.07,
        "mass": 0.03,
        "friction": 1.0,
        "gravity": [9.81, 0.0, 0.0],
    },
    "biotac": {
        "pdc_baseline": 2000.0,
        "pdc_gain": 100.0,
        "pdc_saturation": 2000.0,
        "pdc_noise": 1.5,
        "pac_baseline": 2048.0,
        "pac_gain": 600.0,
        "pac_tau": 0.002,
        "pac_noise": 2.0,
        "tdc_baseline": 2500.0,
        "tdc_noise": 1.0,
        "tac_baseline": 2048.0,
        "tac_noise": 1.0,
        "electrode_baseline": 3000.0,
        "electrode_gain": 120.0,
        "electrode_spread": 0.6,
        "electrode_noise": 3.0,
        "pdc_tau": 0.0,
    },
    "kinematic": {
        "compression_opt": 0.003,
        "compression_max": 0.005,
        "p_max": 300.0,
        "motion_gain": [0.9, 1.0],
        "motion_bias": [0.0, 0.00002],
        "motion_noise": 0.00005,
        "ik_iterations": 1,
        "ik_every": 1,
    },
    "mujoco": {
        "timestep": 0.002,
        "kp": 10.0,
        "kv": 0.15,
        "force_limit": 0.7,
        "joint_damping": 0.02,
        "armature": 0.0005,
        "ik_iterations": 1,
        "settle_steps": 60,
        "joint_friction": 0.0,
        "joint_friction_static": 0.0,
        "stribeck_velocity": 0.01,
        "contact_timeconst": 0.01,
        "noslip_iterations": 0,
    },
    # per-episode domain randomisation (dexrl_ros.sim.dynamics): with enabled, every range that is
    # not null is drawn uniformly at each reset; the object width has its own object.width_range
    "randomise": {
        "enabled": False,
        "joint_friction": [0.0, 0.02],
        "joint_friction_static": [0.0, 0.04],
        "gain_scale": [0.7, 1.6],
        "command_latency": [0.0, 0.02],
        "pdc_tau": [0.0, 0.02],
        "pdc_noise": [1.0, 3.0],
        "object_mass": [0.02, 0.04],
        "object_friction": [0.8, 1.5],
        "contact_timeconst": None,
    },
}

#: documented physical ranges of the dynamics options (also the bounds of their randomise ranges)
DYNAMICS_LIMITS = {
    "mujoco.joint_friction": (0.0, 0.2),  # N m (the Allegro's torque limit is ~0.7 N m)
    "mujoco.joint_friction_static": (0.0, 0.3),  # N m
    "mujoco.stribeck_velocity": (1e-4, 1.0),  # rad/s
    "mujoco.contact_timeconst": (0.004, 0.1),  # s (>= 2 timesteps, MuJoCo's stability advice)
    "mujoco.noslip_iterations": (0, 100),
    "biotac.pdc_tau": (0.0, 0.1),  # s
    "biotac.pdc_noise": (0.0, 50.0),  # counts
    "object.mass": (1e-3, 2.0),  # kg
    "object.friction": (0.05, 5.0),
}
#: command latency at most this many control periods
MAX_LATENCY_PERIODS = 5
#: PD gain scale (x kp and kv) bounds for randomise.gain_scale
GAIN_SCALE_LIMITS = (0.1, 5.0)
#: randomise key -> parameter whose limits bound its range ("gain_scale", "command_latency": own)
RANDOMISE_KEYS = {
    "joint_friction": "mujoco.joint_friction",
    "joint_friction_static": "mujoco.joint_friction_static",
    "gain_scale": None,
    "command_latency": None,
    "pdc_tau": "biotac.pdc_tau",
    "pdc_noise": "biotac.pdc_noise",
    "object_mass": "object.mass",
    "object_friction": "object.friction",
    "contact_timeconst": "mujoco.contact_timeconst",
}

BACKENDS = ("mujoco", "kinematic")
#: object widths the pinch can hold (m); 15-45 mm are reachable at dx within +-10 mm
WIDTH_MIN = 0.01
WIDTH_MAX = 0.05
SHAPES = ("box", "cylinder")


def default_config_path():
    """The shipped config/sim.yaml (source tree or installed share dir; FileNotFoundError naming
    where it looked). ``load_config(None)`` reads it, so an edit of that file takes effect."""
    from dexrl_ros.resources import config_file

    return str(config_file("sim.yaml"))


def _merge(base, override, prefix=""):
    for key, value in override.items():
        name = prefix + str(key)
        if key not in base:
            raise ValueError(f"unknown configuration parameter '{name}'")
        if isinstance(base[key], dict):
            if not isinstance(value, dict):
                raise ValueError(f"configuration parameter '{name}' must be a mapping")
            _merge(base[key], value, name + ".")
        else:
            base[key] = value


def load_config(source=None, **overrides):
    """Complete validated config from None / dict / YAML path, plus top-level keyword overrides."""
    cfg = copy.deepcopy(DEFAULTS)
    if source is None:
        source = default_config_path()
    if source is not None:
        if isinstance(source, (str, os.PathLike)):
            import yaml

            with open(source) as fh:
                data = yaml.safe_load(fh) or {}
            if not isinstance(data, dict):
                raise ValueError(f"configuration file {source} must hold a mapping")
        elif isinstance(source, dict):
            data = copy.deepcopy(source)
        else:
            raise ValueError(f"configuration must be None, a dict or a path, not {type(source).__name__}")
        _merge(cfg, data)
    if overrides:
        _merge(cfg, overrides)
    validate(cfg)
    return cfg


def _num(cfg, path, lo=None, hi=None, lo_open=False, integer=False):
    node = cfg
    for part in path.split("."):
        node = node[part]
    value = node
    if isinstance(value, bool) or not isinstance(value, (int, float)):
        raise ValueError(f"configuration parameter '{path}' must be a number, got {value!r}")
    if not math.isfinite(value):
        raise ValueError(f"configuration parameter '{path}' must be finite, got {value!r}")
    if integer and int(value) != value:
        raise ValueError(f"configuration parameter '{path}' must be an integer, got {value!r}")
    if lo is not None and (value < lo or (lo_open and value == lo)):
        op = ">" if lo_open else ">="
        raise ValueError(f"configuration parameter '{path}' must be {op} {lo}, got {value!r}")
    if hi is not None and value > hi:
        raise ValueError(f"configuration parameter '{path}' must be <= {hi}, got {value!r}")
    return value


def _vec(cfg, path, n, lo=None):
    node = cfg
    for part in path.split("."):
        node = node[part]
    try:
        vals = [float(v) for v in node]
    except (TypeError, ValueError):
        raise ValueError(f"configuration parameter '{path}' must be a list of {n} numbers, got {node!r}") from None
    if len(vals) != n or not all(math.isfinite(v) for v in vals):
        raise ValueError(f"configuration parameter '{path}' must be a list of {n} finite numbers, got {node!r}")
    if lo is not None and any(v < lo for v in vals):
        raise ValueError(f"configuration parameter '{path}' must be >= {lo}, got {node!r}")
    return vals


def _interval(cfg, path, lo=None):
    a, b = _vec(cfg, path, 2, lo=lo)
    if not a <= b:
        raise ValueError(f"configuration parameter '{path}' must be [min, max] with min <= max, got {[a, b]}")
    return a, b


def validate(cfg):
    """Raise ValueError naming the first bad parameter; return cfg."""
    if cfg["backend"] not in BACKENDS:
        raise ValueError(f"configuration parameter 'backend' must be one of {BACKENDS}, got {cfg['backend']!r}")
    _num(cfg, "seed", lo=0, integer=True)
    _num(cfg, "control_dt", lo=0.0, lo_open=True, hi=1.0)
    t = "task."
    _num(cfg, t + "episode_steps", lo=1, integer=True)
    _num(cfg, t + "p_desired", lo=0.0, lo_open=True)
    _num(cfg, t + "emergency_pressure", lo=cfg["task"]["p_desired"], lo_open=True)
    _num(cfg, t + "contact_lost_pressure", lo=0.0, hi=cfg["task"]["p_desired"])
    _num(cfg, t + "terminal_cost", lo=0.0)
    _vec(cfg, t + "w_state", 2, lo=0.0)
    _vec(cfg, t + "w_action", 2, lo=0.0)
    _num(cfg, t + "action_bound", lo=0.0, lo_open=True)
    _num(cfg, t + "action_scale", lo=0.0, lo_open=True, hi=0.1)
    lo, hi = _interval(cfg, t + "dx_range")
    if not lo < hi:
        raise ValueError("configuration parameter 'task.dx_range' must have min < max")
    _num(cfg, t + "dx_desired", lo=lo, hi=hi)
    if not isinstance(cfg["task"]["sample_dx_desired"], bool):
        raise ValueError("configuration parameter 'task.sample_dx_desired' must be true or false")
    a, b = _interval(cfg, t + "dx_desired_range")
    if a < lo or b > hi:
        raise ValueError("configuration parameter 'task.dx_desired_range' must lie inside task.dx_range")
    wmin = _vec(cfg, t + "workspace_min", 3)
    wmax = _vec(cfg, t + "workspace_max", 3)
    if not all(x < y for x, y in zip(wmin, wmax)):
        raise ValueError("configuration parameter 'task.workspace_max' must exceed task.workspace_min")
    a, b = _interval(cfg, t + "reset_dx_range")
    if a < lo or b > hi:
        raise ValueError("configuration parameter 'task.reset_dx_range' must lie inside task.dx_range")
    a, b = _interval(cfg, t + "reset_pressure_range", lo=0.0)
    if a <= cfg["task"]["contact_lost_pressure"] or b >= cfg["task"]["emergency_pressure"]:
        raise ValueError(
            "configuration parameter 'task.reset_pressure_range' must lie between "
            "task.contact_lost_pressure and task.emergency_pressure"
        )
    o = "object."
    if cfg["object"]["shape"] not in SHAPES:
        raise ValueError(f"configuration parameter 'object.shape' must be one of {SHAPES}, "
                         f"got {cfg['object']['shape']!r}")
    _num(cfg, o + "width", lo=WIDTH_MIN, hi=WIDTH_MAX)
    if cfg["object"]["width_range"] is not None:
        a, b = _interval(cfg, o + "width_range")
        if a < WIDTH_MIN or b > WIDTH_MAX:
            raise ValueError(f"configuration parameter 'object.width_range' must lie within "
                             f"[{WIDTH_MIN}, {WIDTH_MAX}] m")
    _num(cfg, o + "depth", lo=0.005, hi=0.1)
    _num(cfg, o + "length", lo=0.005, hi=0.2)
    _num(cfg, o + "mass", lo=0.0, lo_open=True, hi=2.0)
    _num(cfg, o + "friction", lo=0.0, lo_open=True, hi=5.0)
    _vec(cfg, o + "gravity", 3)
    b = "biotac."
    for key in ("pdc_baseline", "pac_baseline", "tdc_baseline", "tac_baseline", "electrode_baseline"):
        _num(cfg, b + key, lo=0.0, hi=4095.0)
    for key in ("pdc_gain", "pdc_saturation", "pac_tau", "electrode_spread"):
        _num(cfg, b + key, lo=0.0, lo_open=True)
    for key in ("pdc_noise", "pac_gain", "pac_noise", "tdc_noise", "tac_noise", "electrode_gain", "electrode_noise"):
        _num(cfg, b + key, lo=0.0)
    k = "kinematic."
    c_opt = _num(cfg, k + "compression_opt", lo=0.0, lo_open=True)
    _num(cfg, k + "compression_max", lo=c_opt, lo_open=True)
    _num(cfg, k + "p_max", lo=cfg["task"]["p_desired"], lo_open=True)
    _vec(cfg, k + "motion_gain", 2, lo=0.0)
    _vec(cfg, k + "motion_bias", 2)
    _num(cfg, k + "motion_noise", lo=0.0)
    _num(cfg, k + "ik_iterations", lo=1, integer=True)
    _num(cfg, k + "ik_every", lo=1, hi=100, integer=True)
    m = "mujoco."
    ts = _num(cfg, m + "timestep", lo=0.0, lo_open=True, hi=cfg["control_dt"])
    ratio = cfg["control_dt"] / ts
    if abs(ratio - round(ratio)) > 1e-6:
        raise ValueError("configuration parameter 'mujoco.timestep' must divide control_dt into whole sub-steps")
    for key in ("kp", "force_limit"):
        _num(cfg, m + key, lo=0.0, lo_open=True)
    for key in ("kv", "joint_damping", "armature"):
        _num(cfg, m + key, lo=0.0)
    _num(cfg, m + "ik_iterations", lo=1, integer=True)
    _num(cfg, m + "settle_steps", lo=1, integer=True)
    validate_dynamics(cfg)
    return cfg


def latency_periods(cfg, latency=None):
    """Command latency (``command_latency`` s, or the given one) in whole control periods."""
    value = cfg["command_latency"] if latency is None else latency
    return int(round(float(value) / float(cfg["control_dt"])))


def validate_dynamics(cfg):
    """The dynamics options (docs/sim.md, "Dynamics"): physical ranges, latency in whole control
    periods, static friction 0 (none) or at least the kinetic one, randomise ranges inside the
    parameters' ranges."""
    for path, (lo, hi) in DYNAMICS_LIMITS.items():
        _num(cfg, path, lo=lo, hi=hi, integer=path.endswith("iterations"))
    if cfg["mujoco"]["contact_timeconst"] < 2 * cfg["mujoco"]["timestep"]:
        raise ValueError("configuration parameter 'mujoco.contact_timeconst' must be at least 2 x mujoco.timestep")
    fk, fs = cfg["mujoco"]["joint_friction"], cfg["mujoco"]["joint_friction_static"]
    if fs != 0.0 and fs < fk:
        raise ValueError(
            "configuration parameter 'mujoco.joint_friction_static' must be 0 (= joint_friction) or at least "
            f"mujoco.joint_friction ({fk}), got {fs}")
    dt = float(cfg["control_dt"])
    lat = _num(cfg, "command_latency", lo=0.0, hi=MAX_LATENCY_PERIODS * dt + 1e-12)
    if abs(lat / dt - round(lat / dt)) > 1e-6:
        raise ValueError(f"configuration parameter 'command_latency' must be a whole number of control periods "
                         f"({dt} s), got {lat}")
    r = cfg["randomise"]
    if not isinstance(r["enabled"], bool):
        raise ValueError("configuration parameter 'randomise.enabled' must be true or false")
    for key, param in RANDOMISE_KEYS.items():
        if r[key] is None:
            continue
        a, b = _interval(cfg, "randomise." + key)
        if key == "gain_scale":
            lo, hi = GAIN_SCALE_LIMITS
        elif key == "command_latency":
            lo, hi = 0.0, MAX_LATENCY_PERIODS * dt + 1e-12
        else:
            lo, hi = DYNAMICS_LIMITS[param]
        if a < lo or b > hi:
            raise ValueError(f"configuration parameter 'randomise.{key}' must lie within [{lo}, {hi}], got {[a, b]}")
    return cfg
