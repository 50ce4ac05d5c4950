"""Gymnasium environment: checker (headless, no GL variable set), Gymnasium conventions (TimeLimit,
reward terms in info, render_mode), terminations, reproducibility, validation, long-run stability."""

import collections
import os
import subprocess
import sys

import gymnasium
import mujoco
import numpy as np
import pytest

import dexrl_ros  # noqa: F401  (registers the env id)
from dexrl_ros.sim import env as env_module
from dexrl_ros.sim import task
from dexrl_ros.sim.backend import make_backend
from dexrl_ros.sim.config import load_config
from dexrl_ros.sim.env import PinchStabilizeEnv, make_env

GL_VARIABLES = ("MUJOCO_GL", "PYOPENGL_PLATFORM", "DISPLAY", "WAYLAND_DISPLAY")

_CHECK_ENV_HEADLESS = """
import gymnasium, numpy as np, os
import dexrl_ros
from gymnasium.utils.env_checker import check_env
for backend in ("mujoco", "kinematic"):
    env = gymnasium.make(dexrl_ros.ENV_ID, backend=backend)
    assert env.unwrapped.render_mode is None
    check_env(env.unwrapped)   # made through gymnasium.make: also checks every declared render mode
    env.close()
env = gymnasium.make(dexrl_ros.ENV_ID, render_mode="rgb_array", width=160, height=120)
env.reset(seed=0)
img = env.render()
print("platform", env.unwrapped._renderer.platform, "shape", img.shape, img.dtype, "std", float(img.std()))
print("MUJOCO_GL", os.environ.get("MUJOCO_GL"))
env.close()
"""


def test_check_env_passes_headless_without_any_gl_variable():
    """A fresh process on this display-less machine, no MUJOCO_GL / PYOPENGL_PLATFORM / DISPLAY:
    check_env passes on both backends, render checks included, and the MuJoCo hand renders."""
    env = {k: v for k, v in os.environ.items() if k not in GL_VARIABLES}
    r = subprocess.run([sys.executable, "-c", _CHECK_ENV_HEADLESS], env=env, capture_output=True, text=True,
                       timeout=240)
    assert r.returncode == 0, r.stdout + r.stderr
    line = [x for x in r.stdout.splitlines() if x.startswith("platform")][0].split()
    assert line[1] in env_module.HEADLESS_GL, r.stdout
    assert line[3:6] == ["(120,", "160,", "3)"] and line[6] == "uint8", r.stdout
    assert float(line[-1]) > 5.0, "the rendered image is flat: nothing drawn"
    assert "MUJOCO_GL None" in r.stdout  # chosen by the env, not by setting the user's environment


def test_render_mode_defaults_to_none_and_only_mujoco_renders():
    env = PinchStabilizeEnv(backend="kinematic")
    assert env.render_mode is None and env.metadata["render_modes"] == []
    env.reset(seed=0)
    assert env.render() is None
    with pytest.raises(ValueError, match="render_mode"):
        PinchStabilizeEnv(backend="kinematic", render_mode="rgb_array")
    with pytest.raises(ValueError, match="render_mode"):
        PinchStabilizeEnv(backend="mujoco", render_mode="human")
    assert PinchStabilizeEnv.metadata["render_modes"] == ["rgb_array"]


def test_gl_platform_choice_and_error_names_what_was_tried(monkeypatch):
    assert env_module.gl_candidates({}) == ["egl", "osmesa"]
    assert env_module.gl_candidates({"DISPLAY": ":0"}) == ["glfw", "egl", "osmesa"]
    assert env_module.gl_candidates({"MUJOCO_GL": "osmesa", "DISPLAY": ":0"}) == ["osmesa"]
    assert env_module.gl_candidates({"PYOPENGL_PLATFORM": "egl"}) == ["egl"]
    monkeypatch.setattr(env_module.ctypes.util, "find_library", lambda name: None)
    with pytest.raises(RuntimeError) as err:
        env_module.make_gl_context(64, 64, environ={})
    text = str(err.value)
    assert "egl: libEGL not found" in text and "osmesa: libOSMesa not found" in text
    assert "libegl1" in text and "libosmesa6" in text and "MUJOCO_GL" in text
    with pytest.raises(RuntimeError, match="bogus: ValueError: unknown GL platform"):
        env_module.make_gl_context(64, 64, environ={"MUJOCO_GL": "bogus"})


def test_registered_with_time_limit_and_the_env_never_truncates_itself():
    spec = gymnasium.spec(dexrl_ros.ENV_ID)
    assert spec.max_episode_steps == load_config(None)["task"]["episode_steps"] == 100
    env = gymnasium.make(dexrl_ros.ENV_ID, backend="kinematic")
    obs, info = env.reset(seed=0)
    assert env.observation_space.contains(obs)
    assert env.action_space.shape == (2,) and env.action_space.high[0] == pytest.approx(0.1)
    steps, trunc, term = 0, False, False
    while not (trunc or term):
        obs, r, term, trunc, info = env.step(np.zeros(2, np.float32))
        steps += 1
    assert trunc and not term and steps == 100  # TimeLimit, at the registered limit
    env.close()
    raw = PinchStabilizeEnv(backend="kinematic")  # unwrapped: no time limit of its own
    raw.reset(seed=0)
    for _ in range(150):
        _, _, term, trunc, info = raw.step(np.zeros(2))
        assert trunc is False
        if term:
            break
    assert info["step"] > 100 or term
    short = make_env(backend="kinematic", config={"task": {"episode_steps": 7}})
    short.reset(seed=0)
    n = 0
    while True:
        *_, term, trunc, _ = short.step(np.zeros(2, np.float32))
        n += 1
        if term or trunc:
            break
    assert (n, trunc) == (7, True)


