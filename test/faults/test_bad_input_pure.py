"""Bad input, property-based, on the pure classes (the bulk of issue 7 item 2): the safety judge,
the executor's frame and policy checks, the learner session. No DDS here (see
test_bad_input_dds.py for the few examples over the wire)."""

import math
import types

import numpy as np
import pytest
from hypothesis import HealthCheck, assume, given, settings
from hypothesis import strategies as st
from hypothesis.extra.numpy import arrays

from dexrl_ros import safety
from dexrl_ros.safety import Frame, SafetyJudge, SafetyLimits

FAST = settings(max_examples=150, deadline=None, suppress_health_check=[HealthCheck.too_slow])
NAMES = ["index", "middle", "ring", "thumb"]

# floats including NaN, +-inf, huge, negative
nasty = st.one_of(st.floats(allow_nan=True, allow_infinity=True),
                  st.sampled_from([math.nan, math.inf, -math.inf, 1e308, -1e308, 4096.0, -1.0]))
good_pdc = st.floats(1000.0, 2280.0)


def good_frame(seq=1):
    return Frame(seq=seq, finger_names=list(NAMES), pdc=np.full(4, 2100.0), tdc=np.full(4, 2500.0),
                 tac=np.full(4, 2048.0), pac=np.full((4, 22), 2048.0), electrodes=np.full((4, 19), 3000.0),
                 tips=np.array([[0.1, 0.03, 0.03], [0.1, 0.0, 0.03], [0.1, -0.02, 0.03], [0.1, 0.02, 0.0]]),
                 tip_names=list(NAMES))


def judge():
    return SafetyJudge(SafetyLimits())


def _any_array(max_len=30):
    return st.one_of(
        arrays(np.float64, st.integers(0, max_len), elements=nasty),
        arrays(np.float64, st.tuples(st.integers(0, 6), st.integers(0, 25)), elements=nasty),
    )


# ---------------------------------------------------------------------------------------------
# SafetyJudge: never crashes, fails safe
# ---------------------------------------------------------------------------------------------
FIELDS = ("pdc", "tdc", "tac", "pac", "electrodes", "tips")


@FAST
@given(field=st.sampled_from(FIELDS), value=_any_array(), now=st.floats(-1e9, 1e9))
def test_judge_bad_array_trips_never_raises(field, value, now):
    f = good_frame()
    expected_shape = np.asarray(getattr(f, field)).shape
    setattr(f, field, value)
    j = judge()
    v = j.on_frame(f, now)
    bad_shape = value.shape != expected_shape
    a = np.asarray(value)
    finite_part = np.where(np.isfinite(a), a, 0)
    out_of_range = field != "tips" and a.size and (np.nanmax(finite_part) > 4095 or np.nanmin(finite_part) < 0)
    nonfinite = a.size and not np.all(np.isfinite(a))
    if bad_shape or nonfinite or out_of_range:
        assert j.stopped and not v.ok and v.text, (field, value)
        assert v.reason in (safety.NON_FINITE, safety.OUT_OF_RANGE, safety.OVER_PRESSURE, safety.WORKSPACE,
                            safety.reasons.MISSING_FINGER)
    # a wrong frame never clears by itself: good frames after it keep the stop latched
    if j.stopped:
        for k in range(3):
            j.on_frame(good_frame(2 + k), now + 0.01 * k)
        assert j.stopped


@FAST
@given(n=st.integers(0, 8).filter(lambda n: n != 4))
def test_judge_wrong_finger_count(n):
    f = good_frame()
    f.finger_names = (NAMES * 2)[:n]
    for name in ("pdc", "tdc", "tac"):
        setattr(f, name, np.full(n, 2100.0))
    f.pac, f.electrodes = np.full((n, 22), 2048.0), np.full((n, 19), 3000.0)
    j = judge()
    v = j.on_frame(f, 0.0)
    assert j.stopped and "finger" in v.text
    assert v.reason in (safety.reasons.MISSING_FINGER, safety.reasons.DUPLICATE_FINGER)


@FAST
@given(pdc=arrays(np.float64, 4, elements=st.floats(0, 4095)), tips_off=st.floats(-0.2, 0.2))
def test_judge_over_pressure_and_workspace_exactly(pdc, tips_off):
    f = good_frame()
    f.pdc = pdc
    f.tips = f.tips + np.array([tips_off, 0, 0])
    j = judge()
    v = j.on_frame(f, 0.0)
    over = bool(np.any(pdc > 2280.0))
    x = f.tips[[0, 1, 3], 0]
    outside = bool(np.any(x < 0.03) or np.any(x > 0.17))
    assert j.stopped == (over or outside)
    if over:
        assert v.reason == safety.OVER_PRESSURE and v.value > v.threshold == 2280.0


