import numpy as np
import pytest

from dexrl_ros.learning.acreps import (acreps_weights, kl_to_sampling, reps_dual, reps_weights,
                                       weighted_covariance, weighted_mean_fit)
from dexrl_ros.learning.features import RBFFeatures


def problem(seed=0, n=300):
    rng = np.random.default_rng(seed)
    s = rng.uniform(0, 1, (n, 2))
    phi = RBFFeatures.grid([0, 0], [1, 1], [3, 3], bandwidth=1.0)(s)
    a = rng.uniform(-0.2, 0.2, n)
    q = -(s[:, 0] - s[:, 1]) ** 2 - 5 * (a - 0.1 * (s[:, 1] - s[:, 0])) ** 2 + 0.1 * rng.normal(size=n)
    return q, phi, a, rng


@pytest.mark.parametrize("seed", [0, 1, 2])
def test_dual_gradient_matches_finite_differences(seed):
    q, phi, _, rng = problem(seed)
    eps = 0.3
    for _ in range(5):
        eta = rng.uniform(0.01, 1.0)
        v = rng.normal(scale=0.3, size=phi.shape[1])
        g, d_eta, d_v = reps_dual(eta, v, q, phi, eps)
        h = 1e-6
        fd_eta = (reps_dual(eta + h, v, q, phi, eps)[0] - reps_dual(eta - h, v, q, phi, eps)[0]) / (2 * h)
        fd_v = np.array([(reps_dual(eta, v + h * e, q, phi, eps)[0] - reps_dual(eta, v - h * e, q, phi, eps)[0])
                         / (2 * h) for e in np.eye(v.size)])
        assert d_eta == pytest.approx(fd_eta, rel=1e-5, abs=1e-8)
        np.testing.assert_allclose(d_v, fd_v, rtol=1e-5, atol=1e-8)


def test_dual_is_stable_for_tiny_eta():
    q, phi, _, _ = problem()
    g, d_eta, d_v = reps_dual(1e-6, np.zeros(phi.shape[1]), q * 1e3, phi, 0.1)
    assert np.isfinite(g) and np.isfinite(d_eta) and np.all(np.isfinite(d_v))


@pytest.mark.parametrize("eps", [0.01, 0.1, 0.5, 1.0])
def test_kl_bound_is_met_at_the_optimum(eps):
    q, phi, _, _ = problem(3, 500)
    res = acreps_weights(q, phi, eps)
    assert res.success
    assert res.eta > 0
    assert res.kl == pytest.approx(eps, rel=1e-3)
    assert kl_to_sampling(res.weights) == pytest.approx(res.kl)
    np.testing.assert_allclose(res.weights, reps_weights(res.eta, res.v, q, phi), rtol=1e-6)
    assert res.weights.sum() == pytest.approx(1.0)


def test_weights_are_scale_invariant_in_q():
    q, phi, _, _ = problem(4)
    r1 = acreps_weights(q, phi, 0.1)
    r2 = acreps_weights(1000.0 * q + 7.0, phi, 0.1)
    np.testing.assert_allclose(r2.weights, r1.weights, rtol=1e-4, atol=1e-9)
    assert r2.eta == pytest.approx(1000 * r1.eta, rel=1e-3)


def test_constant_q_gives_uniform_weights():
    q, phi, _, rng = problem(5)
    res = acreps_weights(np.full(q.size, -3.2), phi, 0.1)
    np.testing.assert_allclose(res.weights, 1.0 / q.size)
    assert res.kl == 0.0


