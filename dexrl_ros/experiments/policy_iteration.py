"""Fig 3.4 of the thesis: policy iteration on the toy system, AC-REPS vs epsilon-greedy (§3.2.2).

Both methods start from the same random policy N(0, Sigma_0) and, per repetition, see the same
random numbers for the first batch. Each iteration collects ``samples_per_iteration`` samples in
episodes of ``steps_per_episode`` steps, runs unregularised LSTD on all data so far (eq 3.2) and
improves the policy. After every iteration the policy is evaluated on ``eval_episodes`` episodes of
``eval_steps`` steps (fixed evaluation seed per repetition: common random numbers):
``eval_reward`` runs the policy as executed (Gaussian sample / epsilon-greedy), ``eval_reward_mean``
its deterministic version (Gaussian mean / greedy).

The summary's ``final_reward`` is, per repetition, the mean ``eval_reward`` of the last
``FINAL_WINDOW`` iterations; its mean and standard error over repetitions are the figure's headline
number. :func:`compare` sets several runs (one setting changed at a time) side by side, with the
paired difference to the first: the runs share their random numbers repetition by repetition.
"""

from __future__ import annotations

import json
import os

import numpy as np

from ..learning.iteration import run_policy_iteration
from ..learning.toy import ToySystem
from . import write_csv

METHODS = ("acreps", "epsilon_greedy")
FINAL_WINDOW = 5
FIELDS = ("repetition", "method", "iteration", "n_samples", "eval_reward", "eval_reward_mean",
          "batch_reward", "trace_sigma", "kl", "lam")


