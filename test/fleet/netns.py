"""Real hosts for fleet tests: Linux network namespaces made by the test itself.

A :class:`Lab` is a 'switch' namespace holding a bridge, and hosts -- one namespace each -- plugged
into it by a veth pair (``eth0`` in the host, ``p<k>`` on the switch; both ends are created
directly inside their namespaces, so nothing is added to the machine's own namespace). Hosts get
10.<x>.0.<k>/24 on eth0, loopback up, and a multicast route (DDS discovery over the subnet).
Traffic therefore stays inside these namespaces and their loopbacks. :meth:`Lab.link` takes a
host's cable out of the switch (the host's own interface stays up, so its nodes keep talking to
each other over their own address, as on a real machine whose cable is pulled).

Names are unique per run (``dxfl<pid>x<random>``); :meth:`Lab.close` kills every process left in
the namespaces and deletes them (the veths and the bridge go with them) -- the fixture calls it
also when a test fails, and :func:`sweep` removes what a killed test run left behind.
"""

from __future__ import annotations

import os
import secrets
import signal
import subprocess
import time
from pathlib import Path

PREFIX = "dxfl"


def _ip(*args, check=True):
    r = subprocess.run(["ip", *args], capture_output=True, text=True, timeout=20)
    if check and r.returncode != 0:
        raise RuntimeError(f"ip {' '.join(args)}: {r.stderr.strip() or r.stdout.strip()}")
    return r


def available() -> str:
    """'' when this process can make network namespaces, else why not."""
    if os.geteuid() != 0:
        return "network namespaces need root (CI runs as root)"
    try:
        r = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=10)
    except FileNotFoundError:
        return "the 'ip' command (iproute2) is not installed"
    if r.returncode != 0:
        return f"'ip netns' does not work here: {r.stderr.strip()}"
    name = f"{PREFIX}{os.getpid()}probe{secrets.token_hex(2)}"
    r = subprocess.run(["ip", "netns", "add", name], capture_output=True, text=True, timeout=10)
    if r.returncode != 0:
        return f"cannot create a network namespace: {r.stderr.strip()}"
    subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=10)
    return ""


def sweep():
    """Delete namespaces of earlier test runs whose process is gone (a run killed with -9)."""
    r = subprocess.run(["ip", "netns", "list"], capture_output=True, text=True, timeout=10)
    for line in r.stdout.splitlines():
        name = line.split()[0] if line.split() else ""
        if not name.startswith(PREFIX):
            continue
        pid = name[len(PREFIX):].split("x", 1)[0].split("probe", 1)[0]
        if pid.isdigit() and not Path(f"/proc/{pid}").exists():
            _kill_all(name)
            subprocess.run(["ip", "netns", "del", name], capture_output=True, timeout=10)


def _pids(ns):
    r = subprocess.run(["ip", "netns", "pids", ns], capture_output=True, text=True, timeout=10)
    return [int(x) for x in r.stdout.split() if x.isdigit()]


def _kill_all(ns, sig=signal.SIGKILL):
    for pid in _pids(ns):
        try:
            os.kill(pid, sig)
        except ProcessLookupError:
            pass


class Host:
    def __init__(self, lab, name, index, workdir):
        self.lab, self.name, self.index = lab, name, index
        self.ns = f"{lab.prefix}{name}"
        self.port = f"p{index}"
        self.ip = f"{lab.subnet}.{index}"
        self.workdir = Path(workdir)
        self.workdir.mkdir(parents=True, exist_ok=True)
        self.procs = []

    def run(self, cmd, env, log_name):
        """Start ``cmd`` inside this host (its own working directory), output to a log file there."""
        log = open(self.workdir / log_name, "a")
        p = subprocess.Popen(["ip", "netns", "exec", self.ns, *map(str, cmd)], env=env, cwd=self.workdir,
                             stdout=log, stderr=subprocess.STDOUT, start_new_session=True)
        p.log_path = self.workdir / log_name
        p.log_file = log
        self.procs.append(p)
        return p

    def pids(self):
        return _pids(self.ns)

    def kill(self, sig=signal.SIGKILL):
        """Every process of the host at once (a host crash with -9)."""
        _kill_all(self.ns, sig)
        for p in self.procs:
            try:
                p.wait(10)
            except subprocess.TimeoutExpired:
                pass
            p.log_file.close()

    def stop(self, timeout=20.0):
        """Ctrl-C to what the test started here, then -9 to whatever is left."""
        for p in self.procs:
            if p.poll() is None:
                try:
                    os.killpg(p.pid, signal.SIGINT)
                except ProcessLookupError:
                    pass
        end = time.monotonic() + timeout
        while time.monotonic() < end and any(p.poll() is None for p in self.procs):
            time.sleep(0.1)
        self.kill()


class Lab:
    def __init__(self, root):
        self.prefix = f"{PREFIX}{os.getpid()}x{secrets.token_hex(2)}"
        self.subnet = f"10.{200 + secrets.randbelow(50)}.0"
        self.root = Path(root)
        self.hosts = {}
        self.switch = f"{self.prefix}sw"
        self._made = []
        try:
            _ip("netns", "add", self.switch)
            self._made.append(self.switch)
            _ip("-n", self.switch, "link", "set", "lo", "up")
            _ip("-n", self.switch, "link", "add", "br0", "type", "bridge")
            _ip("-n", self.switch, "link", "set", "br0", "up")
        except BaseException:
            self.close()
            raise

    def add_host(self, name) -> Host:
        h = Host(self, name, len(self.hosts) + 1, self.root / name)
        _ip("netns", "add", h.ns)
        self._made.append(h.ns)
        self.hosts[name] = h
        _ip("link", "add", "name", "eth0", "netns", h.ns, "type", "veth", "peer", "name", h.port, "netns", self.switch)
        _ip("-n", self.switch, "link", "set", h.port, "master", "br0")
        _ip("-n", self.switch, "link", "set", h.port, "up")
        _ip("-n", h.ns, "link", "set", "lo", "up")
        _ip("-n", h.ns, "addr", "add", f"{h.ip}/24", "dev", "eth0")
        _ip("-n", h.ns, "link", "set", "eth0", "up")
        _ip("-n", h.ns, "route", "add", "224.0.0.0/4", "dev", "eth0")
        return h

    def link(self, host: Host, up: bool):
        """Plug the host's cable into the switch (up) or pull it (down)."""
        _ip("-n", self.switch, "link", "set", host.port, "up" if up else "down")

    def close(self):
        for h in self.hosts.values():
            try:
                h.kill()
            except Exception:
                pass
        for ns in reversed(self._made):
            _kill_all(ns)
            _ip("netns", "del", ns, check=False)
        self._made.clear()

    def leftovers(self):
        r = _ip("netns", "list", check=False)
        return [line.split()[0] for line in r.stdout.splitlines() if line.startswith(self.prefix)]