def test_weighted_regression_recovers_linear_mean_and_covariance():
    rng = np.random.default_rng(6)
    n = 40000
    s = rng.uniform(0, 1, (n, 2))
    phi = RBFFeatures.grid([0, 0], [1, 1], [3, 3], bandwidth=1.0)(s)
    theta = rng.normal(scale=0.1, size=(9, 2))
    L = np.array([[0.05, 0.0], [0.02, 0.03]])
    cov = L @ L.T
    a = phi @ theta + rng.standard_normal((n, 2)) @ L.T
    w = rng.uniform(0.5, 1.5, n)  # weights independent of the noise: still unbiased
    th = weighted_mean_fit(phi, a, w, ridge=1e-10)
    sig = weighted_covariance(phi, a, w, th)
    assert np.sqrt(np.mean((phi @ th - phi @ theta) ** 2)) < 1e-3
    np.testing.assert_allclose(sig, cov, rtol=0.05, atol=1e-5)
    # exact: noise-free targets are reproduced and the covariance vanishes
    th0 = weighted_mean_fit(phi, phi @ theta, w, ridge=0.0)
    np.testing.assert_allclose(th0, theta, rtol=1e-6, atol=1e-8)
    np.testing.assert_allclose(weighted_covariance(phi, phi @ theta, w, th0), 0.0, atol=1e-12)
    # eq 2.20 equals the sqrt(W)-scaled least-squares problem
    sw = np.sqrt(w / w.sum())[:, None]
    ls = np.linalg.lstsq(phi * sw, a * sw, rcond=None)[0]
    np.testing.assert_allclose(weighted_mean_fit(phi, a, w, ridge=0.0), ls, rtol=1e-6, atol=1e-9)


def test_bad_inputs_name_the_argument():
    q, phi, a, _ = problem()
    with pytest.raises(ValueError, match="epsilon"):
        acreps_weights(q, phi, 0.0)
    with pytest.raises(ValueError, match="epsilon"):
        acreps_weights(q, phi, -0.1)
    with pytest.raises(ValueError, match="q_values"):
        acreps_weights(np.where(np.arange(q.size) == 3, np.nan, q), phi, 0.1)
    with pytest.raises(ValueError, match="phi_s"):
        acreps_weights(q, phi[:-1], 0.1)
    with pytest.raises(ValueError, match="q_values"):
        acreps_weights(np.zeros(0), np.zeros((0, 9)), 0.1)
    with pytest.raises(ValueError, match="eta"):
        reps_dual(0.0, np.zeros(9), q, phi, 0.1)
    with pytest.raises(ValueError, match="weights"):
        weighted_mean_fit(phi, a, -np.ones(q.size), 1e-6)
    with pytest.raises(ValueError, match="actions"):
        weighted_mean_fit(phi, a[:-2], np.ones(q.size), 1e-6)
    with pytest.raises(ValueError, match="ridge"):
        weighted_mean_fit(phi, a, np.ones(q.size), -1e-6)


def test_dual_hessian_matches_finite_differences_of_the_gradient():
    from dexrl_ros.learning.acreps import reps_dual_hessian

    q, phi, _, rng = problem(7, 200)
    eta, v = 0.3, rng.normal(scale=0.2, size=phi.shape[1])
    h = reps_dual_hessian(eta, v, q, phi)

    def grad(x):
        _, de, dv = reps_dual(x[0], x[1:], q, phi, 0.2)
        return np.concatenate(([de], dv))

    x = np.concatenate(([eta], v))
    step = 1e-6
    fd = np.array([(grad(x + step * e) - grad(x - step * e)) / (2 * step) for e in np.eye(x.size)])
    np.testing.assert_allclose(h, fd, rtol=1e-5, atol=1e-7)


def test_optimiser_is_robust_on_ill_conditioned_features():
    # wide RBFs (b = 3 std reading: covariance of the features has condition ~1e18), tiny batches
    feats = RBFFeatures.grid([0, 0], [1, 1], [3, 3], bandwidth=3.0, reading="std")
    for seed in range(40):
        rng = np.random.default_rng(seed)
        n = int(rng.choice([10, 30, 300]))
        s = rng.uniform(0, 1, (n, 2))
        a = rng.uniform(-0.2, 0.2, n)
        q = -((s[:, 0] - s[:, 1]) ** 2) * rng.uniform(1, 50) - rng.uniform(0, 100) * (a - 0.05) ** 2
        q += rng.normal(scale=10 ** rng.uniform(-6, 0), size=n)
        res = acreps_weights(q, feats(s), 0.1)
        assert np.all(np.isfinite(res.weights)) and res.eta > 0
        assert res.weights.sum() == pytest.approx(1.0)
        assert res.kl == pytest.approx(0.1, rel=1e-3)