@FAST
@given(delta=_any_array(6))
def test_judge_bad_commands(delta):
    j = judge()
    v = j.on_command(delta, 0.0)
    d = np.asarray(delta, float)
    ok = d.shape == (2,) and np.all(np.isfinite(d)) and np.all(np.abs(d) <= 0.1 + 1e-9)
    assert j.stopped == (not ok)
    if not ok:
        assert v.reason in (safety.COMMAND_BOUNDS, safety.NON_FINITE) and v.text


@FAST
@given(times=st.lists(st.floats(-1e6, 1e6, allow_nan=False), min_size=1, max_size=20), stale=st.floats(0.01, 5.0))
def test_judge_clock_jumps_and_watchdog(times, stale):
    """Receive times in the past or future (clock jumps): never a crash; a frame older than the
    timeout trips; a reset is refused while stale."""
    j = SafetyJudge(SafetyLimits(stale_timeout=stale))
    for k, t in enumerate(times):
        j.on_frame(good_frame(k), t)
        j.check_stale(t)
    last = j.last_frame_time
    v = j.check_stale(last + stale * 2 + 1.0)
    assert not v.ok and j.stopped and v.reason == safety.STALE
    ok, text = j.reset(last + stale * 2 + 1.0)
    assert not ok and "refused" in text
    j.on_frame(good_frame(999), last + stale * 3)
    ok, text = j.reset(last + stale * 3)
    assert ok, text


@FAST
@given(bad=st.sampled_from(FIELDS), value=_any_array(8))
def test_reset_refused_while_condition_holds(bad, value):
    f = good_frame()
    setattr(f, bad, value)
    j = judge()
    j.on_frame(f, 0.0)
    assume(j.stopped)
    ok, _ = j.reset(0.01)
    assert not ok and j.stopped
    j.on_frame(good_frame(2), 0.02)
    ok, text = j.reset(0.03)
    assert ok, text


def test_start_up_stop_needs_a_fresh_good_frame():
    j = judge()
    j.start_stopped(0.0)
    assert j.stopped and j.trip.reason == safety.STARTUP
    ok, text = j.reset(0.1)
    assert not ok and "no sensor frame" in text
    bad = good_frame(1)
    bad.pdc = np.full(4, 2400.0)
    j.on_frame(bad, 0.2)
    assert j.trip.reason == safety.STARTUP, "the first latched reason stays"
    assert not j.reset(0.21)[0], "the over-pressure frame keeps it stopped"
    j.on_frame(good_frame(2), 0.3)
    assert not j.reset(0.3 + j.limits.stale_timeout + 0.01)[0], "a stale frame does not clear it"
    j.on_frame(good_frame(3), 1.0)
    ok, text = j.reset(1.01)
    assert ok and not j.stopped, text


def test_judge_limits_reject_bad_config():
    for kw in ({"workspace_lower": (0.2, 0, 0)}, {"action_lower": (0.2, 0.2)}, {"pdc_emergency": 5000.0},
               {"stale_timeout": 0.0}, {"workspace_upper": (1.0, 1.0)}):
        with pytest.raises(ValueError):
            SafetyLimits(**kw)


# ---------------------------------------------------------------------------------------------
# the monitor node's message conversion (no DDS: message objects straight into its functions)
# ---------------------------------------------------------------------------------------------
from dexrl_msgs.msg import BioTac, BioTacArray, FingertipState  # noqa: E402
from geometry_msgs.msg import Point  # noqa: E402

from dexrl_ros import frames  # noqa: E402


def tactile_frame(msg):
    return Frame.from_tactile(frames.tactile(msg))


def tips_frame(msg):
    return Frame.from_tips(frames.tips(msg))


@FAST
@given(n=st.integers(0, 6), pac_len=st.integers(0, 30), el_len=st.integers(0, 25),
       names=st.integers(0, 6), pdc=st.integers(0, 65535), stamp=st.integers(0, 2**31 - 1))
def test_monitor_conversion_of_malformed_tactile(n, pac_len, el_len, names, pdc, stamp):
    """Any BioTacArray the wire can carry (any finger count, any array length, any uint16 value,
    any stamp): the conversion + judgement never raises, and trips unless the frame is right."""
    arr = BioTacArray(seq=5, finger_names=(NAMES * 2)[:names])
    arr.header.stamp.sec = stamp
    fingers = []
    for i in range(n):
        bt = BioTac(finger_name=(NAMES * 2)[i], pdc=pdc, tdc=2500, tac=2048)
        bt.pac = np.full(pac_len, 2048, np.uint16)
        bt.electrodes = np.full(el_len, 3000, np.uint16)
        fingers.append(bt)
    arr.fingers = fingers
    j = judge()
    try:
        frame = tactile_frame(arr)
    except Exception as exc:  # the node turns this into on_invalid (a trip); it must be a clear error
        j.on_invalid("tactile", safety.Verdict(safety.OUT_OF_RANGE, "tactile", 0, 0, f"malformed: {exc}"), 0.0)
    else:
        j.on_frame(frame, 0.0)
    right = n == 4 and pac_len == 22 and el_len == 19 and pdc <= 2280 and names in (0, 4)
    assert j.stopped == (not right)


