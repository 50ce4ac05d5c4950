"""The safety_monitor node (not implemented yet)."""

import sys

from dexrl_ros.nodes._unbuilt import not_implemented


def main(args=None):
    return not_implemented("safety_monitor")


if __name__ == "__main__":
    sys.exit(main())
