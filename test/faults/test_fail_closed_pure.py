"""Fail closed under any input (issue 11), on the pure pieces: the one frame converter, the
judge's finger and limit floors, the driver's command gate, the executor's handshake and frame
gate, size validation before allocation; hypothesis properties over any sequence of frames,
statuses, commands and parameter changes. The topic-level counterpart is test/adversarial/."""

import array
import math
import tracemalloc
from types import SimpleNamespace as NS

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from dexrl_ros import frames, reasons
from dexrl_ros.handshake import FrameGate, ResetHandshake
from dexrl_ros.lockstep import Command, CommandGate, Status, check_command, hard_limit
from dexrl_ros.safety import Frame, SafetyJudge, SafetyLimits

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
NAMES = list(frames.FINGERS)


def tactile_msg(names=NAMES, pdc=2100, seq=1, element_names=None, pac=22):
    fingers = [NS(finger_name=n, pdc=pdc, tdc=2500, tac=2048, pac=[2048] * pac, electrodes=[3000] * 19)
               for n in (element_names or names)]
    return NS(seq=seq, header=NS(stamp=NS(sec=1, nanosec=0)), finger_names=list(names), fingers=fingers)


def tips_msg(names=NAMES, xyz=None, seq=1, dx=0.01):
    xyz = xyz or [(0.1, 0.03, 0.03), (0.1, 0.0, 0.03), (0.1, -0.03, 0.03), (0.1, 0.02, 0.0)]
    return NS(seq=seq, header=NS(stamp=NS(sec=1, nanosec=0)), finger_names=list(names),
              positions=[NS(x=x, y=y, z=z) for x, y, z in xyz], dx=dx, dz=0.0)


# ---------------------------------------------------------------------------------------------
# observation 1: unknown finger names switched the pressure and workspace checks off
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("names,reason", [
    (["", "middle", "ring", "thumb"], reasons.UNKNOWN_FINGER),
    (["Index", "middle", "ring", "thumb"], reasons.UNKNOWN_FINGER),
    (["index", "middle", "ring"], reasons.MISSING_FINGER),
    (["index", "index", "ring", "thumb"], reasons.DUPLICATE_FINGER),
    (["index", "middle", "ring", "thumb", "pinky"], reasons.UNKNOWN_FINGER),
])
def test_unknown_missing_repeated_fingers_stop_with_their_own_reason(names, reason):
    # the judge alone (arrays in the message's order, as the old monitor built them)
    j = SafetyJudge(SafetyLimits())
    n = len(names)
    f = Frame(seq=1, finger_names=names, pdc=np.full(n, 3777.0), tdc=np.full(n, 2500.0), tac=np.full(n, 2048.0),
              pac=np.full((n, 22), 2048.0), electrodes=np.full((n, 19), 3000.0))
    v = j.on_frame(f, 0.0)
    assert j.stopped and v.reason == reason, v
    t = Frame(seq=1, tips=np.tile([0.987, 0.0, 0.03], (n, 1)), tip_names=names)
    j2 = SafetyJudge(SafetyLimits())
    assert j2.on_frame(t, 0.0).reason == reason and j2.stopped
    # the converter, on tactile and fingertip messages
    with pytest.raises(frames.FrameError) as e:
        frames.tactile(tactile_msg(names, pdc=3777))
    assert e.value.reason == reason and e.value.text
    with pytest.raises(frames.FrameError) as e:
        frames.tips(tips_msg(names, xyz=[(0.987, 0.0, 0.03)] * n))
    assert e.value.reason == reason


