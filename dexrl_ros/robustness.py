"""``dexrl robustness [--quick]``: the study "Toward the real hand" (docs/results.md).

1. Calibration of the oscillation measure (:mod:`dexrl_ros.oscillation`): a hand-made high-gain
   grip controller and a well-damped one on the stick-slip hand; the high-gain one must be judged
   oscillating in every episode, the damped one in none.
2. Three policies, each a seeded in-process run of the real learner (the chapter-4 settings of
   config/learning.yaml, :class:`dexrl_ros.training.LearnerSession` fed episode by episode from
   the Gymnasium environment, as ``tools/ch4_inprocess.py`` does): (a) ``kinematic``, learned on the
   thesis's kinematic simulation; (b) ``nominal``, on the ideal MuJoCo hand; (c) ``randomised``, on
   the MuJoCo hand with per-episode domain randomisation (config/sim.yaml ``randomise``).
3. Every policy, mean actions, on the MuJoCo hand under held-out conditions no training saw
   (:data:`CONDITIONS`: each outside the randomisation ranges) and the nominal hand, the same
   episodes (start states from their own seeds) for every policy: reward per sample, early
   terminations and e-stops, oscillating episodes, |p~| and |dx - dx_d| at the end.

The last line printed is one JSON object {policy: {condition: {terminations, estops, oscillating,
reward, abs_p, abs_dx_mm, episodes, ...}}}. ``--out DIR`` keeps the policies, the per-condition
table, the results and trace PNGs.
"""

from __future__ import annotations

import json
import sys
import time
from pathlib import Path

import numpy as np

from dexrl_ros import oscillation
from dexrl_ros.sim import task
from dexrl_ros.sim.config import load_config

#: the training of each policy: (backend, sim config)
POLICIES = {
    "kinematic": ("kinematic", {}),
    "nominal": ("mujoco", {}),
    "randomised": ("mujoco", {"randomise": {"enabled": True}}),
}
_STICK = {"mujoco": {"joint_friction": 0.03, "joint_friction_static": 0.06}}
_LATENCY = {"command_latency": 0.03}
_GAINS = {"mujoco": {"kp": 20.0, "kv": 0.3}}
_LAG = {"biotac": {"pdc_tau": 0.03}}


def _merged(*parts):
    out = {}
    for p in parts:
        for k, v in p.items():
            out[k] = dict(out.get(k, {}), **v) if isinstance(v, dict) else v
    return out


#: the held-out conditions (MuJoCo hand), beside the nominal hand
CONDITIONS = {
    "nominal": {},
    "stick_slip": _STICK,  # sliding 0.03 N m, breakaway 0.06 N m
    "latency_30ms": _LATENCY,  # 3 control periods
    "gains_2x": _GAINS,  # kp 20 N m/rad, kv 0.3 N m s/rad
    "pdc_lag": _LAG,  # 30 ms time constant
    "combined": _merged(_STICK, _LATENCY, _GAINS, _LAG),
}
#: reset seeds of the evaluation episodes: EVAL_SEED * 1000 + k (training draws its own)
EVAL_SEED = 7
#: the study's goal for the randomised policy (issue "Toward the real hand")
GOAL_ABS_P = 0.1


# --- training -------------------------------------------------------------------------------------

