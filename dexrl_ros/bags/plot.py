"""``dexrl bag plot``: one episode's pressure, dx and actions over time as a PNG."""

from __future__ import annotations

from pathlib import Path

import numpy as np

from .reader import BagError, Report, open_bags
from .transitions import match_topic

PDC_BASELINE = 2000.0  # counts (sim config biotac.pdc_baseline); only used for the plot's axis


def _episode_window(bag, ts_topic, cmd_topic, episode):
    """(episode id, t_start, t_end, task states) of the wanted episode in this bag, or None."""
    spans = {}
    states = {}
    topic = ts_topic or cmd_topic
    if topic is None:
        return None
    for rec in bag.records([topic]):
        eid = int(rec.msg.episode_id)
        lo, hi = spans.get(eid, (rec.t_ns, rec.t_ns))
        spans[eid] = (min(lo, rec.t_ns), max(hi, rec.t_ns))
        if topic == ts_topic:
            states.setdefault(eid, []).append((rec.t_ns, rec.msg))
    if not spans:
        return None
    eid = episode if episode is not None else min(spans)
    if eid not in spans:
        return None
    lo, hi = spans[eid]
    return eid, lo, hi, states.get(eid, [])


def plot_episode(path, out, episode=None, tactile_topic="tactile", fingertips_topic="fingertips",
                 command_topic="command", task_state_topic="task_state"):
    """Write the PNG; returns (out path, warnings). Raises BagError if no such episode."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    report = Report()
    found = None
    for bag in open_bags(path, report):
        with bag:
            ts_topic = match_topic(bag.topics, task_state_topic)
            cmd_topic = match_topic(bag.topics, command_topic)
            win = _episode_window(bag, ts_topic, cmd_topic, episode)
            if win is None:
                continue
            eid, lo, hi, states = win
            margin = 20_000_000  # the frames around the first and last task state
            topics = [t for t in (match_topic(bag.topics, tactile_topic), match_topic(bag.topics, fingertips_topic),
                                  cmd_topic) if t]
            data = {t: [] for t in topics}
            for rec in bag.records(topics):
                if lo - margin <= rec.t_ns <= hi + margin:
                    data[rec.topic].append((rec.t_ns, rec.msg))
            found = (bag.path, eid, lo, states, data, topics)
            break
    if found is None:
        what = f"episode {episode}" if episode is not None else "any episode (no task_state or command topic)"
        raise BagError(f"{path}: no {what} found")
    bag_path, eid, t0, states, data, topics = found
    tact = data.get(match_topic(data, tactile_topic) or "", [])
    tips = data.get(match_topic(data, fingertips_topic) or "", [])
    cmds = data.get(match_topic(data, command_topic) or "", [])

    fig, axes = plt.subplots(3, 1, figsize=(9, 8), sharex=True)
    ax = axes[0]
    if tact:
        t = np.array([(ti - t0) / 1e9 for ti, _ in tact])
        names = list(tact[0][1].finger_names)
        pdc = np.array([[f.pdc for f in m.fingers] for _, m in tact], float) - PDC_BASELINE
        for i, name in enumerate(names):
            if i < pdc.shape[1]:
                ax.plot(t, pdc[:, i], label=name, lw=1.2 if name in ("index", "thumb") else 0.6)
    else:
        report.warn(bag_path, "no tactile data in this episode")
    ax.set_ylabel("pressure pdc − baseline [counts]")
    ax.legend(loc="upper left", fontsize=8, ncol=4)
    ax.grid(alpha=0.3)
    ax = axes[1]
    if tips:
        ax.plot([(ti - t0) / 1e9 for ti, _ in tips], [m.dx * 1e3 for _, m in tips], label="Δx (fingertips)")
    if states:
        ax.plot([(ti - t0) / 1e9 for ti, _ in states], [m.dx_desired * 1e3 for _, m in states], "--",
                label="Δx_d")
    ax.set_ylabel("Δx [mm]")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    ax = axes[2]
    if cmds:
        t = [(ti - t0) / 1e9 for ti, _ in cmds]
        d = np.array([list(m.delta) for _, m in cmds])
        ax.step(t, d[:, 0], where="post", label="a1 = d(Δx)")
        ax.step(t, d[:, 1], where="post", label="a2 = d(Δz)")
    elif states:
        t = [(ti - t0) / 1e9 for ti, _ in states]
        d = np.array([list(m.action) for _, m in states])
        ax.step(t, d[:, 0], where="post", label="a1 (task state)")
        ax.step(t, d[:, 1], where="post", label="a2 (task state)")
    ax.set_ylabel("action [normalised]")
    ax.set_xlabel("time since episode start [s]")
    ax.legend(loc="upper left", fontsize=8)
    ax.grid(alpha=0.3)
    title = f"episode {eid} — {Path(bag_path).name}"
    if states:
        last = states[-1][1]
        ret = sum(float(m.reward) for _, m in states if np.isfinite(m.reward))
        end = "terminal" if last.terminal else "truncated" if last.truncated else "no end"
        title += f" — {len(states)} steps, return {ret:.3f}, {end}"
        if last.terminal or last.truncated:
            title += f" ({last.reason_text or last.reason})"
            for a in axes:
                a.axvline((states[-1][0] - t0) / 1e9, color="red" if last.terminal else "grey", lw=0.8, ls=":")
    fig.suptitle(title, fontsize=10)
    fig.tight_layout()
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=90)
    plt.close(fig)
    return out, list(report.warnings)
