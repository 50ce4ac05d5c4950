"""A simple BioTac (SynTouch) fingertip model, one frame per 100 Hz control period.

Inputs per finger: the contact normal force F (N, ground truth from the simulator), the unit
direction of the contact point seen from the sensor centre in the sensor (distal link) frame,
and the control period. Outputs per finger, 12-bit integer counts in [0, 4095] like the real
sensor's ADC:

pdc (static pressure)
    pdc = pdc_baseline + S * tanh(pdc_gain * F / S) + N(0, pdc_noise^2)       S = pdc_saturation
    linear (pdc_gain counts/N) for small forces, saturating smoothly, monotone in F.
    With pdc_tau > 0 the force term lags as a first-order low-pass with that time constant
    (sampled per frame: y += (1 - exp(-dt / pdc_tau)) (x - y)), the sensor's delayed response.
pac (dynamic pressure), 22 samples per frame (2.2 kHz, as the real sensor streams them)
    the force is interpolated linearly across the frame and passed through a first-order
    high-pass filter with time constant pac_tau; pac_k = pac_baseline + pac_gain * y_k + noise.
    So pac only moves while the contact force changes (touch, release, slip, pressing).
tdc, tac (temperature and its change)
    near constant: baseline + noise (the thermal response to contact is not modelled).
electrodes (19 impedances)
    e_j = e_base_j - electrode_gain * F * exp(-angle_j^2 / (2 spread^2)) + noise, where angle_j is
    (with angle^2 evaluated as 2 (1 - cos angle), equal for small angles)
    the angle between electrode j's direction u_j and the contact direction: electrodes under the
    contact point drop most, the far side stays at baseline. e_base_j = electrode_baseline plus a
    fixed per-electrode offset (seed-independent) so the 19 channels are distinguishable.

Electrode layout (ELECTRODE_DIRS): an approximation of the BioTac's 19 electrodes in the sensor
frame (+x = pad normal, +z = towards the fingertip's end): two side rows of six, four around the
tip and three along the pad centre -- not the manufacturer's coordinates.

All noise comes from the ``numpy.random.Generator`` passed in, so a seeded run is reproducible.
"""

import math

import numpy as np

N_PAC = 22
N_ELECTRODES = 19
ADC_MAX = 4095


def _electrode_dirs():
    deg = math.pi / 180.0
    layout = []
    for phi in (50.0, -50.0):  # two side rows
        for theta in (-40.0, -20.0, 0.0, 20.0, 40.0, 60.0):
            layout.append((phi, theta))
    layout += [(20.0, 70.0), (-20.0, 70.0), (0.0, 82.0), (0.0, 55.0)]  # around the tip
    layout += [(0.0, -30.0), (0.0, -5.0), (0.0, 20.0)]  # pad centre
    dirs = []
    for phi, theta in layout:
        p, t = phi * deg, theta * deg
        dirs.append((math.cos(t) * math.cos(p), math.cos(t) * math.sin(p), math.sin(t)))
    return np.array(dirs)


ELECTRODE_DIRS = _electrode_dirs()
#: fixed per-electrode baseline offsets (counts), independent of any seed
ELECTRODE_OFFSETS = np.round(60.0 * np.sin(1.7 * np.arange(N_ELECTRODES) + 0.3))


