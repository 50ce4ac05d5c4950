"""Gymnasium environment of the pinch-stabilisation task: ``dexrl_ros/PinchStabilize-v0``.

Observation: the normalised state s = (s1, s2, s3) in [0, 1]^3 (eq 4.1, see
:mod:`dexrl_ros.sim.task`), float32. Action: (change of dx, change of dz) in [-0.1, 0.1]^2
(normalised; metric scale ``task.action_scale`` m per unit). Reward: eq 4.2, minus
``task.terminal_cost`` on an early termination. ``terminated`` on over-pressure, workspace exit or
contact loss. The time limit is Gymnasium's: the env never truncates by itself;
``gymnasium.make("dexrl_ros/PinchStabilize-v0")`` wraps it in ``TimeLimit`` with
``max_episode_steps`` = the shipped sim.yaml's ``task.episode_steps`` (100), as Gymnasium's MuJoCo
envs are registered; :func:`make_env` does the same with a config of your own.

``info`` holds the raw signals: raw_state (dx m, p~, dx_d m), dx, dz (m), avg_pressure,
pressure (4,), pdc (4,), normal_force (4,) N, fingertip_positions (4, 3), object_width,
termination_reason (name; ``reason`` is the same, kept for older code), reason_code (int), step,
time, action, and the reward terms (as Gymnasium's MuJoCo envs give ``reward_ctrl`` etc.), which
add up to the reward: reward_dx = -W_s0 (s1 - s3)^2, reward_pressure = -W_s1 p~^2,
reward_ctrl = -a^T W_a a, reward_terminal = -task.terminal_cost on an early termination, else 0.
``reset(options=...)`` accepts ``object_width`` (m) and ``dx_desired`` (m).

Constructor: ``PinchStabilizeEnv(backend=None, config=None, render_mode=None, width=640,
height=480, camera_name="oblique")``; backend 'mujoco' | 'kinematic' (default: the config's
``backend``), config None (the shipped sim.yaml), a dict or a YAML path. ``render_mode=None`` by
default; ``"rgb_array"`` renders the MuJoCo backend offscreen. Without ``MUJOCO_GL`` set, the
GL platform is chosen here: with no display (no DISPLAY / WAYLAND_DISPLAY) EGL, else OSMesa, of
those whose library is installed; an error names each platform tried and why it failed.
"""

import ctypes.util
import os

import gymnasium
import numpy as np
from gymnasium import spaces

from . import task
from .backend import make_backend
from .config import load_config

ENV_ID = "dexrl_ros/PinchStabilize-v0"

#: offscreen GL platforms tried, in order, when MUJOCO_GL is not set and there is no display
HEADLESS_GL = ("egl", "osmesa")
_GL_LIBRARY = {"egl": "EGL", "osmesa": "OSMesa", "glfw": "glfw"}


def gl_candidates(environ=None):
    """GL platforms to try for offscreen rendering, best first: MUJOCO_GL when the user set it
    (or PYOPENGL_PLATFORM, which fixes PyOpenGL's platform), else glfw then the headless ones with
    a display, else only the headless ones (EGL, OSMesa)."""
    environ = os.environ if environ is None else environ
    chosen = (environ.get("MUJOCO_GL") or environ.get("PYOPENGL_PLATFORM") or "").strip().lower()
    if chosen:
        return [chosen]
    if environ.get("DISPLAY") or environ.get("WAYLAND_DISPLAY"):
        return ["glfw", *HEADLESS_GL]
    return list(HEADLESS_GL)


def _gl_context_class(name):
    if name == "egl":
        from mujoco.egl import GLContext
    elif name == "osmesa":
        from mujoco.osmesa import GLContext
    elif name == "glfw":
        from mujoco.glfw import GLContext
    else:
        raise ValueError(f"unknown GL platform {name!r} (MUJOCO_GL must be egl, osmesa or glfw)")
    return GLContext


