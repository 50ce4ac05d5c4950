"""The ROS side of :mod:`dexrl_ros.fleet`: the QoS of the episode-samples topic and the
EpisodeSamples message built from / read into a :class:`dexrl_ros.fleet.FleetEpisode`.

QoS of ``episode_samples`` (``/fleet/episode_samples`` in a fleet): reliable, TRANSIENT_LOCAL,
KEEP_LAST. The collector's writer keeps its newest ``samples_history`` episodes (about 9.1 kB each
at 100 steps: 1000 episodes ~ 9 MB per hand), so a learner that starts late, restarts after a
crash, or comes back after a partition first receives what it missed -- as far back as that
history reaches; older episodes are in the hand's bags. The learner's reader must be as deep as
the histories of all hands together (it receives them at once when it matches them; beyond its
depth episodes are dropped silently): a fleet launch sets it so (dexrl_ros.fleetlaunch.
learner_history), and warns when a value set by hand is smaller. KEEP_LAST never blocks a
collector on a dead learner (KEEP_ALL would, until DDS declares the reader gone).
"""

from __future__ import annotations

from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

from dexrl_ros import fleet


def samples_qos(depth: int) -> QoSProfile:
    return QoSProfile(depth=int(depth), reliability=ReliabilityPolicy.RELIABLE,
                      durability=DurabilityPolicy.TRANSIENT_LOCAL, history=HistoryPolicy.KEEP_LAST)


def to_msg(ep: fleet.FleetEpisode, stamp=None):
    from dexrl_msgs.msg import EpisodeSamples

    m = EpisodeSamples()
    if stamp is not None:
        m.header.stamp = stamp
    # fleet.encode is the one field table of EpisodeSamples (fleet.decode reads the same names):
    # setattr over it is the converter, not a switch on names. A rosidl message has __slots__, so
    # a name the .msg lacks raises AttributeError here (EpisodeSamples(**fields) only asserts it)
    for k, v in fleet.encode(ep).items():
        setattr(m, k, v)
    return m


def from_bytes(data: bytes, max_bytes: int, **limits) -> fleet.FleetEpisode:
    """Check the serialised size first, then deserialise and decode (raises
    fleet.EpisodeSamplesError naming what is wrong)."""
    from rclpy.serialization import deserialize_message

    from dexrl_msgs.msg import EpisodeSamples

    if len(data) > max_bytes:
        raise fleet.EpisodeSamplesError(f"message of {len(data)} bytes, more than max_episode_bytes {max_bytes}")
    try:
        msg = deserialize_message(bytes(data), EpisodeSamples)
    except Exception as exc:
        raise fleet.EpisodeSamplesError(f"not a decodable EpisodeSamples message ({exc})") from None
    return fleet.decode(msg, **limits)