def test_converter_orders_fingers_and_checks_names_agree():
    perm = ["thumb", "ring", "index", "middle"]
    msg = tactile_msg(perm)
    for b, p in zip(msg.fingers, (2300, 2200, 2000, 2100)):
        b.pdc = p
    t = frames.tactile(msg)
    assert t.pdc.tolist() == [2000, 2100, 2200, 2300], "index, middle, ring, thumb"
    with pytest.raises(frames.FrameError) as e:
        frames.tactile(tactile_msg(NAMES, element_names=["thumb", "middle", "ring", "index"]))
    assert e.value.reason == reasons.UNKNOWN_FINGER and "fingers[0]" in e.value.text
    xyz = [(0.11, 0, 0), (0.12, 0, 0), (0.13, 0, 0), (0.14, 0, 0)]
    tp = frames.tips(tips_msg(perm, xyz=xyz))
    assert tp.positions[:, 0].tolist() == [0.13, 0.14, 0.12, 0.11]


@pytest.mark.parametrize("field,value,reason", [
    ("pdc", 65535, reasons.OUT_OF_RANGE), ("pdc", 4096, reasons.OUT_OF_RANGE), ("pdc", -1, reasons.OUT_OF_RANGE),
    ("pac", 21, reasons.OUT_OF_RANGE), ("pdc", math.nan, reasons.NON_FINITE),
])
def test_converter_ranges(field, value, reason):
    msg = tactile_msg(pac=value if field == "pac" else 22)
    if field == "pdc":
        msg.fingers[2].pdc = value
    with pytest.raises(frames.FrameError) as e:
        frames.tactile(msg)
    assert e.value.reason == reason


@pytest.mark.parametrize("bad", ["x", "dx"])
def test_converter_non_finite_tips(bad):
    m = tips_msg(xyz=[(0.1, 0, 0), (math.nan if bad == "x" else 0.1, 0, 0), (0.1, 0, 0), (0.1, 0, 0)],
                 dx=math.nan if bad == "dx" else 0.0)
    with pytest.raises(frames.FrameError) as e:
        frames.tips(m)
    assert e.value.reason == reasons.NON_FINITE


# any value a duck-typed or decoded message may carry in a count field (edges drawn often)
_edges = st.sampled_from([0, 4095, 4096, -1, 65535, math.nan, math.inf, -math.inf, 2048.5])
_count_value = st.one_of(_edges, st.integers(-5, 5000), st.floats(allow_nan=True, allow_infinity=True),
                         st.sampled_from(["7", None, [1, 2], [3]]))
_count_array = st.one_of(st.lists(st.one_of(st.integers(0, 4095), _edges), min_size=18, max_size=23),
                         st.sampled_from([None, [[2048] * 22], "2048"]))


@FAST
@given(base=st.lists(st.tuples(st.integers(0, 4095), st.integers(0, 4095)), min_size=4, max_size=4),
       changes=st.lists(st.tuples(st.integers(0, 3), st.sampled_from(["pdc", "tdc", "tac", "pac", "electrodes"]),
                                  st.one_of(_count_value, _count_array)), max_size=2))
def test_converter_fast_path_takes_exactly_what_the_field_checks_take(base, changes):
    """The one-shot check over all fingers (the per-frame path) returns a result only when the
    field-by-field check would, and the same arrays; otherwise the field check names the error."""
    ordered = [NS(pdc=p, tdc=t, tac=2048, pac=[p] * 22, electrodes=[t] * 19) for p, t in base]
    for i, field, value in changes:  # none: a well-formed frame; else up to two odd fields
        setattr(ordered[i], field, value)
    _fast_path_agrees(ordered)


@pytest.mark.parametrize("field", ["pdc", "tdc", "tac", "pac", "electrodes"])
@pytest.mark.parametrize("value", [0, 4095, -1, 4096, 65535, math.nan, math.inf])
def test_converter_fast_path_edges(field, value):
    ordered = [NS(pdc=2000, tdc=2500, tac=2048, pac=[2048] * 22, electrodes=[3000] * 19) for _ in NAMES]
    if field in ("pac", "electrodes"):
        getattr(ordered[2], field)[5] = value
    else:
        setattr(ordered[2], field, value)
    assert _fast_path_agrees(ordered) == (0 <= value <= 4095)


