"""DDS isolation for test/bags: the root conftest's ``ros_env`` numbers domains 1.. from each
pytest process's start, so concurrent test runs of several developers on one machine meet on
the same ROS_DOMAIN_ID (seen here: another run's EpisodeSummary arrived in our test). These
tests take their domain from 80..101 instead (outside the 1..50 that the root scheme uses with
up to two xdist workers), varied by process id and test."""

import itertools
import os

import pytest

_counter = itertools.count()


@pytest.fixture
def ros_env(monkeypatch):
    domain = str(80 + (os.getpid() * 7 + next(_counter)) % 22)
    monkeypatch.setenv("ROS_DOMAIN_ID", domain)
    monkeypatch.setenv("ROS_AUTOMATIC_DISCOVERY_RANGE", "LOCALHOST")
    monkeypatch.delenv("ROS_LOCALHOST_ONLY", raising=False)
    monkeypatch.setenv("PYTHONUNBUFFERED", "1")
    return dict(os.environ)
