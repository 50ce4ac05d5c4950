"""The hand driver's safety gate, as plain Python (no ROS): when may a command be applied?

The node (``dexrl_ros.nodes.hand_driver``) tells a :class:`CommandGate` every frame it
publishes (:meth:`new_frame`), every safety status and command it receives, what its publisher
checks found, and its own hard-limit verdict; the gate answers with a :class:`Decision`: apply a
command, refuse it (the hand then moves towards the open posture), open the grip without one,
re-send the last frame, or wait.

Rules (docs/graph.md, "Fail-closed rules"):

- lockstep: the command computed from frame k is applied only on a status that judged exactly
  frame k (``judged_seq == k``), is not stopped, and is fresh. A status that claims a frame newer
  than the driver's own (``judged_seq > k``) is an implausible counter: refused;
- a status is fresh when both its receive age and its stamp age are below ``monitor_timeout``.
  The stamp is the monitor's wall clock: a zero stamp, one older than the timeout or one more than
  ``stamp_skew`` in the future is no fresh status, whatever its receive time (no stamp value
  bypasses the age check);
- the driver checks every command itself: relative mode, two finite components, each within
  ±``action_bound``; anything else is refused (the monitor latches its own stop on it too);
- a foreign publisher on ``safety/status`` or ``command`` (see :mod:`dexrl_ros.integrity`), and
  the driver's own hard limits (true simulated pressure, widened workspace; :func:`hard_limit`),
  refuse every command while they hold; the hard limit latches until the next episode reset;
- one status stream: every status names its monitor's incarnation (a random number drawn at the
  monitor's start) and counts up within it. A status of another incarnation than the one before
  it, or one whose counter does not count up, means a second live publisher on ``safety/status``
  (another graph's monitor in this domain, a copy started by hand) or a restart: no command for
  :data:`STREAM_HOLD_S` after the last such switch, nor after the very first status (whichever
  monitor spoke first must have been alone that long). Two live monitors keep switching (each
  publishes at least at 1 Hz), so neither can ever unlock the hand while the other is stopped;
  a restarted monitor or driver costs one hold (a restarted monitor starts stopped anyway). This does not wait for the
  publisher check's duplicate grace (:mod:`dexrl_ros.integrity`), which exists for the dead
  endpoint a killed monitor leaves behind and cannot tell a dead endpoint from a live one;
- a stop is refused only against a status at least as new as the command (a stop that was just
  reset must not be mistaken for a live one), for at most ``monitor_timeout``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

from dexrl_ros import reasons

MODE_RELATIVE = 0
#: no command for this long after the status stream switched monitor incarnation [s]: more than
#: twice the slowest heartbeat a monitor may have (heartbeat_rate >= 1 Hz), so that two live
#: monitors, alternating, keep the hold on
STREAM_HOLD_S = 2.0


@dataclass
class Status:
    """What the gate needs of a SafetyStatus."""

    stopped: bool
    judged_seq: int
    reason: int
    reason_text: str
    stamp_s: float  # header stamp, the monitor's wall clock [s]
    received: float  # monotonic receive time [s]
    seq: int  # the monitor's status counter (counts up within one incarnation)
    incarnation: int  # the monitor's random start-up number (0: not set -- an old or foreign publisher)


@dataclass
class Command:
    seq: int
    mode: int
    delta: tuple
    received: float  # monotonic receive time [s]


@dataclass
class Block:
    reason: int
    text: str


@dataclass
class Decision:
    kind: str  # "apply" | "refuse" | "open" | "republish"
    command: Command | None = None
    block: Block | None = None

    @property
    def applied(self) -> bool:
        return self.kind == "apply"


def status_age(st: Status, now_mono: float, now_wall: float, stamp_skew: float):
    """(age [s], problem text or '') of a status: the larger of receive age and stamp age; a
    zero or future stamp is infinitely old."""
    if not (math.isfinite(st.stamp_s) and st.stamp_s > 0):
        return math.inf, f"safety status stamp {st.stamp_s:g} is not a wall-clock time"
    if st.stamp_s > now_wall + stamp_skew:
        return math.inf, f"safety status stamp {st.stamp_s - now_wall:.3f} s in the future"
    return max(now_mono - st.received, now_wall - st.stamp_s), ""


def check_command(cmd: Command, action_bound: float, tolerance: float = 1e-9) -> Block | None:
    """The driver's own check of a command (None: fine)."""
    if cmd.mode != MODE_RELATIVE:
        return Block(reasons.COMMAND_BOUNDS, f"command mode {cmd.mode}: only relative commands are task actions")
    d = np.asarray(cmd.delta, dtype=float).ravel()
    if d.shape != (2,):
        return Block(reasons.COMMAND_BOUNDS, f"command has {d.size} components, expected 2")
    if not np.all(np.isfinite(d)):
        return Block(reasons.NON_FINITE, f"command {d.tolist()} is not finite")
    if np.any(np.abs(d) > action_bound + tolerance):
        return Block(reasons.COMMAND_BOUNDS, f"command {d.tolist()} outside the action bounds ±{action_bound:g}")
    return None


