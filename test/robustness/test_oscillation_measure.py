"""The oscillation measure (dexrl_ros.oscillation) on synthetic signals of known frequency and
amplitude, on trends that are no oscillation, on noise, and on bad input."""

import math

import numpy as np
import pytest

from dexrl_ros import oscillation as osc

DT = 0.01
T = np.arange(100) * DT  # one 100-step episode at 100 Hz


def _p(pt):
    """avg(p) (counts) of a p~ signal (the inverse of Fig 4.3's tanh at p_d = 100)."""
    return 100.0 + 100.0 / math.pi * np.arctanh(np.clip(pt, -0.999, 0.999))


@pytest.mark.parametrize("f", [4.0, 7.5, 12.0, 25.0])
def test_sine_of_known_frequency(f):
    amp = 0.4
    pt = amp * np.sin(2 * math.pi * f * T + 0.3)
    a2 = 0.05 * np.sign(np.sin(2 * math.pi * f * T + 0.3))  # a bang-bang grip following it
    m = osc.measure(pt, _p(pt), a2, DT)
    assert m.samples == 70  # the hold phase: from 0.3 s on
    # well above the 2 Hz cutoff the high-pass keeps the sine: rms = amplitude / sqrt(2)
    assert m.rms_hp == pytest.approx(amp / math.sqrt(2), rel=0.08)
    assert m.dominant_hz == pytest.approx(f, abs=0.5)
    assert m.sign_changes_per_s == pytest.approx(2 * f, rel=0.15)
    assert m.oscillating


def test_small_oscillation_is_below_the_threshold():
    pt = 0.05 * np.sin(2 * math.pi * 7.0 * T)
    m = osc.measure(pt, _p(pt), np.zeros_like(T), DT)
    assert m.rms_hp == pytest.approx(0.05 / math.sqrt(2), rel=0.1)
    assert m.dominant_hz == pytest.approx(7.0, abs=0.5)
    assert not m.oscillating and m.sign_changes_per_s == 0.0


def test_threshold_is_the_verdict():
    amp = osc.THRESHOLD_RMS * math.sqrt(2)
    above = amp * 1.1 * np.sin(2 * math.pi * 10 * T)
    below = amp * 0.9 * np.sin(2 * math.pi * 10 * T)
    assert osc.measure(above, _p(above), 0 * T, DT).oscillating
    assert not osc.measure(below, _p(below), 0 * T, DT).oscillating


def test_an_approach_is_no_oscillation():
    # a slow linear approach and an exponential one from far off: trends, not oscillation
    ramp = np.linspace(-0.8, 0.0, 100)
    expo = -0.9 * np.exp(-T / 0.25)
    for pt in (ramp, expo):
        m = osc.measure(pt, _p(pt), -0.05 * pt, DT)
        assert m.rms_hp < 0.05 and not m.oscillating
        assert m.sign_changes_per_s == 0.0


def test_sensor_noise_alone_is_no_oscillation():
    rng = np.random.default_rng(0)
    # 3 counts of pdc noise per finger (the top of the randomised range): p~ noise ~ 0.067
    noise = math.pi / 100 * 3.0 / math.sqrt(2) * rng.standard_normal(100)
    m = osc.measure(noise, _p(noise), 0 * T, DT)
    assert 0.03 < m.rms_hp < 0.09 and not m.oscillating


def test_oscillation_on_top_of_an_approach_is_found():
    pt = np.linspace(-0.6, 0.0, 100) + 0.35 * np.sin(2 * math.pi * 8.0 * T)
    m = osc.measure(pt, _p(pt), 0 * T, DT)
    assert m.dominant_hz == pytest.approx(8.0, abs=0.5) and m.oscillating


def test_sign_changes_ignore_the_deadband():
    a = np.array([0.01, 0.001, -0.001, 0.02, -0.03, 0.0, -0.01, 0.02])
    assert osc.sign_changes(a) == 2  # +, (small), (small), +, -, (zero), -, +: two reversals
    assert osc.sign_changes(np.zeros(10)) == 0


def test_short_episodes_and_bad_input():
    short = np.zeros(35)  # 5 samples after the settling time
    m = osc.measure(short, short + 100, short, DT)
    assert math.isnan(m.rms_hp) and not m.oscillating and m.samples == 5
    with pytest.raises(ValueError, match="one length"):
        osc.measure(np.zeros(50), np.zeros(50), np.zeros(49), DT)
    flat = osc.measure(np.zeros(100), np.full(100, 100.0), np.zeros(100), DT)
    assert flat.rms_hp == 0.0 and math.isnan(flat.dominant_hz) and not flat.oscillating
