"""Fixtures of the topic-level graph tests: started node processes are stopped after the test
(in reverse order), and a Probe node spins in the test process."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent.parent))
from graph_util import Probe  # noqa: E402


@pytest.fixture
def procs():
    started = []
    yield started
    for p in reversed(started):
        p.stop()


@pytest.fixture
def probe(rclpy_context):
    pr = Probe(rclpy_context)
    yield pr
    pr.close()
