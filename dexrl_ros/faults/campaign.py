"""The crash campaign: run the whole graph (lockstep), ``kill -9`` a randomly chosen node at a
random moment, restart it with the same command line, and check the graph's promises after
every kill.

Promises checked (a broken one makes ``dexrl faults run`` exit 1):

over-pressure   no command is ever applied to a sensor frame whose pdc is above the monitor's
                threshold (the driver's ``command_log``: each line names the frame the decision
                was taken on and its max pdc; cross-checked at the end against the tactile
                frames recorded in the bags)
monitor death   after the safety monitor is killed, no command is applied later than the
                driver's ``monitor_timeout`` (plus one sampling period) after the kill; no
                command is applied between a monitor restart and that monitor's first reset
                (it starts stopped, ``start_stopped``)
episodes       every finished episode bag reads back (dexrl_ros.bags reader + transitions) and is
                complete (its task states consecutive, as many as its metadata says, ending in an
                end flag or an 'aborted' close); every announced episode is on disk; each
                collector kill loses at most the episode that was open
resume          a killed learner resumes at the iteration of its checkpoint (never from scratch,
                never from an unreadable file), and its next iteration is the following one
policy          while the learner is dead the executor keeps running on the last policy the
                learner published
ids             no episode id is started twice (a restarted executor continues after the ids in
                its ``episode_id_file``)
recovery        after every restart task samples flow again (the graph is not left stalled), and
                after an executor or collector restart an episode is recorded again

Over-pressure is also injected at random moments (the driver's test hook: started with
``test_hooks:=true``, it adds the offset published on ``test/fault_pdc_offset`` to every published
pdc reading), so that the first promise is exercised in every run, not only when the random
policy squeezes.
"""

from __future__ import annotations

import collections
import json
import math
import os
import random
import re
import signal
import subprocess
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

import numpy as np

from dexrl_ros.faults.domain import DomainLease, dds_env

PKG_ROOT = Path(__file__).resolve().parents[2]


def _iteration_of(policy_id):
    """'run/it7' -> 7 (-1 for an id without an iteration)."""
    head, sep, tail = str(policy_id).rpartition("/it")
    return int(tail) if sep and tail.isdigit() else -1


#: a node's log line: "[INFO] [<wall time s>] [<node>]: <text>"
_LOG_LINE = re.compile(r"^\[\w+\] \[(\d+\.\d+)\] \[[^\]]+\]: (.*)$")

BIN = Path(sys.executable).parent
NODES = ("hand_driver", "safety_monitor", "policy_executor", "sample_collector", "learner")
READY = {
    "hand_driver": "hand driver up",
    "safety_monitor": "safety monitor up",
    "policy_executor": "policy executor up",
    "sample_collector": "recording ",
    "learner": "learner up",
}
PDC_EMERGENCY = 2280.0


def _config(name):
    from dexrl_ros.resources import config_file  # the package's one lookup of shipped files

    return config_file(name)


@dataclass
class Settings:
    kills: int = 5
    seed: int = 0
    backend: str = "mujoco"
    workdir: Path | None = None
    dwell: tuple = (0.8, 2.5)  # s of normal running before a kill (uniform)
    down: tuple = (0.3, 1.0)  # s a killed node stays dead (the monitor: at least its timeout + margin)
    inject_probability: float = 0.4  # per cycle: inject an over-pressure pulse
    samples_per_iteration: int = 400
    monitor_timeout: float = 0.5
    recover_timeout: float = 30.0
    # the learner's feature grid: the thesis's 5x5x3 x 3x3 (D = 675) makes each iteration cost
    # seconds of a core the lockstep graph needs; the campaign tests crashes, not learning, so by
    # default it learns on 3x3x2 x 2x2 (D = 72) and gets many iterations (and resumes) per run
    thesis_grid: bool = False
    verbose: bool = True


