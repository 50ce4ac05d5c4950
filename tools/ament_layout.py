"""Lay out an installed dexrl_ros in an ament prefix the way ``ros2 run`` looks for it.

Depending on the setuptools version, ``pip install -e .`` puts the console scripts into
``<prefix>/lib/dexrl_ros`` (setup.cfg's ``[develop] script_dir``, as colcon does) or into
``<prefix>/bin``; users want them in both places (``ros2 run`` and the venv's PATH). ``ros2 run dexrl_ros <exe>`` needs, under an
AMENT_PREFIX_PATH entry: share/ament_index/resource_index/packages/dexrl_ros,
share/dexrl_ros/package.xml and an executable lib/dexrl_ros/<exe>. This script creates exactly
those (symlinks into the source tree, and between lib/dexrl_ros and bin for the console scripts,
so an editable install stays live) and checks that every executable exists.

Usage: python tools/ament_layout.py PREFIX
"""

import os
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
PACKAGE = "dexrl_ros"
EXECUTABLES = (
    "hand_driver",
    "safety_monitor",
    "policy_executor",
    "sample_collector",
    "learner",
    "bag_replay",
    "dexrl",
)


def _link(target: Path, link: Path):
    link.parent.mkdir(parents=True, exist_ok=True)
    if link.is_symlink() or link.exists():
        if link.is_symlink() and os.readlink(link) == str(target):
            return
        if link.is_dir() and not link.is_symlink():
            raise SystemExit(f"ament_layout: {link} is a directory, expected a link; remove it")
        link.unlink()
    link.symlink_to(target)


def main(argv):
    if len(argv) != 2:
        raise SystemExit(__doc__)
    prefix = Path(argv[1]).resolve()
    marker = prefix / "share/ament_index/resource_index/packages" / PACKAGE
    marker.parent.mkdir(parents=True, exist_ok=True)
    marker.write_text("")
    share = prefix / "share" / PACKAGE
    share.mkdir(parents=True, exist_ok=True)
    _link(ROOT / "package.xml", share / "package.xml")
    _link(ROOT / "config", share / "config")
    _link(ROOT / "launch", share / "launch")
    for exe in EXECUTABLES:
        in_lib, in_bin = prefix / "lib" / PACKAGE / exe, prefix / "bin" / exe
        if in_lib.exists() and not in_lib.is_symlink():
            _link(in_lib, in_bin)
        elif in_bin.exists() and not in_bin.is_symlink():
            _link(in_bin, in_lib)
        elif not (in_lib.exists() and in_bin.exists()):
            raise SystemExit(f"ament_layout: no '{exe}' executable in {prefix}: is dexrl_ros installed there?")
    print(f"ament_layout: dexrl_ros laid out in {prefix}")


if __name__ == "__main__":
    main(sys.argv)
