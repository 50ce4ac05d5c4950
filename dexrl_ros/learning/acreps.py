"""Actor-critic relative entropy policy search, AC-REPS (thesis §2.5, eq 2.18-2.21).

Given Q(s_i, a_i) at the sampled state-action pairs (drawn from the sampling distribution q) and
state features phi(s_i), minimise the dual g(eta, v) (eq 2.18); the weights w_i (eq 2.19) define
p(s, a) proportional to q(s, a) w(s, a) with KL(p || q) <= epsilon. The new Gaussian policy is fitted
by weighted regression (eq 2.20) and weighted covariance (eq 2.21).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.optimize

from .lstd import check_finite


def _check(q, phi_s, epsilon):
    if not (np.isscalar(epsilon) and np.isfinite(epsilon) and epsilon > 0):
        raise ValueError(f"epsilon: the KL bound must be a positive finite number, got {epsilon!r}")
    q = check_finite("q_values", q).ravel()
    phi_s = check_finite("phi_s", phi_s)
    if q.size == 0:
        raise ValueError("q_values: empty data (N = 0)")
    if phi_s.ndim != 2 or phi_s.shape[0] != q.size:
        raise ValueError(f"phi_s: expected ({q.size}, Ds), got shape {phi_s.shape}")
    return q, phi_s


def _softmax_terms(eta, v, q, phi_s):
    """z_i = (Q_i - v^T phi_i) / eta, log-mean-exp L and normalised weights p (shift by the max)."""
    delta = q - phi_s @ v
    z = delta / eta
    m = z.max()
    e = np.exp(z - m)
    s = e.sum()
    lme = m + np.log(s / z.size)  # log (1/N) sum exp(z)
    return delta, z, lme, e / s


def reps_dual(eta, v, q, phi_s, epsilon):
    """Dual g(eta, v) of AC-REPS (eq 2.18) and its analytic gradient.

    g = eps*eta + v^T phi_bar + eta * log( 1/N sum_i exp((Q_i - v^T phi(s_i)) / eta) )
    dg/deta = eps + log(1/N sum exp(z)) - sum_i p_i z_i,   z_i = (Q_i - v^T phi_i) / eta
    dg/dv   = phi_bar - sum_i p_i phi_i,                   p_i = exp(z_i) / sum_j exp(z_j)
    Returns (g, dg/deta, dg/dv). Log-sum-exp stable (shifted by max z).
    """
    q, phi_s = _check(q, phi_s, epsilon)
    if not eta > 0:
        raise ValueError(f"eta: must be positive, got {eta!r}")
    v = np.asarray(v, dtype=float)
    phi_bar = phi_s.mean(0)
    delta, z, lme, p = _softmax_terms(eta, v, q, phi_s)
    g = epsilon * eta + v @ phi_bar + eta * lme
    d_eta = epsilon + lme - p @ z
    d_v = phi_bar - p @ phi_s
    return float(g), float(d_eta), d_v


def reps_weights(eta, v, q, phi_s):
    """Weights w_i proportional to exp((Q_i - v^T phi(s_i)) / eta) (eq 2.18/2.19), normalised to sum 1."""
    q = np.asarray(q, dtype=float).ravel()
    return _softmax_terms(eta, np.asarray(v, dtype=float), q, np.asarray(phi_s, dtype=float))[3]


def kl_to_sampling(weights):
    """KL(p || q) for p = w q on the samples (eq 2.19): sum_i p_i log(N p_i), p normalised."""
    w = np.asarray(weights, dtype=float)
    p = w / w.sum()
    nz = p > 0
    return float(np.sum(p[nz] * np.log(p.size * p[nz])))


@dataclass
class REPSResult:
    weights: np.ndarray  # normalised, sum 1
    kl: float  # achieved KL(p || q)
    eta: float
    v: np.ndarray
    dual: float
    success: bool
    n_iter: int


def reps_dual_hessian(eta, v, q, phi_s):
    """Hessian of the dual (eq 2.18) in (eta, v): (1/eta) Cov_p([z, phi]) with z = (Q - v^T phi)/eta.

    d2g/deta2 = Var_p(z)/eta, d2g/deta dv = Cov_p(z, phi)/eta, d2g/dv2 = Cov_p(phi)/eta.
    Returns a (1 + Ds, 1 + Ds) matrix, eta first.
    """
    q = np.asarray(q, dtype=float).ravel()
    phi_s = np.asarray(phi_s, dtype=float)
    _, z, _, p = _softmax_terms(eta, np.asarray(v, dtype=float), q, phi_s)
    x = np.column_stack([z, phi_s])
    xc = x - p @ x
    return (xc * p[:, None]).T @ xc / eta


class _ScaledDual:
    """The dual in x = (log eta, v) on standardised Q, with cached value/gradient/Hessian."""

    def __init__(self, qs, phi_s, epsilon):
        self.qs, self.phi_s, self.eps = qs, phi_s, epsilon
        self.phi_bar = phi_s.mean(0)
        self._x = None

    LOG_ETA_BOUNDS = (np.log(1e-8), np.log(1e8))  # in units of the spread of Q

    def _eval(self, x):
        if self._x is not None and np.array_equal(x, self._x):
            return
        # trust-region trial steps may leave the sensible range of eta: clip so that the value,
        # gradient and Hessian stay finite (the clipped region is flat, so such steps are rejected)
        eta = float(np.exp(np.clip(x[0], *self.LOG_ETA_BOUNDS)))
        v = x[1:]
        delta, z, lme, p = _softmax_terms(eta, v, self.qs, self.phi_s)
        ez = p @ z
        ephi = p @ self.phi_s
        d_eta = self.eps + lme - ez
        self._x = x.copy()
        self._eta, self._z, self._p, self._ez, self._ephi, self._d_eta = eta, z, p, ez, ephi, d_eta
        self._g = self.eps * eta + v @ self.phi_bar + eta * lme
        self._grad = np.concatenate(([d_eta * eta], self.phi_bar - ephi))

    def fun(self, x):
        self._eval(x)
        return self._g

    def jac(self, x):
        self._eval(x)
        return self._grad

    def hess(self, x):
        self._eval(x)
        eta, z, p = self._eta, self._z, self._p
        zc = z - self._ez
        phic = self.phi_s - self._ephi
        pw = phic * p[:, None]
        h = np.empty((x.size, x.size))
        h[0, 0] = eta * (p @ (zc * zc)) + eta * self._d_eta  # chain rule for log eta
        h[0, 1:] = h[1:, 0] = zc @ pw
        h[1:, 1:] = phic.T @ pw / eta
        return h


def acreps_weights(q, phi_s, epsilon, eta0=None, max_iter=200):
    """Minimise the dual (eq 2.18) over (log eta, v); eta = exp(log eta) stays positive.

    Newton-type trust-region steps with the analytic gradient and Hessian (few iterations even for
    N = 20 000), falling back to L-BFGS-B if they do not converge. Q is centred and scaled by its
    spread for conditioning (the dual is equivariant: eta and v scale with Q, the weights do not
    change); eta, v are returned in the units of Q.
    """
    q, phi_s = _check(q, phi_s, epsilon)
    n, ds = phi_s.shape
    shift = q.max()
    scale = float(np.std(q))
    if not scale > 1e-12 * max(1.0, float(np.abs(q).max())):
        # constant Q: every weight is equal whatever (eta, v); the KL bound is inactive, so its
        # multiplier eta is 0 (the dual's infimum, g -> Q, is approached as eta -> 0)
        w = np.full(n, 1.0 / n)
        return REPSResult(w, 0.0, 0.0, np.zeros(ds), float(shift), True, 0)
    qs = (q - shift) / scale
    dual = _ScaledDual(qs, phi_s, epsilon)
    x0 = np.zeros(ds + 1)
    x0[0] = np.log(eta0 / scale) if eta0 else 0.0
    res = None
    try:
        with np.errstate(over="ignore", invalid="ignore"):
            res = scipy.optimize.minimize(dual.fun, x0, jac=dual.jac, hess=dual.hess, method="trust-exact",
                                          options={"maxiter": max_iter, "gtol": 1e-6})
    except (ValueError, np.linalg.LinAlgError):
        res = None
    lo, hi = _ScaledDual.LOG_ETA_BOUNDS
    if res is None or not (res.success and np.isfinite(res.fun) and lo <= res.x[0] <= hi):
        start = x0 if res is None or not np.all(np.isfinite(res.x)) else res.x.copy()
        start[0] = np.clip(start[0], lo, hi)
        res = scipy.optimize.minimize(dual.fun, start, jac=dual.jac, method="L-BFGS-B",
                                      bounds=[(lo, hi)] + [(None, None)] * ds,
                                      options={"maxiter": 5 * max_iter, "ftol": 1e-13, "gtol": 1e-10})
    eta = float(np.exp(np.clip(res.x[0], lo, hi)))
    v = res.x[1:]
    w = _softmax_terms(eta, v, qs, phi_s)[3]
    return REPSResult(w, kl_to_sampling(w), eta * scale, v * scale, float(res.fun * scale + shift),
                      bool(res.success), int(res.nit))


def weighted_mean_fit(phi_s, actions, weights, ridge=1e-6):
    """theta_mu = (Phi^T W Phi + ridge I)^-1 Phi^T W Y (eq 2.20), W = diag(w) / sum(w).

    phi_s (N, Ds), actions (N, da), weights (N,). Returns theta_mu (Ds, da).
    """
    phi_s = check_finite("phi_s", phi_s)
    y = check_finite("actions", actions)
    y = y[:, None] if y.ndim == 1 else y
    w = check_finite("weights", weights).ravel()
    if y.shape[0] != phi_s.shape[0] or w.size != phi_s.shape[0]:
        raise ValueError(f"actions/weights: row counts {y.shape[0]}/{w.size} differ from phi_s {phi_s.shape[0]}")
    if np.any(w < 0) or w.sum() <= 0:
        raise ValueError("weights: must be non-negative with a positive sum")
    w = w / w.sum()
    pw = phi_s * w[:, None]
    M = phi_s.T @ pw + ridge * np.eye(phi_s.shape[1])
    return np.linalg.solve(M, pw.T @ y)


def weighted_covariance(phi_s, actions, weights, theta_mu):
    """Sigma = (Y - Phi theta_mu)^T W (Y - Phi theta_mu) (eq 2.21), W = diag(w) / sum(w)."""
    y = np.asarray(actions, dtype=float)
    y = y[:, None] if y.ndim == 1 else y
    w = np.asarray(weights, dtype=float).ravel()
    w = w / w.sum()
    r = y - np.asarray(phi_s) @ theta_mu
    sigma = (r * w[:, None]).T @ r
    return 0.5 * (sigma + sigma.T)
