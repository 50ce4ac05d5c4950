"""BioTac model and the simulated pinch: pressures where (and only where) the object is pressed."""

import numpy as np
import pytest

from dexrl_ros.sim import biotac
from dexrl_ros.sim.backend import make_backend
from dexrl_ros.sim.config import load_config

NOISELESS = {
    "biotac": {k: 0.0 for k in ("pdc_noise", "pac_noise", "tdc_noise", "tac_noise", "electrode_noise")}
}


def test_pdc_monotone_saturating_12bit():
    cfg = load_config(NOISELESS)
    m = biotac.BioTacModel(cfg, 0.01)
    rng = np.random.default_rng(0)
    forces = np.linspace(0.0, 200.0, 400)
    pdc = [m.step(np.array([f, 0, 0, 0]), np.tile([1.0, 0, 0], (4, 1)), rng)["pdc"][0] for f in forces]
    assert pdc[0] == 2000
    assert np.all(np.diff(pdc) >= 0) and pdc[-1] > pdc[1]
    assert max(pdc) <= 4095  # saturates within 12 bits
    np.testing.assert_allclose(pdc[1] - 2000, 100.0 * forces[1], atol=1)  # gain 100 counts/N


def test_pac_responds_to_force_changes_only():
    cfg = load_config(NOISELESS)
    m = biotac.BioTacModel(cfg, 0.01)
    rng = np.random.default_rng(0)
    d = np.tile([1.0, 0, 0], (4, 1))
    still = m.step(np.zeros(4), d, rng)["pac"]
    assert still.shape == (4, 22) and np.all(still == 2048)
    touch = m.step(np.array([2.0, 0, 0, 0]), d, rng)["pac"]
    assert touch[0].max() > 2048 + 50 and np.all(touch[1:] == 2048)
    for _ in range(5):
        held = m.step(np.array([2.0, 0, 0, 0]), d, rng)["pac"]
    assert np.abs(held[0] - 2048).max() <= 1  # constant force: AC channel back at baseline


def test_electrodes_depend_on_contact_location():
    cfg = load_config(NOISELESS)
    m = biotac.BioTacModel(cfg, 0.01)
    rng = np.random.default_rng(0)
    dirs = biotac.ELECTRODE_DIRS
    for j in (0, 8, 14, 17):
        cd = np.tile(dirs[j], (4, 1))
        e = m.step(np.array([2.0, 0, 0, 0]), cd, rng)["electrodes"]
        drop = m.e_base - e[0]
        assert np.argmax(drop) == j  # the electrode under the contact changes most
        assert np.all(np.abs(e[1] - m.e_base) <= 0.5)  # untouched finger at baseline
    assert dirs.shape == (19, 3)


@pytest.fixture(scope="module")
def hand():
    h = make_backend("mujoco", load_config())
    yield h
    h.close()


def test_closed_pinch_raises_index_and_thumb_not_ring(hand):
    base = hand.cfg["biotac"]["pdc_baseline"]
    noise = hand.cfg["biotac"]["pdc_noise"]
    obs = hand.reset(seed=4)
    for _ in range(10):
        obs = hand.step(np.zeros(2))
    assert obs.pdc[0] > base + 20 and obs.pdc[3] > base + 20
    assert abs(obs.pdc[2] - base) <= 6 * noise
    assert obs.normal_force[2] == 0.0 and obs.normal_force[0] > 0.1 and obs.normal_force[3] > 0.1
    assert obs.pdc.dtype == np.int32 and obs.pac.shape == (4, 22) and obs.electrodes.shape == (4, 19)
    assert np.all((obs.electrodes >= 0) & (obs.electrodes <= 4095))
    # open the grip: the object is released, all fingers back at baseline
    for _ in range(40):
        obs = hand.open_grip()
    assert np.all(np.abs(obs.pdc - base) <= 6 * noise)


def test_pressing_harder_increases_pdc_monotonically(hand):
    obs = hand.reset(seed=5)
    levels = []
    for _ in range(6):
        for _ in range(3):
            obs = hand.step(np.array([0.0, -0.1]))  # close dz by 3 x 0.5 mm
        vals = []
        for _ in range(5):
            obs = hand.step(np.zeros(2))
            vals.append(0.5 * (obs.pressure[0] + obs.pressure[3]))
        levels.append(np.mean(vals))
    assert np.all(np.diff(levels) > 0), levels


def test_kinematic_pressure_segments(cfg):
    from dexrl_ros.sim import task

    off = 0.017
    w = 0.03
    d0 = w + off
    p = lambda d: task.kinematic_pressure(d, w, cfg, off)  # noqa: E731
    assert p(d0 + 0.001) == 0.0  # IV: contact lost
    assert p(d0 - 0.003) == pytest.approx(cfg["task"]["p_desired"])  # optimum at II/III border
    assert 0 < p(d0 - 0.0015) < cfg["task"]["p_desired"]  # III rising
    assert cfg["task"]["p_desired"] < p(d0 - 0.004) < cfg["kinematic"]["p_max"]  # II steeper
    assert p(d0 - 0.006) == cfg["kinematic"]["p_max"] > cfg["task"]["emergency_pressure"]  # I
    ds = np.linspace(d0 - 0.008, d0 + 0.002, 200)
    assert np.all(np.diff([p(d) for d in ds]) <= 1e-9)  # non-increasing with distance
