"""The data path of the node graph as a PNG (docs/img/architecture.png; `make figures`).

driver -> monitor -> executor -> collector -> learner -> executor, each arrow labelled with the
topic names the nodes use (read from dexrl_ros.nodes, so a renamed topic renames the arrow).

    .venv/bin/python tools/architecture_figure.py [OUT.png]
"""

import sys
from pathlib import Path

import matplotlib

matplotlib.use("Agg")
import matplotlib.pyplot as plt  # noqa: E402
from matplotlib.patches import FancyArrowPatch, FancyBboxPatch  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT))
from dexrl_ros.nodes import common, learner, sample_collector  # noqa: E402
from dexrl_ros.sim import dynamics  # noqa: E402

W, H = 2.5, 0.95  # box size (data units)
BOXES = {  # name: (centre x, centre y, what it is)
    "hand_driver": (1.6, 4.0, "Allegro + BioTac\n(MuJoCo or kinematic)"),
    "safety_monitor": (6.4, 4.0, "latched e-stop\n(SafetyJudge)"),
    "policy_executor": (11.2, 4.0, "Gaussian policy, reward\n(EpisodeRunner)"),
    "sample_collector": (11.2, 0.9, "one MCAP bag\nper episode"),
    "learner": (6.4, 0.9, "LSTD + AC-REPS\n(PolicyIteration)"),
}
COLOURS = {"hand_driver": "#dbe9f6", "safety_monitor": "#f8d9d6", "policy_executor": "#dff0d8",
           "sample_collector": "#fcefd2", "learner": "#e8def3"}


def _param_default(module, name):
    return next(p.default for p in module.PARAMS if p.name == name)


def _box(ax, name):
    x, y, what = BOXES[name]
    ax.add_patch(FancyBboxPatch((x - W / 2, y - H / 2), W, H, boxstyle="round,pad=0.04,rounding_size=0.12",
                                fc=COLOURS[name], ec="0.25", lw=1.2, zorder=2))
    ax.text(x, y + 0.2, name, ha="center", va="center", fontsize=10.5, family="monospace", weight="bold", zorder=3)
    ax.text(x, y - 0.2, what, ha="center", va="center", fontsize=7.5, color="0.25", zorder=3, linespacing=1.1)


def _arrow(ax, a, b, label, where, rad=0.0, ls="-", color="0.15", fontsize=8.5, ha="center"):
    ax.add_patch(FancyArrowPatch(a, b, arrowstyle="-|>", mutation_scale=13, lw=1.3, color=color, ls=ls,
                                 connectionstyle=f"arc3,rad={rad}", shrinkA=2, shrinkB=2, zorder=1))
    ax.text(*where, label, ha=ha, va="center", fontsize=fontsize, family="monospace", color=color, zorder=4,
            bbox=dict(fc="white", ec="none", pad=0.6, alpha=0.9))


