"""Benchmark of the fleet (not a test): N hands and one learner on this machine, in lockstep, as
`dexrl launch config/fleet.yaml --hands N` runs them. Prints figures as it goes; the last line is
one JSON object with the keys

    samples_per_s_by_hands      {"1": .., "2": .., "4": ..}: aggregate task samples/s of all hands
                                over a window of --samples samples (after a warm-up), counted from
                                the EpisodeSamples messages the learner receives; the learner does
                                not iterate here and the executors never wait (the graph's rate)
    cpu_ms_per_sample_by_hands  {"1": ..}: CPU time (user + system, all threads) of every node
                                process (drivers, monitors, executors, collectors, learner) over
                                that window, per sample (from /proc/<pid>/stat)
    inprocess_samples_per_s     the same task stepped in one process (Gymnasium env, same
                                backend, the initial random policy), measured in the same run
    converge_s_1_hand           wall time from start to a converged chapter-4 policy (the learner
    converge_s_4_hands          exits: tr(Sigma) below the tolerance or the iteration cap), thesis
                                settings (5x5x3 x 3x3 grid, 2000 samples per iteration), as
                                `make demo` / `make demo DEMO_ARGS="--hands 4"` run it
    converge_detail             iterations, samples, final average reward and CPU of those runs

``--profile DIR`` instead runs one hand with py-spy attached to every node process (native
stacks; py-spy must be installed: pip install py-spy) and prints where the CPU goes per sample:
per node the share of its threads (the Python main thread vs DDS's own threads, from
/proc/<pid>/task) and, for the main thread, publish per topic, take + deserialise per message
package, each callback's own Python time, the simulation, the learning core and bag writes.
DIR/run must not exist yet (or be empty): the hand runs there, and a collector started in an old run folder
republishes its newest episodes, which the counter would take for new samples (an earlier
"faster under py-spy" figure, 3.4 ms per sample at 426 samples/s, came from exactly that).

Usage: .venv/bin/python benchmarks/bench_fleet.py [--backend mujoco|kinematic] [--samples N]
       [--hands 1,2,4] [--converge-hands 1,4 | --no-converge] [--profile DIR]
The machine may be shared: CPU per sample is less sensitive to that than samples/s.
"""

from __future__ import annotations

import argparse
import collections
import json
import os
import re
import subprocess
import sys
import tempfile
import threading
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
sys.path.insert(0, str(ROOT / "benchmarks"))
CLK = os.sysconf("SC_CLK_TCK")
BLAS_THREADS = 0  # --blas-threads (0: the nodes' own setting)
NATIVE = True  # --profile-python: Python stacks only, without stopping the processes
SPP_SHARE = True  # each executor waits after its share of an iteration's samples (config/fleet.yaml)


# -- CPU of processes ---------------------------------------------------------------------------
def cpu_s(pid):
    """user + system CPU seconds of a process (all its threads), or None when it is gone."""
    try:
        f = Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()
    except (FileNotFoundError, ProcessLookupError):
        return None
    return (int(f[11]) + int(f[12])) / CLK


def thread_cpu(pid):
    """{thread name: CPU s} of a process; the Python main thread is 'main'."""
    out = collections.Counter()
    for t in Path(f"/proc/{pid}/task").glob("*"):
        try:
            raw = (t / "stat").read_text()
        except OSError:
            continue
        name = raw[raw.index("(") + 1:raw.rindex(")")]
        f = raw.rsplit(")", 1)[1].split()
        key = "main" if t.name == str(pid) else re.sub(r"[.\d]+$", "", name) or name
        out[key] += (int(f[11]) + int(f[12])) / CLK
    return out


# -- a fleet on this machine --------------------------------------------------------------------
def _learning_yaml(path, spi):
    import yaml

    sec = yaml.safe_load((ROOT / "config" / "learning.yaml").read_text())["stabilisation"]
    sec["samples_per_iteration"] = spi
    Path(path).write_text(yaml.safe_dump({"stabilisation": sec}))
    return path


