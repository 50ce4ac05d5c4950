"""Transition batches for policy iteration (the data set of eq 2.10): checked arrays, and the
bounded batch the improvement step sees.

A batch is a dict of arrays with the keys :data:`SAMPLE_KEYS`: s, s_next (N, Ds); a, a_next (N, da);
r (N,); terminal (N,) bool (phi' = 0 where True).
"""

from __future__ import annotations

import numpy as np

from .lstd import check_finite

SAMPLE_KEYS = ("s", "a", "r", "s_next", "a_next", "terminal")


def check_transitions(s, a, r, s_next, a_next, terminal, state_dim, action_dim):
    """A batch of the data set D = {(s_i, a_i, R_i, s'_i, a'_i)} of eq 2.10 (plus terminal flags),
    as float arrays of the right shapes (1-D a, s allowed when the dimension is 1).

    Raises ValueError naming the argument: NaN/inf, a wrong shape, an empty batch, a wrong number
    of terminal flags. ``terminal=None`` means no terminal sample.
    """
    r = check_finite("r", r).ravel()
    n = r.size
    if n == 0:
        raise ValueError("r: empty batch (N = 0)")
    out = {"r": r}
    for name, x, dim in (("s", s, state_dim), ("a", a, action_dim), ("s_next", s_next, state_dim),
                         ("a_next", a_next, action_dim)):
        x = check_finite(name, x)
        if x.ndim == 1 and dim == 1:
            x = x[:, None]
        if x.shape != (n, dim):
            raise ValueError(f"{name}: expected shape ({n}, {dim}), got {x.shape}")
        out[name] = x
    if terminal is None:
        terminal = np.zeros(n, dtype=bool)
    terminal = np.asarray(terminal).ravel()
    if terminal.size != n:
        raise ValueError(f"terminal: {terminal.size} flags for {n} samples")
    out["terminal"] = terminal.astype(bool)
    return out


class RecentSamples:
    """The most recent ``capacity`` transitions, in arrival order (the AC-REPS batch, eq 2.19's q).

    ``add(batch)`` appends a checked batch and drops the oldest rows beyond the capacity;
    ``clear()`` empties it; ``batch[key]`` is the array of one key (None while empty).
    """

    def __init__(self, capacity, state_dim, action_dim):
        if int(capacity) < 1:
            raise ValueError(f"reps_max_samples: must be >= 1, got {capacity!r}")
        self.capacity = int(capacity)
        self.state_dim = int(state_dim)
        self.action_dim = int(action_dim)
        self._data = {k: None for k in SAMPLE_KEYS}

    def __len__(self):
        r = self._data["r"]
        return 0 if r is None else int(r.size)

    def __getitem__(self, key):
        return self._data[key]

    def add(self, batch):
        for k in SAMPLE_KEYS:
            x = batch[k] if self._data[k] is None else np.concatenate([self._data[k], batch[k]])
            self._data[k] = x[-self.capacity:]

    def clear(self):
        self._data = {k: None for k in SAMPLE_KEYS}

    def _empty(self, key):
        shape = {"s": (0, self.state_dim), "a": (0, self.action_dim), "r": (0,), "s_next": (0, self.state_dim),
                 "a_next": (0, self.action_dim), "terminal": (0,)}[key]
        return np.zeros(shape, dtype=bool if key == "terminal" else float)

    def state_dict(self, prefix="batch_"):
        """``{prefix + key: array}`` for every key; empty arrays of the right shape when empty."""
        return {prefix + k: self._empty(k) if x is None else x.copy() for k, x in self._data.items()}

    def load_state_dict(self, d, prefix="batch_"):
        """Restore from :meth:`state_dict`. Raises ValueError naming a key of the wrong shape."""
        data = {}
        for k in SAMPLE_KEYS:
            x = np.array(d[prefix + k])
            want = self._empty(k).shape[1:]
            if x.ndim != len(want) + 1 or x.shape[1:] != want:
                raise ValueError(f"{prefix}{k}: shape {x.shape} does not match (N, {', '.join(map(str, want))})"
                                 if want else f"{prefix}{k}: shape {x.shape}, expected (N,)")
            data[k] = x
        sizes = {x.shape[0] for x in data.values()}
        if len(sizes) != 1:
            raise ValueError(f"{prefix}*: the pending batch's arrays have different lengths {sorted(sizes)}")
        n = sizes.pop()
        if n > self.capacity:
            raise ValueError(f"{prefix}r: {n} pending samples, more than reps_max_samples = {self.capacity}")
        self._data = {k: (x if n else None) for k, x in data.items()}
