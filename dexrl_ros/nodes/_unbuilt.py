"""Entry point for an executable whose node is not written yet."""

import sys


def not_implemented(executable):
    print(
        f"dexrl_ros: the '{executable}' node is not implemented yet (see the node-graph issue).",
        file=sys.stderr,
    )
    return 3
