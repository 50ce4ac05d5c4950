"""Crash-safe small files (no ROS): one atomic write used by every node that keeps state on disk.

``write_atomic`` writes to a temporary file in the same folder, fsyncs it, renames it over the
target and fsyncs the folder, so a reader (or a node restarted after ``kill -9`` or a power cut)
sees either the old file or the new one, never a half-written file.

:class:`EpisodeIdRecord` is the policy executor's record of the last episode id it started, so that
a restarted executor never starts an id again (a reused id would make the collector write a
second bag for it and the learner see two episodes under one key).
"""

from __future__ import annotations

import json
import os
import tempfile
from pathlib import Path


def write_atomic(path, data: bytes) -> Path:
    """Replace ``path`` by ``data`` atomically (creating its folder)."""
    path = Path(path)
    path.parent.mkdir(parents=True, exist_ok=True)
    fd, tmp = tempfile.mkstemp(prefix="." + path.name + ".", suffix=".tmp", dir=path.parent)
    try:
        with os.fdopen(fd, "wb") as f:
            f.write(data)
            f.flush()
            os.fsync(f.fileno())
        os.replace(tmp, path)
        dir_fd = os.open(path.parent, os.O_RDONLY)
        try:
            os.fsync(dir_fd)
        finally:
            os.close(dir_fd)
    except BaseException:
        if os.path.exists(tmp):
            os.unlink(tmp)
        raise
    return path


def write_json_atomic(path, obj) -> Path:
    return write_atomic(path, (json.dumps(obj, indent=1) + "\n").encode())


class EpisodeIdError(ValueError):
    """The episode-id record exists but cannot be used; the message names the file and the fault."""


class EpisodeIdRecord:
    """The last episode id started, kept in a small JSON file ``{"last_episode_id": N}``.

    ``path`` None or "" keeps nothing (ids restart at 1 with every process). ``last`` is 0 when
    the file does not exist yet. A file that exists but is not such a record raises
    :class:`EpisodeIdError` instead of silently restarting the ids.
    """

    MAX_ID = 2**32 - 1  # the messages' episode_id is uint32

    def __init__(self, path):
        self.path = Path(path) if path else None
        self.last = self._read()

    def _read(self) -> int:
        if self.path is None or not self.path.exists():
            return 0
        try:
            d = json.loads(self.path.read_text())
        except (OSError, UnicodeDecodeError, json.JSONDecodeError) as exc:
            raise EpisodeIdError(f"episode-id record {self.path} is unreadable ({exc}); "
                                 "delete it to start the episode ids again at 1") from None
        v = d.get("last_episode_id") if isinstance(d, dict) else None
        if not isinstance(v, int) or isinstance(v, bool) or not 0 <= v <= self.MAX_ID:
            raise EpisodeIdError(f"episode-id record {self.path}: 'last_episode_id' must be an integer in "
                                 f"0..{self.MAX_ID}, got {v!r}; delete the file to start the ids again at 1")
        return v

    def store(self, episode_id: int) -> None:
        """Record ``episode_id`` as started (before any sample of it is published)."""
        episode_id = int(episode_id)
        if not 0 <= episode_id <= self.MAX_ID:
            raise EpisodeIdError(f"episode id {episode_id} does not fit the messages' uint32")
        self.last = max(self.last, episode_id)
        if self.path is not None:
            write_json_atomic(self.path, {"last_episode_id": self.last})
