"""The built MuJoCo model matches the Allegro V4 specification and the numpy kinematics."""

import mujoco
import numpy as np
import pytest

from dexrl_ros.sim import hand_spec as hs
from dexrl_ros.sim.model import build_model

FINGER_RANGES = [(-0.47, 0.47), (-0.196, 1.61), (-0.174, 1.709), (-0.227, 1.618)]
THUMB_RANGES = [(0.263, 1.396), (-0.105, 1.163), (-0.189, 1.644), (-0.162, 1.719)]


@pytest.fixture(scope="module")
def model():
    from dexrl_ros.sim.config import load_config

    return build_model(load_config())


def test_joint_names_and_ranges_equal_spec(model):
    assert hs.JOINT_NAMES == tuple(f"joint_{i}.0" for i in range(16))
    expected = FINGER_RANGES * 3 + THUMB_RANGES
    for name, (lo, hi) in zip(hs.JOINT_NAMES, expected):
        j = model.joint(name)
        assert j.type[0] == mujoco.mjtJoint.mjJNT_HINGE
        assert model.jnt_limited[j.id]
        np.testing.assert_allclose(model.jnt_range[j.id], (lo, hi), atol=1e-9)
    # one position actuator per joint, target range = joint range, torque limited
    assert model.nu == 16
    for i, name in enumerate(hs.JOINT_NAMES):
        assert model.actuator_trnid[i, 0] == model.joint(name).id
        np.testing.assert_allclose(model.actuator_ctrlrange[i], model.jnt_range[model.joint(name).id])
        assert model.actuator_forcelimited[i] and model.actuator_forcerange[i, 1] > 0


def test_link_lengths_and_spacing_equal_spec(model):
    for finger, y in (("index", 0.0435), ("middle", 0.0), ("ring", -0.0435)):
        np.testing.assert_allclose(model.body(f"{finger}_base").pos, (0, y, 0), atol=1e-12)
        np.testing.assert_allclose(model.body(f"{finger}_proximal").pos, (0, 0, 0.0164), atol=1e-12)
        np.testing.assert_allclose(model.body(f"{finger}_medial").pos, (0, 0, 0.054), atol=1e-12)
        np.testing.assert_allclose(model.body(f"{finger}_distal").pos, (0, 0, 0.0384), atol=1e-12)
        np.testing.assert_allclose(model.site(f"{finger}_tip").pos, (0, 0, 0.0267), atol=1e-12)
    # stretched finger: tip 0.0164 + 0.054 + 0.0384 + 0.0267 above its base
    d = mujoco.MjData(model)
    mujoco.mj_kinematics(model, d)
    np.testing.assert_allclose(d.site("index_tip").xpos, (0, 0.0435, 0.1355), atol=1e-9)


def test_masses_inertias_damping_positive(model):
    hand = [b for b in range(model.nbody) if model.body(b).name not in ("world", "palm")]
    assert all(model.body_mass[b] > 0 for b in hand)
    assert np.all(model.body_inertia[hand] > 0)
    for name in hs.JOINT_NAMES:
        dof = model.jnt_dofadr[model.joint(name).id]
        assert model.dof_damping[dof] > 0 and model.dof_armature[dof] > 0


def test_palm_finger_contacts_excluded(model):
    palm = model.body("palm").id
    pairs = {(model.exclude_signature[i] >> 16, model.exclude_signature[i] & 0xFFFF) for i in range(model.nexclude)}
    for f in hs.FINGERS:
        b = model.body(f"{f}_proximal").id
        assert (palm, b) in pairs or (b, palm) in pairs


def test_numpy_kinematics_equal_mujoco(model):
    d = mujoco.MjData(model)
    rng = np.random.default_rng(0)
    r = hs.joint_ranges()
    chains = hs.build_chains()
    for _ in range(5):
        q = rng.uniform(r[:, 0], r[:, 1])
        for i, name in enumerate(hs.JOINT_NAMES):
            d.qpos[model.jnt_qposadr[model.joint(name).id]] = q[i]
        mujoco.mj_kinematics(model, d)
        for chain, f in zip(chains, hs.FINGERS):
            np.testing.assert_allclose(d.site(f"{f}_tip").xpos, chain.fk(q[list(chain.joint_ids)]), atol=1e-7)


def test_analytic_jacobian_matches_finite_differences():
    rng = np.random.default_rng(1)
    r = hs.joint_ranges()
    for chain in hs.build_chains():
        ids = list(chain.joint_ids)
        q = rng.uniform(r[ids, 0] + 0.05, r[ids, 1] - 0.05)
        _, J, _ = chain.fk_jac(q)
        Jn = np.zeros((3, 4))
        for i in range(4):
            dq = np.zeros(4)
            dq[i] = 1e-6
            Jn[:, i] = (chain.fk(q + dq) - chain.fk(q - dq)) / 2e-6
        np.testing.assert_allclose(J, Jn, atol=1e-8)


def test_dls_ik_reaches_reachable_targets():
    rng = np.random.default_rng(2)
    r = hs.joint_ranges()
    for chain in hs.build_chains():
        ids = list(chain.joint_ids)
        for _ in range(5):
            q_goal = rng.uniform(r[ids, 0] + 0.1, r[ids, 1] - 0.1)
            target = chain.fk(q_goal)
            q = chain.ik(q_goal + rng.normal(0, 0.05, 4), target, iters=100)
            assert np.all(q >= r[ids, 0]) and np.all(q <= r[ids, 1])
            np.testing.assert_allclose(chain.fk(q), target, atol=2e-4)
