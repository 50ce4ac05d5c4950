"""Messages <-> the core's plain data (dicts and numpy arrays).

The learning core serialises a Gaussian policy as a dict of flat lists
(:meth:`dexrl_ros.learning.policy.GaussianPolicy.to_dict`); ``dexrl_msgs/PolicyParams`` carries
exactly those fields, so a receiver rebuilds the policy without any other file.
"""

import numpy as np

from dexrl_msgs.msg import FeatureSpec, PolicyParams

_KIND_TO_MSG = {"grid": FeatureSpec.KIND_GRID, "centres": FeatureSpec.KIND_CENTRES}
_MSG_TO_KIND = {v: k for k, v in _KIND_TO_MSG.items()}


def policy_to_msg(d: dict, stamp=None) -> PolicyParams:
    """A GaussianPolicy dict -> PolicyParams."""
    if d.get("kind", "gaussian") != "gaussian":
        raise ValueError(f"policy kind {d.get('kind')!r}: only Gaussian policies travel as PolicyParams")
    f = d["features"]
    spec = FeatureSpec(kind=_KIND_TO_MSG[f["kind"]], dim=len(f["variances"]))
    spec.lower = [float(x) for x in f["lower"]]
    spec.upper = [float(x) for x in f["upper"]]
    spec.counts = [int(x) for x in f["counts"]]
    spec.variances = [float(x) for x in f["variances"]]
    spec.centres = np.asarray(f["centres"], float).ravel()
    msg = PolicyParams(policy_id=str(d.get("policy_id", "")), iteration=int(d.get("iteration", 0)),
                       action_dim=int(d["action_dim"]), features=spec)
    msg.theta_mu = np.asarray(d["theta_mu"], float).ravel()
    msg.sigma = np.asarray(d["sigma"], float).ravel()
    msg.action_lower = np.asarray(d["action_low"], float).ravel()
    msg.action_upper = np.asarray(d["action_high"], float).ravel()
    if stamp is not None:
        msg.header.stamp = stamp
    return msg


def msg_to_policy_dict(msg: PolicyParams) -> dict:
    """PolicyParams -> GaussianPolicy dict (not validated: GaussianPolicy.from_dict does that)."""
    f = msg.features
    if f.kind not in _MSG_TO_KIND:
        raise ValueError(f"features.kind: unknown feature kind {f.kind}")
    if f.dim != len(f.variances):
        raise ValueError(f"features.dim: {f.dim}, but {len(f.variances)} variances")
    return {
        "kind": "gaussian",
        "features": {
            "kind": _MSG_TO_KIND[f.kind],
            "lower": list(f.lower),
            "upper": list(f.upper),
            "counts": list(f.counts),
            "variances": list(f.variances),
            "centres": list(f.centres),
        },
        "action_dim": int(msg.action_dim),
        "theta_mu": list(msg.theta_mu),
        "sigma": list(msg.sigma),
        "action_low": list(msg.action_lower),
        "action_high": list(msg.action_upper),
        "iteration": int(msg.iteration),
        "policy_id": msg.policy_id,
    }