def make_gl_context(width, height, environ=None):
    """(platform name, current mujoco GLContext) for an offscreen buffer of width x height.

    A platform whose library is not installed is skipped without importing it (PyOpenGL fixes its
    platform on first import, so a failed EGL import would also spoil OSMesa). RuntimeError
    names every platform tried and why each failed."""
    tried = []
    for name in gl_candidates(environ):
        lib = _GL_LIBRARY.get(name)
        if lib and name != "glfw" and ctypes.util.find_library(lib) is None:
            tried.append(f"{name}: lib{lib} not found")
            continue
        try:
            ctx = _gl_context_class(name)(width, height)
            ctx.make_current()
            return name, ctx
        except Exception as exc:  # no device, no display, missing library: say which and go on
            tried.append(f"{name}: {type(exc).__name__}: {exc}")
    raise RuntimeError(
        "offscreen rendering needs an OpenGL context, and none could be made (tried "
        + "; ".join(tried)
        + "). Install EGL (Debian: apt-get install libegl1 libgl1-mesa-dri) or OSMesa "
        "(apt-get install libosmesa6), or set MUJOCO_GL to a platform that works here."
    )


class OffscreenRenderer:
    """RGB images of a MuJoCo model/data from a named camera, with its own GL context."""

    def __init__(self, model, width, height, camera_name):
        import mujoco

        self._mj = mujoco
        if model.vis.global_.offwidth < width:
            model.vis.global_.offwidth = width
        if model.vis.global_.offheight < height:
            model.vis.global_.offheight = height
        cam_id = mujoco.mj_name2id(model, mujoco.mjtObj.mjOBJ_CAMERA, camera_name)
        if cam_id < 0:
            names = [model.camera(i).name for i in range(model.ncam)]
            raise ValueError(f"camera_name {camera_name!r} is not a camera of the model; one of {names}")
        self.platform, self._ctx = make_gl_context(width, height)
        self._scene = mujoco.MjvScene(model, maxgeom=10000)
        self._con = mujoco.MjrContext(model, mujoco.mjtFontScale.mjFONTSCALE_150)
        mujoco.mjr_setBuffer(mujoco.mjtFramebuffer.mjFB_OFFSCREEN, self._con)
        self._rect = mujoco.MjrRect(0, 0, width, height)
        self._opt = mujoco.MjvOption()
        self._cam = mujoco.MjvCamera()
        self._cam.type = mujoco.mjtCamera.mjCAMERA_FIXED
        self._cam.fixedcamid = cam_id
        self._pixels = np.zeros((height, width, 3), dtype=np.uint8)

    def render(self, model, data):
        mj = self._mj
        self._ctx.make_current()
        mj.mjv_updateScene(model, data, self._opt, None, self._cam, mj.mjtCatBit.mjCAT_ALL, self._scene)
        mj.mjr_render(self._rect, self._scene, self._con)
        mj.mjr_readPixels(self._pixels, None, self._rect, self._con)
        return np.flipud(self._pixels).copy()

    def close(self):
        if self._ctx is not None:
            self._con.free()
            self._ctx.free()
            self._ctx = None


