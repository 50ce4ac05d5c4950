"""Policy iteration (thesis Fig 3.1): collect -> LSTD (policy evaluation) -> AC-REPS (improvement).

:class:`PolicyIteration` is stateful so a learner that receives samples in batches can drive it::

    pi = PolicyIteration(config)               # config: dict validated by learner_config()
    pi = PolicyIteration(config, improvement=Greedy())   # or any improvement step object
    pi.add_samples(s, a, r, s_next, a_next, terminal)   # any number of times
    report, policy = pi.iterate()              # one LSTD + improvement step
    pi.converged                               # tr(Sigma) < sigma_trace_tol or iteration cap
    d = pi.state_dict(); pi2 = PolicyIteration.from_state_dict(d)   # exact resume

The improvement step is an object (dexrl_ros.learning.improvement: ACREPS, EpsilonGreedy, Greedy),
built from ``cfg["improvement"]`` unless one is passed in; an object passed in wins over the
config's improvement keys (improvement, kl_bound, ridge, min_variance, epsilon_greedy,
greedy_grid_points), and checkpoints store it.

Data use: LSTD uses *all* samples so far through the incremental sums A_hat, b_hat (eq 3.2;
memory O(D^2)). The eq 2.16 lambda search holds out a random ``test_fraction`` of the samples: of
all batches (``lambda_heldout: all``), or of the newest batch only (``newest``: after each
iteration the held-out sums join the training sums). Held out on all batches, the search chose
lambda of 25..560 for several iterations in a row in some chapter-4 runs, and learning stalled;
held out on the newest batch, 16 of 16 in-process seeds converged (docs/results.md). The
improvement step uses the samples added since the last iterate() -- the batch drawn from the
current policy, i.e. the sampling distribution q of eq 2.19 -- bounded to the most recent
``reps_max_samples`` rows. Reusing older batches would make q a mixture of old policies and keep
the weighted covariance (eq 2.21) from shrinking, so tr(Sigma) could not serve as the termination
criterion of Fig 3.1. ``reps_data: window`` instead keeps the most recent ``reps_max_samples``
samples across iterations (all data of the toy experiment), for comparison.
"""

from __future__ import annotations

import json
import time

import numpy as np

from .config import learner_config
from .features import ProductFeatures, RBFFeatures, features_from_dict
from .improvement import Improvement, improvement_from_config, improvement_from_dict
from .lstd import LSTDAccumulator
from .policy import GaussianPolicy, policy_from_dict
from .samples import SAMPLE_KEYS, RecentSamples, check_transitions


