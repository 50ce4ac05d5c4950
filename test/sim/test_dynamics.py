"""The dynamics options (docs/sim.md, "Dynamics"): each one's effect on the simulated hand,
measured; their validation; per-episode randomisation, seeded; the record the driver publishes."""

import types

import numpy as np
import pytest

from dexrl_ros.sim import dynamics as dyn
from dexrl_ros.sim.backend import make_backend
from dexrl_ros.sim.biotac import BioTacModel
from dexrl_ros.sim.config import load_config
from dexrl_ros.sim.model import build_model

STICK = {"mujoco": {"joint_friction": 0.03, "joint_friction_static": 0.06}}


def _avg(o):
    return 0.5 * (o.pressure[0] + o.pressure[3])


def _ramp(over, steps=160, a2=-0.004, seed=1):
    """avg(p) while the grip closes slowly (a2 per step) and opens again at the same rate."""
    h = make_backend("mujoco", load_config(over))
    h.reset(seed=seed)
    out = [_avg(h.step([0.0, a2 if k < steps // 2 else -a2])) for k in range(steps)]
    h.close()
    return np.array(out)


# --- each option's effect -----------------------------------------------------------------------

def test_stick_slip_friction_makes_the_pressure_jump():
    nominal = _ramp({})
    kinetic = _ramp({"mujoco": {"joint_friction": 0.03}})
    stick = _ramp(STICK)
    jump = {k: np.max(np.abs(np.diff(v))) for k, v in (("nominal", nominal), ("kinetic", kinetic), ("stick", stick))}
    # ideal joints follow a slow ramp smoothly (steps of a few counts: the ramp plus sensor noise)
    assert jump["nominal"] < 8.0, jump
    # breakaway above sliding friction: the joints stick, then slip -- sudden jumps of the grip
    assert jump["stick"] > 20.0 and jump["stick"] > 3 * jump["nominal"], jump
    assert jump["kinetic"] < 0.6 * jump["stick"], jump
    # dry friction (even without stick-slip) opposes the motion: the grip lags the ramp
    assert np.mean(np.abs(kinetic - nominal)) > 5.0


def test_stribeck_curve():
    v = np.array([0.0, 0.01, 0.02, 1.0])
    f = dyn.stribeck(v, 0.03, 0.06, 0.01)
    assert f[0] == pytest.approx(0.06) and f[-1] == pytest.approx(0.03)
    assert np.all(np.diff(f) < 0) and f[1] == pytest.approx(0.03 + 0.03 * np.exp(-1))
    np.testing.assert_array_equal(dyn.stribeck(v, 0.03, 0.03, 0.01), 0.03)  # static = kinetic: constant


def _close(over, steps=10, a2=-0.05, seed=3):
    h = make_backend("mujoco", load_config(over))
    p0 = _avg(h.reset(seed=seed))
    for k in range(steps + 10):
        o = h.step([0.0, a2 if k < steps else 0.0])
    h.close()
    return _avg(o) - p0


def test_pd_gains_stiffen_the_grip():
    base = _close({})
    double = _close({"mujoco": {"kp": 20.0, "kv": 0.3}})
    half = _close({"mujoco": {"kp": 5.0, "kv": 0.075}})
    # the same 2.5 mm of commanded squeeze: the compliance is in the position controllers
    assert double > 1.5 * base and half < 0.7 * base, (half, base, double)


@pytest.mark.parametrize("backend", ["mujoco", "kinematic"])
def test_command_latency_delays_by_whole_periods(backend):
    def response(latency, impulse):
        h = make_backend(backend, load_config({"command_latency": latency, "biotac": {"pdc_noise": 0.0}}))
        h.reset(seed=2)
        gap = []
        for k in range(6):
            h.step([0.0, impulse if k == 0 else 0.0])  # one opening command at step 0
            gap.append(h.ctrl.tip_index[2] - h.ctrl.tip_thumb[2])
        h.close()
        return np.array(gap)

    # the effect of the command: the tip-target gap against the same run without it
    now = response(0.0, 0.1) - response(0.0, 0.0)
    late = response(0.03, 0.1) - response(0.03, 0.0)
    assert now[0] == pytest.approx(0.0005, rel=0.15)  # 0.1 x 5 mm (one IK iteration), in the same period
    np.testing.assert_array_equal(late[:3], 0.0)  # nothing for 3 periods (30 ms)
    assert late[3] == pytest.approx(now[0], rel=0.05)


def test_pdc_lag_is_first_order():
    cfg = load_config({"biotac": {"pdc_tau": 0.03, "pdc_noise": 0.0}})
    bt = BioTacModel(cfg, 0.01, n=1)
    rng = np.random.default_rng(0)
    dirs = np.array([[1.0, 0.0, 0.0]])
    p = np.array([bt.step(np.array([1.0]), dirs, rng)["pdc"][0] for _ in range(12)]) - 2000.0
    final = 2000.0 * np.tanh(100.0 / 2000.0)  # the unlagged response to 1 N
    expected = final * (1.0 - np.exp(-0.01 * np.arange(1, 13) / 0.03))
    np.testing.assert_allclose(p, expected, atol=0.51)  # integer counts
    bt0 = BioTacModel(load_config({"biotac": {"pdc_noise": 0.0}}), 0.01, n=1)
    assert bt0.step(np.array([1.0]), dirs, rng)["pdc"][0] - 2000 == round(final)


def test_pdc_lag_delays_the_hands_pressure_response():
    def rise(tau):
        h = make_backend("mujoco", load_config({"biotac": {"pdc_tau": tau, "pdc_noise": 0.0}}))
        p0 = _avg(h.reset(seed=3))
        out = [_avg(h.step([0.0, -0.1 if k < 2 else 0.0])) - p0 for k in range(12)]
        h.close()
        return np.array(out)

    fast, slow = rise(0.0), rise(0.05)
    assert slow[1] < 0.6 * fast[1]
    assert slow[-1] == pytest.approx(fast[-1], abs=0.25 * abs(fast[-1]))


def test_pdc_noise_sets_the_counts_std():
    for sigma in (0.0, 5.0):
        bt = BioTacModel(load_config({"biotac": {"pdc_noise": sigma}}), 0.01, n=4)
        rng = np.random.default_rng(1)
        pdc = np.array([bt.step(np.full(4, 0.5), np.tile([1.0, 0, 0], (4, 1)), rng)["pdc"] for _ in range(2000)])
        assert pdc.std() == pytest.approx(sigma, abs=0.3 if sigma else 1e-9)


def _drift(over, steps=100, seed=3):
    h = make_backend("mujoco", load_config(over))
    x0 = h.reset(seed=seed).object_position.copy()
    for _ in range(steps):
        o = h.step([0.0, 0.0])
    h.close()
    return 1000 * float(np.linalg.norm(o.object_position - x0))  # mm


def test_object_mass_heavy_objects_slip_out():
    assert _drift({}) < 1.0  # 30 g: held
    assert _drift({"object": {"mass": 0.3}}) > 50.0  # 300 g: the same grip cannot hold it


def test_object_friction_slippery_objects_slip_out():
    assert _drift({"object": {"mass": 0.05, "friction": 1.5}}) < 1.0
    assert _drift({"object": {"mass": 0.05, "friction": 0.5}}) > 50.0


def test_noslip_stops_the_creep_of_a_held_object():
    soft = _drift({"object": {"friction": 0.3}}, steps=200)
    hard = _drift({"object": {"friction": 0.3}, "mujoco": {"noslip_iterations": 5}}, steps=200)
    assert 0.1 < soft < 2.0 and hard < 0.3 * soft, (soft, hard)


def test_softer_biotac_contact_penetrates_deeper():
    def depth(tc):
        h = make_backend("mujoco", load_config({"mujoco": {"contact_timeconst": tc}}))
        h.reset(seed=3)
        for _ in range(20):
            h.step([0.0, 0.0])
        d = min(h.data.contact[i].dist for i in range(h.data.ncon))
        h.close()
        return d

    assert depth(0.03) < depth(0.01) - 2e-4  # metres: deeper (more negative distance)


# --- validation ---------------------------------------------------------------------------------

@pytest.mark.parametrize("over, name", [
    ({"command_latency": 0.015}, "command_latency"),  # not a whole number of periods
    ({"command_latency": 0.06}, "command_latency"),  # more than 5 periods
    ({"mujoco": {"joint_friction": 0.05, "joint_friction_static": 0.02}}, "mujoco.joint_friction_static"),
    ({"mujoco": {"joint_friction": -0.01}}, "mujoco.joint_friction"),
    ({"mujoco": {"contact_timeconst": 0.003}}, "mujoco.contact_timeconst"),
    ({"mujoco": {"noslip_iterations": 2.5}}, "mujoco.noslip_iterations"),
    ({"biotac": {"pdc_tau": 0.5}}, "biotac.pdc_tau"),
    ({"randomise": {"gain_scale": [0.05, 2.0]}}, "randomise.gain_scale"),
    ({"randomise": {"object_mass": [0.05, 0.02]}}, "randomise.object_mass"),
    ({"randomise": {"command_latency": [0.0, 0.1]}}, "randomise.command_latency"),
    ({"randomise": {"enabled": "yes"}}, "randomise.enabled"),
    ({"randomise": {"object_width": [0.02, 0.03]}}, "randomise.object_width"),
])
def test_bad_dynamics_options_name_the_parameter(over, name):
    with pytest.raises(ValueError, match=name.replace(".", r"\.")):
        load_config(over)


# --- the record, randomisation ------------------------------------------------------------------

def test_defaults_are_the_config_and_nothing_is_drawn(cfg):
    assert not dyn.randomised(cfg)
    rec = dyn.nominal(cfg)
    assert rec["kp"] == 10.0 and rec["command_latency"] == 0.0 and rec["joint_friction_static"] == 0.0
    assert set(dyn.nominal(cfg, "kinematic")) == set(dyn.KINEMATIC)
    for backend in ("mujoco", "kinematic"):
        h = make_backend(backend, cfg)
        h.reset(seed=4)
        assert not h.dynamics_randomised and h.dynamics == dict(dyn.nominal(cfg, backend), object_width=0.03)
        h.close()


def test_draws_are_seeded_and_inside_the_ranges():
    cfg = load_config({"randomise": {"enabled": True, "command_latency": [0.0, 0.03]}})
    r = cfg["randomise"]
    recs = [dyn.draw(cfg, dyn.episode_rng(s, None)) for s in range(200)]
    assert recs[7] == dyn.draw(cfg, dyn.episode_rng(7, None))
    assert recs[7] != recs[8]
    for key, names in dyn.RANDOMISED.items():
        if r[key] is None:
            continue
        for name in names:
            vals = np.array([x[name] for x in recs])
            scale = cfg["mujoco"][name] if key == "gain_scale" else 1.0
            lo, hi = r[key][0] * scale, r[key][1] * scale
            if name == "joint_friction_static":  # raised to the kinetic level when drawn below it
                assert np.all(vals >= np.array([x["joint_friction"] for x in recs]))
                lo = 0.0
            assert vals.min() >= lo - 1e-12 and vals.max() <= hi + 1e-12, name
            assert vals.max() - vals.min() > 0.5 * (hi - lo), name  # they do vary
    lat = np.array([x["command_latency"] for x in recs]) / 0.01
    np.testing.assert_allclose(lat, np.round(lat), atol=1e-9)
    assert set(np.round(lat).astype(int)) == {0, 1, 2, 3}
    np.testing.assert_allclose([x["kp"] / x["kv"] for x in recs], 10.0 / 0.15)  # one scale for both gains
    assert set(dyn.draw(cfg, dyn.episode_rng(1, None), "kinematic")) == set(dyn.KINEMATIC)


@pytest.mark.parametrize("backend", ["mujoco", "kinematic"])
def test_a_randomised_hand_applies_its_draw(backend):
    cfg = load_config({"randomise": {"enabled": True}, "object": {"width_range": [0.025, 0.035]}})
    h = make_backend(backend, cfg)
    o5 = h.reset(seed=5)
    rec5 = dict(h.dynamics)
    assert h.dynamics_randomised
    expected = dyn.draw(cfg, dyn.episode_rng(5, None), backend)
    assert {k: v for k, v in rec5.items() if k != "object_width"} == {k: v for k, v in expected.items()
                                                                      if k != "object_width"}
    assert rec5["object_width"] == h.object_width == o5.object_width
    assert h.delay.n == round(rec5["command_latency"] / 0.01)
    assert h.biotac.pdc_tau == rec5["pdc_tau"] and h.biotac._noise_scale[0] == rec5["pdc_noise"]
    if backend == "mujoco":
        m = h.model
        np.testing.assert_array_equal(m.actuator_gainprm[:, 0], rec5["kp"])
        np.testing.assert_array_equal(m.actuator_biasprm[:, 2], -rec5["kv"])
        assert m.body_mass[m.body("object").id] == rec5["object_mass"]
        np.testing.assert_array_equal(m.geom_friction[:, 0], rec5["object_friction"])
    h.reset(seed=6)
    assert h.dynamics != rec5
    again = h.reset(seed=5)
    assert h.dynamics == rec5
    np.testing.assert_array_equal(again.pdc, o5.pdc)
    np.testing.assert_array_equal(again.joint_positions, o5.joint_positions)
    h.close()


def test_applying_a_record_at_run_time_equals_building_with_it():
    over = {"mujoco": {"kp": 17.0, "kv": 0.3, "joint_friction": 0.03, "joint_friction_static": 0.06,
                       "contact_timeconst": 0.02, "noslip_iterations": 3},
            "object": {"mass": 0.05, "friction": 1.3}, "biotac": {"pdc_tau": 0.02, "pdc_noise": 2.5}}
    built = build_model(load_config(over))
    h = make_backend("mujoco", load_config())
    h._apply_dynamics(dyn.nominal(load_config(over)))
    exact = ("actuator_gainprm", "actuator_biasprm", "dof_frictionloss", "dof_solref", "dof_solimp", "geom_solref",
             "geom_friction", "body_mass")
    for name in dir(built):
        a = getattr(built, name, None)
        if not isinstance(a, np.ndarray) or name.startswith("_") or a.dtype.kind not in "fiub":
            continue
        b = getattr(h.model, name)
        if name in exact:
            np.testing.assert_array_equal(a, b, err_msg=name)
        else:
            np.testing.assert_allclose(a, b, rtol=1e-12, atol=1e-15, err_msg=name)
    assert h.model.opt.noslip_iterations == built.opt.noslip_iterations == 3
    h.close()


def test_record_message_round_trip_and_bad_messages():
    cfg = load_config({"randomise": {"enabled": True}})
    rec = dict(dyn.draw(cfg, dyn.episode_rng(3, None)), object_width=0.031)
    msg = dyn.fill_message(types.SimpleNamespace(), rec, "mujoco", True, episode_id=12, seq=99)
    assert msg.names == list(dyn.PARAMS) and len(msg.units) == len(msg.values) == len(dyn.PARAMS)
    assert (msg.backend, msg.randomised, msg.episode_id, msg.seq) == ("mujoco", True, 12, 99)
    assert dyn.from_message(msg) == rec
    assert any(line.startswith("command_latency = ") and line.endswith(" s") for line in dyn.describe(rec))
    for bad, what in ((dict(names=["kp"], values=[1.0, 2.0]), "names but"),
                      (dict(names=["kp", "kp"], values=[1.0, 2.0]), "repeated"),
                      (dict(names=["warp_drive"], values=[1.0]), "unknown"),
                      (dict(names=["kp"], values=[float("nan")]), "non-finite")):
        with pytest.raises(ValueError, match=what):
            dyn.from_message(types.SimpleNamespace(**bad))


def test_command_delay_queue():
    d = dyn.CommandDelay(2)
    out = [d.push(np.array([k, -k], float)).tolist() for k in range(1, 5)]
    assert out == [[0, 0], [0, 0], [1, -1], [2, -2]]
    d.reset(0)
    a = np.array([3.0, 4.0])
    assert d.push(a) is a
    with pytest.raises(ValueError, match="whole number"):
        d.reset(1.5)
