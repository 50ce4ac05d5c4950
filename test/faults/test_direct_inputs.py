"""The safety monitor's executor (dexrl_ros.nodes.direct_inputs) over real DDS: it takes a node's
``direct_inputs`` itself, every message once and in order, and a flood of them does not starve
the node's timers or services (the reason the monitor spins a wait-set executor at all)."""

import threading
import time

import pytest

pytest.importorskip("rclpy")

from rclpy.qos import QoSProfile, ReliabilityPolicy  # noqa: E402
from std_msgs.msg import UInt32  # noqa: E402
from std_srvs.srv import Trigger  # noqa: E402

from dexrl_ros.nodes.direct_inputs import DirectInputExecutor  # noqa: E402

QOS = QoSProfile(depth=50, reliability=ReliabilityPolicy.RELIABLE)


def _node(ctx, name):
    import rclpy

    return rclpy.create_node(name, context=ctx)


class Receiver:
    def __init__(self, ctx, timer_period=0.05):
        self.node = _node(ctx, "receiver")
        self.got = {"a": [], "b": []}
        self.ticks = 0
        self.served = 0
        self.node.direct_inputs = [
            self.node.create_subscription(UInt32, "in_a", lambda m: self.got["a"].append(m.data), QOS),
            self.node.create_subscription(UInt32, "in_b", lambda m: self.got["b"].append(m.data), QOS),
        ]
        if timer_period:  # None: no timer, so no round is a full one because a timer is due
            self.node.create_timer(timer_period, self._tick)
        self.node.create_service(Trigger, "poke", self._poke)
        self.ex = DirectInputExecutor(context=ctx)
        self.ex.add_node(self.node)

    def _tick(self):
        self.ticks += 1

    def _poke(self, req, res):
        self.served += 1
        res.success, res.message = True, f"poke {self.served}"
        return res

    def spin_until(self, done, timeout):
        end = time.monotonic() + timeout
        while not done() and time.monotonic() < end:
            self.ex.spin_once(timeout_sec=0.05)
        return done()


def _wait_matched(pubs, timeout=10.0):
    end = time.monotonic() + timeout
    while time.monotonic() < end:
        if all(p.get_subscription_count() >= 1 for p in pubs):
            return
        time.sleep(0.05)
    raise AssertionError("the receiver's subscriptions were not matched")


def test_every_direct_input_message_arrives_once_in_order(rclpy_context):
    rx = Receiver(rclpy_context)
    tx = _node(rclpy_context, "sender")
    pubs = {k: tx.create_publisher(UInt32, f"in_{k}", QOS) for k in "ab"}
    _wait_matched(pubs.values())
    n = 300

    def send():
        for i in range(n):
            for p in pubs.values():
                p.publish(UInt32(data=i))
            time.sleep(0.001)

    t = threading.Thread(target=send)
    t.start()
    assert rx.spin_until(lambda: all(len(v) == n for v in rx.got.values()), 30.0), \
        {k: len(v) for k, v in rx.got.items()}
    t.join()
    assert rx.got == {"a": list(range(n)), "b": list(range(n))}
    assert rx.ex.direct_rounds > 0  # the inputs were taken directly, not only through rclpy's rounds
    assert rx.ticks > 0 and rx.ex.full_rounds > 0  # ... and the timer still ran
    rx.node.destroy_node()
    tx.destroy_node()


