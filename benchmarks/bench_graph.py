"""Benchmark of the node graph (not a test). Prints figures as it goes and, on its last line, one
JSON object with the keys

    samples_per_s            task samples/s through the whole graph in lockstep (driver, safety
                             monitor, executor, collector, learner receiving and accumulating every
                             episode), over the first --samples samples; the executor does not pause
                             for policy updates here (samples_per_policy 0, no iteration triggered)
    samples_per_s_learning   (--with-learning) the same with the thesis's cycle: 2000 samples per
                             iteration, the executor waiting for each new policy
    inprocess_samples_per_s  the same task stepped in one process (Gymnasium env, same backend,
                             the initial random policy)
    estop_latency_ms_median  over-pressure tactile message -> stopped SafetyStatus on the wire
    estop_latency_ms_p99     (status header stamp minus tactile header stamp, both wall clock)
    dds_oneway_ms_p99        bare one-way latency of a plain message between two processes at the
                             same rate (receive time minus send stamp), measured in the same run

Usage: .venv/bin/python benchmarks/bench_graph.py [--backend mujoco|kinematic] [--samples N]
       [--trials N]
Goals (issue 5): 20 000 samples in <= 40 s and >= 25% of the in-process rate; e-stop p99 <= 1.5x
the bare DDS p99.
"""

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent


def _env(domain):
    env = dict(os.environ, ROS_DOMAIN_ID=str(domain), ROS_AUTOMATIC_DISCOVERY_RANGE="LOCALHOST", PYTHONUNBUFFERED="1")
    env.pop("ROS_LOCALHOST_ONLY", None)
    return env


def _start(exe, env, log_dir, params_file, params):
    cmd = [str(BIN / exe), "--ros-args", "--params-file", str(ROOT / "config" / params_file)]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={v}"]
    log = open(Path(log_dir) / f"{exe}.log", "w")
    return subprocess.Popen(cmd, env=env, stdout=log, stderr=subprocess.STDOUT, start_new_session=True)


def _stop(procs):
    import signal

    for p in procs:
        if p.poll() is None:
            os.killpg(p.pid, signal.SIGINT)
    for p in procs:
        try:
            p.wait(15)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)


def inprocess_rate(backend, n):
    import gymnasium

    import dexrl_ros  # noqa: F401  (registers the env)
    from dexrl_ros import training
    from dexrl_ros.learning.policy import GaussianPolicy
    from dexrl_ros.learning.features import RBFFeatures

    cfg, _, _ = training.learner_settings()
    feats = RBFFeatures.grid(cfg["state_lower"], cfg["state_upper"], cfg["state_grid"], cfg["bandwidth"])
    policy = GaussianPolicy.initial(feats, cfg["action_lower"], cfg["action_upper"])
    env = gymnasium.make("dexrl_ros/PinchStabilize-v0", backend=backend)
    rng = np.random.default_rng(0)
    obs, _ = env.reset(seed=0)
    t0 = time.perf_counter()
    for _ in range(n):
        a = policy.sample(np.asarray(obs, float)[None, :3], rng)[0]
        obs, r, term, trunc, info = env.step(a.astype(np.float32))
        if term or trunc:
            obs, _ = env.reset()
    return n / (time.perf_counter() - t0)


def graph_rate(backend, n, domain, log_dir, learning=False):
    import rclpy
    from rclpy.node import Node

    from dexrl_msgs.msg import TaskState
    from dexrl_ros.nodes import common

    env = _env(domain)
    procs = [
        _start("safety_monitor", env, log_dir, "safety_monitor.yaml", {}),
        _start("hand_driver", env, log_dir, "hand_driver.yaml", {"backend": backend}),
        _start("sample_collector", env, log_dir, "sample_collector.yaml", {"output_dir": str(Path(log_dir) / "bags")}),
        _start("learner", env, log_dir, "learner.yaml", {"checkpoint": str(Path(log_dir) / f"ck{domain}.npz"),
                                                         "policy_out": "''", "progress_csv": "''",
                                                         "stop_when_converged": "false", "resume": "false",
                                                         **({} if learning else {"samples_per_iteration": 10**8})}),
        _start("policy_executor", env, log_dir, "policy_executor.yaml",
               {"episode_id_file": str(Path(log_dir) / f"ids{domain}.json"),
                **({} if learning else {"samples_per_policy": 0})}),
    ]
    os.environ.update(env)
    rclpy.init()
    node = Node("bench_counter")
    times = []
    node.create_subscription(TaskState, common.TOPIC_TASK_STATE, lambda m: times.append(time.perf_counter()),
                             common.QOS_STREAM)
    try:
        deadline = time.monotonic() + 120 + n / 50
        while len(times) < n and time.monotonic() < deadline:
            rclpy.spin_once(node, timeout_sec=0.1)
    finally:
        node.destroy_node()
        rclpy.shutdown()
        _stop(procs)
    if len(times) < 2:
        raise SystemExit(f"bench_graph: no samples arrived; see the logs in {log_dir}")
    return (len(times) - 1) / (times[-1] - times[0]), times[-1] - times[0], len(times)