def _fast_path_agrees(ordered):
    """True when both checks take the frame (with the same arrays), False when both refuse it."""
    fast = frames._tactile_counts_fast(ordered)
    try:
        ref = frames._tactile_counts(ordered)
    except frames.FrameError:
        assert fast is None
        return False
    except Exception as exc:  # the reference may only fail with a FrameError
        raise AssertionError(f"field check raised {type(exc).__name__}: {exc}") from exc
    assert fast is not None, "a well-formed frame must take the fast path"
    for a, b in zip(fast, ref):
        assert a.dtype == b.dtype and a.shape == b.shape and np.array_equal(a, b)
    return True


@settings(max_examples=40, deadline=None)
@given(perm=st.permutations(NAMES), pdc=st.lists(st.integers(0, 65535), min_size=4, max_size=4),
       xyz=st.lists(st.tuples(*[st.floats(-1, 1)] * 3), min_size=4, max_size=4), seq=st.integers(0, 2**64 - 1))
def test_converter_agrees_on_rclpy_and_rosbags_messages(perm, pdc, xyz, seq):
    """The same CDR bytes decoded by rclpy and by rosbags give the same converter result."""
    from geometry_msgs.msg import Point
    from rclpy.serialization import serialize_message

    from dexrl_msgs.msg import BioTac, BioTacArray, FingertipState
    from dexrl_ros.bags.types import typestore

    arr = BioTacArray(seq=seq, finger_names=perm)
    fingers = []
    for n, p in zip(perm, pdc):
        b = BioTac(finger_name=n, pdc=p, tdc=2500, tac=2048)
        b.pac = np.full(22, 2048, np.uint16)
        b.electrodes = np.full(19, 3000, np.uint16)
        fingers.append(b)
    arr.fingers = fingers
    tip = FingertipState(seq=seq, finger_names=perm, positions=[Point(x=x, y=y, z=z) for x, y, z in xyz], dx=0.01)
    store = typestore()
    back_t = store.deserialize_cdr(serialize_message(arr), "dexrl_msgs/msg/BioTacArray")
    back_f = store.deserialize_cdr(serialize_message(tip), "dexrl_msgs/msg/FingertipState")
    for a, b in ((arr, back_t), (tip, back_f)):
        conv = frames.tactile if a is arr else frames.tips
        try:
            x = conv(a)
        except frames.FrameError as e1:
            with pytest.raises(frames.FrameError) as e2:
                conv(b)
            assert (e1.reason, e1.text) == (e2.value.reason, e2.value.text)
            continue
        y = conv(b)
        for k in vars(x):
            assert np.array_equal(getattr(x, k), getattr(y, k)), k


# ---------------------------------------------------------------------------------------------
# observation 2: live parameters could disable protection; list-of-floats live changes refused
# ---------------------------------------------------------------------------------------------
def test_limits_floors():
    with pytest.raises(ValueError, match="pressure_fingers"):
        SafetyLimits(pressure_fingers=())
    with pytest.raises(ValueError, match="workspace_fingers"):
        SafetyLimits(workspace_fingers=())
    with pytest.raises(ValueError, match="unknown"):
        SafetyLimits(pressure_fingers=("Index",))
    with pytest.raises(ValueError, match="pdc_ceiling"):
        SafetyLimits(pdc_emergency=2400.0, pdc_ceiling=2350.0)
    floor = SafetyLimits()
    assert not SafetyLimits().loosened(floor)
    tighter = SafetyLimits(pdc_emergency=2200.0, workspace_lower=(0.04, -0.03, -0.06))
    assert not tighter.loosened(floor), "tighter is fine"
    for kw in ({"pdc_emergency": 2300.0}, {"pressure_fingers": ("index",)}, {"workspace_upper": (0.5, 0.09, 0.13)},
               {"stale_timeout": 5.0}, {"action_upper": (0.2, 0.1)}, {"workspace_fingers": ("index", "thumb")}):
        assert SafetyLimits(**kw).loosened(floor), kw


