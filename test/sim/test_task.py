"""Task functions (eq 4.1, 4.2, Fig 4.3, §4.3) and the control direction of both backends."""

import math

import numpy as np
import pytest

from dexrl_ros.sim import task
from dexrl_ros.sim.backend import make_backend
from dexrl_ros.sim.config import load_config


def test_state_normalisation_and_p_tilde(cfg):
    lo, hi = cfg["task"]["dx_range"]
    p_d = cfg["task"]["p_desired"]
    raw, s = task.task_state(0.0, p_d, 0.0, cfg)
    np.testing.assert_allclose(raw, [0.0, 0.0, 0.0])
    np.testing.assert_allclose(s, [0.5, 0.5, 0.5])
    raw, s = task.task_state(lo, 2 * p_d, hi, cfg)
    assert raw[1] == pytest.approx(math.tanh(math.pi))
    np.testing.assert_allclose(s[[0, 2]], [0.0, 1.0])
    _, s = task.task_state(10 * hi, 0.0, 0.0, cfg)
    assert np.all((s >= 0) & (s <= 1))
    assert task.p_tilde(0.0, p_d) == pytest.approx(-math.tanh(math.pi))
    # tanh concentrates resolution around p_d
    assert (task.p_tilde(1.1 * p_d, p_d) - task.p_tilde(p_d, p_d)
            > task.p_tilde(2.1 * p_d, p_d) - task.p_tilde(2.0 * p_d, p_d))


def test_reward_eq_4_2(cfg):
    s = np.array([0.7, 0.25, 0.5])
    a = np.array([0.1, -0.05])
    expected = -((0.7 - 0.5) ** 2 + (2 * 0.25 - 1) ** 2) - 100 * (0.1**2 + 0.05**2)
    assert task.reward(s, a, cfg) == pytest.approx(expected)
    assert task.reward(np.array([0.5, 0.5, 0.5]), np.zeros(2), cfg) == 0.0  # the goal
    assert task.terminal_reward(-1.0, "over_pressure", cfg) == pytest.approx(-1.0 - cfg["task"]["terminal_cost"])
    assert task.terminal_reward(-1.0, "none", cfg) == -1.0


def test_termination_reasons_from_signals(cfg):
    tips = np.array([[0.1, 0.0435, 0.07], [0.1, 0.0, 0.07], [0.04, -0.04, 0.12], [0.1, 0.02, 0.02]])
    ok = np.array([100.0, 50.0, 0.0, 100.0])
    assert task.termination_from_signals(ok, tips, 0.0, cfg) == task.NONE
    hot = ok.copy()
    hot[1] = cfg["task"]["emergency_pressure"] + 1
    assert task.termination_from_signals(hot, tips, 0.0, cfg) == task.OVER_PRESSURE
    assert task.termination_from_signals(ok, tips, cfg["task"]["dx_range"][1] + 1e-3, cfg) == task.WORKSPACE_EXIT
    far = tips.copy()
    far[3, 0] = cfg["task"]["workspace_max"][0] + 0.01
    assert task.termination_from_signals(ok, far, 0.0, cfg) == task.WORKSPACE_EXIT
    lost = ok.copy()
    lost[0] = 0.0
    assert task.termination_from_signals(lost, tips, 0.0, cfg) == task.CONTACT_LOST
    assert task.REASONS == {0: "none", 1: "over_pressure", 2: "workspace_exit", 3: "contact_lost"}
    th = task.thresholds(cfg)
    assert th["emergency_pressure"] == cfg["task"]["emergency_pressure"]
    np.testing.assert_array_equal(th["workspace_min"], cfg["task"]["workspace_min"])


@pytest.mark.parametrize("backend", ["kinematic", "mujoco"])
def test_ik_moves_dx_in_commanded_direction(backend):
    hand = make_backend(backend, load_config())
    for sign in (+1.0, -1.0):
        obs = hand.reset(seed=11)
        dx0 = obs.relative_tip[0]
        for _ in range(12):
            obs = hand.step(np.array([sign * 0.1, 0.0]))
        moved = obs.relative_tip[0] - dx0
        assert sign * moved > 0.002, (backend, sign, moved)  # >= 2 mm of the commanded 6 mm
    # dz likewise: opening increases dz (MuJoCo: first the squeeze into the object is released)
    obs = hand.reset(seed=12)
    dz0 = obs.relative_tip[1]
    for _ in range(16):
        obs = hand.step(np.array([0.0, 0.1]))
    assert obs.relative_tip[1] > dz0 + 0.002
    hand.close()


@pytest.mark.parametrize("backend", ["kinematic", "mujoco"])
def test_middle_mimics_index(backend):
    hand = make_backend(backend, load_config())
    obs = hand.reset(seed=3)
    for _ in range(5):
        obs = hand.step(np.array([0.05, -0.05]))
    np.testing.assert_allclose(obs.joint_targets[4:8], obs.joint_targets[0:4])
    hand.close()


@pytest.mark.parametrize("backend", ["kinematic", "mujoco"])
def test_observation_contract(backend):
    """The fields the ROS hand driver copies into messages: names, shapes, dtypes, units."""
    from dexrl_ros.sim import hand_spec

    hand = make_backend(backend, load_config())
    calls = (lambda: hand.reset(seed=0), lambda: hand.step(np.array([0.01, -0.01])), hand.open_grip)
    for call in calls:
        obs = call()
        assert obs is hand.observation()
        assert list(obs.joint_names) == [f"joint_{i}.0" for i in range(16)]
        for name in ("joint_positions", "joint_velocities", "joint_efforts", "joint_targets"):
            v = getattr(obs, name)
            assert v.shape == (16,) and v.dtype == np.float64 and np.all(np.isfinite(v))
        assert obs.fingertip_positions.shape == (4, 3) and obs.relative_tip.shape == (2,)
        np.testing.assert_allclose(
            obs.relative_tip, obs.fingertip_positions[0, [0, 2]] - obs.fingertip_positions[3, [0, 2]]
        )
        for name, shape in (("pdc", (4,)), ("tdc", (4,)), ("tac", (4,)), ("pac", (4, 22)), ("electrodes", (4, 19))):
            v = getattr(obs, name)
            assert v.shape == shape and v.dtype == np.int32 and v.min() >= 0 and v.max() <= 4095
        np.testing.assert_allclose(obs.pressure, obs.pdc - hand.cfg["biotac"]["pdc_baseline"])
        assert obs.normal_force.shape == (4,) and np.all(obs.normal_force >= 0)
        assert obs.object_position.shape == (3,) and 0.01 <= obs.object_width <= 0.05
    assert obs.time == pytest.approx(2 * hand.control_dt)
    assert hand.control_dt == 0.01 and len(hand_spec.FINGERS) == 4
    assert hand.thresholds["emergency_pressure"] == hand.cfg["task"]["emergency_pressure"]
    hand.close()
