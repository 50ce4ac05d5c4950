"""Actor-critic relative entropy policy search, AC-REPS (thesis §2.5, eq 2.18-2.21).

Given Q(s_i, a_i) at the sampled state-action pairs (drawn from the sampling distribution q) and
state features phi(s_i), minimise the dual g(eta, v) (eq 2.18); the weights w_i (eq 2.19) define
p(s, a) proportional to q(s, a) w(s, a) with KL(p || q) <= epsilon. The new Gaussian policy is fitted
by weighted regression (eq 2.20) and weighted covariance (eq 2.21).
"""

from __future__ import annotations

from dataclasses import dataclass

import numpy as np
import scipy.linalg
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


def _dual(eta, v, q, phi_s, phi_bar, epsilon, order=1):
    """Eq 2.18 (the single implementation): value, gradient and (order 2) Hessian in (eta, v).

    g = eps*eta + v^T phi_bar + eta * L,  L = log( 1/N sum_i exp(z_i) ),  z_i = (Q_i - v^T phi_i) / eta
    dg/deta = eps + L - E_p[z],  dg/dv = phi_bar - E_p[phi],  p_i = exp(z_i) / sum_j exp(z_j)
    Hessian = (1/eta) Cov_p([z, phi])  (d2g/deta2 = Var_p(z)/eta, d2g/deta dv = Cov_p(z, phi)/eta,
    d2g/dv2 = Cov_p(phi)/eta). Log-sum-exp shifted by max z.
    """
    _, z, lme, p = _softmax_terms(eta, v, q, phi_s)
    g = epsilon * eta + v @ phi_bar + eta * lme
    if order == 0:
        return g
    zx = np.empty((z.size, phi_s.shape[1] + 1))
    zx[:, 0] = z
    zx[:, 1:] = phi_s
    mean = p @ zx
    grad = np.concatenate(([epsilon + lme - mean[0]], phi_bar - mean[1:]))
    if order == 1:
        return g, grad
    zx -= mean  # centred in place
    return g, grad, (zx * p[:, None]).T @ zx / eta


def reps_dual(eta, v, q, phi_s, epsilon):
    """Dual g(eta, v) of AC-REPS (eq 2.18) and its analytic gradient (see :func:`_dual`).

    Returns (g, dg/deta, dg/dv). Inputs are checked (ValueError naming the argument).
    """
    q, phi_s = _check(q, phi_s, epsilon)
    if not eta > 0:
        raise ValueError(f"eta: must be positive, got {eta!r}")
    v = np.asarray(v, dtype=float)
    g, grad = _dual(eta, v, q, phi_s, phi_s.mean(0), epsilon)
    return float(g), float(grad[0]), grad[1:]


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
    """Hessian of the dual (eq 2.18) in (eta, v): (1/eta) Cov_p([z, phi]); (1 + Ds) square, eta first."""
    q = np.asarray(q, dtype=float).ravel()
    phi_s = np.asarray(phi_s, dtype=float)
    return _dual(eta, np.asarray(v, dtype=float), q, phi_s, phi_s.mean(0), 1.0, order=2)[2]


class _ScaledDual:
    """The dual on standardised Q as a function of x = (eta, v), for the optimisers."""

    def __init__(self, qs, phi_s, epsilon):
        self.qs, self.phi_s, self.eps = qs, phi_s, epsilon
        self.phi_bar = phi_s.mean(0)

    def value(self, x):
        if not x[0] > 0:
            return np.inf
        return _dual(float(x[0]), x[1:], self.qs, self.phi_s, self.phi_bar, self.eps, order=0)

    def value_grad(self, x):
        return _dual(float(x[0]), x[1:], self.qs, self.phi_s, self.phi_bar, self.eps, order=1)

    def all(self, x):
        return _dual(float(x[0]), x[1:], self.qs, self.phi_s, self.phi_bar, self.eps, order=2)


