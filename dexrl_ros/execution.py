"""Episode execution of the pinch-stabilisation task, as plain Python (no ROS).

:class:`EpisodeRunner` is the policy executor's logic: it turns sensor frames into samples of the
task (state, action, reward, end of episode) and actions to command. The ROS node
``dexrl_ros.nodes.policy_executor`` only moves messages in and out.

Sample convention (the same as the Gymnasium environment and :func:`dexrl_ros.sim.task.evaluate`):
the reward of taking action a_k in state s_k is eq 4.2 evaluated on the state s_{k+1} the action
led to, with a_k's cost. So the sample of step k, ``Sample(k, s_k, a_k, r_k)``, is complete only
when frame k+1 has arrived, and is emitted then. When frame k+1 ends the episode early
(over-pressure, workspace exit, contact lost, a safety stop), a terminal sample of step k+1 follows
with no action and reward ``terminal_reward(r_k, reason)``: r_k minus the high terminal cost of
§4.3. Learners replace r_k by that value and do not bootstrap (``dexrl_ros.bags.transitions``).
After ``episode_steps`` actions the episode is truncated: the last sample carries the action the
policy would take there (a', needed by LSTD-Q's next-action features) but nothing is commanded.
"""

from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from dexrl_ros import frames, reasons
from dexrl_ros.sim import task

# TaskState.REASON_* (0..3 equal dexrl_ros.sim.task codes): the one table is dexrl_ros.reasons
REASON_NONE, REASON_OVER_PRESSURE = reasons.TASK_NONE, reasons.TASK_OVER_PRESSURE
REASON_WORKSPACE_EXIT, REASON_CONTACT_LOST = reasons.TASK_WORKSPACE_EXIT, reasons.TASK_CONTACT_LOST
REASON_TIMEOUT, REASON_SAFETY_STOP = reasons.TASK_TIMEOUT, reasons.TASK_SAFETY_STOP
REASON_ABORTED = reasons.TASK_ABORTED
REASON_BAD_FRAME = reasons.TASK_BAD_FRAME
REASON_TEXT = reasons.TASK_TEXT


@dataclass
class Sample:
    """One TaskState: the state of ``step``, the action taken there, the reward it earned."""

    episode_id: int
    step: int
    seq: int
    state_raw: np.ndarray
    state: np.ndarray
    dx_desired: float
    action: np.ndarray
    reward: float
    terminal: bool = False
    truncated: bool = False
    reason: int = REASON_NONE
    reason_text: str = ""
    policy_id: str = ""


@dataclass
class Observation:
    """What the runner needs of one sensor frame."""

    seq: int
    pdc: np.ndarray  # (4,) raw counts, finger order index, middle, ring, thumb
    tips: np.ndarray  # (4, 3) m
    dx: float  # m
    safety_stopped: bool = False
    safety_text: str = ""


@dataclass
class StepResult:
    samples: list = field(default_factory=list)  # Samples to publish, in order
    action: np.ndarray | None = None  # command to send for this frame (None: send nothing)
    episode_over: bool = False  # the caller should reset the hand now
    error: str = ""  # the frame was unusable (dexrl_ros.frames): why


def observation(tactile_msg, tips_msg, safety_stopped=False, safety_text="") -> Observation:
    """The executor's Observation of one frame's messages (rclpy or rosbags messages alike),
    through the one converter :mod:`dexrl_ros.frames`; raises frames.FrameError."""
    tac = frames.tactile(tactile_msg)
    tip = frames.tips(tips_msg)
    if tac.seq != tip.seq:
        raise frames.FrameError(reasons.BAD_COUNTER, "frame.seq", f"tactile seq {tac.seq} but fingertips seq {tip.seq}")
    return Observation(tac.seq, tac.pdc, tip.positions, tip.dx, bool(safety_stopped), str(safety_text or ""))


