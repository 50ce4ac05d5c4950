"""Gaussian radial-basis-function features (thesis §2.3, eq 2.5 and 2.6).

Two feature families:

* :class:`RBFFeatures` -- Gaussian RBFs with one diagonal covariance shared by all features.
  ``kind="grid"``: centres on an equally spaced grid over ``[lower, upper]`` with ``counts`` nodes per
  dimension (evaluated through its product structure, very fast).  ``kind="centres"``: explicit
  centres (reduced grids, data-centred features).
* :class:`ProductFeatures` -- state-action features phi(s, a) = phi_S(s) (x) phi_A(a).  A diagonal
  Gaussian on the joint (s, a) grid factorises exactly into the product of a state RBF and an
  action RBF, so the thesis's 5x5x3 state x 3x3 action joint grid (D = 675) is the row-wise
  Kronecker product of 75 state and 9 action features (state index major, action index minor).

Both serialise to plain dicts of flat lists (:meth:`to_dict` / :func:`features_from_dict`) so a ROS
message with the fields ``kind, lower, upper, counts, variances, centres`` can rebuild them.
No ROS import here.
"""

from __future__ import annotations

import math

import numpy as np

BANDWIDTH_READINGS = ("variance", "std")
#: the most features a feature map may have when rebuilt from a dict (a message): checked before
#: any array of that size is allocated (the thesis's largest map has 675)
MAX_FEATURES = 1_000_000


def _as_2d(x, dim, name="x"):
    x = np.asarray(x, dtype=float)
    if x.ndim == 1:
        x = x[None, :] if dim > 1 or x.size == 1 else x[:, None]
    if x.ndim != 2 or x.shape[1] != dim:
        raise ValueError(f"{name}: expected shape (N, {dim}), got {np.shape(x)}")
    return x


def gaussian_rbf(x, centres, variances):
    """Gaussian RBF activations, eq 2.5, for a diagonal covariance shared by all features.

    phi_j(x) = exp(-1/2 (x - c_j)^T Sigma^-1 (x - c_j)), Sigma = diag(variances).

    x: (N, K) inputs; centres: (D, K); variances: (K,). Returns (N, D). Vectorised through
    ||x||^2 + ||c||^2 - 2 x.c on inputs scaled by 1/sqrt(variance).
    """
    x = np.asarray(x, dtype=float)
    centres = np.asarray(centres, dtype=float)
    inv_std = 1.0 / np.sqrt(np.asarray(variances, dtype=float))
    xs = x * inv_std
    cs = centres * inv_std
    sq = (xs * xs).sum(1)[:, None] + (cs * cs).sum(1)[None, :] - 2.0 * (xs @ cs.T)
    np.maximum(sq, 0.0, out=sq)
    sq *= -0.5
    return np.exp(sq, out=sq)


def grid_bandwidth(lower, upper, counts, b, reading="variance"):
    """Per-dimension variances of a grid with relative bandwidth b, eq 2.6.

    Eq 2.6 as written: sigma_k^2 = (x_k^max - x_k^min) / (d_k - 1) * b  (``reading="variance"``).
    The alternative reading takes the same expression as the standard deviation sigma_k, i.e. the
    bandwidth is b grid spacings (``reading="std"``, returns its square). A dimension with a single
    node uses its full range (or 1 if the range is zero) as the spacing.
    Returns the variances sigma_k^2, shape (K,).
    """
    if reading not in BANDWIDTH_READINGS:
        raise ValueError(f"bandwidth_reading: must be one of {BANDWIDTH_READINGS}, got {reading!r}")
    if not np.isfinite(b) or b <= 0:
        raise ValueError(f"bandwidth: must be a positive number, got {b!r}")
    lower = np.asarray(lower, dtype=float)
    upper = np.asarray(upper, dtype=float)
    counts = np.asarray(counts, dtype=int)
    rng = upper - lower
    spacing = np.where(counts > 1, rng / np.maximum(counts - 1, 1), np.where(rng > 0, rng, 1.0))
    value = spacing * b
    return value if reading == "variance" else value**2


