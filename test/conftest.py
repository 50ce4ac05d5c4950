"""Shared fixtures.

DDS isolation: every test that talks DDS gets its own ROS_DOMAIN_ID, leased exclusively for the
test's duration across all processes of the machine, and localhost-only discovery, both in
os.environ (for rclpy in the test process) and in the env dict it hands to subprocesses.
"""

import fcntl
import os
import random
import tempfile

import pytest

_LOCK_DIR = os.path.join(tempfile.gettempdir(), "dexrl_ros_domains")


class _DomainLease:
    """An exclusive lease on one ROS_DOMAIN_ID (1..101) across every process of this machine:
    an flock on /tmp/dexrl_ros_domains/<id>.lock, held until released. Parallel pytest runs
    (xdist workers, CI, several developers) therefore never share a domain."""

    def __init__(self):
        os.makedirs(_LOCK_DIR, exist_ok=True)
        ids = list(range(1, 102))
        random.shuffle(ids)
        for i in ids:
            fd = os.open(os.path.join(_LOCK_DIR, f"{i}.lock"), os.O_CREAT | os.O_RDWR, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                continue
            self.domain, self._fd = i, fd
            return
        raise RuntimeError("all ROS_DOMAIN_IDs 1..101 are leased by other test processes")

    def release(self):
        fcntl.flock(self._fd, fcntl.LOCK_UN)
        os.close(self._fd)


@pytest.fixture
def ros_env(monkeypatch):
    """Environment for a DDS test: returns a dict for subprocesses; also set in os.environ."""
    lease = _DomainLease()
    monkeypatch.setenv("ROS_DOMAIN_ID", str(lease.domain))
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    monkeypatch.setenv("PYTHONUNBUFFERED", "1")
    yield dict(os.environ)
    lease.release()


@pytest.fixture
def rclpy_context(ros_env):
    """An initialised rclpy context of its own, shut down after the test."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    ctx.try_shutdown()
