"""Simulated Allegro hand with BioTac fingertips and the pinch-stabilisation task (thesis ch. 4).

Plain Python (numpy, mujoco, gymnasium); no ROS import. Entry points:

- :func:`dexrl_ros.sim.backend.make_backend` -> a :class:`~dexrl_ros.sim.backend.HandBackend`
  ("mujoco" or "kinematic") returning :class:`~dexrl_ros.sim.backend.HandObservation` frames;
- :mod:`dexrl_ros.sim.task` -- state (eq 4.1), reward (eq 4.2), termination, thresholds;
- :mod:`dexrl_ros.sim.config` -- defaults (= config/sim.yaml) and validation;
- :class:`dexrl_ros.sim.env.PinchStabilizeEnv` -- the Gymnasium environment.

``import dexrl_ros.sim`` imports numpy only; mujoco is imported when a MuJoCo backend is made.
"""

from .backend import HandBackend, HandObservation, make_backend  # noqa: F401
from .config import load_config  # noqa: F401
