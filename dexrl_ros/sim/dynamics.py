"""The hand's dynamics options as one record per episode, their per-episode domain randomisation,
and the pieces the backends use to apply them (pure Python + numpy).

One episode's dynamics is a dict ``{name: value}`` over :data:`PARAMS` (SI units, see ``UNITS``).
:func:`nominal` reads it from a validated config; :func:`draw` replaces the parameters that have a
``randomise`` range by a uniform draw (``command_latency`` as a whole number of control periods,
``gain_scale`` multiplies kp and kv). The backends apply a record at reset and report it as
``backend.dynamics``; the hand driver publishes it (dexrl_msgs/HandDynamics, see
:func:`fill_message` / :func:`from_message`) so every episode's bag says what the hand was like.

Parameters the kinematic backend has no physics for (friction, gains, mass, contact) are left out
of its record (:data:`KINEMATIC`).
"""

import math

import numpy as np

from .config import latency_periods

#: the topic the hand driver publishes the record on (dexrl_msgs/HandDynamics, latched)
TOPIC = "hand/dynamics"
#: name -> (config path, unit); the order of the HandDynamics arrays
PARAMS = {
    "kp": ("mujoco.kp", "N m/rad"),
    "kv": ("mujoco.kv", "N m s/rad"),
    "joint_friction": ("mujoco.joint_friction", "N m"),
    "joint_friction_static": ("mujoco.joint_friction_static", "N m"),
    "stribeck_velocity": ("mujoco.stribeck_velocity", "rad/s"),
    "contact_timeconst": ("mujoco.contact_timeconst", "s"),
    "noslip_iterations": ("mujoco.noslip_iterations", "1"),
    "command_latency": ("command_latency", "s"),
    "pdc_tau": ("biotac.pdc_tau", "s"),
    "pdc_noise": ("biotac.pdc_noise", "counts"),
    "object_mass": ("object.mass", "kg"),
    "object_friction": ("object.friction", "1"),
    "object_width": ("object.width", "m"),
}
UNITS = {name: unit for name, (_, unit) in PARAMS.items()}
#: the parameters the kinematic backend models
KINEMATIC = ("command_latency", "pdc_tau", "pdc_noise", "object_width")
#: randomise key -> the record entries it sets (gain_scale: both gains)
RANDOMISED = {
    "joint_friction": ("joint_friction",),
    "joint_friction_static": ("joint_friction_static",),
    "gain_scale": ("kp", "kv"),
    "command_latency": ("command_latency",),
    "pdc_tau": ("pdc_tau",),
    "pdc_noise": ("pdc_noise",),
    "object_mass": ("object_mass",),
    "object_friction": ("object_friction",),
    "contact_timeconst": ("contact_timeconst",),
}
#: fixed-width salt mixed with an episode's reset seed for its dynamics draw
SEED_SALT = 0x0D7A_11C5


def _get(cfg, path):
    node = cfg
    for part in path.split("."):
        node = node[part]
    return node


def names_for(backend):
    """The record's parameter names for a backend ('mujoco' | 'kinematic'), in message order."""
    return tuple(PARAMS) if backend == "mujoco" else tuple(n for n in PARAMS if n in KINEMATIC)


def nominal(cfg, backend="mujoco"):
    """The dynamics the config sets, without randomisation: {name: float}."""
    return {n: float(_get(cfg, PARAMS[n][0])) for n in names_for(backend)}


def randomised(cfg):
    """True when the config asks for per-episode draws (randomise.enabled and some range set)."""
    r = cfg["randomise"]
    return bool(r["enabled"]) and any(r[k] is not None for k in RANDOMISED)


def episode_rng(seed, stream):
    """The generator of an episode's dynamics draw: from the reset seed when it is an int (the same
    seed gives the same hand, and the initial state draws stay those of the nominal hand), else
    the backend's own dynamics stream."""
    if seed is not None and not isinstance(seed, np.random.Generator):
        return np.random.default_rng([int(seed), SEED_SALT])
    return stream


