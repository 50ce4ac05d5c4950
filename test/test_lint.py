"""ruff, pinned in requirements/python.txt, with the repository's ruff.toml: the lint check runs as a
test, as ros2/examples runs flake8 as one. The rule set and why it is that one: ruff.toml and
docs/architecture.md ("Habits")."""

import re
import subprocess
import sys
from pathlib import Path

import pytest

ROOT = Path(__file__).resolve().parents[1]
#: what is linted: the package, its tests, benchmarks, tools, the launch file and setup.py
TARGETS = ["dexrl_ros", "test", "benchmarks", "tools", "launch", "setup.py"]


def _ruff(*args):
    # the ruff of this interpreter's environment (the venv `make setup` made), never one on PATH
    return subprocess.run([sys.executable, "-m", "ruff", *args], cwd=ROOT, capture_output=True, text=True,
                          timeout=300)


def test_ruff_is_the_pinned_version():
    pinned = re.search(r"^ruff==(\S+)", (ROOT / "requirements" / "python.txt").read_text(), re.M)
    assert pinned, "requirements/python.txt pins no ruff"
    out = _ruff("--version")
    assert out.returncode == 0, out.stderr
    assert out.stdout.split() == ["ruff", pinned.group(1)], (out.stdout, pinned.group(1))


def test_ruff_check_passes():
    out = _ruff("check", "--no-cache", "--config", str(ROOT / "ruff.toml"), "--output-format", "concise", *TARGETS)
    if out.returncode != 0:
        pytest.fail(f"ruff check found problems (rules: ruff.toml):\n{out.stdout}{out.stderr}", pytrace=False)
