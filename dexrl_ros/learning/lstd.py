"""Least-squares temporal-difference learning of Q (thesis §2.4, eq 2.3, 2.7-2.16, 3.2).

A_hat and b_hat are *sums* over samples (eq 2.13), so a fixed ridge lambda weakens as data grows.
Terminal samples (e-stop, workspace exit) do not bootstrap: their phi' is zero.
"""

from __future__ import annotations

import numpy as np
import scipy.linalg


def check_finite(name, x):
    x = np.asarray(x, dtype=float)
    if not np.all(np.isfinite(x)):
        raise ValueError(f"{name}: contains NaN or infinite values")
    return x


def _check_batch(phi, phi_next, rewards, terminal):
    phi = check_finite("phi", phi)
    phi_next = check_finite("phi_next", phi_next)
    rewards = check_finite("rewards", rewards).ravel()
    if phi.ndim != 2:
        raise ValueError(f"phi: expected (N, D), got shape {phi.shape}")
    if phi.shape[0] == 0:
        raise ValueError("phi: empty data (N = 0)")
    if phi_next.shape != phi.shape:
        raise ValueError(f"phi_next: shape {phi_next.shape} does not match phi {phi.shape}")
    if rewards.shape[0] != phi.shape[0]:
        raise ValueError(f"rewards: {rewards.shape[0]} values for {phi.shape[0]} samples")
    if terminal is None:
        terminal = np.zeros(phi.shape[0], dtype=bool)
    else:
        terminal = np.asarray(terminal, dtype=bool).ravel()
        if terminal.shape[0] != phi.shape[0]:
            raise ValueError(f"terminal: {terminal.shape[0]} flags for {phi.shape[0]} samples")
    return phi, phi_next, rewards, terminal


def lstd_statistics(phi, phi_next, rewards, gamma, terminal=None):
    """A_hat = Phi^T (Phi - gamma Phi'), b_hat = Phi^T R (eq 2.13). phi' = 0 where terminal.

    theta = A_hat^-1 b_hat is the fixed point theta = u*(theta) of the least-squares solution
    u* = (Phi^T Phi)^-1 Phi^T (R + gamma Phi' theta) of eq 2.12 (minimising the MSTDE, eq 2.11).

    Returns (A_hat (D, D), b_hat (D,)).
    """
    if not (0.0 <= gamma <= 1.0):
        raise ValueError(f"gamma: must be in [0, 1], got {gamma!r}")
    phi, phi_next, rewards, terminal = _check_batch(phi, phi_next, rewards, terminal)
    diff = _phi_minus_gamma_phi_next(phi, phi_next, gamma, terminal)
    return phi.T @ diff, phi.T @ rewards


def _phi_minus_gamma_phi_next(phi, phi_next, gamma, terminal, overwrite=False):
    """Phi - gamma Phi' of eq 2.13 with Phi' = 0 on terminal rows. ``overwrite``: reuse phi_next's
    memory (saves one N x D copy; the caller's phi_next is destroyed)."""
    if overwrite and phi_next.dtype == np.float64 and phi_next.flags.writeable:
        diff = phi_next
        diff[terminal] = 0.0
    else:
        diff = np.where(terminal[:, None], 0.0, phi_next)
    diff *= -gamma
    diff += phi
    return diff


