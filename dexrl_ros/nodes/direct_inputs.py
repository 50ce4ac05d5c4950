"""The safety monitor's executor: its input messages are taken directly, everything else by rclpy.

rclpy's SingleThreadedExecutor serves each message with one wait-set round built in Python over
all of the node's entities (its four inputs and their QoS events, its parameter services, the
reset service, three timers), a generator, a task and a coroutine. Measured on this machine
(benchmarks/bench_executors.py: a node with four subscriptions, their message_lost events and
three timers, messages at 4 kHz): 126 us of CPU per message, the EventsExecutor 38-40 us, this
executor 50-51 us. The monitor takes four messages per lockstep step, and it cannot use the
EventsExecutor, whose unbounded event queue lets a flood of its inputs silence its timers and
services (docs/faults.md, "Floods").

:class:`DirectInputExecutor` keeps the wait-set model, and so its bounds: every round waits on
*all* of the node's entities, from handle lists kept between rounds. When only inputs (the
subscriptions a node lists in ``direct_inputs``, an attribute of every
:class:`~dexrl_ros.nodes.common.DexrlNode`) are ready, it takes each one's first message and
calls the subscription's own callback with it (the monitor's callback then drains its queue
within its budget) -- so a direct input's callback must be a plain function of the message (no
coroutine, no message info, no callback group of its own). When anything else is ready -- a
timer, a service request, a guard condition, a QoS event -- rclpy's own executor serves every
ready entity once, timers before subscriptions; so does a pending task. So under a flood the
timers and services are served between two callback budgets, as before; they only cost less
between messages. The executor's own guard condition is not waited on (rclpy triggers it after
every callback it runs): a wake-up by it, e.g. a task created from another thread, waits for the
caller's timeout (run_node: 0.1 s).

Uses rclpy's wait-set binding (``rclpy_implementation.WaitSet``, as ``rclpy.executors`` does),
pinned with the rclpy wheel (requirements/ros.txt).
"""

from __future__ import annotations

from rclpy.executors import ShutdownException, SingleThreadedExecutor, TimeoutException
from rclpy.impl.implementation_singleton import rclpy_implementation as _rclpy
from rclpy.waitable import NumberOfEntities

#: the longest single wait [s]: run_node's own timeout is shorter; this only bounds a caller
#: that passes None
MAX_WAIT_S = 1.0


class _Entities:
    """One node's entities, as handle lists to put in a wait set each round."""

    def __init__(self, executor, nodes):
        self.inputs = {}  # handle pointer -> subscription taken directly
        self.subs, self.timers, self.services, self.clients, self.guard_objects, self.waitables = [], [], [], [], [], []
        for node in nodes:
            for sub in node.direct_inputs:  # DexrlNode's (a plain rclpy Node must be given one)
                self.inputs[sub.handle.pointer] = sub
            self.subs += [s.handle for s in node.subscriptions]
            self.timers += [t.handle for t in node.timers]
            self.services += [s.handle for s in node.services]
            self.clients += [c.handle for c in node.clients]
            self.guard_objects += list(node.guards)
            self.waitables += list(node.waitables)
        # not the executor's own guard condition: rclpy triggers it after every callback it runs,
        # so it would make each round a full one; run_node's timeout bounds a wake-up instead
        self.guards = [g.handle for g in self.guard_objects]
        n = NumberOfEntities(len(self.subs), len(self.guards), len(self.timers), len(self.clients),
                             len(self.services))
        for w in self.waitables:
            n += w.get_num_entities()
        self.wait_set = _rclpy.WaitSet(n.num_subscriptions, n.num_guard_conditions, n.num_timers,
                                       n.num_clients, n.num_services, n.num_events, executor._context.handle)
        ws = self.wait_set
        #: what each round puts in the wait set, by kind (the waitables add themselves)
        self.adds = ((ws.add_subscription, self.subs), (ws.add_timer, self.timers), (ws.add_service, self.services),
                     (ws.add_client, self.clients), (ws.add_guard_condition, self.guards))
        self.input_order = list(self.inputs.values())


class DirectInputExecutor(SingleThreadedExecutor):
    """A SingleThreadedExecutor that takes the ``direct_inputs`` of its nodes itself."""

    def __init__(self, *, context=None):
        super().__init__(context=context)
        self._entities = None
        self.direct_rounds = 0  # rounds in which only inputs were ready (for tests and benchmarks)
        self.full_rounds = 0

    def add_node(self, node):
        added = super().add_node(node)
        self._entities = None
        return added

    def remove_node(self, node):
        super().remove_node(node)
        self._entities = None

    def spin_once(self, timeout_sec=None):
        e = self._entities
        if e is None:
            e = self._entities = _Entities(self, self.get_nodes())
        if not e.inputs:
            return super().spin_once(timeout_sec)
        if self._tasks:  # a task waits (a coroutine, a future's callback): rclpy's round runs it
            return self._full_round()
        ws = e.wait_set
        try:
            ws.clear_entities()
            for add, handles in e.adds:
                for h in handles:
                    add(h)
            for w in e.waitables:
                w.add_to_wait_set(ws)
        except Exception:  # an entity destroyed since the lists were made: rclpy's round, then new lists
            return self._full_round()
        wait = MAX_WAIT_S if timeout_sec is None or timeout_sec < 0 else min(timeout_sec, MAX_WAIT_S)
        ws.wait(int(wait * 1e9))
        if self._is_shutdown or not self._context.ok():
            return
        ready = ws.get_ready_entities("subscription")
        guards = ws.get_ready_entities("guard_condition")
        events = [w.is_ready(ws) for w in e.waitables]  # every one: is_ready keeps a ready event for its take
        if (ws.get_ready_entities("timer") or ws.get_ready_entities("service") or ws.get_ready_entities("client")
                or guards or any(events) or any(p not in e.inputs for p in ready)):
            for gc in e.guard_objects:  # this wait consumed their trigger: rclpy's round triggers them again
                if gc.handle.pointer in guards:
                    gc._executor_triggered = True
            return self._full_round()
        if not ready:
            return
        self.direct_rounds += 1
        for sub in e.input_order:
            if sub.handle.pointer in ready:
                with sub.handle:
                    got = sub.handle.take_message(sub.msg_type, sub.raw)
                if got is not None:
                    sub.callback(got[0])

    def _full_round(self):
        """rclpy's own round, without waiting: every ready entity once, timers first."""
        self.full_rounds += 1
        self._entities = None  # entities may have changed: fetch them again next round
        try:
            for handler, _, _ in self._wait_for_ready_callbacks(0.0):
                handler()
                if handler.exception() is not None:
                    raise handler.exception()
        except (TimeoutException, ShutdownException):
            pass  # the round is over (with timeout 0 rclpy ends every round so) or shut down
