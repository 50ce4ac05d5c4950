"""What every dexrl_ros node shares: parameter declaration with descriptors and validation,
QoS profiles, topic names, and the ``main()`` wrapper (init, spin, clean shutdown).

Every node is a :class:`DexrlNode`: the small interface ``run_node`` drives (``shutdown_requested``,
``exit_code``, ``close()``), all of it set in ``__init__``.

Each node module lists its parameters as a tuple of :class:`Param`. ``declare_params`` declares
them all with a ``ParameterDescriptor`` (description, numeric range, read_only), validates the
values it got from the parameter file and ``-p`` overrides, and rejects names that the node does
not know (a typo in a parameter file is an error, not a silently ignored line). Problems raise
:class:`ParameterError`, which ``run_node`` prints as one clear line and exits 2.
"""

from __future__ import annotations

import array
import math
import signal
import sys
import time
from dataclasses import dataclass
from typing import Any, Sequence

from rcl_interfaces.msg import FloatingPointRange, IntegerRange, ParameterDescriptor, SetParametersResult
from rclpy.node import Node
from rclpy.qos import DurabilityPolicy, HistoryPolicy, QoSProfile, ReliabilityPolicy

# ---------------------------------------------------------------------------------------------
# Topic and service names (relative: a namespace, e.g. -r __ns:=/hand1, moves the whole graph)
# ---------------------------------------------------------------------------------------------
TOPIC_JOINT_STATES = "joint_states"  # sensor_msgs/JointState
TOPIC_TACTILE = "tactile"  # dexrl_msgs/BioTacArray
TOPIC_FINGERTIPS = "fingertips"  # dexrl_msgs/FingertipState
TOPIC_COMMAND = "command"  # dexrl_msgs/FingertipCommand
TOPIC_SAFETY = "safety/status"  # dexrl_msgs/SafetyStatus
TOPIC_TASK_STATE = "task_state"  # dexrl_msgs/TaskState
TOPIC_POLICY = "policy"  # dexrl_msgs/PolicyParams
TOPIC_EPISODES = "episodes"  # dexrl_msgs/EpisodeSummary
TOPIC_PROGRESS = "learner/progress"  # dexrl_msgs/LearnerProgress
TOPIC_DIAGNOSTICS = "/diagnostics"  # diagnostic_msgs/DiagnosticArray
SRV_HAND_RESET = "hand/reset"  # dexrl_msgs/ResetEpisode
SRV_SAFETY_RESET = "safety/reset"  # std_srvs/Trigger

# ---------------------------------------------------------------------------------------------
# QoS
# ---------------------------------------------------------------------------------------------
#: latched state: the latest value reaches late joiners (policy, safety status)
QOS_LATCHED = QoSProfile(
    depth=1,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)
#: the per-step data path (sensor frames, commands, task states): reliable, so that lockstep
#: never loses a step, with a queue deep enough for a slow recorder
QOS_STREAM = QoSProfile(
    depth=1000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.VOLATILE,
    history=HistoryPolicy.KEEP_LAST,
)
#: the learning data (task states): reliable and TRANSIENT_LOCAL with a deep KEEP_LAST history
#: (about 30 s of lockstep samples). A recorder that matches late -- started after the executor,
#: or restarted after a crash -- first receives the samples it missed, so the episodes run
#: meanwhile are recorded too. KEEP_LAST never blocks the publisher: with KEEP_ALL a recorder
#: killed with -9 made every publish block until DDS declared it dead (up to the participant
#: lease, 20 s), stalling the control loop. A reader must ask for TRANSIENT_LOCAL to get the
#: history (volatile readers such as test probes see live samples only); publishers of task
#: states must offer TRANSIENT_LOCAL, or the recorder does not match them.
QOS_SAMPLES = QoSProfile(
    depth=10000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)
#: episode summaries and learner progress: rare, must not be lost, late joiners may catch up.
#: Deep: a learner busy with an iteration for seconds must find every episode announced meanwhile.
QOS_EVENTS = QoSProfile(
    depth=5000,
    reliability=ReliabilityPolicy.RELIABLE,
    durability=DurabilityPolicy.TRANSIENT_LOCAL,
    history=HistoryPolicy.KEEP_LAST,
)


