"""The MjSpec-built model and the dynamics options at their defaults are today's behaviour, bit for
bit: the compiled model (every array of MjModel, opt, vis, stat, the names) and seeded rollouts of
both backends equal digests recorded from the former text-built model (test/sim/reference.py,
test/data/sim_reference.json), before the builder and the dynamics options changed."""

import json
import sys
from pathlib import Path

import mujoco
import numpy as np
import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import reference  # noqa: E402

from dexrl_ros.sim import hand_spec as hs  # noqa: E402
from dexrl_ros.sim.config import load_config  # noqa: E402
from dexrl_ros.sim.model import FINGER_JOINT_CLASSES, THUMB_JOINT_CLASSES, build_model, model_spec  # noqa: E402

REF = json.loads(reference.REFERENCE.read_text())


def test_reference_was_recorded_with_this_mujoco():
    # the digests are exact bytes: another MuJoCo release may legitimately differ in the last bit
    assert REF["mujoco_version"] == mujoco.__version__, "the pinned mujoco changed: re-check, then re-record"


@pytest.mark.parametrize("case", sorted(reference.MODEL_CASES))
def test_compiled_model_bit_identical(case):
    now = reference.model_digest(build_model(load_config(reference.MODEL_CASES[case])))
    assert len(now) > 600
    assert reference.diff(REF["models"][case], now) == []


@pytest.mark.parametrize("case", sorted(reference.ROLLOUT_CASES))
def test_rollout_bit_identical(case):
    backend, config = reference.ROLLOUT_CASES[case]
    assert reference.diff(REF["rollouts"][case], reference.rollout_digest(backend, config)) == []


def test_digest_notices_a_one_ulp_change():
    """The comparison above can fail: one ulp in one gain is a different model."""
    m = build_model(load_config())
    m.actuator_gainprm[3, 0] = np.nextafter(m.actuator_gainprm[3, 0], 1e9)
    assert reference.diff(REF["models"]["default"], reference.model_digest(m)) == ["actuator_gainprm"]


def test_joint_range_and_ctrlrange_live_in_one_default_class():
    spec = model_spec(load_config())
    classes = FINGER_JOINT_CLASSES * 3 + THUMB_JOINT_CLASSES
    for jn, cls_name, (lo, hi) in zip(hs.JOINT_NAMES, classes, hs.joint_ranges()):
        cls = spec.find_default(cls_name)
        np.testing.assert_array_equal(cls.joint.range, cls.actuator.ctrlrange)
        np.testing.assert_allclose(cls.joint.range, (lo, hi), atol=1e-6)
        assert spec.joint(jn).classname.name == cls_name
        assert spec.actuator(f"act_{jn}").classname.name == cls_name
        # the elements carry no range of their own: they are the class's
        np.testing.assert_array_equal(spec.joint(jn).range, cls.joint.range)
        np.testing.assert_array_equal(spec.actuator(f"act_{jn}").ctrlrange, cls.actuator.ctrlrange)
