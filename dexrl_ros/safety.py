"""The safety monitor's judgement, as plain Python (no ROS): the node in
``dexrl_ros.nodes.safety_monitor`` feeds it frames and publishes its verdicts.

A :class:`SafetyJudge` looks at every sensor frame (BioTac channels of each finger, fingertip
positions, joint positions) and every command, and trips a **latched** stop on the first of:

- over-pressure: a finger's pdc above ``pdc_emergency`` (raw counts),
- workspace: a fingertip outside the box ``workspace_lower`` .. ``workspace_upper`` (palm frame, m),
- non-finite: NaN or inf in a position or joint value, or in a command,
- out-of-range: a BioTac channel above the 12-bit range, a wrong array length, a joint outside
  its range widened by ``joint_margin``,
- unknown / missing / repeated finger: a frame that does not name each of the hand's fingers
  exactly once (:func:`dexrl_ros.frames.finger_order`),
- stale: no sensor frame for ``stale_timeout`` seconds (checked by :meth:`check_stale`),
- command bounds: a command component outside the action bounds,
- foreign publisher: the node reports a publisher on a safety topic that is not the expected
  node (:meth:`set_publishers`; :mod:`dexrl_ros.integrity` decides),
- input flood / input overrun: an input topic arrives faster than ``max_input_rate``, or the
  node does not keep up with it (its queue stays full, or DDS reports messages lost)
  (:class:`InputWatch`, :meth:`set_input`).

The stop stays latched until :meth:`reset` is called *and* the newest frame passes every check
(and is fresh) *and* no foreign publisher is present. Every verdict says which signal tripped,
its value and the threshold. The limits, and :meth:`SafetyLimits.loosened`, which says whether a
live parameter change would weaken them below their floors (docs/graph.md, "Fail-closed rules"),
are :mod:`dexrl_ros.safety_limits` (importable from here too).
"""

from __future__ import annotations

import collections
import math
from dataclasses import dataclass, field

import numpy as np

from dexrl_ros import frames, reasons
from dexrl_ros.reasons import (BAD_COUNTER, COMMAND_BOUNDS, FOREIGN_PUBLISHER, INPUT_FLOOD, INPUT_OVERRUN,  # noqa: F401
                               MANUAL, NON_FINITE, NONE, OUT_OF_RANGE, OVER_PRESSURE, STALE, STARTUP, WORKSPACE)
from dexrl_ros.safety_limits import MAX_INPUT_RATE_CEILING, SafetyLimits  # noqa: F401 (part of this module's API)

REASON_NAMES = reasons.SAFETY_TEXT
FINGERS = frames.FINGERS
ADC_MAX = frames.ADC_MAX
PAC_LEN = frames.PAC_LEN
ELECTRODES_LEN = frames.ELECTRODES_LEN


@dataclass
class Verdict:
    """Outcome of one check: reason NONE means the checked data is fine."""

    reason: int = NONE
    signal: str = ""
    value: float = 0.0
    threshold: float = 0.0
    text: str = ""

    @property
    def ok(self) -> bool:
        return self.reason == NONE


OK = Verdict()


@dataclass
class Frame:
    """One sensor frame, or part of one, as arrays. ``pdc`` etc. are per finger (F,), ``pac``
    (F, 22), ``electrodes`` (F, 19), ``tips`` (F, 3) in metres, ``joints`` (16,) in rad; the
    finger arrays in the order of ``finger_names`` / ``tip_names``. The parts arrive on
    different topics: any of tactile (``pdc`` ...), ``tips``, ``joints`` may be None and is then
    not checked. :meth:`from_tactile` / :meth:`from_tips` take the converter's output."""

    seq: int
    finger_names: list | None = None
    pdc: np.ndarray | None = None
    tdc: np.ndarray | None = None
    tac: np.ndarray | None = None
    pac: np.ndarray | None = None
    electrodes: np.ndarray | None = None
    tips: np.ndarray | None = None
    tip_names: list | None = None
    joints: np.ndarray | None = None

    @classmethod
    def from_tactile(cls, t: frames.Tactile) -> "Frame":
        return cls(seq=t.seq, finger_names=list(FINGERS), pdc=t.pdc, tdc=t.tdc, tac=t.tac, pac=t.pac,
                   electrodes=t.electrodes)

    @classmethod
    def from_tips(cls, t: frames.Tips) -> "Frame":
        return cls(seq=t.seq, tips=t.positions, tip_names=list(FINGERS))