def train_policy(backend, sim_config, seed, max_iterations=15, learner_overrides=None, log=None,
                 state_transform=None, samples_per_iteration=None):
    """One seeded in-process run of the learner (chapter-4 settings). Returns (policy, history)
    with history = [(average reward of the batch, lambda)] per iteration. ``state_transform(s,
    previous action)`` replaces the state the learner sees and ``samples_per_iteration`` the
    chapter-4 batch size (diagnostics: tools/prev_action_state.py)."""
    def tf(state, prev):
        return state if state_transform is None else state_transform(state, prev)

    from dexrl_ros.sim.env import make_env
    from dexrl_ros.training import LearnerSession, learner_settings

    cfg, spi, _ = learner_settings(None, "stabilisation")
    spi = int(samples_per_iteration or spi)
    cfg = dict(cfg, **(learner_overrides or {}), seed=seed)
    session = LearnerSession(cfg, spi, run_id=f"{backend}_seed{seed}")
    # TimeLimit (Gymnasium's convention) ends the episodes at task.episode_steps
    env = make_env(backend=backend, config=load_config(sim_config))
    bound = env.unwrapped.cfg["task"]["action_bound"]
    rng = np.random.default_rng(seed + 100)
    history, episode = [], 0
    try:
        while not session.converged and session.iteration < max_iterations:
            policy = session.policy
            s, _ = env.reset(seed=int(rng.integers(2**31 - 1)), options={"dx_desired": 0.0})
            s = tf(s.astype(float), np.zeros(2))
            a = np.ravel(policy.sample(s, rng))
            rows = []
            while True:
                s2, r, terminal, truncated, _ = env.step(a)
                s2 = tf(s2.astype(float), np.clip(a, -bound, bound))
                a2 = np.zeros(2) if terminal else np.ravel(policy.sample(s2, rng))
                rows.append((s, a, r, s2, a2, terminal))
                if terminal or truncated:
                    break
                s, a = s2, a2
            cols = list(zip(*rows))
            trans = {k: np.array(v, dtype=bool if k == "terminal" else float)
                     for k, v in zip(("s", "a", "r", "s_next", "a_next", "terminal"), cols)}
            for report, _ in session.add_episode(f"episode{episode}", trans):
                history.append((float(report["average_reward"]), float(report["lam"])))
                if log:
                    log(f"  iteration {len(history)}: batch reward {history[-1][0]:.3f}")
            episode += 1
    finally:
        env.close()
    return session.policy, history


# --- calibration ----------------------------------------------------------------------------------

def _hand_made(kind):
    """The calibration controllers on the raw state (dx, p~): 'high_gain' (a2 = 0.6 p~) and
    'damped' (a2 = 0.08 p~ outside |p~| < 0.15, slow dx correction outside 1 mm, small actions)."""
    def act(dx, pt, cfg):
        scale = cfg["task"]["action_scale"]
        if kind == "high_gain":
            return np.clip([-0.3 * dx / scale, 0.6 * pt], -0.1, 0.1)
        a1 = 0.0 if abs(dx) < 0.001 else float(np.clip(-0.1 * dx / scale, -0.02, 0.02))
        a2 = 0.0 if abs(pt) < 0.15 else 0.08 * pt
        return np.clip([a1, a2], -0.1, 0.1)
    return act


def run_controller(kind, sim_config, episodes, seed=EVAL_SEED, keep_traces=False):
    """Episodes of a hand-made controller on the MuJoCo hand: per episode the oscillation measure,
    end and (keep_traces) the trace."""
    from dexrl_ros.sim.backend import make_backend

    cfg = load_config(sim_config)
    hand = make_backend("mujoco", cfg)
    act = _hand_made(kind)
    p_d = cfg["task"]["p_desired"]
    out = []
    try:
        for ep in range(episodes):
            obs = hand.reset(seed=seed * 1000 + ep)
            tr = {k: [] for k in ("t", "avg_p", "p_tilde", "dx", "a1", "a2")}
            end = "none"
            for _ in range(cfg["task"]["episode_steps"]):
                avg = task.avg_pressure(obs.pressure)
                pt = task.p_tilde(avg, p_d)
                a = act(float(obs.relative_tip[0]), pt, cfg)
                for k, v in zip(tr, (obs.time, avg, pt, float(obs.relative_tip[0]), a[0], a[1])):
                    tr[k].append(v)
                obs = hand.step(a)
                end = task.termination(obs, cfg)
                if end != "none":
                    break
            m = oscillation.measure(tr["p_tilde"], tr["avg_p"], tr["a2"], hand.control_dt)
            rec = {"end": end, "oscillation": m.as_dict(), "abs_p_end": float(np.mean(np.abs(tr["p_tilde"][-20:])))}
            if keep_traces:
                rec["trace"] = {k: np.asarray(v) for k, v in tr.items()}
            out.append(rec)
    finally:
        hand.close()
    return out


