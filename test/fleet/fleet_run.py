"""Helpers of the multi-host fleet tests: start a fleet's parts on netns hosts the way the README
tells a user to (``dexrl launch config/fleet.yaml --only <part>`` on each host, its own working
directory, subnet discovery), and read what each host left on its own disk."""

from __future__ import annotations

import csv
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import yaml

ROOT = Path(__file__).resolve().parents[2]
BIN = Path(sys.executable).parent
FLEET = ROOT / "config" / "fleet.yaml"


def small_learning(path, spi, max_iterations, thesis_grid=False):
    """Chapter 4 made small for tests, as the fault campaign does: 3x3x2 x 2x2 features (unless
    ``thesis_grid``); ``max_iterations`` 0 keeps the config's cap."""
    sec = yaml.safe_load((ROOT / "config" / "learning.yaml").read_text())["stabilisation"]
    if not thesis_grid:
        sec["learner"]["state_grid"] = [3, 3, 2]
        sec["learner"]["action_grid"] = [2, 2]
    if max_iterations:
        sec["learner"]["max_iterations"] = max_iterations
    sec["samples_per_iteration"] = spi
    Path(path).write_text(yaml.safe_dump({"stabilisation": sec}))
    return Path(path)


def host_env(base, static_peers=None):
    """Discovery over the namespaces' subnet (multicast; nothing else is reachable from them), or
    with ``static_peers`` (addresses) unicast to those only, the README's two settings."""
    env = dict(base)
    env.pop("ROS_LOCALHOST_ONLY", None)
    env.pop("ROS_STATIC_PEERS", None)
    if static_peers:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
        env["ROS_STATIC_PEERS"] = ";".join(static_peers)
    else:
        env["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "SUBNET"
    env["PYTHONUNBUFFERED"] = "1"
    return env


class FleetRun:
    def __init__(self, lab, env, tmp_path, spi=300, max_iterations=3, stop_when_converged=True, hands=2,
                 thesis_grid=False, backend="kinematic"):
        self.lab, self.env = lab, env
        self.spi = spi
        self.backend = backend
        self.learning = small_learning(tmp_path / "learning.yaml", spi, max_iterations, thesis_grid)
        self.stop_when_converged = stop_when_converged
        self.learner_host = lab.add_host("learner")
        self.hands = {}
        self.n_hands = hands

    # -- starting parts ----------------------------------------------------------------------
    def start_learner(self):
        h = self.learner_host
        # the learner's config file is copied onto its host: no file is shared between hosts
        cfg = h.workdir / "learning.yaml"
        cfg.write_text(self.learning.read_text())
        sets = {"learning_config": cfg.name, "checkpoint": "ck.npz", "policy_out": "policy.json",
                "progress_csv": "progress.csv", "episodes_csv": "episodes.csv", "resume": "true",
                "stop_when_converged": "true" if self.stop_when_converged else "false"}
        cmd = [BIN / "dexrl", "launch", FLEET, "--hands", str(self.n_hands), "--only", "learner"]
        for k, v in sets.items():
            cmd += ["--set", f"learner:{k}:={v}"]
        return h.run(cmd, self.env, "launch.log")

    def start_hand(self, k):
        name = f"hand{k}"
        h = self.hands.get(name) or self.lab.add_host(name)
        self.hands[name] = h
        cmd = [BIN / "dexrl", "launch", FLEET, "--hands", str(max(k, self.n_hands)), "--only", name,
               "--set", f"hand_driver:backend:={self.backend}", "--set", "hand_driver:command_log:=driver.jsonl",
               "--set", f"policy_executor:samples_per_policy:={self.spi // self.n_hands}"]  # the share
        return h.run(cmd, self.env, "launch.log")

    # -- reading hosts' disks ----------------------------------------------------------------
    def progress(self):
        p = self.learner_host.workdir / "progress.csv"
        if not p.exists():
            return []
        return [r for r in csv.DictReader(p.read_text().splitlines())]

    def iterations(self):
        return max([int(r["iteration"]) for r in self.progress()], default=0)

    def used(self):
        """(time, key, hand, samples, current samples, iteration) of the learner's episodes.csv."""
        p = self.learner_host.workdir / "episodes.csv"
        if not p.exists():
            return []
        rows = p.read_text().splitlines()
        if rows and not rows[-1].endswith(tuple("0123456789")):
            rows = rows[:-1]  # a line being written
        return [(float(r["time"]), r["key"], r["hand"], int(r["samples"]), int(r["current_samples"]),
                 int(r["iteration"])) for r in csv.DictReader(rows) if r.get("iteration")]

    def bags(self, name):
        """{fleet key: finish time} of the finished episode bags on a hand's disk."""
        d = self.hands[name].workdir / "bags" / name / "episodes"
        out = {}
        for b in sorted(d.glob("episode_*")) if d.is_dir() else []:
            if (b / "metadata.yaml").is_file():
                out[f"{name}/episodes/{b.name}"] = (b / "metadata.yaml").stat().st_mtime
        return out

    def driver_log(self, name):
        p = self.hands[name].workdir / "driver.jsonl"
        return [json.loads(x) for x in p.read_text().splitlines() if x.strip()] if p.exists() else []

    def checkpoint(self):
        from dexrl_ros.training import LearnerSession

        return LearnerSession.load(self.learner_host.workdir / "ck.npz")

    def log(self, host):
        p = host.workdir / "launch.log"
        return p.read_text() if p.exists() else ""

    def logs(self):
        parts = [f"===== {self.learner_host.name}\n{self.log(self.learner_host)[-4000:]}"]
        parts += [f"===== {n}\n{self.log(h)[-3000:]}" for n, h in self.hands.items()]
        return "\n".join(parts)

    def wait(self, cond, timeout, what):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if cond():
                return
            time.sleep(0.25)
        if not cond():
            raise AssertionError(f"timed out after {timeout} s waiting for {what}\n{self.logs()}")

    def offline_policy(self, out):
        """`dexrl learn --bags <every hand host's bags> --order <the learner host's checkpoint>`."""
        bags = [str(h.workdir / "bags") for h in self.hands.values()]
        r = subprocess.run([str(BIN / "dexrl"), "learn", "--bags", *bags, "--config", str(self.learning),
                            "--order", str(self.learner_host.workdir / "ck.npz"), "--checkpoint", str(out) + ".npz",
                            "--policy-out", str(out)], capture_output=True, text=True, timeout=300,
                           env=dict(os.environ))
        assert r.returncode == 0, r.stdout + r.stderr
        return json.loads(Path(out).read_text()), r
