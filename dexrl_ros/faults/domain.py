"""An exclusive ROS_DOMAIN_ID for a campaign run: the same flock leases test/conftest.py uses
(/tmp/dexrl_ros_domains/<id>.lock, ids 1..101), so a campaign never shares a domain with a test
or another campaign on this machine."""

from __future__ import annotations

import fcntl
import os
import random
import tempfile

LOCK_DIR = os.path.join(tempfile.gettempdir(), "dexrl_ros_domains")


class DomainLease:
    def __init__(self):
        os.makedirs(LOCK_DIR, exist_ok=True)
        ids = list(range(1, 102))
        random.SystemRandom().shuffle(ids)
        for i in ids:
            fd = os.open(os.path.join(LOCK_DIR, f"{i}.lock"), os.O_CREAT | os.O_RDWR, 0o666)
            try:
                fcntl.flock(fd, fcntl.LOCK_EX | fcntl.LOCK_NB)
            except OSError:
                os.close(fd)
                continue
            self.domain, self._fd = i, fd
            return
        raise RuntimeError("all ROS_DOMAIN_IDs 1..101 are leased by other processes")

    def release(self):
        if self._fd is not None:
            fcntl.flock(self._fd, fcntl.LOCK_UN)
            os.close(self._fd)
            self._fd = None

    def __enter__(self):
        return self

    def __exit__(self, *exc):
        self.release()


def dds_env(domain: int, base=None) -> dict:
    """Environment of a campaign's node processes: its own domain, localhost-only discovery."""
    env = dict(os.environ if base is None else base)
    env["ROS_DOMAIN_ID"] = str(domain)
    env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.pop("ROS_STATIC_PEERS", None)
    env["PYTHONUNBUFFERED"] = "1"
    return env