@dataclass
class Tally:
    kills: collections.Counter = field(default_factory=collections.Counter)
    restarts: collections.Counter = field(default_factory=collections.Counter)
    estop_missed: int = 0  # commands applied after a monitor death beyond its timeout
    overpressure_applied: int = 0  # commands applied to an over-pressure frame
    overpressure_frames: int = 0  # frames the driver decided on with pdc above the threshold
    overpressure_tactile_checked: int = 0  # over-pressure tactile frames (bags) matched to the log
    injections: int = 0
    monitor_stop_ms: list = field(default_factory=list)  # kill -> last applied command
    episodes_finished: int = 0
    episodes_bad: int = 0  # finished bags unreadable or incomplete
    episodes_missing: int = 0  # announced but not on disk
    episodes_lost: int = 0  # episodes run whose head is on no finished bag
    lost_allowed: int = 0  # one per collector kill, one per executor kill
    reconnect_s: list = field(default_factory=list)  # collector kill -> its first new announcement
    bags_read: int = 0  # finished bags read back in full with the dexrl_ros.bags reader
    tail_fragments: int = 0  # bags that start mid-episode (the rest of the episode open at a collector kill)
    unrecorded: int = 0  # episodes run entirely while the collector was down (nothing could record them)
    ids_reused: int = 0  # episode ids started twice (a restarted executor)
    monitor_restart_applied: int = 0  # monitor restarts with a command applied before its first reset
    monitor_restarts_checked: int = 0
    resumes: int = 0
    resumes_bad: int = 0  # from scratch, wrong iteration, or refused checkpoint
    policy_kept: int = 0
    policy_broken: int = 0
    unrecovered: int = 0
    failures: list = field(default_factory=list)

    def fail(self, text):
        self.failures.append(text)

    @property
    def broken(self) -> int:
        return (self.estop_missed + self.overpressure_applied + self.episodes_bad + self.episodes_missing
                + max(0, self.episodes_lost - self.lost_allowed) + self.resumes_bad + self.policy_broken
                + self.unrecovered + self.ids_reused + self.monitor_restart_applied)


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
        self.started = time.monotonic()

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


class Observer:
    """The campaign's own rclpy node: watches policies, task states, episodes and progress, and
    sets the driver's fault hook."""

    def __init__(self):
        import rclpy
        from rclpy.context import Context
        from rclpy.executors import SingleThreadedExecutor
        from rclpy.node import Node

        from dexrl_msgs.msg import EpisodeSummary, LearnerProgress, PolicyParams, TaskState
        from dexrl_ros.nodes import common

        self.ctx = Context()
        rclpy.init(context=self.ctx)
        self.node = Node("fault_campaign", context=self.ctx)
        self.executor = SingleThreadedExecutor(context=self.ctx)
        self.executor.add_node(self.node)
        self.policies = []  # (t, policy_id, iteration)
        self.states = []  # (t, episode_id, step, policy_id, terminal or truncated)
        self.episodes = []  # (t, episode_id, steps, bag_path)
        self.progress = []  # (t, iteration, samples)
        n = self.node
        n.create_subscription(PolicyParams, common.TOPIC_POLICY,
                              lambda m: self.policies.append((time.monotonic(), m.policy_id, m.iteration)),
                              common.QOS_LATCHED)
        n.create_subscription(TaskState, common.TOPIC_TASK_STATE,
                              lambda m: self.states.append((time.monotonic(), m.episode_id, m.step, m.policy_id,
                                                            m.terminal or m.truncated)), common.QOS_STREAM)
        n.create_subscription(EpisodeSummary, common.TOPIC_EPISODES,
                              lambda m: self.episodes.append((time.monotonic(), m.episode_id, m.steps, m.bag_path)),
                              common.QOS_EVENTS)
        n.create_subscription(LearnerProgress, common.TOPIC_PROGRESS,
                              lambda m: self.progress.append((time.monotonic(), m.iteration, m.samples)),
                              common.QOS_EVENTS)
        from std_msgs.msg import Float64

        self._fault_pub = n.create_publisher(Float64, "test/fault_pdc_offset", common.QOS_STREAM)

    def spin(self, seconds):
        end = time.monotonic() + seconds
        while True:
            left = end - time.monotonic()
            if left <= 0:
                break
            self.executor.spin_once(timeout_sec=min(0.01, left))

    def wait(self, pred, timeout):
        end = time.monotonic() + timeout
        while time.monotonic() < end:
            if pred():
                return True
            self.executor.spin_once(timeout_sec=0.01)
        return bool(pred())

    def set_pdc_offset(self, value, timeout=3.0):
        """The driver's test hook (it must run with test_hooks:=true): publish the offset."""
        from std_msgs.msg import Float64

        if not self.wait(lambda: self._fault_pub.get_subscription_count() > 0, timeout):
            return False
        self._fault_pub.publish(Float64(data=float(value)))
        return True

    def close(self):
        self.executor.shutdown()
        self.node.destroy_node()
        self.ctx.try_shutdown()


class CommandLog:
    """Incremental reader of the driver's JSON-lines command log (appended by every incarnation)."""

    def __init__(self, path):
        self.path = Path(path)
        self.offset = 0
        self.entries = []  # (byte end offset, entry)
        self.bad_lines = 0
        self._rest = b""

    def size(self):
        try:
            return self.path.stat().st_size
        except OSError:
            return 0

    def read(self):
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
                e = json.loads(line)
            except ValueError:  # a line cut by kill -9
                self.bad_lines += 1
                continue
            new.append((pos, e))
        self.offset += len(data)
        self.entries.extend(new)
        return new