def test_limits_module_is_reexported():
    """SafetyLimits lives in dexrl_ros.safety_limits (split from safety.py); dexrl_ros.safety
    keeps the names. That neither pulls in ROS is test/test_imports.py's (MUST_BE_PURE)."""
    import dexrl_ros.safety as s
    import dexrl_ros.safety_limits as lim

    assert s.SafetyLimits is lim.SafetyLimits and s.MAX_INPUT_RATE_CEILING == lim.MAX_INPUT_RATE_CEILING


def test_list_parameter_takes_rclpy_arrays():
    from dexrl_ros.nodes.common import Param

    p = Param("workspace_lower", [0.03, -0.03, -0.06], "box", length=3)
    assert p.check(array.array("d", [0.03, -0.03, -0.06])) == [0.03, -0.03, -0.06]
    assert Param("dims", [3, 2], "dims", length=2).check(array.array("q", [3, 2])) == [3, 2]


def test_driver_hard_limit_uses_the_true_pressure():
    lo, hi = np.array([0.0, -1, -1]), np.array([1.0, 1, 1])
    tips = np.zeros((3, 3)) + 0.5
    assert hard_limit([2000, 2400, 2000, 2000], tips, 2350.0, lo, hi).reason == reasons.DRIVER_LIMIT
    assert hard_limit([2000, 2300, 2000, 2000], tips, 2350.0, lo, hi) is None


# ---------------------------------------------------------------------------------------------
# observations 3 and 4: stamps, judged_seq, the driver's own action bounds
# ---------------------------------------------------------------------------------------------
WALL = 1_797_000_000.0


def status(**kw):
    """A Status; the monitor's stream fields default to one incarnation counting up."""
    status.n += 1
    kw = dict(dict(stopped=False, judged_seq=10, reason=0, reason_text="", stamp_s=WALL, received=100.0,
                   seq=status.n, incarnation=0xA), **kw)
    return Status(**kw)


status.n = 0


def gate_with(status_kw, seq=10):
    g = CommandGate(0.5, 0.1)
    g.new_frame(seq)
    g.on_status(status(received=97.0, stamp_s=WALL - 3.0))  # the stream began 3 s ago (past the first-status hold)
    g.on_status(status(**dict({"judged_seq": seq}, **status_kw)))
    g.on_command(Command(seq, 0, (0.01, 0.0), 100.0))
    return g


@pytest.mark.parametrize("stamp,reason", [(0.0, reasons.BAD_STAMP), (WALL + 10.0, reasons.BAD_STAMP),
                                          (1e300, reasons.BAD_STAMP), (math.nan, reasons.BAD_STAMP),
                                          (WALL - 2.0, reasons.MONITOR_LOST), (3.5, reasons.MONITOR_LOST)])
def test_no_stamp_bypasses_the_age_check(stamp, reason):
    d = gate_with({"stamp_s": stamp}).poll(100.01, WALL + 0.01)
    assert d is not None and d.kind == "refuse" and d.block.reason == reason, d


def test_a_fresh_exact_verdict_applies():
    assert gate_with({}).poll(100.01, WALL + 0.01).kind == "apply"


def test_judged_seq_ahead_of_the_driver_is_refused():
    d = gate_with({"judged_seq": 2**64 - 1}).poll(100.01, WALL + 0.01)
    assert d.kind == "refuse" and d.block.reason == reasons.BAD_COUNTER
    assert gate_with({"judged_seq": 9}).poll(100.01, WALL + 0.01) is None, "an older verdict: wait"


@pytest.mark.parametrize("delta", [(5.0, -5.0), (1e308, 1e308), (math.nan, 0.0), (0.1000001, 0.0), (0.0,), (0, 0, 0)])
def test_driver_enforces_the_action_bounds_itself(delta):
    b = check_command(Command(1, 0, delta, 0.0), 0.1)
    assert b is not None and b.reason in (reasons.COMMAND_BOUNDS, reasons.NON_FINITE)
    g = gate_with({})
    g.on_command(Command(10, 0, delta, 100.0))
    assert g.poll(100.01, WALL + 0.01).kind == "refuse"


