"""Policy improvement steps of policy iteration (thesis Fig 3.1, §2.5), one class each.

:class:`~dexrl_ros.learning.iteration.PolicyIteration` evaluates the current policy with LSTD and
then hands Q (features and theta) and the latest batch to its improvement object::

    step = improvement.improve(q_features, theta_q, s, a, (action_low, action_high), iteration)
    step.policy, step.kl, step.eta

* :class:`ACREPS` -- AC-REPS (eq 2.18-2.21): weights from the dual, then the Gaussian policy of
  eq 2.17 fitted by weighted regression (eq 2.20, with a small ridge) and covariance (eq 2.21).
* :class:`EpsilonGreedy` -- the greedy policy of Q with random actions with probability epsilon
  (the baseline of Fig 3.4).
* :class:`Greedy` -- the greedy policy of Q (epsilon = 0).

Each is built from the learner config (:func:`improvement_from_config`, ``improvement: acreps |
epsilon_greedy | greedy``) or directly, and serialises to a plain dict of its settings
(``to_dict`` / :func:`improvement_from_dict`), which checkpoints store. A new improvement step is
a new subclass with a ``kind``, registered in :data:`IMPROVEMENTS`. The steps keep no state
between iterations: the same inputs give the same policy.
"""

from __future__ import annotations

from typing import NamedTuple

import numpy as np

from .acreps import acreps_weights, weighted_covariance, weighted_mean_fit
from .policy import GaussianPolicy, GreedyPolicy


class Step(NamedTuple):
    """What an improvement step returns: the new policy and, for AC-REPS, the achieved KL(p || q)
    and the dual's eta (NaN for the greedy steps)."""

    policy: object
    kl: float
    eta: float


class Improvement:
    """Base class: ``kind`` names the step in configs and dicts; subclasses implement
    :meth:`improve`, :meth:`to_dict` and :meth:`from_config`."""

    kind = ""

    def improve(self, q_features, theta_q, s, a, action_box, iteration, chunk_size=4096):
        """The new policy from Q = phi(s, a) theta_q and the batch (s (N, Ds), a (N, da)) drawn
        from the current policy. ``action_box`` = (low, high); the policy is named ``it<iteration>``."""
        raise NotImplementedError

    def to_dict(self):
        raise NotImplementedError

    @classmethod
    def from_config(cls, cfg):
        raise NotImplementedError

    def __eq__(self, other):
        return type(other) is type(self) and other.to_dict() == self.to_dict()

    def __repr__(self):
        args = ", ".join(f"{k}={v!r}" for k, v in self.to_dict().items() if k != "kind")
        return f"{type(self).__name__}({args})"


def q_values_chunked(q_features, s, a, theta, chunk_size):
    """Q(s_i, a_i) = phi(s_i, a_i) theta, ``chunk_size`` rows at a time (memory O(chunk x D))."""
    return np.concatenate([q_features.q_values(s[i:i + chunk_size], a[i:i + chunk_size], theta)
                           for i in range(0, s.shape[0], chunk_size)])


def _positive(name, v):
    v = float(v)
    if not (np.isfinite(v) and v > 0):
        raise ValueError(f"{name}: must be a positive finite number, got {v!r}")
    return v


def _nonnegative(name, v):
    v = float(v)
    if not (np.isfinite(v) and v >= 0):
        raise ValueError(f"{name}: must be a finite number >= 0, got {v!r}")
    return v


