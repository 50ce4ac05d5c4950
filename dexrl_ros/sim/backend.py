"""Backend interface of the simulated hand, the observation record, and the pinch controller
shared by both backends.

``make_backend(name, config)`` returns a :class:`HandBackend` (``"mujoco"`` or ``"kinematic"``).
Both implement the same calls:

- ``reset(seed=None, object_width=None) -> HandObservation``: loosen the grip, draw a new object
  width (``object.width_range``) unless given, re-place the object, move the fingertips to random
  workspace positions (random dx in ``task.reset_dx_range``) and close the pinch to a random grip
  pressure in ``task.reset_pressure_range``. ``seed`` is an int, a ``numpy.random.Generator`` or
  None (continue the backend's own stream).
- ``step(action) -> HandObservation``: one control period (``control_dt`` = 10 ms) with the task
  action a = (change of dx, change of dz) in normalised units, clipped to +-task.action_bound;
  metric change = a * task.action_scale (m). Action of wrong shape / non-finite: ValueError.
  With a command latency of n periods (``command_latency``) the action applied is the one given
  n steps before (zero in the first n steps after a reset).
- ``dynamics``: the episode's dynamics record (:mod:`dexrl_ros.sim.dynamics`), drawn at every
  reset when ``randomise.enabled``; ``dynamics_randomised`` says whether it was drawn.
- ``open_grip() -> HandObservation``: one control period towards the safe open posture, no task
  command (what the driver does while an e-stop is latched).
- ``observation() -> HandObservation``: the current observation without advancing time.
"""

import abc
import dataclasses

import numpy as np

from . import dynamics as dyn
from . import hand_spec, task
from .config import WIDTH_MAX, WIDTH_MIN, latency_periods, load_config


@dataclasses.dataclass
class HandObservation:
    """One frame of the simulated hand. Plain numpy arrays, SI units, palm frame.

    Finger order everywhere: index, middle, ring, thumb (``hand_spec.FINGERS``).
    """

    joint_names: tuple  # 16 names, Allegro driver convention joint_0.0 ... joint_15.0
    joint_positions: np.ndarray  # (16,) rad
    joint_velocities: np.ndarray  # (16,) rad/s
    joint_efforts: np.ndarray  # (16,) N m (actuator torque; kinematic backend: 0)
    joint_targets: np.ndarray  # (16,) rad, the position controller's targets
    fingertip_positions: np.ndarray  # (4, 3) m, BioTac centres in the palm frame
    relative_tip: np.ndarray  # (2,) m, (dx, dz) = index tip - thumb tip in x and z
    pdc: np.ndarray  # (4,) int32 counts 0..4095
    tdc: np.ndarray  # (4,) int32
    tac: np.ndarray  # (4,) int32
    pac: np.ndarray  # (4, 22) int32, 22 samples per frame
    electrodes: np.ndarray  # (4, 19) int32
    pressure: np.ndarray  # (4,) float, pdc - pdc_baseline (counts): what the task uses
    normal_force: np.ndarray  # (4,) N, ground-truth contact normal force per fingertip
    object_width: float  # m
    object_position: np.ndarray  # (3,) m, object centre (palm frame)
    time: float  # s, simulated time since reset

    def copy(self):
        return dataclasses.replace(
            self, **{f.name: np.copy(getattr(self, f.name)) for f in dataclasses.fields(self)
                     if isinstance(getattr(self, f.name), np.ndarray)}
        )


