"""MuJoCo backend: the physical Allegro hand model with BioTac fingertips pinching an object.

One control period (``control_dt``, 10 ms) = ``control_dt / mujoco.timestep`` physics sub-steps
with the position-actuator targets held. The task action moves the tip *targets* (and so the
joint targets, through the shared DLS IK of :class:`~dexrl_ros.sim.backend.PinchController`):
pressing a target into the object makes the position controllers push, and the contact normal
force on each BioTac drives the BioTac model (pdc, pac, electrodes).

Reset: resize the object (width ~ ``object.width_range`` or given), open the pinch around the
nominal point with a random dx (``task.reset_dx_range``) and +-2 mm jitter, place the object in
the gap, close the tips kinematically until both BioTacs touch it (``mj_geomDistance``), squeeze
with gravity off and the object pinned towards a random grip pressure in
``task.reset_pressure_range`` (at most ``mujoco.settle_steps`` control periods), switch gravity
on, release the object, let it settle and correct the squeeze for a few periods. The simulated
clock restarts at 0 after the reset.

Dynamics options (:mod:`dexrl_ros.sim.dynamics`, applied at build time from the config and at
each reset when randomised): PD gains (actuator gain/bias), joint dry friction (MuJoCo
frictionloss with a stiff friction constraint, so that a sticking joint holds); with a static
(breakaway) level above the kinetic one the frictionloss of every hand joint follows a Stribeck
curve of its speed, updated before every physics sub-step -- the stick-slip model; BioTac contact
solref; noslip iterations; object mass (inertia scaled with it) and friction (all geoms' sliding
coefficient, as the config sets it).

Should the physics ever become non-finite (not observed in the stability tests),
:meth:`MujocoBackend.step` raises ``FloatingPointError``; a reset recovers.
"""

import math

import mujoco
import numpy as np

from . import hand_spec as hs
from .backend import HandBackend, PinchController
from .biotac import BioTacModel
from .dynamics import stribeck
from .model import FRICTION_SOLIMP, FRICTION_SOLREF, build_model


