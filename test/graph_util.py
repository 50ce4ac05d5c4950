"""Helpers for topic-level integration tests: start real node processes, and a test-side rclpy
node that publishes, subscribes and calls services with timeouts."""

from __future__ import annotations

import os
import signal
import subprocess
import sys
import time
from pathlib import Path

from rclpy.executors import SingleThreadedExecutor
from rclpy.node import Node

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


class NodeProcess:
    """One node executable as a subprocess, with its output captured to a file."""

    def __init__(self, executable, env, tmp_path, params_file=None, params=None, ros_args=()):
        self.name = executable
        self.log_path = Path(tmp_path) / f"{executable}.{time.monotonic_ns()}.log"
        cmd = [str(BIN / executable), "--ros-args"]
        if params_file is not None:
            cmd += ["--params-file",
                    str(ROOT / "config" / params_file) if "/" not in str(params_file) else str(params_file)]
        for k, v in (params or {}).items():
            cmd += ["-p", f"{k}:={_fmt(v)}"]
        cmd += list(ros_args)
        self.cmd = cmd
        self._log = open(self.log_path, "w")
        # cwd: the test's own folder, so files a node writes at a relative default path (bags/...)
        # never land in the source tree or in another test's way
        self.proc = subprocess.Popen(cmd, env=env, cwd=tmp_path, stdout=self._log, stderr=subprocess.STDOUT,
                                     start_new_session=True)

    def alive(self):
        return self.proc.poll() is None

    def stop(self, sig=signal.SIGINT, timeout=10.0):
        if self.proc.poll() is None:
            os.killpg(self.proc.pid, sig)
            try:
                self.proc.wait(timeout)
            except subprocess.TimeoutExpired:
                os.killpg(self.proc.pid, signal.SIGKILL)
                self.proc.wait(5)
        self._log.close()
        return self.proc.returncode

    def kill(self):
        return self.stop(signal.SIGKILL)

    def output(self):
        self._log.flush()
        return self.log_path.read_text()


def _fmt(v):
    if isinstance(v, bool):
        return "true" if v else "false"
    if isinstance(v, (list, tuple)):
        return "[" + ",".join(_fmt(x) for x in v) + "]"
    if isinstance(v, str):
        return v if v else '""'
    return repr(v)


class Probe:
    """A test-side node with helpers to wait for conditions while spinning."""

    def __init__(self, context, name="probe"):
        self.node = Node(name, context=context)
        self.executor = SingleThreadedExecutor(context=context)
        self.executor.add_node(self.node)
        self.inbox = {}

    def subscribe(self, msg_type, topic, qos, keep=None):
        """Record (receive wall time, message) pairs of ``topic`` in a list, returned."""
        box = self.inbox.setdefault(topic, [])

        def cb(m):
            box.append((time.time(), m))  # wall clock: comparable with header stamps of other nodes
            if keep and len(box) > keep:
                del box[: len(box) - keep]

        self.node.create_subscription(msg_type, topic, cb, qos)
        return box

    def spin_for(self, seconds):
        end = time.monotonic() + seconds
        while time.monotonic() < end:
            self.executor.spin_once(timeout_sec=min(0.02, max(0.0, end - time.monotonic())))

    def wait_for(self, predicate, timeout, what="condition"):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if predicate():
                return True
            self.executor.spin_once(timeout_sec=0.02)
        if predicate():
            return True
        raise AssertionError(f"timed out after {timeout} s waiting for {what}")

    def call(self, srv_type, name, request, timeout=10.0):
        client = self.node.create_client(srv_type, name)
        self.wait_for(client.service_is_ready, timeout, f"service {name}")
        fut = client.call_async(request)
        self.wait_for(fut.done, timeout, f"reply of {name}")
        return fut.result()

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
