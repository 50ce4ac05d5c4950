"""Message types for bags: a rosbags typestore with the ROS 2 Jazzy types plus dexrl_msgs,
registered from the package's .msg text (so their definitions are stored in every bag we write).

The .msg files are looked up in the installed package (ament index: ``share/dexrl_msgs/msg``)
and, failing that, in the source tree (``msg_defs/msg``).
"""

from __future__ import annotations

import functools
import os
import sys
from pathlib import Path

from rosbags.typesys import Stores, get_typestore, get_types_from_msg

PACKAGE = "dexrl_msgs"

# graph topic (relative name, see dexrl_ros.nodes.common) -> message type
TOPIC_TYPES = {
    "tactile": "dexrl_msgs/msg/BioTacArray",
    "fingertips": "dexrl_msgs/msg/FingertipState",
    "joint_states": "sensor_msgs/msg/JointState",
    "command": "dexrl_msgs/msg/FingertipCommand",
    "task_state": "dexrl_msgs/msg/TaskState",
    "safety/status": "dexrl_msgs/msg/SafetyStatus",
    "policy": "dexrl_msgs/msg/PolicyParams",
    "episodes": "dexrl_msgs/msg/EpisodeSummary",
}

TASK_STATE = "dexrl_msgs/msg/TaskState"
EPISODE_SUMMARY = "dexrl_msgs/msg/EpisodeSummary"


def msg_dirs() -> list[Path]:
    """Candidate directories holding dexrl_msgs/*.msg, best first."""
    dirs = []
    try:
        from ament_index_python.packages import get_package_share_directory

        dirs.append(Path(get_package_share_directory(PACKAGE)) / "msg")
    except Exception:  # ament_index missing or package not installed
        pass
    prefix = Path(sys.prefix) / "share" / PACKAGE / "msg"
    dirs.append(prefix)
    for p in os.environ.get("AMENT_PREFIX_PATH", "").split(os.pathsep):
        if p:
            dirs.append(Path(p) / "share" / PACKAGE / "msg")
    dirs.append(Path(__file__).resolve().parents[2] / "msg_defs" / "msg")
    return [d for d in dict.fromkeys(dirs) if d.is_dir() and any(d.glob("*.msg"))]


def dexrl_msg_texts() -> dict[str, str]:
    """{'dexrl_msgs/msg/Name': .msg text} for every message of the package."""
    dirs = msg_dirs()
    if not dirs:
        raise FileNotFoundError(
            f"cannot find the {PACKAGE} .msg files (looked in share/{PACKAGE}/msg of the ament "
            "prefixes and in msg_defs/msg)"
        )
    return {f"{PACKAGE}/msg/{f.stem}": f.read_text() for f in sorted(dirs[0].glob("*.msg"))}


@functools.lru_cache(maxsize=1)
def typestore():
    """The shared typestore: ROS 2 Jazzy + dexrl_msgs."""
    store = get_typestore(Stores.ROS2_JAZZY)
    types = {}
    for name, text in dexrl_msg_texts().items():
        types.update(get_types_from_msg(text, name))
    store.register(types)
    return store


@functools.lru_cache(maxsize=None)
def msgdef(msgtype: str) -> tuple[str, str]:
    """(ros2msg definition text incl. dependencies, RIHS01 hash) of ``msgtype``."""
    store = typestore()
    text, _ = store.generate_msgdef(msgtype, ros_version=2)
    return text, store.hash_rihs01(msgtype)
