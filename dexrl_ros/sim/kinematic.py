"""Kinematic backend: the thesis's own simulation (§4.4, Fig 4.4, Fig 4.5).

No dynamics. The fingertips follow the commanded change of the relative fingertip vector
kinematically (the reported tips are exactly the executed tip positions), and the joints follow
through the same damped-least-squares IK as the MuJoCo backend (``kinematic.ik_iterations``
warm-started iterations per step, so they lag the tips by a fraction of a millimetre; with
``kinematic.ik_every`` = N > 1 the joints are updated every N-th step only, for speed), with
biased and noisy execution (Fig 4.5):

    executed = motion_gain * commanded + motion_bias + N(0, motion_noise^2)   (per axis x, z, m)

The pressure is a function of the thumb-index tip distance d = |(dx, dz)| alone, linear in four
segments (Fig 4.4, ``task.kinematic_pressure``): over-pressure plateau I, steep rise II, the
optimum p_d at the II/III border, gentle rise III, no contact IV. First contact is at
d0 = object width + ``hand_spec.CONTACT_OFFSET`` (~22 mm: index BioTac radius + the tilted
thumb BioTac's extent + contact margin, the same geometry as the MuJoCo hand). Index and thumb
(and the middle finger, which mimics the index) get that pressure, the ring finger none; the
BioTac model then adds its noise and the other channels. The contact direction fed to the
electrode model is the direction to the opposing tip expressed in the nominal pinch orientation
of the sensor.
"""

import math

import numpy as np

from . import hand_spec, task
from .backend import HandBackend, PinchController
from .biotac import BioTacModel

CONTACT_OFFSET = hand_spec.CONTACT_OFFSET  # first contact at d0 = width + ~22 mm, as on the MuJoCo hand