class Fleet:
    """N hands + learner as subprocesses (dexrl_ros.launcher), and a counter of the samples the
    learner receives (it subscribes the fleet's episode_samples itself: one message per episode)."""

    def __init__(self, hands, backend, work, domain, learning=False, max_iterations=0, seed=0):
        from dexrl_ros import fleetlaunch, launcher

        self.work = Path(work)
        if self.work.exists() and any(self.work.iterdir()):
            # a collector started in an old run folder republishes that folder's newest episodes
            # (republish_on_start), and the counter would take them for new samples
            raise SystemExit(f"bench_fleet: {self.work} is not empty; its old episodes would be republished and "
                             "counted as new samples: give a new folder")
        self.work.mkdir(parents=True, exist_ok=True)
        graph = launcher.load_graph(ROOT / "config" / "fleet.yaml", hands)
        learner = [f"checkpoint:={self.work / 'ck.npz'}", "resume:=false", f"policy_out:={self.work / 'policy.json'}",
                   f"progress_csv:={self.work / 'progress.csv'}", f"seed:={seed}"]
        if learning:
            learner += ["stop_when_converged:=true"] + ([f"max_iterations:={max_iterations}"] if max_iterations else [])
            spp = 2000 // hands if SPP_SHARE else 2000
        else:  # the graph's own rate: no iteration, nobody waits
            learner += ["stop_when_converged:=false", "samples_per_iteration:=100000000"]
            spp = 0
        per = {"hand_driver": [f"backend:={backend}", "timing_mode:=lockstep"],
               "policy_executor": [f"samples_per_policy:={spp}"],
               "learner": learner}
        per = {k: [x for kv in v for x in ("-p", kv)] for k, v in per.items()}
        overrides = fleetlaunch.overrides_for(graph, per)
        for name in [s.name for s in graph.nodes]:  # every file in the work folder
            hand = name.split("/")[0]
            if name.endswith("/sample_collector"):
                overrides.setdefault(name, []).extend(["-p", f"output_dir:={self.work / hand}"])
            if name.endswith("/policy_executor"):
                overrides.setdefault(name, []).extend(["-p", f"episode_id_file:={self.work / hand / 'ids.json'}"])
        self.env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST",
                        PYTHONUNBUFFERED="1")
        self.env.pop("ROS_LOCALHOST_ONLY", None)
        if BLAS_THREADS:
            self.env["OPENBLAS_NUM_THREADS"] = str(BLAS_THREADS)
        self.log = open(self.work / "launch.log", "w")
        self.launcher = launcher.Launcher(graph, overrides, out=self.log, env=self.env)
        self.t0 = time.monotonic()
        here = os.getcwd()
        os.chdir(self.work)  # relative defaults of the nodes land in the work folder, never in the tree
        try:
            self.launcher.start()
        finally:
            os.chdir(here)
        self.done = threading.Event()

    @property
    def pids(self):
        return {name: p.pid for name, p in self.launcher.procs.items()}

    def cpu(self):
        return {name: cpu_s(pid) for name, pid in self.pids.items()}

    def learner_exit(self):
        return self.launcher.procs["learner"].poll()

    def stop(self):
        self.launcher.shutdown(grace=10.0)
        self.log.close()


def _counter(env):
    """An rclpy node counting (time, samples) of every EpisodeSamples message."""
    import rclpy
    from rclpy.context import Context
    from rclpy.executors import SingleThreadedExecutor
    from rclpy.node import Node

    from dexrl_msgs.msg import EpisodeSamples
    from dexrl_ros.nodes import fleet_io

    os.environ.update({k: env[k] for k in ("ROS_DOMAIN_ID", "ROS_AUTOMATIC_DISCOVERY_RANGE")})
    ctx = Context()
    rclpy.init(context=ctx)
    node = Node("bench_fleet_counter", context=ctx)
    ex = SingleThreadedExecutor(context=ctx)
    ex.add_node(node)
    seen, keys = [], set()

    def count(m):  # each episode once: a collector may send one again (history, republish)
        if m.key not in keys:
            keys.add(m.key)
            seen.append((time.monotonic(), m.n))

    node.create_subscription(EpisodeSamples, "/fleet/episode_samples", count, fleet_io.samples_qos(5000))

    def close():
        ex.shutdown()
        node.destroy_node()
        ctx.try_shutdown()

    return ex, seen, close


