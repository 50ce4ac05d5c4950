import json

import numpy as np
import pytest

from dexrl_ros.learning.features import (ProductFeatures, RBFFeatures, features_from_dict, gaussian_rbf,
                                         grid_bandwidth, grid_centres, reduce_grid)


def naive_rbf(x, c, var):
    out = np.empty((x.shape[0], c.shape[0]))
    inv = np.diag(1.0 / var)
    for i in range(x.shape[0]):
        for j in range(c.shape[0]):
            d = x[i] - c[j]
            out[i, j] = np.exp(-0.5 * d @ inv @ d)
    return out


def test_gaussian_rbf_matches_eq_2_5():
    rng = np.random.default_rng(0)
    x, c, var = rng.normal(size=(7, 3)), rng.normal(size=(5, 3)), rng.uniform(0.1, 2, 3)
    np.testing.assert_allclose(gaussian_rbf(x, c, var), naive_rbf(x, c, var), rtol=1e-12, atol=1e-14)


def test_grid_bandwidth_readings():
    v = grid_bandwidth([0, -0.2], [1, 0.2], [5, 3], 3.0, "variance")
    np.testing.assert_allclose(v, [0.25 * 3, 0.2 * 3])
    s = grid_bandwidth([0, -0.2], [1, 0.2], [5, 3], 3.0, "std")
    np.testing.assert_allclose(s, [(0.25 * 3) ** 2, (0.2 * 3) ** 2])
    with pytest.raises(ValueError, match="bandwidth_reading"):
        grid_bandwidth([0], [1], [3], 1.0, "sigma")
    with pytest.raises(ValueError, match="bandwidth"):
        grid_bandwidth([0], [1], [3], -1.0)


def test_grid_product_path_equals_generic_path():
    f = RBFFeatures.grid([0, 0, -1], [1, 2, 1], [5, 4, 3], bandwidth=0.7)
    x = np.random.default_rng(1).uniform(-0.5, 2.5, size=(50, 3))
    generic = gaussian_rbf(x, f.centres, f.variances)
    np.testing.assert_allclose(f(x), generic, rtol=1e-10, atol=1e-14)
    assert f.n_features == 60


def test_joint_grid_d675_equals_product_features():
    s_lo, s_hi, a_lo, a_hi = [0, 0, 0], [1, 1, 1], [-0.1, -0.1], [0.1, 0.1]
    sf = RBFFeatures.grid(s_lo, s_hi, [5, 5, 3], bandwidth=3.0)
    af = RBFFeatures.grid(a_lo, a_hi, [3, 3], bandwidth=3.0)
    pf = ProductFeatures(sf, af)
    assert sf.n_features == 75 and af.n_features == 9 and pf.n_features == 675
    joint = RBFFeatures.grid(s_lo + a_lo, s_hi + a_hi, [5, 5, 3, 3, 3], bandwidth=3.0)
    rng = np.random.default_rng(2)
    s, a = rng.uniform(0, 1, (40, 3)), rng.uniform(-0.1, 0.1, (40, 2))
    np.testing.assert_allclose(pf(s, a), joint(np.hstack([s, a])), rtol=1e-10, atol=1e-14)
    theta = rng.normal(size=675)
    np.testing.assert_allclose(pf.q_values(s, a, theta), pf(s, a) @ theta, rtol=1e-10)


@pytest.mark.parametrize("feat", [
    RBFFeatures.grid([0, 0], [1, 2], [3, 4], bandwidth=1.5, reading="std"),
    RBFFeatures.from_centres(np.arange(12.0).reshape(4, 3), [0.5, 1.0, 2.0]),
])
def test_features_dict_round_trip(feat):
    d = json.loads(json.dumps(feat.to_dict()))  # plain JSON types only
    for key in ("kind", "lower", "upper", "counts", "variances", "centres"):
        assert key in d
    assert all(isinstance(v, (int, float)) for v in d["centres"])  # flat list
    g = features_from_dict(d)
    assert g == feat
    x = np.random.default_rng(3).uniform(0, 2, (9, feat.dim))
    np.testing.assert_array_equal(g(x), feat(x))


def test_product_dict_round_trip_and_bad_dict():
    pf = ProductFeatures(RBFFeatures.grid([0], [1], [3], bandwidth=1), RBFFeatures.grid([-1], [1], [2], bandwidth=1))
    assert features_from_dict(json.loads(json.dumps(pf.to_dict()))) == pf
    d = pf.state.to_dict()
    d["centres"] = d["centres"][:-1] + [9.0]
    with pytest.raises(ValueError, match="centres"):
        features_from_dict(d)
    with pytest.raises(ValueError, match="kind"):
        features_from_dict({"kind": "fourier"})


def test_reduced_grid_drops_uncovered_centres():
    f = RBFFeatures.grid([0, 0], [1, 1], [5, 5], bandwidth=3.0)
    rng = np.random.default_rng(4)
    data = rng.uniform([0, 0], [0.5, 1.0], size=(2000, 2))  # left half only
    red, keep = reduce_grid(f, data)
    # centres at x in {0, .25, .5} are covered (cell radius 0.125), x in {.75, 1} are not
    expected = f.centres[:, 0] <= 0.5 + 1e-12
    np.testing.assert_array_equal(keep, expected)
    assert red.n_features == 15 and red.kind == "centres"
    np.testing.assert_allclose(red(data[:5]), f(data[:5])[:, keep], rtol=1e-12)
    with pytest.raises(ValueError, match="data"):
        reduce_grid(f, np.empty((0, 2)))


def test_data_centred_median_bandwidth():
    data = np.array([[0.0, 0.0], [3.0, 0.0], [0.0, 4.0]])  # distances 3, 4, 5 -> median 4
    f = RBFFeatures.data_centred(data)
    np.testing.assert_allclose(f.variances, [16.0, 16.0])
    np.testing.assert_array_equal(f.centres, data)
    np.testing.assert_allclose(np.diag(f(data)), 1.0)


def test_bad_feature_inputs():
    with pytest.raises(ValueError, match="counts"):
        RBFFeatures.grid([0], [1], [0], bandwidth=1)
    with pytest.raises(ValueError, match="variances"):
        RBFFeatures.from_centres([[0.0, 1.0]], [1.0, -1.0])
    f = RBFFeatures.grid([0, 0], [1, 1], [2, 2], bandwidth=1)
    with pytest.raises(ValueError, match="x"):
        f(np.zeros((3, 3)))
    assert grid_centres([0], [1], [3]).ravel().tolist() == [0.0, 0.5, 1.0]


def test_from_dict_accepts_numpy_arrays_as_message_fields():
    f = RBFFeatures.from_centres(np.arange(6.0).reshape(3, 2), [1.0, 2.0])
    d = {k: (np.asarray(v) if isinstance(v, list) else v) for k, v in f.to_dict().items()}
    assert features_from_dict(d) == f
    g = RBFFeatures.grid([0, 0], [1, 1], [2, 3], bandwidth=1.0)
    d = {k: (np.asarray(v, dtype=float) if isinstance(v, list) else v) for k, v in g.to_dict().items()}
    assert features_from_dict(d) == g
