"""Floods (issue 11, observation 7), on the pure pieces: the input watch's rate and loss rules,
their floors and resets, and the CDR pre-filter of the safety monitor (the peeked seq is the
decoded one; two messages with the same key convert alike apart from seq and stamp). The
topic-level counterpart is test/adversarial/test_flood.py."""

import dataclasses
import math

import numpy as np
import pytest
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st
from rclpy.serialization import deserialize_message, serialize_message

from dexrl_msgs.msg import BioTac, BioTacArray
from dexrl_ros import cdr_peek, frames, reasons
from dexrl_ros.safety import MAX_INPUT_RATE_CEILING, OK, Frame, InputWatch, SafetyJudge, SafetyLimits

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
NAMES = list(frames.FINGERS)


# ---------------------------------------------------------------------------------------------
# the input watch
# ---------------------------------------------------------------------------------------------
def test_a_rate_above_the_threshold_is_a_flood_and_holds():
    w = InputWatch("tactile", max_rate=1000.0, window=0.25, hold=1.0)
    t = 10.0
    for _ in range(500):  # 2000 msg/s for 0.25 s
        t += 0.0005
        w.taken(t)
    v = w.verdict(t)
    assert v.reason == reasons.INPUT_FLOOD and v.signal == "tactile.rate" and v.value > 1000.0
    assert "tactile" in v.text and "max_input_rate 1000" in v.text
    assert w.verdict(t + 0.9).reason == reasons.INPUT_FLOOD, "holds after the flood"
    assert w.verdict(t + 1.1) is OK, "clears once the hold has passed"


def test_a_rate_at_the_driver_rate_is_no_flood():
    w = InputWatch("tactile", max_rate=2500.0)
    t = 0.0
    for _ in range(5000):  # 1 kHz (the driver's maximum) with re-sends on top
        t += 0.001
        assert not w.taken(t)
        w.drained()  # a node that keeps up finds the queue empty after each message
    assert w.verdict(t) is OK and 850 < w.rate(t) < 1100  # the current bucket counts in part


def test_not_keeping_up_is_an_overrun_of_its_own():
    w = InputWatch("fingertips", max_rate=1e6, depth=50, hold=1.0)
    for k in range(49):
        assert not w.taken(1.0 + k * 1e-4)
    w.drained()  # the queue ran dry: no overrun
    for k in range(49):
        w.taken(1.01 + k * 1e-4)
    assert w.verdict(1.02) is OK
    assert w.taken(1.02), "the 50th message without the queue running dry"
    v = w.verdict(1.03)
    assert v.reason == reasons.INPUT_OVERRUN and v.signal == "fingertips.queue" and "50 fingertips messages" in v.text
    assert w.verdict(2.1) is OK, "clears once the hold has passed"


def test_lost_messages_reported_by_dds_are_an_overrun_and_count_into_the_rate():
    w = InputWatch("fingertips", max_rate=1e6, hold=1.0)
    assert not w.lost(5.0, 0) and w.verdict(5.0) is OK, "a zero change is no loss"
    assert w.lost(5.0, 37)
    assert not w.lost(5.1, 3), "the same overrun"
    v = w.verdict(5.2)
    assert v.reason == reasons.INPUT_OVERRUN and "37 fingertips message(s) lost" in v.text
    assert w.lost_total == 40 and w.rate(5.2) == pytest.approx(40 / w.window)
    assert w.verdict(6.2) is OK


@settings(max_examples=60, deadline=None)
@given(st.lists(st.tuples(st.floats(0.0, 0.05), st.integers(0, 3), st.integers(0, 50)), max_size=400))
def test_input_watch_memory_is_bounded_and_rate_exact(events):
    w = InputWatch("command", max_rate=500.0, window=0.2, buckets=8)
    t, log = 0.0, []
    for dt, taken, lost in events:
        t += dt
        for _ in range(taken):
            w.taken(t)
        w.lost(t, lost)
        log += [t] * (taken + lost)
        assert len(w._counts) <= 8
    # the rate counts whole buckets: every arrival of the last window, none older than window + 1 bucket
    width = w.window / 8
    lo = sum(1 for x in log if x > t - w.window + width) / w.window
    hi = sum(1 for x in log if x > t - w.window - width) / w.window
    assert lo - 1e-9 <= w.rate(t) <= hi + 1e-9