def lstd_solve(A, b, lam=0.0):
    """Regularised LSTD fixed point theta = (A_hat + lambda I)^-1 b_hat (eq 2.15; lam = 0: eq 2.13).

    The minimiser of the l2-penalised TD error of eq 2.14 (eq 2.15 as intended; its middle term is
    a misprint)."""
    A = np.asarray(A, dtype=float)
    b = np.asarray(b, dtype=float)
    if A.ndim != 2 or A.shape[0] != A.shape[1]:
        raise ValueError(f"A: expected a square matrix, got shape {A.shape}")
    if b.shape[0] != A.shape[0]:
        raise ValueError(f"b: length {b.shape[0]} does not match A {A.shape}")
    if lam < 0 or not np.isfinite(lam):
        raise ValueError(f"lam: must be finite and >= 0, got {lam!r}")
    M = A + lam * np.eye(A.shape[0])
    try:
        with np.errstate(all="ignore"):
            theta = scipy.linalg.lu_solve(scipy.linalg.lu_factor(M, check_finite=False), b, check_finite=False)
        if np.all(np.isfinite(theta)):
            return theta
    except (np.linalg.LinAlgError, scipy.linalg.LinAlgError, ValueError):
        pass
    return np.linalg.lstsq(M, b, rcond=None)[0]  # exactly singular: minimum-norm solution


def heldout_error(A_test, b_test, theta):
    """Held-out LSTD error ||A_test theta(lambda) - b_test||^2 (eq 2.16)."""
    r = np.asarray(A_test) @ theta - np.asarray(b_test)
    return float(r @ r)


def search_lambda(A_train, b_train, A_test, b_test, log10_bounds=(-8.0, 4.0), n_grid=9, refine=True):
    """Choose lambda minimising eq 2.16 over log10(lambda) in ``log10_bounds``.

    A grid of ``n_grid`` log-spaced values, then (``refine``) one parabolic step on log(error)
    through the best grid point and its neighbours, kept if it is better. One LU solve per
    evaluation, ``n_grid + 1`` in all. Returns (lambda, error at lambda).
    """
    lo, hi = float(log10_bounds[0]), float(log10_bounds[1])
    if not (np.isfinite(lo) and np.isfinite(hi) and lo < hi):
        raise ValueError(f"log10_bounds: need finite lo < hi, got {log10_bounds!r}")
    if int(n_grid) < 2:
        raise ValueError(f"n_grid: need at least 2 grid points, got {n_grid!r}")
    A_train = np.asarray(A_train, dtype=float)
    grid = np.linspace(lo, hi, int(n_grid))

    def err(log_lam):
        theta = lstd_solve(A_train, b_train, 10.0**log_lam)
        e = heldout_error(A_test, b_test, theta)
        return e if np.isfinite(e) else np.inf

    errs = np.array([err(g) for g in grid])
    i = int(np.argmin(errs))
    best_x, best_e = grid[i], errs[i]
    if refine and 0 < i < len(grid) - 1 and np.all(np.isfinite(errs[i - 1:i + 2])) and errs[i] > 0:
        y = np.log(np.maximum(errs[i - 1:i + 2], 1e-300))
        curv = y[0] - 2 * y[1] + y[2]
        if curv > 0:
            h = grid[1] - grid[0]
            x = float(np.clip(grid[i] - 0.5 * h * (y[2] - y[0]) / curv, grid[i - 1], grid[i + 1]))
            e = err(x)
            if e < best_e:
                best_x, best_e = x, e
    return float(10.0**best_x), float(best_e)


def mse(y, y_hat):
    """Mean squared error 1/N ||y - y_hat||^2 (eq 2.3)."""
    d = np.asarray(y, dtype=float) - np.asarray(y_hat, dtype=float)
    return float(np.mean(d * d))


def td_target(q_next, rewards, gamma, terminal=None):
    """y_hat = R + gamma Q(s', a') (the bracket of eq 2.8, y_hat of eq 2.11); Q(s', a') = 0 on
    terminal samples (the right-hand side of the Bellman equation 2.7 on the samples)."""
    q_next = np.asarray(q_next, dtype=float)
    nxt = q_next if terminal is None else np.where(np.asarray(terminal, dtype=bool), 0.0, q_next)
    return np.asarray(rewards, dtype=float) + gamma * nxt


def td_errors(q, q_next, rewards, gamma, terminal=None):
    """TD errors delta_i = Q(s_i, a_i) - [r_i + gamma Q(s'_i, a'_i)] (eq 2.8), from Q values."""
    return np.asarray(q, dtype=float) - td_target(q_next, rewards, gamma, terminal)