class PolicyIteration:
    """Stateful policy iteration of Fig 3.1 (see the module docstring)."""

    def __init__(self, config, state_features=None, action_features=None, improvement=None):
        cfg = learner_config(config)
        self.config = cfg
        self.state_features = state_features or RBFFeatures.grid(
            cfg["state_lower"], cfg["state_upper"], cfg["state_grid"], cfg["bandwidth"], cfg["bandwidth_reading"])
        self.action_features = action_features or RBFFeatures.grid(
            cfg["action_lower"], cfg["action_upper"], cfg["action_grid"], cfg["bandwidth"], cfg["bandwidth_reading"])
        if self.state_features.dim != len(cfg["state_lower"]):
            raise ValueError("state_features: dimension does not match state_lower")
        if self.action_features.dim != len(cfg["action_lower"]):
            raise ValueError("action_features: dimension does not match action_lower")
        self.q_features = ProductFeatures(self.state_features, self.action_features)
        search = cfg["regularisation"] == "search"
        self.accumulator = LSTDAccumulator(self.q_features.n_features, cfg["gamma"],
                                           cfg["test_fraction"] if search else 0.0, cfg["chunk_size"])
        if improvement is not None and not isinstance(improvement, Improvement):
            raise ValueError(f"improvement: expected an Improvement object, got {type(improvement).__name__}")
        self.improvement = improvement if improvement is not None else improvement_from_config(cfg)
        self.rng = np.random.default_rng(cfg["seed"])
        self.policy = GaussianPolicy.initial(self.state_features, cfg["action_lower"], cfg["action_upper"],
                                             cfg["initial_std"], policy_id="it0")
        self.theta_q = None
        self.iteration = 0
        self.converged = False
        self.history = []
        self._batch = RecentSamples(cfg["reps_max_samples"], self.state_features.dim, self.action_features.dim)
        self._reward_sum = 0.0
        self._reward_count = 0

    # -- data -----------------------------------------------------------------------------------
    @property
    def n_samples(self):
        """Samples accumulated into A_hat, b_hat so far."""
        return self.accumulator.n_samples

    @property
    def n_pending(self):
        """Samples added since the last iterate() (all of them count, even beyond the AC-REPS cap)."""
        return int(self._reward_count)

    @property
    def n_reps_samples(self):
        """Samples kept for the next improvement step (bounded by reps_max_samples)."""
        return len(self._batch)

    def add_samples(self, s, a, r, s_next, a_next, terminal=None, improve=True):
        """Accumulate a batch (eq 3.2) and keep it for the next improvement step.

        s, s_next (N, Ds); a, a_next (N, da); r (N,); terminal (N,) bool (phi' = 0 where True).
        The learner's seeded RNG splits the rows train/test for the lambda search; features are
        evaluated chunk-wise, so memory does not grow with N beyond the inputs.
        ``improve=False``: LSTD only -- samples not drawn from the current policy (a fleet's
        stragglers) join A_hat, b_hat but not the improvement step's batch, and do not count as
        pending.
        """
        b = check_transitions(s, a, r, s_next, a_next, terminal, self.state_features.dim, self.action_features.dim)
        n = b["r"].size
        frac = self.accumulator.test_fraction
        is_test = self.rng.random(n) < frac if frac > 0 else np.zeros(n, dtype=bool)
        self.accumulator.add_transitions(self.q_features, b, is_test, self.config["chunk_size"])
        if not improve:
            return
        self._batch.add(b)
        self._reward_sum += float(b["r"].sum())
        self._reward_count += n

    # -- one iteration ----------------------------------------------------------------------------
    def iterate(self):
        """One pass of the loop of Fig 3.1: LSTD on all data so far (policy evaluation), then the
        improvement step on the latest batch (policy improvement).

        Returns (report dict, new policy). Report keys: iteration, n_samples, n_batch,
        average_reward (of the samples added since the last iterate), lam, kl, eta, trace_sigma,
        time_s, converged.
        """
        if self.n_pending == 0:
            raise ValueError("samples: no new samples since the last iterate(); call add_samples first")
        cfg = self.config
        t0 = time.perf_counter()
        # nothing is changed until both steps have succeeded: an iteration that raises (e.g. a
        # policy that fails validation) leaves this object as it was (the learner's rollback)
        theta, lam = self.accumulator.solve(cfg["regularisation"], cfg["lambda_fixed"],
                                            cfg["lambda_log10_bounds"], cfg["lambda_grid"])
        it = self.iteration + 1
        b = self._batch
        policy, kl, eta = self.improvement.improve(self.q_features, theta, b["s"], b["a"],
                                                   (cfg["action_lower"], cfg["action_upper"]), it,
                                                   cfg["chunk_size"])
        if cfg["lambda_heldout"] == "newest":
            # the next search is held out on the next batch only (drawn from the new policy)
            self.accumulator.fold_test_into_train()
        self.theta_q = theta
        trace = policy.trace_sigma()
        self.iteration = it
        self.policy = policy
        self.converged = bool((np.isfinite(trace) and trace < cfg["sigma_trace_tol"])
                              or it >= cfg["max_iterations"])
        report = {
            "iteration": it,
            "n_samples": int(self.n_samples),
            "n_batch": int(self._reward_count),
            "average_reward": self._reward_sum / self._reward_count,
            "lam": float(lam),
            "kl": float(kl),
            "eta": float(eta),
            "trace_sigma": float(trace),
            "time_s": time.perf_counter() - t0,
            "converged": self.converged,
        }
        self.history.append(report)
        if cfg["reps_data"] == "latest":
            self._batch.clear()
        self._reward_sum, self._reward_count = 0.0, 0
        return report, policy

    # -- checkpoints ----------------------------------------------------------------------------
    def state_dict(self):
        """Everything needed to resume exactly: numpy arrays, scalars and JSON strings.

        Keys: config_json, state_features_json, action_features_json, improvement_json,
        policy_json, history_json, rng_state_json (str); A_train, b_train, A_test, b_test,
        theta_q (arrays; theta_q empty before the first iteration); n_train, n_test, iteration (int); converged (bool);
        reward_sum (float), reward_count (int); batch_s, batch_a, batch_r, batch_s_next,
        batch_a_next, batch_terminal (arrays, empty when no batch is pending).
        Suitable for ``np.savez`` (see :meth:`save`). Checkpoints written before the improvement
        step was an object have no improvement_json; :meth:`from_state_dict` then builds it from
        the config, as that code did.
        """
        acc = self.accumulator
        d = {
            "config_json": json.dumps(self.config),
            "state_features_json": json.dumps(self.state_features.to_dict()),
            "action_features_json": json.dumps(self.action_features.to_dict()),
            "improvement_json": json.dumps(self.improvement.to_dict()),
            "policy_json": json.dumps(self.policy.to_dict()),
            "history_json": json.dumps(self.history),
            "rng_state_json": json.dumps(self.rng.bit_generator.state),
            "A_train": acc.A_train.copy(), "b_train": acc.b_train.copy(),
            "A_test": acc.A_test.copy(), "b_test": acc.b_test.copy(),
            "n_train": acc.n_train, "n_test": acc.n_test,
            "theta_q": np.zeros(0) if self.theta_q is None else self.theta_q.copy(),
            "iteration": self.iteration, "converged": self.converged,
            "reward_sum": self._reward_sum, "reward_count": self._reward_count,
        }
        d.update(self._batch.state_dict("batch_"))
        return d

    @classmethod
    def from_state_dict(cls, d):
        def s(key):
            v = d[key]
            return str(v.item() if isinstance(v, np.ndarray) else v)

        cfg = json.loads(s("config_json"))
        improvement = improvement_from_dict(json.loads(s("improvement_json"))) if "improvement_json" in d else None
        pi = cls(cfg, features_from_dict(json.loads(s("state_features_json"))),
                 features_from_dict(json.loads(s("action_features_json"))), improvement)
        acc = pi.accumulator
        for key in ("A_train", "b_train", "A_test", "b_test"):
            arr = np.array(d[key], dtype=float)
            if arr.shape != getattr(acc, key).shape:
                raise ValueError(f"{key}: shape {arr.shape} does not match the features ({getattr(acc, key).shape})")
            setattr(acc, key, arr)
        acc.n_train, acc.n_test = int(d["n_train"]), int(d["n_test"])
        theta = np.array(d["theta_q"], dtype=float)
        pi.theta_q = theta if theta.size else None
        pi.iteration = int(d["iteration"])
        pi.converged = bool(d["converged"])
        pi.history = json.loads(s("history_json"))
        pi.rng.bit_generator.state = json.loads(s("rng_state_json"))
        pi.policy = policy_from_dict(json.loads(s("policy_json")))
        pi._reward_sum, pi._reward_count = float(d["reward_sum"]), int(d["reward_count"])
        pi._batch.load_state_dict(d, "batch_")
        return pi

    def save(self, path):
        """Write :meth:`state_dict` to an .npz file (no pickling)."""
        np.savez(path, **{k: np.asarray(v) for k, v in self.state_dict().items()})

    @classmethod
    def load(cls, path):
        with np.load(path, allow_pickle=False) as z:
            return cls.from_state_dict({k: z[k] for k in z.files})