class PinchController:
    """Task-space pinch control shared by both backends.

    Keeps the joint *targets* of the position controllers. An action changes the desired
    relative fingertip vector (dx, dz): the index tip target moves by +delta/2 and the thumb tip
    target by -delta/2 (the pinch centre stays put), y targets are held. Damped least-squares IK
    (warm-started from the previous targets) turns the tip targets into joint targets; the
    middle finger copies the index joints (mimic, Fig 4.2); the ring finger stays parked. After
    the IK the tip targets are re-read from the joint targets, so an unreachable target (joint
    limit) does not wind up.
    """

    def __init__(self, cfg, ik_iterations):
        self.cfg = cfg
        self.chains = hand_spec.build_chains()
        self.index, self.middle, self.ring, self.thumb = self.chains
        self.iters = int(ik_iterations)
        self.ranges = hand_spec.joint_ranges()
        self.q = hand_spec.nominal_posture().copy()
        self.tip_index = self.index.fk(self.q[0:4])
        self.tip_thumb = self.thumb.fk(self.q[12:16])
        self.scale = float(cfg["task"]["action_scale"])
        self.bound = float(cfg["task"]["action_bound"])

    def set_posture(self, q):
        self._since_sync = 0
        self.q = np.clip(np.array(q, float), self.ranges[:, 0], self.ranges[:, 1])
        self.q[4:8] = self.q[0:4]
        self.tip_index = self.index.fk(self.q[0:4])
        self.tip_thumb = self.thumb.fk(self.q[12:16])

    #: with exact tip re-reading, a full forward-kinematics pass every this many solves; in
    #: between, the first-order prediction tip + J dq of the IK step (error O(dq^2))
    RESYNC_EVERY = 10

    def solve(self, tip_index, tip_thumb, iters=None, exact=True):
        """Move the joint targets towards the given tip targets; returns the new targets (16,).

        exact=True re-reads the tip targets from the joint targets (forward kinematics, or its
        first-order prediction between resyncs); with exact=False the given tip targets are kept
        as they are (the kinematic backend's fast path: the tips move exactly as commanded, the
        joints follow by warm-started DLS iterations).
        """
        n = self.iters if iters is None else iters
        if exact:
            self._since_sync = getattr(self, "_since_sync", 0) + 1
            if self._since_sync < self.RESYNC_EVERY:
                self.q[0:4], self.tip_index = self.index.ik(self.q[0:4], tip_index, iters=n, predict=True)
                self.q[12:16], self.tip_thumb = self.thumb.ik(self.q[12:16], tip_thumb, iters=n, predict=True)
                self.q[4:8] = self.q[0:4]
                return self.q
            self._since_sync = 0
        self.q[0:4] = self.index.ik(self.q[0:4], tip_index, iters=n)
        self.q[12:16] = self.thumb.ik(self.q[12:16], tip_thumb, iters=n)
        self.q[4:8] = self.q[0:4]
        if exact:
            self.tip_index = self.index.fk(self.q[0:4])
            self.tip_thumb = self.thumb.fk(self.q[12:16])
        else:
            self.tip_index = np.asarray(tip_index, float)
            self.tip_thumb = np.asarray(tip_thumb, float)
        return self.q

    def apply(self, action_metric, exact=True):
        """Apply a metric change (ddx, ddz) of the relative fingertip vector (m)."""
        half = 0.5 * np.array([action_metric[0], 0.0, action_metric[1]])
        return self.solve(self.tip_index + half, self.tip_thumb - half, exact=exact)

    def metric(self, action):
        """Validated, clipped normalised action -> metric change (m)."""
        a0, a1 = task.check_action(action, self.cfg).tolist()
        b = self.bound
        return np.array([min(b, max(-b, a0)) * self.scale, min(b, max(-b, a1)) * self.scale])

    def open_step(self, step=0.002, max_gap=0.075, exact=True):
        """Loosen the grip by ``step`` m of dz per call (no task command), up to ``max_gap``."""
        dz = self.tip_index[2] - self.tip_thumb[2]
        inc = max(0.0, min(step, max_gap - dz))
        return self.apply((0.0, inc), exact=exact)

    #: share of a dz change (vs the nominal pinch) taken by the thumb for narrower / wider objects
    THUMB_SHARE_NARROW = 0.2
    THUMB_SHARE_WIDE = 0.6

    def reset_targets(self, dx, dz, jitter=(0.0, 0.0)):
        """Tip targets for a reset with relative vector (dx, dz) near the nominal pinch.

        The thumb tip moves by a share of the change of dz against the nominal pinch (0.2 for
        narrower, 0.6 for wider objects; the index takes the rest): the thumb has the smaller
        reach upwards and the index the smaller reach forwards, so 15-45 mm objects stay
        reachable at dx in +-10 mm. ``jitter`` shifts both tips in x and z.
        """
        q0 = hand_spec.nominal_posture()
        tt0 = self.thumb.fk(q0[12:16])
        dz0 = self.index.fk(q0[0:4])[2] - tt0[2]
        shift = dz - dz0
        share = self.THUMB_SHARE_NARROW if shift < 0 else self.THUMB_SHARE_WIDE
        tt = tt0 + np.array([jitter[0], 0.0, jitter[1] - share * shift])
        tt[1] = 0.5 * hand_spec.FINGER_SPACING
        ti = tt + np.array([dx, 0.0, dz])
        ti[1] = hand_spec.FINGER_Y["index"]
        return ti, tt

    def pinch_targets(self, center, dx, dz):
        """Tip targets for a relative vector (dx, dz) around a pinch centre (3,)."""
        half = 0.5 * np.array([dx, 0.0, dz])
        ti = np.array([center[0], hand_spec.FINGER_Y["index"], center[2]]) + half
        tt = np.array([center[0], 0.5 * hand_spec.FINGER_SPACING, center[2]]) - half
        return ti, tt