@FAST
@given(xyz=st.lists(st.tuples(nasty, nasty, nasty), min_size=0, max_size=6))
def test_monitor_conversion_of_malformed_fingertips(xyz):
    msg = FingertipState(seq=3, finger_names=list(NAMES))
    msg.positions = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in xyz]
    j = judge()
    try:
        j.on_frame(tips_frame(msg), 0.0)
    except frames.FrameError as exc:  # the node turns this into on_invalid (a trip)
        j.on_invalid("tips", safety.Verdict(exc.reason, exc.signal, 0, 0, exc.text), 0.0)
    if len(xyz) != 4 or not np.all(np.isfinite(np.array(xyz, float))):
        assert j.stopped


# ---------------------------------------------------------------------------------------------
# the executor: sensor frames and policies
# ---------------------------------------------------------------------------------------------

from dexrl_ros.execution import EpisodeRunner, observation  # noqa: E402
from dexrl_ros.learning.features import RBFFeatures  # noqa: E402
from dexrl_ros.learning.policy import GaussianPolicy  # noqa: E402
from dexrl_ros.nodes.convert import policy_to_msg  # noqa: E402
from dexrl_ros.nodes.policy_executor import PolicyExecutor  # noqa: E402
from dexrl_ros.sim.config import load_config  # noqa: E402


class _Log:
    def __init__(self):
        self.lines = []

    def error(self, text, **_):
        self.lines.append(("error", text))

    info = warning = error


def fake_executor():
    cfg = load_config(None)
    ex = types.SimpleNamespace()
    ex.runner = EpisodeRunner(cfg, 100, True, 0)
    ex.task_cfg = cfg
    ex.params = {"require_policy_dims": [3, 2]}
    ex.rejected = 0
    ex.samples_under_policy = 0
    ex.waiting_since = None
    ex.safety = None
    ex.foreign_policy = ""
    ex._begin_reset = lambda: None
    log = _Log()
    ex.get_logger = lambda: log
    ex.log = log
    return ex


def initial_policy():
    feats = RBFFeatures.grid([0, 0, 0], [1, 1, 1], [3, 3, 2], 3.0)
    return GaussianPolicy.initial(feats, [-0.1, -0.1], [0.1, 0.1])


def _msg(d):
    from builtin_interfaces.msg import Time

    return policy_to_msg(d, Time())


@FAST
@given(field=st.sampled_from(["theta_mu", "sigma", "action_low", "action_high"]),
       values=st.lists(nasty, min_size=0, max_size=60))
def test_executor_rejects_malformed_policy_keeps_old(field, values):
    ex = fake_executor()
    good = initial_policy()
    good.policy_id = "good"
    PolicyExecutor._on_policy(ex, _msg(good.to_dict()))
    assert ex.runner.policy.policy_id == "good"
    d = good.to_dict()
    d[field] = values
    d["policy_id"] = "bad"
    try:
        msg = _msg(d)
    except Exception:
        return  # cannot even be put on the wire
    PolicyExecutor._on_policy(ex, msg)
    if ex.runner.policy.policy_id == "bad":
        # accepted: then it must be a usable policy: finite, in-bound actions everywhere
        rng = np.random.default_rng(0)
        s = rng.uniform(0, 1, (50, 3))
        a = ex.runner.policy.sample(s, rng)
        m = ex.runner.policy.mean(s)
        assert np.all(np.isfinite(a)) and np.all(np.abs(a) <= 0.1 + 1e-12), (field, values)
        assert np.all(np.isfinite(m)) and np.all(np.abs(m) <= 0.1 + 1e-12), (field, values)
    else:
        assert ex.rejected == 1 and ex.log.lines and "rejected policy 'bad'" in ex.log.lines[-1][1]


@FAST
@given(dims=st.tuples(st.integers(1, 5), st.integers(1, 4)).filter(lambda d: d != (3, 2)))
def test_executor_rejects_wrong_dimensions(dims):
    ds, da = dims
    feats = RBFFeatures.grid([0] * ds, [1] * ds, [2] * ds, 3.0)
    p = GaussianPolicy.initial(feats, [-0.1] * da, [0.1] * da)
    ex = fake_executor()
    PolicyExecutor._on_policy(ex, _msg(p.to_dict()))
    assert ex.runner.policy is None and ex.rejected == 1