def graph_rate(hands, backend, samples, domain, work, warmup=600):
    """(samples/s, CPU ms per sample, {node: CPU ms per sample}) over a window of ``samples``."""
    fleet = Fleet(hands, backend, work, domain)
    ex, seen, close = _counter(fleet.env)
    try:
        deadline = time.monotonic() + 120 + samples / 20
        cpu0 = t0 = None
        n0 = 0
        while time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.05)
            total = sum(n for _, n in seen)
            if cpu0 is None and total >= warmup:
                cpu0, t0, n0 = fleet.cpu(), seen[-1][0], total
            if cpu0 is not None and total - n0 >= samples:
                cpu1, t1, n1 = fleet.cpu(), seen[-1][0], total
                break
            if any(p.poll() is not None for p in fleet.launcher.procs.values()):
                raise SystemExit(f"bench_fleet: a node died; see {work}/launch.log")
        else:
            raise SystemExit(f"bench_fleet: {hands} hand(s): too few samples in time; see {work}/launch.log")
    finally:
        close()
        fleet.stop()
    n = n1 - n0
    per_node = {k: 1000 * (cpu1[k] - cpu0[k]) / n for k in cpu0 if cpu0[k] is not None and cpu1.get(k) is not None}
    return n / (t1 - t0), sum(per_node.values()), per_node


def converge(hands, backend, domain, work, seed=0):
    """Wall time to the learner's exit (converged) with the thesis's settings."""
    fleet = Fleet(hands, backend, work, domain, learning=True, seed=seed)
    ex, seen, close = _counter(fleet.env)
    cpu_last = {}
    try:
        deadline = time.monotonic() + 900
        while fleet.learner_exit() is None and time.monotonic() < deadline:
            ex.spin_once(timeout_sec=0.1)
            cpu_last.update({k: v for k, v in fleet.cpu().items() if v is not None})
            if any(p.poll() not in (None, 0) for p in fleet.launcher.procs.values()):
                raise SystemExit(f"bench_fleet: a node died; see {work}/launch.log")
        wall = time.monotonic() - fleet.t0
        code = fleet.learner_exit()
    finally:
        close()
        fleet.stop()
    if code != 0:
        raise SystemExit(f"bench_fleet: the learner did not converge in time ({code}); see {work}/launch.log")
    import csv

    rows = list(csv.DictReader((Path(work) / "progress.csv").read_text().splitlines()))
    return wall, {"iterations": int(rows[-1]["iteration"]), "samples": int(rows[-1]["samples"]),
                  "average_reward_last": round(float(rows[-1]["average_reward"]), 4),
                  "cpu_s_all_nodes": round(sum(cpu_last.values()), 1)}


# -- profile --------------------------------------------------------------------------------------
WAIT = ("pthread_cond_timedwait", "pthread_cond_wait", "epoll_wait", "__poll", "poll (libc", "select (libc",
        "nanosleep", "sem_timedwait", "futex_wait", "__futex_abstimed_wait")
PUB_TOPICS = {"pub_js": "joint_states", "pub_tac": "tactile", "pub_tips": "fingertips", "pub_clock": "/clock",
              "status_pub": "safety/status", "diag_pub": "/diagnostics", "pub_cmd": "command",
              "pub_state": "task_state", "pub_policy": "policy", "pub_progress": "learner/progress",
              "pub_samples": "episode_samples", "pub": "episodes"}
_src_cache = {}


def _source_line(path, line):
    if path not in _src_cache:
        p = Path(path)
        cands = [p, ROOT / p, ROOT / "dexrl_ros" / p]
        for c in cands:
            if c.is_file():
                _src_cache[path] = c.read_text().splitlines()
                break
        else:
            _src_cache[path] = []
    lines = _src_cache[path]
    return lines[line - 1] if 0 < line <= len(lines) else ""


def _frame(f):
    m = re.match(r"^(.*) \((.*?):(\d+)\)$", f)
    return (m.group(1), m.group(2), int(m.group(3))) if m else None


def _lib(f):
    m = re.search(r"\(([^()]*\.so[^()]*)\)\s*$", f)
    return m.group(1).split("/")[-1] if m else None


