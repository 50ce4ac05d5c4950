"""E-stop latency of the safety monitor under load (issue 7 item 3; not a test).

Three conditions, each in the same run as a bare one-way DDS latency measured at the same rate:

  idle    the safety monitor alone (as benchmarks/bench_graph.py measures it)
  graph   the whole graph running at full lockstep speed (MuJoCo by default): the monitor judges
          every driver frame while the over-pressure frames are injected
  flood   the graph plus an extra publisher flooding an unrelated topic (bench/flood, 1 KiB
          messages, as fast as it can, to a subscriber in another process)
  tflood  the graph plus a publisher flooding the monitor's own input, ``tactile``, with valid
          frames as fast as it can (issue 11, observation 7). With publisher integrity enforced a
          flooding foreign publisher is itself a stop; to measure how fast a REAL over-pressure
          still stops the hand under the flood, the monitor runs with ``publisher_check:=detect``
          in every condition (the bench's own injected frames come from a foreign node too)

E-stop latency = SafetyStatus.tripped_at minus the header stamp of the injected over-pressure
tactile frame (both wall clock, same machine), as in bench_graph.latencies(). After each trip the
graph clears the stop itself (the executor resets the hand and the monitor); without a graph the
bench resets it.

Usage: .venv/bin/python benchmarks/bench_faults_latency.py [--trials N] [--rate HZ]
       [--backend mujoco|kinematic] [--conditions idle,graph,flood]
Prints one JSON object on its last line.
"""

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parent.parent
BIN = Path(sys.executable).parent
sys.path.insert(0, str(ROOT))


def flood_publisher(size):
    """Sub-process: publish bench/flood (size > 0) or valid tactile frames (size 0) as fast as
    possible until killed; prints its rate."""
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import UInt8MultiArray

    from dexrl_ros.nodes import common

    rclpy.init()
    node = Node("flood_publisher")
    if size > 0:
        pub = node.create_publisher(UInt8MultiArray, "bench/flood", common.QOS_STREAM)
        msg = UInt8MultiArray(data=bytes(size))
    else:
        from dexrl_msgs.msg import BioTac, BioTacArray

        pub = node.create_publisher(BioTacArray, common.TOPIC_TACTILE, common.QOS_STREAM)
        names = ["index", "middle", "ring", "thumb"]
        msg = BioTacArray(seq=1, finger_names=names)  # an old seq: judged, never completes a frame
        fingers = []
        for name in names:
            bt = BioTac(finger_name=name, pdc=2100, tdc=2500, tac=2048)
            bt.pac = np.full(22, 2048, np.uint16)
            bt.electrodes = np.full(19, 3000, np.uint16)
            fingers.append(bt)
        msg.fingers = fingers
    n, t0 = 0, time.monotonic()
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    while not stop["now"]:
        try:
            pub.publish(msg)
        except Exception:
            pass
        n += 1
        if n % 2000 == 0:
            rclpy.spin_once(node, timeout_sec=0)
    print(json.dumps({"sent": n, "rate": n / (time.monotonic() - t0)}), flush=True)


def flood_subscriber():
    """Sub-process: receive bench/flood (raw) until killed; prints its rate."""
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import UInt8MultiArray

    from dexrl_ros.nodes import common

    rclpy.init()
    node = Node("flood_subscriber")
    count = [0]
    node.create_subscription(UInt8MultiArray, "bench/flood", lambda m: count.__setitem__(0, count[0] + 1),
                             common.QOS_STREAM, raw=True)
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    t0 = None
    while not stop["now"]:
        rclpy.spin_once(node, timeout_sec=0.05)
        if t0 is None and count[0]:
            t0 = time.monotonic()
    dt = time.monotonic() - (t0 or time.monotonic())
    print(json.dumps({"received": count[0], "rate": count[0] / dt if dt > 0 else 0.0}), flush=True)


def _proc(args, env, log):
    return subprocess.Popen(args, env=env, stdout=subprocess.PIPE, stderr=open(log, "w"), text=True,
                            start_new_session=True)


def _node(exe, env, log_dir, params):
    cmd = [str(BIN / exe), "--ros-args", "--params-file", str(ROOT / "config" / f"{exe}.yaml")]
    for k, v in params.items():
        cmd += ["-p", f"{k}:={v}"]
    return subprocess.Popen(cmd, env=env, stdout=open(Path(log_dir) / f"{exe}.log", "a"), stderr=subprocess.STDOUT,
                            start_new_session=True)


def _stop(procs, sig=signal.SIGINT, wait=15):
    for p in procs:
        if p.poll() is None:
            try:
                os.killpg(p.pid, sig)
            except ProcessLookupError:
                pass
    out = []
    for p in procs:
        try:
            o, _ = p.communicate(timeout=wait) if p.stdout else (p.wait(wait), None)
        except subprocess.TimeoutExpired:
            os.killpg(p.pid, signal.SIGKILL)
            o, _ = p.communicate() if p.stdout else (p.wait(), None)
        out.append(o)
    return out