class KinematicBackend(HandBackend):
    name = "kinematic"

    def __init__(self, config=None):
        super().__init__(config)
        k = self.cfg["kinematic"]
        self.ctrl = PinchController(self.cfg, k["ik_iterations"])
        self._ik_every = int(k["ik_every"])
        self._ik_iters = int(k["ik_iterations"]) * self._ik_every
        self._k = 0
        self._qdot = np.zeros(16)
        self.gain = np.array(k["motion_gain"], float)
        self.bias = np.array(k["motion_bias"], float)
        self.noise = float(k["motion_noise"])
        self.biotac = BioTacModel(self.cfg, self.control_dt)
        b = self.cfg["biotac"]
        self._S = b["pdc_saturation"]
        self._g = b["pdc_gain"]
        q0 = hand_spec.nominal_posture()
        chains = self.ctrl.chains
        self._ring_tip = chains[2].fk(hand_spec.RING_PARK_Q)
        self._index_to_middle = np.array([0.0, hand_spec.FINGER_Y['index'] - hand_spec.FINGER_Y['middle'], 0.0])
        # nominal sensor orientations of index and thumb (for the contact direction)
        self._R_index = chains[0].fk_jac(q0[0:4])[2]
        self._R_thumb = chains[3].fk_jac(q0[12:16])[2]
        ti = chains[0].fk(q0[0:4])
        tt = chains[3].fk(q0[12:16])
        self.center = 0.5 * (ti + tt)
        self._q_prev = q0.copy()
        self._obs = None
        self.reset(seed=None)

    # --- helpers -------------------------------------------------------------------------
    def _force_from_pressure(self, p):
        # invert pdc = S tanh(g F / S): the noiseless pdc above baseline equals p exactly
        x = min(p / self._S, 0.999999)
        return self._S / self._g * math.atanh(x)

    def _compression_for_pressure(self, p):
        k = self.cfg["kinematic"]
        p_d = self.cfg["task"]["p_desired"]
        if p <= p_d:
            return k["compression_opt"] * p / p_d
        return k["compression_opt"] + (k["compression_max"] - k["compression_opt"]) * (p - p_d) / (k["p_max"] - p_d)

    def _make_obs(self, qdot):
        ctrl = self.ctrl
        q = ctrl.q
        ti = ctrl.tip_index
        tt = ctrl.tip_thumb
        tm = ti - self._index_to_middle  # the middle finger mimics the index joints
        dx = ti[0] - tt[0]
        dz = ti[2] - tt[2]
        d = math.hypot(dx, dz)
        p = task.kinematic_pressure(d, self.object_width, self.cfg, CONTACT_OFFSET)
        f = self._force_from_pressure(p) if p > 0.0 else 0.0
        force = np.array([f, f, 0.0, f])
        u = np.array([-dx, 0.0, -dz]) / max(d, 1e-9)  # index -> thumb direction (palm)
        dirs = np.zeros((4, 3))
        dirs[0] = self._R_index.T @ u
        dirs[1] = dirs[0]
        dirs[2] = (1.0, 0.0, 0.0)
        dirs[3] = self._R_thumb.T @ (-u)
        bt = self.biotac.step(force, dirs, self.rng)
        tips = np.array([ti, tm, self._ring_tip, tt])
        self._obs = self._observation(q.copy(), qdot, np.zeros(16), q.copy(), tips, bt, force, 0.5 * (ti + tt))
        return self._obs

    # --- interface -----------------------------------------------------------------------
    def reset(self, seed=None, object_width=None):
        self._seed(seed)
        self._episode_dynamics(seed)
        self.object_width = self._draw_width(object_width)
        self.dynamics["object_width"] = self.object_width
        t = self.cfg["task"]
        rng = self.rng
        dx0 = float(rng.uniform(*t["reset_dx_range"]))
        p0 = float(rng.uniform(*t["reset_pressure_range"]))
        jitter = rng.uniform(-0.002, 0.002, size=2)
        d = self.object_width + CONTACT_OFFSET - self._compression_for_pressure(p0)
        dz0 = math.sqrt(max(d * d - dx0 * dx0, 1e-8))
        ti, tt = self.ctrl.reset_targets(dx0, dz0, jitter)
        self.ctrl.set_posture(hand_spec.nominal_posture())
        self.ctrl.solve(ti, tt, iters=25)
        self.time = 0.0
        self.biotac.reset()
        self._q_prev = self.ctrl.q.copy()
        self._k = 0
        self._qdot = np.zeros(16)
        obs = self._make_obs(self._qdot)
        # start the pac filter from the initial grip (no spurious transient in the first frame)
        self.biotac.reset(obs.normal_force)
        return obs

    def step(self, action):
        m = self.ctrl.metric(self._delayed(action))
        executed = self.gain * m + self.bias + self.noise * self.rng.standard_normal(2)
        self._k += 1
        if self._k >= self._ik_every:
            # joints follow the tips (every ik_every-th step, with that many DLS iterations)
            q_old = self._q_prev
            half = 0.5 * np.array([executed[0], 0.0, executed[1]])
            self.ctrl.solve(self.ctrl.tip_index + half, self.ctrl.tip_thumb - half, iters=self._ik_iters, exact=False)
            qdot = (self.ctrl.q - q_old) / (self._k * self.control_dt)
            self._q_prev = self.ctrl.q.copy()
            self._qdot = qdot
            self._k = 0
        else:
            half = 0.5 * np.array([executed[0], 0.0, executed[1]])
            self.ctrl.tip_index = self.ctrl.tip_index + half
            self.ctrl.tip_thumb = self.ctrl.tip_thumb - half
        self.time += self.control_dt
        return self._make_obs(self._qdot)

    def open_grip(self):
        q_old = self.ctrl.q.copy()
        self.ctrl.open_step(exact=False)
        self.time += self.control_dt
        self._k = 0
        self._q_prev = self.ctrl.q.copy()
        self._qdot = (self.ctrl.q - q_old) / self.control_dt
        return self._make_obs(self._qdot)

    def observation(self):
        return self._obs