def oneway_listener(count):
    """Sub-process: receives plain stamped messages, prints latencies (ms) as JSON."""
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import Header

    from dexrl_ros.nodes import common

    rclpy.init()
    node = Node("oneway_listener")
    lat = []

    def cb(m):
        now = time.time_ns()
        lat.append((now - (m.stamp.sec * 1_000_000_000 + m.stamp.nanosec)) / 1e6)

    node.create_subscription(Header, "bench/oneway", cb, common.QOS_STREAM)
    deadline = time.monotonic() + 120
    while len(lat) < count and time.monotonic() < deadline:
        rclpy.spin_once(node, timeout_sec=0.1)
    print(json.dumps(lat))
    node.destroy_node()
    rclpy.shutdown()


def _stamp_now():
    from builtin_interfaces.msg import Time

    t = time.time_ns()
    return Time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)


def latencies(trials, domain, log_dir, rate=100.0):
    import rclpy
    from geometry_msgs.msg import Point
    from rclpy.node import Node
    from std_msgs.msg import Header
    from std_srvs.srv import Trigger

    from dexrl_msgs.msg import BioTac, BioTacArray, FingertipState, SafetyStatus
    from dexrl_ros.nodes import common

    env = _env(domain)
    # this process injects the frames: it is the monitor's expected sensor publisher here (publisher
    # integrity stays on, as in the graph; any other publisher would be a stop)
    monitor = _start("safety_monitor", env, log_dir, "safety_monitor.yaml",
                     {"stale_timeout": 5.0, "sensor_publishers": "[bench_latency]"})
    listener = subprocess.Popen([sys.executable, __file__, "--oneway-listener", str(trials)], env=env,
                                stdout=subprocess.PIPE, text=True)
    os.environ.update(env)
    rclpy.init()
    node = Node("bench_latency")
    pub_t = node.create_publisher(BioTacArray, common.TOPIC_TACTILE, common.QOS_STREAM)
    pub_f = node.create_publisher(FingertipState, common.TOPIC_FINGERTIPS, common.QOS_STREAM)
    pub_o = node.create_publisher(Header, "bench/oneway", common.QOS_STREAM)
    reset = node.create_client(Trigger, common.SRV_SAFETY_RESET)
    status = []
    node.create_subscription(SafetyStatus, common.TOPIC_SAFETY, status.append, common.QOS_LATCHED)
    names = ["index", "middle", "ring", "thumb"]

    def frame(seq, pdc):
        arr = BioTacArray(seq=seq, finger_names=names)
        fingers = []
        for name in names:
            bt = BioTac(finger_name=name, pdc=pdc, tdc=2500, tac=2048)
            bt.pac = np.full(22, 2048, np.uint16)
            bt.electrodes = np.full(19, 3000, np.uint16)
            fingers.append(bt)
        arr.fingers = fingers
        tips = FingertipState(seq=seq, finger_names=names)
        tips.positions = [Point(x=0.1, y=0.03, z=0.03), Point(x=0.1, y=0.0, z=0.03), Point(x=0.1, y=-0.03, z=0.03),
                          Point(x=0.1, y=0.02, z=0.0)]
        return arr, tips

    def spin_until(pred, timeout):
        end = time.monotonic() + timeout
        while not pred() and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.001)
        return pred()

    spin_until(lambda: pub_t.get_subscription_count() and pub_o.get_subscription_count()
               and reset.service_is_ready(), 30)
    estop, seq, period = [], 0, 1.0 / rate
    nxt = time.monotonic()
    try:
        for k in range(trials):
            # a few good frames, then one over-pressure frame, at `rate`
            for j in range(4):
                seq += 1
                bad = j == 3
                t, f = frame(seq, 2600 if bad else 2100)
                spin_until(lambda: False, max(0.0, nxt - time.monotonic()))
                nxt += period
                pub_f.publish(f)
                t.header.stamp = _stamp_now()
                pub_t.publish(t)
                pub_o.publish(Header(stamp=_stamp_now()))
                if bad:
                    st = t.header.stamp
                    ok = spin_until(lambda: status and status[-1].stopped, 2.0)
                    if ok:
                        s = status[-1].tripped_at
                        estop.append(((s.sec - st.sec) * 1e9 + (s.nanosec - st.nanosec)) / 1e6)
            seq += 1
            t, f = frame(seq, 2100)
            pub_f.publish(f), pub_t.publish(t)
            spin_until(lambda: status and status[-1].judged_seq >= seq, 2.0)
            fut = reset.call_async(Trigger.Request())
            spin_until(fut.done, 5.0)
            spin_until(lambda: status and not status[-1].stopped, 2.0)
            nxt = time.monotonic() + period
    finally:
        node.destroy_node()
        rclpy.shutdown()
        out = listener.communicate(timeout=150)[0]
        _stop([monitor])
    oneway = json.loads(out.strip().splitlines()[-1]) if out.strip() else []
    return np.array(estop), np.array(oneway)


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--oneway-listener":
        return oneway_listener(int(sys.argv[2]) * 4)
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--backend", default="mujoco", choices=("mujoco", "kinematic"))
    ap.add_argument("--samples", type=int, default=20000)
    ap.add_argument("--trials", type=int, default=300)
    ap.add_argument("--domain", type=int, default=None,
                    help="first of three ROS_DOMAIN_IDs to use (default: leased, dexrl_ros.faults.domain)")
    ap.add_argument("--with-learning", action="store_true", help="also measure with the learner iterating")
    args = ap.parse_args()
    leases = []
    if args.domain is None:  # three domains nobody else on this machine uses meanwhile
        from dexrl_ros.faults.domain import DomainLease

        leases = [DomainLease() for _ in range(3)]
    domains = [lease.domain for lease in leases] or [args.domain + k for k in range(3)]
    log_dir = tempfile.mkdtemp(prefix="bench_graph_")
    inproc = inprocess_rate(args.backend, 5000)
    print(f"in-process ({args.backend}): {inproc:.0f} samples/s")
    rate, dt, n = graph_rate(args.backend, args.samples, domains[0], log_dir)
    print(f"graph ({args.backend}, lockstep): {n} samples in {dt:.1f} s = {rate:.0f} samples/s "
          f"({100 * rate / inproc:.0f}% of in-process)")
    extra = {}
    if args.with_learning:
        lrate, ldt, ln = graph_rate(args.backend, args.samples, domains[2], log_dir, learning=True)
        print(f"graph ({args.backend}, lockstep, learning, 2000 samples per iteration): {ln} samples in {ldt:.1f} s "
              f"= {lrate:.0f} samples/s")
        extra["samples_per_s_learning"] = round(lrate, 1)
    estop, oneway = latencies(args.trials, domains[1], log_dir)
    print(f"e-stop latency over {estop.size} trips: median {np.median(estop):.3f} ms, "
          f"p99 {np.percentile(estop, 99):.3f} ms")
    print(f"bare DDS one-way over {oneway.size} messages: median {np.median(oneway):.3f} ms, "
          f"p99 {np.percentile(oneway, 99):.3f} ms")
    print(f"(logs in {log_dir})")
    print(json.dumps({
        "samples_per_s": round(rate, 1),
        "inprocess_samples_per_s": round(inproc, 1),
        "estop_latency_ms_median": round(float(np.median(estop)), 4),
        "estop_latency_ms_p99": round(float(np.percentile(estop, 99)), 4),
        "dds_oneway_ms_p99": round(float(np.percentile(oneway, 99)), 4),
        **extra,
    }))


if __name__ == "__main__":
    main()
