"""The toy system of thesis §3.2 (eq 3.1) with the reward of eq 2.2, and episode collection.

State s = (x, x_d) in [0, 1]^2, action a = change of x in [-0.2, 0.2]. x_d is fixed within an
episode (drawn with the initial state). Next states are clipped to the state bounds.
"""

from __future__ import annotations

import numpy as np


def quadratic_reward(x, x_d, a, W_s, W_a):
    """r(s, a) = -(x - x_d)^T W_s (x - x_d) - a^T W_a a (eq 2.2); diagonal weights (scalars or vectors).

    x, x_d: (N, n); a: (N, da). Returns (N,).
    """
    e = np.asarray(x, dtype=float) - np.asarray(x_d, dtype=float)
    a = np.asarray(a, dtype=float)
    return -(e * e * W_s).sum(1) - (a * a * W_a).sum(1)


class ToySystem:
    """x' = x + a + N(0, sigma^2), x_d' = x_d (eq 3.1), states clipped to the bounds."""

    def __init__(self, noise_variance=0.0, W_s=1.0, W_a=1.0, state_lower=(0.0, 0.0), state_upper=(1.0, 1.0),
                 action_lower=(-0.2,), action_upper=(0.2,)):
        if noise_variance < 0:
            raise ValueError(f"noise_variance: must be >= 0, got {noise_variance!r}")
        self.noise_std = float(np.sqrt(noise_variance))
        self.W_s = float(W_s)
        self.W_a = float(W_a)
        self.state_lower = np.asarray(state_lower, dtype=float)
        self.state_upper = np.asarray(state_upper, dtype=float)
        self.action_lower = np.asarray(action_lower, dtype=float).ravel()
        self.action_upper = np.asarray(action_upper, dtype=float).ravel()

    def reward(self, s, a):
        """Eq 2.2 on the current state: -(x - x_d)^2 W_s - a^2 W_a."""
        return quadratic_reward(s[:, :1], s[:, 1:2], a, self.W_s, self.W_a)

    def step(self, s, a, rng):
        """Eq 3.1: x' = x + a + noise, x_d' = x_d; clipped to the state bounds."""
        s_next = s.copy()
        noise = self.noise_std * rng.standard_normal(s.shape[0]) if self.noise_std > 0 else 0.0
        s_next[:, 0] = s[:, 0] + a[:, 0] + noise
        return np.clip(s_next, self.state_lower, self.state_upper)

    def initial_states(self, n, rng):
        return rng.uniform(self.state_lower, self.state_upper, size=(n, self.state_lower.size))

    def uniform_policy(self):
        low, high = self.action_lower, self.action_upper
        return lambda s, rng: rng.uniform(low, high, size=(s.shape[0], low.size))

    def collect(self, policy, n_episodes, steps, rng):
        """Roll out ``n_episodes`` episodes of ``steps`` steps, all episodes in parallel.

        ``policy(states, rng) -> actions``. a' is the policy's action at s' (for the last step it is
        drawn at s' too; episodes are truncated, not terminal). Samples are episode-major.
        Returns dict s, a, r, s_next, a_next, terminal.
        """
        if n_episodes < 1 or steps < 1:
            raise ValueError("n_episodes/steps: need at least one episode of one step")
        s = self.initial_states(n_episodes, rng)
        a = policy(s, rng)
        out = {k: [] for k in ("s", "a", "r", "s_next", "a_next")}
        for _ in range(steps):
            r = self.reward(s, a)
            s2 = self.step(s, a, rng)
            a2 = policy(s2, rng)
            for k, v in zip(out, (s, a, r, s2, a2)):
                out[k].append(v)
            s, a = s2, a2
        res = {k: np.stack(v, axis=1).reshape(n_episodes * steps, -1) for k, v in out.items()}
        res["r"] = res["r"].ravel()
        res["terminal"] = np.zeros(n_episodes * steps, dtype=bool)
        return res

    def average_reward(self, policy, n_episodes, steps, rng):
        """Average per-step reward of ``policy`` over fresh episodes."""
        return float(self.collect(policy, n_episodes, steps, rng)["r"].mean())
