import json

import numpy as np
import pytest

from dexrl_ros.learning.features import ProductFeatures, RBFFeatures
from dexrl_ros.learning.policy import GaussianPolicy, GreedyPolicy, policy_from_dict


def make_policy(seed=0):
    rng = np.random.default_rng(seed)
    f = RBFFeatures.grid([0, 0, 0], [1, 1, 1], [5, 5, 3], bandwidth=3.0)
    theta = rng.normal(scale=1e-3, size=(75, 2))
    sigma = np.array([[1e-3, 2e-4], [2e-4, 5e-4]])
    return GaussianPolicy(f, theta, sigma, [-0.1, -0.1], [0.1, 0.1], iteration=4, policy_id="abc")


def test_sample_is_seeded_clipped_and_gaussian():
    p = make_policy()
    s = np.full((20000, 3), 0.5)
    a1 = p.sample(s, np.random.default_rng(1))
    a2 = p.sample(s, np.random.default_rng(1))
    np.testing.assert_array_equal(a1, a2)
    assert a1.min() >= -0.1 and a1.max() <= 0.1
    wide = GaussianPolicy(p.features, p.theta_mu, np.eye(2), [-0.1, -0.1], [0.1, 0.1])
    a = wide.sample(s[:1000], np.random.default_rng(2))
    assert np.isclose(np.abs(a), 0.1).mean() > 0.5  # heavily clipped
    tight = GaussianPolicy(p.features, p.theta_mu, p.sigma * 1e-2, p.action_low, p.action_high)
    a = tight.sample(s, np.random.default_rng(3))
    np.testing.assert_allclose(a.mean(0), tight.mean(s[:1])[0], atol=6e-5)
    np.testing.assert_allclose(np.cov(a.T), tight.sigma, rtol=0.05)


def test_initial_policy_covers_action_range():
    f = RBFFeatures.grid([0, 0], [1, 1], [3, 3], bandwidth=3.0)
    p = GaussianPolicy.initial(f, [-0.2], [0.2])
    np.testing.assert_allclose(p.sigma, [[0.04]])
    np.testing.assert_array_equal(p.mean(np.random.rand(5, 2)), 0.0)


def test_dict_round_trip():
    p = make_policy()
    d = json.loads(json.dumps(p.to_dict()))
    for key in ("kind", "features", "theta_mu", "sigma", "action_low", "action_high", "iteration", "policy_id",
                "n_features", "action_dim"):
        assert key in d
    q = GaussianPolicy.from_dict(d)
    s = np.random.default_rng(4).uniform(0, 1, (30, 3))
    np.testing.assert_array_equal(q.mean(s), p.mean(s))
    np.testing.assert_array_equal(q.sample(s, np.random.default_rng(5)), p.sample(s, np.random.default_rng(5)))
    assert q.iteration == 4 and q.policy_id == "abc"
    assert isinstance(policy_from_dict(d), GaussianPolicy)


@pytest.mark.parametrize("field,value,match", [
    ("theta_mu", [0.0] * 10, "theta_mu"),
    ("sigma", [1.0, 0.0, 0.0], "sigma"),
    ("sigma", [1.0, 2.0, 2.0, 1.0], "positive definite"),
    ("sigma", [1.0, 0.5, 0.0, 1.0], "symmetric"),
    ("sigma", [np.nan, 0.0, 0.0, 1.0], "sigma"),
    ("action_high", [0.1], "action_high"),
    ("action_high", [-0.2, 0.1], "action_high"),
    ("action_dim", 3, "action_dim"),
])
def test_validate_rejects_bad_policies(field, value, match):
    d = make_policy().to_dict()
    d[field] = value
    with pytest.raises(ValueError, match=match):
        GaussianPolicy.from_dict(d)


def test_validate_rejects_nonfinite_theta_and_missing_field():
    p = make_policy()
    p.theta_mu[3, 1] = np.inf
    with pytest.raises(ValueError, match="theta_mu"):
        p.validate()
    d = make_policy().to_dict()
    del d["sigma"]
    with pytest.raises(ValueError, match="sigma"):
        GaussianPolicy.from_dict(d)


def test_greedy_matches_brute_force_and_epsilon_greedy_explores():
    rng = np.random.default_rng(6)
    qf = ProductFeatures(RBFFeatures.grid([0, 0], [1, 1], [3, 3], bandwidth=1.0),
                         RBFFeatures.grid([-0.2], [0.2], [5], bandwidth=0.5))
    theta = rng.normal(size=qf.n_features)
    g = GreedyPolicy(qf, theta, [-0.2], [0.2])
    s = rng.uniform(0, 1, (50, 2))
    a = g.greedy_action(s)
    dense = np.linspace(-0.2, 0.2, 40001)[:, None]
    q_dense = np.stack([qf.q_values(np.repeat(si[None], dense.shape[0], 0), dense, theta) for si in s])
    best = q_dense.max(1)
    np.testing.assert_allclose(g.q(s, a), best, atol=1e-7 * (1 + np.abs(best).max()))
    e = GreedyPolicy(qf, theta, [-0.2], [0.2], epsilon=0.3)
    s_rep = np.repeat(s[:1], 4000, 0)
    ae = e.sample(s_rep, np.random.default_rng(7))
    frac = np.mean(~np.isclose(ae[:, 0], a[0, 0]))
    assert 0.25 < frac < 0.35
    d = json.loads(json.dumps(e.to_dict()))
    np.testing.assert_array_equal(policy_from_dict(d).greedy_action(s), e.greedy_action(s))
    with pytest.raises(ValueError, match="epsilon"):
        GreedyPolicy(qf, theta, [-0.2], [0.2], epsilon=1.5)


def test_from_dict_accepts_numpy_fields():
    p = make_policy()
    d = p.to_dict()
    d = {k: (np.asarray(v) if isinstance(v, list) else v) for k, v in d.items()}
    d["features"] = {k: (np.asarray(v) if isinstance(v, list) else v) for k, v in d["features"].items()}
    q = GaussianPolicy.from_dict(d)
    s = np.full((3, 3), 0.3)
    np.testing.assert_array_equal(q.mean(s), p.mean(s))