def measure(node, trials, rate, with_graph, log_dir, env):
    """Inject `trials` over-pressure frames at `rate`; returns (estop ms, oneway ms, samples/s)."""
    import rclpy
    from geometry_msgs.msg import Point  # noqa: F401
    from std_msgs.msg import Header
    from std_srvs.srv import Trigger

    from dexrl_msgs.msg import BioTac, BioTacArray, FingertipState, SafetyStatus
    from dexrl_ros.nodes import common

    listener = subprocess.Popen([sys.executable, str(ROOT / "benchmarks" / "bench_graph.py"), "--oneway-listener",
                                 str(max(1, trials // 4))], env=env, stdout=subprocess.PIPE, text=True)
    pub_t = node.create_publisher(BioTacArray, common.TOPIC_TACTILE, common.QOS_STREAM)
    pub_f = node.create_publisher(FingertipState, common.TOPIC_FINGERTIPS, common.QOS_STREAM)
    pub_o = node.create_publisher(Header, "bench/oneway", common.QOS_STREAM)
    reset = node.create_client(Trigger, common.SRV_SAFETY_RESET)
    status = []
    sub_s = node.create_subscription(SafetyStatus, common.TOPIC_SAFETY, status.append, common.QOS_LATCHED)
    samples = [0]
    sub_ts = node.create_subscription(__import__("dexrl_msgs.msg", fromlist=["TaskState"]).TaskState,
                                      common.TOPIC_TASK_STATE, lambda _: samples.__setitem__(0, samples[0] + 1),
                                      common.QOS_STREAM, raw=True)
    names = ["index", "middle", "ring", "thumb"]

    def bad_frame():
        arr = BioTacArray(seq=1, finger_names=names)  # an old seq: never completes a frame, only trips
        fingers = []
        for name in names:
            bt = BioTac(finger_name=name, pdc=2600, tdc=2500, tac=2048)
            bt.pac = np.full(22, 2048, np.uint16)
            bt.electrodes = np.full(19, 3000, np.uint16)
            fingers.append(bt)
        arr.fingers = fingers
        return arr

    def stamp():
        from builtin_interfaces.msg import Time

        t = time.time_ns()
        return Time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)

    def spin_until(pred, timeout):
        end = time.monotonic() + timeout
        while not pred() and time.monotonic() < end:
            rclpy.spin_once(node, timeout_sec=0.001)
        return pred()

    spin_until(lambda: pub_t.get_subscription_count() and pub_o.get_subscription_count() and reset.service_is_ready()
               and status, 60)
    estop, period = [], 1.0 / rate
    good_seq = 10**17  # no-graph condition: good frames far ahead of anything
    t_start, s_start = time.monotonic(), samples[0]
    nxt = time.monotonic()
    for k in range(trials):
        if not spin_until(lambda: status and not status[-1].stopped, 3.0 if with_graph else 0.0):
            if not with_graph:  # clear it ourselves: a good frame, then a reset
                good_seq += 1
                g = bad_frame()
                g.seq = good_seq
                for f in g.fingers:
                    f.pdc = 2100
                tips = FingertipState(seq=good_seq, finger_names=names)
                from geometry_msgs.msg import Point

                tips.positions = [Point(x=0.1, y=0.03, z=0.03), Point(x=0.1, y=0.0, z=0.03),
                                  Point(x=0.1, y=-0.03, z=0.03), Point(x=0.1, y=0.02, z=0.0)]
                pub_f.publish(tips)
                pub_t.publish(g)
                spin_until(lambda: status and status[-1].judged_seq >= good_seq, 2.0)
            fut = reset.call_async(Trigger.Request())
            spin_until(fut.done, 3.0)
            spin_until(lambda: status and not status[-1].stopped, 2.0)
        spin_until(lambda: False, max(0.0, nxt - time.monotonic()))
        nxt = time.monotonic() + period
        arr = bad_frame()
        arr.header.stamp = stamp()
        pub_t.publish(arr)
        pub_o.publish(Header(stamp=stamp()))
        st = arr.header.stamp
        st_ns = st.sec * 10**9 + st.nanosec
        # this trial's trip: stopped, tripped at or after the injected frame's stamp (a stop left
        # over from an earlier trial that could not be cleared does not count)
        fresh = lambda: status and status[-1].stopped and (  # noqa: E731
            status[-1].tripped_at.sec * 10**9 + status[-1].tripped_at.nanosec >= st_ns)
        if spin_until(fresh, 2.0):
            s = status[-1].tripped_at
            estop.append(((s.sec - st.sec) * 1e9 + (s.nanosec - st.nanosec)) / 1e6)
    rate_graph = (samples[0] - s_start) / (time.monotonic() - t_start)
    for _ in range(3):
        pub_o.publish(Header(stamp=stamp()))
        spin_until(lambda: False, period)
    out = listener.communicate(timeout=60)[0]
    oneway = json.loads(out.strip().splitlines()[-1]) if out.strip() else []
    for x in (pub_t, pub_f, pub_o):
        node.destroy_publisher(x)
    node.destroy_subscription(sub_s)
    node.destroy_subscription(sub_ts)
    node.destroy_client(reset)
    return np.array(estop), np.array(oneway), rate_graph


def _fig(a):
    return {"median": round(float(np.median(a)), 3), "p99": round(float(np.percentile(a, 99)), 3),
            "n": int(a.size)} if a.size else {"median": None, "p99": None, "n": 0}


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--flood-publisher":
        return flood_publisher(int(sys.argv[2]))
    if len(sys.argv) > 1 and sys.argv[1] == "--flood-subscriber":
        return flood_subscriber()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=150)
    ap.add_argument("--rate", type=float, default=5.0, help="injected over-pressure frames per second")
    ap.add_argument("--backend", default="mujoco", choices=("mujoco", "kinematic"))
    ap.add_argument("--flood-size", type=int, default=1024)
    ap.add_argument("--conditions", default="idle,graph,flood,tflood")
    args = ap.parse_args()
    import rclpy
    from rclpy.node import Node

    from dexrl_ros.faults.domain import DomainLease, dds_env

    lease = DomainLease()
    env = dds_env(lease.domain)
    os.environ.update(env)
    log_dir = tempfile.mkdtemp(prefix="bench_faults_latency_")
    rclpy.init()
    node = Node("bench_faults_latency")
    results = {}
    conds = args.conditions.split(",")
    graph, flood = [], []
    try:
        monitor = _node("safety_monitor", env, log_dir, {"stale_timeout": 5.0, "publisher_check": "detect"})
        graph.append(monitor)
        for cond in conds:
            if cond in ("graph", "flood", "tflood") and len(graph) == 1:
                graph += [
                    _node("hand_driver", env, log_dir, {"backend": args.backend}),
                    _node("sample_collector", env, log_dir, {"output_dir": f"{log_dir}/bags"}),
                    _node("learner", env, log_dir, {"checkpoint": f"{log_dir}/ck.npz", "policy_out": "''",
                                                    "progress_csv": "''", "stop_when_converged": "false"}),
                    _node("policy_executor", env, log_dir, {"samples_per_policy": 0, "episode_id_file": f"{log_dir}/ids.json"}),
                ]
                time.sleep(8.0)  # the graph up and stepping
            if cond == "flood" and not flood:
                flood = [_proc([sys.executable, __file__, "--flood-subscriber"], env, f"{log_dir}/flood_sub.log"),
                         _proc([sys.executable, __file__, "--flood-publisher", str(args.flood_size)], env,
                               f"{log_dir}/flood_pub.log")]
                time.sleep(3.0)
            if cond == "tflood":
                if flood:
                    outs = _stop(flood, signal.SIGTERM)
                    for name, o in zip(("flood_subscriber", "flood_publisher"), outs):
                        try:
                            results.setdefault("flood", {})[name] = json.loads((o or "").strip().splitlines()[-1])
                        except (ValueError, IndexError):
                            pass
                flood = [_proc([sys.executable, __file__, "--flood-publisher", "0"], env, f"{log_dir}/tflood_pub.log")]
                time.sleep(3.0)
            estop, oneway, sps = measure(node, args.trials, args.rate, cond != "idle", log_dir, env)
            results[cond] = {"estop_ms": _fig(estop), "dds_oneway_ms": _fig(oneway), "graph_samples_per_s": round(sps, 1)}
            print(f"{cond:>6}: e-stop latency median {results[cond]['estop_ms']['median']} ms, p99 "
                  f"{results[cond]['estop_ms']['p99']} ms ({estop.size} trips); bare DDS one-way median "
                  f"{results[cond]['dds_oneway_ms']['median']} ms, p99 {results[cond]['dds_oneway_ms']['p99']} ms; "
                  f"graph {sps:.0f} samples/s", flush=True)
        if flood:
            outs = _stop(flood, signal.SIGTERM)
            key = "tflood" if "tflood" in conds else "flood"
            names = ("flood_publisher",) if key == "tflood" else ("flood_subscriber", "flood_publisher")
            for name, o in zip(names, outs):
                try:
                    results.setdefault(key, {})[name] = json.loads((o or "").strip().splitlines()[-1])
                except (ValueError, IndexError):
                    pass
            print(f" {key}: publisher {results.get(key, {}).get('flood_publisher')}")
    finally:
        node.destroy_node()
        rclpy.shutdown()
        _stop(flood, signal.SIGTERM, 5)
        _stop(graph)
        lease.release()
    print(f"(logs in {log_dir})")
    print(json.dumps(results))


if __name__ == "__main__":
    main()