# ---------------------------------------------------------------------------------------------
# The node interface run_node drives
# ---------------------------------------------------------------------------------------------
class DexrlNode(Node):
    """What every dexrl_ros node is: an rclpy Node with the few things :func:`run_node` uses.

    ``shutdown_requested`` ends the spin loop after the callback in progress (set it with
    :meth:`request_shutdown`; a worker thread may call it), ``exit_code`` is then the process's
    exit code, and :meth:`close` releases what the node holds (files, the simulator, threads): it
    is called once, while the context is still valid, so a node may still publish in it.
    ``direct_inputs`` lists the subscriptions a :class:`dexrl_ros.nodes.direct_inputs.DirectInputExecutor`
    takes itself (the safety monitor's inputs); other executors ignore it."""

    def __init__(self, node_name: str, **kwargs):
        super().__init__(node_name, **kwargs)
        self.shutdown_requested = False
        self.exit_code = 0
        self.direct_inputs = []

    def request_shutdown(self, exit_code: int = 0):
        """Let run_node end the spin loop and exit with ``exit_code``."""
        self.exit_code = int(exit_code)  # before the flag: run_node reads it once the flag is seen
        self.shutdown_requested = True

    def close(self):
        """Release what the node holds; called once by run_node. Nothing to release here."""

    def parameter_override_names(self) -> set:
        """Names given a value in a parameter file or with ``-p`` (declared or not). rclpy 7 has no
        public API for this; ``Node.__init__`` always sets ``_parameter_overrides`` (a dict)."""
        return set(self._parameter_overrides)


# ---------------------------------------------------------------------------------------------
# Parameters
# ---------------------------------------------------------------------------------------------
class ParameterError(ValueError):
    """A parameter is missing, of the wrong type, out of range, or unknown."""


@dataclass(frozen=True)
class Param:
    """One node parameter: its default fixes its type (float, int, bool, str, or a list of
    float/int/str). ``choices`` restricts strings; ``low``/``high`` bound numbers (inclusive)."""

    name: str
    default: Any
    description: str
    low: float | None = None
    high: float | None = None
    read_only: bool = False
    choices: tuple | None = None
    length: int | None = None  # exact length for list parameters

    def descriptor(self) -> ParameterDescriptor:
        text = self.description
        if self.choices:
            text += " One of: " + ", ".join(map(str, self.choices)) + "."
        d = ParameterDescriptor(name=self.name, description=text, read_only=self.read_only)
        if isinstance(self.default, bool):
            return d
        if isinstance(self.default, float) and (self.low is not None or self.high is not None):
            d.floating_point_range = [
                FloatingPointRange(
                    from_value=float(self.low if self.low is not None else -sys.float_info.max),
                    to_value=float(self.high if self.high is not None else sys.float_info.max),
                    step=0.0,
                )
            ]
        elif isinstance(self.default, int) and (self.low is not None or self.high is not None):
            d.integer_range = [
                IntegerRange(
                    from_value=int(self.low if self.low is not None else -(2**63)),
                    to_value=int(self.high if self.high is not None else 2**63 - 1),
                    step=1,
                )
            ]
        return d

    def check(self, value: Any) -> Any:
        """Validate one value (type, range, choices, finiteness); return it normalised."""
        kind = type(self.default)
        if kind is float and isinstance(value, int) and not isinstance(value, bool):
            value = float(value)
        if kind is list:
            if isinstance(value, array.array) or type(value).__name__ == "ndarray":
                value = value.tolist()  # rclpy hands live double/int arrays over as array('d') / array('q')
            if not isinstance(value, (list, tuple)):
                raise ParameterError(f"parameter '{self.name}' must be a list, got {value!r}")
            value = list(value)
            if self.length is not None and len(value) != self.length:
                raise ParameterError(
                    f"parameter '{self.name}' must have {self.length} entries, got {len(value)}"
                )
            elem = type(self.default[0]) if self.default else None
            if elem is float:
                value = [float(v) if isinstance(v, int) and not isinstance(v, bool) else v for v in value]
            if elem is not None and not all(isinstance(v, elem) and not isinstance(v, bool) for v in value):
                raise ParameterError(f"parameter '{self.name}' must be a list of {elem.__name__}, got {value!r}")
            for v in value:
                self._check_number(v)
            return value
        if not isinstance(value, kind) or (kind is not bool and isinstance(value, bool)):
            raise ParameterError(
                f"parameter '{self.name}' must be of type {kind.__name__}, got {type(value).__name__} {value!r}"
            )
        self._check_number(value)
        if self.choices is not None and value not in self.choices:
            raise ParameterError(
                f"parameter '{self.name}' is {value!r}; it must be one of {', '.join(map(repr, self.choices))}"
            )
        return value

    def _check_number(self, v):
        if isinstance(v, bool) or not isinstance(v, (int, float)):
            return
        if isinstance(v, float) and not math.isfinite(v):
            raise ParameterError(f"parameter '{self.name}' must be finite, got {v!r}")
        if self.low is not None and v < self.low:
            raise ParameterError(f"parameter '{self.name}' is {v!r}, below its minimum {self.low!r}")
        if self.high is not None and v > self.high:
            raise ParameterError(f"parameter '{self.name}' is {v!r}, above its maximum {self.high!r}")


