"""The pinch-stabilisation task of thesis ch. 4 as pure functions.

Shared by the Gymnasium environment, the ROS policy executor and offline learning from bags, so
that all of them compute identical states, rewards and terminations from the same raw signals.

Raw signals
    dx      = x_index - x_thumb (m, palm frame), the relative fingertip distance in x
    dz      = z_index - z_thumb (m), the relative distance in z (not part of the state, eq 4.1)
    p_i     = pdc_i - pdc_baseline, per-finger pressure in BioTac counts above the baseline
    avg(p)  = (p_index + p_thumb) / 2

State (eq 4.1) s = (dx, p~, dx_d), p~ = tanh(pi / p_d * (avg(p) - p_d)) (Fig 4.3).
Normalised state (the thesis's table: state range [0, 1]^3):
    s1 = (dx   - dx_min) / (dx_max - dx_min)       with task.dx_range = [dx_min, dx_max]
    s2 = (p~ + 1) / 2
    s3 = (dx_d - dx_min) / (dx_max - dx_min)
clipped to [0, 1] (leaving dx_range ends the episode anyway, see termination).

Reward (eq 4.2, W_s = diag(1, 1), W_a = diag(100, 100)) in normalised units:
    r = -W_s0 (s1 - s3)^2 - W_s1 p~^2 - a^T W_a a
and an early-terminated episode's last sample gets an extra -task.terminal_cost (§4.3).

Termination reasons (names and integer codes, also used by the ROS messages):
    0 none, 1 over_pressure (emergency: any finger above task.emergency_pressure),
    2 workspace_exit (index/middle/thumb tip outside the workspace box, or dx outside dx_range),
    3 contact_lost (index or thumb pressure below task.contact_lost_pressure).
Checked in this order (over-pressure first: it is the emergency). The time limit
(task.episode_steps) is a truncation, not a termination.
"""

import math

import numpy as np

NONE = 0
OVER_PRESSURE = 1
WORKSPACE_EXIT = 2
CONTACT_LOST = 3
REASONS = {NONE: "none", OVER_PRESSURE: "over_pressure", WORKSPACE_EXIT: "workspace_exit", CONTACT_LOST: "contact_lost"}
REASON_CODES = {name: code for code, name in REASONS.items()}

#: finger indices (FINGERS order index, middle, ring, thumb) whose tips must stay in the workspace
WORKSPACE_FINGERS = (0, 1, 3)
INDEX, MIDDLE, RING, THUMB = 0, 1, 2, 3


def thresholds(cfg):
    """The safety numbers the ROS safety monitor must use (same as the task's terminations)."""
    t = cfg["task"]
    return {
        "emergency_pressure": float(t["emergency_pressure"]),
        "contact_lost_pressure": float(t["contact_lost_pressure"]),
        "workspace_min": np.array(t["workspace_min"], float),
        "workspace_max": np.array(t["workspace_max"], float),
        "workspace_fingers": WORKSPACE_FINGERS,
        "dx_range": (float(t["dx_range"][0]), float(t["dx_range"][1])),
        "action_bound": float(t["action_bound"]),
        "pdc_baseline": float(cfg["biotac"]["pdc_baseline"]),
    }


def pressure_from_pdc(pdc, cfg):
    """Pressure (counts above the no-contact baseline) from raw pdc counts, any shape."""
    return np.asarray(pdc, float) - float(cfg["biotac"]["pdc_baseline"])


def avg_pressure(pressure):
    """avg(p) of the two pinching fingers (index, thumb) from a (4,) per-finger pressure."""
    p = np.asarray(pressure, float)
    return 0.5 * (p[INDEX] + p[THUMB])


def p_tilde(avg_p, p_desired):
    """Fig 4.3: p~ = tanh(pi / p_d * (avg(p) - p_d)), in (-1, 1)."""
    return math.tanh(math.pi / p_desired * (float(avg_p) - p_desired))


def _norm_dx(value, cfg):
    lo, hi = cfg["task"]["dx_range"]
    return (float(value) - lo) / (hi - lo)


def task_state(dx, avg_p, dx_desired, cfg):
    """(raw, normalised) state of eq 4.1.

    raw = [dx (m), p~, dx_d (m)]; normalised = [s1, s2, s3] in [0, 1]^3 (see module doc).
    """
    for name, v in (("dx", dx), ("avg_pressure", avg_p), ("dx_desired", dx_desired)):
        if not math.isfinite(float(v)):
            raise ValueError(f"task_state: {name} must be finite, got {v!r}")
    pt = p_tilde(avg_p, cfg["task"]["p_desired"])
    raw = np.array([float(dx), pt, float(dx_desired)])
    norm = [min(1.0, max(0.0, v)) for v in (_norm_dx(dx, cfg), 0.5 * (pt + 1.0), _norm_dx(dx_desired, cfg))]
    return raw, np.array(norm)


