"""Synthetic graph traffic for bag tests: the messages one episode of the pinch task puts on the
wire (tactile, fingertips, joint_states, command, task_state, plus latched policy and safety
status), serialized to CDR with the real message classes."""

from __future__ import annotations

import math

from builtin_interfaces.msg import Time
from dexrl_msgs.msg import (BioTac, BioTacArray, FingertipCommand, FingertipState, PolicyParams,
                            SafetyStatus, TaskState)
from geometry_msgs.msg import Point
from rclpy.serialization import serialize_message  # noqa: F401 (re-exported)
from sensor_msgs.msg import JointState

FINGERS = ["index", "middle", "ring", "thumb"]
TOPICS = {
    "/tactile": "dexrl_msgs/msg/BioTacArray",
    "/fingertips": "dexrl_msgs/msg/FingertipState",
    "/joint_states": "sensor_msgs/msg/JointState",
    "/command": "dexrl_msgs/msg/FingertipCommand",
    "/task_state": "dexrl_msgs/msg/TaskState",
    "/safety/status": "dexrl_msgs/msg/SafetyStatus",
    "/policy": "dexrl_msgs/msg/PolicyParams",
}
TERMINAL_COST = -50.0


def stamp(t_ns):
    return Time(sec=int(t_ns // 1_000_000_000), nanosec=int(t_ns % 1_000_000_000))


def state_of(episode_id, step):
    """Deterministic normalised state and action for (episode, step)."""
    s = [0.1 * math.sin(0.3 * step + episode_id), math.tanh(0.05 * step - 0.5), 0.01 * episode_id]
    a = [0.05 * math.cos(0.2 * step), -0.03 + 0.001 * step]
    return s, a


def reward_of(s, a):
    return -((s[0] - s[2]) ** 2 + s[1] ** 2) - 0.1 * (a[0] ** 2 + a[1] ** 2)


def task_state(episode_id, step, t_ns, end=None, policy_id="it0", seq=None, state=None, reward=None):
    s, a = state_of(episode_id, step)
    m = TaskState()
    m.header.stamp = stamp(t_ns)
    m.header.frame_id = "palm"
    m.seq = seq if seq is not None else 1000 * episode_id + step
    m.episode_id = episode_id
    m.step = step
    m.state = list(state if state is not None else s)
    m.state_raw = [s[0] * 0.01, 100.0 + 50 * s[1], s[2] * 0.01]
    m.dx_desired = s[2] * 0.01
    m.action = [0.0, 0.0] if end == "terminal" else a
    m.reward = float(reward if reward is not None else (TERMINAL_COST if end == "terminal" else reward_of(s, a)))
    m.terminal = end == "terminal"
    m.truncated = end == "truncated"
    m.reason = {None: 0, "terminal": 1, "truncated": 4}[end]
    m.reason_text = {None: "", "terminal": "over_pressure", "truncated": "timeout"}[end]
    m.policy_id = policy_id
    return m


def tactile(seq, t_ns, pdc=2000):
    m = BioTacArray()
    m.header.stamp = stamp(t_ns)
    m.header.frame_id = "palm"
    m.seq = seq
    m.finger_names = FINGERS
    fingers = []
    for i, name in enumerate(FINGERS):
        f = BioTac()
        f.finger_name = name
        f.pdc = int(pdc + 10 * i)
        f.tdc, f.tac = 2500, 2000
        f.pac = [2048] * 22
        f.electrodes = [3000 + j for j in range(19)]
        f.contact_force = 1.0
        fingers.append(f)
    m.fingers = fingers
    return m


def fingertips(seq, t_ns, dx=0.01, dz=0.0):
    m = FingertipState()
    m.header.stamp = stamp(t_ns)
    m.header.frame_id = "palm"
    m.seq = seq
    m.finger_names = FINGERS
    m.positions = [Point(x=0.1, y=0.01 * i, z=0.05) for i in range(4)]
    m.dx, m.dz, m.object_width = dx, dz, 0.04
    return m


def joint_states(t_ns):
    m = JointState()
    m.header.stamp = stamp(t_ns)
    m.name = [f"joint_{i}.0" for i in range(16)]
    m.position = [0.1 * i for i in range(16)]
    m.velocity = [0.0] * 16
    m.effort = [0.0] * 16
    return m


def command(episode_id, step, seq, t_ns, a):
    m = FingertipCommand()
    m.header.stamp = stamp(t_ns)
    m.seq = seq
    m.episode_id = episode_id
    m.step = step
    m.mode = FingertipCommand.MODE_RELATIVE
    m.delta = list(a)
    return m


def policy(policy_id="it0", iteration=0):
    m = PolicyParams()
    m.policy_id = policy_id
    m.iteration = iteration
    m.action_dim = 2
    m.theta_mu = [0.0] * 6
    m.sigma = [0.01, 0.0, 0.0, 0.01]
    m.action_lower = [-0.1, -0.1]
    m.action_upper = [0.1, 0.1]
    return m


def safety(stopped=False, reason=0, seq=0, judged=0, t_ns=0):
    m = SafetyStatus()
    m.header.stamp = stamp(t_ns)
    m.seq, m.judged_seq, m.stopped, m.reason = seq, judged, stopped, reason
    m.reason_text = "over_pressure" if stopped else ""
    m.signal = "index.pdc" if stopped else ""
    m.value, m.threshold = (3900.0, 3800.0) if stopped else (0.0, 0.0)
    if stopped:
        m.tripped_at = stamp(t_ns)
    return m


def episode_messages(episode_id, steps, end="truncated", t0_ns=1_700_000_000_000_000_000,
                     dt_ns=10_000_000, policy_id="it0", with_latched=False, estop=False):
    """(topic, t_ns, cdr) of one episode: per step tactile, fingertips, joint_states, task_state,
    command (no command after the last step). ``end`` 'terminal', 'truncated' or None (no end).
    ``steps`` = number of TaskStates (s_0..s_{steps-1})."""
    out = []
    if with_latched:
        out.append(("/policy", t0_ns, serialize_message(policy(policy_id))))
        out.append(("/safety/status", t0_ns, serialize_message(safety(t_ns=t0_ns))))
    for k in range(steps):
        t = t0_ns + k * dt_ns
        seq = 1000 * episode_id + k
        last = k == steps - 1
        e = end if last else None
        s, a = state_of(episode_id, k)
        pdc = 2400 if (e == "terminal") else 2080 + k  # counts; baseline 2000, over-pressure above 2280
        out.append(("/tactile", t, serialize_message(tactile(seq, t, pdc))))
        out.append(("/fingertips", t + 1000, serialize_message(fingertips(seq, t, dx=s[0] * 0.01))))
        out.append(("/joint_states", t + 2000, serialize_message(joint_states(t))))
        if e == "terminal" and estop:
            out.append(("/safety/status", t + 2500, serialize_message(safety(True, 1, 1, seq, t))))
        out.append(("/task_state", t + 3000, serialize_message(task_state(episode_id, k, t, e, policy_id, seq))))
        if not (last and end is not None):
            out.append(("/command", t + 4000, serialize_message(command(episode_id, k, seq, t, a))))
    return out


def write_plain_mcap(path, messages, topics=None, chunk_size=4096, extra_schemas=None):
    """A single .mcap holding ``messages`` [(topic, t_ns, cdr)] written with the mcap library
    (small chunks, zstd) the way ``ros2 bag record`` writes one: ros2 profile, ros2msg schemas.
    ``extra_schemas`` {topic: (type name, definition text)} adds channels with those schemas."""
    from mcap.writer import CompressionType, Writer

    from dexrl_ros.bags.types import msgdef

    topics = dict(TOPICS if topics is None else topics)
    with open(path, "wb") as f:
        w = Writer(f, chunk_size=chunk_size, compression=CompressionType.ZSTD)
        w.start(profile="ros2", library="synth")
        ids = {}
        for topic, msgtype in topics.items():
            text = msgdef(msgtype)[0]
            sid = w.register_schema(name=msgtype, encoding="ros2msg", data=text.encode())
            ids[topic] = w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid)
        for topic, (name, text) in (extra_schemas or {}).items():
            sid = w.register_schema(name=name, encoding="ros2msg", data=text.encode())
            ids[topic] = w.register_channel(topic=topic, message_encoding="cdr", schema_id=sid)
        for seq, (topic, t, data) in enumerate(messages):
            w.add_message(ids[topic], log_time=t, data=data, publish_time=t, sequence=seq)
        w.finish()
    return path


def run_messages(episodes, dt_between=1_000_000_000, **kw):
    """Messages of several episodes [(id, steps, end)], one after the other."""
    out = []
    for k, (eid, steps, end) in enumerate(episodes):
        out += episode_messages(eid, steps, end, t0_ns=1_700_000_000_000_000_000 + k * dt_between,
                                with_latched=k == 0, **kw)
    return out
