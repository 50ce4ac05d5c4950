"""``dexrl demo``: the main job -- the simulated graph learns the stabilisation task.

Starts the node graph of config/graph.yaml in lockstep on the simulated hand (MuJoCo by default)
with the thesis's chapter-4 settings (config/learning.yaml, section stabilisation: 5x5x3 state x
3x3 action grid, b = 3, gamma = 0.7, epsilon = 0.1, 100 steps per episode, 2000 samples per
iteration), prints the nodes' progress, and when the learner has converged leaves behind in the
output folder: the episode bags, the learner checkpoint, the final policy (policy.json), the
progress table (progress.csv), the learning curve (learning_curve.png, Fig 4.7) and the policy
field (policy_field.png, Fig 4.6).

``--hands N`` (N > 1) runs the fleet of config/fleet.yaml instead: N hands in /hand1../handN and
one learner in /fleet learning from all of them over DDS (each hand's bags in
``<out>/hand<i>/episodes/``).
"""

import sys
import time
from pathlib import Path

from dexrl_ros import launcher, plots
from dexrl_ros.sim.dynamics import write_randomised_config


def register(subparsers):
    p = subparsers.add_parser("demo", help="the simulated graph learns the stabilisation task (the main job)")
    p.add_argument("--backend", default="mujoco", choices=("mujoco", "kinematic"))
    p.add_argument("--out", default=None, help="output folder (default bags/demo_<UTC time>)")
    p.add_argument("--graph", default=None, help="graph file (default: config/graph.yaml of the package)")
    p.add_argument("--max-iterations", type=int, default=0, help="iteration cap (0: the config's)")
    p.add_argument("--samples-per-iteration", type=int, default=0, help="(0: the config's 2000)")
    p.add_argument("--seed", type=int, default=0)
    p.add_argument("--hands", type=int, default=1, help="hands learning together (a fleet, config/fleet.yaml)")
    p.add_argument("--randomise", action="store_true",
                   help="per-episode domain randomisation of the hand (config/sim.yaml randomise ranges)")
    p.set_defaults(func=run)


def _graph_file(arg, name="graph.yaml"):
    if arg:
        return Path(arg)
    from dexrl_ros.resources import config_file  # the package's one lookup of shipped files

    return config_file(name)


def _fleet_overrides(graph, out, args, overrides):
    """Per-hand files under ``out/hand<i>/`` and per-hand seeds, on top of the one-hand overrides."""
    from dexrl_ros import fleetlaunch

    per = fleetlaunch.overrides_for(graph, overrides)
    for name in per:
        if "/" not in name:
            continue
        hand, node = name.split("/", 1)
        i = int(hand.removeprefix("hand"))
        extra = {"hand_driver": [f"seed:={args.seed * 100 + i}"],
                 "sample_collector": [f"output_dir:={out / hand}"],
                 "policy_executor": [f"seed:={args.seed * 100 + i}", f"reset_seed:={i * 100000 + args.seed}",
                                     f"episode_id_file:={out / hand / 'policy_executor_episode_id.json'}"]}
        per[name] = per[name] + [x for kv in extra.get(node, []) for x in ("-p", kv)]
    return per


def run(args):
    out = Path(args.out or f"bags/demo_{time.strftime('%Y%m%d_%H%M%S', time.gmtime())}").resolve()
    out.mkdir(parents=True, exist_ok=True)
    if not 1 <= args.hands <= 64:
        print("dexrl demo: --hands must be 1..64", file=sys.stderr)
        return 2
    try:
        if args.hands > 1:
            graph = launcher.load_graph(_graph_file(args.graph, "fleet.yaml"), args.hands)
        else:
            graph = launcher.load_graph(_graph_file(args.graph))
    except launcher.GraphError as exc:
        print(f"dexrl demo: {exc}", file=sys.stderr)
        return 2
    learner = [f"checkpoint:={out / 'learner_checkpoint.npz'}", "resume:=false", f"policy_out:={out / 'policy.json'}",
               f"progress_csv:={out / 'progress.csv'}", f"seed:={args.seed}", "stop_when_converged:=true"]
    if args.max_iterations:
        learner.append(f"max_iterations:={args.max_iterations}")
    executor = [f"seed:={args.seed}", f"episode_id_file:={out / 'policy_executor_episode_id.json'}"]
    if args.samples_per_iteration:
        learner.append(f"samples_per_iteration:={args.samples_per_iteration}")
        # a fleet: each hand's share of an iteration (config/fleet.yaml's rule)
        executor.append(f"samples_per_policy:={args.samples_per_iteration // args.hands}")
    overrides = {
        "hand_driver": [f"backend:={args.backend}", "timing_mode:=lockstep", f"seed:={args.seed}"]
        + ([f"sim_config:={write_randomised_config(out / 'sim_randomised.yaml')}"] if args.randomise else []),
        "sample_collector": [f"output_dir:={out}", "run_name:=episodes"],
        "learner": learner,
        "policy_executor": executor,
    }
    overrides = {node: [x for kv in vals for x in ("-p", kv)] for node, vals in overrides.items()}
    if args.hands > 1:
        overrides = _fleet_overrides(graph, out, args, overrides)
    (out / "progress.csv").unlink(missing_ok=True)
    hands = f"{args.hands} {args.backend} hands" if args.hands > 1 else f"{args.backend} hand"
    print(f"dexrl demo: learning the stabilisation task on the {hands}; output in {out}", flush=True)
    t0 = time.monotonic()
    code = launcher.Launcher(graph, overrides).run()
    elapsed = time.monotonic() - t0
    if code != 0:
        print(f"dexrl demo: the graph failed (exit code {code}); logs above, partial results in {out}", file=sys.stderr)
        return code
    if not (out / "progress.csv").is_file():
        print("dexrl demo: the learner finished without any iteration", file=sys.stderr)
        return 1
    p = plots.read_progress(out / "progress.csv")
    plots.learning_curve(out / "progress.csv", out / "learning_curve.png",
                         title=f"Learning curve, {hands} (cf. thesis Fig 4.7)")
    plots.policy_field(out / "policy.json", out / "policy_field.png")
    n_ep = len(list(out.glob("episodes/episode_*"))) + len(list(out.glob("hand*/episodes/episode_*")))
    print(f"dexrl demo: done in {elapsed:.0f} s: {int(p['iteration'][-1])} iterations, "
          f"{int(p['samples'][-1])} samples, "
          f"{n_ep} episode bags; average reward {p['average_reward'][0]:.3f} (first batch) -> "
          f"{p['average_reward'][-1]:.3f} (last), tr(Sigma) {p['trace_sigma'][-1]:.2e}")
    print(f"dexrl demo: wrote {out / 'learning_curve.png'}, {out / 'policy_field.png'}, {out / 'policy.json'}")
    return 0