def grid_centres(lower, upper, counts):
    """Centres of an equally spaced grid, (prod(counts), K), last dimension varying fastest."""
    axes = [np.linspace(lo, hi, int(n)) if n > 1 else np.array([(lo + hi) / 2.0])
            for lo, hi, n in zip(lower, upper, counts)]
    mesh = np.meshgrid(*axes, indexing="ij")
    return np.stack([m.ravel() for m in mesh], axis=1)


def khatri_rao_rows(a, b):
    """Row-wise Kronecker product: out[n, i*Db + j] = a[n, i] * b[n, j]."""
    return (a[:, :, None] * b[:, None, :]).reshape(a.shape[0], a.shape[1] * b.shape[1])


class RBFFeatures:
    """Gaussian RBF features with a shared diagonal covariance (eq 2.5).

    Construct with :meth:`grid`, :meth:`from_centres`, :meth:`data_centred` or
    :func:`features_from_dict`. Attributes: ``kind`` ("grid" or "centres"), ``lower``, ``upper``,
    ``counts`` (grid only, else empty), ``variances`` (K,), ``centres`` (D, K).
    """

    def __init__(self, kind, centres, variances, lower=None, upper=None, counts=None):
        centres = np.atleast_2d(np.asarray(centres, dtype=float))
        variances = np.asarray(variances, dtype=float).ravel()
        if centres.size == 0:
            raise ValueError("centres: need at least one feature centre")
        if variances.shape != (centres.shape[1],):
            raise ValueError(f"variances: need one per dimension ({centres.shape[1]}), got {variances.shape}")
        if not (np.all(np.isfinite(variances)) and np.all(variances > 0)):
            raise ValueError("variances: must be finite and positive")
        if not np.all(np.isfinite(centres)):
            raise ValueError("centres: must be finite")
        self.kind = kind
        self.centres = centres
        self.variances = variances
        k = centres.shape[1]
        self.lower = np.asarray(lower if lower is not None else centres.min(0), dtype=float).ravel()
        self.upper = np.asarray(upper if upper is not None else centres.max(0), dtype=float).ravel()
        self.counts = np.asarray(counts if counts is not None else [], dtype=int).ravel()
        if self.lower.shape != (k,) or self.upper.shape != (k,):
            raise ValueError("lower/upper: need one bound per dimension")
        if kind == "grid":
            if self.counts.shape != (k,) or np.prod(self.counts) != centres.shape[0]:
                raise ValueError("counts: grid counts do not match the number of centres")
            self._axes = [np.linspace(lo, hi, int(n)) if n > 1 else np.array([(lo + hi) / 2.0])
                          for lo, hi, n in zip(self.lower, self.upper, self.counts)]

    # -- constructors -------------------------------------------------------------------------
    @classmethod
    def grid(cls, lower, upper, counts, bandwidth=None, reading="variance", variances=None):
        """Equally spaced grid with relative bandwidth ``bandwidth`` (eq 2.6) or explicit variances."""
        lower = np.asarray(lower, dtype=float).ravel()
        upper = np.asarray(upper, dtype=float).ravel()
        counts = np.asarray(counts, dtype=int).ravel()
        if not (lower.shape == upper.shape == counts.shape):
            raise ValueError("lower/upper/counts: must have the same length")
        if np.any(counts < 1):
            raise ValueError("counts: every grid dimension needs at least one node")
        if np.any(upper < lower):
            raise ValueError("upper: must be >= lower in every dimension")
        if variances is None:
            if bandwidth is None:
                raise ValueError("bandwidth: give a relative bandwidth or explicit variances")
            variances = grid_bandwidth(lower, upper, counts, bandwidth, reading)
        return cls("grid", grid_centres(lower, upper, counts), variances, lower, upper, counts)

    @classmethod
    def from_centres(cls, centres, variances, lower=None, upper=None):
        return cls("centres", centres, variances, lower, upper)

    @classmethod
    def data_centred(cls, data, max_features=None, rng=None):
        """Features centred on the data points, bandwidth = median pairwise distance (§2.3).

        sigma = median Euclidean distance between all pairs of (the used) data points, applied to
        every dimension (variances = sigma^2). ``max_features`` subsamples the data (seeded ``rng``).
        """
        data = np.atleast_2d(np.asarray(data, dtype=float))
        if data.shape[0] < 2:
            raise ValueError("data: need at least two points for the median-distance bandwidth")
        if not np.all(np.isfinite(data)):
            raise ValueError("data: must be finite")
        if max_features is not None and data.shape[0] > max_features:
            rng = np.random.default_rng(rng)
            data = data[rng.choice(data.shape[0], size=max_features, replace=False)]
        sq = (data * data).sum(1)
        d2 = np.maximum(sq[:, None] + sq[None, :] - 2 * data @ data.T, 0.0)
        iu = np.triu_indices(data.shape[0], 1)
        med = float(np.median(np.sqrt(d2[iu])))
        if med <= 0:
            raise ValueError("data: all points coincide, the median distance is zero")
        return cls("centres", data.copy(), np.full(data.shape[1], med**2))

    # -- properties ---------------------------------------------------------------------------
    @property
    def dim(self):
        """Input dimension K."""
        return self.centres.shape[1]

    @property
    def n_features(self):
        """Number of features D."""
        return self.centres.shape[0]

    def spacing(self):
        """Grid spacing per dimension (grids), else the per-dimension std of the bandwidth."""
        if self.kind == "grid":
            rng = self.upper - self.lower
            return np.where(self.counts > 1, rng / np.maximum(self.counts - 1, 1), np.where(rng > 0, rng, 1.0))
        return np.sqrt(self.variances)

    # -- evaluation ---------------------------------------------------------------------------
    def __call__(self, x):
        """phi(x) for a batch, (N, K) -> (N, D). A single point (K,) gives (1, D)."""
        x = _as_2d(x, self.dim)
        if self.kind == "grid":
            out = None
            for k, axis in enumerate(self._axes):
                d = x[:, k:k + 1] - axis[None, :]
                f = np.exp(-0.5 * d * d / self.variances[k])
                out = f if out is None else khatri_rao_rows(out, f)
            return out
        return gaussian_rbf(x, self.centres, self.variances)

    # -- serialisation ------------------------------------------------------------------------
    def to_dict(self):
        """Plain dict of flat lists: kind, lower, upper, counts, variances, centres (row-major D*K)."""
        return {
            "kind": self.kind,
            "lower": self.lower.tolist(),
            "upper": self.upper.tolist(),
            "counts": self.counts.tolist(),
            "variances": self.variances.tolist(),
            "centres": self.centres.ravel().tolist(),
        }

    def __eq__(self, other):
        return (isinstance(other, RBFFeatures) and self.kind == other.kind
                and np.array_equal(self.centres, other.centres)
                and np.array_equal(self.variances, other.variances))

    def __repr__(self):
        return f"RBFFeatures(kind={self.kind!r}, D={self.n_features}, K={self.dim})"