class InputWatch:
    """What arrives on one input topic, as a node takes it (pure; bounded memory: one counter per
    ``window / buckets`` seconds).

    Two rules, each a stop with its own reason, each holding for ``hold`` seconds after it was
    last seen (a reset is refused meanwhile):

    - INPUT_FLOOD: more than ``max_rate * window`` arrivals within the last ``window`` seconds: no
      hand publishes a topic that fast (the driver sends one message per topic and control period,
      at most 1 kHz, plus a re-send every ``idle_republish``), so the input is implausible;
    - INPUT_OVERRUN: the node does not keep up, so it cannot vouch that it judged every frame:
      it took ``depth`` messages in a row (its subscription's queue depth) without once finding
      the queue empty (:meth:`taken` / :meth:`drained`) -- the queue is full and KEEP_LAST is
      dropping the oldest messages, whoever sent them -- or DDS reported messages lost
      (:meth:`lost`, the ``message_lost`` event; FastDDS reports only some kinds of loss, so the
      run of takes is the rule that always sees an overrun). Arrivals = taken + reported lost.
    """

    def __init__(self, topic: str, max_rate: float, depth: int = 50, window: float = 0.25, hold: float = 1.0,
                 buckets: int = 10):
        if not (max_rate > 0 and depth >= 1 and window > 0 and hold >= 0 and buckets >= 1):
            raise ValueError("max_rate, depth and window must be positive, hold non-negative, buckets at least 1")
        self.topic, self.max_rate, self.window, self.hold = topic, float(max_rate), float(window), float(hold)
        self.depth = int(depth)
        self._nb = int(buckets)
        self._width = self.window / self._nb
        self._counts = collections.deque()  # [bucket index, arrivals], at most `buckets` of them
        self._sum = 0  # arrivals in self._counts
        self.run = 0  # messages taken since the queue was last seen empty
        self.taken_total = 0
        self.lost_total = 0
        self.overruns = 0
        self.peak_rate = 0.0  # the highest rate of the current flood (for the text)
        self._flood_at = -math.inf
        self._overrun_at = -math.inf
        self._overrun_text = ""

    def _expire(self, bucket: int):
        first = bucket - self._nb + 1
        while self._counts and self._counts[0][0] < first:
            self._sum -= self._counts.popleft()[1]

    def _add(self, now: float, n: int):
        b = int(now // self._width)
        self._expire(b)
        if self._counts and self._counts[-1][0] == b:
            self._counts[-1][1] += n
        else:
            self._counts.append([b, n])
        self._sum += n

    def rate(self, now: float) -> float:
        """Arrivals per second over the last ``window`` (its oldest bucket may be partly older)."""
        self._expire(int(now // self._width))
        return self._sum / self.window

    def taken(self, now: float, n: int = 1) -> bool:
        """``n`` messages taken at ``now``; True when this starts a flood or an overrun (once each)."""
        self.taken_total += n
        self.run += n
        self._add(now, n)
        new = self._check_rate(now)
        if self.run >= self.depth:
            new = self._overrun(now, f"{self.run} {self.topic} messages taken in a row without the input queue "
                                     f"(depth {self.depth}) running dry: the oldest are being dropped before they "
                                     f"are judged (a flood at {self.rate(now):.0f} msg/s, or a node starved of CPU)"
                                ) or new
            self.run = 0
        return new

    def drained(self):
        """The node found the queue empty."""
        self.run = 0

    def lost(self, now: float, n: int) -> bool:
        """DDS reports ``n`` messages lost (``n`` <= 0 is ignored); True when this starts an overrun."""
        if n <= 0:
            return False
        self.lost_total += n
        self._add(now, n)
        self._check_rate(now)
        return self._overrun(now, f"DDS reports {n} {self.topic} message(s) lost before they were judged "
                                  f"({self.lost_total} in all; {self.rate(now):.0f} msg/s arriving)")

    def _overrun(self, now: float, text: str) -> bool:
        new = now - self._overrun_at > self.hold
        self._overrun_at = now
        self.overruns += 1
        if new:
            self._overrun_text = text
        return new

    def _check_rate(self, now: float) -> bool:
        if self._sum <= self.max_rate * self.window:
            return False
        r = self._sum / self.window
        new = now - self._flood_at > self.hold
        self.peak_rate = r if new else max(self.peak_rate, r)
        self._flood_at = now
        return new

    def verdict(self, now: float) -> "Verdict":
        if now - self._flood_at <= self.hold:
            return Verdict(INPUT_FLOOD, f"{self.topic}.rate", self.peak_rate, self.max_rate,
                           f"input flood on {self.topic}: {self.peak_rate:.0f} msg/s, above max_input_rate "
                           f"{self.max_rate:.0f} msg/s (no hand publishes that fast)")
        if now - self._overrun_at <= self.hold:
            return Verdict(INPUT_OVERRUN, f"{self.topic}.queue", float(self.overruns), 0.0,
                           f"input overrun on {self.topic}: {self._overrun_text}")
        return OK


@dataclass
class SafetyJudge:
    limits: SafetyLimits
    stopped: bool = False
    trip: Verdict = field(default_factory=Verdict)
    tripped_at: float = 0.0
    judged_seq: int = -1
    last_frame_time: float | None = None
    #: the newest verdict per part ("tactile", "tips", "joints", "publishers:<topic>"); a reset
    #: needs all of them ok
    part_verdicts: dict = field(default_factory=dict)
    trips: int = 0
    #: verdicts of recently checked frame contents, by the caller's key (see :meth:`on_frame`):
    #: key -> (the limits they were checked against, verdict); bounded
    _memo: collections.OrderedDict = field(default_factory=collections.OrderedDict, repr=False)
    MEMO_CAPACITY = 16

    # -- checks (pure) -------------------------------------------------------------------------
    def check_frame(self, f: Frame) -> Verdict:
        v = self._check_tactile(f) if f.pdc is not None else OK
        if v.ok and f.tips is not None:
            v = self._check_tips(f)
        if v.ok and f.joints is not None:
            v = self._check_joints(f)
        return v

    @staticmethod
    def _names(names, what):
        try:
            frames.finger_order(names if names is not None else [], what)
        except frames.FrameError as e:
            return Verdict(e.reason, e.signal, e.value, e.threshold, e.text)
        return OK

    def _check_tactile(self, f: Frame) -> Verdict:
        L = self.limits
        v = self._names(f.finger_names, "tactile")
        if not v.ok:
            return v
        n = len(f.finger_names)
        for name, arr, shape in (("pdc", f.pdc, (n,)), ("tdc", f.tdc, (n,)), ("tac", f.tac, (n,)),
                                 ("pac", f.pac, (n, PAC_LEN)), ("electrodes", f.electrodes, (n, ELECTRODES_LEN))):
            a = np.asarray(arr)
            if a.shape != shape:
                return Verdict(OUT_OF_RANGE, f"tactile.{name}", float(a.size), float(np.prod(shape)),
                               f"tactile {name} has shape {a.shape}, expected {shape}")
            if not np.all(np.isfinite(a)):
                i = int(np.argwhere(~np.isfinite(a))[0][0])
                return Verdict(NON_FINITE, f"{f.finger_names[i]}.{name}", float("nan"), 0.0,
                               f"{name} of {f.finger_names[i]} is not finite")
            if a.size and (a.max() > ADC_MAX or a.min() < 0):
                bad = np.argwhere((a > ADC_MAX) | (a < 0))[0]
                v = float(a[tuple(bad)])
                return Verdict(OUT_OF_RANGE, f"{f.finger_names[int(bad[0])]}.{name}", v, ADC_MAX,
                               f"{name} of {f.finger_names[int(bad[0])]} is {v:g}, outside 0..{ADC_MAX}")
        pdc = np.asarray(f.pdc, float)
        for i, name in enumerate(f.finger_names):
            if name in L.pressure_fingers and pdc[i] > L.pdc_emergency:
                return Verdict(OVER_PRESSURE, f"{name}.pdc", float(pdc[i]), L.pdc_emergency,
                               f"{name} pdc {pdc[i]:.0f} above the emergency threshold {L.pdc_emergency:.0f}")
        return OK

    def _check_tips(self, f: Frame) -> Verdict:
        L = self.limits
        names = f.tip_names if f.tip_names is not None else f.finger_names
        v = self._names(names, "fingertips")
        if not v.ok:
            return v
        tips = np.asarray(f.tips, float)
        if tips.ndim != 2 or tips.shape[1] != 3 or tips.shape[0] != len(names):
            return Verdict(OUT_OF_RANGE, "fingertips.positions", float(tips.size), 3.0 * len(names),
                           f"fingertip positions have shape {tips.shape}, expected ({len(names)}, 3)")
        if not np.all(np.isfinite(tips)):
            i = int(np.argwhere(~np.isfinite(tips))[0][0])
            return Verdict(NON_FINITE, f"{names[i]}.position", float("nan"), 0.0,
                           f"fingertip position of {names[i]} is not finite")
        lo, hi = np.asarray(L.workspace_lower), np.asarray(L.workspace_upper)
        for i, name in enumerate(names):
            if name not in L.workspace_fingers:
                continue
            for k, axis in enumerate("xyz"):
                v = tips[i, k]
                if v < lo[k] or v > hi[k]:
                    thr = lo[k] if v < lo[k] else hi[k]
                    return Verdict(WORKSPACE, f"{name}.position.{axis}", float(v), float(thr),
                                   f"{name} fingertip {axis} = {v:.4f} m outside [{lo[k]:.4f}, {hi[k]:.4f}]")
        return OK
    def _check_joints(self, f: Frame) -> Verdict:
        L = self.limits
        q = np.asarray(f.joints, float)
        if q.shape != (16,):
            return Verdict(OUT_OF_RANGE, "joint_states.position", float(q.size), 16.0,
                           f"{q.size} joint positions, expected 16")
        if not np.all(np.isfinite(q)):
            i = int(np.argwhere(~np.isfinite(q))[0][0])
            return Verdict(NON_FINITE, f"joint_{i}.position", float("nan"), 0.0, f"joint {i} position is not finite")
        if L.joint_lower is not None and L.joint_upper is not None:
            lo = np.asarray(L.joint_lower) - L.joint_margin
            hi = np.asarray(L.joint_upper) + L.joint_margin
            bad = np.flatnonzero((q < lo) | (q > hi))
            if bad.size:
                i = int(bad[0])
                return Verdict(OUT_OF_RANGE, f"joint_{i}.position", float(q[i]),
                               float(lo[i] if q[i] < lo[i] else hi[i]),
                               f"joint {i} at {q[i]:.3f} rad outside its range")
        return OK

    def check_command(self, delta) -> Verdict:
        L = self.limits
        d = np.asarray(delta, float)
        lo, hi = np.asarray(L.action_lower, float), np.asarray(L.action_upper, float)
        if d.shape != lo.shape:
            return Verdict(COMMAND_BOUNDS, "command.delta", float(d.size), float(lo.size),
                           f"command has {d.size} components, expected {lo.size}")
        if not np.all(np.isfinite(d)):
            return Verdict(NON_FINITE, "command.delta", float("nan"), 0.0, "command is not finite")
        for k in range(d.size):
            if d[k] < lo[k] - L.action_tolerance or d[k] > hi[k] + L.action_tolerance:
                thr = lo[k] if d[k] < lo[k] else hi[k]
                return Verdict(COMMAND_BOUNDS, f"command.delta[{k}]", float(d[k]), float(thr),
                               f"command component {k} = {d[k]:g} outside [{lo[k]:g}, {hi[k]:g}]")
        return OK

    # -- state machine -------------------------------------------------------------------------
    def _latch(self, v: Verdict, now: float):
        if not self.stopped:
            self.stopped = True
            self.trip = v
            self.tripped_at = now
            self.trips += 1

    def _checked(self, f: Frame, key) -> Verdict:
        if key is None:
            return self.check_frame(f)
        hit = self._memo.get(key)
        if hit is not None and hit[0] is self.limits:
            self._memo.move_to_end(key)
            return hit[1]
        v = self.check_frame(f)
        self._memo[key] = (self.limits, v)
        self._memo.move_to_end(key)
        while len(self._memo) > self.MEMO_CAPACITY:
            self._memo.popitem(last=False)
        return v

    def on_frame(self, f: Frame, now: float, key=None) -> Verdict:
        """Judge a frame received at wall time ``now``; latch a stop on any problem.

        ``key`` (optional) names the frame's content apart from its seq: frames given the same key
        must have the same arrays and names. The verdict of a key already checked against the
        current limits object is reused (the safety monitor's memo of a repeated tactile frame,
        :mod:`dexrl_ros.cdr_peek`); everything else -- part verdicts, watchdog, latching -- is
        done for every frame."""
        v = self._checked(f, key)
        for part, present in (("tactile", f.pdc is not None), ("tips", f.tips is not None),
                              ("joints", f.joints is not None)):
            if present:
                self.part_verdicts[part] = v if not v.ok else OK
        if f.pdc is not None:  # the watchdog follows the tactile stream
            self.last_frame_time = now
        self.judged_seq = max(self.judged_seq, int(f.seq))
        if not v.ok:
            self._latch(v, now)
        return v

    def on_command(self, delta, now: float) -> Verdict:
        v = self.check_command(delta)
        if not v.ok:
            self._latch(v, now)
        return v

    def on_invalid(self, part: str, v: Verdict, now: float):
        """A message of ``part`` that failed the converter's checks (:mod:`dexrl_ros.frames`)."""
        self.part_verdicts[part] = v
        self._latch(v, now)

    def set_publishers(self, topic: str, v: Verdict, now: float):
        """The publisher check of ``topic`` (:class:`dexrl_ros.integrity.PublisherCheck`): a
        foreign publisher latches a stop and keeps any reset refused while it is there."""
        self.part_verdicts[f"publishers:{topic}"] = v
        if not v.ok:
            self._latch(v, now)

    def set_input(self, topic: str, v: Verdict, now: float):
        """The input check of ``topic`` (:class:`InputWatch`): a flood or an overrun latch a stop
        and keep any reset refused while the verdict is bad."""
        self.part_verdicts[f"input:{topic}"] = v
        if not v.ok:
            self._latch(v, now)

    @property
    def condition(self) -> Verdict:
        """The first failing newest verdict over all parts (OK when all are fine)."""
        return next((v for v in self.part_verdicts.values() if not v.ok), OK)

    def check_stale(self, now: float) -> Verdict:
        age = math.inf if self.last_frame_time is None else now - self.last_frame_time
        if age > self.limits.stale_timeout:
            v = Verdict(STALE, "tactile.age", age if math.isfinite(age) else -1.0, self.limits.stale_timeout,
                        "no sensor data yet" if not math.isfinite(age) else f"no sensor frame for {age:.3f} s")
            if self.last_frame_time is not None:
                self._latch(v, now)
            return v
        return OK

    def start_stopped(self, now: float):
        """Latch the start-up stop: a (re)started monitor does not know whether a stop was latched
        before it died, so it stays stopped until a reset finds a fresh frame that passes."""
        self._latch(Verdict(STARTUP, "monitor.start", 0.0, 0.0, "monitor (re)started: stopped until reset"), now)

    def manual_stop(self, now: float, text: str = "stop requested"):
        self._latch(Verdict(MANUAL, "manual", 0.0, 0.0, text), now)

    def reset(self, now: float) -> tuple[bool, str]:
        """Clear a latched stop if the condition has cleared: the newest frame passed every
        check and is fresh. Returns (success, message)."""
        if not self.stopped:
            return True, "not stopped"
        if self.last_frame_time is None:
            return False, "no sensor frame received yet"
        stale = self.check_stale(now)
        if not stale.ok:
            return False, f"refused: {stale.text}"
        if not self.condition.ok:
            return False, f"refused: the condition still holds: {self.condition.text}"
        self.stopped = False
        self.trip = Verdict()
        self.tripped_at = 0.0
        return True, "reset"
