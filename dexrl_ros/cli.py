"""The umbrella command ``dexrl``.

Each command group lives in its own module, which exposes ``register(subparsers)``: it adds its
sub-command(s) to the argparse sub-parser collection and sets ``func`` on them. A group whose
module does not exist yet is simply absent from ``dexrl --help``.
"""

import argparse
import importlib
import sys

# module path -> imported lazily; each must define register(subparsers)
COMMAND_MODULES = (
    "dexrl_ros.experiments.commands",  # dexrl experiment ...
    "dexrl_ros.sim.commands",  # dexrl sim ...
    "dexrl_ros.launcher",  # dexrl launch ...
    "dexrl_ros.offline.commands",  # dexrl learn ..., dexrl bag ...
    "dexrl_ros.demo",  # dexrl demo
    "dexrl_ros.faults.commands",  # dexrl faults run
    "dexrl_ros.evaluate",  # dexrl evaluate
    "dexrl_ros.robustness",  # dexrl robustness
)


def build_parser():
    parser = argparse.ArgumentParser(
        prog="dexrl", description="dexrl_ros: RL of manipulation primitives on a simulated Allegro hand."
    )
    sub = parser.add_subparsers(dest="command", metavar="COMMAND")
    for name in COMMAND_MODULES:
        try:
            module = importlib.import_module(name)
        except ModuleNotFoundError as exc:
            if exc.name is not None and name.startswith(exc.name):
                continue  # that command group is not built yet
            raise
        module.register(sub)
    return parser


def main(argv=None):
    parser = build_parser()
    args = parser.parse_args(argv)
    if not getattr(args, "func", None):
        parser.print_help()
        return 2
    return int(args.func(args) or 0)


if __name__ == "__main__":
    sys.exit(main())