# names rclpy declares by itself
_BUILTIN_PARAMS = {"use_sim_time", "start_type_description_service"}


def declare_params(node: DexrlNode, specs: Sequence[Param]) -> dict:
    """Declare ``specs`` on ``node``; return {name: validated value}.

    Raises ParameterError naming the parameter for a wrong type, an out-of-range value, or a
    parameter given in the file / on the command line that the node does not declare.
    """
    known = {p.name for p in specs}
    unknown = sorted(node.parameter_override_names() - known - _BUILTIN_PARAMS)
    if unknown:
        raise ParameterError(
            f"node '{node.get_name()}' has no parameter(s) {', '.join(map(repr, unknown))} "
            f"(known: {', '.join(sorted(known))})"
        )
    values = {}
    for p in specs:
        try:
            param = node.declare_parameter(p.name, p.default, p.descriptor())
        except Exception as exc:  # rclpy raises its own types for wrong types / ranges
            raise ParameterError(f"parameter '{p.name}': {exc}") from None
        values[p.name] = p.check(param.value)
    return values


def live_params(node, specs: Sequence[Param], values: dict, on_change=None, validate=None):
    """Let non-read-only parameters change at run time (ros2 param set), the way ros2/demos
    ``set_parameters_callback.py`` does it: the on-set callback only *validates* (each value
    with its Param checks, then the whole staged set with ``validate(candidate) -> error text or
    ''``, where a node states its cross-parameter floors); the post-set callback, which runs only
    after rclpy accepted the change, writes the values into ``values`` and calls
    ``on_change(name, value)``. A refused change leaves everything as it was."""
    by_name = {p.name: p for p in specs}

    def on_set(params):
        staged = {}
        for prm in params:
            spec = by_name.get(prm.name)
            if spec is None:
                continue
            try:
                staged[prm.name] = spec.check(prm.value)
            except ParameterError as exc:
                return SetParametersResult(successful=False, reason=str(exc))
        if validate is not None and staged:
            problem = validate(dict(values, **staged))
            if problem:
                return SetParametersResult(successful=False, reason=problem)
        return SetParametersResult(successful=True)

    def post_set(params):
        staged = {prm.name: by_name[prm.name].check(prm.value) for prm in params if prm.name in by_name}
        values.update(staged)
        if on_change:
            for k, v in staged.items():
                on_change(k, v)

    node.add_on_set_parameters_callback(on_set)
    node.add_post_set_parameters_callback(post_set)


# ---------------------------------------------------------------------------------------------
# Publisher integrity (the pure rules: dexrl_ros.integrity)
# ---------------------------------------------------------------------------------------------
PUBLISHER_CHECK_PARAM = Param(
    "publisher_check", "enforce", "What a foreign publisher on a checked topic does: enforce (a stop / no "
    "command while it is there) or detect (logged only: benchmarks, replays). Never settable live.",
    choices=("enforce", "detect"), read_only=True)

#: how often the publishers of the checked topics are looked up [s] (~40 us a lookup)
INTEGRITY_PERIOD = 0.2


class PublisherGuard:
    """Polls ``get_publishers_info_by_topic`` for some topics and reports each topic's verdict
    change to ``on_verdict(topic, ok, text)`` (once per change; logged by the node)."""

    def __init__(self, node, expected_by_topic: dict, on_verdict, duplicate_grace=None):
        from dexrl_ros import integrity

        self._integrity = integrity
        self.node = node
        ns = node.get_namespace()
        self.checks = {}
        for topic, names in expected_by_topic.items():
            kw = {} if duplicate_grace is None else {"duplicate_grace": duplicate_grace}
            self.checks[node.resolve_topic_name(topic)] = (topic, integrity.PublisherCheck(
                node.resolve_topic_name(topic), integrity.resolve(names, ns), **kw))
        self.on_verdict = on_verdict
        self.state = {}  # topic -> (ok, text)
        self._notes = {}
        node.create_timer(INTEGRITY_PERIOD, self.poll)

    def poll(self):
        now = time.monotonic()
        for resolved, (topic, check) in self.checks.items():
            eps = [self._integrity.Endpoint(
                       self._integrity.UNKNOWN_NODE if i.node_name == self._integrity.UNKNOWN_NODE
                       else self._integrity.fqn(i.node_namespace, i.node_name), tuple(i.endpoint_gid))
                   for i in self.node.get_publishers_info_by_topic(resolved)]
            ok, text = check.update(eps, now)
            note = check.note()
            if note and note != self._notes.get(topic):
                self.node.get_logger().warning(note)
            self._notes[topic] = note
            if self.state.get(topic) != (ok, text):
                self.state[topic] = (ok, text)
                self.on_verdict(topic, ok, text)


