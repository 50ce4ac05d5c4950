"""dexrl_ros: learning dexterous manipulation primitives (LSTD + AC-REPS) on a simulated
Allegro hand with BioTac fingertips, as a ROS 2 Jazzy node graph.

Layout (functional core, thin shell):

- ``dexrl_ros.learning``  -- the learning core of the thesis (features, LSTD, AC-REPS, policies,
  policy iteration, the toy system of eq 3.1). numpy/scipy only, no ROS import.
- ``dexrl_ros.experiments`` -- reproductions of the thesis's chapter-3 figures.
- ``dexrl_ros.sim``       -- the simulated hand (MuJoCo and kinematic backends), the BioTac model and
  the pinch-stabilisation task (thesis ch. 4) as a Gymnasium environment. No ROS import.
- ``dexrl_ros.nodes``     -- one thin rclpy node per module.
- ``dexrl_ros.cli``       -- the umbrella ``dexrl`` command.

Importing the package registers the Gymnasium environment ``dexrl_ros/PinchStabilize-v0``
(lazily: the simulator is imported only when the environment is made), with
``max_episode_steps`` = the shipped sim.yaml's ``task.episode_steps``: as in Gymnasium's MuJoCo
envs, ``TimeLimit`` truncates an episode, not the env.
"""

__version__ = "0.1.0"

ENV_ID = "dexrl_ros/PinchStabilize-v0"


def _register_env():
    try:
        import gymnasium
    except ImportError:  # gymnasium is a dependency; tolerate its absence for ROS-only use
        return
    if ENV_ID not in gymnasium.registry:
        try:
            from dexrl_ros.sim.config import DEFAULTS, load_config

            try:
                steps = int(load_config(None)["task"]["episode_steps"])
            except (OSError, ValueError):  # a broken or missing sim.yaml is reported when the env is made
                steps = int(DEFAULTS["task"]["episode_steps"])
        except ImportError:  # e.g. yaml missing
            return
        gymnasium.register(id=ENV_ID, entry_point="dexrl_ros.sim.env:PinchStabilizeEnv", max_episode_steps=steps)


_register_env()