class ProductFeatures:
    """State-action features phi(s, a) = phi_S(s) (x) phi_A(a) (joint grid of §2.3 / ch. 4)."""

    kind = "product"

    def __init__(self, state, action):
        self.state = state
        self.action = action

    @property
    def n_features(self):
        return self.state.n_features * self.action.n_features

    def __call__(self, s, a):
        s = _as_2d(s, self.state.dim, "states")
        a = _as_2d(a, self.action.dim, "actions")
        if s.shape[0] != a.shape[0]:
            raise ValueError(f"actions: {a.shape[0]} rows but states has {s.shape[0]}")
        return khatri_rao_rows(self.state(s), self.action(a))

    def q_values(self, s, a, theta):
        """Q(s, a) = phi(s, a) theta without forming phi(s, a): rowsum((phi_S Theta) * phi_A)."""
        s = _as_2d(s, self.state.dim, "states")
        a = _as_2d(a, self.action.dim, "actions")
        theta_m = np.asarray(theta, dtype=float).reshape(self.state.n_features, self.action.n_features)
        return np.einsum("nj,nj->n", self.state(s) @ theta_m, self.action(a))

    def to_dict(self):
        return {"kind": "product", "state": self.state.to_dict(), "action": self.action.to_dict()}

    def __eq__(self, other):
        return isinstance(other, ProductFeatures) and self.state == other.state and self.action == other.action


