"""Chapter-4 learning without the graph: the Gymnasium environment and the learner's session in
one process, for many seeds in little time (about 15 s per MuJoCo run on a quiet machine). A
diagnostic for the learning core's robustness across seeds, not part of the product. The training
loop is :func:`dexrl_ros.robustness.train_policy` (the robustness study trains its policies the
same way).

    .venv/bin/python tools/ch4_inprocess.py --seeds 1-8 --backend mujoco
    .venv/bin/python tools/ch4_inprocess.py --seeds 3 --set lambda_log10_bounds=[-6.0,1.0]
    .venv/bin/python tools/ch4_inprocess.py --seeds 1-3 --randomise      # domain randomisation on

Per seed, one line: the average reward of each iteration's batch and the lambda the held-out
search chose (reward/lambda). Samples follow the executor's convention (reward of a_k on the state
it led to; a terminal sample has no next action), dx_d = 0, thesis settings of config/learning.yaml
(section stabilisation) unless --set overrides a learner key; --randomise draws the hand's dynamics
per episode from config/sim.yaml's randomise ranges.
"""

import argparse
import sys

import yaml

from dexrl_ros.robustness import train_policy


def seeds_arg(text):
    out = []
    for part in text.split(","):
        lo, _, hi = part.partition("-")
        out += list(range(int(lo), int(hi or lo) + 1))
    return out


def run(seed, backend, overrides, max_iterations=15, randomise=False):
    sim = {"randomise": {"enabled": True}} if randomise else {}
    _, history = train_policy(backend, sim, seed, max_iterations=max_iterations, learner_overrides=overrides)
    return history


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--seeds", type=seeds_arg, default=[0], help="e.g. 0-7 or 1,3,5")
    ap.add_argument("--backend", default="mujoco", choices=("mujoco", "kinematic"))
    ap.add_argument("--randomise", action="store_true", help="per-episode domain randomisation of the hand")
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
        hist = run(seed, args.backend, overrides, randomise=args.randomise)
        print(f"seed {seed}: " + " ".join(f"{r:.3f}/{lam:.1e}" for r, lam in hist), flush=True)
    return 0


if __name__ == "__main__":
    sys.exit(main())