def calibrate(episodes, keep_traces=False):
    """Both hand-made controllers on the stick-slip hand; returns {kind: summary (+ records)}."""
    out = {}
    for kind in ("high_gain", "damped"):
        recs = run_controller(kind, CONDITIONS["stick_slip"], episodes, keep_traces=keep_traces)
        rms = [r["oscillation"]["rms_hp"] for r in recs]
        out[kind] = {"episodes": len(recs), "oscillating": int(sum(r["oscillation"]["oscillating"] for r in recs)),
                     "rms_hp_min": float(np.nanmin(rms)), "rms_hp_max": float(np.nanmax(rms)),
                     "rms_hp_mean": float(np.nanmean(rms)),
                     "dominant_hz": float(np.nanmedian([r["oscillation"]["dominant_hz"] for r in recs])),
                     "sign_changes_per_s": float(np.nanmean([r["oscillation"]["sign_changes_per_s"] for r in recs])),
                     "records": recs}
    return out


# --- the study ------------------------------------------------------------------------------------

def cell(row):
    """The JSON cell of one policy x condition from an evaluate() row."""
    return {"episodes": row["episodes"], "invalid_starts": row["invalid_starts"], "terminations": row["terminated"],
            "estops": row["estops"],
            "oscillating": row["oscillating"], "reward": round(row["mean_reward"], 5),
            "abs_p": round(row["abs_p_tilde"], 4), "abs_dx_mm": round(row["abs_dx_error_mm"], 3),
            "rms_hp": round(row["rms_hp"], 4), "rms_hp_max": round(row["rms_hp_max"], 4),
            "dominant_hz": round(row["dominant_hz"], 2), "sign_changes_per_s": round(row["sign_changes_per_s"], 2),
            "ends": dict(row["terminations"])}


def evaluate_policies(policies, episodes, conditions=None, keep_traces=False):
    """{policy: {condition: evaluate() row}} on the MuJoCo hand, the same episodes for all."""
    from dexrl_ros.evaluate import evaluate

    out = {}
    for name, policy in policies.items():
        out[name] = {}
        for cond, over in (conditions or CONDITIONS).items():
            out[name][cond] = evaluate(policy, "mujoco", episodes=episodes, seed=EVAL_SEED, sim_config=over,
                                       keep_traces=keep_traces)[0]
    return out


def verdicts(results):
    """The study's verdicts: does the randomised policy hold the grasp everywhere (0 terminations,
    0 oscillating, |p~| <= GOAL_ABS_P), and where does the thesis-style policy fail?"""
    rand = results.get("randomised", {})
    held = {c: (r["terminations"] == 0 and r["oscillating"] == 0 and r["abs_p"] <= GOAL_ABS_P) for c, r in rand.items()}
    kin = results.get("kinematic", {})
    fails = [c for c, r in kin.items() if r["terminations"] > 0 or r["oscillating"] > 0]
    return {"randomised_holds": held, "kinematic_fails_on": fails}


def _table(results):
    conds = list(next(iter(results.values())))
    lines = ["| policy | condition | reward/sample | terminations (e-stops) | oscillating | \\|p̃\\| end | "
             "\\|Δx − Δx_d\\| end (mm) | rms high-passed p̃ (max) | dominant Hz | grip reversals/s |",
             "|---|---|---|---|---|---|---|---|---|---|"]
    for pol, row in results.items():
        for c in conds:
            r = row[c]
            lines.append(f"| {pol} | {c} | {r['reward']:.3f} | {r['terminations']} ({r['estops']}) | "
                         f"{r['oscillating']}/{r['episodes']} | {r['abs_p']:.3f} | {r['abs_dx_mm']:.2f} | "
                         f"{r['rms_hp']:.3f} ({r['rms_hp_max']:.3f}) | {r['dominant_hz']:.1f} | "
                         f"{r['sign_changes_per_s']:.1f} |")
    return "\n".join(lines)


