import os

import pytest

os.environ.setdefault("MUJOCO_GL", "egl")


@pytest.fixture
def cfg():
    from dexrl_ros.sim.config import load_config

    return load_config()
