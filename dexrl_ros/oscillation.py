"""The oscillation measure of one episode (docs/sim.md, "Oscillation measure"), plain numpy.

The thesis's policy failed on the real hand because the grasp oscillated (ch. 4.5). Per episode,
on the hold phase (from ``SETTLE_S`` after the reset to the end, so the approach from the random
initial grip does not count):

- ``rms_hp``: the RMS of the high-passed p~ (2nd-order Butterworth high-pass, cutoff
  ``HIGHPASS_HZ``, run forward and backward: zero phase, and a slow approach -- a ramp -- passes
  nothing): the part of the pressure error that goes up and down faster than an approach;
- ``dominant_hz``: the frequency of the largest peak of the spectrum of avg(p) (mean and linear
  trend removed, Hann window, zero-padded FFT; 0 Hz excluded);
- ``sign_changes_per_s``: how often the grip action a2 (change of dz) reverses, per second
  (actions within +-``ACTION_DEADBAND`` count as zero and neither start nor break a reversal);
- ``oscillating``: ``rms_hp >= THRESHOLD_RMS`` (calibrated in docs/results.md, "Toward the real
  hand": a high-gain controller on the stick-slip hand is above it, a well-damped one far below,
  and so is sensor noise alone).
"""

from __future__ import annotations

import math
from dataclasses import asdict, dataclass

import numpy as np

SETTLE_S = 0.3
HIGHPASS_HZ = 2.0
THRESHOLD_RMS = 0.18
ACTION_DEADBAND = 0.002
#: fewer hold-phase samples than this: the measure is not computed (nan, not oscillating)
MIN_SAMPLES = 10


@dataclass
class Oscillation:
    rms_hp: float
    dominant_hz: float
    sign_changes_per_s: float
    oscillating: bool
    samples: int  # hold-phase samples the numbers are computed on

    def as_dict(self):
        return asdict(self)


def highpass(x, dt, cutoff_hz=HIGHPASS_HZ):
    """2nd-order Butterworth high-pass at ``cutoff_hz``, forward and backward (zero phase; the
    ends padded by odd reflection, so a linear trend passes as zero)."""
    from scipy.signal import butter, filtfilt

    x = np.asarray(x, float)
    b, a = butter(2, cutoff_hz, btype="highpass", fs=1.0 / dt)
    return filtfilt(b, a, x, padlen=min(len(x) - 1, 3 * max(len(a), len(b))))


def dominant_frequency(x, dt, pad=1024):
    """Frequency (Hz) of the largest spectral peak of x above 0 Hz (mean and linear trend removed,
    Hann window). nan for fewer than MIN_SAMPLES samples or a constant signal."""
    x = np.asarray(x, float)
    n = len(x)
    if n < MIN_SAMPLES:
        return math.nan
    t = np.arange(n)
    x = x - np.polyval(np.polyfit(t, x, 1), t)
    if not np.any(np.abs(x) > 1e-12):
        return math.nan
    spec = np.abs(np.fft.rfft(x * np.hanning(n), n=max(pad, n)))
    freqs = np.fft.rfftfreq(max(pad, n), dt)
    lowest = 1.0 / (n * dt)  # below one period per window: trend, not oscillation
    ok = freqs >= lowest
    return float(freqs[ok][np.argmax(spec[ok])])


def sign_changes(a, deadband=ACTION_DEADBAND):
    """Reversals of the sign of a (|a| <= deadband counts as no sign)."""
    s = [1 if v > deadband else -1 for v in np.asarray(a, float) if abs(v) > deadband]
    return int(sum(1 for u, v in zip(s, s[1:]) if u != v))


def hold_window(n, dt, settle_s=SETTLE_S):
    """First index of the hold phase of an n-sample episode."""
    return min(int(round(settle_s / dt)), n)


def measure(p_tilde, avg_p, grip_action, dt, threshold=THRESHOLD_RMS, settle_s=SETTLE_S):
    """The oscillation measure of one episode from its per-step p~, avg(p) (counts) and grip action
    a2 (normalised), all of one length, sampled every dt seconds."""
    p_tilde = np.asarray(p_tilde, float)
    avg_p = np.asarray(avg_p, float)
    a2 = np.asarray(grip_action, float)
    if not (len(p_tilde) == len(avg_p) == len(a2)):
        raise ValueError(f"measure: p_tilde, avg_p and grip_action must have one length, got "
                         f"{len(p_tilde)}, {len(avg_p)}, {len(a2)}")
    k0 = hold_window(len(p_tilde), dt, settle_s)
    n = len(p_tilde) - k0
    if n < MIN_SAMPLES:
        return Oscillation(math.nan, math.nan, math.nan, False, n)
    hp = highpass(p_tilde[k0:], dt)
    rms = float(np.sqrt(np.mean(hp**2)))
    return Oscillation(rms, dominant_frequency(avg_p[k0:], dt), sign_changes(a2[k0:]) / (n * dt),
                       bool(rms >= threshold), n)
