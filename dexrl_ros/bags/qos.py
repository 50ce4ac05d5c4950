"""QoS profiles in bags, the way rosbag2 Jazzy keeps them.

rosbag2 (metadata version 9, Jazzy) records, per topic, ``offered_qos_profiles``: a YAML list with
one mapping per publisher offer::

    offered_qos_profiles:
      - history: keep_last          # keep_last | keep_all | system_default | unknown
        depth: 1
        reliability: reliable       # reliable | best_effort | system_default | best_available | unknown
        durability: transient_local # transient_local | volatile | system_default | best_available | unknown
        deadline: {sec: 0, nsec: 0}           # rmw_time_t; 0/0 = unspecified (the default)
        lifespan: {sec: 0, nsec: 0}
        liveliness: automatic       # automatic | manual_by_topic | system_default | best_available | unknown
        liveliness_lease_duration: {sec: 0, nsec: 0}
        avoid_ros_namespace_conventions: false

and ``ros2 bag play`` offers the recorded reliability and durability again (so ``policy`` and
``safety/status`` are replayed transient_local). rosbags' :class:`~rosbags.interfaces.Qos` writes
exactly these fields (``dump_qos_v9``); this module converts an rclpy ``QoSProfile`` (duck-typed)
or a metadata.yaml mapping into it, and never imports rclpy: the way back, the QoSProfile that
bag_replay publishes a recorded topic with, is ``replay_profile`` in the node,
:mod:`dexrl_ros.nodes.bag_replay`.
"""

from __future__ import annotations

from rosbags.interfaces import Qos, QosDurability, QosHistory, QosLiveliness, QosReliability, QosTime

_POLICIES = {
    "history": QosHistory,
    "reliability": QosReliability,
    "durability": QosDurability,
    "liveliness": QosLiveliness,
}


def _time(d) -> QosTime:
    """rmw_time_t {sec, nsec} of an rclpy Duration (or anything with .nanoseconds, or ns)."""
    ns = int(getattr(d, "nanoseconds", d or 0))
    if ns < 0:
        raise ValueError(f"QoS duration must not be negative, got {ns} ns")
    return QosTime(ns // 1_000_000_000, ns % 1_000_000_000)


def _policy(kind, value):
    enum = _POLICIES[kind]
    name = getattr(value, "name", value)  # an rclpy policy enum member, or its name
    if isinstance(name, str):
        try:
            return enum[name.upper()]
        except KeyError:
            raise ValueError(f"QoS {kind}: unknown value {name!r}") from None
    return enum(int(value))


def to_bag(profile) -> Qos:
    """The rosbag2 record of a QoS profile: an rclpy ``QoSProfile`` (duck-typed), a rosbags
    ``Qos`` (returned as is) or a mapping in metadata.yaml's form."""
    if isinstance(profile, Qos):
        return profile
    get = profile.get if isinstance(profile, dict) else (lambda k, default=None: getattr(profile, k, default))
    history = _policy("history", get("history", "keep_last"))
    return Qos(
        history=history,
        depth=int(get("depth", 0) or 0),
        reliability=_policy("reliability", get("reliability", "reliable")),
        durability=_policy("durability", get("durability", "volatile")),
        deadline=_time_of(get("deadline", 0)),
        lifespan=_time_of(get("lifespan", 0)),
        liveliness=_policy("liveliness", get("liveliness", "system_default")),
        liveliness_lease_duration=_time_of(get("liveliness_lease_duration", 0)),
        avoid_ros_namespace_conventions=bool(get("avoid_ros_namespace_conventions", False)),
    )


def _time_of(value) -> QosTime:
    if isinstance(value, QosTime):
        return value
    if isinstance(value, dict):
        return QosTime(int(value.get("sec", 0)), int(value.get("nsec", 0)))
    return _time(value)


def offered(profiles) -> list:
    """A topic's offered_qos_profiles from one profile or a list of them."""
    if profiles is None:
        return []
    if isinstance(profiles, (list, tuple)):
        return [to_bag(p) for p in profiles]
    return [to_bag(profiles)]
