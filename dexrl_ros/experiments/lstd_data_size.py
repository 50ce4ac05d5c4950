"""Fig 3.2 / 3.3 of the thesis: impact of the training-set size on LSTD (§3.2.1).

Training data: episodes of ``steps_per_episode`` steps from uniform initial states under the
uniform random policy (a' is the random policy's next action), so LSTD evaluates Q of the random
policy. For each training-set size N:

* ``fixed``: theta = (A_train + lambda_fixed I)^-1 b_train (eq 2.15, tiny fixed lambda);
* ``optimised``: lambda minimising eq 2.16 on an independent test set of the same size N,
  theta from the training set with that lambda.

Metrics: MSTDE (eq 2.11) of theta on a validation set of ``validation_size`` samples drawn the same
way, and the average reward of the greedy policy of theta over ``eval_episodes`` fresh episodes
(common random numbers across N and methods).
"""

from __future__ import annotations

import os

import numpy as np

from ..learning.features import ProductFeatures, RBFFeatures
from ..learning.lstd import lstd_solve, lstd_statistics, mse, search_lambda, td_target
from ..learning.policy import GreedyPolicy
from ..learning.toy import ToySystem
from . import write_csv

FIELDS = ("repetition", "noise_variance", "train_size", "method", "lam", "mstde", "avg_reward")


