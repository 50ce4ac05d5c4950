"""Fixtures of the multi-host fleet tests: a Lab of network namespaces (see netns.py), removed
after the test whether it passed or not."""

import sys
from pathlib import Path

import pytest

sys.path.insert(0, str(Path(__file__).resolve().parent))
import netns  # noqa: E402


@pytest.fixture(scope="session")
def netns_ok():
    why = netns.available()
    if why:
        pytest.skip(f"fleet host tests: {why}")
    netns.sweep()
    return True


@pytest.fixture
def lab(netns_ok, tmp_path):
    lab = netns.Lab(tmp_path / "hosts")
    yield lab
    lab.close()
    left = lab.leftovers()
    assert not left, f"network namespaces left behind: {left}"