# ---------------------------------------------------------------------------------------------
# main()
# ---------------------------------------------------------------------------------------------
def run_node(node_factory, args=None, executor_factory=None) -> int:
    """Init rclpy with ``args`` (default sys.argv), build the node (a :class:`DexrlNode`), spin
    until Ctrl-C/SIGTERM or until the node calls ``request_shutdown()``, shut down cleanly.
    Returns the exit code."""
    import rclpy
    from rclpy.executors import ExternalShutdownException
    from rclpy.signals import SignalHandlerOptions

    argv = sys.argv if args is None else args
    import os

    # localhost-only discovery unless the user chose otherwise (rcl's own default is SUBNET);
    # see README "Threat model"
    if not any(os.environ.get(k) for k in ("ROS_AUTOMATIC_DISCOVERY_RANGE", "ROS_LOCALHOST_ONLY", "ROS_STATIC_PEERS")):
        os.environ["ROS_AUTOMATIC_DISCOVERY_RANGE"] = "LOCALHOST"
    try:
        # our own SIGINT/SIGTERM handling: the callback in progress finishes, then the loop ends
        rclpy.init(args=argv, signal_handler_options=SignalHandlerOptions.NO)
    except Exception as exc:  # malformed --ros-args / params file
        print(f"error: cannot start: {_first_line(exc)}", file=sys.stderr)
        return 2
    stop = {"now": False}

    def _on_signal(*_):
        stop["now"] = True

    signal.signal(signal.SIGINT, _on_signal)
    signal.signal(signal.SIGTERM, _on_signal)
    node: DexrlNode | None = None
    node_closed = False
    code = 0
    try:
        built = node_factory()
        if not isinstance(built, DexrlNode):
            built.destroy_node()
            raise TypeError(f"run_node: {type(built).__name__} is not a DexrlNode")
        node = built
        executor = executor_factory() if executor_factory else _default_executor()
        executor.add_node(node)
        profiler = _profiler_start()
        while rclpy.ok() and not stop["now"] and not node.shutdown_requested:
            executor.spin_once(timeout_sec=0.1)
        _profiler_stop(profiler, node.get_name())
        code = int(node.exit_code)
        _spin_for(executor, stop, 0.3)  # let the last messages and service replies go out
        for timer in list(node.timers):
            timer.cancel()  # no more periodic work on what close() releases
        node_closed = True
        node.close()  # while the context is valid: a node may still publish (the collector's last summary)
        _spin_for(executor, stop, 0.2)
    except ParameterError as exc:
        print(f"error: bad parameter: {exc}", file=sys.stderr)
        code = 2
    except (KeyboardInterrupt, ExternalShutdownException):
        pass
    finally:
        if node is not None:
            if not node_closed:
                node.close()
            node.destroy_node()
        rclpy.try_shutdown()
    return code


def _spin_for(executor, stop, seconds):
    """Spin a little longer after the main loop; a further signal cuts it short."""
    import rclpy

    stop["now"] = False
    end = time.monotonic() + seconds
    while rclpy.ok() and not stop["now"] and time.monotonic() < end:
        executor.spin_once(timeout_sec=0.05)


def _first_line(exc) -> str:
    text = str(exc).strip()
    return text.splitlines()[0] if text else type(exc).__name__


def _profiler_start():
    """DEXRL_PROFILE=<folder>: profile the spin loop with cProfile (a developer aid)."""
    import os

    if not os.environ.get("DEXRL_PROFILE"):
        return None
    import cProfile

    prof = cProfile.Profile()
    prof.enable()
    return prof


def _profiler_stop(prof, name):
    import os

    if prof is None:
        return
    prof.disable()
    folder = os.environ["DEXRL_PROFILE"]
    os.makedirs(folder, exist_ok=True)
    prof.dump_stats(os.path.join(folder, f"{name}.{os.getpid()}.prof"))


def _default_executor():
    """rclpy's EventsExecutor (Jazzy, experimental) unless DEXRL_EXECUTOR=single: it wakes on each
    event instead of rebuilding a wait set per spin, which more than halves the per-message
    overhead of these single-threaded nodes (see benchmarks/bench_graph.py)."""
    import os

    from rclpy.executors import SingleThreadedExecutor

    if os.environ.get("DEXRL_EXECUTOR", "events") == "single":
        return SingleThreadedExecutor()
    from rclpy.experimental import EventsExecutor

    return EventsExecutor()