class ACREPS(Improvement):
    """AC-REPS (thesis §2.5): the dual of eq 2.18 on the batch's Q values and state features gives
    the weights of eq 2.19 (KL(p || q) <= kl_bound); the new Gaussian policy (eq 2.17) has the mean
    of the weighted ridge regression of eq 2.20 (``ridge`` on the normalised-weight normal
    equations; the thesis gives none) and the weighted covariance of eq 2.21 plus
    ``min_variance`` I (keeps Sigma positive definite when the weights collapse)."""

    kind = "acreps"

    def __init__(self, kl_bound=0.1, ridge=1e-6, min_variance=1e-12):
        self.kl_bound = _positive("kl_bound", kl_bound)
        self.ridge = _nonnegative("ridge", ridge)
        self.min_variance = _nonnegative("min_variance", min_variance)

    @classmethod
    def from_config(cls, cfg):
        return cls(cfg["kl_bound"], cfg["ridge"], cfg["min_variance"])

    def to_dict(self):
        return {"kind": self.kind, "kl_bound": self.kl_bound, "ridge": self.ridge,
                "min_variance": self.min_variance}

    def improve(self, q_features, theta_q, s, a, action_box, iteration, chunk_size=4096):
        q = q_values_chunked(q_features, s, a, theta_q, chunk_size)
        phi_s = q_features.state(s)
        res = acreps_weights(q, phi_s, self.kl_bound)
        theta_mu = weighted_mean_fit(phi_s, a, res.weights, self.ridge)
        sigma = weighted_covariance(phi_s, a, res.weights, theta_mu)
        sigma = sigma + self.min_variance * np.eye(sigma.shape[0])
        policy = GaussianPolicy(q_features.state, theta_mu, sigma, action_box[0], action_box[1], iteration,
                                policy_id=f"it{iteration}")
        return Step(policy, res.kl, res.eta)


class EpsilonGreedy(Improvement):
    """The greedy policy of Q (argmax over the action box on a grid of ``grid_points`` per
    dimension, refined locally, see :class:`GreedyPolicy`); with probability ``epsilon`` a
    uniformly random action instead."""

    kind = "epsilon_greedy"

    def __init__(self, epsilon=0.1, grid_points=21):
        epsilon = float(epsilon)
        if not 0.0 <= epsilon <= 1.0:
            raise ValueError(f"epsilon_greedy: must be in [0, 1], got {epsilon!r}")
        if int(grid_points) < 2:
            raise ValueError(f"greedy_grid_points: need at least 2, got {grid_points!r}")
        self.epsilon = epsilon
        self.grid_points = int(grid_points)

    @classmethod
    def from_config(cls, cfg):
        return cls(cfg["epsilon_greedy"], cfg["greedy_grid_points"])

    def to_dict(self):
        return {"kind": self.kind, "epsilon": self.epsilon, "grid_points": self.grid_points}

    def improve(self, q_features, theta_q, s, a, action_box, iteration, chunk_size=4096):
        policy = GreedyPolicy(q_features, theta_q, action_box[0], action_box[1], self.epsilon, self.grid_points,
                              iteration=iteration, policy_id=f"it{iteration}")
        return Step(policy, float("nan"), float("nan"))


class Greedy(EpsilonGreedy):
    """The greedy policy of Q, no random actions (epsilon-greedy with epsilon = 0)."""

    kind = "greedy"

    def __init__(self, grid_points=21):
        super().__init__(0.0, grid_points)

    @classmethod
    def from_config(cls, cfg):
        return cls(cfg["greedy_grid_points"])

    def to_dict(self):
        return {"kind": self.kind, "grid_points": self.grid_points}


IMPROVEMENTS = {cls.kind: cls for cls in (ACREPS, EpsilonGreedy, Greedy)}


def improvement_from_config(cfg):
    """The improvement step named by a validated learner config's ``improvement`` key."""
    kind = cfg["improvement"]
    if kind not in IMPROVEMENTS:
        raise ValueError(f"improvement: must be one of {tuple(IMPROVEMENTS)}, got {kind!r}")
    return IMPROVEMENTS[kind].from_config(cfg)


def improvement_from_dict(d):
    """Rebuild an improvement step from its :meth:`Improvement.to_dict`; ValueError naming a bad field."""
    if not isinstance(d, dict):
        raise ValueError(f"improvement: expected a dict, got {type(d).__name__}")
    kind = d.get("kind")
    if kind not in IMPROVEMENTS:
        raise ValueError(f"improvement.kind: must be one of {tuple(IMPROVEMENTS)}, got {kind!r}")
    args = {k: v for k, v in d.items() if k != "kind"}
    try:
        return IMPROVEMENTS[kind](**args)
    except TypeError as exc:
        raise ValueError(f"improvement: bad fields for {kind!r} ({exc})") from None