def hard_limit(true_pdc, tips, hard_pdc_limit, lower, upper) -> Block | None:
    """The driver's own limits on the TRUE simulated state (not the published, possibly faulted
    sensor reading): pdc of any finger, workspace fingertips inside the widened box."""
    pdc = np.asarray(true_pdc, dtype=float)
    if not np.all(np.isfinite(pdc)) or np.max(pdc) > hard_pdc_limit:
        return Block(reasons.DRIVER_LIMIT, f"driver hard limit: pdc {np.max(pdc):.0f} > {hard_pdc_limit:.0f}")
    t = np.asarray(tips, dtype=float)
    if not np.all(np.isfinite(t)) or np.any(t < lower) or np.any(t > upper):
        return Block(reasons.DRIVER_LIMIT, "driver hard limit: fingertip outside the workspace")
    return None


class CommandGate:
    def __init__(self, monitor_timeout: float, action_bound: float, require_monitor: bool = True,
                 lockstep: bool = True, stamp_skew: float | None = None):
        if not (monitor_timeout > 0 and action_bound > 0):
            raise ValueError("monitor_timeout and action_bound must be positive")
        self.monitor_timeout = float(monitor_timeout)
        self.action_bound = float(action_bound)
        self.require_monitor = bool(require_monitor)
        self.lockstep = bool(lockstep)
        # clocks of one host agree; across hosts they must be synchronised to well below this
        self.stamp_skew = float(monitor_timeout if stamp_skew is None else stamp_skew)
        self.seq = -1  # the frame the hand is at (the newest published)
        self.status: Status | None = None
        self.pending: Command | None = None  # lockstep: the command for frame seq; realtime: newest
        self.own_stop: Block | None = None  # latched until the next episode reset
        self.foreign: dict = {}  # topic -> Block while a foreign publisher is there
        self.stream_hold = STREAM_HOLD_S
        self.stream_switch: Block | None = None  # the newest switch of the status stream ...
        self.stream_switch_at = -math.inf  # ... and when it was seen (monotonic)

    # -- inputs -----------------------------------------------------------------------------------
    def new_frame(self, seq: int):
        self.seq = int(seq)
        if self.lockstep:
            self.pending = None

    def on_status(self, st: Status):
        prev, self.status = self.status, st
        if prev is None:  # the first status: trusted once it has been the only stream for the hold
            self.stream_switch = Block(reasons.MONITOR_LOST, f"first safety status (monitor incarnation "
                                       f"{st.incarnation:#x}): no command for {self.stream_hold:g} s")
            self.stream_switch_at = st.received
            return
        if st.incarnation != prev.incarnation:
            why = (f"safety status from monitor incarnation {st.incarnation:#x} after {prev.incarnation:#x}: "
                   f"a second live publisher on safety/status (another graph's monitor in this domain?) or a "
                   f"restarted monitor")
        elif st.seq <= prev.seq:
            why = (f"safety status counter {st.seq} after {prev.seq} within one monitor incarnation: a second "
                   f"status stream (or a replay) on safety/status")
        else:
            return
        self.stream_switch = Block(reasons.FOREIGN_PUBLISHER, f"{why}; no command for {self.stream_hold:g} s")
        self.stream_switch_at = st.received

    def on_command(self, cmd: Command) -> bool:
        """Take a command; False when it is ignored (lockstep: computed from another frame)."""
        if self.lockstep and cmd.seq != self.seq:
            return False
        self.pending = cmd
        return True

    def set_foreign(self, topic: str, block: Block | None):
        if block is None:
            self.foreign.pop(topic, None)
        else:
            self.foreign[topic] = block

    def set_own_stop(self, block: Block | None):
        """The driver's hard-limit verdict after a step; it latches (only :meth:`reset_episode` clears it)."""
        if block is not None and self.own_stop is None:
            self.own_stop = block

    def reset_episode(self, block_after_reset: Block | None):
        self.own_stop = block_after_reset
        self.pending = None

    # -- decisions --------------------------------------------------------------------------------
    def blocked(self, now_mono: float, now_wall: float) -> Block | None:
        """Why no command may be applied now (None when one may)."""
        if self.own_stop is not None:
            return self.own_stop
        for topic in sorted(self.foreign):
            return self.foreign[topic]
        if not self.require_monitor:
            return None
        if self.stream_switch is not None and now_mono - self.stream_switch_at < self.stream_hold:
            return self.stream_switch
        st = self.status
        if st is None:
            return Block(reasons.MONITOR_LOST, "no safety status yet")
        age, problem = status_age(st, now_mono, now_wall, self.stamp_skew)
        if problem:
            return Block(reasons.BAD_STAMP, problem)
        if age > self.monitor_timeout:
            return Block(reasons.MONITOR_LOST, "safety monitor lost (no status within monitor_timeout)")
        if self.lockstep and st.judged_seq > self.seq:
            return Block(reasons.BAD_COUNTER, f"safety status judged frame {st.judged_seq}, newer than this "
                                              f"driver's frame {self.seq}")
        if st.stopped:
            return Block(st.reason or reasons.MANUAL, f"safety stop: {st.reason_text}")
        return None

    def _decide(self, cmd: Command | None, block: Block | None) -> Decision:
        if block is None and cmd is not None:
            block = check_command(cmd, self.action_bound)
        if block is not None:
            return Decision("refuse" if cmd is not None else "open", cmd, block)
        return Decision("apply", cmd) if cmd is not None else Decision("apply")

    def poll(self, now_mono: float, now_wall: float) -> Decision | None:
        """Lockstep: decide on the pending command now, or None to wait for a verdict."""
        cmd = self.pending
        if cmd is None:
            return None
        block = self.blocked(now_mono, now_wall)
        if block is None and self.require_monitor and self.status.judged_seq < self.seq:
            return None  # the monitor has not judged this frame yet
        if (block is not None and self.status is not None and block.text.startswith("safety stop")
                and self.status.received < cmd.received and now_mono - cmd.received < self.monitor_timeout):
            return None  # the stop may have been reset since: refuse only on a status newer than the command
        self.pending = None
        return self._decide(cmd, block)

    def idle(self, now_mono: float, now_wall: float) -> Decision | None:
        """Lockstep heartbeat (called when no frame was published for ``idle_republish``)."""
        if self.pending is not None:
            d = self.poll(now_mono, now_wall)
            if d is not None:
                return d
            if now_mono - self.pending.received > self.monitor_timeout:
                cmd, self.pending = self.pending, None
                block = self.blocked(now_mono, now_wall) or Block(
                    reasons.MONITOR_LOST, "no verdict on this frame from the safety monitor")
                return Decision("refuse", cmd, block)
            return None
        block = self.blocked(now_mono, now_wall)
        if block is not None and not (self.status is None and block.reason == reasons.MONITOR_LOST):
            return Decision("open", None, block)
        return Decision("republish")

    def tick(self, now_mono: float, now_wall: float) -> Decision:
        """Realtime: one control period with the newest command (zero action when none)."""
        cmd, self.pending = self.pending, None
        return self._decide(cmd, self.blocked(now_mono, now_wall))
