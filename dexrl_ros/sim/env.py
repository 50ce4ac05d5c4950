"""Gymnasium environment of the pinch-stabilisation task: ``dexrl_ros/PinchStabilize-v0``.

Observation: the normalised state s = (s1, s2, s3) in [0, 1]^3 (eq 4.1, see
:mod:`dexrl_ros.sim.task`), float32. Action: (change of dx, change of dz) in [-0.1, 0.1]^2
(normalised; metric scale ``task.action_scale`` m per unit). Reward: eq 4.2, minus
``task.terminal_cost`` on an early termination. ``terminated`` on over-pressure, workspace exit or
contact loss; ``truncated`` after ``task.episode_steps`` steps.

``info`` holds the raw signals: raw_state (dx m, p~, dx_d m), dx, dz (m), avg_pressure,
pressure (4,), pdc (4,), normal_force (4,) N, fingertip_positions (4, 3), object_width, reason
(name), reason_code (int), step, time. ``reset(options=...)`` accepts ``object_width`` (m) and
``dx_desired`` (m).

Constructor: ``PinchStabilizeEnv(backend=None, config=None, render_mode=None)``; backend
'mujoco' | 'kinematic' (default: the config's ``backend``), config a dict or a YAML path.
"""

import gymnasium
import numpy as np
from gymnasium import spaces

from . import task
from .backend import make_backend
from .config import load_config


class PinchStabilizeEnv(gymnasium.Env):
    metadata = {"render_modes": ["rgb_array"], "render_fps": 100}

    def __init__(self, backend=None, config=None, render_mode=None):
        cfg = load_config(config)
        if backend is not None:
            if backend not in ("mujoco", "kinematic"):
                raise ValueError(f"unknown backend {backend!r}: parameter 'backend' must be one of ('mujoco', 'kinematic')")
            cfg["backend"] = backend
        if render_mode is not None and render_mode not in self.metadata["render_modes"]:
            raise ValueError(f"render_mode must be None or one of {self.metadata['render_modes']}, got {render_mode!r}")
        self.cfg = cfg
        self.render_mode = render_mode
        self.hand = make_backend(cfg["backend"], cfg)
        b = float(cfg["task"]["action_bound"])
        self.action_space = spaces.Box(low=-b, high=b, shape=(2,), dtype=np.float32)
        self.observation_space = spaces.Box(low=0.0, high=1.0, shape=(3,), dtype=np.float32)
        self.episode_steps = int(cfg["task"]["episode_steps"])
        self.dx_desired = float(cfg["task"]["dx_desired"])
        self._step = 0
        self._last = None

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
            "reason": ev["reason"],
            "reason_code": int(ev["code"]),
            "step": self._step,
            "time": float(obs.time),
            "action": None if a is None else a.copy(),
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
        truncated = (not terminated) and self._step >= self.episode_steps
        self._last = obs
        return ev["state"].astype(np.float32), float(ev["reward"]), bool(terminated), bool(truncated), self._info(obs, ev, a)

    def render(self):
        if self.render_mode != "rgb_array":
            return None
        render = getattr(self.hand, "render", None)
        if render is None:
            raise ValueError("rendering needs the 'mujoco' backend")
        return render()

    def close(self):
        self.hand.close()