def classify(frames):
    """A category for one native stack (root first), or None when the thread waits."""
    tail = " ".join(frames[-3:])
    if any(w in tail for w in WAIT):
        return None
    py = [(i, _frame(f)) for i, f in enumerate(frames) if _frame(f)]
    names = [p[1][0] for p in py]
    files = [p[1][1] for p in py]
    if any("dexrl_ros/learning" in f or "learning/" in f for f in files):
        return "learning core"
    if any("/sim/" in f or f.startswith("sim/") or "mujoco" in f for f in files) or any(
            "libmujoco" in (_lib(f) or "") for f in frames):
        return "simulation"
    if "publish" in names:
        i = names.index("publish")
        caller = py[i - 1][1] if i > 0 else None
        topic = "?"
        if caller:
            m = re.search(r"self\.(\w+)\.publish|(\w+)\.publish", _source_line(caller[1], caller[2]))
            if m:
                topic = PUB_TOPICS.get(m.group(1) or m.group(2), m.group(1) or m.group(2))
        return f"publish {topic}"
    if any("rosbags" in f or "bags/writer.py" in f or "/mcap/" in f for f in files):
        return "bag writes"
    cbs = [n for n, f in zip(names, files) if "nodes/" in f and n not in ("main", "run_node", "<module>", "_spin_for")
           and "direct_inputs.py" not in f]  # the monitor's executor is the executor, not a callback
    if not cbs:
        libs = [_lib(f) for f in frames[(py[-1][0] + 1) if py else 0:]]
        pkgs = sorted({m.group(1) for x in libs if x for m in [re.match(r"lib(\w+?)__rosidl_generator_py", x)] if m})
        if pkgs:
            return f"take+deserialise ({','.join(pkgs)})"
        return "executor: take, DDS, rclpy"
    return f"callback {cbs[0]}"


def profile(backend, samples, domain, out):
    out = Path(out)
    out.mkdir(parents=True, exist_ok=True)
    spy = BIN / "py-spy"
    if not spy.exists():
        raise SystemExit("bench_fleet --profile needs py-spy in the venv: .venv/bin/python -m pip install py-spy")
    fleet = Fleet(1, backend, out / "run", domain)
    ex, seen, close = _counter(fleet.env)
    try:
        while sum(n for _, n in seen) < 600:
            ex.spin_once(timeout_sec=0.05)
        threads0 = {k: thread_cpu(p) for k, p in fleet.pids.items()}
        n0, t0 = sum(n for _, n in seen), time.monotonic()
        dur = max(10, int(samples / 150))
        mode = ["--native"] if NATIVE else ["--nonblocking"]
        spies = {k: subprocess.Popen([str(spy), "record", "--pid", str(p), "--rate", "100", "--duration", str(dur),
                                      "--format", "raw", *mode, "-o", str(out / f"{k.replace('/', '_')}.txt")],
                                     stdout=subprocess.DEVNULL, stderr=subprocess.DEVNULL)
                 for k, p in fleet.pids.items()}
        end = time.monotonic() + dur + 2
        while time.monotonic() < end:
            ex.spin_once(timeout_sec=0.05)
        threads1 = {k: thread_cpu(p) for k, p in fleet.pids.items()}
        n = sum(n for _, n in seen) - n0
        wall = time.monotonic() - t0
        for s in spies.values():
            s.wait(60)
    finally:
        close()
        fleet.stop()
    report = {"samples": n, "samples_per_s_under_py_spy": round(n / wall, 1), "nodes": {}}
    print(f"profile: {n} samples in {wall:.1f} s under py-spy (which slows the nodes); CPU per sample:")
    total = 0.0
    for k in threads0:
        th = {t: 1000 * (threads1[k].get(t, 0) - threads0[k].get(t, 0)) / n for t in threads1[k]}
        node_ms = sum(th.values())
        total += node_ms
        cats = collections.Counter()
        path = out / f"{k.replace('/', '_')}.txt"
        for line in path.read_text().splitlines() if path.exists() else []:
            stack, _, c = line.rpartition(" ")
            cat = classify(stack.split(";"))
            if cat:
                cats[cat] += int(c)
        act = sum(cats.values()) or 1
        main_ms = th.get("main", 0.0)
        node = {"cpu_ms_per_sample": round(node_ms, 3),
                "threads_ms": {t: round(v, 3) for t, v in sorted(th.items(), key=lambda kv: -kv[1]) if v >= 0.005},
                "main_thread_ms": {c: round(main_ms * v / act, 3) for c, v in cats.most_common()}}
        report["nodes"][k] = node
        print(f"  {k:28s} {node_ms:6.3f} ms  threads: " +
              ", ".join(f"{t} {v:.3f}" for t, v in node["threads_ms"].items()))
        for c, v in list(node["main_thread_ms"].items())[:14]:
            print(f"      {v:6.3f} ms  {c}")
    report["cpu_ms_per_sample"] = round(total, 3)
    print(f"  all nodes: {total:.3f} ms per sample")
    (out / "profile.json").write_text(json.dumps(report, indent=1))
    return report