def mstde(phi, phi_next, rewards, theta, gamma, terminal=None, u=None):
    """Mean squared TD error (eq 2.11): 1/N ||Phi u - (R + gamma Phi' theta)||^2, u = theta by default.

    The MSE (eq 2.3) of Phi u against the TD target; Q = Phi theta is the linear model of eq 2.9.
    """
    phi, phi_next, rewards, terminal = _check_batch(phi, phi_next, rewards, terminal)
    theta = np.asarray(theta, dtype=float)
    u = theta if u is None else np.asarray(u, dtype=float)
    return mse(phi @ u, td_target(phi_next @ theta, rewards, gamma, terminal))


class LSTDAccumulator:
    """Incremental sums A_hat, b_hat (eq 3.2) with a held-out split for the lambda search.

    Each added sample goes to the training sums with probability 1 - test_fraction, else to the
    test sums (seeded split). Memory is O(D^2) whatever the number of samples; adding a batch costs
    one pass over the new rows only, processed in chunks of ``chunk_size`` rows.
    """

    def __init__(self, n_features, gamma, test_fraction=0.5, chunk_size=4096):
        if not (0.0 <= gamma <= 1.0):
            raise ValueError(f"gamma: must be in [0, 1], got {gamma!r}")
        if not (0.0 <= test_fraction < 1.0):
            raise ValueError(f"test_fraction: must be in [0, 1), got {test_fraction!r}")
        d = int(n_features)
        self.n_features = d
        self.gamma = float(gamma)
        self.test_fraction = float(test_fraction)
        self.chunk_size = int(chunk_size)
        self.A_train = np.zeros((d, d))
        self.b_train = np.zeros(d)
        self.A_test = np.zeros((d, d))
        self.b_test = np.zeros(d)
        self.n_train = 0
        self.n_test = 0

    @property
    def n_samples(self):
        return self.n_train + self.n_test

    @property
    def A(self):
        return self.A_train + self.A_test

    @property
    def b(self):
        return self.b_train + self.b_test

    def add(self, phi, phi_next, rewards, terminal=None, is_test=None, check=True, overwrite=False):
        """Accumulate a batch of feature rows (eq 3.2). ``is_test``: boolean mask of held-out rows.

        ``check=False`` skips the finiteness checks (caller guarantees them); ``overwrite=True``
        lets the accumulator reuse ``phi_next``'s memory for Phi - gamma Phi' (saves one N x D copy).
        """
        if check:
            phi, phi_next, rewards, terminal = _check_batch(phi, phi_next, rewards, terminal)
        elif terminal is None:
            terminal = np.zeros(phi.shape[0], dtype=bool)
        if phi.shape[1] != self.n_features:
            raise ValueError(f"phi: {phi.shape[1]} features, accumulator has {self.n_features}")
        if is_test is None:
            is_test = np.zeros(phi.shape[0], dtype=bool)
        is_test = np.asarray(is_test, dtype=bool).ravel()
        if is_test.shape[0] != phi.shape[0]:
            raise ValueError(f"is_test: {is_test.shape[0]} flags for {phi.shape[0]} samples")
        diff = _phi_minus_gamma_phi_next(phi, phi_next, self.gamma, terminal, overwrite)
        for mask, which in ((~is_test, "train"), (is_test, "test")):
            if not mask.any():
                continue
            if mask.all():
                p, dm, rm = phi, diff, rewards
            else:
                p, dm, rm = phi[mask], diff[mask], rewards[mask]
            A = p.T @ dm
            b = p.T @ rm
            if which == "train":
                self.A_train += A
                self.b_train += b
                self.n_train += int(mask.sum())
            else:
                self.A_test += A
                self.b_test += b
                self.n_test += int(mask.sum())

    def add_transitions(self, q_features, batch, is_test, chunk_size=None):
        """Accumulate checked transitions (eq 3.2): phi = q_features(s, a), phi' = q_features(s', a').

        ``batch``: dict s, a, r, s_next, a_next, terminal (see dexrl_ros.learning.samples);
        ``is_test`` (N,) bool. Features are evaluated ``chunk_size`` rows at a time (default: the
        accumulator's), training rows first, then held-out rows, so that every chunk is all-train
        or all-test and no masked copy is made.
        """
        cs = self.chunk_size if chunk_size is None else int(chunk_size)
        is_test = np.asarray(is_test, dtype=bool).ravel()
        n = is_test.size
        order = np.argsort(is_test, kind="stable")
        n_train = int(n - is_test.sum())
        for lo, hi in ((0, n_train), (n_train, n)):
            for i in range(lo, hi, cs):
                idx = order[i:min(i + cs, hi)]
                phi = q_features(batch["s"][idx], batch["a"][idx])
                phi_next = q_features(batch["s_next"][idx], batch["a_next"][idx])
                self.add(phi, phi_next, batch["r"][idx], batch["terminal"][idx], is_test[idx],
                         check=False, overwrite=True)

    def fold_test_into_train(self):
        """Move the held-out sums into the training sums (A and b are unchanged), so that the next
        lambda search is held out on the samples added after this call only."""
        self.A_train += self.A_test
        self.b_train += self.b_test
        self.n_train += self.n_test
        self.A_test[:] = 0.0
        self.b_test[:] = 0.0
        self.n_test = 0

    def solve(self, regularisation="fixed", lam=1e-6, log10_bounds=(-8.0, 4.0), n_grid=9):
        """theta with either a fixed lambda or the eq 2.16 search. Returns (theta, lambda).

        With the search, lambda is chosen on the train/test split; the returned theta is fitted on
        all data with lambda scaled by n_all / n_train (the sums grow with the data, eq 2.13).
        The reported lambda is the one chosen on the training sums.
        """
        if self.n_samples == 0:
            raise ValueError("data: no samples accumulated")
        if regularisation == "fixed":
            return lstd_solve(self.A, self.b, lam), float(lam)
        if regularisation != "search":
            raise ValueError(f"regularisation: must be 'fixed' or 'search', got {regularisation!r}")
        if self.n_train == 0 or self.n_test == 0:
            raise ValueError("test_fraction: the lambda search needs samples in both train and test split")
        lam_star, _ = search_lambda(self.A_train, self.b_train, self.A_test, self.b_test, log10_bounds, n_grid)
        theta = lstd_solve(self.A, self.b, lam_star * self.n_samples / self.n_train)
        return theta, lam_star

    def state_dict(self):
        return {"A_train": self.A_train.copy(), "b_train": self.b_train.copy(),
                "A_test": self.A_test.copy(), "b_test": self.b_test.copy(),
                "n_train": self.n_train, "n_test": self.n_test, "gamma": self.gamma,
                "test_fraction": self.test_fraction, "n_features": self.n_features, "chunk_size": self.chunk_size}

    @classmethod
    def from_state_dict(cls, d):
        """Rebuild from :meth:`state_dict` (also after ``np.savez``: 0-d arrays are fine). A dict
        without chunk_size (written before it was stored) gets the default 4096. Raises
        ValueError naming a sum of the wrong shape."""
        acc = cls(int(d["n_features"]), float(d["gamma"]), float(d["test_fraction"]), int(d.get("chunk_size", 4096)))
        for key in ("A_train", "b_train", "A_test", "b_test"):
            arr = np.array(d[key], dtype=float)
            if arr.shape != getattr(acc, key).shape:
                raise ValueError(f"{key}: shape {arr.shape} does not match n_features = {acc.n_features}")
            setattr(acc, key, arr)
        acc.n_train = int(d["n_train"])
        acc.n_test = int(d["n_test"])
        return acc