def test_a_flood_verdict_latches_and_refuses_resets_while_it_lasts():
    j = SafetyJudge(SafetyLimits())
    good = Frame(seq=1, finger_names=NAMES, pdc=np.full(4, 2100.0), tdc=np.full(4, 2500.0), tac=np.full(4, 2048.0),
                 pac=np.full((4, 22), 2048.0), electrodes=np.full((4, 19), 3000.0))
    j.on_frame(good, 0.0)
    w = InputWatch("tactile", max_rate=100.0, hold=1.0)
    for k in range(100):
        w.taken(0.001 * k)
    j.set_input("tactile", w.verdict(0.1), 0.1)
    assert j.stopped and j.trip.reason == reasons.INPUT_FLOOD
    j.on_frame(good, 0.2)
    ok, text = j.reset(0.2)
    assert not ok and "input flood on tactile" in text
    j.set_input("tactile", w.verdict(1.5), 1.5)
    j.on_frame(good, 1.5)
    assert j.reset(1.5) == (True, "reset")


def test_max_input_rate_has_a_ceiling_and_only_tightens_live():
    floor = SafetyLimits(max_input_rate=2500.0)
    assert not SafetyLimits(max_input_rate=1000.0).loosened(floor)
    assert any("max_input_rate" in x for x in SafetyLimits(max_input_rate=3000.0).loosened(floor))
    for bad in (0.0, -1.0, MAX_INPUT_RATE_CEILING + 1, math.nan):
        with pytest.raises(ValueError):
            SafetyLimits(max_input_rate=bad)


# ---------------------------------------------------------------------------------------------
# the CDR pre-filter
# ---------------------------------------------------------------------------------------------
def _msg(seq, sec, nsec, frame_id, names, pdc, pac_len=22):
    m = BioTacArray(seq=seq, finger_names=list(names))
    m.header.stamp.sec, m.header.stamp.nanosec = sec, nsec
    m.header.frame_id = frame_id
    fs = []
    for i, n in enumerate(names):
        b = BioTac(finger_name=n, pdc=pdc[i % len(pdc)], tdc=2500, tac=2048)
        b.pac = np.full(22, 2048, np.uint16) if pac_len == 22 else np.full(22, 2048, np.uint16)
        b.electrodes = np.full(19, 3000, np.uint16)
        fs.append(b)
    m.fingers = fs
    return m


def _convert(raw):
    try:
        return frames.tactile(deserialize_message(raw, BioTacArray))
    except frames.FrameError as exc:
        return exc


def _same(a, b):
    if isinstance(a, frames.FrameError) or isinstance(b, frames.FrameError):
        return type(a) is type(b) and (a.reason, a.signal, a.text) == (b.reason, b.signal, b.text)
    return all(np.array_equal(getattr(a, f.name), getattr(b, f.name)) for f in dataclasses.fields(a))


seqs = st.integers(0, 2**64 - 1)
secs = st.integers(-(2**31), 2**31 - 1)
nsecs = st.integers(0, 2**32 - 1)
frame_ids = st.text(st.characters(codec="utf-8", exclude_characters="\x00"), max_size=12)
name_lists = st.one_of(st.just(NAMES), st.permutations(NAMES),
                       st.lists(st.sampled_from(NAMES + ["", "Index", "pinky"]), max_size=5))
pdcs = st.lists(st.integers(0, 65535), min_size=1, max_size=4)


def _patched(raw, pk, seq, sec, nsec):
    """``raw`` with another seq and stamp written into it, the bytes otherwise untouched."""
    b = bytearray(raw)
    b[4:8], b[8:12] = sec.to_bytes(4, "little", signed=True), nsec.to_bytes(4, "little")
    b[pk.seq_at:pk.seq_at + 8] = seq.to_bytes(8, "little")  # the decoder checks the offset below
    return bytes(b)


@FAST
@given(seqs, secs, nsecs, frame_ids, name_lists, pdcs, seqs, secs, nsecs)
def test_peek_reads_the_decoded_seq_and_stamp_and_a_key_without_them(seq, sec, nsec, fid, names, pdc,
                                                                       seq2, sec2, nsec2):
    raw = serialize_message(_msg(seq, sec, nsec, fid, names, pdc))
    pk = cdr_peek.peek_tactile(raw)
    assert pk is not None
    m = deserialize_message(raw, BioTacArray)
    assert pk.seq == m.seq == seq and pk.stamp_ns == sec * 1_000_000_000 + nsec
    raw2 = _patched(raw, pk, seq2, sec2, nsec2)
    pk2 = cdr_peek.peek_tactile(raw2)
    m2 = deserialize_message(raw2, BioTacArray)
    assert (pk2.seq, pk2.stamp_ns) == (m2.seq, m2.header.stamp.sec * 1_000_000_000 + m2.header.stamp.nanosec)
    assert pk2.seq == seq2
    assert pk2.key == pk.key, "stamp and seq are not part of the key"


