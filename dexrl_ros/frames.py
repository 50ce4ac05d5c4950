"""The one converter of sensor frames (no ROS): ``BioTacArray`` -> :class:`Tactile` and
``FingertipState`` -> :class:`Tips`, ordered index, middle, ring, thumb, with the fail-closed checks
of docs/graph.md ("Fail-closed rules"). The safety monitor, the policy executor and the raw-topic
rebuild of bags (:mod:`dexrl_ros.bags.rawtopics`) all call these functions, so they agree on
which frames are usable and on the finger order.

It reads messages by attribute only, so it takes rclpy messages and rosbags-decoded messages
alike (and any object with the same fields). A frame that is not right raises
:class:`FrameError` with the reason code (:mod:`dexrl_ros.reasons`), the signal and a text that
names what is wrong.

:class:`FramePairs` pairs the tactile and fingertip parts of one frame (same ``seq``) in bounded
memory: whatever counters arrive, at most ``capacity`` unpaired parts of each kind are kept, the
oldest-arrived dropped first, so no sequence number can grow a buffer or keep a real frame from
being paired.
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass

import numpy as np

from dexrl_ros import reasons

#: the hand's fingers in the order every array of this package uses
FINGERS = ("index", "middle", "ring", "thumb")
ADC_MAX = 4095  # BioTac channels are 12-bit counts
PAC_LEN = 22
ELECTRODES_LEN = 19
UINT64_MAX = 2**64 - 1


class FrameError(ValueError):
    """A sensor frame that fails a fail-closed check."""

    def __init__(self, reason: int, signal: str, text: str, value: float = 0.0, threshold: float = 0.0):
        super().__init__(text)
        self.reason, self.signal, self.text = int(reason), signal, text
        self.value, self.threshold = float(value), float(threshold)


@dataclass
class Tactile:
    seq: int
    stamp_ns: int
    pdc: np.ndarray  # (4,) counts, FINGERS order
    tdc: np.ndarray  # (4,)
    tac: np.ndarray  # (4,)
    pac: np.ndarray  # (4, 22)
    electrodes: np.ndarray  # (4, 19)


@dataclass
class Tips:
    seq: int
    stamp_ns: int
    positions: np.ndarray  # (4, 3) m, FINGERS order
    dx: float
    dz: float


def finger_order(names, what: str) -> list:
    """Index into ``names`` of each of :data:`FINGERS`; FrameError for an unknown, a repeated or
    a missing finger (checked in that order)."""
    names = [str(n) for n in names]
    for i, n in enumerate(names):
        if n not in FINGERS:
            raise FrameError(reasons.UNKNOWN_FINGER, f"{what}.finger_names[{i}]",
                             f"{what}: unknown finger {n!r} (the hand has {', '.join(FINGERS)})")
    seen = set()
    for i, n in enumerate(names):
        if n in seen:
            raise FrameError(reasons.DUPLICATE_FINGER, f"{what}.finger_names[{i}]", f"{what}: finger {n!r} named twice")
        seen.add(n)
    missing = [f for f in FINGERS if f not in seen]
    if missing:
        raise FrameError(reasons.MISSING_FINGER, f"{what}.finger_names", f"{what}: no {', '.join(missing)} finger",
                         len(names), len(FINGERS))
    return [names.index(f) for f in FINGERS]


def _seq(msg, what):
    try:
        seq = int(msg.seq)
    except (TypeError, ValueError, OverflowError) as exc:
        raise FrameError(reasons.OUT_OF_RANGE, f"{what}.seq", f"{what}: seq is not a counter ({exc})") from None
    if not 0 <= seq <= UINT64_MAX:
        raise FrameError(reasons.OUT_OF_RANGE, f"{what}.seq", f"{what}: seq {seq} outside uint64", seq, UINT64_MAX)
    return seq


def _stamp_ns(msg):
    try:
        st = msg.header.stamp
        return int(st.sec) * 1_000_000_000 + int(st.nanosec)
    except (AttributeError, TypeError, ValueError):
        return 0


def _counts(values, name, finger, shape):
    a = np.asarray(values, dtype=float)
    if a.shape != shape:
        raise FrameError(reasons.OUT_OF_RANGE, f"{finger}.{name}",
                         f"{name} of {finger} has {a.size} values, expected {int(np.prod(shape))}",
                         a.size, np.prod(shape))
    if not np.all(np.isfinite(a)):
        raise FrameError(reasons.NON_FINITE, f"{finger}.{name}", f"{name} of {finger} is not finite", math.nan)
    if a.size and (a.max() > ADC_MAX or a.min() < 0):
        v = float(a.max() if a.max() > ADC_MAX else a.min())
        raise FrameError(reasons.OUT_OF_RANGE, f"{finger}.{name}",
                         f"{name} of {finger} is {v:g}, outside the 12-bit range 0..{ADC_MAX}", v, ADC_MAX)
    return a


def tactile(msg) -> Tactile:
    """BioTacArray (any object with its fields) -> :class:`Tactile`, or FrameError."""
    seq = _seq(msg, "tactile")
    fingers = list(msg.fingers)
    names = [str(n) for n in msg.finger_names]
    if not names:  # the per-finger names alone (the array's list is a copy of them)
        names = [str(b.finger_name) for b in fingers]
    if len(names) != len(fingers):
        raise FrameError(reasons.OUT_OF_RANGE, "tactile.finger_names",
                         f"tactile: {len(names)} finger names for {len(fingers)} fingers", len(names), len(fingers))
    for i, b in enumerate(fingers):
        if str(b.finger_name) != names[i]:
            raise FrameError(reasons.UNKNOWN_FINGER, f"tactile.fingers[{i}].finger_name",
                             f"tactile: fingers[{i}] is named {str(b.finger_name)!r} "
                             f"but finger_names[{i}] is {names[i]!r}")
    order = finger_order(names, "tactile")
    ordered = [fingers[j] for j in order]
    fast = _tactile_counts_fast(ordered)
    if fast is not None:
        return Tactile(seq, _stamp_ns(msg), *fast)
    return Tactile(seq, _stamp_ns(msg), *_tactile_counts(ordered))


def _tactile_counts_fast(ordered):
    """The count arrays of fingers in FINGERS order when every field is well-formed, else None
    (then :func:`_tactile_counts` names the first bad field). One check over all fingers instead
    of 20 small ones: the converter runs on every frame in the monitor and the executor."""
    try:
        scalars = np.array([[b.pdc, b.tdc, b.tac] for b in ordered], dtype=float)
        pac = [np.asarray(b.pac, dtype=float) for b in ordered]
        el = [np.asarray(b.electrodes, dtype=float) for b in ordered]
    except (TypeError, ValueError, AttributeError):
        return None
    if scalars.shape != (len(ordered), 3) or any(a.shape != (PAC_LEN,) for a in pac) \
            or any(a.shape != (ELECTRODES_LEN,) for a in el):
        return None
    pac, el = np.stack(pac), np.stack(el)
    for a in (scalars, pac, el):
        if not (np.all(np.isfinite(a)) and a.min() >= 0 and a.max() <= ADC_MAX):
            return None
    return scalars[:, 0].copy(), scalars[:, 1].copy(), scalars[:, 2].copy(), pac, el


def _tactile_counts(ordered):
    """Field by field, finger by finger: the first bad one is a FrameError that names it."""
    rows = {k: [] for k in ("pdc", "tdc", "tac", "pac", "electrodes")}
    for f, b in zip(FINGERS, ordered):
        for k in ("pdc", "tdc", "tac"):
            rows[k].append(_counts(getattr(b, k), k, f, ()))
        rows["pac"].append(_counts(b.pac, "pac", f, (PAC_LEN,)))
        rows["electrodes"].append(_counts(b.electrodes, "electrodes", f, (ELECTRODES_LEN,)))
    return (np.array(rows["pdc"]), np.array(rows["tdc"]), np.array(rows["tac"]), np.stack(rows["pac"]),
            np.stack(rows["electrodes"]))


def tips(msg) -> Tips:
    """FingertipState (any object with its fields) -> :class:`Tips`, or FrameError."""
    seq = _seq(msg, "fingertips")
    names = [str(n) for n in msg.finger_names]
    positions = list(msg.positions)
    order = finger_order(names, "fingertips")
    if len(positions) != len(names):
        raise FrameError(reasons.OUT_OF_RANGE, "fingertips.positions",
                         f"fingertips: {len(positions)} positions for {len(names)} finger names",
                         len(positions), len(names))
    try:
        xyz = np.array([[float(p.x), float(p.y), float(p.z)] for p in positions])[order]
    except (TypeError, ValueError, AttributeError) as exc:
        raise FrameError(reasons.OUT_OF_RANGE, "fingertips.positions",
                         f"fingertips: positions unreadable ({exc})") from None
    bad = np.argwhere(~np.isfinite(xyz))
    if bad.size:
        f = FINGERS[int(bad[0][0])]
        raise FrameError(reasons.NON_FINITE, f"{f}.position", f"fingertip position of {f} is not finite", math.nan)
    rel = []
    for k in ("dx", "dz"):
        try:
            v = float(getattr(msg, k))
        except (TypeError, ValueError, AttributeError):
            v = math.nan
        if not math.isfinite(v):
            raise FrameError(reasons.NON_FINITE, f"fingertips.{k}", f"fingertips {k} is not finite", math.nan)
        rel.append(v)
    return Tips(seq, _stamp_ns(msg), xyz, rel[0], rel[1])


class FramePairs:
    """Tactile and fingertip parts of one frame, paired by ``seq`` in bounded memory.

    :meth:`add` returns ``(tactile, tips)`` once both parts of a seq are in (and forgets them),
    else None. Each kind keeps at most ``capacity`` unpaired parts; beyond that the part that
    arrived first is dropped, whatever its seq: a flood of parts with odd counters evicts only
    itself and parts older than it, never a newer real one."""

    def __init__(self, capacity: int = 64):
        if capacity < 1:
            raise ValueError("capacity must be at least 1")
        self.capacity = int(capacity)
        self._parts = {"tactile": collections.OrderedDict(), "tips": collections.OrderedDict()}
        self.dropped = 0

    def add(self, kind: str, seq: int, part):
        mine = self._parts[kind]
        other = self._parts["tips" if kind == "tactile" else "tactile"]
        if seq in other:
            o = other.pop(seq)
            mine.pop(seq, None)
            return (part, o) if kind == "tactile" else (o, part)
        mine.pop(seq, None)  # a re-sent part replaces the older copy and counts as new
        mine[seq] = part
        while len(mine) > self.capacity:
            mine.popitem(last=False)
            self.dropped += 1
        return None

    def __len__(self):
        return sum(len(d) for d in self._parts.values())

    def clear(self):
        for d in self._parts.values():
            d.clear()
