"""Digests of the compiled MuJoCo model and of seeded rollouts of both backends, to check that a
refactoring (the MJCF builder) or a new option at its default changes nothing, bit for bit.

``python test/sim/reference.py`` rewrites test/data/sim_reference.json from the current code. It
was recorded once, before the model builder moved from edited XML text to ``mujoco.MjSpec``
and before the dynamics options existed; do not re-record it to make a failing test pass.

A digest is the SHA-256 of the raw bytes of every numeric array (and the repr of every scalar),
per field, so a failure names the field that changed.
"""

import hashlib
import json
import sys
from pathlib import Path

import numpy as np

REFERENCE = Path(__file__).resolve().parents[1] / "data" / "sim_reference.json"

#: configs whose compiled models are compared (a shape variant and non-default numbers too)
MODEL_CASES = {
    "default": {},
    "cylinder": {"object": {"shape": "cylinder", "width": 0.025}},
    "numbers": {"object": {"mass": 0.05, "friction": 0.7},
                "mujoco": {"kp": 7.0, "kv": 0.2, "joint_damping": 0.03, "armature": 0.001, "force_limit": 0.5}},
}


def _h(value):
    a = np.ascontiguousarray(value)
    return hashlib.sha256(a.dtype.str.encode() + str(a.shape).encode() + a.tobytes()).hexdigest()[:24]


def _struct_digest(obj, prefix):
    out = {}
    for name in sorted(dir(obj)):
        if name.startswith("_"):
            continue
        try:
            v = getattr(obj, name)
        except Exception:
            continue
        if isinstance(v, np.ndarray):
            out[prefix + name] = _h(v)
        elif isinstance(v, bytes):  # the names buffer
            out[prefix + name] = hashlib.sha256(v).hexdigest()[:24]
        elif isinstance(v, (bool, int, float, np.integer, np.floating)):
            out[prefix + name] = repr(v)
    return out


def model_digest(model):
    """{field: digest} of a compiled MjModel: every array, plus opt, vis (nested) and stat."""
    out = _struct_digest(model, "")
    out.update(_struct_digest(model.opt, "opt."))
    out.update(_struct_digest(model.stat, "stat."))
    for part in ("global_", "quality", "headlight", "map", "scale", "rgba"):
        out.update(_struct_digest(getattr(model.vis, part), f"vis.{part}."))
    return out


OBS_FIELDS = ("joint_positions", "joint_velocities", "joint_efforts", "joint_targets", "fingertip_positions",
              "relative_tip", "pdc", "tdc", "tac", "pac", "electrodes", "pressure", "normal_force",
              "object_width", "object_position", "time")


def rollout(backend, config=None, seeds=(0, 1, 2), steps=60, open_steps=3):
    """Per field, the stacked observations of a seeded run: per seed a reset, ``steps`` steps of
    random actions in +-0.15 (beyond the bound: the clipping is exercised), ``open_steps``
    open_grip calls."""
    from dexrl_ros.sim.backend import make_backend

    hand = make_backend(backend, config)
    rec = {f: [] for f in OBS_FIELDS}
    try:
        for seed in seeds:
            rng = np.random.default_rng(1000 + seed)
            frames = [hand.reset(seed=seed)]
            for _ in range(steps):
                frames.append(hand.step(rng.uniform(-0.15, 0.15, size=2)))
            for _ in range(open_steps):
                frames.append(hand.open_grip())
            for o in frames:
                for f in OBS_FIELDS:
                    rec[f].append(np.asarray(getattr(o, f)))
    finally:
        hand.close()
    return {f: np.stack(v) for f, v in rec.items()}


def rollout_digest(backend, config=None, **kw):
    return {f: _h(v) for f, v in rollout(backend, config, **kw).items()}


ROLLOUT_CASES = {
    "mujoco": ("mujoco", None),
    "kinematic": ("kinematic", None),
    "mujoco_width_range": ("mujoco", {"object": {"width_range": [0.02, 0.04]}}),
}


def current():
    import mujoco

    from dexrl_ros.sim.config import load_config
    from dexrl_ros.sim.model import build_model

    return {
        "mujoco_version": mujoco.__version__,
        "models": {k: model_digest(build_model(load_config(c))) for k, c in MODEL_CASES.items()},
        "rollouts": {k: rollout_digest(b, c) for k, (b, c) in ROLLOUT_CASES.items()},
    }


def diff(ref, now):
    """Names of the fields whose digests differ (or that are missing on either side)."""
    keys = set(ref) | set(now)
    return sorted(k for k in keys if ref.get(k) != now.get(k))


if __name__ == "__main__":
    data = current()
    REFERENCE.write_text(json.dumps(data, indent=1, sort_keys=True) + "\n")
    print(f"wrote {REFERENCE}: {sum(len(v) for v in data['models'].values())} model fields, "
          f"{sum(len(v) for v in data['rollouts'].values())} rollout fields", file=sys.stderr)