def test_foreign_status_publisher_blocks():
    g = gate_with({})
    g.set_foreign("safety/status", reasons and __import__("dexrl_ros.lockstep", fromlist=["Block"]).Block(
        reasons.FOREIGN_PUBLISHER, "foreign publisher(s) on /safety/status: /attacker"))
    d = g.poll(100.01, WALL + 0.01)
    assert d.kind == "refuse" and "/attacker" in d.block.text


def test_a_second_live_monitor_cannot_unlock_the_driver():
    """The gap found in test/adversarial (two graphs in one domain): while the driver's own monitor
    was stopped, the other graph's monitor -- same node name, inside the publisher check's
    duplicate grace -- judged this driver's frames too and said OK, and the driver applied the
    command on that word. Two status streams now hold every command back."""
    g = CommandGate(0.5, 0.1)
    g.new_frame(10)
    ours = dict(incarnation=0x1111, stamp_s=WALL)
    theirs = dict(incarnation=0x2222, stamp_s=WALL, stopped=False)
    g.on_status(status(stopped=True, reason=reasons.FOREIGN_PUBLISHER, reason_text="foreign tactile publisher",
                       judged_seq=10, received=100.0, seq=500, **ours))
    g.on_command(Command(10, 0, (0.01, 0.0), 100.01))
    g.on_status(status(judged_seq=10, received=100.02, seq=90, **theirs))  # the other monitor: "frame 10 is fine"
    d = g.poll(100.02, WALL + 0.02)
    assert d is not None and not d.applied and d.block.reason == reasons.FOREIGN_PUBLISHER, d
    assert "incarnation" in d.block.text
    # whichever arrives last, and whether the other one's counter is above or below ours
    for k in range(40):
        t = 100.05 + 0.025 * k
        g.new_frame(11 + k)
        g.on_command(Command(11 + k, 0, (0.01, 0.0), t))
        st = status(judged_seq=11 + k, received=t, seq=(91 + k) if k % 2 else (501 + k), **(theirs if k % 2 else ours),
                    **({} if k % 2 else {"stopped": True, "reason_text": "x"}))
        g.on_status(st)
        d = g.poll(t, WALL + t - 100.0)
        assert d is None or not d.applied, f"a command applied with two live monitors ({k})"


def test_a_restarted_monitor_costs_one_hold_and_a_replayed_status_is_refused():
    g = CommandGate(0.5, 0.1)
    g.new_frame(10)
    g.on_status(status(received=100.0, seq=7, incarnation=0x1))
    g.on_status(status(received=100.1, seq=1, incarnation=0x2, judged_seq=10))  # the restarted monitor
    g.on_command(Command(10, 0, (0.01, 0.0), 100.2))
    assert g.poll(100.2, WALL + 0.0).block.reason == reasons.FOREIGN_PUBLISHER
    for k in range(1, 10):  # only the new incarnation from now on: the hold ends 2 s after the switch
        t = 100.1 + 0.3 * k
        g.on_status(status(received=t, seq=1 + k, incarnation=0x2, judged_seq=10 + k, stamp_s=WALL + t - 100.1))
        g.new_frame(10 + k)
        g.on_command(Command(10 + k, 0, (0.01, 0.0), t))
        d = g.poll(t, WALL + t - 100.1)
        assert d.applied == (t - 100.1 >= 2.0), (k, d)
    # the same incarnation, a counter that does not count up: a replay or a copy of the stream
    g.on_status(status(received=103.0, seq=5, incarnation=0x2, judged_seq=19, stamp_s=WALL + 2.9))
    g.new_frame(19)
    g.on_command(Command(19, 0, (0.01, 0.0), 103.0))
    d = g.poll(103.0, WALL + 2.9)
    assert not d.applied and "counter" in d.block.text