class PinchStabilizeEnv(gymnasium.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, backend=None, config=None, render_mode=None, width=640, height=480, camera_name="oblique"):
        cfg = load_config(config)
        if backend is not None:
            if backend not in ("mujoco", "kinematic"):
                raise ValueError(f"unknown backend {backend!r}: "
                                 "parameter 'backend' must be one of ('mujoco', 'kinematic')")
            cfg["backend"] = backend
        # only the MuJoCo backend has a scene to render; the instance says so (check_env reads it)
        self.metadata = dict(type(self).metadata, render_modes=["rgb_array"] if cfg["backend"] == "mujoco" else [])
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']} with backend "
                             f"{cfg['backend']!r}, got {render_mode!r}")
        self.cfg = cfg
        self.render_mode = render_mode
        self.width, self.height, self.camera_name = int(width), int(height), str(camera_name)
        self.hand = make_backend(cfg["backend"], cfg)
        self._renderer = None
        b = float(cfg["task"]["action_bound"])
        self.action_space = spaces.Box(low=-b, high=b, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(low=0.0, high=1.0, shape=(3,), dtype=np.float32)
        #: the task's episode length (sim.yaml task.episode_steps): TimeLimit's max_episode_steps
        self.episode_steps = int(cfg["task"]["episode_steps"])
        self.dx_desired = float(cfg["task"]["dx_desired"])
        self._step = 0
        self._last = None

    def _reward_terms(self, state, action, code):
        """Eq 4.2 split into its terms, each computed by task.reward itself with the other terms'
        inputs at their neutral value (the reward is a sum of independent quadratic terms), so
        the equation stays in one function; the terms add up to the step's reward."""
        s = np.asarray(state, float)
        zero = np.zeros(2)
        return {
            "reward_dx": task.reward([s[0], 0.5, s[2]], zero, self.cfg),          # p~ = 0
            "reward_pressure": task.reward([s[2], s[1], s[2]], zero, self.cfg),  # dx = dx_d
            "reward_ctrl": task.reward([s[2], 0.5, s[2]], action, self.cfg),      # state terms 0
            "reward_terminal": task.terminal_reward(0.0, code, self.cfg),
        }

    def _info(self, obs, ev, a=None):
        return {
            "raw_state": ev["raw_state"],
            "dx": float(obs.relative_tip[0]),
            "dz": float(obs.relative_tip[1]),
            "avg_pressure": float(ev["avg_pressure"]),
            "pressure": obs.pressure.copy(),
            "pdc": obs.pdc.copy(),
            "normal_force": obs.normal_force.copy(),
            "fingertip_positions": obs.fingertip_positions.copy(),
            "object_width": float(obs.object_width),
            "dx_desired": self.dx_desired,
            "termination_reason": ev["reason"],
            "reason": ev["reason"],
            "reason_code": int(ev["code"]),
            "step": self._step,
            "time": float(obs.time),
            "action": None if a is None else a.copy(),
            **self._reward_terms(ev["state"], np.zeros(2) if a is None else a, int(ev["code"])),
        }

    def reset(self, *, seed=None, options=None):
        super().reset(seed=seed)
        options = dict(options or {})
        width = options.pop("object_width", None)
        dxd = options.pop("dx_desired", None)
        if options:
            raise ValueError(f"unknown reset option(s) {sorted(options)}; known: object_width, dx_desired")
        if dxd is None:
            self.dx_desired = task.sample_dx_desired(self.np_random, self.cfg)
        else:
            dxd = float(dxd)
            lo, hi = self.cfg["task"]["dx_range"]
            if not (np.isfinite(dxd) and lo <= dxd <= hi):
                raise ValueError(f"reset option 'dx_desired' must lie in task.dx_range {[lo, hi]}, got {dxd!r}")
            self.dx_desired = dxd
        obs = self.hand.reset(seed=int(self.np_random.integers(2**31 - 1)), object_width=width)
        self._step = 0
        ev = task.evaluate(obs, np.zeros(2), self.dx_desired, self.cfg)
        self._last = obs
        return ev["state"].astype(np.float32), self._info(obs, ev)

    def step(self, action):
        a = task.check_action(action, self.cfg)
        a = np.clip(a, -self.cfg["task"]["action_bound"], self.cfg["task"]["action_bound"])
        obs = self.hand.step(a)
        self._step += 1
        ev = task.evaluate(obs, a, self.dx_desired, self.cfg)
        terminated = ev["code"] != task.NONE
        self._last = obs
        # truncated is always False: the time limit is TimeLimit's (gymnasium.make / make_env)
        return ev["state"].astype(np.float32), float(ev["reward"]), bool(terminated), False, self._info(obs, ev, a)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        if self._renderer is None:
            self._renderer = OffscreenRenderer(self.hand.model, self.width, self.height, self.camera_name)
        return self._renderer.render(self.hand.model, self.hand.data)

    def close(self):
        if self._renderer is not None:
            self._renderer.close()
            self._renderer = None
        self.hand.close()


def max_episode_steps():
    """The registered time limit: the shipped sim.yaml's task.episode_steps."""
    return int(load_config(None)["task"]["episode_steps"])


def make_env(backend=None, config=None, render_mode=None, max_episode_steps=None, **kwargs):
    """``gymnasium.make`` of the registered env with the time limit of ``config`` (its
    task.episode_steps) unless ``max_episode_steps`` is given."""
    if max_episode_steps is None:
        max_episode_steps = int(load_config(config)["task"]["episode_steps"])
    return gymnasium.make(ENV_ID, backend=backend, config=config, render_mode=render_mode,
                          max_episode_steps=max_episode_steps, **kwargs)
