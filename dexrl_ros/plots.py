"""Figures of a stabilisation run (thesis ch. 4), written as PNG files.

- :func:`learning_curve` -- Fig 4.7: average reward per policy-iteration step (from the learner's
  progress CSV), with tr(Sigma) on a second axis.
- :func:`policy_field` -- Fig 4.6: the policy's mean action over the (dx, p~) plane at fixed
  context dx_d, arrows (a1 = change of dx, a2 = change of dz) over a colour map of the pressure
  state, the over-pressure region shaded.
"""

from __future__ import annotations

import csv
import json
from pathlib import Path

import numpy as np


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def read_progress(path) -> dict:
    """The learner's progress CSV as columns of floats (policy_id kept as strings)."""
    with open(path) as f:
        rows = list(csv.DictReader(f))
    if not rows:
        raise ValueError(f"{path}: no iterations recorded")
    out = {}
    for key in rows[0]:
        vals = [r[key] for r in rows]
        try:
            out[key] = np.array([float(v) for v in vals])
        except ValueError:
            out[key] = vals
    return out


def learning_curve(progress_csv, out_png, title="Learning curve (cf. thesis Fig 4.7)", reference=None):
    """Average reward of each iteration's batch against samples; ``reference`` (optional) is a
    dict label -> (samples, average rewards) drawn for comparison."""
    plt = _plt()
    p = read_progress(progress_csv)
    fig, ax = plt.subplots(figsize=(7, 4.2))
    ax.plot(p["samples"], p["average_reward"], "o-", color="C0", label="average reward of the iteration's batch")
    for label, (x, y) in (reference or {}).items():
        ax.plot(x, y, "s--", label=label)
    ax.set_xlabel("samples")
    ax.set_ylabel("average reward per sample")
    ax.grid(alpha=0.3)
    ax2 = ax.twinx()
    ax2.semilogy(p["samples"], p["trace_sigma"], "^:", color="C3", label="tr(Σ)")
    ax2.set_ylabel("tr(Σ) of the new policy", color="C3")
    for i, (x, y) in enumerate(zip(p["samples"], p["average_reward"])):
        ax.annotate(str(int(p["iteration"][i])), (x, y), textcoords="offset points", xytext=(0, 6), fontsize=7,
                    ha="center")
    h1, l1 = ax.get_legend_handles_labels()
    h2, l2 = ax2.get_legend_handles_labels()
    ax.legend(h1 + h2, l1 + l2, loc="lower right", fontsize=8)
    ax.set_title(title)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png


def policy_field(policy, out_png, task_cfg=None, dx_desired_norm=0.5, n=15, title=None):
    """Mean action of ``policy`` (GaussianPolicy, dict, or path of a policy JSON) over the
    normalised (s1 = dx, s2 = p~) plane at s3 = ``dx_desired_norm``."""
    from dexrl_ros.learning.policy import GaussianPolicy

    plt = _plt()
    if isinstance(policy, (str, Path)):
        policy = json.loads(Path(policy).read_text())
    if isinstance(policy, dict):
        policy = GaussianPolicy.from_dict(policy)
    if task_cfg is None:
        from dexrl_ros.sim.config import load_config

        task_cfg = load_config()
    t = task_cfg["task"]
    s1, s2 = np.meshgrid(np.linspace(0, 1, n), np.linspace(0, 1, n))
    states = np.column_stack([s1.ravel(), s2.ravel(), np.full(s1.size, dx_desired_norm)])
    a = policy.mean(states)
    lo, hi = t["dx_range"]
    dx_mm = (lo + s1 * (hi - lo)) * 1000
    p_tilde = 2 * s2 - 1
    # p~ of the emergency pressure: the over-pressure region of Fig 4.6 (red)
    p_emerg = np.tanh(np.pi / t["p_desired"] * (t["emergency_pressure"] - t["p_desired"]))
    fig, ax = plt.subplots(figsize=(6.4, 5.2))
    ax.axhspan(p_emerg, 1.0, color="red", alpha=0.18, label="over-pressure (e-stop)")
    ax.axhline(0.0, color="green", lw=1, ls="--", label="desired pressure p_d (p~ = 0)")
    dxd_mm = (lo + dx_desired_norm * (hi - lo)) * 1000
    ax.axvline(dxd_mm, color="k", lw=1, ls=":", label=f"desired dx_d = {dxd_mm:.1f} mm")
    scale = float(np.max(np.abs(policy.action_high)))
    q = ax.quiver(dx_mm, p_tilde, a[:, 0].reshape(s1.shape), a[:, 1].reshape(s1.shape), np.hypot(a[:, 0], a[:, 1]),
                  cmap="viridis", scale=scale * n * 0.9, width=0.004)
    fig.colorbar(q, ax=ax, label="|mean action| (normalised units)")
    ax.set_xlabel("dx = x_index - x_thumb [mm]")
    ax.set_ylabel("p~ = tanh(π/p_d (avg p - p_d))")
    ax.set_ylim(-1.05, 1.05)
    ax.set_title(title or f"Policy {policy.policy_id}: mean action (a1 → dx, a2 ↑ dz)\n(cf. thesis Fig 4.6)",
                 fontsize=10)
    ax.legend(loc="lower left", fontsize=7)
    fig.tight_layout()
    fig.savefig(out_png, dpi=110)
    plt.close(fig)
    return out_png
