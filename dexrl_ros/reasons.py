"""The one set of reason codes of the graph (no ROS).

``SAFETY`` are the codes of a stop: ``dexrl_msgs/SafetyStatus`` REASON_* (the monitor's latched
stops) and the hand driver's own refusals, which its ``command_log`` names with the same codes.
``TASK`` are the codes of an episode end: ``dexrl_msgs/TaskState`` REASON_*. 0..3 of ``TASK``
equal the task's own termination codes (:mod:`dexrl_ros.sim.task`).

test/faults/test_reasons.py checks both tables against the message constants, in both
directions: a code added to a .msg file and not here (or the reverse) fails the test.
"""

from __future__ import annotations

# -- stops (SafetyStatus.REASON_*) -------------------------------------------------------------
NONE = 0
OVER_PRESSURE = 1
WORKSPACE = 2
NON_FINITE = 3
OUT_OF_RANGE = 4
STALE = 5
COMMAND_BOUNDS = 6
MANUAL = 7
MONITOR_LOST = 8
STARTUP = 9
UNKNOWN_FINGER = 10
MISSING_FINGER = 11
DUPLICATE_FINGER = 12
FOREIGN_PUBLISHER = 13
BAD_STAMP = 14
BAD_COUNTER = 15
DRIVER_LIMIT = 16
INPUT_FLOOD = 17
INPUT_OVERRUN = 18

SAFETY = {
    "NONE": NONE, "OVER_PRESSURE": OVER_PRESSURE, "WORKSPACE": WORKSPACE, "NON_FINITE": NON_FINITE,
    "OUT_OF_RANGE": OUT_OF_RANGE, "STALE": STALE, "COMMAND_BOUNDS": COMMAND_BOUNDS, "MANUAL": MANUAL,
    "MONITOR_LOST": MONITOR_LOST, "STARTUP": STARTUP, "UNKNOWN_FINGER": UNKNOWN_FINGER,
    "MISSING_FINGER": MISSING_FINGER, "DUPLICATE_FINGER": DUPLICATE_FINGER,
    "FOREIGN_PUBLISHER": FOREIGN_PUBLISHER, "BAD_STAMP": BAD_STAMP, "BAD_COUNTER": BAD_COUNTER,
    "DRIVER_LIMIT": DRIVER_LIMIT, "INPUT_FLOOD": INPUT_FLOOD, "INPUT_OVERRUN": INPUT_OVERRUN,
}
SAFETY_TEXT = {
    NONE: "ok",
    OVER_PRESSURE: "over-pressure",
    WORKSPACE: "workspace",
    NON_FINITE: "non-finite value",
    OUT_OF_RANGE: "out-of-range value",
    STALE: "stale sensor data",
    COMMAND_BOUNDS: "command outside the action bounds",
    MANUAL: "manual stop",
    MONITOR_LOST: "safety monitor lost",
    STARTUP: "monitor started",
    UNKNOWN_FINGER: "unknown finger",
    MISSING_FINGER: "missing finger",
    DUPLICATE_FINGER: "repeated finger",
    FOREIGN_PUBLISHER: "foreign publisher",
    BAD_STAMP: "implausible stamp",
    BAD_COUNTER: "implausible counter",
    DRIVER_LIMIT: "driver hard limit",
    INPUT_FLOOD: "input flood",
    INPUT_OVERRUN: "input overrun",
}

# -- episode ends (TaskState.REASON_*) ---------------------------------------------------------
TASK_NONE = 0
TASK_OVER_PRESSURE = 1
TASK_WORKSPACE_EXIT = 2
TASK_CONTACT_LOST = 3
TASK_TIMEOUT = 4
TASK_SAFETY_STOP = 5
TASK_ABORTED = 6
TASK_BAD_FRAME = 7

TASK = {
    "NONE": TASK_NONE, "OVER_PRESSURE": TASK_OVER_PRESSURE, "WORKSPACE_EXIT": TASK_WORKSPACE_EXIT,
    "CONTACT_LOST": TASK_CONTACT_LOST, "TIMEOUT": TASK_TIMEOUT, "SAFETY_STOP": TASK_SAFETY_STOP,
    "ABORTED": TASK_ABORTED, "BAD_FRAME": TASK_BAD_FRAME,
}
TASK_TEXT = {
    TASK_NONE: "",
    TASK_OVER_PRESSURE: "over-pressure (emergency)",
    TASK_WORKSPACE_EXIT: "workspace exit",
    TASK_CONTACT_LOST: "contact lost",
    TASK_TIMEOUT: "episode length reached",
    TASK_SAFETY_STOP: "safety stop",
    TASK_ABORTED: "aborted",
    TASK_BAD_FRAME: "bad sensor frame",
}
