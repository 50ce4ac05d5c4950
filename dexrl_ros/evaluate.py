"""``dexrl evaluate``: run a learned policy in-process (simulated hand, no ROS) and report its
average reward, episode length, terminations and the oscillation measure -- over several object
widths (the thesis's claim, §4.4, that a policy learned for one width fits various widths) and on
any hand dynamics a sim config sets (``--sim-config``, ``--set``).

The episodes use the same EpisodeRunner as the policy executor (same state, reward and sample
convention), driven by the backend directly. Per episode the oscillation measure of
:mod:`dexrl_ros.oscillation` is computed on the hold phase; an episode's "end" numbers
(|p~|, |dx - dx_d|) are means over its last ``TAIL`` steps.
"""

import csv
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from dexrl_ros import oscillation
from dexrl_ros.execution import REASON_ABORTED, EpisodeRunner, Observation
from dexrl_ros.learning.policy import GaussianPolicy
from dexrl_ros.sim import task
from dexrl_ros.sim.backend import make_backend
from dexrl_ros.sim.config import load_config

#: steps at the end of an episode its end numbers are averaged over
TAIL = 20
#: the end of an episode whose reset left the hand in a terminal state (no step was taken)
INVALID_START = "invalid_start"


def run_episode(hand, runner, episode, seed, width=None, keep_trace=False):
    """One episode; returns its per-episode record (see :func:`evaluate`)."""
    cfg = runner.cfg
    p_d = float(cfg["task"]["p_desired"])
    obs = hand.reset(seed=seed, object_width=width)
    runner.start_episode(episode)
    seq = 0
    rewards, tail, end = [], [], "none"
    tr = {k: [] for k in ("t", "avg_p", "p_tilde", "dx", "a1", "a2")}
    while True:
        seq += 1
        res = runner.on_frame(Observation(seq, obs.pdc.astype(float), obs.fingertip_positions,
                                          float(obs.relative_tip[0])))
        for s in res.samples:
            if not s.truncated:
                rewards.append(s.reward)
            if s.terminal or s.truncated:
                end = "none" if s.truncated else task.REASONS.get(int(s.reason), str(int(s.reason)))
            if s.reason == REASON_ABORTED and s.step == 0:
                end = INVALID_START
            tail.append((abs(s.state_raw[0] - s.dx_desired), abs(s.state_raw[1])))
        if res.episode_over:
            break
        avg = task.avg_pressure(obs.pressure)
        tr["t"].append(obs.time)
        tr["avg_p"].append(avg)
        tr["p_tilde"].append(task.p_tilde(avg, p_d))
        tr["dx"].append(float(obs.relative_tip[0]))
        tr["a1"].append(float(res.action[0]))
        tr["a2"].append(float(res.action[1]))
        obs = hand.step(res.action)
    osc = oscillation.measure(tr["p_tilde"], tr["avg_p"], tr["a2"], float(hand.control_dt))
    last = tail[-TAIL:]
    rec = {"episode": episode, "seed": seed, "steps": len(tr["t"]), "end": end,
           "reward": float(np.mean(rewards)) if rewards else float("nan"), "rewards": len(rewards),
           "abs_p_end": float(np.mean([t[1] for t in last])),
           "abs_dx_end_mm": float(np.mean([t[0] for t in last])) * 1000,
           "oscillation": osc.as_dict(), "dynamics": dict(hand.dynamics)}
    if keep_trace:
        rec["trace"] = {k: np.asarray(v) for k, v in tr.items()}
    return rec


def summarise(records, width, invalid_starts=0):
    """The row of one width from its per-episode records."""
    ends = Counter(r["end"] for r in records if r["end"] != "none")
    rms = [r["oscillation"]["rms_hp"] for r in records if np.isfinite(r["oscillation"]["rms_hp"])]
    hz = [r["oscillation"]["dominant_hz"] for r in records if np.isfinite(r["oscillation"]["dominant_hz"])]
    sc = [r["oscillation"]["sign_changes_per_s"] for r in records
          if np.isfinite(r["oscillation"]["sign_changes_per_s"])]
    n_rewards = sum(r["rewards"] for r in records)
    return {
        "width": float(width), "episodes": len(records), "invalid_starts": int(invalid_starts),
        "mean_reward": float(sum(r["reward"] * r["rewards"] for r in records if r["rewards"]) / max(1, n_rewards)),
        "mean_steps": float(np.mean([r["steps"] for r in records])),
        "terminations": dict(ends), "terminated": int(sum(ends.values())), "estops": int(ends.get("over_pressure", 0)),
        "oscillating": int(sum(r["oscillation"]["oscillating"] for r in records)),
        "rms_hp": float(np.mean(rms)) if rms else float("nan"),
        "rms_hp_max": float(np.max(rms)) if rms else float("nan"),
        "dominant_hz": float(np.median(hz)) if hz else float("nan"),
        "sign_changes_per_s": float(np.mean(sc)) if sc else float("nan"),
        "abs_dx_error_mm": float(np.mean([r["abs_dx_end_mm"] for r in records])),
        "abs_p_tilde": float(np.mean([r["abs_p_end"] for r in records])),
    }


