"""``dexrl bag info PATH``, ``dexrl bag plot PATH --out X.png`` and ``dexrl learn --bags ...``.

Bad data never ends in a traceback: problems are printed as one line each naming the file, and
a path that holds no readable bag exits 1 with ``error: ...``.
"""

from __future__ import annotations

import json
import sys


def register(subparsers):
    bag = subparsers.add_parser("bag", help="inspect recorded episode bags")
    bag_sub = bag.add_subparsers(dest="bag_command", metavar="SUBCOMMAND")
    info = bag_sub.add_parser("info", help="episodes, samples, topics, e-stops, returns of a bag or run folder")
    info.add_argument("path", help="bag folder, run folder, .mcap or .db3")
    info.add_argument("--json", action="store_true", help="machine-readable output")
    info.add_argument("--task-state-topic", default="task_state")
    info.add_argument("--safety-topic", default="safety/status")
    info.set_defaults(func=_guard(cmd_info))
    plot = bag_sub.add_parser("plot", help="PNG of pressure, dx and actions over time for an episode")
    plot.add_argument("path", help="bag folder, run folder, .mcap or .db3")
    plot.add_argument("--episode", type=int, default=None, help="episode id (default: the first)")
    plot.add_argument("--out", required=True, help="output PNG")
    plot.set_defaults(func=_guard(cmd_plot))
    bag.set_defaults(func=lambda args: (bag.print_help(), 2)[1])
    try:
        from dexrl_ros.offline import learn
    except ImportError:
        return
    learn.register(subparsers, _guard)


def _fail(exc):
    print(f"error: {exc}", file=sys.stderr)
    return 1


def _guard(func):
    """No tracebacks for users: an unexpected error becomes one line (and exit 1)."""

    def run(args):
        try:
            return func(args)
        except KeyboardInterrupt:
            return 130
        except Exception as exc:  # a bug or an unforeseen kind of bad data
            print(f"error: {type(exc).__name__}: {exc}", file=sys.stderr)
            return 1

    run.__name__ = func.__name__
    return run


def cmd_info(args):
    from dexrl_ros.bags.info import bag_info, format_info
    from dexrl_ros.bags.reader import BagError

    try:
        info = bag_info(args.path, args.task_state_topic, args.safety_topic)
    except BagError as exc:
        return _fail(exc)
    print(json.dumps(info, indent=1) if args.json else format_info(info))
    return 0


def cmd_plot(args):
    from dexrl_ros.bags.plot import plot_episode
    from dexrl_ros.bags.reader import BagError

    try:
        out, warnings = plot_episode(args.path, args.out, episode=args.episode)
    except BagError as exc:
        return _fail(exc)
    for w in warnings:
        print(f"warning: {w}", file=sys.stderr)
    print(f"wrote {out}")
    return 0
