"""Lay out an installed dexrl_ros in an ament prefix the way ``ros2 run`` and ``ros2 launch`` look for it.

Depending on the setuptools version, ``pip install -e .`` puts the console scripts into
``<prefix>/lib/dexrl_ros`` (setup.cfg's ``[develop] script_dir``, as colcon does) or into
``<prefix>/bin``; users want them in both places (``ros2 run`` and the venv's PATH).

Under an AMENT_PREFIX_PATH entry, ``ros2 run dexrl_ros <exe>`` needs
share/ament_index/resource_index/packages/dexrl_ros, share/dexrl_ros/package.xml and an executable
lib/dexrl_ros/<exe>; ``ros2 launch dexrl_ros <file>`` finds the file by ``os.walk`` of
share/dexrl_ros, which does not follow a symlinked directory. So this script creates real
directories share/dexrl_ros/{config,launch} holding one symlink per file into the source tree
(as ``colcon build --symlink-install`` does: an edit of a source file is live, a new file needs a
re-run, which ``make setup`` does when the file list changes), removes links whose source is
gone, links lib/dexrl_ros and bin for the console scripts and checks that every executable
exists. The executables are dexrl_ros/resources.py's EXECUTABLES, the package's one list.

Usage: python tools/ament_layout.py PREFIX
"""

import os
import runpy
import sys
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
_RES = runpy.run_path(str(ROOT / "dexrl_ros" / "resources.py"))
PACKAGE = _RES["PACKAGE"]
EXECUTABLES = tuple(_RES["EXECUTABLES"])
#: share/dexrl_ros/<folder> <- the files of the source folder matching the pattern (setup.py's data_files)
DATA_DIRS = {"config": "*.yaml", "launch": "*.launch.py"}


def _link(target: Path, link: Path):
    link.parent.mkdir(parents=True, exist_ok=True)
    if link.is_symlink() or link.exists():
        if link.is_symlink() and os.readlink(link) == str(target):
            return
        if link.is_dir() and not link.is_symlink():
            raise SystemExit(f"ament_layout: {link} is a directory, expected a link; remove it")
        link.unlink()
    link.symlink_to(target)


def _link_files(src_dir: Path, pattern: str, dst_dir: Path):
    """dst_dir becomes a real directory with one link per file of src_dir matching pattern."""
    if dst_dir.is_symlink():  # an older layout linked the whole directory: ros2 launch cannot see into it
        dst_dir.unlink()
    dst_dir.mkdir(parents=True, exist_ok=True)
    wanted = {f.name: f for f in sorted(src_dir.glob(pattern)) if f.is_file()}
    for name, f in wanted.items():
        _link(f, dst_dir / name)
    for old in dst_dir.iterdir():
        if old.is_symlink() and old.name not in wanted:
            old.unlink()  # its source file is gone (or no longer shipped)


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
    for folder, pattern in DATA_DIRS.items():
        _link_files(ROOT / folder, pattern, share / folder)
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
