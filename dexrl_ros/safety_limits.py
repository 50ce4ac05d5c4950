"""The safety monitor's limits, as plain Python (no ROS): :class:`SafetyLimits` checks its own
consistency when built (a ``ValueError`` naming the field), and :meth:`SafetyLimits.loosened`
says whether a live parameter change would weaken them below the limits the monitor started
with (docs/graph.md, "Fail-closed rules"). :class:`dexrl_ros.safety.SafetyJudge` judges against
them; ``dexrl_ros.safety`` re-exports both names.
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from dexrl_ros import frames

FINGERS = frames.FINGERS
ADC_MAX = frames.ADC_MAX
#: the highest max_input_rate a monitor may start with [msg/s]: about what a Python node takes of
#: a repeated tactile frame (docs/faults.md, "Floods"); above it the rate rule would never fire
#: before the input queue overflows (INPUT_OVERRUN covers that, whatever the rate)
MAX_INPUT_RATE_CEILING = 10000.0


def _finger_list(value, what):
    names = tuple(str(v) for v in value)
    if not names:
        raise ValueError(f"{what} must name at least one finger (an empty list checks nothing)")
    unknown = [n for n in names if n not in FINGERS]
    if unknown:
        raise ValueError(f"{what}: unknown finger(s) {', '.join(map(repr, unknown))} "
                         f"(the hand has {', '.join(FINGERS)})")
    if len(set(names)) != len(names):
        raise ValueError(f"{what}: a finger is named twice ({', '.join(names)})")
    return names


@dataclass
class SafetyLimits:
    pdc_emergency: float = 2280.0
    workspace_lower: tuple = (0.03, -0.03, -0.06)
    workspace_upper: tuple = (0.17, 0.09, 0.13)
    workspace_fingers: tuple = ("index", "middle", "thumb")
    pressure_fingers: tuple = ("index", "middle", "ring", "thumb")
    action_lower: tuple = (-0.1, -0.1)
    action_upper: tuple = (0.1, 0.1)
    action_tolerance: float = 1e-9
    stale_timeout: float = 0.5
    joint_lower: tuple | None = None
    joint_upper: tuple | None = None
    joint_margin: float = 0.05
    #: the driver's hard pdc limit: the monitor's threshold may never be above it
    pdc_ceiling: float = 2350.0
    #: messages per second on any one input topic above which the input is a flood (InputWatch)
    max_input_rate: float = 2500.0

    def __post_init__(self):
        lo, hi = np.asarray(self.workspace_lower, float), np.asarray(self.workspace_upper, float)
        if lo.shape != (3,) or hi.shape != (3,) or not np.all(lo < hi):
            raise ValueError(f"workspace_lower {self.workspace_lower} must be below workspace_upper "
                             f"{self.workspace_upper} (3 values each)")
        alo, ahi = np.asarray(self.action_lower, float), np.asarray(self.action_upper, float)
        if alo.shape != ahi.shape or not np.all(alo < ahi):
            raise ValueError(f"action_lower {self.action_lower} must be below action_upper {self.action_upper}")
        if not (0 < self.pdc_ceiling <= ADC_MAX):
            raise ValueError(f"pdc_ceiling {self.pdc_ceiling} must be in (0, {ADC_MAX}]")
        if not (0 < self.pdc_emergency <= self.pdc_ceiling):
            raise ValueError(f"pdc_emergency {self.pdc_emergency} must be in (0, {self.pdc_ceiling:g}] "
                             "(at or below the driver's hard limit, pdc_ceiling)")
        if self.stale_timeout <= 0:
            raise ValueError(f"stale_timeout {self.stale_timeout} must be positive")
        if not (0 < self.max_input_rate <= MAX_INPUT_RATE_CEILING):
            raise ValueError(f"max_input_rate {self.max_input_rate} must be in (0, {MAX_INPUT_RATE_CEILING:g}] msg/s")
        self.workspace_fingers = _finger_list(self.workspace_fingers, "workspace_fingers")
        self.pressure_fingers = _finger_list(self.pressure_fingers, "pressure_fingers")

    def loosened(self, floor: "SafetyLimits") -> list:
        """What in these limits is weaker than ``floor`` (the limits the node started with): a
        live change may tighten a limit, never loosen it. Empty when nothing is weaker."""
        out = []
        if self.pdc_emergency > floor.pdc_emergency:
            out.append(f"pdc_emergency {self.pdc_emergency:g} above its start-up value {floor.pdc_emergency:g}")
        if np.any(np.asarray(self.workspace_lower) < np.asarray(floor.workspace_lower)) or \
                np.any(np.asarray(self.workspace_upper) > np.asarray(floor.workspace_upper)):
            out.append(f"workspace box {list(self.workspace_lower)}..{list(self.workspace_upper)} not inside its "
                       f"start-up box {list(floor.workspace_lower)}..{list(floor.workspace_upper)}")
        for name, now, then in (("workspace_fingers", self.workspace_fingers, floor.workspace_fingers),
                                ("pressure_fingers", self.pressure_fingers, floor.pressure_fingers)):
            dropped = [f for f in then if f not in now]
            if dropped:
                out.append(f"{name} drops {', '.join(dropped)} (checked at start-up)")
        if np.any(np.asarray(self.action_lower) < np.asarray(floor.action_lower)) or \
                np.any(np.asarray(self.action_upper) > np.asarray(floor.action_upper)):
            out.append(f"action bounds {list(self.action_lower)}..{list(self.action_upper)} wider than at start-up "
                       f"{list(floor.action_lower)}..{list(floor.action_upper)}")
        if self.stale_timeout > floor.stale_timeout:
            out.append(f"stale_timeout {self.stale_timeout:g} s longer than its start-up value "
                       f"{floor.stale_timeout:g} s")
        if self.max_input_rate > floor.max_input_rate:
            out.append(f"max_input_rate {self.max_input_rate:g} msg/s above its start-up value "
                       f"{floor.max_input_rate:g}")
        if floor.joint_lower is not None and self.joint_lower is None:
            out.append("joint-limit checks switched off (on at start-up)")
        if floor.joint_lower is not None and self.joint_lower is not None and self.joint_margin > floor.joint_margin:
            out.append(f"joint_margin {self.joint_margin:g} above its start-up value {floor.joint_margin:g}")
        return out