def draw(cfg, rng, backend="mujoco"):
    """One episode's dynamics: :func:`nominal`, with every randomise range drawn uniformly (in the
    order of RANDOMISED, one uniform number per set range, so a record is reproducible from the
    seed). command_latency is drawn as a whole number of control periods; joint_friction_static
    is raised to joint_friction when drawn below it."""
    values = nominal(cfg, backend)
    r = cfg["randomise"]
    m = cfg["mujoco"]
    for key in RANDOMISED:
        span = r[key]
        if span is None:
            continue
        lo, hi = float(span[0]), float(span[1])
        u = float(rng.uniform(0.0, 1.0))
        if key == "command_latency":
            n_lo, n_hi = latency_periods(cfg, lo), latency_periods(cfg, hi)
            n = min(n_hi, n_lo + int(math.floor(u * (n_hi - n_lo + 1))))
            value = n * float(cfg["control_dt"])
        else:
            value = lo + u * (hi - lo)
        if key == "gain_scale":
            if "kp" in values:
                values["kp"] = float(m["kp"]) * value
                values["kv"] = float(m["kv"]) * value
            continue
        name = RANDOMISED[key][0]
        if name in values:
            values[name] = value
    if "joint_friction_static" in values and values["joint_friction_static"] != 0.0:
        values["joint_friction_static"] = max(values["joint_friction_static"], values["joint_friction"])
    return values


def stribeck(speed, kinetic, static, v_s):
    """Dry friction level (N m) at joint speed |qdot| (rad/s): the breakaway level ``static`` at
    rest, falling to ``kinetic`` in motion, exp(-(v/v_s)^2) between (a Stribeck curve). A static
    level below the kinetic one means no stick-slip: the kinetic level throughout."""
    if static <= kinetic:
        return np.full_like(np.asarray(speed, float), kinetic)
    v = np.asarray(speed, float) / v_s
    return kinetic + (static - kinetic) * np.exp(-v * v)


class CommandDelay:
    """A command latency of ``n`` control periods: :meth:`push` returns the command of ``n`` pushes
    ago (zero commands right after :meth:`reset`); n = 0 passes every command through."""

    def __init__(self, n=0, size=2):
        self.size = int(size)
        self.reset(n)

    def reset(self, n=None):
        if n is not None:
            if int(n) != n or n < 0:
                raise ValueError(f"command latency must be a whole number of periods >= 0, got {n!r}")
            self.n = int(n)
        self._queue = [np.zeros(self.size) for _ in range(self.n)]

    def push(self, command):
        if self.n == 0:
            return command
        self._queue.append(np.array(command, float))
        return self._queue.pop(0)


# --- the HandDynamics message (duck-typed: no ROS import here) -----------------------------------

def fill_message(msg, values, backend, randomised_flag, episode_id=0, seq=0):
    """Fill a dexrl_msgs/HandDynamics (any object with its fields) from a record; returns msg."""
    names = [n for n in PARAMS if n in values]
    msg.backend = str(backend)
    msg.randomised = bool(randomised_flag)
    msg.episode_id = int(episode_id)
    msg.seq = int(seq)
    msg.names = names
    msg.values = [float(values[n]) for n in names]
    msg.units = [UNITS[n] for n in names]
    return msg


def from_message(msg):
    """The record {name: value} of a HandDynamics message (decoded by rclpy or rosbags).

    Raises ValueError when the arrays differ in length, a name is unknown or repeated, or a value
    is not finite."""
    names, values = list(msg.names), [float(v) for v in msg.values]
    if len(names) != len(values):
        raise ValueError(f"HandDynamics: {len(names)} names but {len(values)} values")
    if len(set(names)) != len(names):
        raise ValueError(f"HandDynamics: repeated names in {names}")
    unknown = [n for n in names if n not in PARAMS]
    if unknown:
        raise ValueError(f"HandDynamics: unknown parameter name(s) {unknown}")
    bad = [n for n, v in zip(names, values) if not math.isfinite(v)]
    if bad:
        raise ValueError(f"HandDynamics: non-finite value(s) of {bad}")
    return dict(zip(names, values))


def write_randomised_config(path, source=None):
    """Write a complete sim YAML with ``randomise.enabled: true`` (ranges of ``source``, default
    the shipped config) to ``path``; returns the path. What ``dexrl demo --randomise`` gives the
    hand driver."""
    import yaml

    from .config import load_config

    cfg = load_config(source)
    cfg["randomise"]["enabled"] = True
    with open(path, "w") as fh:
        fh.write("# written by dexrl_ros.sim.dynamics.write_randomised_config: per-episode domain randomisation on\n")
        yaml.safe_dump(cfg, fh, sort_keys=False)
    return path


def describe(values):
    """One entry per parameter: 'name = value unit' (no unit for dimensionless ones), as `dexrl bag
    info` prints them."""
    return [f"{n} = {values[n]:.6g}" + ("" if UNITS[n] == "1" else f" {UNITS[n]}") for n in PARAMS if n in values]