@pytest.mark.parametrize("backend", ["kinematic", "mujoco"])
def test_reward_terms_in_info_add_up_to_the_reward(backend):
    env = PinchStabilizeEnv(backend=backend)
    _, info = env.reset(seed=3)
    assert info["reward_ctrl"] == 0.0 and info["termination_reason"] == info["reason"] == "none"
    rng = np.random.default_rng(0)
    seen_terminal = False
    for _ in range(300):
        a = rng.uniform(-0.1, 0.1, 2)
        _, r, term, _, info = env.step(a)
        terms = [info[k] for k in ("reward_dx", "reward_pressure", "reward_ctrl", "reward_terminal")]
        assert sum(terms) == pytest.approx(r, rel=1e-12, abs=1e-12)
        assert all(t <= 0.0 for t in terms)
        w_a = env.cfg["task"]["w_action"]
        assert info["reward_ctrl"] == pytest.approx(-(w_a[0] * a[0] ** 2 + w_a[1] * a[1] ** 2))
        assert info["termination_reason"] == info["reason"]
        if term:
            assert info["reward_terminal"] == -env.cfg["task"]["terminal_cost"]
            assert info["termination_reason"] in ("over_pressure", "workspace_exit", "contact_lost")
            seen_terminal = True
            env.reset(seed=int(rng.integers(1000)))
        else:
            assert info["reward_terminal"] == 0.0
    assert seen_terminal
    env.close()


def _rollout(env, seed, n_steps=100):
    rng = np.random.default_rng(seed + 1000)
    obs, info = env.reset(seed=seed)
    out = [obs.copy()]
    rewards = []
    for _ in range(n_steps):
        obs, r, term, trunc, info = env.step(rng.uniform(-0.1, 0.1, 2))
        out.append(obs.copy())
        rewards.append(r)
        if term or trunc:
            break
    return np.array(out), np.array(rewards), info


@pytest.mark.parametrize("backend", ["kinematic", "mujoco"])
def test_same_seed_same_trajectory(backend):
    a = _rollout(PinchStabilizeEnv(backend=backend), seed=7)
    b = _rollout(PinchStabilizeEnv(backend=backend), seed=7)
    np.testing.assert_array_equal(a[0], b[0])
    np.testing.assert_array_equal(a[1], b[1])
    np.testing.assert_array_equal(a[2]["pdc"], b[2]["pdc"])
    c = _rollout(PinchStabilizeEnv(backend=backend), seed=8)
    assert len(c[0]) != len(a[0]) or not np.array_equal(c[0], a[0])


@pytest.mark.parametrize("backend,episodes", [("kinematic", 150), ("mujoco", 25)])
def test_random_episodes_terminate_with_documented_reasons(backend, episodes):
    env = make_env(backend=backend)  # TimeLimit truncates at task.episode_steps
    reasons = collections.Counter()
    for ep in range(episodes):
        obs, r, term, trunc, info = None, 0.0, False, False, {}
        _, info = env.reset(seed=ep)
        for k in range(200):
            obs, r, term, trunc, info = env.step(env.action_space.sample())
            if term or trunc:
                break
        assert term or trunc
        if term:
            assert info["reason"] in ("over_pressure", "workspace_exit", "contact_lost")
            assert task.REASON_CODES[info["reason"]] == info["reason_code"]
            assert r <= -env.unwrapped.cfg["task"]["terminal_cost"]  # high cost on the last sample
            reasons[info["reason"]] += 1
        else:
            assert info["reason"] == "none" and info["step"] == env.unwrapped.cfg["task"]["episode_steps"]
            reasons["truncated"] += 1
    assert reasons["over_pressure"] > 0 and reasons["contact_lost"] > 0, reasons


def test_each_reason_reachable_kinematic():
    env = PinchStabilizeEnv(backend="kinematic")
    for action, reason in (([0.0, -0.1], "over_pressure"), ([0.0, 0.1], "contact_lost")):
        env.reset(seed=1)
        for _ in range(100):
            _, _, term, _, info = env.step(np.array(action))
            if term:
                break
        assert info["reason"] == reason
    narrow = PinchStabilizeEnv(
        backend="kinematic",
        config={"task": {"dx_range": [-0.004, 0.004], "reset_dx_range": [0, 0], "dx_desired_range": [0, 0]}},
    )
    narrow.reset(seed=1)
    for _ in range(100):
        _, _, term, _, info = narrow.step(np.array([0.1, -0.0]))
        if term:
            break
    assert info["reason"] == "workspace_exit"