@FAST
@given(pdc=st.lists(st.integers(0, 65535), min_size=0, max_size=6),
       xyz=st.lists(st.tuples(nasty, nasty, nasty), min_size=0, max_size=6), dx=nasty)
def test_executor_frame_check(pdc, xyz, dx):
    """The executor turns any frame into a finite, in-range Observation or a ValueError (the
    node then ends the episode with a logged reason)."""
    tac = BioTacArray(seq=1)
    tac.fingers = [BioTac(pdc=p) for p in pdc]
    tips = FingertipState(seq=1)
    tips.positions = [Point(x=float(x), y=float(y), z=float(z)) for x, y, z in xyz]
    tips.dx = float(dx)
    try:
        obs = observation(tac, tips)
    except ValueError as exc:
        assert str(exc)
        return
    assert obs.pdc.shape == (4,) and np.all(obs.pdc <= 4095)
    assert obs.tips.shape == (4, 3) and np.all(np.isfinite(obs.tips)) and math.isfinite(obs.dx)


# ---------------------------------------------------------------------------------------------
# the learner: episodes with garbage never poison the session or its checkpoint
# ---------------------------------------------------------------------------------------------
from dexrl_ros import training  # noqa: E402


def small_session():
    cfg, _, _ = training.learner_settings()
    cfg = dict(cfg, state_grid=[2, 2, 2], action_grid=[2, 2])
    return training.LearnerSession(cfg, 50, "t")


def good_transitions(n, rng):
    return {"s": rng.uniform(0, 1, (n, 3)), "a": rng.uniform(-0.1, 0.1, (n, 2)), "r": rng.normal(size=n),
            "s_next": rng.uniform(0, 1, (n, 3)), "a_next": rng.uniform(-0.1, 0.1, (n, 2)),
            "terminal": np.zeros(n, bool)}


@settings(max_examples=60, deadline=None)
@given(key=st.sampled_from(list(training.TRANSITION_KEYS)), value=_any_array(12), drop=st.booleans())
def test_learner_rejects_garbage_episode_and_stays_intact(tmp_path_factory, key, value, drop):
    rng = np.random.default_rng(0)
    sess = small_session()
    sess.add_episode("ep0", good_transitions(30, rng))
    before = (sess.pi.n_samples, list(sess.consumed), sess.iteration)
    t = good_transitions(10, rng)
    if drop:
        del t[key]
    else:
        t[key] = value
    try:
        sess.add_episode("ep1", t)
    except ValueError as exc:
        assert str(exc)
        assert (sess.pi.n_samples, list(sess.consumed), sess.iteration) == before
    # whatever happened, the session is finite, iterates, and its checkpoint reloads
    sess.add_episode("ep2", good_transitions(40, rng))
    assert np.all(np.isfinite(sess.policy.theta_mu)) and np.all(np.isfinite(sess.policy.sigma))
    path = tmp_path_factory.mktemp("ck") / "ck.npz"
    sess.save(path)
    back = training.LearnerSession.load(path)
    assert back.iteration == sess.iteration and back.consumed == sess.consumed


@settings(max_examples=40, deadline=None)
@given(cut=st.integers(0, 10_000), junk=st.binary(max_size=64))
def test_learner_checkpoint_truncated_or_garbage_is_a_clear_error(tmp_path_factory, cut, junk):
    rng = np.random.default_rng(1)
    sess = small_session()
    sess.add_episode("ep0", good_transitions(60, rng))
    d = tmp_path_factory.mktemp("ck")
    sess.save(d / "ck.npz")
    data = (d / "ck.npz").read_bytes()
    assume(cut < len(data))
    (d / "bad.npz").write_bytes(data[:cut] + junk)
    try:
        back = training.LearnerSession.load(d / "bad.npz")
    except training.CheckpointError as exc:
        assert "bad.npz" in str(exc)
    else:  # only if the garbage happened to leave a whole file
        assert back.iteration == sess.iteration


def test_driver_status_age_counts_the_monitors_stamp():
    from dexrl_ros.lockstep import Status, status_age

    wall = 1_797_000_000.0

    def age(recv, now, stamp):
        return status_age(Status(False, 0, 0, "", stamp, recv, 1, 1), now, wall, 0.5)

    assert age(10.0, 10.1, wall - 0.1)[0] == pytest.approx(0.1)
    # received just now, but published 1 s ago (queued while the driver was stalled): 1 s old
    assert age(10.0, 10.0, wall - 1.0)[0] == pytest.approx(1.0)
    # sim-time, zero and future stamps are never fresh (issue 11: a zero stamp skipped the check)
    for stamp in (3.5, 0.0, wall + 5.0):
        a, _ = age(10.0, 10.2, stamp)
        assert a > 0.5
