"""Pictures of the robustness study (:mod:`dexrl_ros.robustness`): the calibration controllers'
traces and a failing beside a surviving episode."""

import numpy as np

from dexrl_ros import oscillation


def _plt():
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    return plt


def _trace_axes(axes, tr, label, color, p_d=100.0):
    t = tr["t"]
    axes[0].plot(t, tr["avg_p"], color=color, lw=1.2, label=label)
    axes[1].plot(t, oscillation.highpass(tr["p_tilde"], 0.01) if len(t) > 8 else tr["p_tilde"] * 0, color=color, lw=1)
    axes[2].step(t, tr["a2"], where="post", color=color, lw=1)
    axes[3].plot(t, 1000 * tr["dx"], color=color, lw=1)


def _finish(fig, axes, title, p_d=100.0):
    axes[0].axhline(p_d, color="g", ls="--", lw=0.8)
    axes[0].set_ylabel("avg(p) (counts)")
    axes[0].legend(fontsize=7, loc="upper right")
    axes[1].axhline(oscillation.THRESHOLD_RMS, color="r", ls=":", lw=0.8, label="+- the threshold (on its RMS)")
    axes[1].axhline(-oscillation.THRESHOLD_RMS, color="r", ls=":", lw=0.8)
    axes[1].legend(fontsize=7, loc="upper right")
    axes[1].set_ylabel(f"p~ high-passed\n({oscillation.HIGHPASS_HZ:g} Hz)")
    axes[2].set_ylabel("grip action a2")
    axes[3].set_ylabel("dx (mm)")
    axes[3].set_xlabel("time since reset (s)")
    for ax in axes:
        ax.axvspan(0, oscillation.SETTLE_S, color="0.92", lw=0)  # not part of the hold phase
    fig.suptitle(title, fontsize=9)
    fig.tight_layout()


def calibration_png(path, cal):
    """The high-gain and the damped controller on the stick-slip hand: the episode of each with the
    median rms (the typical one)."""
    plt = _plt()
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 7.0), sharex=True)
    for kind, color in (("high_gain", "tab:red"), ("damped", "tab:blue")):
        recs = cal[kind]["records"]
        order = np.argsort([r["oscillation"]["rms_hp"] for r in recs])
        r = recs[order[len(order) // 2]]
        o = r["oscillation"]
        _trace_axes(axes, r["trace"], f"{kind}: rms {o['rms_hp']:.2f}, {o['dominant_hz']:.1f} Hz, "
                    f"{o['sign_changes_per_s']:.0f} reversals/s -> "
                    f"{'oscillating' if o['oscillating'] else 'not oscillating'}",
                    color)
    _finish(fig, axes, "Calibration on the stick-slip hand (joint friction 0.03 N m sliding, 0.06 N m breakaway): "
            f"threshold rms {oscillation.THRESHOLD_RMS}")
    fig.savefig(path, dpi=90)
    plt.close(fig)


def pick_failing(rows, policy="kinematic", prefer=("latency_30ms", "combined")):
    """(condition, episode index) of the policy's worst episode (largest rms) on a condition where
    it failed (terminated or oscillated), preferring the listed conditions."""
    conds = [c for c in prefer if c in rows[policy]] + [c for c in rows[policy] if c not in prefer]
    for c in conds:
        recs = rows[policy][c].get("episode_records") or []
        bad = [i for i, r in enumerate(recs) if r["end"] != "none" or r["oscillation"]["oscillating"]]
        if bad:
            return c, max(bad, key=lambda i: np.nan_to_num(recs[i]["oscillation"]["rms_hp"], nan=9.0))
    return None, None


def failing_surviving_png(path, rows, failing="kinematic", surviving="randomised"):
    """The thesis-style policy's worst failing episode beside the randomised policy's same episode
    (same condition, start state and seed)."""
    cond, i = pick_failing(rows, failing)
    if cond is None:
        cond, i = "combined", 0
    plt = _plt()
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 7.0), sharex=True)
    for pol, color in ((failing, "tab:red"), (surviving, "tab:blue")):
        r = rows[pol][cond]["episode_records"][i]
        o = r["oscillation"]
        _trace_axes(axes, r["trace"], f"{pol} policy: end {r['end']}, rms {o['rms_hp']:.2f}, "
                    f"|p~| end {r['abs_p_end']:.2f} -> {'oscillating' if o['oscillating'] else 'not oscillating'}",
                    color)
    _finish(fig, axes, f"Held-out condition '{cond}', episode {i} (the same start for both policies)")
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return cond, i


def worst_episode_png(path, rows, policy="randomised", condition="combined"):
    """The policy's worst episode (largest rms) on a condition, with the other policies on the same
    episode: where the randomised policy itself falls short."""
    recs = rows[policy][condition]["episode_records"]
    i = max(range(len(recs)), key=lambda k: np.nan_to_num(recs[k]["oscillation"]["rms_hp"], nan=9.0))
    plt = _plt()
    fig, axes = plt.subplots(4, 1, figsize=(7.5, 7.0), sharex=True)
    colors = {"kinematic": "tab:red", "nominal": "tab:orange", "randomised": "tab:blue"}
    for pol in rows:
        r = rows[pol][condition]["episode_records"][i]
        o = r["oscillation"]
        _trace_axes(axes, r["trace"], f"{pol} policy: end {r['end']}, rms {o['rms_hp']:.2f}, |p~| end "
                    f"{r['abs_p_end']:.2f}", colors.get(pol, "k"))
    _finish(fig, axes, f"Held-out condition '{condition}', episode {i}: the {policy} policy's worst")
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return i