def test_bad_parameters_raise_clear_value_errors():
    with pytest.raises(ValueError, match="object.width"):
        load_config({"object": {"width": -0.01}})
    with pytest.raises(ValueError, match="backend"):
        make_backend("bullet")
    with pytest.raises(ValueError, match="backend"):
        load_config({"backend": "bullet"})
    with pytest.raises(ValueError, match="backend"):
        PinchStabilizeEnv(backend="bullet")
    with pytest.raises(ValueError, match="unknown configuration parameter 'task.foo'"):
        load_config({"task": {"foo": 1}})
    with pytest.raises(ValueError, match="mujoco.timestep"):
        load_config({"mujoco": {"timestep": 0.003}})
    with pytest.raises(ValueError, match="object.mass"):
        load_config({"object": {"mass": float("nan")}})
    env = PinchStabilizeEnv(backend="kinematic")
    env.reset(seed=0)
    with pytest.raises(ValueError, match="shape"):
        env.step(np.zeros(3))
    with pytest.raises(ValueError, match="finite"):
        env.step(np.array([np.nan, 0.0]))
    with pytest.raises(ValueError, match="object_width"):
        env.reset(seed=0, options={"object_width": -0.02})
    with pytest.raises(ValueError, match="dx_desired"):
        env.reset(seed=0, options={"dx_desired": 1.0})
    hand = make_backend("kinematic")
    with pytest.raises(ValueError, match="shape"):
        hand.step(np.zeros((2, 1)))
    with pytest.raises(ValueError, match="finite"):
        hand.step([np.inf, 0.0])


@pytest.mark.parametrize("backend", ["kinematic", "mujoco"])
def test_width_randomisation(backend):
    hand = make_backend(backend, load_config({"object": {"width_range": [0.02, 0.045]}}))
    widths = []
    for ep in range(6):
        obs = hand.reset(seed=ep)
        widths.append(obs.object_width)
        for _ in range(5):
            obs = hand.step(np.zeros(2))
        assert obs.pressure[0] > 5 and obs.pressure[3] > 5, (ep, obs.object_width, obs.pressure)
        # dz at the grip follows the width
        assert obs.relative_tip[1] == pytest.approx(obs.object_width + 0.02, abs=0.008)
    assert len(set(widths)) == 6 and 0.02 <= min(widths) and max(widths) <= 0.045
    assert make_backend(backend).reset(seed=0, object_width=0.04).object_width == 0.04


def test_long_random_command_run_stays_finite_and_stable():
    cfg = load_config({"object": {"width_range": [0.02, 0.045]}})
    hand = make_backend("mujoco", cfg)
    rng = np.random.default_rng(0)
    m, d = hand.model, hand.data
    bad = [mujoco.mjtWarning.mjWARN_BADQACC, mujoco.mjtWarning.mjWARN_BADQVEL, mujoco.mjtWarning.mjWARN_BADQPOS,
           mujoco.mjtWarning.mjWARN_CONTACTFULL, mujoco.mjtWarning.mjWARN_CNSTRFULL]
    warnings = 0
    hand.reset(seed=0)
    for k in range(3000):
        if k % 250 == 0:
            warnings += sum(d.warning[int(w)].number for w in bad)  # mj_resetData clears them
            hand.reset()
        # random commands, including saturated ones and e-stop style grip opening
        if rng.random() < 0.05:
            obs = hand.open_grip()
        else:
            obs = hand.step(rng.uniform(-0.3, 0.3, 2))
        assert np.all(np.isfinite(obs.joint_positions)) and np.all(np.isfinite(obs.fingertip_positions))
    assert np.all(np.isfinite(d.qpos)) and np.all(np.isfinite(d.qvel))
    warnings += sum(d.warning[int(w)].number for w in bad)
    assert warnings == 0
    # joints stay (nearly) within their ranges
    q = np.array([d.qpos[a] for a in hand._qadr])
    r = np.array([m.jnt_range[m.joint(n).id] for n in hand.joint_names])
    assert np.all(q >= r[:, 0] - 0.05) and np.all(q <= r[:, 1] + 0.05)


def test_config_file_equals_built_in_defaults():
    import yaml

    from dexrl_ros.sim.config import DEFAULTS, default_config_path

    with open(default_config_path()) as fh:
        data = yaml.safe_load(fh)
    assert data == DEFAULTS
    assert load_config(default_config_path()) == load_config()


def test_kinematic_open_grip_releases_and_reset_regrips():
    hand = make_backend("kinematic")
    obs = hand.reset(seed=2)
    assert obs.pressure[0] > 5 and obs.pressure[3] > 5 and abs(obs.pressure[2]) < 10
    t0 = obs.time
    for _ in range(10):
        obs = hand.open_grip()
    assert obs.time == pytest.approx(t0 + 10 * hand.control_dt)
    assert np.all(np.abs(obs.pressure) < 10) and np.all(obs.normal_force == 0)
    obs = hand.reset(seed=3)
    assert obs.time == 0.0 and obs.pressure[0] > 5