# ---------------------------------------------------------------------------------------------
# observation 5: seq 2^64 - 1 stalled the executor; descending seqs grew its buffers
# ---------------------------------------------------------------------------------------------
def test_frame_gate_ignores_odd_counters_and_detects_a_stall():
    g = FrameGate(max_jump=1000, frame_timeout=2.0)
    g.anchor(500, 0.0)
    assert not g.accept(2**64 - 1, 0.1), "an implausible jump is ignored"
    assert g.accept(500, 0.2) and g.accept(501, 0.3), "the real frames go on"
    assert not g.accept(501, 0.4) and not g.accept(7, 0.5)
    assert g.accept(511, 0.6)  # an attacker inside the window takes the counter ahead ...
    assert not g.stalled(2.5) and g.stalled(2.7), "... and the episode is reset after frame_timeout"


@FAST
# 41 and 42 excluded: they would put a part of frame 42 in before the "real" pair below (hypothesis
# found seqs=[42]: the tactile part 42 pairs with the tips part 42 at once, as it should)
@given(seqs=st.lists(st.integers(0, 2**64 - 1).filter(lambda s: s not in (41, 42)), max_size=400))
def test_frame_pairs_stay_bounded_and_pair_a_real_frame(seqs):
    p = frames.FramePairs(capacity=16)
    for s in seqs:
        p.add("tactile", s, s)
        assert len(p) <= 32
    for s in reversed(seqs):
        p.add("tips", s + 1, s)
        assert len(p) <= 32
    p.add("tips", 42, "tips")
    assert p.add("tactile", 42, "tac") == ("tac", "tips"), "a real pair is paired whatever came before"


# ---------------------------------------------------------------------------------------------
# observation 6: sizes validated before allocation
# ---------------------------------------------------------------------------------------------
@pytest.mark.parametrize("counts", [[3000, 3000, 1], [2**32 - 1] * 3, [100000, 100000, 100000]])
def test_feature_counts_refused_before_allocation(counts):
    from dexrl_ros.learning.policy import GaussianPolicy

    d = {"kind": "gaussian", "features": {"kind": "grid", "lower": [0, 0, 0], "upper": [1, 1, 1], "counts": counts,
                                          "variances": [1.0] * 3, "centres": []},
         "action_dim": 2, "theta_mu": [0.0] * 4, "sigma": [1.0, 0, 0, 1.0], "action_low": [-0.1] * 2,
         "action_high": [0.1] * 2}
    tracemalloc.start()
    with pytest.raises(ValueError, match="features"):
        GaussianPolicy.from_dict(d, max_features=10_000)
    _, peak = tracemalloc.get_traced_memory()
    tracemalloc.stop()
    assert peak < 1_000_000, f"{peak} bytes allocated before the refusal"


# ---------------------------------------------------------------------------------------------
# properties: judge + gate, any sequence of events
# ---------------------------------------------------------------------------------------------
EVENTS = st.lists(st.one_of(
    st.tuples(st.just("frame"), st.booleans(), st.booleans()),  # new frame: unsafe?, unknown finger?
    st.tuples(st.just("judge"), st.just(0), st.just(0)),  # the monitor judges the newest frame
    st.tuples(st.just("deliver"), st.just(0), st.just(0)),  # the oldest status reaches the driver
    st.tuples(st.just("command"), st.sampled_from([0.0, 0.05, 0.1, 0.2, 5.0, math.nan, 1e308]), st.integers(-1, 1)),
    st.tuples(st.just("reset"), st.just(0), st.just(0)),
    st.tuples(st.just("param"), st.sampled_from(["pdc_emergency", "pressure_fingers", "workspace_upper"]),
              st.integers(0, 2)),
    st.tuples(st.just("time"), st.sampled_from([0.001, 0.05, 0.3, 0.7]), st.just(0)),
    st.tuples(st.just("poll"), st.just(0), st.just(0)),
    # another graph's monitor in the domain (same node name): it judges this driver's frames and says OK
    st.tuples(st.just("other"), st.just(0), st.just(0)),
), max_size=120)