def check_action(action, cfg, name="action"):
    """Validate a task action: shape (2,), finite. Returns it as float array (not clipped)."""
    a = np.asarray(action, dtype=float)
    if a.shape != (2,):
        raise ValueError(f"{name} must have shape (2,) (change of dx, dz), got shape {a.shape}")
    a0, a1 = a.tolist()
    if not (math.isfinite(a0) and math.isfinite(a1)):
        raise ValueError(f"{name} must be finite, got {[a0, a1]}")
    return a


def clip_action(action, cfg):
    b = cfg["task"]["action_bound"]
    return np.clip(check_action(action, cfg), -b, b)


def reward(state, action, cfg):
    """Eq 4.2 on the normalised state s (3,) and the normalised action a (2,)."""
    s = np.asarray(state, float)
    a = np.asarray(action, float)
    ws = cfg["task"]["w_state"]
    wa = cfg["task"]["w_action"]
    e_dx = s[0] - s[2]
    pt = 2.0 * s[1] - 1.0
    return float(-(ws[0] * e_dx * e_dx + ws[1] * pt * pt) - (wa[0] * a[0] * a[0] + wa[1] * a[1] * a[1]))


def terminal_reward(r, reason, cfg):
    """Reward of a sample after termination: the high cost of §4.3 for early termination."""
    code = reason if isinstance(reason, int) else REASON_CODES[reason]
    return float(r) - (float(cfg["task"]["terminal_cost"]) if code != NONE else 0.0)


def in_workspace(fingertips, dx, cfg):
    """True when the index/middle/thumb tips are inside the box and dx inside dx_range
    (non-finite values count as outside)."""
    tips = np.asarray(fingertips, float).tolist()
    lo = cfg["task"]["workspace_min"]
    hi = cfg["task"]["workspace_max"]
    for f in WORKSPACE_FINGERS:
        row = tips[f]
        for k in range(3):
            if not (lo[k] <= row[k] <= hi[k]):
                return False
    dlo, dhi = cfg["task"]["dx_range"]
    return dlo <= float(dx) <= dhi


def termination_from_signals(pressure, fingertips, dx, cfg):
    """Termination code from per-finger pressure (4,), fingertips (4, 3) and dx (pure)."""
    p = np.asarray(pressure, float).tolist()
    emergency = cfg["task"]["emergency_pressure"]
    for v in p:
        if not math.isfinite(v) or v > emergency:
            return OVER_PRESSURE
    if not in_workspace(fingertips, dx, cfg):
        return WORKSPACE_EXIT
    if min(p[INDEX], p[THUMB]) < cfg["task"]["contact_lost_pressure"]:
        return CONTACT_LOST
    return NONE


def termination(obs, cfg):
    """Termination reason name ('none', 'over_pressure', 'workspace_exit', 'contact_lost')
    for a HandObservation."""
    code = termination_from_signals(obs.pressure, obs.fingertip_positions, obs.relative_tip[0], cfg)
    return REASONS[code]


def evaluate(obs, action, dx_desired, cfg):
    """Everything the executor needs for one sample from one observation (after the action):

    returns dict(raw_state, state, reward, reason, code, avg_pressure). ``action`` is the action
    that led to ``obs`` (its cost enters the reward).
    """
    avg_p = avg_pressure(obs.pressure)
    raw, s = task_state(obs.relative_tip[0], avg_p, dx_desired, cfg)
    code = termination_from_signals(obs.pressure, obs.fingertip_positions, obs.relative_tip[0], cfg)
    r = reward(s, action, cfg)
    r = terminal_reward(r, code, cfg)
    return {"raw_state": raw, "state": s, "reward": r, "code": code, "reason": REASONS[code], "avg_pressure": avg_p}


def sample_dx_desired(rng, cfg):
    """Context dx_d for an episode: fixed task.dx_desired, or U(dx_desired_range) if sampled."""
    t = cfg["task"]
    if t["sample_dx_desired"]:
        lo, hi = t["dx_desired_range"]
        return float(rng.uniform(lo, hi))
    return float(t["dx_desired"])


def kinematic_pressure(d, width, cfg, contact_distance_offset):
    """Fig 4.4: simulated pressure vs distance d between thumb and index tips (piecewise linear).

    c = d0 - d is the compression with d0 = width + contact_distance_offset (the tip distance at
    first contact). Segments: IV c <= 0: 0 (contact lost); III 0 < c <= c_opt: linear 0 -> p_d;
    II c_opt < c <= c_max: linear p_d -> p_max; I c > c_max: p_max (over-pressure). The optimum
    p_d lies at the II/III border.
    """
    k = cfg["kinematic"]
    p_d = cfg["task"]["p_desired"]
    c = width + contact_distance_offset - d
    c_opt = k["compression_opt"]
    c_max = k["compression_max"]
    if c <= 0.0:
        return 0.0
    if c <= c_opt:
        return p_d * c / c_opt
    if c <= c_max:
        return p_d + (k["p_max"] - p_d) * (c - c_opt) / (c_max - c_opt)
    return float(k["p_max"])
