"""The policy executor's reset handshake and frame acceptance, as plain Python (no ROS).

Between episodes the executor (``dexrl_ros.nodes.policy_executor``) resets the hand
(``hand/reset``), waits until the safety monitor has judged the reset's fresh frame, asks the
monitor to clear a stop (``safety/reset``) if there is one, and only then starts the episode.
:class:`ResetHandshake` is that state machine; the node performs the actions it returns:

- ``"call_hand"``: send a hand reset (attempt number in :attr:`attempt`),
- ``"call_safety"``: send a safety reset,
- ``"drop_hand"`` / ``"drop_safety"``: forget an unanswered call (its server died) before a retry,
- ``"start"``: begin the episode; its step 0 is the frame :attr:`min_seq`.

:class:`FrameGate` decides which complete frames the running episode acts on. Its counter is
anchored on the seq the hand reset returned, so a frame with any other counter (2^64 - 1, a
descending series, a replayed old one) is ignored and can neither stall the graph nor be taken
for a newer step: only ``last < seq <= last + max_jump`` is accepted, and a running episode that
gets no acceptable frame for ``frame_timeout`` is ended and reset (which re-anchors it).
"""

from __future__ import annotations


class ResetHandshake:
    def __init__(self, call_timeout: float = 2.0, auto_reset_safety: bool = True):
        self.call_timeout = float(call_timeout)
        self.auto_reset_safety = bool(auto_reset_safety)
        self.active = False  # a reset is in progress
        self.hand_done = False  # the hand reset succeeded
        self.hand_since: float | None = None  # a hand-reset call in flight since
        self.safety_since: float | None = None  # a safety-reset call in flight since
        self.min_seq = -1
        self.attempt = 0
        #: hand-reset calls given up in a row for want of any answer (a reply, even a refusal,
        #: sets it back to 0): many in a row while the service is matched mean the connection to
        #: the driver is half open (docs/faults.md, "Known limits")
        self.hand_unanswered = 0

    def begin(self, now: float) -> list:
        if self.active:
            return []
        self.active, self.hand_done, self.attempt = True, False, 0
        return self._call_hand(now)

    def _call_hand(self, now):
        self.hand_since = now
        self.attempt += 1
        return ["call_hand"]

    def on_hand_reply(self, success: bool, seq: int, now: float, stopped: bool, judged_seq: int) -> list:
        self.hand_since = None
        self.hand_unanswered = 0
        if not self.active or not success:
            return []  # the timer retries
        self.min_seq, self.hand_done = int(seq), True
        return self.on_status(stopped, judged_seq, now)

    def on_status(self, stopped: bool, judged_seq: int, now: float) -> list:
        """A safety status arrived (or the node re-checks the newest one)."""
        if not (self.active and self.hand_done) or self.safety_since is not None:
            return []
        if not stopped:
            return self._start()
        if judged_seq < self.min_seq or not self.auto_reset_safety:
            return []  # wait until the monitor has judged the fresh frame
        self.safety_since = now
        return ["call_safety"]

    def hand_call_failed(self):
        """The hand-reset call was not sent (no server yet) or failed without an answer: the
        next :meth:`tick` calls again, without waiting for the call timeout."""
        self.hand_since = None

    def safety_call_failed(self):
        """The same for the safety-reset call."""
        self.safety_since = None

    def on_safety_reply(self, success: bool) -> list:
        self.safety_since = None
        return self._start() if (success and self.active and self.hand_done) else []

    def _start(self):
        self.active, self.hand_done = False, False
        return ["start"]

    def tick(self, now: float, retry_after: float, stopped: bool, judged_seq: int) -> list:
        """Periodic: give up unanswered calls, retry what failed."""
        out = []
        limit = max(self.call_timeout, retry_after)
        if self.hand_since is not None and now - self.hand_since > limit:
            self.hand_since = None
            self.hand_unanswered += 1
            out.append("drop_hand")
        if self.safety_since is not None and now - self.safety_since > limit:
            self.safety_since = None
            out.append("drop_safety")
        if not self.active or self.hand_since is not None or self.safety_since is not None:
            return out
        if not self.hand_done:
            return out + self._call_hand(now)
        return out + self.on_status(stopped, judged_seq, now)


class FrameGate:
    def __init__(self, max_jump: int = 1000, frame_timeout: float = 2.0):
        self.max_jump = int(max_jump)
        self.frame_timeout = float(frame_timeout)
        self.last = None  # seq of the newest accepted frame (None: no reset yet)
        self.last_time = 0.0
        self.ignored = 0

    def anchor(self, min_seq: int, now: float):
        """A hand reset returned ``min_seq``: that frame is the next step."""
        self.last, self.last_time = int(min_seq) - 1, now

    def accept(self, seq: int, now: float) -> bool:
        seq = int(seq)
        if self.last is None or not (self.last < seq <= self.last + self.max_jump):
            self.ignored += 1
            return False
        self.last, self.last_time = seq, now
        return True

    def stalled(self, now: float) -> bool:
        return self.last is not None and now - self.last_time > self.frame_timeout