@settings(max_examples=300, deadline=None, suppress_health_check=[HealthCheck.too_slow])
@given(events=EVENTS, other_first=st.booleans())
def test_no_command_is_applied_after_an_unsafe_frame_until_a_valid_reset(events, other_first):
    floor = SafetyLimits()
    judge = SafetyJudge(SafetyLimits())
    judge.start_stopped(0.0)
    gate = CommandGate(0.5, 0.1)
    now = [10.0]
    seq = 1000
    gate.new_frame(seq)
    content = {seq: (False, False)}
    outbox = []  # statuses published by the monitors, in order of publication (delivered in that order)
    counters = {"ours": 10**6 if other_first else 0, "other": 0 if other_first else 10**6}
    incarnation = {"ours": 0x0123, "other": 0x0456}

    named = set()  # frames a status has named

    def publish(who, stopped, judged, reason=0, text="", t=None):
        counters[who] += 1
        named.add(judged)
        outbox.append(Status(stopped, judged, reason, text, WALL + (now[0] if t is None else t), -1.0,
                             counters[who], incarnation[who]))
    dirty = True  # an unsafe frame (or the start-up stop) was judged and no reset has succeeded since
    applied = []
    others = False  # the other graph's monitor is alive (it heartbeats from its first status on)

    def frame_of(s):
        unsafe, unknown = content[s]
        names = ["Index" if unknown else "index", "middle", "ring", "thumb"]
        return Frame(seq=s, finger_names=names, pdc=np.full(4, 2400.0 if unsafe else 2100.0), tdc=np.full(4, 2500.0),
                     tac=np.full(4, 2048.0), pac=np.full((4, 22), 2048.0), electrodes=np.full((4, 19), 3000.0))

    def run(d):
        nonlocal seq
        if d is None:
            return
        if d.kind == "apply" and d.command is not None:
            applied.append(seq)
            assert not dirty, f"command applied on frame {seq} after an unsafe frame without a reset"
            assert not any(content[seq]), "command applied on an unsafe frame"
            assert abs(d.command.delta[0]) <= 0.1 + 1e-9
        if d.kind != "republish":
            seq += 1
            content[seq] = (False, False)
            gate.new_frame(seq)

    for kind, a, b in events:
        t = now[0]
        if kind == "frame":  # the hand's next frame (replaces the current one's content before judging)
            if seq not in named:  # a frame's content is fixed once a status named it
                content[seq] = (a, b)
        elif kind == "judge":
            v = judge.on_frame(frame_of(seq), t)
            if not v.ok:
                dirty = True
            publish("ours", judge.stopped, seq, judge.trip.reason, judge.trip.text)
        elif kind == "deliver" and outbox:
            s = outbox.pop(0)
            s.received = t
            gate.on_status(s)
            run(gate.poll(t, WALL + t))
        elif kind == "command":
            gate.on_command(Command(seq + b, 0, (a, 0.0), t))
            run(gate.poll(t, WALL + t))
        elif kind == "reset":
            ok, _ = judge.reset(t)
            if ok and judge.condition.ok:
                dirty = False
        elif kind == "param":
            kw = {"pdc_emergency": [2000.0, 2280.0, 2350.0][b], "pressure_fingers": [("index",), NAMES, ("thumb",)][b],
                  "workspace_upper": [(0.17, 0.09, 0.13), (0.5, 0.5, 0.5), (0.16, 0.09, 0.13)][b]}[a]
            try:
                cand = SafetyLimits(**{a: kw})
            except ValueError:
                continue
            if not cand.loosened(floor):  # the node's on-set validation
                judge.limits = cand
        elif kind == "time":
            now[0] += a
            judge.check_stale(now[0])
            if judge.stopped:
                dirty = dirty or judge.trip.reason != reasons.NONE
            # heartbeats: a monitor publishes at least at 1 Hz (heartbeat_rate >= 1), whatever happens
            publish("ours", judge.stopped, max(judge.judged_seq, 0), judge.trip.reason, judge.trip.text)
            if others:
                publish("other", False, seq)
        elif kind == "poll":
            run(gate.idle(t, WALL + t))
        elif kind == "other":
            others = True
            publish("other", False, seq)
    assert len(gate.foreign) == 0 and (gate.pending is None or isinstance(gate.pending, Command))


