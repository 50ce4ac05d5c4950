"""Does the state need the previous action on a delayed hand? A diagnostic for docs/results.md
("Toward the real hand"), not part of the product.

Trains the randomised policy of `dexrl robustness` with the state (dx, p~, previous grip action)
instead of the thesis's (dx, p~, dx_d) -- dx_d is fixed at 0 in the chapter-4 runs, so its
dimension (3 features) carries the previous a2 instead, scaled from [-SPAN, SPAN] to [0, 1]; the
learner and its settings are unchanged -- and evaluates it on the study's conditions with the same
episodes (reset seeds, skipped invalid starts), mean actions, and the same measures.

    .venv/bin/python tools/prev_action_state.py --seed 1 --episodes 50
    .venv/bin/python tools/prev_action_state.py --state thesis --set bandwidth=1.5   # another variant

``--state thesis`` keeps the thesis's state and evaluates with the study's own machinery
(`robustness.evaluate_policies`: the episodes, cells and verdict rule of `dexrl robustness`), so
the tool also measures the other training variants of docs/results.md: ``--set KEY=YAML``
overrides a learner setting, ``--randomise KEY=YAML`` a training randomisation range,
``--samples N`` the samples per iteration, ``--conditions a,b`` picks conditions:

    .venv/bin/python tools/prev_action_state.py --state thesis --randomise joint_friction=[0,0.04]
"""

import argparse
import json
import sys
import time

import numpy as np
import yaml

from dexrl_ros import oscillation, robustness
from dexrl_ros.sim import task
from dexrl_ros.sim.config import load_config
from dexrl_ros.sim.env import PinchStabilizeEnv

SPAN = 0.03  # the learned grip actions stay within +-0.03


def with_prev_action(state, prev):
    s = np.array(state, float)
    s[2] = min(1.0, max(0.0, (float(prev[1]) + SPAN) / (2 * SPAN)))
    return s


def thesis_state(state, prev):
    return np.array(state, float)


def evaluate(policy, condition, episodes, transform=with_prev_action):
    cfg = load_config(robustness.CONDITIONS[condition])
    env = PinchStabilizeEnv(backend="mujoco", config=cfg)
    recs, k = [], 0
    try:
        while len(recs) < episodes:
            obs = env.hand.reset(seed=robustness.EVAL_SEED * 1000 + k)
            k += 1
            ev = task.evaluate(obs, np.zeros(2), 0.0, cfg)
            if ev["code"] != task.NONE:
                continue  # an invalid start, skipped as dexrl evaluate does
            env._step = 0
            s = transform(ev["state"], np.zeros(2))
            pts, ps, a2s, rewards, tail, end = [], [], [], [], [], "none"
            for _ in range(cfg["task"]["episode_steps"]):
                a = np.ravel(policy.mean(s[None, :]))
                pts.append(ev["raw_state"][1])
                ps.append(ev["avg_pressure"])
                a2s.append(a[1])
                s2, r, term, _, info = env.step(a)
                rewards.append(r)
                ev = {"raw_state": info["raw_state"], "avg_pressure": info["avg_pressure"]}
                tail.append(abs(info["raw_state"][1]))
                s = transform(s2, np.clip(a, -0.1, 0.1))
                if term:
                    end = info["reason"]
                    break
            m = oscillation.measure(pts, ps, a2s, env.hand.control_dt)
            recs.append((np.mean(rewards), end, m.oscillating, np.mean(tail[-20:])))
    finally:
        env.close()
    return {"episodes": len(recs), "reward": round(float(np.mean([r[0] for r in recs])), 4),
            "terminations": sum(r[1] != "none" for r in recs), "oscillating": int(sum(r[2] for r in recs)),
            "abs_p": round(float(np.mean([r[3] for r in recs])), 3)}


def _kv(items):
    out = {}
    for kv in items:
        key, _, value = kv.partition("=")
        out[key] = yaml.safe_load(value)
    return out


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--state", choices=("prev_action", "thesis"), default="prev_action")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=YAML", help="override a learner key")
    ap.add_argument("--randomise", action="append", default=[], metavar="KEY=YAML",
                    help="override a range of the training's randomise section, e.g. joint_friction=[0,0.04]")
    ap.add_argument("--samples", type=int, default=0, help="samples per iteration (default: config/learning.yaml)")
    ap.add_argument("--max-iterations", type=int, default=15)
    ap.add_argument("--conditions", default="", help="comma-separated subset of the study's conditions")
    ap.add_argument("--save-policy", default=None, help="write the trained policy JSON here")
    args = ap.parse_args(argv)
    overrides = _kv(args.set)
    sim = {"randomise": dict(_kv(args.randomise), enabled=True)}
    transform = with_prev_action if args.state == "prev_action" else thesis_state
    t0 = time.monotonic()
    policy, hist = robustness.train_policy("mujoco", sim, args.seed, max_iterations=args.max_iterations,
                                           learner_overrides=overrides, state_transform=transform,
                                           samples_per_iteration=args.samples or None)
    print(f"trained: {len(hist)} iterations, batch rewards " + " ".join(f"{r:.3f}" for r, _ in hist)
          + f" ({time.monotonic() - t0:.0f} s)", flush=True)
    if args.save_policy:
        with open(args.save_policy, "w") as fh:
            json.dump(policy.to_dict(), fh)
    names = [c for c in args.conditions.split(",") if c] or list(robustness.CONDITIONS)
    conds = {c: robustness.CONDITIONS[c] for c in names}
    if args.state == "thesis":
        # the study's own evaluation (dexrl evaluate's episodes, cells and verdict rule)
        rows = robustness.evaluate_policies({"randomised": policy}, args.episodes, conds)
        res = {c: robustness.cell(r) for c, r in rows["randomised"].items()}
        held = robustness.verdicts({"randomised": res})["randomised_holds"]
    else:
        res = {c: evaluate(policy, c, args.episodes, transform) for c in names}
        held = robustness.verdicts({"randomised": res})["randomised_holds"]
    for c, r in res.items():
        print(f"{c:14s} holds={held[c]!s:5s} terminations={r['terminations']} oscillating={r['oscillating']}/"
              f"{r['episodes']} abs_p={r['abs_p']:.3f} reward={r['reward']:.4f}", flush=True)
    print(f"total {time.monotonic() - t0:.0f} s wall", flush=True)
    print(json.dumps({"results": res, "holds": held, "iterations": len(hist)}))
    return 0


if __name__ == "__main__":
    sys.exit(main())