def run_policy_iteration(env_sampler, config, evaluate=None, state_features=None, action_features=None,
                         callback=None, improvement=None):
    """Plain loop of Fig 3.1 for offline/toy experiments.

    ``env_sampler(policy) -> dict(s, a, r, s_next, a_next, terminal)`` collects one batch with the
    current policy; ``evaluate(policy)`` (optional) returns a float, stored as
    report["evaluation"], or a dict merged into the report (the initial policy is evaluated as
    iteration 0). Runs until ``converged``.
    Returns (PolicyIteration, list of reports).
    """
    pi = PolicyIteration(config, state_features, action_features)
    reports = []
    def _eval(policy):
        v = evaluate(policy)
        return dict(v) if isinstance(v, dict) else {"evaluation": float(v)}

    if evaluate is not None:
        reports.append({"iteration": 0, "n_samples": 0, "trace_sigma": pi.policy.trace_sigma(),
                        **_eval(pi.policy)})
    while not pi.converged:
        batch = env_sampler(pi.policy)
        pi.add_samples(**{k: batch[k] for k in SAMPLE_KEYS if k in batch})
        report, policy = pi.iterate()
        if evaluate is not None:
            report.update(_eval(policy))
        reports.append(report)
        if callback is not None:
            callback(report)
    return pi, reports
