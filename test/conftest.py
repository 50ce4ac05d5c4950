"""Shared fixtures.

DDS isolation: every test that talks DDS gets its own ROS_DOMAIN_ID, leased exclusively for the
test's duration across all processes of the machine (an flock per id, shared with the fault
campaign: dexrl_ros.faults.domain), and localhost-only discovery, both in
os.environ (for rclpy in the test process) and in the env dict it hands to subprocesses.
"""

import os

import pytest

from dexrl_ros.faults.domain import DomainLease


@pytest.fixture
def ros_env(monkeypatch):
    """Environment for a DDS test: returns a dict for subprocesses; also set in os.environ."""
    lease = DomainLease()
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
