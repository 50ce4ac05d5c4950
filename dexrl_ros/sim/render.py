"""Pictures: an offscreen render of the MuJoCo hand and an episode trace plot."""

import numpy as np

from . import task
from .config import load_config


def _save_rgb_png(path, rgb):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.image

    matplotlib.image.imsave(path, rgb)


def render_png(path, width=640, height=480, camera="side", seed=0, config=None):
    """Reset the MuJoCo hand (closed pinch), hold it for 0.2 s and write a PNG; returns a note."""
    from .mujoco_backend import MujocoBackend

    cfg = load_config(config)
    hand = MujocoBackend(cfg)
    try:
        obs = hand.reset(seed=seed)
        for _ in range(20):
            obs = hand.step(np.zeros(2))
        rgb = hand.render(width=width, height=height, camera=camera)
    finally:
        hand.close()
    _save_rgb_png(path, rgb)
    p = obs.pressure
    return f"width {obs.object_width * 1000:.1f} mm, pressure index {p[0]:.0f} thumb {p[3]:.0f} ring {p[2]:.0f} counts"


def _policy_action(policy, info, cfg, rng):
    """Action of the demo policies: 'random' (uniform), 'hold' (zero) or 'pcontrol' (a simple
    proportional stabiliser on the raw state: move dx towards dx_d, open/close dz against p~)."""
    b = cfg["task"]["action_bound"]
    if policy == "random":
        return rng.uniform(-b, b, size=2)
    if policy == "hold":
        return np.zeros(2)
    if policy == "pcontrol":
        dx, pt, dxd = info["raw_state"]
        scale = cfg["task"]["action_scale"]
        a1 = -0.3 * (dx - dxd) / scale
        a2 = 0.15 * pt
        return np.clip([a1, a2], -b, b)
    raise ValueError(f"unknown policy {policy!r}: one of random, hold, pcontrol")


def run_episode(backend="kinematic", seed=0, policy="random", config=None, steps=None):
    """One episode through the env; returns a dict of per-step arrays and the end reason."""
    from .env import PinchStabilizeEnv

    env = PinchStabilizeEnv(backend=backend, config=config)
    try:
        rng = np.random.default_rng(seed)
        _, info = env.reset(seed=seed)
        rec = {k: [] for k in ("t", "dx", "dz", "p_index", "p_thumb", "p_middle", "p_ring", "avg_p", "a1", "a2",
                               "reward")}

        def add(info, a, r):
            rec["t"].append(info["time"])
            rec["dx"].append(info["dx"])
            rec["dz"].append(info["dz"])
            p = info["pressure"]
            rec["p_index"].append(p[0])
            rec["p_middle"].append(p[1])
            rec["p_ring"].append(p[2])
            rec["p_thumb"].append(p[3])
            rec["avg_p"].append(info["avg_pressure"])
            rec["a1"].append(a[0])
            rec["a2"].append(a[1])
            rec["reward"].append(r)

        add(info, np.zeros(2), np.nan)
        reason = "truncated"
        n = env.episode_steps if steps is None else steps
        for _ in range(n):
            a = _policy_action(policy, info, cfg=env.cfg, rng=rng)
            _, r, term, trunc, info = env.step(a)
            add(info, a, r)
            if term:
                reason = info["reason"]
                break
            if trunc:
                break
        out = {k: np.array(v) for k, v in rec.items()}
        out["reason"] = reason
        out["width"] = info["object_width"]
        out["cfg"] = env.cfg
        return out
    finally:
        env.close()


def trace_png(path, backend="kinematic", seed=0, policy="random", config=None):
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    ep = run_episode(backend=backend, seed=seed, policy=policy, config=config)
    cfg = ep["cfg"]
    t = ep["t"]
    fig, axes = plt.subplots(3, 1, figsize=(7.0, 6.4), sharex=True)
    ax = axes[0]
    ax.plot(t, ep["p_index"], label="index", lw=1)
    ax.plot(t, ep["p_thumb"], label="thumb", lw=1)
    ax.plot(t, ep["p_middle"], label="middle", lw=0.8, alpha=0.7)
    ax.plot(t, ep["p_ring"], label="ring", lw=0.8, alpha=0.7)
    ax.plot(t, ep["avg_p"], "k", label="avg(p) index+thumb", lw=1.6)
    ax.axhline(cfg["task"]["p_desired"], color="g", ls="--", lw=1, label="p_d")
    ax.axhline(cfg["task"]["emergency_pressure"], color="r", ls=":", lw=1, label="emergency")
    ax.axhline(cfg["task"]["contact_lost_pressure"], color="0.5", ls=":", lw=1, label="contact lost")
    ax.set_ylabel("pdc - baseline (counts)")
    ax.legend(fontsize=7, ncol=4, loc="upper left")
    ax = axes[1]
    ax.plot(t, 1000 * ep["dx"], label="dx = x_index - x_thumb")
    ax.plot(t, 1000 * (ep["dz"] - ep["dz"][0]), label="dz - dz(0)")
    ax.axhline(1000 * cfg["task"]["dx_desired"], color="g", ls="--", lw=1, label="dx_d")
    ax.set_ylabel("mm")
    ax.legend(fontsize=7, loc="upper left")
    ax = axes[2]
    ax.step(t, ep["a1"], where="post", label="a1 (dx)", lw=1)
    ax.step(t, ep["a2"], where="post", label="a2 (dz)", lw=1)
    ax.set_ylabel("action (normalised)")
    ax.set_xlabel("time (s)")
    ax.legend(fontsize=7, loc="upper left")
    fig.suptitle(
        f"{backend} backend, seed {seed}, {ep['width'] * 1000:.1f} mm object, {len(t) - 1} steps, end: {ep['reason']}",
        fontsize=10,
    )
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    ret = float(np.nansum(ep["reward"]))
    return f"{len(t) - 1} steps, end {ep['reason']}, return {ret:.2f}"


