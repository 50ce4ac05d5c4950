"""Shared fixtures.

DDS isolation: every test that talks DDS gets its own ROS_DOMAIN_ID (distinct across pytest-xdist
workers and across tests in one worker) and localhost-only discovery, both in os.environ (for
rclpy in the test process) and in the env dict it hands to subprocesses.
"""

import itertools
import os

import pytest

_counter = itertools.count()


def _worker_index():
    worker = os.environ.get("PYTEST_XDIST_WORKER", "gw0")
    try:
        return int(worker.lstrip("gw"))
    except ValueError:
        return 0


def next_domain_id():
    """A ROS_DOMAIN_ID not used by any other test of this run (1..100; 0 is left to users)."""
    per_worker = 25
    n = next(_counter)
    return 1 + (_worker_index() * per_worker + n % per_worker) % 100


@pytest.fixture
def ros_env(monkeypatch):
    """Environment for a DDS test: returns a dict for subprocesses; also set in os.environ."""
    domain = str(next_domain_id())
    monkeypatch.setenv("ROS_DOMAIN_ID", domain)
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    monkeypatch.setenv("PYTHONUNBUFFERED", "1")
    return dict(os.environ)


@pytest.fixture
def rclpy_context(ros_env):
    """An initialised rclpy context of its own, shut down after the test."""
    import rclpy
    from rclpy.context import Context

    ctx = Context()
    rclpy.init(context=ctx)
    yield ctx
    ctx.try_shutdown()
