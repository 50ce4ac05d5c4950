"""``dexrl learn --bags PATH [PATH ...]``: policy iteration on recorded episodes.

The same code path as the live learner node: :func:`dexrl_ros.training.bag_episodes` reads each
episode bag with :func:`dexrl_ros.bags.transitions.transitions_from_bag` (task-state topic, or
the raw topics when it is missing), and :class:`dexrl_ros.training.LearnerSession` adds the
episodes whole, in bag order, running one LSTD + AC-REPS step whenever ``samples_per_iteration``
new samples are in -- so the collector's bags of a live run, learned offline with the same
settings, give the live learner's policy. Stops when converged (tr(Sigma) below the tolerance or
the iteration cap) or when the data is used up. Writes the learner's checkpoint format (and
optionally the policy as JSON), prints one progress line per iteration, and can publish the
final policy to a running executor (``--publish``).

A fleet's learner gets its episodes over DDS from several hands, in the order they arrived; its
checkpoint lists the episode keys in the order it used them. ``--order CHECKPOINT`` replays that
order over the bags of all hosts (``--bags host1/bags host2/bags ...``): the episodes are matched
by the fleet key each bag carries, checked against the content digest the learner recorded, and
learned with the learner's run id, ``reps_samples`` rule, ``samples_per_iteration`` and learner
settings (seed and iteration cap included), all taken from the checkpoint -- giving the live
learner's policy. A flag that would replay with another value than the checkpoint's is refused
(exit 2), naming the flag, both values and the checkpoint.
Without ``--order``, episodes are used in bag order with the run id ``offline``: samples of
other runs count as drawn from the current policy, as in plain batch learning from a data set.
"""

from __future__ import annotations

import sys
import time

from dexrl_ros.fileio import write_json_atomic


def register(subparsers, guard=lambda f: f):
    p = subparsers.add_parser("learn", help="policy iteration (LSTD + AC-REPS) on recorded episode bags")
    p.add_argument("--bags", nargs="+", required=True, metavar="PATH",
                   help="episode bags, run folders, .mcap or .db3 files (MCAP or sqlite3 storage)")
    p.add_argument("--config", default=None, help="learning.yaml (default: the package's config/learning.yaml)")
    p.add_argument("--section", default=None, help="section of learning.yaml (default stabilisation)")
    p.add_argument("--samples-per-iteration", type=int, default=0,
                   help="0: the section's value (with --order: the checkpoint's)")
    p.add_argument("--max-iterations", type=int, default=0,
                   help="iteration cap (0: the section's max_iterations; with --order: the checkpoint's)")
    p.add_argument("--seed", type=int, default=None,
                   help="learner seed (as the learner node's 'seed'; default 0, with --order the checkpoint's)")
    p.add_argument("--run-id", default=None, help="prefix of the policy ids (default: offline, or the run id "
                   "of the --order checkpoint)")
    p.add_argument("--order", default=None, metavar="CHECKPOINT",
                   help="replay the episode order of a (fleet) learner's checkpoint over the bags of all hosts")
    p.add_argument("--reps-samples", default=None, choices=("current", "all"),
                   help="samples AC-REPS uses (default: current, or the --order checkpoint's rule)")
    p.add_argument("--checkpoint", default="learner_checkpoint.npz", help="checkpoint written after every iteration")
    p.add_argument("--policy-out", default="", help="also write the final policy as JSON here")
    p.add_argument("--task-state-topic", default="task_state", help="(relative names also match namespaced ones)")
    p.add_argument("--tactile-topic", default="tactile", help="raw-topic rebuild (bags without task states)")
    p.add_argument("--fingertips-topic", default="fingertips", help="raw-topic rebuild")
    p.add_argument("--command-topic", default="command", help="raw-topic rebuild")
    p.add_argument("--dx-desired", type=float, default=None,
                   help="raw-topic rebuild: the context dx_d [m] (default: the sim config's task.dx_desired)")
    p.add_argument("--blas-threads", type=int, default=1,
                   help="BLAS threads while episodes are added (as the learner node's blas_threads; 0: default)")
    p.add_argument("--iterate-threads", type=int, default=0,
                   help="BLAS threads for the iterations (as the learner's iterate_threads; 0: one per core)")
    p.add_argument("--publish", action="store_true",
                   help="publish the final policy on 'policy' (transient_local) for a running executor")
    p.add_argument("--publish-wait", type=float, default=5.0, help="seconds to wait for a subscriber when publishing")
    p.set_defaults(func=guard(cmd_learn))