def width_sweep(backend="mujoco", widths=(0.02, 0.025, 0.03, 0.035, 0.04, 0.045), episodes=20, policy="pcontrol",
                config=None, seed=0):
    """Does one fixed policy fit various object widths? Per width: mean return, mean episode
    length and end reasons of ``episodes`` episodes (seeds seed .. seed+episodes-1)."""
    from .env import make_env

    env = make_env(backend=backend, config=config)  # TimeLimit: the episodes end at task.episode_steps
    rows = []
    try:
        for w in widths:
            rets, lens, ends, final_p, final_e = [], [], {}, [], []
            for ep in range(episodes):
                rng = np.random.default_rng(seed + ep)
                _, info = env.reset(seed=seed + ep, options={"object_width": w})
                ret, n, end = 0.0, 0, "truncated"
                while True:
                    a = _policy_action(policy, info, cfg=env.unwrapped.cfg, rng=rng)
                    _, r, term, trunc, info = env.step(a)
                    ret += r
                    n += 1
                    if term or trunc:
                        end = info["reason"] if term else "truncated"
                        break
                rets.append(ret)
                lens.append(n)
                ends[end] = ends.get(end, 0) + 1
                final_p.append(info["avg_pressure"])
                final_e.append(abs(info["dx"] - info["dx_desired"]))
            rows.append(
                {
                    "width_mm": round(1000 * w, 1),
                    "mean_return": float(np.mean(rets)),
                    "mean_steps": float(np.mean(lens)),
                    "ends": ends,
                    "final_avg_p": float(np.mean(final_p)),
                    "final_abs_dx_err_mm": float(1000 * np.mean(final_e)),
                }
            )
    finally:
        env.close()
    return rows