def run_repetition(cfg, rep_seed, learner_overrides=None, methods=METHODS):
    """The methods (default both) for one repetition; returns CSV row dicts (iteration 0 = the
    initial policy). A method's rows do not depend on whether the other one ran."""
    rows = []
    ss = rep_seed if isinstance(rep_seed, np.random.SeedSequence) else np.random.SeedSequence(rep_seed)
    env_seed, eval_seed, learner_seed = (int(s.generate_state(1)[0]) for s in ss.spawn(3))
    toy = ToySystem(cfg["noise_variance"], cfg["W_s"], cfg["W_a"], cfg["learner"]["state_lower"],
                    cfg["learner"]["state_upper"], cfg["learner"]["action_lower"], cfg["learner"]["action_upper"])
    episodes = max(1, cfg["samples_per_iteration"] // cfg["steps_per_episode"])
    for method in methods:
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


def series(rows, method, key):
    """(repetitions, iterations, values (n_repetitions, n_iterations)) of one column of one method.

    A run that converged early (tr(Sigma) below the tolerance) keeps its last policy: its last
    value is carried forward to the largest iteration of any run, so every iteration's mean is
    over all repetitions (a plain per-iteration mean would drop the converged runs, good or bad).
    """
    sel = [r for r in rows if r["method"] == method]
    reps = sorted({int(r["repetition"]) for r in sel})
    its = list(range(max(int(r["iteration"]) for r in sel) + 1)) if sel else []
    values = np.full((len(reps), len(its)), np.nan)
    present = np.zeros(values.shape, dtype=bool)  # a NaN value (e.g. epsilon-greedy's kl) is not a gap
    index = {rep: i for i, rep in enumerate(reps)}
    for r in sel:
        i, j = index[int(r["repetition"])], int(r["iteration"])
        values[i, j] = float(r[key])
        present[i, j] = True
    for i in range(len(reps)):
        last = np.flatnonzero(present[i])
        if last.size:
            values[i, last[-1] + 1:] = values[i, last[-1]]
    return reps, its, values


def final_rewards(rows, method, window=FINAL_WINDOW):
    """Per repetition: the mean eval_reward of the last ``window`` iterations (early-converged runs
    carried forward, see :func:`series`). Returns (repetitions, values)."""
    reps, _, values = series(rows, method, "eval_reward")
    return reps, values[:, -window:].mean(axis=1) if reps else np.zeros(0)


def _mean_se(x):
    x = np.asarray(x, dtype=float)
    return float(np.mean(x)), float(np.std(x, ddof=1) / np.sqrt(x.size)) if x.size > 1 else 0.0


def summarise(rows):
    """Mean and standard error over repetitions of the evaluation reward per method and iteration
    (early-converged runs carried forward, see :func:`series`), and the final reward (see the
    module docstring). Rows need their repetition set."""
    out = {}
    for method in METHODS:
        if not any(r["method"] == method for r in rows):
            continue
        curve = {}
        for key in ("eval_reward", "eval_reward_mean", "trace_sigma"):
            reps, its, values = series(rows, method, key)
            stats = [_mean_se(values[:, j]) for j in range(len(its))]
            curve[key] = [m for m, _ in stats]
            curve[key + "_se"] = [se for _, se in stats]
        curve["iterations"] = its
        n_its = np.array([sum(1 for r in rows if r["method"] == method and int(r["repetition"]) == rep) - 1
                          for rep in reps])
        curve["converged_early"] = int(np.sum(n_its < its[-1]))
        _, final = final_rewards(rows, method)
        m, se = _mean_se(final)
        curve["final_reward"] = {"window": FINAL_WINDOW, "mean": m, "se": se, "per_repetition": final.tolist()}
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
    c = summary.get("acreps")
    if c is not None:
        axes[1].semilogy(c["iterations"], c["trace_sigma"], "o-", ms=3)
    axes[1].set_xlabel("iteration")
    axes[1].set_ylabel("tr(Sigma) of the AC-REPS policy")
    axes[1].grid(alpha=0.3, which="both")
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def run(cfg, seed, repetitions, out, learner_overrides=None, progress=True, methods=METHODS):
    """All repetitions; writes policy_iteration.csv, policy_iteration_summary.json, policy_iteration.png."""
    from tqdm import tqdm

    os.makedirs(out, exist_ok=True)
    rows = []
    seeds = np.random.SeedSequence(seed).spawn(repetitions)
    for rep in tqdm(range(repetitions), desc="policy-iteration", disable=not progress):
        for r in run_repetition(cfg, seeds[rep], learner_overrides, methods):
            r["repetition"] = rep
            rows.append(r)
    write_csv(rows, os.path.join(out, "policy_iteration.csv"), FIELDS)
    summary = summarise(rows)
    with open(os.path.join(out, "policy_iteration_summary.json"), "w") as f:
        json.dump(dict(summary, settings={"seed": seed, "repetitions": repetitions,
                                          "learner_overrides": dict(learner_overrides or {})}), f, indent=1)
    plot(summary, os.path.join(out, "policy_iteration.png"), repetitions)
    return rows, summary


def read_rows(out):
    """The rows of ``out/policy_iteration.csv`` (numbers as floats, repetition and iteration as int)."""
    import csv

    with open(os.path.join(out, "policy_iteration.csv"), newline="") as f:
        rows = list(csv.DictReader(f))
    for r in rows:
        for k in FIELDS:
            if k in ("repetition", "iteration", "n_samples"):
                r[k] = int(r[k])
            elif k != "method":
                r[k] = float(r[k])
    return rows


def compare(outs, method="acreps"):
    """Final reward of several runs of one method, and the paired difference to the first run.

    Returns one dict per run: out, repetitions, mean, se, median, diff, diff_se, worse (diff =
    this run minus the first, repetition by repetition, over the repetitions both have; worse = in
    how many of those this run ended lower; None for the first run). The final rewards are skewed
    (a few runs converge early to a poor policy), hence the median and the count beside the mean.
    """
    base_reps, base = final_rewards(read_rows(outs[0]), method)
    result = []
    for k, out in enumerate(outs):
        reps, final = final_rewards(read_rows(out), method)
        if not reps:
            raise ValueError(f"{out}: no rows of method {method!r}")
        m, se = _mean_se(final)
        row = {"out": out, "repetitions": len(reps), "mean": m, "se": se, "median": float(np.median(final)),
               "diff": None, "diff_se": None, "worse": None, "paired": 0}
        if k:
            common = sorted(set(reps) & set(base_reps))
            if len(common) > 1:
                d = final[[reps.index(i) for i in common]] - base[[base_reps.index(i) for i in common]]
                row["diff"], row["diff_se"] = _mean_se(d)
                row["worse"], row["paired"] = int(np.sum(d < 0)), len(common)
        result.append(row)
    return result


def plot_compare(result, path, method="acreps", labels=None, floor=-0.25):
    """Final reward of each compared run (mean +- s.e., median, every repetition as a dot; dots
    below ``floor`` are counted at the bottom of the axis)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    labels = labels or [os.path.basename(os.path.normpath(r["out"])) for r in result]
    fig, ax = plt.subplots(figsize=(max(5.0, 0.9 * len(result) + 2.0), 3.8))
    jitter = np.random.default_rng(0)
    for i, r in enumerate(result):
        _, final = final_rewards(read_rows(r["out"]), method)
        below = int(np.sum(final < floor))
        if below:
            ax.annotate(f"{below} below", (i, floor), xytext=(0, 3), textcoords="offset points", ha="center",
                        fontsize=7, color="0.3")
        ax.plot(i + jitter.uniform(-0.18, 0.18, final.size), final, ".", ms=2.5, color="0.6", zorder=1)
        ax.errorbar(i, r["mean"], yerr=r["se"], fmt="o", color="C0", capsize=4, zorder=3,
                    label="mean +- s.e." if i == 0 else None)
        ax.plot(i, r["median"], "D", color="C1", ms=5, zorder=3, label="median" if i == 0 else None)
    ax.axhline(result[0]["mean"], color="C0", lw=0.6, ls="--")
    ax.set_xticks(range(len(result)))
    ax.set_xticklabels(labels, rotation=30, ha="right", fontsize=8)
    ax.set_ylabel(f"final reward ({method}, last {FINAL_WINDOW} iterations)")
    ax.set_ylim(floor, 0.0)
    ax.grid(alpha=0.3, axis="y")
    ax.legend(fontsize=7, loc="lower right")
    n = result[0]["repetitions"]
    ax.set_title(f"one setting changed at a time; {n} repetitions each, paired seeds", fontsize=9)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)
