"""The crash campaign: run the whole graph (lockstep), ``kill -9`` a randomly chosen node at a
random moment, restart it with the same command line, and check the graph's promises after
every kill.

Promises checked (a broken one makes ``dexrl faults run`` exit 1), one class each in
:mod:`dexrl_ros.faults.promises`:

over-pressure   ``OverPressure``: no command is ever applied to a sensor frame whose pdc is above
                the monitor's threshold (the driver's ``command_log``: each line names the frame
                the decision was taken on and its max pdc; cross-checked at the end against the
                tactile frames recorded in the bags)
monitor death   ``MonitorTimeout``: after the safety monitor is killed, no command is applied
                later than the driver's ``monitor_timeout`` (plus one sampling period) after the
                kill; ``MonitorRestart``: no command is applied between a monitor restart and
                that monitor's first reset (it starts stopped, ``start_stopped``)
episodes        ``Episodes``: every finished episode bag reads back (dexrl_ros.bags reader +
                transitions) and is complete (its task states consecutive, as many as its
                metadata says, ending in an end flag or an 'aborted' close); every announced
                episode is on disk; each collector kill loses at most the episode that was open
resume          ``LearnerResume``: a killed learner resumes at the iteration of its checkpoint
                (never from scratch, never from an unreadable file), and its next iteration is
                the following one
policy          ``PolicyKept``: while the learner is dead the executor keeps running on the last
                policy the learner published
ids             ``EpisodeIds``: no episode id is started twice (a restarted executor continues
                after the ids in its ``episode_id_file``)
recovery        ``Recovery``: after every restart task samples flow again (the graph is not left
                stalled), and after an executor or collector restart an episode is recorded again

Over-pressure is also injected at random moments (the driver's test hook: started with
``test_hooks:=true``, it adds the offset published on ``test/fault_pdc_offset`` to every published
pdc reading), so that the first promise is exercised in every run, not only when the random
policy squeezes.

The modules of :mod:`dexrl_ros.faults` and what they may import (one way, top to bottom):

- ``records``: the named records of the evidence (standard library only);
- ``procs``: node subprocesses, the command-log reader, log-line times (records);
- ``bagcheck``: the bag audit (records, yaml, dexrl_ros.bags);
- ``promises``: one class per promise (records, procs, numpy);
- ``observer``: the campaign's rclpy node (records, rclpy, dexrl_msgs, dexrl_ros.nodes.common);
  the only one that imports ROS;
- ``campaign`` (this module): the graph, the kill cycle, the table (all of the above; the observer
  only when a run starts, so importing this module loads no ROS).
"""

from __future__ import annotations

import collections
import os
import random
import sys
import time
from dataclasses import dataclass, field
from pathlib import Path

from dexrl_ros.faults.bagcheck import BagAudit
from dexrl_ros.faults.domain import DomainLease, dds_env
from dexrl_ros.faults.procs import CommandLog, NodeProc
from dexrl_ros.faults.promises import (PROMISES, Episodes, LearnerResume, MonitorTimeout, OverPressure, PolicyKept,
                                       Recovery)
from dexrl_ros.faults.records import NODES, Evidence, Kill


BIN = Path(sys.executable).parent
READY = {
    "hand_driver": "hand driver up",
    "safety_monitor": "safety monitor up",
    "policy_executor": "policy executor up",
    "sample_collector": "recording ",
    "learner": "learner up",
}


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