def _newton(dual, x0, max_iter, tol=1e-12, gtol=1e-7):
    """Damped Newton with backtracking for the jointly convex dual g(eta, v); eta stays > 0.

    Stops when half the squared Newton decrement (the predicted decrease) is below ``tol`` or the
    largest gradient entry is below ``gtol`` (|dg/deta| = |KL - eps| at the current weights; the
    Hessian can be near singular for strongly overlapping RBFs, which slows the decrement test).
    Returns (x, value, iterations, converged).
    """
    x = x0.copy()
    n = x.size
    for it in range(1, max_iter + 1):
        g, grad, hess = dual.all(x)
        if not (np.isfinite(g) and np.all(np.isfinite(grad)) and np.all(np.isfinite(hess))):
            return x, g, it, False
        reg = 1e-9 * max(1.0, np.trace(hess) / n)
        try:
            step = -scipy.linalg.cho_solve(scipy.linalg.cho_factor(hess + reg * np.eye(n)), grad)
        except np.linalg.LinAlgError:
            step = -np.linalg.lstsq(hess, grad, rcond=None)[0]
        slope = grad @ step
        if not slope < 0:
            step, slope = -grad, -(grad @ grad)
        if -slope / 2 < tol or np.abs(grad).max() < gtol:
            return x, g, it, True
        t = 1.0
        while True:
            xn = x + t * step
            gn = dual.value(xn)
            if gn <= g + 0.25 * t * slope:
                break
            t *= 0.5
            if t < 1e-14:
                return x, g, it, bool(np.abs(grad).max() < 100 * gtol)
        x = xn
    return x, dual.value(x), max_iter, False


def acreps_weights(q, phi_s, epsilon, eta0=None, max_iter=100):
    """Minimise the dual (eq 2.18) over (eta, v) with eta > 0.

    Damped Newton steps with the analytic gradient and Hessian (the dual is jointly convex;
    about 10-20 steps even for N = 20 000), L-BFGS-B with eta bounded away from 0 as a fallback.
    Q is centred and scaled by its spread for conditioning (the dual is equivariant: eta and v
    scale with Q, the weights do not change); eta, v are returned in the units of Q.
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
    x0[0] = eta0 / scale if eta0 else 1.0
    with np.errstate(over="ignore", invalid="ignore", divide="ignore"):
        x, fval, nit, ok = _newton(dual, x0, max_iter)
    if not (ok and np.isfinite(fval)):
        start = x if np.all(np.isfinite(x)) and x[0] > 0 else x0
        res = scipy.optimize.minimize(dual.value_grad, start, jac=True, method="L-BFGS-B",
                                      bounds=[(1e-8, None)] + [(None, None)] * ds,
                                      options={"maxiter": 10 * max_iter, "ftol": 1e-14, "gtol": 1e-10})
        x, fval, nit, ok = res.x, res.fun, nit + res.nit, bool(res.success)
    eta = float(x[0])
    v = x[1:]
    w = _softmax_terms(eta, v, qs, phi_s)[3]
    return REPSResult(w, kl_to_sampling(w), eta * scale, v * scale, float(fval * scale + shift), ok, int(nit))


def weighted_mean_fit(phi_s, actions, weights, ridge):
    """theta_mu = (Phi^T W Phi + ridge I)^-1 Phi^T W Y (eq 2.20), W = diag(w) / sum(w).

    phi_s (N, Ds), actions (N, da), weights (N,). Returns theta_mu (Ds, da). The thesis has no
    ridge; it is the learner config's ``ridge`` (config/learning.yaml, default 1e-6). With wide
    RBFs Phi^T W Phi is nearly singular, and the ridge decides much of the fitted mean: it is the
    main cause of the Fig 3.4 AC-REPS level (docs/results.md, "What causes the AC-REPS level").
    """
    if not (np.isscalar(ridge) and np.isfinite(ridge) and ridge >= 0):
        raise ValueError(f"ridge: must be a finite number >= 0, got {ridge!r}")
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