# -- main -----------------------------------------------------------------------------------------
def _domain():
    from dexrl_ros.faults.domain import DomainLease

    return DomainLease()


def main():
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", default="mujoco", choices=("mujoco", "kinematic"))
    ap.add_argument("--samples", type=int, default=6000, help="window of the rate and CPU figures")
    ap.add_argument("--hands", default="1,2,4")
    ap.add_argument("--converge-hands", default="1,4")
    ap.add_argument("--no-converge", action="store_true")
    ap.add_argument("--profile", default=None, metavar="DIR")
    ap.add_argument("--no-share", action="store_true",
                    help="convergence runs: executors wait after 2000 samples (not 2000 / hands, config/fleet.yaml's)")
    ap.add_argument("--profile-python", action="store_true",
                    help="profile Python stacks only (py-spy --nonblocking: less distortion, native time not split)")
    ap.add_argument("--blas-threads", type=int, default=0, help="OPENBLAS_NUM_THREADS of every node (0: unset)")
    args = ap.parse_args()
    global BLAS_THREADS, SPP_SHARE, NATIVE
    BLAS_THREADS, SPP_SHARE, NATIVE = args.blas_threads, not args.no_share, not args.profile_python
    lease = _domain()
    work = Path(tempfile.mkdtemp(prefix="bench_fleet_"))
    try:
        if args.profile:
            rep = profile(args.backend, args.samples, lease.domain, args.profile)
            print(json.dumps({"cpu_ms_per_sample": rep["cpu_ms_per_sample"], "profile": str(args.profile)}))
            return
        from bench_graph import inprocess_rate

        inproc = inprocess_rate(args.backend, 5000)
        print(f"in-process ({args.backend}): {inproc:.0f} samples/s", flush=True)
        rates, cpus = {}, {}
        for h in [int(x) for x in args.hands.split(",")]:
            rate, cpu, per_node = graph_rate(h, args.backend, args.samples, lease.domain, work / f"rate{h}")
            rates[str(h)], cpus[str(h)] = round(rate, 1), round(cpu, 3)
            print(f"{h} hand(s), lockstep: {rate:.0f} samples/s aggregate ({100 * rate / inproc:.0f}% of in-process), "
                  f"{cpu:.2f} ms CPU per sample: " + ", ".join(f"{k} {v:.2f}" for k, v in sorted(per_node.items())),
                  flush=True)
        out = {"samples_per_s_by_hands": rates, "cpu_ms_per_sample_by_hands": cpus,
               "inprocess_samples_per_s": round(inproc, 1)}
        if not args.no_converge:
            detail = {}
            for h in [int(x) for x in args.converge_hands.split(",")]:
                wall, d = converge(h, args.backend, lease.domain, work / f"converge{h}")
                key = "converge_s_1_hand" if h == 1 else f"converge_s_{h}_hands"
                out[key] = round(wall, 1)
                detail[str(h)] = d
                print(f"{h} hand(s): converged in {wall:.0f} s ({d['iterations']} iterations, {d['samples']} samples, "
                      f"average reward {d['average_reward_last']}, {d['cpu_s_all_nodes']} s CPU)", flush=True)
            out["converge_detail"] = detail
        print(f"(logs in {work})")
        print(json.dumps(out))
    finally:
        lease.release()


if __name__ == "__main__":
    main()
