"""One set of reason codes (issue 11): dexrl_ros.reasons against the message constants, both ways."""

from dexrl_msgs.msg import SafetyStatus, TaskState

from dexrl_ros import execution, reasons, safety


def _msg_codes(cls):
    return {k[len("REASON_"):]: getattr(cls, k) for k in dir(cls) if k.startswith("REASON_") and k.isupper()}


def test_safety_codes_equal_safetystatus_constants():
    assert _msg_codes(SafetyStatus) == reasons.SAFETY
    assert set(reasons.SAFETY_TEXT) == set(reasons.SAFETY.values())
    assert len(set(reasons.SAFETY.values())) == len(reasons.SAFETY), "every code has its own number"


def test_task_codes_equal_taskstate_constants():
    assert _msg_codes(TaskState) == reasons.TASK
    assert set(reasons.TASK_TEXT) == set(reasons.TASK.values())
    assert len(set(reasons.TASK.values())) == len(reasons.TASK)


def test_the_pure_modules_use_the_one_table():
    assert safety.REASON_NAMES is reasons.SAFETY_TEXT and execution.REASON_TEXT is reasons.TASK_TEXT
    assert (safety.OVER_PRESSURE, safety.STARTUP) == (SafetyStatus.REASON_OVER_PRESSURE, SafetyStatus.REASON_STARTUP)
    assert execution.REASON_BAD_FRAME == TaskState.REASON_BAD_FRAME