def evaluate(policy, backend="kinematic", widths=(None,), episodes=10, explore=False, seed=0, sim_config=None,
             keep_episodes=False, keep_traces=False):
    """Per width a row: width, episodes, mean_reward (per sample), mean_steps, terminations
    (Counter of early ends by reason), terminated, estops (over-pressure ends: the emergency stop),
    oscillating (episodes judged so), rms_hp (mean) / rms_hp_max, dominant_hz (median),
    sign_changes_per_s (mean), abs_dx_error_mm and abs_p_tilde (means over the last TAIL steps).
    keep_episodes adds the per-episode records ("episode_records"), keep_traces their traces.
    Episodes are reset with seeds ``seed * 1000 + k``, k = 0, 1, ...: the same hands and starts for
    every policy. A reset that leaves the hand in a terminal state (the reset's grip above the
    emergency level, say) is no episode of the policy: it is counted in invalid_starts and the
    next seed is taken, until ``episodes`` episodes ran."""
    cfg = load_config(sim_config, backend=backend)
    hand = make_backend(backend, cfg)
    rows = []
    try:
        for width in widths:
            runner = EpisodeRunner(cfg, explore=explore, seed=seed)
            runner.set_policy(policy)
            recs, invalid, k = [], 0, 0
            while len(recs) < episodes:
                if k >= 2 * episodes + 10:
                    raise ValueError(f"evaluate: {invalid} of {k} resets left the hand in a terminal state")
                rec = run_episode(hand, runner, len(recs), seed * 1000 + k, width, keep_traces)
                k += 1
                if rec["end"] == INVALID_START:
                    invalid += 1
                else:
                    recs.append(rec)
            row = summarise(recs, width if width is not None else cfg["object"]["width"], invalid)
            if keep_episodes or keep_traces:
                row["episode_records"] = recs
            rows.append(row)
    finally:
        hand.close()
    return rows


def load_policy(path_or_random):
    """A GaussianPolicy from a policy JSON, or the initial random policy for 'random'."""
    if path_or_random == "random":
        from dexrl_ros import training
        from dexrl_ros.learning.features import RBFFeatures

        cfg, _, _ = training.learner_settings()
        feats = RBFFeatures.grid(cfg["state_lower"], cfg["state_upper"], cfg["state_grid"], cfg["bandwidth"],
                                 cfg["bandwidth_reading"])
        return GaussianPolicy.initial(feats, cfg["action_lower"], cfg["action_upper"], policy_id="random")
    return GaussianPolicy.from_dict(json.loads(Path(path_or_random).read_text()))


def set_overrides(pairs):
    """{"a.b": value} overrides from ``KEY=YAML`` strings as a nested sim-config dict."""
    import yaml

    out = {}
    for kv in pairs:
        key, sep, value = kv.partition("=")
        if not sep or not key:
            raise ValueError(f"--set {kv!r}: expected KEY=VALUE, e.g. mujoco.kp=20")
        node = out
        parts = key.split(".")
        for part in parts[:-1]:
            node = node.setdefault(part, {})
        node[parts[-1]] = yaml.safe_load(value)
    return out


def register(subparsers):
    p = subparsers.add_parser("evaluate", help="run a policy in-process over object widths and report rewards")
    p.add_argument("--policy", required=True, help="policy JSON (the learner's policy_out) or 'random'")
    p.add_argument("--backend", default="kinematic", choices=("mujoco", "kinematic"))
    p.add_argument("--widths", type=float, nargs="+", default=None, help="object widths [m] (default: the config's)")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--explore", action="store_true", help="sample actions instead of the mean")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--sim-config", default=None, help="sim YAML (hand dynamics, task); default: the built-in")
    p.add_argument("--set", action="append", default=[], metavar="KEY=YAML",
                   help="override a sim-config key, e.g. command_latency=0.03 or mujoco.kp=20 (repeatable)")
    p.add_argument("--csv", default=None, help="also write the table here")
    p.set_defaults(func=_cmd)


def _merge(base, over):
    for k, v in over.items():
        if isinstance(v, dict) and isinstance(base.get(k), dict):
            _merge(base[k], v)
        else:
            base[k] = v
    return base


def _cmd(args):
    try:
        policy = load_policy(args.policy)
    except (OSError, ValueError) as exc:
        print(f"dexrl evaluate: cannot use policy {args.policy}: {exc}", file=sys.stderr)
        return 2
    if args.policy == "random":
        args.explore = True
    try:
        sim_config = load_config(args.sim_config)
        sim_config = _merge(sim_config, set_overrides(args.set))
        rows = evaluate(policy, args.backend, args.widths or (None,), args.episodes, args.explore, args.seed,
                        sim_config=sim_config)
    except (OSError, ValueError) as exc:
        print(f"dexrl evaluate: {exc}", file=sys.stderr)
        return 2
    print(f"policy {policy.policy_id} on the {args.backend} hand, {args.episodes} episodes per width, "
          f"{'sampled' if args.explore else 'mean'} actions; oscillating: rms of high-passed p~ >= "
          f"{oscillation.THRESHOLD_RMS} (docs/sim.md)")
    print(f"{'width mm':>9} {'reward/sample':>14} {'steps':>6} {'|dx-dx_d| mm':>13} {'|p~|':>6} {'osc':>4} "
          f"{'rms_hp':>7} {'Hz':>5} {'flips/s':>7}  terminations")
    for r in rows:
        print(f"{r['width'] * 1000:9.1f} {r['mean_reward']:14.4f} {r['mean_steps']:6.1f} {r['abs_dx_error_mm']:13.2f} "
              f"{r['abs_p_tilde']:6.3f} {r['oscillating']:4d} {r['rms_hp']:7.3f} {r['dominant_hz']:5.1f} "
              f"{r['sign_changes_per_s']:7.1f}  {r['terminations']}")
    if args.csv:
        cols = ["width", "episodes", "mean_reward", "mean_steps", "abs_dx_error_mm", "abs_p_tilde", "oscillating",
                "rms_hp", "rms_hp_max", "dominant_hz", "sign_changes_per_s", "terminated", "estops"]
        with open(args.csv, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["width_m" if c == "width" else c for c in cols] + ["terminations"])
            for r in rows:
                w.writerow([r[c] for c in cols] + [json.dumps(r["terminations"])])
    return 0