def _line(r):
    return (f"iteration {r['iteration']:3d}  samples {r['n_samples']:7d}  avg reward {r['average_reward']:9.4f}  "
            f"lambda {r['lam']:.2e}  KL {r['kl']:.4f}  tr(Sigma) {r['trace_sigma']:.3e}  {r['time_s']:.2f} s"
            + ("  converged" if r["converged"] else ""))


def cmd_learn(args):
    import contextlib

    from dexrl_ros import blas

    # as the learner node: few BLAS threads while adding episodes, the default for iterations
    # (restored afterwards: this may run inside another program, e.g. a test)
    around_iterate = blas.setup(0, args.iterate_threads or (max(blas.get_threads() or [0])))
    with blas.threads(args.blas_threads) if args.blas_threads else contextlib.nullcontext():
        return _learn(args, around_iterate)


def _learn(args, around_iterate):
    from dexrl_ros import training
    from dexrl_ros.bags.reader import BagError, Report

    if args.samples_per_iteration < 0 or args.max_iterations < 0:
        print("error: --samples-per-iteration and --max-iterations must be >= 0", file=sys.stderr)
        return 2
    run_id, reps, order, digests = args.run_id or "offline", args.reps_samples or "current", None, {}
    if args.order:
        try:
            ck = training.LearnerSession.load(args.order)
        except (OSError, training.CheckpointError) as exc:
            print(f"error: --order: {exc}", file=sys.stderr)
            return 2
        order, digests = list(ck.consumed), ck.digests
        try:
            cfg, spi, run_id, reps = replay_settings(args, ck)
        except ValueError as exc:
            print(f"error: --order {args.order}: {exc}", file=sys.stderr)
            return 2
    else:
        try:
            cfg, spi, _ = training.learner_settings(args.config, args.section or "stabilisation")
        except (ValueError, OSError) as exc:
            print(f"error: learning config: {exc}", file=sys.stderr)
            return 2
        cfg = dict(cfg, seed=args.seed or 0)
        if args.max_iterations:
            cfg["max_iterations"] = args.max_iterations
        spi = args.samples_per_iteration or spi
    # a replay's lineage of policy ids is the live learner's (which of its samples were stale)
    session = training.LearnerSession(cfg, spi, run_id, reps, run_base=ck.run_base if args.order else None)
    session.around_iterate = around_iterate
    report = Report()
    episodes = samples = 0
    t_start = time.perf_counter()
    read_any = False
    raw = {"tactile_topic": args.tactile_topic, "fingertips_topic": args.fingertips_topic,
           "command_topic": args.command_topic, "dx_desired": args.dx_desired}

    def found():
        for path in args.bags:
            try:
                yield from training.bag_episodes(path, report, args.task_state_topic, raw)
            except BagError as exc:
                print(f"error: {exc}", file=sys.stderr)

    # exactly what the live learner was fed (one episode per collector bag; a bag of several
    # episodes, as ros2 bag record makes, episode by episode), in bag order or in --order's
    stream = found() if order is None else _in_order(found(), order, digests)
    if stream is None:
        return 1
    for key, trans, t in stream:
        read_any = True
        episodes += 1 if len(t) else 0
        samples += len(t)
        t0 = time.perf_counter()
        for r, _policy in session.add_episode(key, trans, t.policy_ids):
            session.save(args.checkpoint)
            r["time_s"] = time.perf_counter() - t0
            print(_line(r), flush=True)
        if session.converged:
            break
    for w in report.warnings:
        print(f"warning: {w}", file=sys.stderr)
    if report.dropped:
        print("dropped samples: " + ", ".join(f"{k} {v}" for k, v in sorted(report.dropped.items())), file=sys.stderr)
    if not read_any:
        print("error: no readable episode bags in " + " ".join(args.bags), file=sys.stderr)
        return 1
    session.save(args.checkpoint)
    pol = session.policy
    state = ("converged" if session.converged else
             f"data used up ({session.n_pending} sample(s) left over, fewer than samples_per_iteration {spi})")
    print(f"{episodes} episode(s), {samples} samples, {session.iteration} iteration(s) in "
          f"{time.perf_counter() - t_start:.1f} s: {state}; policy {pol.policy_id}, tr(Sigma) {pol.trace_sigma():.3e}")
    print(f"checkpoint: {args.checkpoint}")
    if args.policy_out:
        out = write_json_atomic(args.policy_out, pol.to_dict())
        print(f"policy: {out}")
    if args.publish:
        return _publish(pol, args.publish_wait)
    return 0