class HandBackend(abc.ABC):
    """Common interface of the simulated hand backends (see the module doc)."""

    name = "abstract"

    def __init__(self, config=None):
        self.cfg = load_config(config)
        self.control_dt = float(self.cfg["control_dt"])
        self.joint_names = hand_spec.JOINT_NAMES
        self.rng = np.random.default_rng(self.cfg["seed"])
        self.object_width = float(self.cfg["object"]["width"])
        self.time = 0.0
        self.dynamics = dyn.nominal(self.cfg, self.name)
        self.dynamics_randomised = dyn.randomised(self.cfg)
        self._dyn_stream = np.random.default_rng([int(self.cfg["seed"]), dyn.SEED_SALT])
        self.delay = dyn.CommandDelay(latency_periods(self.cfg))

    def _episode_dynamics(self, seed):
        """At a reset: draw this episode's dynamics (randomise.enabled) and apply them; restart the
        command latency queue. Returns the record (its object_width is set once the width is)."""
        if self.dynamics_randomised:
            values = dyn.draw(self.cfg, dyn.episode_rng(seed, self._dyn_stream), self.name)
            self._apply_dynamics(values)
        else:
            values = dyn.nominal(self.cfg, self.name)
        self.delay.reset(latency_periods(self.cfg, values["command_latency"]))
        self.dynamics = values
        return values

    def _apply_dynamics(self, values):
        """Make the hand behave as the record says (the backends add their physics)."""
        self.biotac.set_pdc(values["pdc_tau"], values["pdc_noise"])

    def _delayed(self, action):
        """The validated action, through the command latency queue."""
        return self.delay.push(task.check_action(action, self.cfg))

    def _seed(self, seed):
        if seed is None:
            return
        if isinstance(seed, np.random.Generator):
            self.rng = seed
        else:
            if isinstance(seed, bool) or not isinstance(seed, (int, np.integer)) or seed < 0:
                raise ValueError(f"seed must be a non-negative int, a numpy Generator or None, got {seed!r}")
            self.rng = np.random.default_rng(int(seed))

    def _draw_width(self, object_width):
        if object_width is not None:
            w = float(object_width)
            if not np.isfinite(w) or w < WIDTH_MIN or w > WIDTH_MAX:
                raise ValueError(f"object_width must be a finite width in [{WIDTH_MIN}, {WIDTH_MAX}] m, "
                                 f"got {object_width!r}")
            return w
        rng_w = self.cfg["object"]["width_range"]
        if rng_w is not None:
            return float(self.rng.uniform(rng_w[0], rng_w[1]))
        return float(self.cfg["object"]["width"])

    @abc.abstractmethod
    def reset(self, seed=None, object_width=None) -> HandObservation:
        ...

    @abc.abstractmethod
    def step(self, action) -> HandObservation:
        ...

    @abc.abstractmethod
    def open_grip(self) -> HandObservation:
        ...

    @abc.abstractmethod
    def observation(self) -> HandObservation:
        ...

    def close(self):  # noqa: B027 (optional: a backend without resources has nothing to close)
        pass

    def _observation(self, q, qdot, effort, targets, tips, frame, force, object_position):
        """The HandObservation of one frame: joint arrays (16,), fingertip centres (4, 3), a
        BioTac frame dict (:meth:`BioTacModel.step`), normal forces (4,), object centre (3,)."""
        return HandObservation(
            joint_names=self.joint_names,
            joint_positions=q,
            joint_velocities=qdot,
            joint_efforts=effort,
            joint_targets=targets,
            fingertip_positions=tips,
            relative_tip=np.array([tips[0, 0] - tips[3, 0], tips[0, 2] - tips[3, 2]]),
            pdc=frame["pdc"],
            tdc=frame["tdc"],
            tac=frame["tac"],
            pac=frame["pac"],
            electrodes=frame["electrodes"],
            pressure=frame["pdc"] - float(self.cfg["biotac"]["pdc_baseline"]),
            normal_force=force,
            object_width=self.object_width,
            object_position=object_position,
            time=self.time,
        )

    @property
    def thresholds(self):
        return task.thresholds(self.cfg)


def make_backend(name=None, config=None):
    """Backend by name ('mujoco' | 'kinematic'); None takes config's ``backend``."""
    cfg = load_config(config)
    if name is None:
        name = cfg["backend"]
    if name == "kinematic":
        from .kinematic import KinematicBackend

        return KinematicBackend(cfg)
    if name == "mujoco":
        from .mujoco_backend import MujocoBackend

        return MujocoBackend(cfg)
    raise ValueError(f"unknown backend {name!r}: parameter 'backend' must be one of ('mujoco', 'kinematic')")