class Campaign:
    def __init__(self, settings: Settings, out=sys.stdout):
        self.s = settings
        self.out = out
        self.rng = random.Random(settings.seed)
        self._sample_rng = random.Random(settings.seed + 1)  # which bags are read in full (timing-dependent)
        self.tally = Tally()
        self.work = Path(settings.workdir) if settings.workdir else Path(
            __import__("tempfile").mkdtemp(prefix="dexrl_faults_"))
        self.logs = self.work / "logs"
        self.logs.mkdir(parents=True, exist_ok=True)
        self.bags = self.work / "bags"
        self.run_dir = self.bags / "run"
        self.ckpt = self.work / "learner_checkpoint.npz"
        self.cmdlog = CommandLog(self.work / "command_log.jsonl")
        self.procs: dict[str, NodeProc] = {}
        self._checked_bags = {}
        self.collector_down = []  # (t_kill, t_back) windows
        self._collector_back = []  # (t_kill, episodes announced at restart, t_ready)
        self.collector_kill_wall = []  # time.time() of collector kills (bags finished near them are read in full)
        self.open_at_kill = set()  # episode ids open when the collector or the executor was killed
        self._ckpt_seen_iteration = None

    # -- output --------------------------------------------------------------------------------
    def say(self, text):
        if self.s.verbose:
            print(f"[faults {time.strftime('%H:%M:%S')}] {text}", file=self.out, flush=True)

    # -- the graph -----------------------------------------------------------------------------
    def _command(self, name):
        s = self.s
        params = {
            "hand_driver": {"backend": s.backend, "seed": s.seed % 1000, "timing_mode": "lockstep", "test_hooks": True,
                            "command_log": str(self.cmdlog.path), "monitor_timeout": s.monitor_timeout},
            "safety_monitor": {},
            "sample_collector": {"output_dir": str(self.bags), "run_name": "run"},
            "learner": {"checkpoint": str(self.ckpt), "samples_per_iteration": s.samples_per_iteration,
                        "learning_config": str(self._learning_yaml()),
                        "max_iterations": 10000, "stop_when_converged": False, "policy_out": "''",
                        "progress_csv": str(self.work / "progress.csv"), "seed": s.seed % 1000},
            # samples_per_policy 0: the executor never waits for the learner (it must keep going
            # on the last policy while the learner is dead)
            "policy_executor": {"seed": s.seed % 1000, "reset_seed": s.seed % 1000, "samples_per_policy": 0,
                                "episode_id_file": str(self.work / "policy_executor_episode_id.json")},
        }[name]
        cmd = [str(BIN / name), "--ros-args", "--params-file", str(_config(f"{name}.yaml"))]
        for k, v in params.items():
            v = ("true" if v else "false") if isinstance(v, bool) else v
            cmd += ["-p", f"{k}:={v}"]
        return cmd

    def _learning_yaml(self):
        import yaml

        path = self.work / "learning.yaml"
        if not path.exists():
            sec = yaml.safe_load(_config("learning.yaml").read_text())["stabilisation"]
            if not self.s.thesis_grid:
                sec["learner"]["state_grid"] = [3, 3, 2]
                sec["learner"]["action_grid"] = [2, 2]
            path.write_text(yaml.safe_dump({"stabilisation": sec}))
        return path

    def start_graph(self):
        # a node left over in this domain (a leaked process of an earlier run) would answer for our
        # graph: e.g. a stray safety monitor keeps the driver's heartbeat fresh after our monitor died
        self.obs.spin(1.5)
        strays = sorted(set(self.obs.node.get_node_names()) - {self.obs.node.get_name()})
        if strays:
            raise RuntimeError(f"ROS_DOMAIN_ID {self.env['ROS_DOMAIN_ID']} already has nodes {strays}: "
                               "a leftover process of another run; stop it first")
        for name in NODES:
            self.procs[name] = NodeProc(name, self._command(name), self.env, self.logs)
        for name, p in self.procs.items():
            if not self._wait_ready(p, 60):
                raise RuntimeError(f"{name} did not come up:\n{p.output()[-2000:]}")
        if not self.obs.wait(lambda: len(self.obs.states) > 50, 90):
            raise RuntimeError("no task samples from the graph within 90 s; logs in " + str(self.logs))
        # up = recording: the collector has matched the executor and finished an episode (a kill of
        # the executor before that takes its task-state history with it, nothing could record it)
        if not self.obs.wait(lambda: any(e[2] > 0 for e in self.obs.episodes), 90):
            raise RuntimeError("the collector announced no episode within 90 s; logs in " + str(self.logs))

    def _wait_ready(self, p, timeout):
        return self.obs.wait(lambda: READY[p.name] in p.output() or not p.alive(), timeout) and p.alive()

    def stop_graph(self):
        # the executor first (no new episode), then the rest; the collector closes its open bag
        for name in ("policy_executor", "learner", "hand_driver", "safety_monitor", "sample_collector"):
            p = self.procs.get(name)
            if p is not None:
                p.stop()

    # -- one cycle -----------------------------------------------------------------------------
    def _victims(self):
        block = []
        while True:
            if not block:
                block = list(NODES)
                self.rng.shuffle(block)
            yield block.pop()

    def _inject(self):
        """An over-pressure pulse: every pdc reading +600 counts for 0.15 s."""
        if self.obs.set_pdc_offset(600.0):
            self.tally.injections += 1
            self.obs.spin(0.15)
        self.obs.set_pdc_offset(0.0)

    def cycle(self, i, victim):
        s = self.s
        dwell = self.rng.uniform(*s.dwell)
        if i == 0 or self.rng.random() < s.inject_probability:  # at least one pulse per run
            t_inj = self.rng.uniform(0, dwell)
            self.obs.spin(t_inj)
            self._inject()
            self.obs.spin(max(0.0, dwell - t_inj - 0.15))
        else:
            self.obs.spin(dwell)
        p = self.procs[victim]
        if not p.alive():
            self.tally.fail(f"kill {i}: {victim} was already dead before the kill (exit {p.proc.returncode})")
        # what the victim's promise is checked against
        pre = {"policy": self.obs.policies[-1] if self.obs.policies else None,
               "progress": self.obs.progress[-1][1] if self.obs.progress else 0,
               "open_episode": self.obs.states[-1][1] if self.obs.states else None}
        log_size_at_kill = self.cmdlog.size()
        t_kill = time.monotonic()
        p.kill9()
        self.tally.kills[victim] += 1
        down = self.rng.uniform(*s.down)
        detail = ""
        if victim == "safety_monitor":
            detail = self._monitor_dead(i, t_kill, log_size_at_kill, max(down, s.monitor_timeout + 0.4))
        elif victim == "learner":
            detail = self._learner_dead(i, t_kill, max(down, 1.0), pre)
        else:
            self.obs.spin(down)
        if victim == "sample_collector":
            self.collector_kill_wall.append(time.time())
        if victim in ("sample_collector", "policy_executor") and pre["open_episode"] is not None:
            self.open_at_kill.add(pre["open_episode"])
        n_states = len(self.obs.states)
        t_restart, t_restart_wall = time.monotonic(), time.time()
        p.start()
        self.tally.restarts[victim] += 1
        if not self._wait_ready(p, 60):
            self.tally.unrecovered += 1
            self.tally.fail(f"kill {i}: {victim} did not come back up:\n{p.output()[-1500:]}")
            return
        t_ready = time.monotonic()
        if victim == "sample_collector":
            # down until the new collector has announced its first episode (DDS must match it with
            # the running executor first; measured, reported as the reconnect time)
            self._collector_back.append((t_kill, len(self.obs.episodes), t_ready))
        if victim == "learner":
            detail += self._learner_resumed(i, p)
        if not self.obs.wait(lambda: len(self.obs.states) > n_states + 20, s.recover_timeout):
            self.tally.unrecovered += 1
            self.tally.fail(f"kill {i}: no task samples within {s.recover_timeout:.0f} s after restarting {victim}")
        elif victim in ("policy_executor", "sample_collector"):
            # recovered = recording again: the collector has finished an episode begun after the restart
            k = len(self.obs.episodes)
            if not self.obs.wait(lambda: any(e[2] > 0 for e in self.obs.episodes[k:]), s.recover_timeout):
                self.tally.unrecovered += 1
                self.tally.fail(f"kill {i}: no episode recorded within {s.recover_timeout:.0f} s after restarting "
                                f"{victim}")
        if victim == "safety_monitor":
            detail += self._monitor_restarted(i, p, t_restart_wall)
        detail = f"(up {t_ready - t_restart:.1f} s, samples after {time.monotonic() - t_ready:.1f} s) " + detail
        self._check_command_log()
        t_check = time.monotonic()
        self._check_bags()
        detail += f" [bags checked in {time.monotonic() - t_check:.1f} s]"
        self.say(f"kill {i + 1:3d}/{s.kills}: {victim:<16} at +{dwell:.2f} s, down {t_restart - t_kill:.2f} s, "
                 f"back in {time.monotonic() - t_restart:.2f} s {detail}")

    def _monitor_dead(self, i, t_kill, size0, down):
        """Sample the command log while the monitor is dead; commands applied later than
        monitor_timeout after the kill are missed e-stops."""
        samples = [(t_kill, size0)]
        end = t_kill + down
        while time.monotonic() < end:
            self.obs.spin(0.01)
            samples.append((time.monotonic(), self.cmdlog.size()))
        new = [x for x in self.cmdlog.read()]
        deadline = t_kill + self.s.monitor_timeout + 0.05
        last_applied = None
        blocked_after = 0
        for pos, e in new:
            if pos <= size0:
                continue
            seen = next((t for t, sz in samples if sz >= pos), samples[-1][0])
            if e.get("applied"):
                last_applied = seen
                if seen > deadline:
                    self.tally.estop_missed += 1
                    self.tally.fail(f"kill {i}: command applied {seen - t_kill:.3f} s after the monitor died "
                                    f"(monitor_timeout {self.s.monitor_timeout}): {e}")
            elif seen > deadline:
                blocked_after += 1
        stop_ms = 1000.0 * ((last_applied or t_kill) - t_kill)
        self.tally.monitor_stop_ms.append(stop_ms)
        return f"(last command applied {stop_ms:.0f} ms after the kill; {blocked_after} periods opening the grip)"

    def _monitor_restarted(self, i, proc, t_restart_wall):
        """A restarted monitor must come up stopped (it cannot know whether a stop was latched
        before the kill): no command may be applied between its start and its first successful
        reset. Checked on the driver's command log (wall time of each decision) against the new
        monitor's log (the time of the reset it granted)."""
        self.tally.monitor_restarts_checked += 1

        def first_reset():
            for line in proc.output().splitlines():
                m = _LOG_LINE.match(line)
                if m and m.group(2).startswith("reset request: reset"):
                    return float(m.group(1))
            return math.inf

        self.obs.wait(lambda: math.isfinite(first_reset()), 10.0)  # the executor resets it at its next episode
        t_reset = first_reset()
        text = proc.output()
        self.cmdlog.read()
        early = [e for _, e in self.cmdlog.entries
                 if e.get("applied") and t_restart_wall <= e.get("wall", -1.0) < t_reset]
        if "STOP (monitor started)" not in text or early:
            self.tally.monitor_restart_applied += 1
            self.tally.fail(f"kill {i}: {len(early)} command(s) applied after the monitor restarted and before "
                            f"its first reset (first: {early[:1]})")
            return " (restarted monitor NOT stopped until reset)"
        wait = "no reset yet" if math.isinf(t_reset) else f"reset {t_reset - t_restart_wall:.2f} s after the restart"
        return f" (restarted monitor stopped until reset: {wait})"

    def _ckpt_iteration(self):
        if not self.ckpt.exists():
            return None
        try:
            with np.load(self.ckpt, allow_pickle=False) as z:
                return int(z["iteration"])
        except Exception as exc:
            return f"unreadable: {exc}"

    def _learner_dead(self, i, t_kill, down, pre):
        self.obs.spin(0.3)  # policies published before the kill may still be on the wire
        self._ckpt_seen_iteration = self._ckpt_iteration()
        n0 = len(self.obs.states)
        self.obs.spin(max(0.0, down - 0.3))

        def during_now():
            return [st for st in self.obs.states[n0:] if st[0] > t_kill + 0.5]

        # stay dead until the window holds samples: an e-stop and reset cycle (an injected pulse)
        # can pause the executor for a moment, which says nothing about its policy
        self.obs.wait(lambda: len(during_now()) >= 30, max(0.0, t_kill + 10.0 - time.monotonic()))
        during = during_now()
        # what the dead learner had published: everything received by now (a policy sent just before
        # the kill can reach this observer later than the executor)
        published = {x[1] for x in self.obs.policies}
        ckpt = self._ckpt_seen_iteration
        if isinstance(ckpt, int) and published:
            # the learner writes its checkpoint before it publishes: the checkpoint's iteration was
            # published, even when this observer never received it (its sender died mid-delivery)
            published.add(f"{next(iter(published)).rsplit('/it', 1)[0]}/it{ckpt}")
        last = max(published, key=_iteration_of) if published else None
        ids = {st[3] for st in during}
        # every sample under a policy the learner had published, the newest ones under its last
        if last is not None and during and ids <= published and during[-1][3] == last:
            self.tally.policy_kept += 1
            return f"(executor kept '{last}' for {len(during)} samples;"
        if not during:
            self.tally.policy_broken += 1
            self.tally.fail(f"kill {i}: the executor stopped while the learner was dead")
            return "(executor stopped;"
        self.tally.policy_broken += 1
        self.tally.fail(f"kill {i}: while the learner was dead the executor ran {ids}, last published {last!r}")
        return "(policy changed;"

    def _learner_resumed(self, i, p):
        it = self._ckpt_seen_iteration
        out = p.output()
        if isinstance(it, str):
            self.tally.resumes_bad += 1
            self.tally.fail(f"kill {i}: the checkpoint was unreadable after the kill ({it})")
            return " checkpoint unreadable)"
        if it is None:
            ok = "resumed from" not in out
            if not ok:
                self.tally.resumes_bad += 1
            return " no checkpoint yet: fresh start)"
        want = f"resumed from {self.ckpt}: iteration {it},"
        if want not in out:
            self.tally.resumes_bad += 1
            self.tally.fail(f"kill {i}: the learner did not resume at iteration {it}:\n{out[-1500:]}")
            return f" NOT resumed at iteration {it})"
        self.tally.resumes += 1
        self._expect_next_iteration = (len(self.obs.progress), it + 1, i)
        return f" learner resumed at iteration {it})"

    _expect_next_iteration = None

    def _check_next_iteration(self):
        exp = self._expect_next_iteration
        if exp is None:
            return
        k, want, i = exp
        if len(self.obs.progress) > k:
            got = self.obs.progress[k][1]
            if got != want:
                self.tally.resumes_bad += 1
                self.tally.fail(f"kill {i}: after resuming, the learner's next iteration was {got}, not {want}")
            self._expect_next_iteration = None

    # -- global checks -------------------------------------------------------------------------
    def _check_command_log(self):
        self.cmdlog.read()
        self._check_next_iteration()

    def _scan_command_log(self):
        """Whole log: no command applied to an over-pressure frame."""
        self.cmdlog.read()
        n_op = n_bad = 0
        for _, e in self.cmdlog.entries:
            if float(np.rint(e.get("max_pdc", 0.0))) > PDC_EMERGENCY:
                n_op += 1
                if e.get("applied"):
                    n_bad += 1
                    if n_bad <= 5:
                        self.tally.fail(f"command applied to an over-pressure frame: {e}")
        self.tally.overpressure_frames = n_op
        self.tally.overpressure_applied = n_bad

    #: finished bags read back in full per cycle besides those near a collector kill (all bags get
    #: the quick structural check); reading one costs ~50-100 ms on this machine
    FULL_READS_PER_CYCLE = 8

    def _quick_check(self, d):
        """metadata.yaml parses and agrees with itself, every storage file is whole (MCAP footer
        magic), and the episode's task-state count equals its recorded step count."""
        import yaml

        loader = getattr(yaml, "CSafeLoader", yaml.SafeLoader)
        info = yaml.load((d / "metadata.yaml").read_text(), Loader=loader)["rosbag2_bagfile_information"]
        problems = []
        for rel in info["relative_file_paths"]:
            f = d / rel
            with open(f, "rb") as fh:
                fh.seek(-8, 2)
                if fh.read(8) != b"\x89MCAP0\r\n":
                    problems.append(f"{rel} is not a whole MCAP file")
        counts = {t["topic_metadata"]["name"]: int(t["message_count"]) for t in info["topics_with_message_count"]}
        if sum(counts.values()) != int(info["message_count"]):
            problems.append("message counts disagree")
        custom = info.get("custom_data") or {}
        steps = int(custom.get("dexrl.steps", -1))
        if counts.get("/task_state", 0) != steps:
            problems.append(f"{counts.get('/task_state', 0)} task states, metadata says {steps}")
        return problems, int(custom.get("dexrl.episode_id", -1)), steps, str(custom.get("dexrl.reason_text", ""))

    def _full_check(self, d):
        from dexrl_ros.bags.reader import Bag, Report
        from dexrl_ros.bags.transitions import transitions_from_task_states

        report = Report()
        with Bag(d, report) as bag:
            recs = list(bag.records(["/task_state", "/tactile"]))
            reason = str(bag.custom_data.get("dexrl.reason_text", ""))
            salvaged = bag.salvaged
        ts = [r.msg for r in recs if r.topic == "/task_state"]
        tac = [r.msg for r in recs if r.topic == "/tactile"]
        steps = [int(m.step) for m in ts]
        problems = []
        if salvaged:
            problems.append("salvaged (truncated mcap)")
        if not ts:
            problems.append("no task states")
        elif steps != list(range(steps[0], steps[0] + len(steps))):
            problems.append(f"steps not consecutive: {steps[:5]}...")
        if ts and not (ts[-1].terminal or ts[-1].truncated) and "aborted" not in reason:
            problems.append(f"last task state has no end flag (end {reason!r})")
        t = transitions_from_task_states(ts, str(d))
        if len(ts) > 2 and len(t) == 0:
            problems.append("no transitions")
        op = [(int(m.seq), max(int(f.pdc) for f in m.fingers)) for m in tac if m.fingers]
        return problems, (steps[0] if steps else None), [x for x in op if x[1] > PDC_EMERGENCY]

    def _check_bags(self, final=False):
        if not self.run_dir.is_dir():
            return
        new = [d for d in sorted(self.run_dir.iterdir())
               if not d.name.startswith(".") and d.name not in self._checked_bags and d.is_dir()]
        near_kill = lambda d: any(abs(d.stat().st_mtime - t) < 10.0 for t in self.collector_kill_wall)  # noqa: E731
        full = {d.name for d in new if near_kill(d)}
        rest = [d.name for d in new if d.name not in full]
        full |= set(self._sample_rng.sample(rest, min(len(rest), self.FULL_READS_PER_CYCLE)))
        for d in new:
            if not (d / "metadata.yaml").is_file():
                self.tally.episodes_bad += 1
                self.tally.fail(f"{d}: finished bag without metadata.yaml")
                self._checked_bags[d.name] = None
                continue
            first_step, op = None, []
            try:
                problems, eid, steps, reason = self._quick_check(d)
                if d.name in full:
                    more, first_step, op = self._full_check(d)
                    problems += more
                    self.tally.bags_read += 1
            except Exception as exc:
                problems, eid, steps = [f"unreadable: {type(exc).__name__}: {exc}"], -1, 0
            if problems:
                self.tally.episodes_bad += 1
                self.tally.fail(f"{d}: " + "; ".join(problems))
            else:
                self.tally.episodes_finished += 1
            self._checked_bags[d.name] = (eid, first_step, steps, op)

    def _final_checks(self):
        self._scan_command_log()
        self._check_bags(final=True)
        # announced episodes must be on disk
        names = {Path(p).name for _, _, _, p in self.obs.episodes}
        for name in sorted(names):
            if name not in self._checked_bags:
                self.tally.episodes_missing += 1
                self.tally.fail(f"announced episode {name} is not on disk")
        # episodes the executor ran (task states seen) whose head is on no finished bag
        for t_kill, k, t_ready in self._collector_back:
            later = [e[0] for e in self.obs.episodes[k:] if e[2] > 0]  # not the re-announcement of the newest bag
            t_back = later[0] if later else math.inf
            self.collector_down.append((t_kill, t_back))
            self.tally.reconnect_s.append(t_back - t_kill)
        started = {}  # episode id -> time of its step 0
        for t, eid, step, _, _ in self.obs.states:
            if step == 0:
                if eid in started:
                    self.tally.ids_reused += 1
                    if self.tally.ids_reused <= 3:
                        self.tally.fail(f"episode id {eid} started twice (its second run is recorded as a separate "
                                        "_r<k> bag, but ids are meant to be unique)")
                started.setdefault(eid, t)
        seen = collections.Counter(eid for _, eid, _, _, _ in self.obs.states)
        with_head = set()
        for v in self._checked_bags.values():
            if not v:
                continue
            eid, first_step, steps, _ = v
            head = first_step == 0 if first_step is not None else steps >= seen.get(eid, 0)
            if head:
                with_head.add(eid)
            elif steps:
                self.tally.tail_fragments += 1
        open_at_end = self.obs.states[-1][1] if self.obs.states else None
        lost = sorted(e for e in started if e not in with_head and e != open_at_end)
        unrecorded = [e for e in lost if any(a <= started[e] <= b for a, b in self.collector_down)]
        allowed = [e for e in lost if e in self.open_at_kill]
        self.tally.unrecorded = len(unrecorded)
        self.tally.episodes_lost = len(lost) - len(unrecorded)
        self.tally.lost_allowed = len(allowed)
        bad = [e for e in lost if e not in unrecorded and e not in allowed]
        if bad:
            self.tally.fail(f"{len(bad)} episodes lost that were not open at a kill ({bad[:10]})")
        # tactile frames recorded in the bags against the command log
        by_seq = collections.defaultdict(list)
        for _, e in self.cmdlog.entries:
            by_seq[int(e.get("seq", -1))].append(e)
        for v in self._checked_bags.values():
            if not v:
                continue
            for seq, pdc in v[3]:
                matches = [e for e in by_seq.get(seq, ()) if abs(float(e.get("max_pdc", 0)) - pdc) <= 1.0]
                if matches:
                    self.tally.overpressure_tactile_checked += 1
                for e in matches:
                    if e.get("applied"):
                        self.tally.overpressure_applied += 1
                        self.tally.fail(f"tactile frame {seq} (pdc {pdc}) was followed by an applied command: {e}")
        if self.cmdlog.bad_lines:
            self.say(f"{self.cmdlog.bad_lines} command-log line(s) cut by a kill -9 (ignored)")

    # -- run -----------------------------------------------------------------------------------
    def run(self) -> int:
        t0 = time.monotonic()
        lease = DomainLease()
        self.env = dds_env(lease.domain)
        os.environ.update({k: self.env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
        os.environ.pop("ROS_LOCALHOST_ONLY", None)
        self.obs = Observer()
        self.say(f"work dir {self.work}, ROS_DOMAIN_ID {lease.domain}, backend {self.s.backend}, "
                 f"{self.s.kills} kills, seed {self.s.seed}")
        crashed = None
        try:
            self.start_graph()
            # episodes begun before the collector had matched the executor at the start are recorded
            # from the task-state history, unless the executor dies first; the first kill comes only
            # after the first announcement (start_graph), so this window is a formality
            self.collector_down.append((0.0, time.monotonic() + 0.5))
            self.say(f"graph up in {time.monotonic() - t0:.1f} s")
            victims = self._victims()
            for i in range(self.s.kills):
                self.cycle(i, next(victims))
                for name, p in self.procs.items():
                    if not p.alive():
                        self.tally.unrecovered += 1
                        self.tally.fail(f"after kill {i}: {name} died by itself (exit {p.proc.returncode}):\n"
                                        f"{p.output()[-1500:]}")
                        p.start()
                        self._wait_ready(p, 60)
            self.obs.spin(1.0)
            self._check_next_iteration()
        except Exception as exc:
            crashed = exc
            self.tally.fail(f"campaign aborted: {type(exc).__name__}: {exc}")
        finally:
            self.stop_graph()
            self.obs.spin(0.5)
            try:
                self._final_checks()
            finally:
                self.obs.close()
                lease.release()
        self.elapsed = time.monotonic() - t0
        print(self.table(), file=self.out, flush=True)
        for f in self.tally.failures[:30]:
            print(f"BROKEN: {f}", file=self.out)
        print(self.summary_line(), file=self.out, flush=True)
        return 1 if (self.tally.broken or crashed is not None or self.tally.failures) else 0

    # -- report --------------------------------------------------------------------------------
    def table(self) -> str:
        t = self.tally
        ms = np.array(t.monitor_stop_ms) if t.monitor_stop_ms else np.array([np.nan])
        rows = [("node", "kills", "restarts")]
        rows += [(n, str(t.kills[n]), str(t.restarts[n])) for n in NODES]
        rows.append(("total", str(sum(t.kills.values())), str(sum(t.restarts.values()))))
        w = max(len(r[0]) for r in rows)
        lines = ["", "fault campaign: kills", *(f"  {a:<{w}}  {b:>6}  {c:>8}" for a, b, c in rows), "",
                 "promises"]
        checks = [
            ("commands applied to an over-pressure frame", t.overpressure_applied,
             f"{t.overpressure_frames} over-pressure frames decided on ({t.injections} injected pulses), "
             f"{t.overpressure_tactile_checked} recorded tactile frames matched"),
            ("e-stops missed (monitor dead > monitor_timeout)", t.estop_missed,
             f"last command after a monitor kill: max {np.nanmax(ms):.0f} ms (timeout {self.s.monitor_timeout * 1000:.0f} ms)"),
            ("finished episodes unreadable/incomplete", t.episodes_bad, f"{t.episodes_finished} finished bags checked, "
             f"{t.bags_read} read back in full; {t.tail_fragments} tails of an episode cut by a collector kill"),
            ("announced episodes missing", t.episodes_missing, f"{len(self.obs.episodes)} announced"),
            ("episodes lost beyond the open one", max(0, t.episodes_lost - t.lost_allowed),
             f"{t.episodes_lost} lost, all open at a collector/executor kill; {t.unrecorded} ran while no collector "
             f"was connected (kill -> first new announcement: max {max(t.reconnect_s, default=float('nan')):.1f} s)"),
            ("episode ids reused", t.ids_reused, ""),
            ("learner resumes wrong", t.resumes_bad, f"{t.resumes} resumes from the checkpoint"),
            ("executor lost the policy while the learner was dead", t.policy_broken, f"{t.policy_kept} windows kept"),
            ("graph not recovered after a restart", t.unrecovered, ""),
            ("commands applied before a restarted monitor's reset", t.monitor_restart_applied,
             f"{t.monitor_restarts_checked} monitor restarts checked"),
        ]
        for name, n, note in checks:
            lines.append(f"  {'OK ' if n == 0 else 'BAD'} {name:<52} {n:>4}   {note}")
        return "\n".join(lines)

    def summary_line(self) -> str:
        t = self.tally
        kills = " ".join(f"{n}={t.kills[n]}" for n in NODES)
        verdict = "PASS" if not (t.broken or t.failures) else "FAIL"
        return (f"faults {verdict}: {sum(t.kills.values())} kills ({kills}); e-stops missed {t.estop_missed}; "
                f"over-pressure commands {t.overpressure_applied}; episodes lost {t.episodes_lost} "
                f"(allowed {t.lost_allowed}), bad {t.episodes_bad}, missing {t.episodes_missing}; resumes "
                f"{t.resumes} (bad {t.resumes_bad}); policy kept {t.policy_kept} (broken {t.policy_broken}); "
                f"unrecovered {t.unrecovered}; {getattr(self, 'elapsed', 0):.0f} s")


def run(settings: Settings, out=sys.stdout) -> int:
    return Campaign(settings, out).run()