def feature_count(d, max_features=MAX_FEATURES):
    """The number of features ``features_from_dict(d)`` would build, computed from the sizes in
    ``d`` alone (exact integers, no allocation); ValueError when it exceeds ``max_features`` or
    the sizes disagree. Validation allocates after it checks (issue 11: counts [3000, 3000, 1]
    used to build a 9-million-row grid before being rejected)."""
    if not isinstance(d, dict) or "kind" not in d:
        raise ValueError("features: expected a dict with a 'kind' field")
    kind = d["kind"]
    if kind == "product":
        n = feature_count(d["state"], max_features) * feature_count(d["action"], max_features)
    elif kind == "grid":
        counts = [int(c) for c in np.asarray(d.get("counts", []), dtype=object).ravel()]
        if not counts or any(c < 1 for c in counts):
            raise ValueError(f"features.counts: {counts[:8]}: need at least one node per dimension")
        n = math.prod(counts)
    elif kind == "centres":
        k = np.size(d.get("variances", []))
        if k == 0:
            raise ValueError("features.variances: empty")
        n = np.size(d.get("centres", [])) // k
    else:
        raise ValueError(f"features.kind: unknown kind {kind!r}")
    if n > max_features:
        raise ValueError(f"features: {n} features, more than the {max_features} allowed")
    return int(n)


def features_from_dict(d, max_features=MAX_FEATURES):
    """Rebuild :class:`RBFFeatures` or :class:`ProductFeatures` from :meth:`to_dict` output.

    ``centres`` may be flat (row-major, K = len(variances)) or nested. The feature count is
    checked (:func:`feature_count`) before the map is built.
    """
    feature_count(d, max_features)
    kind = d["kind"]
    if kind == "product":
        return ProductFeatures(features_from_dict(d["state"], max_features),
                               features_from_dict(d["action"], max_features))
    if kind not in ("grid", "centres"):
        raise ValueError(f"features.kind: unknown kind {kind!r}")
    variances = np.asarray(d["variances"], dtype=float).ravel()
    k = variances.size
    if k == 0:
        raise ValueError("features.variances: empty")
    centres = np.asarray(d["centres"], dtype=float)
    if centres.size % k:
        raise ValueError(f"features.centres: {centres.size} values is not a multiple of K={k}")
    centres = centres.reshape(-1, k)
    if kind == "grid":
        feats = RBFFeatures.grid(d["lower"], d["upper"], d["counts"], variances=variances)
        if not np.allclose(feats.centres, centres):
            raise ValueError("features.centres: do not match the grid given by lower/upper/counts")
        return feats
    def bound(key):
        v = d.get(key)
        return None if v is None or np.size(v) == 0 else v

    return RBFFeatures.from_centres(centres, variances, bound("lower"), bound("upper"))


def reduce_grid(features, data, radius=0.5, min_count=1):
    """Reduced grid (§4.4, Fig 4.5): keep only features whose centres are covered by data.

    Criterion: centre c_j is *covered* when at least ``min_count`` data points x satisfy
    max_k |x_k - c_jk| / spacing_k <= radius, i.e. (radius = 0.5) the point lies in the grid cell
    of c_j. This is independent of the bandwidth b, unlike an activation threshold.
    Returns (new RBFFeatures of kind "centres" with the same variances, boolean keep mask).
    """
    data = _as_2d(data, features.dim, "data")
    if data.shape[0] == 0:
        raise ValueError("data: empty")
    spacing = features.spacing()
    counts = np.zeros(features.n_features, dtype=int)
    for start in range(0, data.shape[0], 4096):
        chunk = data[start:start + 4096]
        dist = np.abs(chunk[:, None, :] - features.centres[None, :, :]) / spacing
        counts += (dist.max(axis=2) <= radius).sum(0)
    keep = counts >= min_count
    if not keep.any():
        raise ValueError("data: covers none of the feature centres")
    reduced = RBFFeatures.from_centres(features.centres[keep], features.variances, features.lower, features.upper)
    return reduced, keep
