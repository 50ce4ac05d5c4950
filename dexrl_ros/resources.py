"""What the dexrl_ros package installs, and the one place where its installed files are found.

Every lookup of a shipped file (config/*.yaml, the launch file, the dexrl_msgs .msg files) goes
through :func:`share_dir`, so a source checkout, the venv layout (tools/ament_layout.py), a plain
``colcon build`` and a ``colcon build --symlink-install`` all give the same answer for the code
that runs there:

1. the ament index: ``<prefix>/share/<package>`` of the first ``AMENT_PREFIX_PATH`` entry that
   registers the package (``ament_index_python.get_package_share_directory``) -- what a ROS user
   gets after sourcing ``install/setup.sh``, plain or symlinked;
2. the source tree this module was imported from, when it is one (an editable install without
   ``AMENT_PREFIX_PATH``): the repository root for dexrl_ros, ``msg_defs/`` for dexrl_msgs. It is
   recognised by its package.xml, never guessed from ``__file__`` alone (a plain install puts this
   module under site-packages, where ``../config`` is not ours);
3. ``sys.prefix/share/<package>``: the venv is itself an ament prefix (its layout, or dexrl_msgs
   built into it), also without ``AMENT_PREFIX_PATH``.

A file that is not found raises :class:`FileNotFoundError` naming every place looked in.

This module imports only the standard library at import time: setup.py and tools/ament_layout.py
read :data:`EXECUTABLES` from it (with ``runpy``) before the package is installed.
"""

from __future__ import annotations

import os
import sys
from pathlib import Path

PACKAGE = "dexrl_ros"
MSG_PACKAGE = "dexrl_msgs"

#: the node executables of the package: executable name -> module whose ``main()`` it runs.
#: The ONE list: setup.py's console scripts, tools/ament_layout.py, the launcher's accepted
#: executables and the tests read it from here. Which of them form the graph, with which
#: parameter files, is config/graph.yaml (read by ``dexrl launch`` and launch/stabilize.launch.py).
NODE_EXECUTABLES = {
    "hand_driver": "dexrl_ros.nodes.hand_driver",
    "safety_monitor": "dexrl_ros.nodes.safety_monitor",
    "policy_executor": "dexrl_ros.nodes.policy_executor",
    "sample_collector": "dexrl_ros.nodes.sample_collector",
    "learner": "dexrl_ros.nodes.learner",
    "bag_replay": "dexrl_ros.nodes.bag_replay",
}
#: every console script (the nodes and the umbrella ``dexrl`` command)
EXECUTABLES = {**NODE_EXECUTABLES, "dexrl": "dexrl_ros.cli"}

_HERE = Path(__file__).resolve().parent  # .../dexrl_ros (the Python package)


def _source_dirs() -> dict:
    """{package: its folder in the source tree} when this module runs from a dexrl_ros checkout
    (root package.xml naming dexrl_ros), else {}."""
    root = _HERE.parent
    try:
        manifest = (root / "package.xml").read_text()
    except OSError:
        return {}
    if f"<name>{PACKAGE}</name>" not in manifest:
        return {}
    return {PACKAGE: root, MSG_PACKAGE: root / "msg_defs"}


def _ament_index(package):
    """Share dir of ``package`` by the ament index (AMENT_PREFIX_PATH), or None."""
    if not os.environ.get("AMENT_PREFIX_PATH"):
        return None
    try:
        from ament_index_python.packages import PackageNotFoundError, get_package_share_directory
    except ImportError:  # not a ROS environment
        return None
    try:
        return Path(get_package_share_directory(package))
    except (PackageNotFoundError, ValueError, LookupError):
        return None


def candidates(package: str = PACKAGE) -> list:
    """The share dirs of ``package`` in lookup order (see the module doc), existing or not."""
    out = []
    found = _ament_index(package)
    if found is not None:
        out.append(found)
    src = _source_dirs().get(package)
    if src is not None:
        out.append(src)
    out.append(Path(sys.prefix) / "share" / package)
    return list(dict.fromkeys(out))


def share_dir(package: str = PACKAGE, must_have: str | None = None) -> Path:
    """The package's share directory (the first candidate that exists and, if given, holds the
    relative path ``must_have``). Raises FileNotFoundError naming the places looked in."""
    looked = candidates(package)
    for d in looked:
        if d.is_dir() and (must_have is None or (d / must_have).exists()):
            return d
    what = f"{must_have} of {package}" if must_have else f"the share directory of {package}"
    where = ", ".join(str(d) for d in looked)
    hint = "" if os.environ.get("AMENT_PREFIX_PATH") else " (AMENT_PREFIX_PATH is not set: source install/setup.sh)"
    raise FileNotFoundError(f"cannot find {what}: looked in {where}{hint}")


def config_file(name: str) -> Path:
    """A shipped config file, e.g. ``config_file("learning.yaml")`` -> <share>/config/learning.yaml."""
    rel = f"config/{name}"
    return share_dir(PACKAGE, must_have=rel) / rel


def launch_file(name: str) -> Path:
    rel = f"launch/{name}"
    return share_dir(PACKAGE, must_have=rel) / rel


def msg_dir(package: str = MSG_PACKAGE) -> Path:
    """Folder of the interface package's .msg files (installed share/<pkg>/msg, or msg_defs/msg)."""
    return share_dir(package, must_have="msg") / "msg"


def executable(name: str) -> Path:
    """The installed console script ``name``, found as ``ros2 run`` finds it: <prefix>/lib/dexrl_ros/
    of the ament index's dexrl_ros prefix first, then next to the running Python (the venv's
    bin), then sys.prefix/lib/dexrl_ros, then PATH. FileNotFoundError names the places looked in."""
    import shutil

    looked = []
    share = _ament_index(PACKAGE)
    if share is not None:
        looked.append(share.parent.parent / "lib" / PACKAGE / name)
    looked += [Path(sys.executable).parent / name, Path(sys.prefix) / "lib" / PACKAGE / name]
    for c in looked:
        if c.is_file() and os.access(c, os.X_OK):
            return c
    found = shutil.which(name)
    if found:
        return Path(found)
    raise FileNotFoundError(f"executable {name!r} not found (looked in {', '.join(map(str, looked))} and PATH)")


def find_file(path, search=()) -> Path:
    """A file named by a user (a parameter file in a graph file, say): an absolute path as is;
    a relative one in each folder of ``search`` in turn, then in the package's share directory
    (so ``config/hand_driver.yaml`` always finds the shipped one). FileNotFoundError names every
    place looked in."""
    p = Path(path)
    if p.is_absolute():
        if p.is_file():
            return p
        raise FileNotFoundError(f"'{path}' not found")
    looked = [Path(d) / p for d in search]
    for c in looked:
        if c.is_file():
            return c.resolve()
    try:
        shipped = share_dir(PACKAGE, must_have=str(p)) / p
        if shipped.is_file():
            return shipped
    except FileNotFoundError:
        pass
    looked += [d / p for d in candidates(PACKAGE)]
    raise FileNotFoundError(f"'{path}' not found (looked in {', '.join(map(str, dict.fromkeys(looked)))})")
