"""Message types for bags: a rosbags typestore with the ROS 2 Jazzy types plus dexrl_msgs,
registered from the package's .msg text (so their definitions are stored in every bag we write).

The .msg files are found by :func:`dexrl_ros.resources.msg_dir`, the package's one lookup: the
installed package (ament index: ``share/dexrl_msgs/msg``), the source tree (``msg_defs/msg``),
or the venv prefix.
"""

from __future__ import annotations

import functools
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


def msg_dir() -> Path:
    """The directory holding dexrl_msgs/*.msg (FileNotFoundError naming where it looked)."""
    from dexrl_ros.resources import msg_dir as lookup

    d = lookup(PACKAGE)
    if not any(d.glob("*.msg")):
        raise FileNotFoundError(f"no {PACKAGE} .msg files in {d}")
    return d


def dexrl_msg_texts() -> dict[str, str]:
    """{'dexrl_msgs/msg/Name': .msg text} for every message of the package."""
    return {f"{PACKAGE}/msg/{f.stem}": f.read_text() for f in sorted(msg_dir().glob("*.msg"))}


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
