"""Fig 3.4 of the thesis: policy iteration on the toy system, AC-REPS vs epsilon-greedy (§3.2.2).

Both methods start from the same random policy N(0, Sigma_0) and, per repetition, see the same
random numbers for the first batch. Each iteration collects ``samples_per_iteration`` samples in
episodes of ``steps_per_episode`` steps, runs unregularised LSTD on all data so far (eq 3.2) and
improves the policy. After every iteration the policy is evaluated on ``eval_episodes`` episodes of
``eval_steps`` steps (fixed evaluation seed per repetition: common random numbers):
``eval_reward`` runs the policy as executed (Gaussian sample / epsilon-greedy), ``eval_reward_mean``
its deterministic version (Gaussian mean / greedy).
"""

from __future__ import annotations

import json
import os

import numpy as np

from ..learning.iteration import run_policy_iteration
from ..learning.toy import ToySystem
from . import write_csv

METHODS = ("acreps", "epsilon_greedy")
FIELDS = ("repetition", "method", "iteration", "n_samples", "eval_reward", "eval_reward_mean",
          "batch_reward", "trace_sigma", "kl", "lam")


def run_repetition(cfg, rep_seed, learner_overrides=None):
    """Both methods for one repetition; returns CSV row dicts (iteration 0 = the initial policy)."""
    rows = []
    ss = rep_seed if isinstance(rep_seed, np.random.SeedSequence) else np.random.SeedSequence(rep_seed)
    env_seed, eval_seed, learner_seed = (int(s.generate_state(1)[0]) for s in ss.spawn(3))
    toy = ToySystem(cfg["noise_variance"], cfg["W_s"], cfg["W_a"], cfg["learner"]["state_lower"],
                    cfg["learner"]["state_upper"], cfg["learner"]["action_lower"], cfg["learner"]["action_upper"])
    episodes = max(1, cfg["samples_per_iteration"] // cfg["steps_per_episode"])
    for method in METHODS:
        lc = dict(cfg["learner"])
        lc.update(learner_overrides or {})
        lc["improvement"] = method
        lc["seed"] = learner_seed
        rng = np.random.default_rng(env_seed)

        def sampler(policy):
            return toy.collect(lambda s, r: policy.sample(s, rng), episodes, cfg["steps_per_episode"], rng)

        def evaluate(policy):
            n, t = cfg["eval_episodes"], cfg["eval_steps"]
            stoch = toy.average_reward(lambda s, r: policy.sample(s, r), n, t, np.random.default_rng(eval_seed))
            det = toy.average_reward(lambda s, r: policy.mean(s), n, t, np.random.default_rng(eval_seed))
            return {"eval_reward": stoch, "eval_reward_mean": det}

        _, reports = run_policy_iteration(sampler, lc, evaluate=evaluate)
        nan = float("nan")
        for rep in reports:
            rows.append({"repetition": None, "method": method, "iteration": rep["iteration"],
                         "n_samples": rep["n_samples"], "eval_reward": rep["eval_reward"],
                         "eval_reward_mean": rep["eval_reward_mean"],
                         "batch_reward": rep.get("average_reward", nan), "trace_sigma": rep.get("trace_sigma", nan),
                         "kl": rep.get("kl", nan), "lam": rep.get("lam", nan)})
    return rows


def summarise(rows):
    """Mean and standard error of the evaluation reward per method and iteration."""
    out = {}
    for method in METHODS:
        sel = [r for r in rows if r["method"] == method]
        its = sorted({r["iteration"] for r in sel})
        curve = {}
        for key in ("eval_reward", "eval_reward_mean", "trace_sigma"):
            vals = [np.array([r[key] for r in sel if r["iteration"] == i], dtype=float) for i in its]
            curve[key] = [float(np.mean(v)) for v in vals]
            curve[key + "_se"] = [float(np.std(v, ddof=1) / np.sqrt(v.size)) if v.size > 1 else 0.0 for v in vals]
        curve["iterations"] = its
        out[method] = curve
    return out


def plot(summary, path, repetitions):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(1, 2, figsize=(9, 3.6))
    labels = {"acreps": "AC-REPS", "epsilon_greedy": "epsilon-greedy"}
    for method, c in summary.items():
        it = np.array(c["iterations"])
        for key, style in (("eval_reward", "-"), ("eval_reward_mean", ":")):
            m, se = np.array(c[key]), np.array(c[key + "_se"])
            lab = labels[method] + (" (as executed)" if key == "eval_reward" else " (mean/greedy action)")
            line, = axes[0].plot(it, m, style, label=lab)
            if key == "eval_reward":
                axes[0].fill_between(it, m - se, m + se, alpha=0.25, color=line.get_color())
    axes[0].set_xlabel("iteration")
    axes[0].set_ylabel("average reward (50-step episodes)")
    axes[0].set_title(f"learning curves, mean +- s.e. of {repetitions} runs", fontsize=9)
    axes[0].legend(fontsize=7)
    axes[0].grid(alpha=0.3)
    c = summary["acreps"]
    axes[1].semilogy(c["iterations"], c["trace_sigma"], "o-", ms=3)
    axes[1].set_xlabel("iteration")
    axes[1].set_ylabel("tr(Sigma) of the AC-REPS policy")
    axes[1].grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def run(cfg, seed, repetitions, out, learner_overrides=None, progress=True):
    """All repetitions; writes policy_iteration.csv, policy_iteration_summary.json, policy_iteration.png."""
    from tqdm import tqdm

    os.makedirs(out, exist_ok=True)
    rows = []
    seeds = np.random.SeedSequence(seed).spawn(repetitions)
    for rep in tqdm(range(repetitions), desc="policy-iteration", disable=not progress):
        for r in run_repetition(cfg, seeds[rep], learner_overrides):
            r["repetition"] = rep
            rows.append(r)
    write_csv(rows, os.path.join(out, "policy_iteration.csv"), FIELDS)
    summary = summarise(rows)
    with open(os.path.join(out, "policy_iteration_summary.json"), "w") as f:
        json.dump(summary, f, indent=1)
    plot(summary, os.path.join(out, "policy_iteration.png"), repetitions)
    return rows, summary
