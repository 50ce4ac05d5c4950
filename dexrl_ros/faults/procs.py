"""The fault campaign's process and log helpers (ROS-free: subprocess, os, json).

- :class:`NodeProc`: one node executable as a subprocess (its own session, so ``kill -9`` takes its
  children too), restarted with the very same command line, one log file per incarnation;
- :class:`CommandLog`: incremental reader of the driver's JSON-lines ``command_log``, which every
  driver incarnation appends to (a line cut by a ``kill -9`` is counted and skipped);
- :func:`first_log_time`: the wall time of a node's first log line that starts with a text.

Imports only the standard library and :mod:`dexrl_ros.faults.records`.
"""

from __future__ import annotations

import bisect
import json
import math
import os
import re
import signal
import subprocess
from pathlib import Path

from dexrl_ros.faults.records import Decision

#: a node's log line: "[INFO] [<wall time s>] [<node>]: <text>"
_LOG_LINE = re.compile(r"^\[\w+\] \[(\d+\.\d+)\] \[[^\]]+\]: (.*)$")


def first_log_time(text: str, prefix: str) -> float:
    """time.time() stamp of the first log line whose message starts with ``prefix`` (inf: none)."""
    for line in text.splitlines():
        m = _LOG_LINE.match(line)
        if m and m.group(2).startswith(prefix):
            return float(m.group(1))
    return math.inf


class NodeProc:
    """One node executable as a subprocess; restart() re-runs the very same command line."""

    def __init__(self, name, cmd, env, log_dir):
        self.name, self.cmd, self.env, self.log_dir = name, cmd, env, Path(log_dir)
        self.incarnation = 0
        self.proc = None
        self.log_path = None
        self.start()

    def start(self):
        self.incarnation += 1
        self.log_path = self.log_dir / f"{self.name}.{self.incarnation}.log"
        self._log = open(self.log_path, "w")
        self.proc = subprocess.Popen(self.cmd, env=self.env, stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True, cwd=self.log_dir.parent)

    def alive(self):
        return self.proc is not None and self.proc.poll() is None

    def kill9(self):
        try:
            os.killpg(self.proc.pid, signal.SIGKILL)
        except ProcessLookupError:
            pass
        self.proc.wait(10)
        self._log.close()

    def stop(self, timeout=10.0):
        if self.alive():
            os.killpg(self.proc.pid, signal.SIGINT)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        if not self._log.closed:
            self._log.close()
        return self.proc.returncode

    def output(self):
        try:
            return self.log_path.read_text(errors="replace")
        except OSError:
            return ""


class CommandLog:
    """Incremental reader of the driver's JSON-lines command log (appended by every incarnation)."""

    def __init__(self, path):
        self.path = Path(path)
        self.offset = 0
        self.entries: list[Decision] = []  # in file order, so ascending .end
        self.bad_lines = 0
        self._rest = b""

    def size(self):
        try:
            return self.path.stat().st_size
        except OSError:
            return 0

    def read(self) -> list[Decision]:
        """Parse what was appended since the last call; returns the new decisions."""
        try:
            with open(self.path, "rb") as f:
                f.seek(self.offset)
                data = f.read()
        except OSError:
            return []
        new = []
        buf = self._rest + data
        pos = self.offset - len(self._rest)
        lines = buf.split(b"\n")
        self._rest = lines.pop()  # incomplete last line (or b"")
        for line in lines:
            pos += len(line) + 1
            if not line.strip():
                continue
            try:
                d = Decision.from_json(pos, json.loads(line))
            except (TypeError, ValueError):  # a line cut by kill -9
                self.bad_lines += 1
                continue
            new.append(d)
        self.offset += len(data)
        self.entries.extend(new)
        return new

    def since(self, offset: int) -> list[Decision]:
        """The decisions read so far whose line ends past byte ``offset``."""
        return self.entries[bisect.bisect_right(self.entries, offset, key=lambda d: d.end):]
