"""Policies: the AC-REPS Gaussian policy (eq 2.17) and the greedy / epsilon-greedy baselines (§2.5).

Policy dict (``GaussianPolicy.to_dict``), the wire format for the policy executor -- every field a
plain scalar, string or flat list:

    kind         "gaussian"
    features     state-feature spec, see :meth:`RBFFeatures.to_dict`
                 (kind, lower, upper, counts, variances, centres)
    n_features   Ds
    action_dim   da
    theta_mu     Ds*da floats, row-major (Ds, da): mean(s) = phi(s) @ theta_mu
    sigma        da*da floats, row-major covariance
    action_low   da floats
    action_high  da floats
    iteration    int
    policy_id    str
"""

from __future__ import annotations

import numpy as np

from .features import MAX_FEATURES, ProductFeatures, RBFFeatures, _as_2d, feature_count, features_from_dict


def _flat(x):
    return np.asarray(x, dtype=float).ravel().tolist()


class GaussianPolicy:
    """pi(a|s) = N(a | phi(s) theta_mu, Sigma) (eq 2.17), actions clipped to [action_low, action_high]."""

    kind = "gaussian"

    def __init__(self, features, theta_mu, sigma, action_low, action_high, iteration=0, policy_id=""):
        self.features = features
        self.action_low = np.asarray(action_low, dtype=float).ravel()
        self.action_high = np.asarray(action_high, dtype=float).ravel()
        da = self.action_low.size
        theta_mu = np.asarray(theta_mu, dtype=float)
        sigma = np.asarray(sigma, dtype=float)
        self.theta_mu = theta_mu.reshape(-1, da) if theta_mu.ndim == 1 and da and theta_mu.size % da == 0 else theta_mu
        self.sigma = sigma.reshape(da, da) if sigma.ndim == 1 and sigma.size == da * da else sigma
        self.iteration = int(iteration)
        self.policy_id = str(policy_id)
        self.validate()
        self._chol = np.linalg.cholesky(self.sigma)

    @classmethod
    def initial(cls, features, action_low, action_high, std=None, policy_id="initial"):
        """N(0, Sigma_0) with Sigma_0 = diag(std^2); default std = half the action range (Fig 3.1)."""
        low = np.asarray(action_low, dtype=float).ravel()
        high = np.asarray(action_high, dtype=float).ravel()
        std = (high - low) / 2.0 if std is None else np.broadcast_to(np.asarray(std, dtype=float), low.shape)
        return cls(features, np.zeros((features.n_features, low.size)), np.diag(std**2), low, high, 0, policy_id)

    @property
    def action_dim(self):
        return self.action_low.size

    def validate(self):
        """Raise ValueError naming the problem: dimensions, non-finite values, Sigma not PD, bounds."""
        da = self.action_low.size
        if da == 0:
            raise ValueError("action_low: empty action dimension")
        if self.action_high.shape != self.action_low.shape:
            raise ValueError(f"action_high: {self.action_high.size} bounds, action_low has {da}")
        if not (np.all(np.isfinite(self.action_low)) and np.all(np.isfinite(self.action_high))):
            raise ValueError("action_low/action_high: must be finite")
        if np.any(self.action_high < self.action_low):
            raise ValueError("action_high: must be >= action_low")
        ds = self.features.n_features
        if self.theta_mu.shape != (ds, da):
            raise ValueError(f"theta_mu: expected shape ({ds}, {da}), got {self.theta_mu.shape}")
        if not np.all(np.isfinite(self.theta_mu)):
            raise ValueError("theta_mu: contains NaN or infinite values")
        if self.sigma.shape != (da, da):
            raise ValueError(f"sigma: expected shape ({da}, {da}), got {self.sigma.shape}")
        if not np.all(np.isfinite(self.sigma)):
            raise ValueError("sigma: contains NaN or infinite values")
        if not np.allclose(self.sigma, self.sigma.T, rtol=1e-9, atol=1e-12):
            raise ValueError("sigma: not symmetric")
        try:
            np.linalg.cholesky(self.sigma)
        except np.linalg.LinAlgError:
            raise ValueError("sigma: not positive definite") from None
        return self

    def mean(self, s, clip=True):
        """Mean action phi(s) theta_mu, (N, da); clipped to the action box unless clip=False."""
        m = self.features(_as_2d(s, self.features.dim, "states")) @ self.theta_mu
        return np.clip(m, self.action_low, self.action_high) if clip else m

    def sample(self, s, rng):
        """Draw a ~ N(phi(s) theta_mu, Sigma) for each state, clipped to the bounds. rng: numpy Generator."""
        m = self.mean(s, clip=False)
        a = m + rng.standard_normal(m.shape) @ self._chol.T
        return np.clip(a, self.action_low, self.action_high)

    def trace_sigma(self):
        return float(np.trace(self.sigma))

    def to_dict(self):
        return {
            "kind": "gaussian",
            "features": self.features.to_dict(),
            "n_features": int(self.features.n_features),
            "action_dim": int(self.action_dim),
            "theta_mu": _flat(self.theta_mu),
            "sigma": _flat(self.sigma),
            "action_low": _flat(self.action_low),
            "action_high": _flat(self.action_high),
            "iteration": self.iteration,
            "policy_id": self.policy_id,
        }

    @classmethod
    def from_dict(cls, d, max_features=MAX_FEATURES):
        """Rebuild from :meth:`to_dict` output (validates; raises ValueError naming a bad field).
        Sizes are checked before anything proportional to them is allocated: the feature count
        (at most ``max_features``) and theta_mu's length against it."""
        for key in ("features", "theta_mu", "sigma", "action_low", "action_high"):
            if key not in d:
                raise ValueError(f"{key}: missing from the policy dict")
        if d.get("kind", "gaussian") != "gaussian":
            raise ValueError(f"kind: expected 'gaussian', got {d.get('kind')!r}")
        n_features = feature_count(d["features"], max_features)
        low = np.asarray(d["action_low"], dtype=float).ravel()
        da = low.size
        if "action_dim" in d and int(d["action_dim"]) != da:
            raise ValueError(f"action_dim: {d['action_dim']} but action_low has {da} entries")
        if da == 0 or np.size(d["theta_mu"]) != n_features * da:
            raise ValueError(f"theta_mu: {np.size(d['theta_mu'])} values, expected {n_features} x {da}")
        features = features_from_dict(d["features"], max_features)
        theta = np.asarray(d["theta_mu"], dtype=float).ravel()
        if theta.size != features.n_features * da:
            raise ValueError(f"theta_mu: {theta.size} values, expected {features.n_features} x {da}")
        sigma = np.asarray(d["sigma"], dtype=float).ravel()
        if sigma.size != da * da:
            raise ValueError(f"sigma: {sigma.size} values, expected {da} x {da}")
        return cls(features, theta.reshape(-1, da), sigma.reshape(da, da), low, d["action_high"],
                   d.get("iteration", 0), d.get("policy_id", ""))