def pressure_curve_png(path, config=None, seed=0):
    """Fig 4.4: the kinematic backend's pressure model avg(p)(d), with the MuJoCo hand's measured
    avg(p) over the commanded tip distance (the distance of the position controllers' tip
    targets, which the kinematic model's tips are) and over the measured tip distance (closing and
    re-opening the pinch at dx ~ 0)."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .kinematic import CONTACT_OFFSET
    from .mujoco_backend import MujocoBackend

    cfg = load_config(config)
    w = cfg["object"]["width"]
    d0 = w + CONTACT_OFFSET
    ds = np.linspace(d0 - 0.0075, d0 + 0.003, 400)
    ps = [task.kinematic_pressure(d, w, cfg, CONTACT_OFFSET) for d in ds]
    hand = MujocoBackend(cfg)
    obs = hand.reset(seed=seed)
    # bring dx to ~0 first, then close and open in 0.1 mm steps, holding each level 5 periods
    for _ in range(40):
        a1 = float(np.clip(-obs.relative_tip[0] / cfg["task"]["action_scale"] * 0.3, -0.1, 0.1))
        obs = hand.step(np.array([a1, 0.0]))
    rec = []

    def hold_and_record(direction):
        nonlocal obs
        obs = hand.step(np.array([0.0, direction * 0.02]))  # 0.1 mm of dz
        for _ in range(4):
            obs = hand.step(np.zeros(2))
        rel_t = hand.ctrl.tip_index - hand.ctrl.tip_thumb
        p = task.avg_pressure(obs.pressure)
        rec.append((float(np.hypot(*obs.relative_tip)), p, direction, float(np.hypot(rel_t[0], rel_t[2]))))
        return p

    # open until the grip is light (still touching), close to near the emergency level, open again
    # until the pinch is about to lose the object
    for _ in range(60):
        if hold_and_record(+1.0) < 15.0:
            break
    rec.clear()
    for _ in range(80):
        if hold_and_record(-1.0) > 0.9 * cfg["task"]["emergency_pressure"]:
            break
    for _ in range(80):
        if hold_and_record(+1.0) < 8.0:
            break
    hand.close()
    rec = np.array(rec)
    fig, ax = plt.subplots(figsize=(6.4, 4.0))
    ax.plot(1000 * ds, ps, "k", lw=2, label="kinematic model (Fig 4.4)")
    for seg, x, txt in (("I", d0 - 0.0065, "I"), ("II", d0 - 0.004, "II"), ("III", d0 - 0.0015, "III"),
                        ("IV", d0 + 0.001, "IV")):
        ax.text(1000 * x, cfg["kinematic"]["p_max"] * 1.05, txt, ha="center", fontsize=11)
    closing = rec[rec[:, 2] < 0]
    opening = rec[rec[:, 2] > 0]
    ax.plot(1000 * closing[:, 3], closing[:, 1], "o", ms=3, color="tab:blue",
            label="MuJoCo, vs commanded d (closing)")
    ax.plot(1000 * opening[:, 3], opening[:, 1], "o", ms=3, mfc="none", color="tab:blue",
            label="MuJoCo, vs commanded d (opening)")
    ax.plot(1000 * rec[:, 0], rec[:, 1], ".", ms=2, color="tab:orange", label="MuJoCo, vs measured tip d")
    ax.axhline(cfg["task"]["p_desired"], color="g", ls="--", lw=1, label="p_d")
    ax.axhline(cfg["task"]["emergency_pressure"], color="r", ls=":", lw=1, label="emergency")
    ax.set_xlabel("distance d between index and thumb tips (mm)")
    ax.set_ylabel("avg(p) (counts above baseline)")
    ax.set_title(f"pressure vs tip distance, {1000 * w:.0f} mm object", fontsize=10)
    ax.set_ylim(-10, cfg["kinematic"]["p_max"] * 1.15)
    ax.legend(fontsize=7, loc="lower left")
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return (
        f"{len(rec)} MuJoCo points, measured d {1000 * rec[:, 0].min():.1f}..{1000 * rec[:, 0].max():.1f} mm, "
        f"commanded d {1000 * rec[:, 3].min():.1f}..{1000 * rec[:, 3].max():.1f} mm, model d0 {1000 * d0:.1f} mm"
    )


def stick_slip_png(path, seed=1, steps=160, rate=0.004, friction=(0.03, 0.06)):
    """The stick-slip trace: the grip closes slowly (``rate`` normalised units of dz per step,
    0.02 mm) for half of ``steps`` and opens again, on the ideal hand, with sliding friction only,
    and with breakaway above sliding friction (``friction`` = (sliding, breakaway) N m). Top: avg(p);
    bottom: the fastest of the index and thumb joints (rad/s): zero while they stick. Returns a note
    with the largest pressure step per period."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    from .mujoco_backend import MujocoBackend

    fk, fs = friction
    cases = (("ideal joints (no friction)", {}, "0.5"),
             (f"sliding friction {fk} N m only", {"mujoco": {"joint_friction": fk}}, "tab:blue"),
             (f"stick-slip: sliding {fk}, breakaway {fs} N m",
              {"mujoco": {"joint_friction": fk, "joint_friction_static": fs}},
              "tab:red"))
    fig, axes = plt.subplots(2, 1, figsize=(7.5, 5.6), sharex=True)
    jumps = {}
    for label, over, color in cases:
        hand = MujocoBackend(load_config(over))
        hand.reset(seed=seed)
        dofs = hand._dadr[[0, 1, 2, 3, 12, 13, 14, 15]]
        p, v, t = [], [], []
        for k in range(steps):
            obs = hand.step([0.0, -rate if k < steps // 2 else rate])
            p.append(task.avg_pressure(obs.pressure))
            v.append(float(np.max(np.abs(hand.data.qvel[dofs]))))
            t.append(obs.time)
        hand.close()
        jumps[label] = float(np.max(np.abs(np.diff(p))))
        axes[0].plot(t, p, color=color, lw=1.2, label=f"{label} (largest step {jumps[label]:.0f} counts)")
        axes[1].plot(t, v, color=color, lw=1)
    axes[0].axvline(t[steps // 2], color="k", ls=":", lw=0.8)
    axes[0].set_ylabel("avg(p) (counts)")
    axes[0].legend(fontsize=7, loc="upper left")
    axes[1].set_ylabel("fastest index/thumb joint (rad/s)")
    axes[1].set_yscale("log")
    axes[1].set_ylim(1e-5, 1.0)
    axes[1].set_xlabel(f"time (s): closing {rate * 5:.2g} mm/step, then opening")
    fig.suptitle("Stick-slip: the same slow grip ramp on the MuJoCo hand", fontsize=10)
    fig.tight_layout()
    fig.savefig(path, dpi=90)
    plt.close(fig)
    return ", ".join(f"{k}: {v:.0f}" for k, v in jumps.items())
