"""Chapter-4 learning without the graph: the Gymnasium environment and the learner's session in
one process, for many seeds in little time (about 15 s per MuJoCo run). A diagnostic for the
learning core's robustness across seeds, not part of the product.

    .venv/bin/python tools/ch4_inprocess.py --seeds 1-8 --backend mujoco
    .venv/bin/python tools/ch4_inprocess.py --seeds 3 --set lambda_log10_bounds=[-6.0,1.0]

Per seed, one line: the average reward of each iteration's batch and the lambda the held-out
search chose (reward/lambda). Samples follow the executor's convention (reward of a_k on the state
it led to; a terminal sample has no next action), dx_d = 0, thesis settings of config/learning.yaml
(section stabilisation) unless --set overrides a learner key.
"""

import argparse
import sys

import numpy as np
import yaml

from dexrl_ros.sim.env import make_env
from dexrl_ros.training import LearnerSession, learner_settings


def seeds_arg(text):
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def run(seed, backend, overrides, max_iterations=15):
    cfg, spi, _ = learner_settings(None, "stabilisation")
    cfg = dict(cfg, **overrides, seed=seed)
    session = LearnerSession(cfg, spi)
    env = make_env(backend=backend)  # TimeLimit ends the episodes at task.episode_steps
    rng = np.random.default_rng(seed + 100)
    history, episode = [], 0
    while not session.converged and session.iteration < max_iterations:
        policy = session.policy
        s, _ = env.reset(seed=int(rng.integers(2**31 - 1)), options={"dx_desired": 0.0})
        s = s.astype(float)
        a = np.ravel(policy.sample(s, rng))
        rows = []
        while True:
            s2, r, terminal, truncated, _ = env.step(a)
            s2 = s2.astype(float)
            a2 = np.zeros(2) if terminal else np.ravel(policy.sample(s2, rng))
            rows.append((s, a, r, s2, a2, terminal))
            if terminal or truncated:
                break
            s, a = s2, a2
        cols = list(zip(*rows))
        trans = {k: np.array(v, dtype=bool if k == "terminal" else float)
                 for k, v in zip(("s", "a", "r", "s_next", "a_next", "terminal"), cols)}
        for report, _ in session.add_episode(f"episode{episode}", trans):
            history.append((report["average_reward"], report["lam"]))
        episode += 1
    return history


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=seeds_arg, default=[0], help="e.g. 0-7 or 1,3,5")
    ap.add_argument("--backend", default="mujoco", choices=("mujoco", "kinematic"))
    ap.add_argument("--set", action="append", default=[], metavar="KEY=YAML",
                    help="override a learner key, e.g. test_fraction=0.2")
    args = ap.parse_args(argv)
    overrides = {}
    for kv in args.set:
        key, sep, value = kv.partition("=")
        if not sep:
            ap.error(f"--set {kv!r}: expected KEY=VALUE")
        overrides[key] = yaml.safe_load(value)
    for seed in args.seeds:
        hist = run(seed, args.backend, overrides)
        print(f"seed {seed}: " + " ".join(f"{r:.3f}/{lam:.1e}" for r, lam in hist), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