class Campaign:
    def __init__(self, settings: Settings, out=sys.stdout):
        self.s = settings
        self.out = out
        self.rng = random.Random(settings.seed)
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
        self.obs = None  # the Observer, from run() on
        self.ev = Evidence(obs=None, cmdlog=self.cmdlog, bags=BagAudit(self.run_dir, settings.seed + 1),
                           checkpoint=self.ckpt, monitor_timeout=settings.monitor_timeout,
                           recover_timeout=settings.recover_timeout)
        self.promises = [cls(self.ev) for cls in PROMISES]
        # the dispatch table: victim -> the promises that check its kill (in table order)
        self.hooks = {n: [p for p in self.promises if n in p.victims] for n in NODES}
        self.recovery = self.promise(Recovery)

    def promise(self, cls):
        """The campaign's instance of a promise class."""
        return next(p for p in self.promises if type(p) is cls)

    def fail(self, text):
        self.ev.failures.append(text)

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
        if not self.obs.wait(lambda: any(e.steps > 0 for e in self.obs.episodes), 90):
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
            self.ev.injections += 1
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
            self.fail(f"kill {i + 1}: {victim} was already dead before the kill (exit {p.proc.returncode})")
        hooks = self.hooks[victim]
        k = Kill(i, victim, p)
        for h in hooks:  # what the victim's promises are checked against
            h.before_kill(k)
        k.t_kill = time.monotonic()
        p.kill9()
        self.tally.kills[victim] += 1
        k.dead_until = k.t_kill + max([self.rng.uniform(*s.down)] + [h.min_down() for h in hooks])
        detail = "".join(h.while_dead(k) for h in hooks)
        self.obs.spin(max(0.0, k.dead_until - time.monotonic()))
        k.n_states = len(self.obs.states)
        k.t_restart, k.t_restart_wall = time.monotonic(), time.time()
        p.start()
        self.tally.restarts[victim] += 1
        if not self._wait_ready(p, 60):
            self.recovery.not_up(k)
            return
        k.t_ready = time.monotonic()
        detail += "".join(h.after_restart(k) for h in hooks)
        detail = f"(up {k.t_ready - k.t_restart:.1f} s, samples after {time.monotonic() - k.t_ready:.1f} s) " + detail
        self.cmdlog.read()
        t_check = time.monotonic()
        self.ev.bags.update()
        detail += f" [bags checked in {time.monotonic() - t_check:.1f} s]"
        for h in self.promises:
            h.after_cycle()
        self.say(f"kill {i + 1:3d}/{s.kills}: {victim:<16} at +{dwell:.2f} s, down {k.t_restart - k.t_kill:.2f} s, "
                 f"back in {time.monotonic() - k.t_restart:.2f} s {detail}")

    def _final_checks(self):
        self.cmdlog.read()
        self.ev.bags.update()
        for h in self.promises:
            h.final()
        if self.cmdlog.bad_lines:
            self.say(f"{self.cmdlog.bad_lines} command-log line(s) cut by a kill -9 (ignored)")

    # -- run -----------------------------------------------------------------------------------
    def run(self) -> int:
        from dexrl_ros.faults.observer import Observer  # the one module that imports rclpy

        t0 = time.monotonic()
        lease = DomainLease()
        self.env = dds_env(lease.domain)
        os.environ.update({k: self.env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
        os.environ.pop("ROS_LOCALHOST_ONLY", None)
        self.obs = self.ev.obs = Observer()
        self.ev.clock = self.obs.clock
        self.say(f"work dir {self.work}, ROS_DOMAIN_ID {lease.domain}, backend {self.s.backend}, "
                 f"{self.s.kills} kills, seed {self.s.seed}")
        crashed = None
        try:
            self.start_graph()
            for h in self.promises:
                h.graph_up(time.monotonic())
            self.say(f"graph up in {time.monotonic() - t0:.1f} s")
            victims = self._victims()
            for i in range(self.s.kills):
                self.cycle(i, next(victims))
                for name, p in self.procs.items():
                    if not p.alive():
                        self.recovery.died_by_itself(i, name, p)
                        p.start()
                        self._wait_ready(p, 60)
            self.obs.spin(1.0)  # the last cycle's messages in; the promises' final() checks them
        except Exception as exc:
            crashed = exc
            self.fail(f"campaign aborted: {type(exc).__name__}: {exc}")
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
        for f in self.ev.failures[:30]:
            print(f"BROKEN: {f}", file=self.out)
        print(self.summary_line(), file=self.out, flush=True)
        return 1 if (self.broken or crashed is not None or self.ev.failures) else 0

    # -- report --------------------------------------------------------------------------------
    @property
    def broken(self) -> int:
        return sum(p.broken for p in self.promises)

    def table(self) -> str:
        t = self.tally
        rows = [("node", "kills", "restarts")]
        rows += [(n, str(t.kills[n]), str(t.restarts[n])) for n in NODES]
        rows.append(("total", str(sum(t.kills.values())), str(sum(t.restarts.values()))))
        w = max(len(r[0]) for r in rows)
        lines = ["", "fault campaign: kills", *(f"  {a:<{w}}  {b:>6}  {c:>8}" for a, b, c in rows), "",
                 "promises"]
        for r in (r for p in self.promises for r in p.rows()):
            lines.append(f"  {'OK ' if r.broken == 0 else 'BAD'} {r.name:<52} {r.broken:>4}   {r.note}")
        return "\n".join(lines)

    def summary_line(self) -> str:
        """CI's one line (its fields are fixed; a new promise shows in the table and the verdict)."""
        t = self.tally
        mt, op, ep = self.promise(MonitorTimeout), self.promise(OverPressure), self.promise(Episodes)
        lr, pk = self.promise(LearnerResume), self.promise(PolicyKept)
        kills = " ".join(f"{n}={t.kills[n]}" for n in NODES)
        verdict = "PASS" if not (self.broken or self.ev.failures) else "FAIL"
        return (f"faults {verdict}: {sum(t.kills.values())} kills ({kills}); e-stops missed {mt.missed}; "
                f"over-pressure commands {op.applied}; episodes lost {ep.lost} "
                f"(allowed {ep.lost_allowed}), bad {ep.bad}, missing {ep.missing}; resumes "
                f"{lr.resumes} (bad {lr.bad}); policy kept {pk.kept} (broken {pk.broken_windows}); "
                f"unrecovered {self.recovery.unrecovered}; {getattr(self, 'elapsed', 0):.0f} s")


def run(settings: Settings, out=sys.stdout) -> int:
    return Campaign(settings, out).run()
