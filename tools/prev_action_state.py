"""Does the state need the previous action on a delayed hand? A diagnostic for docs/results.md
("Toward the real hand"), not part of the product.

Trains the randomised policy of `dexrl robustness` with the state (dx, p~, previous grip action)
instead of the thesis's (dx, p~, dx_d) -- dx_d is fixed at 0 in the chapter-4 runs, so its
dimension (3 features) carries the previous a2 instead, scaled from [-SPAN, SPAN] to [0, 1]; the
learner and its settings are unchanged -- and evaluates it on the study's conditions with the same
episodes (reset seeds, skipped invalid starts), mean actions, and the same measures.

    .venv/bin/python tools/prev_action_state.py --seed 1 --episodes 50
    .venv/bin/python tools/prev_action_state.py --state thesis --set bandwidth=1.5   # another variant

``--state thesis`` keeps the thesis's state (then the numbers are those of `dexrl robustness`'s
randomised policy up to the last digits: this loop reads the end |p~| one frame later);
``--set KEY=YAML`` overrides a learner setting.
"""

import argparse
import json
import sys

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


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seed", type=int, default=1)
    ap.add_argument("--episodes", type=int, default=50)
    ap.add_argument("--state", choices=("prev_action", "thesis"), default="prev_action")
    ap.add_argument("--set", action="append", default=[], metavar="KEY=YAML", help="override a learner key")
    args = ap.parse_args(argv)
    overrides = {}
    for kv in args.set:
        key, _, value = kv.partition("=")
        overrides[key] = yaml.safe_load(value)
    transform = with_prev_action if args.state == "prev_action" else thesis_state
    policy, hist = robustness.train_policy("mujoco", {"randomise": {"enabled": True}}, args.seed,
                                           learner_overrides=overrides, state_transform=transform)
    print(f"trained: {len(hist)} iterations, batch rewards " + " ".join(f"{r:.3f}" for r, _ in hist), flush=True)
    res = {c: evaluate(policy, c, args.episodes, transform) for c in robustness.CONDITIONS}
    for c, r in res.items():
        print(f"{c:14s} {r}", flush=True)
    print(json.dumps(res))
    return 0


if __name__ == "__main__":
    sys.exit(main())