def replay_settings(args, ck):
    """(learner config, samples_per_iteration, run id, reps_samples) for replaying the checkpoint
    session ``ck``: the checkpoint's values. A flag given with another value raises ValueError
    naming the flag and both values (replaying with it would not give the live policy)."""
    import json

    from dexrl_ros import training

    cfg = json.loads(json.dumps(ck.pi.config))
    differ = []

    def flag(name, given, have, what):
        if given is not None and given != have:
            differ.append(f"{name} {given!r} differs from the checkpoint's {what} {have!r}")

    flag("--samples-per-iteration", args.samples_per_iteration or None, ck.samples_per_iteration,
         "samples_per_iteration")
    flag("--seed", args.seed, cfg["seed"], "seed")
    flag("--max-iterations", args.max_iterations or None, cfg["max_iterations"], "max_iterations")
    flag("--run-id", args.run_id, ck.run_id, "run id")
    flag("--reps-samples", args.reps_samples, ck.reps_samples, "reps_samples")
    if args.config is not None or args.section is not None:  # the rest of the learner settings
        section = args.section or "stabilisation"
        try:
            sec, _, _ = training.learner_settings(args.config, section)
            mine = training.full_learner_config(dict(sec, seed=cfg["seed"], max_iterations=cfg["max_iterations"]))
            mine = json.loads(json.dumps(mine))
        except (ValueError, OSError) as exc:
            raise ValueError(f"learning config: {exc}") from None
        names = " ".join(f"{k} {v}" for k, v in (("--config", args.config), ("--section", args.section)) if v)
        for k in sorted(set(mine) | set(cfg)):
            if mine.get(k) != cfg.get(k):
                differ.append(f"{names}: learner setting {k} {mine.get(k)!r} differs from the checkpoint's "
                              f"{cfg.get(k)!r}")
    if differ:
        raise ValueError("; ".join(differ) + " (the replay would not give the live policy: leave the flag out "
                         "to use the checkpoint's value)")
    return cfg, ck.samples_per_iteration, ck.run_id, ck.reps_samples


def _in_order(episodes, order, digests):
    """The episodes of ``order`` (keys), in that order, from the bags found; None (after printing
    what is missing or differs) when the bags cannot reproduce it."""
    from dexrl_ros import fleet

    by_key = {}
    for key, trans, t in episodes:
        by_key.setdefault(key, (trans, t))
    missing = [k for k in order if k not in by_key]
    if missing:
        print(f"error: --order: {len(missing)} of the {len(order)} episodes the learner used are in none of the bags "
              f"given, e.g. {', '.join(missing[:5])}", file=sys.stderr)
        return None
    differ = [k for k in order if k in digests and digests[k] != fleet.digest(by_key[k][0], by_key[k][1].policy_ids)]
    if differ:
        print(f"error: --order: {len(differ)} bag(s) differ from what the learner used, e.g. {', '.join(differ[:5])}",
              file=sys.stderr)
        return None
    extra = len(set(by_key) - set(order))
    if extra:
        print(f"note: {extra} episode(s) in the bags were not used by the learner (after it stopped, or not "
              "delivered): left out", file=sys.stderr)
    return iter([(k, *by_key[k]) for k in order])


def _publish(policy, wait_s):
    import rclpy

    from dexrl_msgs.msg import PolicyParams
    from dexrl_ros.nodes.common import QOS_LATCHED, TOPIC_POLICY
    from dexrl_ros.nodes.convert import policy_to_msg

    rclpy.init(args=[])
    try:
        node = rclpy.create_node("dexrl_learn_publisher")
        pub = node.create_publisher(PolicyParams, TOPIC_POLICY, QOS_LATCHED)
        pub.publish(policy_to_msg(policy.to_dict(), node.get_clock().now().to_msg()))
        deadline = time.monotonic() + wait_s
        while pub.get_subscription_count() == 0 and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.05)
        n = pub.get_subscription_count()
        end = time.monotonic() + 1.0  # transient_local: let matched readers fetch it
        while time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.05)
        print(f"published {policy.policy_id} on {pub.topic_name} ({n} subscriber(s))")
        node.destroy_node()
        return 0 if n else 1
    finally:
        rclpy.try_shutdown()
