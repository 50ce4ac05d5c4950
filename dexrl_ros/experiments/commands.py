"""``dexrl experiment ...``: the chapter-3 reproductions (``register(subparsers)`` for dexrl_ros.cli)."""

from __future__ import annotations

import json
import sys

from ..learning.config import learner_config, load_config


def policy_iteration_methods():
    from .policy_iteration import METHODS

    return METHODS


def _common(p, default_reps):
    p.add_argument("--seed", type=int, default=0, help="master seed (default 0)")
    p.add_argument("--repetitions", type=int, default=default_reps,
                   help="number of repetitions (default from config/learning.yaml)")
    p.add_argument("--out", required=True, help="output folder for CSV + PNG")
    p.add_argument("--config", default=None, help="learning config YAML (default config/learning.yaml)")
    p.add_argument("--bandwidth", type=float, default=None, help="override the relative bandwidth b")
    p.add_argument("--bandwidth-reading", choices=("variance", "std"), default=None,
                   help="eq 2.6 read as sigma^2 (variance, as written) or as sigma (std)")
    p.add_argument("--no-progress", action="store_true", help="hide the progress bar")


def _lstd_data_size(args):
    from . import lstd_data_size

    cfg = load_config(args.config)["toy_lstd_data_size"]
    reps = cfg["repetitions"] if args.repetitions is None else args.repetitions
    if reps < 1:
        print("--repetitions: must be >= 1", file=sys.stderr)
        return 2
    if args.sizes:
        cfg["train_sizes"] = args.sizes
    _, summary = lstd_data_size.run(cfg, args.seed, reps, args.out, args.bandwidth, args.bandwidth_reading,
                                    progress=not args.no_progress)
    for s in summary:
        print(f"noise {s['noise_variance']:<6} {s['method']:<9} min mean MSTDE {s['min_mstde']:.3e} "
              f"reached (within 10 %) from N = {s['n_reach_min']}; reward at largest N {s['mean_reward'][-1]:.4f}")
    print(f"wrote {args.out}/lstd_data_size.csv and PNGs")
    return 0


def _policy_iteration(args):
    from . import policy_iteration

    cfg = load_config(args.config)["toy_policy_iteration"]
    reps = cfg["repetitions"] if args.repetitions is None else args.repetitions
    if reps < 1:
        print("--repetitions: must be >= 1", file=sys.stderr)
        return 2
    over = {}
    if args.bandwidth is not None:
        over["bandwidth"] = args.bandwidth
    if args.bandwidth_reading is not None:
        over["bandwidth_reading"] = args.bandwidth_reading
    if args.iterations is not None:
        over["max_iterations"] = args.iterations
    if args.epsilon_greedy is not None:
        over["epsilon_greedy"] = args.epsilon_greedy
    if args.reps_data is not None:
        over["reps_data"] = args.reps_data
    if args.ridge is not None:
        over["ridge"] = args.ridge
    if args.lambda_fixed is not None:
        over["lambda_fixed"] = args.lambda_fixed
    try:
        learner_config(dict(cfg["learner"], **over))  # bad overrides: one clear error before any run
    except ValueError as exc:
        print(f"policy-iteration: {exc}", file=sys.stderr)
        return 2
    methods = tuple(args.methods) if args.methods else policy_iteration.METHODS
    _, summary = policy_iteration.run(cfg, args.seed, reps, args.out, over, progress=not args.no_progress,
                                      methods=methods)
    for method, c in summary.items():
        f = c["final_reward"]
        print(f"{method:<15} eval reward: initial {c['eval_reward'][0]:.4f} -> final {c['eval_reward'][-1]:.4f} "
              f"(+- {c['eval_reward_se'][-1]:.4f}); mean of the last {f['window']} iterations "
              f"{f['mean']:.4f} +- {f['se']:.4f}; mean/greedy action final {c['eval_reward_mean'][-1]:.4f}")
    print(json.dumps({"out": args.out}))
    return 0


def _compare(args):
    from . import policy_iteration

    if args.labels and len(args.labels) != len(args.outs):
        print(f"compare: --labels: {len(args.labels)} labels for {len(args.outs)} folders", file=sys.stderr)
        return 2
    try:
        rows = policy_iteration.compare(args.outs, args.method)
    except (OSError, ValueError, KeyError) as exc:
        print(f"compare: {exc}", file=sys.stderr)
        return 2
    print(f"{args.method}: final reward = mean eval reward of the last {policy_iteration.FINAL_WINDOW} iterations "
          f"(mean +- s.e. over repetitions; difference to the first run paired by repetition)")
    for r in rows:
        diff = "" if r["diff"] is None else (f"   diff {r['diff']:+.4f} +- {r['diff_se']:.4f}, "
                                             f"worse in {r['worse']} of {r['paired']}")
        print(f"{r['out']:<40} n = {r['repetitions']:<4} {r['mean']:.4f} +- {r['se']:.4f} "
              f"(median {r['median']:.4f}){diff}")
    if args.plot:
        policy_iteration.plot_compare(rows, args.plot, args.method, args.labels)
        print(f"wrote {args.plot}")
    return 0


def register(subparsers):
    p = subparsers.add_parser("experiment", help="reproduce the thesis's chapter-3 toy experiments")
    sub = p.add_subparsers(dest="experiment", metavar="EXPERIMENT")
    a = sub.add_parser("lstd-data-size", help="Fig 3.2/3.3: training-set size vs MSTDE and greedy reward")
    _common(a, None)
    a.add_argument("--sizes", type=int, nargs="+", default=None, help="training-set sizes (override config)")
    a.set_defaults(func=_lstd_data_size)
    b = sub.add_parser("policy-iteration", help="Fig 3.4: AC-REPS vs epsilon-greedy learning curves")
    _common(b, None)
    b.add_argument("--iterations", type=int, default=None, help="iteration cap (override config)")
    b.add_argument("--epsilon-greedy", type=float, default=None, help="exploration probability of epsilon-greedy")
    b.add_argument("--reps-data", choices=("latest", "window"), default=None,
                   help="AC-REPS on the latest batch (default) or on a window of all recent samples")
    b.add_argument("--ridge", type=float, default=None, help="ridge of the eq 2.20 mean fit (override config)")
    b.add_argument("--lambda-fixed", type=float, default=None,
                   help="the fixed LSTD regularisation lambda of eq 2.15 (override config)")
    b.add_argument("--methods", nargs="+", choices=policy_iteration_methods(), default=None,
                   help="improvement steps to run (default: all of them)")
    b.set_defaults(func=_policy_iteration)
    c = sub.add_parser("compare", help="Fig 3.4 runs side by side: final reward and paired differences")
    c.add_argument("outs", nargs="+", help="output folders of `experiment policy-iteration` (first = baseline)")
    c.add_argument("--method", default="acreps", help="which method's rows to compare (default acreps)")
    c.add_argument("--plot", default=None, help="also write a PNG of the final rewards")
    c.add_argument("--labels", nargs="+", default=None, help="x-axis labels for --plot (default: folder names)")
    c.set_defaults(func=_compare)
    p.set_defaults(func=lambda args: (p.print_help(), 2)[1])