def run_study(seed=1, episodes=50, calibration_episodes=20, out=None, log=print, max_iterations=15):
    """The whole study; returns (results {policy: {condition: cell}}, info)."""
    t0 = time.monotonic()
    c0 = time.process_time()
    info = {"seed": seed, "episodes": episodes, "threshold_rms": oscillation.THRESHOLD_RMS}
    cal = calibrate(calibration_episodes, keep_traces=out is not None)
    info["calibration"] = {k: {kk: vv for kk, vv in v.items() if kk != "records"} for k, v in cal.items()}
    for k, v in info["calibration"].items():
        log(f"calibration, {k} controller on the stick-slip hand: {v['oscillating']}/{v['episodes']} oscillating, "
            f"rms high-passed p~ {v['rms_hp_min']:.3f}..{v['rms_hp_max']:.3f} (threshold {oscillation.THRESHOLD_RMS})")
    policies, histories = {}, {}
    for name, (backend, sim_over) in POLICIES.items():
        t = time.monotonic()
        log(f"training '{name}' ({backend} hand{', randomised' if sim_over else ''}, seed {seed}) ...")
        policies[name], histories[name] = train_policy(backend, sim_over, seed, max_iterations=max_iterations)
        log(f"  '{name}': {len(histories[name])} iterations, last batch reward {histories[name][-1][0]:.3f}, "
            f"{time.monotonic() - t:.0f} s")
    info["training"] = {k: {"iterations": len(h), "batch_rewards": [round(r, 4) for r, _ in h]}
                        for k, h in histories.items()}
    log(f"evaluating {len(policies)} policies x {len(CONDITIONS)} conditions x {episodes} episodes ...")
    rows = evaluate_policies(policies, episodes, keep_traces=out is not None)
    results = {p: {c: cell(r) for c, r in row.items()} for p, row in rows.items()}
    info["verdicts"] = verdicts(results)
    info["wall_s"] = round(time.monotonic() - t0, 1)
    info["cpu_s"] = round(time.process_time() - c0, 1)
    log(_table(results))
    log(f"verdicts: {json.dumps(info['verdicts'])}")
    if out is not None:
        _write_outputs(Path(out), policies, rows, results, cal, info)
        log(f"wrote {out}/")
    return results, info


# --- outputs --------------------------------------------------------------------------------------

def _write_outputs(out, policies, rows, results, cal, info):
    out.mkdir(parents=True, exist_ok=True)
    for name, pol in policies.items():
        (out / f"policy_{name}.json").write_text(json.dumps(pol.to_dict()))
    (out / "results.json").write_text(json.dumps({"results": results, "info": info}, indent=1))
    (out / "table.md").write_text(_table(results) + "\n")
    from dexrl_ros import robustness_plots

    robustness_plots.calibration_png(out / "oscillation_calibration.png", cal)
    robustness_plots.failing_surviving_png(out / "episode_failing_surviving.png", rows)
    robustness_plots.worst_episode_png(out / "episode_randomised_worst_combined.png", rows)


# --- CLI ------------------------------------------------------------------------------------------

#: --quick: episodes per policy x condition, calibration episodes
QUICK_EPISODES = 10
QUICK_CALIBRATION = 6


def register(subparsers):
    p = subparsers.add_parser("robustness", help="the 'toward the real hand' study: policies under held-out dynamics")
    p.add_argument("--quick", action="store_true",
                   help=f"{QUICK_EPISODES} instead of 50 episodes per policy and condition (same training)")
    p.add_argument("--episodes", type=int, default=0, help="episodes per policy and condition (default 50)")
    p.add_argument("--seed", type=int, default=1, help="seed of the three training runs")
    p.add_argument("--out", default=None, help="folder for policies, results.json, table.md and PNGs")
    p.set_defaults(func=_cmd)


def _cmd(args):
    episodes = args.episodes or (QUICK_EPISODES if args.quick else 50)
    cal = QUICK_CALIBRATION if args.quick else 20
    if episodes < 1:
        print("dexrl robustness: --episodes must be >= 1", file=sys.stderr)
        return 2
    results, info = run_study(seed=args.seed, episodes=episodes, calibration_episodes=cal, out=args.out,
                              log=lambda s: print(s, flush=True))
    print(f"dexrl robustness: {info['wall_s']} s wall, {info['cpu_s']} s CPU", flush=True)
    print(json.dumps(results, separators=(",", ":")))
    return 0