class BioTacModel:
    """Vectorised BioTac model for ``n`` fingertips."""

    def __init__(self, cfg, control_dt, n=4):
        self.p = dict(cfg["biotac"])
        self.n = n
        self.dt = float(control_dt)
        dts = self.dt / N_PAC
        tau = self.p["pac_tau"]
        self.alpha = tau / (tau + dts)
        k = np.arange(1, N_PAC + 1)
        self._ak = self.alpha**k  # alpha^k, k = 1..22
        self._ramp = self.alpha * (1.0 - self._ak) / (1.0 - self.alpha)
        self.e_base = self.p["electrode_baseline"] + ELECTRODE_OFFSETS
        self._spread2 = 2.0 * self.p["electrode_spread"] ** 2
        p = self.p
        self._k_el = 2.0 / self._spread2
        self._dirs_scaled = np.ascontiguousarray(ELECTRODE_DIRS.T) * self._k_el
        self._S = p["pdc_saturation"]
        self._g_over_S = p["pdc_gain"] / p["pdc_saturation"]
        self._pac_matrix = p["pac_gain"] * np.vstack([self._ak, self._ramp])
        self._noise_scale = np.concatenate(
            [[p["pdc_noise"], p["tdc_noise"], p["tac_noise"]], np.full(N_PAC, p["pac_noise"]),
             np.full(N_ELECTRODES, p["electrode_noise"])]
        )
        self._base_row = np.concatenate(
            [[p["pdc_baseline"], p["tdc_baseline"], p["tac_baseline"]], np.full(N_PAC, p["pac_baseline"]), self.e_base]
        ) + 0.5
        self.set_pdc(p["pdc_tau"], p["pdc_noise"])
        self.reset()

    def set_pdc(self, tau, noise):
        """Change the pdc lag time constant (s, 0: none) and noise (counts, std)."""
        self.pdc_tau = float(tau)
        self._pdc_alpha = 1.0 - np.exp(-self.dt / self.pdc_tau) if self.pdc_tau > 0.0 else 1.0
        self._noise_scale[0] = float(noise)

    def _pdc_force_term(self, F):
        return self._S * np.tanh(F * self._g_over_S)

    def reset(self, force=None):
        self.f_prev = np.zeros(self.n) if force is None else np.array(force, float)
        self.hp = np.zeros(self.n)  # high-pass filter state (N)
        self.pdc_lp = self._pdc_force_term(self.f_prev)  # lagged pdc term (counts), from the force at reset

    def step(self, force, contact_dir, rng):
        """One frame. force (n,) N >= 0; contact_dir (n, 3) unit vectors (any value where F = 0).

        Returns dict pdc (n,), tdc (n,), tac (n,), pac (n, 22), electrodes (n, 19), all int32.
        """
        p = self.p
        F = np.maximum(np.asarray(force, float), 0.0)
        # baseline (+0.5 for rounding) + noise for every channel at once:
        # columns pdc, tdc, tac, pac[22], electrodes[19]
        out = rng.standard_normal((self.n, 3 + N_PAC + N_ELECTRODES))
        out *= self._noise_scale
        out += self._base_row
        if self.pdc_tau > 0.0:
            self.pdc_lp = self.pdc_lp + self._pdc_alpha * (self._pdc_force_term(F) - self.pdc_lp)
            out[:, 0] += self.pdc_lp
        else:
            out[:, 0] += self._S * np.tanh(F * self._g_over_S)
        delta = (F - self.f_prev) * (1.0 / N_PAC)  # force change per pac sample
        hd = np.empty((self.n, 2))
        hd[:, 0] = self.hp
        hd[:, 1] = delta
        out[:, 3 : 3 + N_PAC] += hd @ self._pac_matrix  # pac_gain * (alpha^k hp + ramp_k delta)
        self.hp = self.hp * self._ak[-1] + delta * self._ramp[-1]
        self.f_prev = F
        # Gaussian in the angle, evaluated via angle^2 ~ 2 (1 - cos(angle)) (no arccos needed)
        resp = np.exp(np.dot(contact_dir, self._dirs_scaled) - self._k_el)
        resp *= (-p["electrode_gain"] * F)[:, None]
        out[:, 3 + N_PAC :] += resp
        np.clip(out, 0.0, ADC_MAX + 0.499, out=out)
        qv = out.astype(np.int32)  # truncation of x + 0.5: rounding to the nearest count
        return {"pdc": qv[:, 0], "tdc": qv[:, 1], "tac": qv[:, 2], "pac": qv[:, 3 : 3 + N_PAC],
                "electrodes": qv[:, 3 + N_PAC :]}
