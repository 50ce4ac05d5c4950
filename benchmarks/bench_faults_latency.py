"""E-stop latency of the safety monitor under load (issue 7 item 3, issue 11 floods; not a test).

Conditions, each in the same run as a bare one-way DDS latency measured at the same time:

  idle    the safety monitor alone (as benchmarks/bench_graph.py measures it)
  graph   the whole graph running at full lockstep speed (MuJoCo by default): the monitor judges
          every driver frame while the over-pressure frames are injected
  flood   the graph plus an extra publisher flooding an unrelated topic (bench/flood, 1 KiB
          messages, as fast as it can, to a subscriber in another process)

In these three the bench injects over-pressure tactile frames from its own node; e-stop latency =
SafetyStatus.tripped_at minus the injected frame's header stamp (both wall clock, same machine),
as in bench_graph.latencies(), and the monitor runs with ``publisher_check:=detect`` (the
injected frames come from a foreign node). After each trip the graph clears the stop itself
(the executor resets the hand and the monitor); without a graph the bench resets it.

The flood conditions of issue 11 use a REAL over-pressure of the driver's own frames instead
(its test hook ``test/fault_pdc_offset`` raises the published pdc by 600 counts; its own hard
limit, on the true pressure, stays quiet), each on a fresh graph with the driver's command log:

  hook            no flood: the baseline of this method
  tflood_detect   a publisher floods ``tactile`` with valid frames as fast as it can, all the
                  time; the monitor runs with ``publisher_check:=detect input_check:=detect``, so
                  the flood itself is no stop and the over-pressure must stop the hand
  tflood_enforce  the defaults (publisher and input checks enforced): each trial starts a
                  flooding publisher, and the flood itself must stop the hand

Latency from the hand's point of view (the driver's command log): onset = when the driver
published its first over-pressure frame (the log entry before the first one that decided on an
over-pressure frame; the fault's send time if that is later) or the flooder's first publish; the
figure is the first refused decision after the onset (hook conditions) or the last command
applied after it (tflood_enforce: 0 when none was). Commands applied on an over-pressure frame
are counted (must be 0). From the monitor's point of view: the first status whose stop latched
after the onset (tripped_at - onset), with its reason; "trips seen" counts the trials where the
monitor's own verdict (over-pressure, or a flood reason) arrived within 2 s, not only the
driver's fallbacks (no verdict within monitor_timeout).

Usage: .venv/bin/python benchmarks/bench_faults_latency.py [--trials N] [--rate HZ]
       [--backend mujoco|kinematic] [--conditions idle,graph,flood,hook,tflood_detect,tflood_enforce]
       [--hook-trials N] [--flood-name NODE]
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


def flood_publisher(size, name="flood_publisher", min_subscribers=1):
    """Sub-process: publish bench/flood (size > 0) or valid tactile frames (size 0) as fast as
    possible until killed; tactile: waits until it matched a subscriber and prints the wall time
    of its first publish; at the end prints its rate."""
    import rclpy
    from rclpy.node import Node
    from std_msgs.msg import UInt8MultiArray

    from dexrl_ros.nodes import common

    rclpy.init()
    node = Node(name)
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
    stop = {"now": False}
    signal.signal(signal.SIGTERM, lambda *_: stop.update(now=True))
    if size == 0:
        while not stop["now"] and pub.get_subscription_count() < int(min_subscribers):
            rclpy.spin_once(node, timeout_sec=0.01)
        print(json.dumps({"first_publish_wall": time.time()}), flush=True)
    n, t0 = 0, time.monotonic()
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


# ---------------------------------------------------------------------------------------------
# issue 11: a real over-pressure (the driver's test hook) and tactile floods, from the hand's view
# ---------------------------------------------------------------------------------------------
FAULT_OFFSET = 600.0  # counts added to the published pdc: 2100 + 600 is far over 2280


def hook_graph(env, log_dir, tag, backend, monitor_params):
    """A fresh graph whose driver has its test hooks and a command log; returns (procs, log path)."""
    d = Path(log_dir) / tag
    d.mkdir(parents=True, exist_ok=True)
    log = d / "command_log.jsonl"
    procs = [
        _node("safety_monitor", env, d, dict({"stale_timeout": 0.5}, **monitor_params)),
        _node("hand_driver", env, d, {"backend": backend, "test_hooks": "true", "command_log": str(log)}),
        _node("sample_collector", env, d, {"output_dir": f"{d}/bags"}),
        _node("learner", env, d, {"checkpoint": f"{d}/ck.npz", "policy_out": "''", "progress_csv": "''",
                                  "stop_when_converged": "false"}),
        _node("policy_executor", env, d, {"samples_per_policy": 0, "episode_id_file": f"{d}/ids.json"}),
    ]
    return procs, log


def _entries(path):
    out = []
    try:
        text = Path(path).read_text()
    except OSError:
        return out
    for line in text.splitlines():
        try:
            out.append(json.loads(line))
        except ValueError:
            pass
    return out


class _Rig:
    """The bench node's view of a hook graph: statuses, the fault hook, a paced bare one-way stream."""

    def __init__(self, node, log_path, env, oneway_count):
        from std_msgs.msg import Float64, Header

        from dexrl_msgs.msg import SafetyStatus
        from dexrl_ros.nodes import common

        self.node, self.log_path, self.Header = node, log_path, Header
        self.status = []  # (monotonic receive time, msg)
        self.sub = node.create_subscription(SafetyStatus, common.TOPIC_SAFETY,
                                            lambda m: self.status.append((time.monotonic(), m)), common.QOS_LATCHED)
        self.pub_fault = node.create_publisher(Float64, "test/fault_pdc_offset", common.QOS_STREAM)
        self.pub_o = node.create_publisher(Header, "bench/oneway", common.QOS_STREAM)
        self.Float64 = Float64
        quarter = max(1, (oneway_count + 3) // 4)  # the listener waits for 4x its argument
        self.listener = subprocess.Popen([sys.executable, str(ROOT / "benchmarks" / "bench_graph.py"),
                                          "--oneway-listener", str(quarter)], env=env, stdout=subprocess.PIPE,
                                         text=True)
        self.oneway_left, self.oneway_next, self.pumping = 4 * quarter, 0.0, True

    def spin_until(self, pred, timeout):
        import rclpy

        end = time.monotonic() + timeout
        while True:
            now = time.monotonic()
            if (self.pumping and self.oneway_left > 0 and now >= self.oneway_next
                    and self.pub_o.get_subscription_count()):
                t = time.time_ns()
                from builtin_interfaces.msg import Time

                self.pub_o.publish(self.Header(stamp=Time(sec=t // 1_000_000_000, nanosec=t % 1_000_000_000)))
                self.oneway_left -= 1
                self.oneway_next = now + 0.2
            if pred():
                return True
            if now > end:
                return False
            rclpy.spin_once(self.node, timeout_sec=0.002)

    def fault(self, offset):
        self.pub_fault.publish(self.Float64(data=float(offset)))

    def applied_since(self, t0):
        return sum(1 for e in _entries(self.log_path) if e["applied"] and e["wall"] >= t0)

    def running(self, timeout, n=5):
        """Commands applied again (n of them) and the monitor not stopped."""
        t = time.time()
        return self.spin_until(lambda: self.applied_since(t) >= n and self.status and not self.status[-1][1].stopped,
                               timeout)

    def trip_after(self, onset_wall):
        """(tripped_at - onset [ms], reason) of the first stop latched at or after the onset."""
        for _, m in self.status:
            if m.stopped:
                t = m.tripped_at.sec + m.tripped_at.nanosec * 1e-9
                if t >= onset_wall - 1e-4:
                    return (t - onset_wall) * 1e3, int(m.reason)
        return None

    def finish(self):
        self.pumping = True
        self.spin_until(lambda: self.oneway_left <= 0, 60)
        out = self.listener.communicate(timeout=60)[0]
        self.node.destroy_subscription(self.sub)
        self.node.destroy_publisher(self.pub_fault)
        self.node.destroy_publisher(self.pub_o)
        return json.loads(out.strip().splitlines()[-1]) if out.strip() else []


def measure_hook(node, trials, log_path, env, pdc_emergency=2280.0):
    """Real over-pressure trials through the driver's hook; the hand's and the monitor's view."""
    rig = _Rig(node, log_path, env, max(5, trials))
    hand, mon, applied_over, seen, reasons_first = [], [], 0, 0, {}
    rig.spin_until(lambda: rig.pub_fault.get_subscription_count() and rig.status, 30)
    t_start = time.time()
    for _ in range(trials):
        if not rig.running(20):
            continue
        t_fault = time.time()
        rig.fault(FAULT_OFFSET)
        over = lambda: [e for e in _entries(log_path) if e["wall"] >= t_fault and e["max_pdc"] > pdc_emergency]  # noqa: E731
        rig.spin_until(lambda: over() and rig.trip_after(t_fault), 3.0)
        rig.spin_until(lambda: False, 0.3)
        ents = _entries(log_path)
        first = next((i for i, e in enumerate(ents) if e["wall"] >= t_fault and e["max_pdc"] > pdc_emergency), None)
        rig.fault(0.0)
        if first is None:
            continue
        onset = max(t_fault, ents[first - 1]["wall"] if first > 0 else t_fault)
        applied_over += sum(1 for e in ents[first:] if e["applied"] and e["max_pdc"] > pdc_emergency)
        hand.append((ents[first]["wall"] - onset) * 1e3)
        reasons_first[ents[first]["reason"]] = reasons_first.get(ents[first]["reason"], 0) + 1
        trip = rig.trip_after(onset)
        if trip is not None and trip[0] < 2000 and trip[1] == 1:  # reasons.OVER_PRESSURE
            mon.append(trip[0])
            seen += 1
    t_end = time.time()
    oneway = rig.finish()
    applied = sum(1 for e in _entries(log_path) if e["applied"] and t_start <= e["wall"] < t_end)
    rate = applied / max(t_end - t_start, 1e-9)
    return {"hand_ms": np.array(hand), "monitor_ms": np.array(mon), "oneway_ms": np.array(oneway),
            "graph_applied_per_s": round(rate, 1), "applied_on_over_pressure": applied_over, "trips_seen": seen,
            "trials": trials,
            "first_decision_reasons": {str(k): v for k, v in sorted(reasons_first.items())}}


def measure_flood_onset(node, trials, log_path, env, flood_name):
    """Each trial starts a tactile flooder: how soon the flood itself stops the hand."""
    rig = _Rig(node, log_path, env, max(5, 3 * trials))
    rig.pumping = False  # bare one-way latency only while a flood runs
    hand, mon, why, seen, rates = [], [], {}, 0, []
    rig.spin_until(lambda: rig.status, 30)
    for _ in range(trials):
        if not rig.running(30):
            continue
        # onset: its first publish once all three readers of tactile (monitor, executor, collector) matched
        fl = _proc([sys.executable, __file__, "--flood-publisher", "0", flood_name, "3"], env,
                   f"{Path(log_path).parent}/flood_publisher.log")
        try:
            import select

            ready = select.select([fl.stdout], [], [], 30.0)[0]
            onset = json.loads(fl.stdout.readline() if ready else "")["first_publish_wall"]
        except (ValueError, KeyError):
            _stop([fl], signal.SIGTERM)
            continue
        rig.pumping = True
        rig.spin_until(lambda: rig.trip_after(onset), 3.0)
        rig.spin_until(lambda: False, 0.5)
        rig.pumping = False
        t_end = time.time()
        out = _stop([fl], signal.SIGTERM)[0] or ""
        try:
            rates.append(json.loads(out.strip().splitlines()[-1])["rate"])
        except (ValueError, IndexError, KeyError):
            pass
        ents = [e for e in _entries(log_path) if onset <= e["wall"] < t_end]
        applied = [e["wall"] for e in ents if e["applied"]]
        hand.append((max(applied) - onset) * 1e3 if applied else 0.0)
        trip = rig.trip_after(onset)
        if trip is not None and trip[0] < 2000:
            mon.append(trip[0])
            why[trip[1]] = why.get(trip[1], 0) + 1
            seen += 1
    oneway = rig.finish()
    return {"hand_ms": np.array(hand), "monitor_ms": np.array(mon), "oneway_ms": np.array(oneway),
            "trips_seen": seen, "trials": trials, "stop_reasons": {str(k): v for k, v in sorted(why.items())},
            "flood_rate_msg_s": round(float(np.median(rates)), 0) if rates else None}


def _fig(a):
    return {"median": round(float(np.median(a)), 3), "p99": round(float(np.percentile(a, 99)), 3),
            "n": int(a.size)} if a.size else {"median": None, "p99": None, "n": 0}


HOOK_CONDITIONS = {
    # condition: (monitor parameters, flood all the time)
    "hook": ({}, False),
    "tflood_detect": ({"publisher_check": "detect", "input_check": "detect"}, True),
    "tflood_enforce": ({}, False),
}


def _last_json(text):
    try:
        return json.loads((text or "").strip().splitlines()[-1])
    except (ValueError, IndexError):
        return None


def _hook_condition(cond, node, env, log_dir, args):
    monitor_params, flood_all = HOOK_CONDITIONS[cond]
    procs, log = hook_graph(env, log_dir, cond, args.backend, monitor_params)
    flood = []
    try:
        t0 = time.time()
        deadline = time.monotonic() + 60
        while time.monotonic() < deadline and sum(1 for e in _entries(log) if e["applied"] and e["wall"] >= t0) < 20:
            time.sleep(0.2)  # the graph up and stepping
        if flood_all:
            flood = [_proc([sys.executable, __file__, "--flood-publisher", "0", args.flood_name], env,
                           f"{log_dir}/{cond}_flood_pub.log")]
            time.sleep(3.0)
        if cond == "tflood_enforce":
            r = measure_flood_onset(node, args.hook_trials, log, env, args.flood_name)
        else:
            r = measure_hook(node, args.hook_trials, log, env)
        if flood:
            out = _last_json(_stop(flood, signal.SIGTERM)[0])
            r["flood_rate_msg_s"] = round(out["rate"], 0) if out else None
            flood = []
    finally:
        _stop(flood, signal.SIGTERM, 5)
        _stop(procs)
    res = {"hand_ms": _fig(r.pop("hand_ms")), "monitor_ms": _fig(r.pop("monitor_ms")),
           "dds_oneway_ms": _fig(r.pop("oneway_ms")), **r}
    print(f"{cond:>14}: hand view median {res['hand_ms']['median']} ms, p99 {res['hand_ms']['p99']} ms; monitor "
          f"view median {res['monitor_ms']['median']} ms, p99 {res['monitor_ms']['p99']} ms; trips seen "
          f"{res['trips_seen']}/{res['trials']}; bare DDS one-way median {res['dds_oneway_ms']['median']} ms, p99 "
          f"{res['dds_oneway_ms']['p99']} ms; "
          f"{json.dumps({k: v for k, v in r.items() if k not in ('trips_seen', 'trials')})}",
          flush=True)
    return res


def main():
    if len(sys.argv) > 1 and sys.argv[1] == "--flood-publisher":
        return flood_publisher(int(sys.argv[2]), *(sys.argv[3:5]))
    if len(sys.argv) > 1 and sys.argv[1] == "--flood-subscriber":
        return flood_subscriber()
    ap = argparse.ArgumentParser(description=__doc__.split("\n\n")[0])
    ap.add_argument("--trials", type=int, default=150)
    ap.add_argument("--rate", type=float, default=5.0, help="injected over-pressure frames per second")
    ap.add_argument("--backend", default="mujoco", choices=("mujoco", "kinematic"))
    ap.add_argument("--flood-size", type=int, default=1024)
    ap.add_argument("--conditions", default="idle,graph,flood,hook,tflood_detect,tflood_enforce")
    ap.add_argument("--hook-trials", type=int, default=40, help="trials of each hook / tactile-flood condition")
    ap.add_argument("--flood-name", default="flood_publisher", help="node name of the tactile flooder")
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
    results = {"load_before": os.getloadavg()}
    conds = args.conditions.split(",")
    unknown = [c for c in conds if c not in ("idle", "graph", "flood") and c not in HOOK_CONDITIONS]
    if unknown:
        ap.error(f"unknown condition(s) {', '.join(unknown)}")
    graph, flood = [], []
    try:
        for cond in conds:
            if cond in HOOK_CONDITIONS:
                _stop(flood, signal.SIGTERM, 5)
                _stop(graph)
                graph, flood = [], []
                results[cond] = _hook_condition(cond, node, env, log_dir, args)
                continue
            if not graph:
                graph.append(_node("safety_monitor", env, log_dir, {"stale_timeout": 5.0, "publisher_check": "detect"}))
            if cond in ("graph", "flood") and len(graph) == 1:
                graph += [
                    _node("hand_driver", env, log_dir, {"backend": args.backend}),
                    _node("sample_collector", env, log_dir, {"output_dir": f"{log_dir}/bags"}),
                    _node("learner", env, log_dir, {"checkpoint": f"{log_dir}/ck.npz", "policy_out": "''",
                                                    "progress_csv": "''", "stop_when_converged": "false"}),
                    _node("policy_executor", env, log_dir,
                          {"samples_per_policy": 0, "episode_id_file": f"{log_dir}/ids.json"}),
                ]
                time.sleep(8.0)  # the graph up and stepping
            if cond == "flood" and not flood:
                flood = [_proc([sys.executable, __file__, "--flood-subscriber"], env, f"{log_dir}/flood_sub.log"),
                         _proc([sys.executable, __file__, "--flood-publisher", str(args.flood_size)], env,
                               f"{log_dir}/flood_pub.log")]
                time.sleep(3.0)
            estop, oneway, sps = measure(node, args.trials, args.rate, cond != "idle", log_dir, env)
            results[cond] = {"estop_ms": _fig(estop), "dds_oneway_ms": _fig(oneway),
                             "graph_samples_per_s": round(sps, 1)}
            print(f"{cond:>6}: e-stop latency median {results[cond]['estop_ms']['median']} ms, p99 "
                  f"{results[cond]['estop_ms']['p99']} ms ({estop.size} trips); bare DDS one-way median "
                  f"{results[cond]['dds_oneway_ms']['median']} ms, p99 {results[cond]['dds_oneway_ms']['p99']} ms; "
                  f"graph {sps:.0f} samples/s", flush=True)
            if cond == "flood":
                outs = _stop(flood, signal.SIGTERM)
                flood = []
                for name, o in zip(("flood_subscriber", "flood_publisher"), outs):
                    results["flood"][name] = _last_json(o)
                print(f" flood: publisher {results['flood'].get('flood_publisher')}")
    finally:
        node.destroy_node()
        rclpy.shutdown()
        _stop(flood, signal.SIGTERM, 5)
        _stop(graph)
        lease.release()
    results["load_after"] = os.getloadavg()
    print(f"(logs in {log_dir}; load average before {results['load_before']}, after {results['load_after']})")
    print(json.dumps(results))


if __name__ == "__main__":
    main()