@settings(max_examples=300, deadline=None)
@given(events=st.lists(st.tuples(st.sampled_from(["begin", "hand", "status", "safety", "tick", "hand_failed",
                                                  "safety_failed"]), st.booleans(),
                                 st.integers(0, 3), st.floats(0, 3)), max_size=60))
def test_handshake_starts_only_after_a_hand_reset_and_a_clear_monitor(events):
    h = ResetHandshake(call_timeout=2.0)
    now, hand_ok_seq, status = 0.0, None, (True, -1)
    safety_ok = False
    for kind, ok, k, dt in events:
        now += dt
        if kind == "begin":
            acts = h.begin(now)
            if acts:
                hand_ok_seq, safety_ok = None, False
        elif kind == "hand":
            if ok and h.active:
                hand_ok_seq = 100 + k
            acts = h.on_hand_reply(ok, 100 + k, now, *status)
        elif kind == "status":
            status = (ok, 99 + k)
            acts = h.on_status(*status, now)
        elif kind == "safety":
            acts = h.on_safety_reply(ok)
            safety_ok = ok
        elif kind == "hand_failed":
            h.hand_call_failed()
            acts = []
        elif kind == "safety_failed":
            h.safety_call_failed()
            acts = []
        else:
            acts = h.tick(now, 1.0, *status)
        if "start" in acts:
            assert hand_ok_seq is not None, "an episode started without a successful hand reset"
            assert (not status[0]) or safety_ok, "an episode started while the monitor was stopped"
            hand_ok_seq, safety_ok = None, False
        if "call_safety" in acts:
            assert status[0] and status[1] >= h.min_seq, "a safety reset before the fresh frame was judged"


def test_unanswered_hand_resets_are_counted_in_a_row():
    # what the executor reports as a half-open connection: calls given up, not calls refused
    h = ResetHandshake(call_timeout=2.0)
    h.begin(0.0)
    now = 0.0
    for k in range(1, 4):
        now += 2.5
        acts = h.tick(now, 1.0, True, -1)
        assert acts == ["drop_hand", "call_hand"] and h.hand_unanswered == k
    h.hand_call_failed()  # not sent (no server): not an unanswered call
    assert h.hand_unanswered == 3
    h.on_hand_reply(False, 0, now + 0.1, True, -1)  # a refusal is an answer
    assert h.hand_unanswered == 0
    h.tick(now + 0.2, 1.0, True, -1)
    h.tick(now + 3.0, 1.0, True, -1)
    assert h.hand_unanswered == 1


def test_a_failed_reset_call_is_retried_at_the_next_tick_not_after_the_timeout():
    h = ResetHandshake(call_timeout=2.0)
    assert h.begin(0.0) == ["call_hand"] and h.attempt == 1
    assert h.tick(0.1, 1.0, True, -1) == []  # the call is in flight: no second one
    h.hand_call_failed()  # no server yet, or the call failed without an answer
    assert h.tick(0.2, 1.0, True, -1) == ["call_hand"] and h.attempt == 2
    assert h.on_hand_reply(True, 7, 0.3, True, 7) == ["call_safety"]
    h.safety_call_failed()
    assert h.tick(0.4, 1.0, True, 7) == ["call_safety"]
    assert h.on_safety_reply(True) == ["start"]
