"""The hand_driver node (not implemented yet)."""

import sys

from dexrl_ros.nodes._unbuilt import not_implemented


def main(args=None):
    return not_implemented("hand_driver")


if __name__ == "__main__":
    sys.exit(main())