class MujocoBackend(HandBackend):
    name = "mujoco"

    def __init__(self, config=None):
        super().__init__(config)
        cfg = self.cfg
        self.model = build_model(cfg)
        self.data = mujoco.MjData(self.model)
        m = self.model
        self.n_sub = int(round(self.control_dt / m.opt.timestep))
        self.ctrl = PinchController(cfg, cfg["mujoco"]["ik_iterations"])
        self.biotac = BioTacModel(cfg, self.control_dt)
        self._gravity = np.array(cfg["object"]["gravity"], float)
        self._qadr = np.array([m.jnt_qposadr[m.joint(j).id] for j in hs.JOINT_NAMES])
        self._dadr = np.array([m.jnt_dofadr[m.joint(j).id] for j in hs.JOINT_NAMES])
        self._sites = np.array([m.site(f"{f}_tip").id for f in hs.FINGERS])
        self._tip_bodies = np.array([m.body(f"{f}_distal").id for f in hs.FINGERS])
        self._biotac_ids = [m.geom(f"{f}_biotac").id for f in hs.FINGERS]
        self._finger_of_geom = np.full(m.ngeom, -1, dtype=np.int64)
        self._finger_of_geom[self._biotac_ids] = np.arange(4)
        self._obj_body = m.body("object").id
        self._obj_geom = m.geom("object").id
        self._obj_jnt = m.joint("object_free").id
        self._obj_qadr = m.jnt_qposadr[self._obj_jnt]
        self._obj_dadr = m.jnt_dofadr[self._obj_jnt]
        self._size0 = m.geom_size[self._obj_geom].copy()
        self._mass0 = float(m.body_mass[self._obj_body])
        self._inertia0 = m.body_inertia[self._obj_body].copy()
        ref = mujoco.MjSpec().default.joint  # MuJoCo's friction-constraint defaults (no joint friction)
        self._friction_soft = (ref.solref_friction.copy(), ref.solimp_friction.copy())
        mj = cfg["mujoco"]
        self._stick = self._stick_params(mj["joint_friction"], mj["joint_friction_static"], mj["stribeck_velocity"])
        self._shape = cfg["object"]["shape"]
        self._renderer = None
        self._obs = None
        self.warnings = 0
        self.reset(seed=None)

    # --- dynamics -----------------------------------------------------------------------
    @staticmethod
    def _stick_params(kinetic, static, v_s):
        """(kinetic, static, v_s) when the joints stick-slip (static > kinetic), else None."""
        return (float(kinetic), float(static), float(v_s)) if static > kinetic else None

    def _apply_dynamics(self, values):
        super()._apply_dynamics(values)
        m = self.model
        kp, kv = values["kp"], values["kv"]
        m.actuator_gainprm[:, 0] = kp
        m.actuator_biasprm[:, 1] = -kp
        m.actuator_biasprm[:, 2] = -kv
        fk, fs = values["joint_friction"], values["joint_friction_static"]
        m.dof_frictionloss[self._dadr] = fk
        if fk > 0.0 or fs > 0.0:
            m.dof_solref[self._dadr] = FRICTION_SOLREF
            m.dof_solimp[self._dadr] = FRICTION_SOLIMP
        else:
            m.dof_solref[self._dadr], m.dof_solimp[self._dadr] = self._friction_soft
        self._stick = self._stick_params(fk, fs, values["stribeck_velocity"])
        m.geom_solref[self._biotac_ids, 0] = values["contact_timeconst"]
        m.opt.noslip_iterations = int(values["noslip_iterations"])
        m.geom_friction[:, 0] = values["object_friction"]
        mass = values["object_mass"]
        if mass != float(m.body_mass[self._obj_body]):
            m.body_mass[self._obj_body] = mass
            m.body_inertia[self._obj_body] = self._inertia0 * (mass / self._mass0)
            mujoco.mj_setConst(m, self.data)

    def _update_friction(self):
        """Stick-slip: every hand joint's frictionloss from its current speed (Stribeck curve)."""
        fk, fs, v_s = self._stick
        self.model.dof_frictionloss[self._dadr] = stribeck(np.abs(self.data.qvel[self._dadr]), fk, fs, v_s)

    # --- object -------------------------------------------------------------------------
    def _set_width(self, w):
        m = self.model
        g = self._obj_geom
        size = self._size0.copy()
        if self._shape == "box":
            size[2] = 0.5 * w
            half = size[:3]
        else:
            size[0] = 0.5 * w
            half = np.array([size[0], size[1], size[0]])
        m.geom_size[g] = size
        m.geom_rbound[g] = float(np.linalg.norm(half))
        m.geom_aabb[g, 3:] = half if self._shape == "box" else np.array([size[0], size[0], size[1]])
        # the body's bounding-volume hierarchy (mid-phase collision) was built for the compiled
        # size: update it too, or contacts with a wider object are missed
        b = self._obj_body
        body_half = half if self._shape == "box" else np.array([size[0], size[1], size[0]])  # cylinder axis = y
        for node in range(m.body_bvhadr[b], m.body_bvhadr[b] + m.body_bvhnum[b]):
            m.bvh_aabb[node, :3] = 0.0
            m.bvh_aabb[node, 3:] = body_half
        self.object_width = float(w)

    # --- sensing ------------------------------------------------------------------------
    def _contacts(self):
        """Per-finger normal force (4,) and contact direction in the sensor frame (4, 3).

        Normal force of contact i = efc_force at its first constraint row (elliptic cones: the
        normal); the direction is the force-weighted mean of contact point - BioTac centre,
        rotated into the distal link frame.
        """
        d = self.data
        force = np.zeros(4)
        dirs = np.zeros((4, 3))
        dirs[:, 0] = 1.0
        n = d.ncon
        if n == 0:
            return force, dirs
        fog = self._finger_of_geom
        efc_force = d.efc_force
        acc = np.zeros((4, 3))
        for i in range(n):
            c = d.contact[i]
            a = fog[c.geom1]
            b = fog[c.geom2]
            if (a < 0 and b < 0) or c.efc_address < 0:
                continue
            fn = abs(efc_force[c.efc_address])
            if fn <= 0.0:
                continue
            pos = c.pos
            for f in (a, b):
                if f >= 0:
                    force[f] += fn
                    acc[f] += fn * (pos - d.site_xpos[self._sites[f]])
        for f in range(4):
            if force[f] > 0.0:
                v = d.xmat[self._tip_bodies[f]].reshape(3, 3).T @ acc[f]
                nv = math.sqrt(v[0] * v[0] + v[1] * v[1] + v[2] * v[2])
                if nv > 1e-12:
                    dirs[f] = v / nv
        return force, dirs

    def _make_obs(self):
        d = self.data
        force, dirs = self._contacts()
        bt = self.biotac.step(force, dirs, self.rng)
        tips = d.site_xpos[self._sites].copy()
        self._obs = self._observation(d.qpos[self._qadr].copy(), d.qvel[self._dadr].copy(), d.actuator_force.copy(),
                                      self.ctrl.q.copy(), tips, bt, force, d.xpos[self._obj_body].copy())
        return self._obs

    def _advance(self):
        d = self.data
        d.ctrl[:] = self.ctrl.q
        if self._stick is None:
            mujoco.mj_step(self.model, d, nstep=self.n_sub)
        else:
            for _ in range(self.n_sub):
                self._update_friction()
                mujoco.mj_step(self.model, d)
        self.time += self.control_dt
        if not (np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))):
            self.warnings += 1
            raise FloatingPointError("MuJoCo simulation became non-finite")

    # --- interface ----------------------------------------------------------------------
    def reset(self, seed=None, object_width=None):
        self._seed(seed)
        self._episode_dynamics(seed)
        w = self._draw_width(object_width)
        self.dynamics["object_width"] = w
        m, d = self.model, self.data
        t = self.cfg["task"]
        rng = self.rng
        mujoco.mj_resetData(m, d)
        self._set_width(w)
        dx0 = float(rng.uniform(*t["reset_dx_range"]))
        p0 = float(rng.uniform(*t["reset_pressure_range"]))
        jitter = rng.uniform(-0.002, 0.002, size=2)
        q0 = hs.nominal_posture()
        # open pinch around the centre, object at the centre (the BioTacs clear it by ~3 mm)
        dz_open = w + hs.CONTACT_OFFSET + 0.006
        ti, tt = self.ctrl.reset_targets(dx0, dz_open, jitter)
        center = 0.5 * (ti + tt)
        self.ctrl.set_posture(q0)
        self.ctrl.solve(ti, tt, iters=80)
        self._teleport()
        qa = self._obj_qadr
        d.qpos[qa : qa + 3] = (center[0], 0.5 * hs.FINGER_SPACING, center[2])
        d.qpos[qa + 3 : qa + 7] = (1.0, 0.0, 0.0, 0.0)
        mujoco.mj_forward(m, d)
        self.biotac.reset()
        self.reset_reached = self._close_grip(p0)
        for _ in range(3):
            self._advance()
        self._correct_grip(p0)
        self.time = 0.0
        force, _ = self._contacts()
        self.biotac.reset(force)
        return self._make_obs()

    def _gap(self, finger):
        """Signed distance (m) between a BioTac and the object (negative: penetration)."""
        return mujoco.mj_geomDistance(self.model, self.data, self._biotac_ids[finger], self._obj_geom, 0.05, None)

    def _teleport(self):
        d = self.data
        d.qpos[self._qadr] = self.ctrl.q
        d.qvel[:] = 0.0
        d.ctrl[:] = self.ctrl.q
        mujoco.mj_kinematics(self.model, d)

    def _advance_pinned(self, pose):
        """One control period with the object held at ``pose`` (reset only)."""
        m, d = self.model, self.data
        qa, da = self._obj_qadr, self._obj_dadr
        d.ctrl[:] = self.ctrl.q
        for _ in range(self.n_sub):
            if self._stick is not None:
                self._update_friction()
            mujoco.mj_step(m, d)
            d.qpos[qa : qa + 7] = pose
            d.qvel[da : da + 6] = 0.0
        mujoco.mj_forward(m, d)

    def _close_grip(self, p0):
        """Close index and thumb on the object until avg pressure ~ p0; True if reached.

        1. kinematic approach (no physics): each tip target moves along z by its BioTac's
           distance to the object until both just touch;
        2. with gravity off, squeeze symmetrically (index down, thumb up) by an amount estimated
           from p0, corrected from the measured pressure after each settling period;
        3. gravity on. At most ``mujoco.settle_steps`` control periods are simulated.
        """
        m, d = self.model, self.data
        b = self.cfg["biotac"]
        for _ in range(12):
            gi, gt = self._gap(0), self._gap(3)
            if abs(gi) < 2e-4 and abs(gt) < 2e-4:
                break
            ti = self.ctrl.tip_index.copy()
            tt = self.ctrl.tip_thumb.copy()
            ti[2] -= gi
            tt[2] += gt
            self.ctrl.solve(ti, tt, iters=30)
            self._teleport()
        mujoco.mj_forward(m, d)
        qa = self._obj_qadr
        pose = d.qpos[qa : qa + 7].copy()
        k_est = 25.0 / 0.001  # avg pressure counts per m of squeeze (rough, corrected below)
        squeeze = p0 / k_est
        done = 0.0
        reached = False
        budget = int(self.cfg["mujoco"]["settle_steps"])
        m.opt.gravity[:] = 0.0
        try:
            for _ in range(4):
                # ramp the squeeze in over 4 periods, settle 4 periods, measure
                inc = (squeeze - done) / 4.0
                for k in range(8):
                    if budget <= 0:
                        break
                    if k < 4:
                        ti = self.ctrl.tip_index.copy()
                        tt = self.ctrl.tip_thumb.copy()
                        ti[2] -= 0.5 * inc
                        tt[2] += 0.5 * inc
                        self.ctrl.solve(ti, tt, iters=3)
                        done += inc
                    self._advance_pinned(pose)
                    budget -= 1
                force, _ = self._contacts()
                p = b["pdc_saturation"] * np.tanh(b["pdc_gain"] * force / b["pdc_saturation"])
                avg = 0.5 * (p[0] + p[3])
                if abs(avg - p0) < 0.15 * p0 and min(p[0], p[3]) > self.cfg["task"]["contact_lost_pressure"]:
                    reached = True
                    break
                if budget <= 0:
                    break
                squeeze = max(0.0, done + (p0 - avg) / k_est)
        finally:
            m.opt.gravity[:] = self._gravity
        return reached

    def _correct_grip(self, p0, periods=12):
        """After the release: nudge dz (at most 0.4 mm per period) until the grip pressure is
        near p0 and below the emergency level on every finger (squeezing with the object pinned
        does not predict the released grip exactly, notably for narrow objects)."""
        b = self.cfg["biotac"]
        t = self.cfg["task"]
        k_est = 25.0 / 0.001
        for _ in range(periods):
            force, _ = self._contacts()
            p = b["pdc_saturation"] * np.tanh(b["pdc_gain"] * force / b["pdc_saturation"])
            avg = 0.5 * (p[0] + p[3])
            if abs(avg - p0) <= 0.2 * p0 and p.max() < 0.8 * t["emergency_pressure"]:
                break
            err = avg - p0
            if p.max() >= 0.8 * t["emergency_pressure"]:
                err = max(err, 0.2 * p0)
            ddz = float(np.clip(err / k_est, -0.0004, 0.0004))  # > 0: open
            self.ctrl.apply((0.0, ddz))
            self._advance()

    def step(self, action):
        mm = self.ctrl.metric(self._delayed(action))
        self.ctrl.apply(mm)
        self._advance()
        return self._make_obs()

    def open_grip(self):
        self.ctrl.open_step()
        self._advance()
        return self._make_obs()

    def observation(self):
        return self._obs

    # --- rendering ----------------------------------------------------------------------
    def render(self, width=640, height=480, camera="oblique"):
        """RGB image (height, width, 3) uint8 of the current state (offscreen, MUJOCO_GL)."""
        if self._renderer is None or self._renderer.width != width or self._renderer.height != height:
            if self._renderer is not None:
                self._renderer.close()
            self._renderer = mujoco.Renderer(self.model, height=height, width=width)
        self._renderer.update_scene(self.data, camera=camera)
        return self._renderer.render()

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
