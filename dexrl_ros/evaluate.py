"""``dexrl evaluate``: run a learned policy in-process (Gymnasium env, no ROS) and report its
average reward, episode length and terminations -- over several object widths, to measure the
thesis's claim (§4.4) that a policy learned for one width fits various widths.

The episodes use the same EpisodeRunner as the policy executor (same state, reward and sample
convention), driven by the backend directly.
"""

import csv
import json
import sys
from collections import Counter
from pathlib import Path

import numpy as np

from dexrl_ros.execution import EpisodeRunner, Observation
from dexrl_ros.learning.policy import GaussianPolicy
from dexrl_ros.sim.backend import make_backend
from dexrl_ros.sim.config import load_config


def evaluate(policy, backend="kinematic", widths=(None,), episodes=10, explore=False, seed=0, sim_config=None):
    """Per width: dict(width, episodes, mean_reward (per sample), mean_steps, terminations Counter,
    abs_dx_error_mm (mean |dx - dx_d| over the last 20 steps), mean_pressure_error)."""
    cfg = load_config(sim_config, backend=backend)
    hand = make_backend(backend, cfg)
    rows = []
    for width in widths:
        runner = EpisodeRunner(cfg, explore=explore, seed=seed)
        runner.set_policy(policy)
        rewards, steps, ends, dx_err, p_err = [], [], Counter(), [], []
        for ep in range(episodes):
            obs = hand.reset(seed=seed * 1000 + ep, object_width=width)
            runner.start_episode(ep)
            seq, n = 0, 0
            tail = []
            while True:
                seq += 1
                res = runner.on_frame(Observation(seq, obs.pdc.astype(float), obs.fingertip_positions,
                                                  float(obs.relative_tip[0])))
                for s in res.samples:
                    if not s.truncated:
                        rewards.append(s.reward)
                    if s.terminal or s.truncated:
                        ends[s.reason_text.split(":")[0] or "none"] += 1
                    tail.append((abs(s.state_raw[0] - s.dx_desired), abs(s.state_raw[1])))
                if res.episode_over:
                    break
                obs = hand.step(res.action)
                n += 1
            steps.append(n)
            last = tail[-20:]
            dx_err.append(np.mean([t[0] for t in last]) * 1000)
            p_err.append(np.mean([t[1] for t in last]))
        rows.append({"width": float(width if width is not None else cfg["object"]["width"]), "episodes": episodes,
                     "mean_reward": float(np.mean(rewards)), "mean_steps": float(np.mean(steps)),
                     "terminations": dict(ends), "abs_dx_error_mm": float(np.mean(dx_err)),
                     "abs_p_tilde": float(np.mean(p_err))})
    hand.close()
    return rows


def register(subparsers):
    p = subparsers.add_parser("evaluate", help="run a policy in-process over object widths and report rewards")
    p.add_argument("--policy", required=True, help="policy JSON (the learner's policy_out) or 'random'")
    p.add_argument("--backend", default="kinematic", choices=("mujoco", "kinematic"))
    p.add_argument("--widths", type=float, nargs="+", default=None, help="object widths [m] (default: the config's)")
    p.add_argument("--episodes", type=int, default=10)
    p.add_argument("--explore", action="store_true", help="sample actions instead of the mean")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--csv", default=None, help="also write the table here")
    p.set_defaults(func=_cmd)


def _cmd(args):
    if args.policy == "random":
        from dexrl_ros import training
        from dexrl_ros.learning.features import RBFFeatures

        cfg, _, _ = training.learner_settings()
        feats = RBFFeatures.grid(cfg["state_lower"], cfg["state_upper"], cfg["state_grid"], cfg["bandwidth"],
                                 cfg["bandwidth_reading"])
        policy = GaussianPolicy.initial(feats, cfg["action_lower"], cfg["action_upper"], policy_id="random")
        args.explore = True
    else:
        try:
            policy = GaussianPolicy.from_dict(json.loads(Path(args.policy).read_text()))
        except (OSError, ValueError) as exc:
            print(f"dexrl evaluate: cannot use policy {args.policy}: {exc}", file=sys.stderr)
            return 2
    try:
        rows = evaluate(policy, args.backend, args.widths or (None,), args.episodes, args.explore, args.seed)
    except ValueError as exc:
        print(f"dexrl evaluate: {exc}", file=sys.stderr)
        return 2
    print(f"policy {policy.policy_id} on the {args.backend} hand, {args.episodes} episodes per width, "
          f"{'sampled' if args.explore else 'mean'} actions")
    print(f"{'width mm':>9} {'reward/sample':>14} {'steps':>6} {'|dx-dx_d| mm':>13} {'|p~|':>6}  terminations")
    for r in rows:
        print(f"{r['width'] * 1000:9.1f} {r['mean_reward']:14.4f} {r['mean_steps']:6.1f} {r['abs_dx_error_mm']:13.2f} "
              f"{r['abs_p_tilde']:6.3f}  {r['terminations']}")
    if args.csv:
        with open(args.csv, "w", newline="") as f:
            w = csv.writer(f)
            w.writerow(["width_m", "episodes", "mean_reward", "mean_steps", "abs_dx_error_mm", "abs_p_tilde",
                        "terminations"])
            for r in rows:
                w.writerow([r["width"], r["episodes"], r["mean_reward"], r["mean_steps"], r["abs_dx_error_mm"],
                            r["abs_p_tilde"], json.dumps(r["terminations"])])
    return 0