@pytest.mark.parametrize("timer_period", [0.05, None], ids=["with_timer", "service_only"])
def test_a_flood_of_direct_inputs_does_not_starve_timers_or_services(rclpy_context, timer_period):
    import rclpy

    rx = Receiver(rclpy_context, timer_period=timer_period)
    flood_ctx = rclpy.context.Context()
    rclpy.init(context=flood_ctx)  # a separate flooding participant, as an attacker would be
    try:
        tx = _node(flood_ctx, "flooder")
        pub = tx.create_publisher(UInt32, "in_a", QOS)
        cl_node = _node(flood_ctx, "caller")
        client = cl_node.create_client(Trigger, "poke")
        _wait_matched([pub])
        stop = threading.Event()

        def flood():
            i = 0
            while not stop.is_set():
                pub.publish(UInt32(data=i % 2**32))
                i += 1

        flooder = threading.Thread(target=flood, daemon=True)
        flooder.start()
        rx.spin_until(lambda: len(rx.got["a"]) > 2000, 20.0)  # the flood is on
        ticks0 = rx.ticks
        spun = threading.Event()

        def spin_rx():
            end = time.monotonic() + 2.0
            while time.monotonic() < end:
                rx.ex.spin_once(timeout_sec=0.05)
            spun.set()

        spinner = threading.Thread(target=spin_rx)
        spinner.start()
        assert client.wait_for_service(timeout_sec=5.0)
        fut = client.call_async(Trigger.Request())
        from rclpy.executors import SingleThreadedExecutor

        cl_ex = SingleThreadedExecutor(context=flood_ctx)
        cl_ex.add_node(cl_node)
        cl_ex.spin_until_future_complete(fut, timeout_sec=5.0)
        spinner.join()
        stop.set()
        flooder.join(5.0)
        if timer_period:  # 2 s of flood at a 20 Hz timer: 40 ticks due; a starved timer gets none
            assert rx.ticks - ticks0 >= 10, f"{rx.ticks - ticks0} timer ticks in 2 s of flood"
        assert fut.done() and fut.result().success, "the service was not served during the flood"
        assert rx.served >= 1
        assert rx.ex.direct_rounds > 0
    finally:
        flood_ctx.try_shutdown()
        rx.node.destroy_node()


def test_guard_conditions_and_tasks_run_between_direct_inputs(rclpy_context):
    """What the monitor does not use today, but the executor promises: a node's guard condition
    and a task (a future's callback) run, though only inputs wake the wait otherwise."""
    rx = Receiver(rclpy_context, timer_period=None)
    fired = []
    gc = rx.node.create_guard_condition(lambda: fired.append(1))
    for _ in range(3):
        rx.ex.spin_once(timeout_sec=0.05)
    for k in range(5):
        gc.trigger()
        assert rx.spin_until(lambda: len(fired) == k + 1, 2.0), f"guard trigger {k + 1}: ran {len(fired)} times"
    ran = []

    async def job():
        ran.append(1)

    rx.ex.create_task(job)
    assert rx.spin_until(lambda: ran, 2.0), "a task created on the executor did not run"
    rx.node.destroy_node()


def test_an_entity_destroyed_between_rounds_does_not_stop_the_spin(rclpy_context):
    """The executor keeps its handle lists between rounds: a timer destroyed meanwhile makes the
    next round rclpy's own, with new lists, and inputs and the other timer go on."""
    rx = Receiver(rclpy_context, timer_period=0.3)  # slow timers: rounds without one due
    doomed = []
    extra = rx.node.create_timer(0.2, lambda: doomed.append(1))
    tx = _node(rclpy_context, "sender")
    pub = tx.create_publisher(UInt32, "in_a", QOS)
    _wait_matched([pub])
    assert rx.spin_until(lambda: doomed and rx.ticks, 5.0)
    # a direct round last, so that the executor's lists are kept (a full round drops them)
    pub.publish(UInt32(data=10**6))
    assert rx.spin_until(lambda: rx.got["a"] and rx.ex._entities is not None, 5.0)
    assert extra.handle in rx.ex._entities.timers
    rx.got["a"].clear()
    rx.node.destroy_timer(extra)
    ticks0, fired = rx.ticks, len(doomed)
    for i in range(50):
        pub.publish(UInt32(data=i))
        rx.ex.spin_once(timeout_sec=0.01)
    assert rx.spin_until(lambda: len(rx.got["a"]) == 50 and rx.ticks > ticks0 + 1, 10.0), \
        (len(rx.got["a"]), rx.ticks - ticks0)
    assert rx.got["a"] == list(range(50))
    assert len(doomed) == fired  # the destroyed timer never ran again
    rx.node.destroy_node()
    tx.destroy_node()