def draw(out):
    samples_topic = _param_default(sample_collector, "samples_topic")
    assert samples_topic == _param_default(learner, "samples_topic"), "collector and learner disagree"
    fig, ax = plt.subplots(figsize=(10.0, 5.2))
    ax.set_xlim(-0.1, 14.9)
    ax.set_ylim(-0.75, 6.55)
    ax.axis("off")
    for name in BOXES:
        _box(ax, name)
    top, half = 4.0, W / 2
    d, m, e = BOXES["hand_driver"][0], BOXES["safety_monitor"][0], BOXES["policy_executor"][0]
    # driver -> monitor: the sensor frames; monitor -> driver / executor: its verdict
    _arrow(ax, (d + half, top + 0.22), (m - half, top + 0.22),
           f"{common.TOPIC_TACTILE}, {common.TOPIC_FINGERTIPS},\n{common.TOPIC_JOINT_STATES}",
           ((d + m) / 2, top + 0.62))
    _arrow(ax, (m - half, top - 0.22), (d + half, top - 0.22), common.TOPIC_SAFETY, ((d + m) / 2, top - 0.52),
           color="#b03a2e")
    _arrow(ax, (m + half, top + 0.05), (e - half, top + 0.05), common.TOPIC_SAFETY + "\n(latched)",
           ((m + e) / 2, top + 0.45), color="#b03a2e")
    # driver -> executor, and the command back, over the top row
    y0 = top + H / 2 + 0.04
    _arrow(ax, (d - 0.4, y0), (e - 0.4, y0), f"{common.TOPIC_TACTILE}, {common.TOPIC_FINGERTIPS}",
           ((d + e) / 2 - 0.4, 5.2), rad=-0.16)
    _arrow(ax, (e + 0.8, y0), (d - 0.8, y0), common.TOPIC_COMMAND + " (the monitor judges it too)",
           ((d + e) / 2, 5.76), rad=0.25, color="#1f5fa8")
    # executor -> collector -> learner -> executor
    c, lx = BOXES["sample_collector"], BOXES["learner"][0]
    _arrow(ax, (e + 0.35, top - H / 2 - 0.02), (e + 0.35, c[1] + H / 2 + 0.02),
           f"{common.TOPIC_TASK_STATE}\n(+ the topics above)", (e + 1.55, 2.45), ha="center")
    _arrow(ax, (e - 0.35, c[1] + H / 2 + 0.02), (e - 0.35, top - H / 2 - 0.02), common.TOPIC_EPISODES,
           (e - 0.35, 1.95), color="0.4", fontsize=8)
    _arrow(ax, (e - half, c[1]), (lx + half, c[1]), samples_topic, ((e + lx) / 2, c[1] + 0.3))
    _arrow(ax, (lx + 0.4, c[1] + H / 2 + 0.02), (e - half - 0.05, top - H / 2 - 0.05),
           f"{common.TOPIC_POLICY} (latched),\n{common.TOPIC_PROGRESS}", (7.45, 2.45), color="#6c3483")
    # the bags on disk, and what reads them offline
    bx = 13.55
    ax.add_patch(FancyBboxPatch((bx - 0.55, c[1] - 0.55), 1.1, 1.1, boxstyle="round,pad=0.03,rounding_size=0.1",
                                fc="white", ec="0.4", ls="--", lw=1.0))
    ax.text(bx, c[1], "bags/\n<run>/\n*.mcap", ha="center", va="center", fontsize=8, family="monospace")
    _arrow(ax, (c[0] + half, c[1]), (bx - 0.58, c[1]), "", (bx, c[1]))
    ax.text(bx, c[1] - 0.9, "dexrl learn\n(offline)", ha="center", va="center", fontsize=7.5, color="0.35")
    ax.text(0.1, 2.3, "In lockstep the driver applies a\ncommand only after the monitor\n"
            "judged the frame it was computed\nfrom; stopped, or without a fresh\nstatus, it applies none.",
            ha="left", va="center", fontsize=7.5, color="0.25")
    ax.text(0.1, 0.0, f"also: {dynamics.TOPIC} (driver, latched), /clock (lockstep),\n"
            f"{common.TOPIC_DIAGNOSTICS} (monitor); services {common.SRV_HAND_RESET},\n"
            f"{common.SRV_SAFETY_RESET} (called by the executor at each episode start)",
            ha="left", va="center", fontsize=7.5, color="0.35", family="monospace")
    ax.text(7.4, 6.4, "dexrl_ros: the data path (topic names relative: a namespace moves the graph)",
            ha="center", va="center", fontsize=10)
    fig.tight_layout(pad=0.3)
    out = Path(out)
    out.parent.mkdir(parents=True, exist_ok=True)
    fig.savefig(out, dpi=110)
    plt.close(fig)
    return out


if __name__ == "__main__":
    print(draw(sys.argv[1] if len(sys.argv) > 1 else ROOT / "docs" / "img" / "architecture.png"))