class GreedyPolicy:
    """Greedy (epsilon = 0) or epsilon-greedy policy from a linear Q on product features (§2.5).

    The greedy action maximises Q(s, .) over the action box: a grid of ``grid_points`` per action
    dimension, then ``refine_steps`` local grids (5 points per dimension) around the best point, each
    shrinking the step by 2. With probability ``epsilon`` a uniformly random action is taken.
    """

    kind = "epsilon_greedy"

    def __init__(self, q_features, theta, action_low, action_high, epsilon=0.0, grid_points=21,
                 refine_steps=8, iteration=0, policy_id=""):
        if not isinstance(q_features, ProductFeatures):
            raise ValueError("q_features: the greedy policy needs state-action ProductFeatures")
        if not (0.0 <= epsilon <= 1.0):
            raise ValueError(f"epsilon: must be in [0, 1], got {epsilon!r}")
        self.q_features = q_features
        self.theta = np.asarray(theta, dtype=float).ravel()
        if self.theta.size != q_features.n_features or not np.all(np.isfinite(self.theta)):
            raise ValueError(f"theta: need {q_features.n_features} finite values")
        self.action_low = np.asarray(action_low, dtype=float).ravel()
        self.action_high = np.asarray(action_high, dtype=float).ravel()
        if self.action_low.size != q_features.action.dim:
            raise ValueError("action_low: dimension does not match the action features")
        self.epsilon = float(epsilon)
        self.grid_points = int(grid_points)
        self.refine_steps = int(refine_steps)
        self.iteration = int(iteration)
        self.policy_id = str(policy_id)
        self._theta_m = self.theta.reshape(q_features.state.n_features, q_features.action.n_features)
        da = self.action_low.size
        axes = [np.linspace(lo, hi, self.grid_points) for lo, hi in zip(self.action_low, self.action_high)]
        self._grid = np.stack([m.ravel() for m in np.meshgrid(*axes, indexing="ij")], axis=1)
        self._step = (self.action_high - self.action_low) / max(self.grid_points - 1, 1)
        off = np.linspace(-1.0, 1.0, 5)
        self._offsets = np.stack([m.ravel() for m in np.meshgrid(*([off] * da), indexing="ij")], axis=1)

    @property
    def action_dim(self):
        return self.action_low.size

    def q(self, s, a):
        return self.q_features.q_values(s, a, self.theta)

    def greedy_action(self, s):
        """argmax_a Q(s, a) over the action box, (N, da)."""
        s = _as_2d(s, self.q_features.state.dim, "states")
        m = self.q_features.state(s) @ self._theta_m  # (N, Da)
        q = m @ self.q_features.action(self._grid).T  # (N, G)
        best = self._grid[np.argmax(q, axis=1)]
        best_q = q.max(axis=1)
        step = self._step.copy()
        n, da = best.shape
        for _ in range(self.refine_steps):
            cand = np.clip(best[:, None, :] + self._offsets[None, :, :] * step, self.action_low, self.action_high)
            fa = self.q_features.action(cand.reshape(-1, da)).reshape(n, cand.shape[1], -1)
            qc = np.einsum("nj,ncj->nc", m, fa)
            i = np.argmax(qc, axis=1)
            better = qc[np.arange(n), i] > best_q
            best = np.where(better[:, None], cand[np.arange(n), i], best)
            best_q = np.maximum(best_q, qc[np.arange(n), i])
            step = step / 2.0
        return best

    def mean(self, s, clip=True):
        return self.greedy_action(s)

    def sample(self, s, rng):
        a = self.greedy_action(s)
        if self.epsilon > 0:
            explore = rng.random(a.shape[0]) < self.epsilon
            rand = rng.uniform(self.action_low, self.action_high, size=a.shape)
            a = np.where(explore[:, None], rand, a)
        return a

    def trace_sigma(self):
        return float("nan")

    def to_dict(self):
        return {"kind": "epsilon_greedy", "q_features": self.q_features.to_dict(),
                "theta": _flat(self.theta), "epsilon": self.epsilon,
                "action_low": _flat(self.action_low), "action_high": _flat(self.action_high),
                "grid_points": self.grid_points, "refine_steps": self.refine_steps,
                "iteration": self.iteration, "policy_id": self.policy_id}

    @classmethod
    def from_dict(cls, d):
        return cls(features_from_dict(d["q_features"]), d["theta"], d["action_low"], d["action_high"],
                   d.get("epsilon", 0.0), d.get("grid_points", 21), d.get("refine_steps", 8),
                   d.get("iteration", 0), d.get("policy_id", ""))


def policy_from_dict(d):
    """Rebuild a GaussianPolicy or GreedyPolicy from its dict."""
    kind = d.get("kind", "gaussian")
    if kind == "gaussian":
        return GaussianPolicy.from_dict(d)
    if kind == "epsilon_greedy":
        return GreedyPolicy.from_dict(d)
    raise ValueError(f"kind: unknown policy kind {kind!r}")


__all__ = ["GaussianPolicy", "GreedyPolicy", "policy_from_dict", "RBFFeatures"]