@FAST
@given(seqs, secs, nsecs, frame_ids, name_lists, pdcs, seqs, secs, nsecs, frame_ids, name_lists, pdcs)
def test_an_equal_key_means_the_same_conversion_apart_from_seq_and_stamp(seq, sec, nsec, fid, names, pdc,
                                                                          seq2, sec2, nsec2, fid2, names2, pdc2):
    """Soundness of the memo: what the monitor does on a hit is what the converter does on the
    message itself. (Equal content need not give equal keys -- CDR padding bytes are not
    written and may differ between buffers -- which only costs a decode.)"""
    raw = serialize_message(_msg(seq, sec, nsec, fid, names, pdc))
    pk = cdr_peek.peek_tactile(raw)
    pairs = [(raw, _patched(raw, pk, seq2, sec2, nsec2)),
             (raw, serialize_message(_msg(seq2, sec2, nsec2, fid2, names2, pdc2)))]
    for a, b in pairs:
        ka, kb = cdr_peek.peek_tactile(a), cdr_peek.peek_tactile(b)
        if ka.key != kb.key:
            continue
        first = _convert(a)
        hit = first if isinstance(first, frames.FrameError) else dataclasses.replace(first, seq=kb.seq,
                                                                                     stamp_ns=kb.stamp_ns)
        assert _same(hit, _convert(b))


@FAST
@given(seqs, frame_ids, name_lists, pdcs, pdcs)
def test_different_content_gives_a_different_key(seq, fid, names, pdc, pdc2):
    a = cdr_peek.peek_tactile(serialize_message(_msg(seq, 1, 2, fid, names, pdc)))
    b = cdr_peek.peek_tactile(serialize_message(_msg(seq, 1, 2, fid, names, pdc2)))
    if [pdc[i % len(pdc)] for i in range(len(names))] != [pdc2[i % len(pdc2)] for i in range(len(names))]:
        assert a.key != b.key


@FAST
@given(st.binary(max_size=80), st.integers(0, 600))
def test_peek_never_raises_on_garbage_or_truncation(junk, cut):
    raw = serialize_message(_msg(7, 1, 2, "palm", NAMES, [2100]))
    for data in (junk, raw[:cut], raw[:4] + junk, b"\x00\x07" + raw[2:]):
        pk = cdr_peek.peek_tactile(data)
        if pk is not None and len(data) == len(raw) and data == raw:
            assert pk.seq == 7
    assert cdr_peek.peek_tactile(b"\x00\x07" + raw[2:]) is None, "XCDR2 and other encodings: full decode"


def test_the_memo_is_bounded_and_keeps_the_recently_used():
    memo = cdr_peek.ConvertMemo(capacity=3)
    for k in range(10):
        memo.put(bytes([k]), k)
        assert len(memo) <= 3
    assert memo.get(bytes([9])) == 9 and memo.get(bytes([0])) is None
    memo.get(bytes([7]))
    memo.put(b"new", 1)
    assert memo.get(bytes([7])) == 7 and memo.get(bytes([8])) is None, "least recently used dropped first"
    with pytest.raises(ValueError):
        cdr_peek.ConvertMemo(0)


@FAST
@given(st.lists(st.tuples(st.integers(0, 3), st.integers(0, 2), st.integers(0, 10**6)), max_size=60))
def test_the_judges_verdict_memo_changes_nothing(events):
    """on_frame with a content key (the monitor's memo of repeated frames) does exactly what it
    does without one, whatever the frames and live limit changes in between."""
    contents = [2100.0, 2290.0, 2500.0, 1.0e9]  # fine, over the tightened threshold, over pressure, out of range
    limits = [SafetyLimits(), SafetyLimits(pdc_emergency=2250.0), SafetyLimits(pdc_emergency=2300.0)]
    plain, memo = SafetyJudge(limits[0]), SafetyJudge(limits[0])

    def frame(c, seq):
        return Frame(seq=seq, finger_names=NAMES, pdc=np.full(4, contents[c]), tdc=np.full(4, 2500.0),
                     tac=np.full(4, 2048.0), pac=np.full((4, 22), 2048.0), electrodes=np.full((4, 19), 3000.0))

    for t, (c, lim, seq) in enumerate(events):
        if seq % 7 == 0:
            plain.limits = memo.limits = limits[lim]  # a live change: a new limits object
        a = plain.on_frame(frame(c, seq), float(t))
        b = memo.on_frame(frame(c, seq), float(t), key=bytes([c]))
        assert a == b and plain.stopped == memo.stopped and plain.trip == memo.trip
        assert plain.part_verdicts == memo.part_verdicts and plain.judged_seq == memo.judged_seq
        if seq % 5 == 0:
            assert plain.reset(float(t)) == memo.reset(float(t))
    assert len(memo._memo) <= memo.MEMO_CAPACITY