class EpisodeRunner:
    """Runs episodes of ``episode_steps`` actions with a policy (see the module doc).

    ``policy`` needs ``sample(states, rng)``, ``mean(states)`` and ``policy_id``; it may be
    replaced between frames (:meth:`set_policy`), and the new one acts from the next frame on.
    """

    def __init__(self, task_cfg, episode_steps=None, explore=True, seed=0, dx_desired=None,
                 sample_dx_desired=None):
        self.cfg = task_cfg
        self.episode_steps = int(episode_steps or task_cfg["task"]["episode_steps"])
        self.explore = bool(explore)
        self.rng = np.random.default_rng(seed)
        self.fixed_dx_desired = task_cfg["task"]["dx_desired"] if dx_desired is None else float(dx_desired)
        self.sample_ctx = (task_cfg["task"]["sample_dx_desired"] if sample_dx_desired is None
                           else bool(sample_dx_desired))
        self.policy = None
        self.episode_id = 0
        self.active = False
        self.step = 0
        self.dx_desired = self.fixed_dx_desired
        self._prev = None  # (step, seq, raw, state, action, policy_id) awaiting its reward
        self.baseline = float(task_cfg["biotac"]["pdc_baseline"])

    def set_policy(self, policy):
        self.policy = policy

    def start_episode(self, episode_id):
        """Begin an episode: the next frame is its step 0."""
        self.episode_id = int(episode_id)
        self.active = True
        self.step = 0
        self._prev = None
        if self.sample_ctx:
            lo, hi = self.cfg["task"]["dx_desired_range"]
            self.dx_desired = float(self.rng.uniform(lo, hi))
        else:
            self.dx_desired = float(self.fixed_dx_desired)

    def _choose(self, state):
        s = state[None, :]
        a = self.policy.sample(s, self.rng)[0] if self.explore else self.policy.mean(s)[0]
        return np.asarray(a, float)

    def _sample(self, step, seq, raw, state, action, reward, policy_id, **kw):
        return Sample(self.episode_id, step, seq, raw, state, self.dx_desired, action, float(reward),
                      policy_id=policy_id, **kw)

    def on_messages(self, tactile_msg, tips_msg, safety_stopped=False, safety_text="") -> StepResult:
        """One frame as its messages: converted and checked (:func:`observation`); a frame that
        fails ends the running episode (REASON_BAD_FRAME) instead of being stepped on. The
        executor node and the raw-topic rebuild of bags both call this."""
        try:
            obs = observation(tactile_msg, tips_msg, safety_stopped, safety_text)
        except frames.FrameError as exc:
            out = StepResult(episode_over=self.active, error=exc.text)
            out.samples = self.abort(f"{REASON_TEXT[REASON_BAD_FRAME]}: {exc.text}", REASON_BAD_FRAME)
            return out
        return self.on_frame(obs)

    def on_frame(self, obs: Observation) -> StepResult:
        """Process one new sensor frame of the running episode."""
        out = StepResult()
        if not self.active or self.policy is None:
            return out
        cfg = self.cfg
        pressure = np.asarray(obs.pdc, float) - self.baseline
        avg_p = task.avg_pressure(pressure)
        raw, state = task.task_state(obs.dx, avg_p, self.dx_desired, cfg)
        code = task.termination_from_signals(pressure, obs.tips, obs.dx, cfg)
        if code == task.NONE and obs.safety_stopped:
            code = REASON_SAFETY_STOP
        if self._prev is not None:  # the previous step's sample is complete now
            pstep, pseq, praw, pstate, paction, pid = self._prev
            r = task.reward(state, paction, cfg)
            out.samples.append(self._sample(pstep, pseq, praw, pstate, paction, r, pid))
            self._prev = None
            if code != task.NONE:
                text = REASON_TEXT[code] + (f": {obs.safety_text}"
                                            if obs.safety_text and code == REASON_SAFETY_STOP else "")
                r_term = r - float(cfg["task"]["terminal_cost"])
                out.samples.append(self._sample(self.step, obs.seq, raw, state, np.zeros(2), r_term, pid,
                                                terminal=True, reason=code, reason_text=text))
                self.active = False
                out.episode_over = True
                return out
        elif code != task.NONE:
            # the episode starts in a bad state: nothing learnable, abandon it
            text = "start state invalid: " + REASON_TEXT[code]
            out.samples.append(self._sample(0, obs.seq, raw, state, np.zeros(2), 0.0, self.policy.policy_id,
                                            terminal=False, truncated=True, reason=REASON_ABORTED, reason_text=text))
            self.active = False
            out.episode_over = True
            return out
        action = self._choose(state)
        pid = self.policy.policy_id
        if self.step >= self.episode_steps:
            out.samples.append(self._sample(self.step, obs.seq, raw, state, action, 0.0, pid, truncated=True,
                                            reason=REASON_TIMEOUT, reason_text=REASON_TEXT[REASON_TIMEOUT]))
            self.active = False
            out.episode_over = True
            return out
        self._prev = (self.step, obs.seq, raw, state, action, pid)
        self.step += 1
        out.action = action
        return out

    def abort(self, text="aborted", reason=REASON_ABORTED) -> list:
        """End the running episode without a proper end (e.g. the hand stopped answering, or a
        bad frame: ``reason`` REASON_BAD_FRAME)."""
        if not self.active:
            return []
        self.active = False
        if self._prev is None:
            return []
        pstep, pseq, praw, pstate, paction, pid = self._prev
        self._prev = None
        return [self._sample(pstep, pseq, praw, pstate, paction, 0.0, pid, truncated=True,
                             reason=reason, reason_text=text)]