def _collect(toy, n, steps, rng):
    episodes = -(-n // steps)
    d = toy.collect(toy.uniform_policy(), episodes, steps, rng)
    return {k: v[:n] for k, v in d.items()}


def _validation_mstde(qf, val, theta, gamma):
    """MSTDE (eq 2.11) on the validation set, from Q values (Phi of 10^5 rows is never formed)."""
    q = qf.q_values(val["s"], val["a"], theta)
    q_next = qf.q_values(val["s_next"], val["a_next"], theta)
    return mse(q, td_target(q_next, val["r"], gamma))


def run_repetition(cfg, rep_seed, noise_variance, bandwidth=None, reading=None):
    """One repetition for one noise level. Returns a list of CSV row dicts."""
    b = cfg["bandwidth"] if bandwidth is None else bandwidth
    reading = cfg["bandwidth_reading"] if reading is None else reading
    sf = RBFFeatures.grid(cfg["state_lower"], cfg["state_upper"], cfg["state_grid"], b, reading)
    af = RBFFeatures.grid(cfg["action_lower"], cfg["action_upper"], cfg["action_grid"], b, reading)
    qf = ProductFeatures(sf, af)
    toy = ToySystem(noise_variance, cfg["W_s"], cfg["W_a"], cfg["state_lower"], cfg["state_upper"],
                    cfg["action_lower"], cfg["action_upper"])
    gamma, steps = cfg["gamma"], cfg["steps_per_episode"]
    ss = rep_seed if isinstance(rep_seed, np.random.SeedSequence) else np.random.SeedSequence(rep_seed)
    r_val, r_train, r_test, r_eval = (np.random.default_rng(s) for s in ss.spawn(4))
    val = _collect(toy, cfg["validation_size"], steps, r_val)
    eval_seed = int(r_eval.integers(2**63))
    sizes = sorted(cfg["train_sizes"])
    n_max = sizes[-1]
    # nested training sets: the first N samples of one long sample (whole episodes for N % steps == 0)
    train_all = _collect(toy, n_max, steps, r_train)
    test_all = _collect(toy, n_max, steps, r_test)
    rows = []
    for n in sizes:
        tr = {k: v[:n] for k, v in train_all.items()}
        te = {k: v[:n] for k, v in test_all.items()}
        A, bb = lstd_statistics(qf(tr["s"], tr["a"]), qf(tr["s_next"], tr["a_next"]), tr["r"], gamma)
        At, bt = lstd_statistics(qf(te["s"], te["a"]), qf(te["s_next"], te["a_next"]), te["r"], gamma)
        lam_opt, _ = search_lambda(A, bb, At, bt, cfg["lambda_log10_bounds"])
        for method, lam in (("fixed", cfg["lambda_fixed"]), ("optimised", lam_opt)):
            theta = lstd_solve(A, bb, lam)
            greedy = GreedyPolicy(qf, theta, cfg["action_lower"], cfg["action_upper"])
            avg = toy.average_reward(lambda s, rng: greedy.greedy_action(s), cfg["eval_episodes"], steps,
                                     np.random.default_rng(eval_seed))
            rows.append({"repetition": None, "noise_variance": noise_variance, "train_size": n,
                         "method": method, "lam": lam, "mstde": _validation_mstde(qf, val, theta, gamma),
                         "avg_reward": avg})
    return rows


def summarise(rows, tolerance=0.1):
    """Per noise level and method: mean curves, the minimal mean MSTDE and the smallest N whose mean
    MSTDE (and every larger N's) is within ``tolerance`` (relative) of that minimum."""
    out = []
    keys = sorted({(r["noise_variance"], r["method"]) for r in rows})
    for noise, method in keys:
        sel = [r for r in rows if r["noise_variance"] == noise and r["method"] == method]
        sizes = sorted({r["train_size"] for r in sel})
        mean_m = np.array([np.mean([r["mstde"] for r in sel if r["train_size"] == n]) for n in sizes])
        med_m = np.array([np.median([r["mstde"] for r in sel if r["train_size"] == n]) for n in sizes])
        mean_r = np.array([np.mean([r["avg_reward"] for r in sel if r["train_size"] == n]) for n in sizes])
        lam = np.array([np.median([r["lam"] for r in sel if r["train_size"] == n]) for n in sizes])
        best = mean_m.min()
        ok = mean_m <= best * (1 + tolerance)
        reach = next((sizes[i] for i in range(len(sizes)) if ok[i:].all()), None)
        out.append({"noise_variance": noise, "method": method, "sizes": sizes, "mean_mstde": mean_m.tolist(),
                    "median_mstde": med_m.tolist(), "mean_reward": mean_r.tolist(), "median_lam": lam.tolist(),
                    "min_mstde": float(best), "n_reach_min": reach})
    return out


def plot(rows, noise_variance, path, title=""):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, axes = plt.subplots(2, 2, figsize=(8, 5.6), sharex=True, sharey="row")
    for j, method in enumerate(("fixed", "optimised")):
        sel = [r for r in rows if r["noise_variance"] == noise_variance and r["method"] == method]
        sizes = np.array(sorted({r["train_size"] for r in sel}))
        for i, key in enumerate(("mstde", "avg_reward")):
            vals = [np.array([r[key] for r in sel if r["train_size"] == n]) for n in sizes]
            med = np.array([np.median(v) for v in vals])
            lo = np.array([np.percentile(v, 25) for v in vals])
            hi = np.array([np.percentile(v, 75) for v in vals])
            mean = np.array([np.mean(v) for v in vals])
            ax = axes[i, j]
            ax.fill_between(sizes, lo, hi, alpha=0.3, label="25-75 %")
            ax.plot(sizes, med, "o-", ms=3, label="median")
            ax.plot(sizes, mean, "k--", lw=0.8, label="mean")
            ax.set_xscale("log")
            if key == "mstde":
                ax.set_yscale("log")
            ax.grid(True, which="both", alpha=0.3)
            if j == 0:
                ax.set_ylabel("validation MSTDE" if key == "mstde" else "avg reward (greedy)")
            if i == 1:
                ax.set_xlabel("training set size |D_train|")
        axes[0, j].set_title("fixed small lambda" if method == "fixed" else "optimised lambda (eq 2.16)")
    axes[0, 0].legend(fontsize=7)
    fig.suptitle(title or f"LSTD vs data size, noise sigma^2 = {noise_variance}", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=80)
    plt.close(fig)


def run(cfg, seed, repetitions, out, bandwidth=None, reading=None, progress=True):
    """Run all repetitions and noise levels; write lstd_data_size.csv, summary and one PNG per noise."""
    from tqdm import tqdm

    os.makedirs(out, exist_ok=True)
    rows = []
    seeds = np.random.SeedSequence(seed).spawn(repetitions)
    for rep in tqdm(range(repetitions), desc="lstd-data-size", disable=not progress):
        for noise in cfg["noise_variances"]:
            for r in run_repetition(cfg, seeds[rep], noise, bandwidth, reading):
                r["repetition"] = rep
                rows.append(r)
    write_csv(rows, os.path.join(out, "lstd_data_size.csv"), FIELDS)
    summary = summarise(rows)
    import json

    with open(os.path.join(out, "lstd_data_size_summary.json"), "w") as f:
        json.dump(summary, f, indent=1)
    for i, noise in enumerate(cfg["noise_variances"]):
        plot(rows, noise, os.path.join(out, f"lstd_data_size_noise{i}.png"))
    return rows, summary
