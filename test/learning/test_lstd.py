import numpy as np
import pytest

from dexrl_ros.learning.lstd import (LSTDAccumulator, heldout_error, lstd_solve, lstd_statistics, mse, mstde,
                                     search_lambda, td_errors, td_target)


def random_mdp(rng, n_s=4, n_a=2, p_den=4, pi_den=2):
    """Rational transition/policy probabilities so an enumerated sample set is exact."""
    P = np.stack([[rng.multinomial(p_den, np.ones(n_s) / n_s) for _ in range(n_a)] for _ in range(n_s)])
    pi = np.stack([rng.multinomial(pi_den, np.ones(n_a) / n_a) for _ in range(n_s)])
    R = rng.normal(size=(n_s, n_a))
    return P, pi, R


def test_tabular_lstd_equals_exact_q():
    rng = np.random.default_rng(0)
    n_s, n_a, gamma = 4, 2, 0.9
    P, pi, R = random_mdp(rng, n_s, n_a)
    # exact Q^pi: Q = R + gamma sum_s' P(s'|s,a) sum_a' pi(a'|s') Q(s',a')
    T = np.einsum("saz,zb->sazb", P / 4.0, pi / 2.0).reshape(n_s * n_a, n_s * n_a)
    q_exact = np.linalg.solve(np.eye(n_s * n_a) - gamma * T, R.ravel())
    # enumerate samples with multiplicities P*pi (integers): the empirical MDP is the true one
    eye = np.eye(n_s * n_a)
    phi, phi_next, r = [], [], []
    for s in range(n_s):
        for a in range(n_a):
            for z in range(n_s):
                for b in range(n_a):
                    for _ in range(P[s, a, z] * pi[z, b]):
                        phi.append(eye[s * n_a + a])
                        phi_next.append(eye[z * n_a + b])
                        r.append(R[s, a])
    A, b = lstd_statistics(np.array(phi), np.array(phi_next), np.array(r), gamma)
    theta = lstd_solve(A, b, 0.0)
    np.testing.assert_allclose(theta, q_exact, rtol=1e-10, atol=1e-12)
    # and the fixed point has zero TD error in expectation, so MSTDE on the data equals the
    # variance of the bootstrap targets only; with lambda > 0 the solution moves away
    assert not np.allclose(lstd_solve(A, b, 10.0), q_exact)


def test_terminal_samples_do_not_bootstrap():
    rng = np.random.default_rng(1)
    phi, phi_next, r = rng.random((30, 5)), rng.random((30, 5)), rng.normal(size=30)
    term = rng.random(30) < 0.3
    A, b = lstd_statistics(phi, phi_next, r, 0.7, term)
    zeroed = np.where(term[:, None], 0.0, phi_next)
    A0, b0 = lstd_statistics(phi, zeroed, r, 0.7)
    np.testing.assert_allclose(A, A0)
    np.testing.assert_allclose(b, b0)
    assert not np.allclose(A, lstd_statistics(phi, phi_next, r, 0.7)[0])
    # one-hot: a state-action that always terminates has Q = r
    eye = np.eye(2)
    A, b = lstd_statistics(eye[[0, 1]], eye[[1, 0]], np.array([2.0, -1.0]), 0.9, np.array([True, False]))
    theta = lstd_solve(A, b)
    assert theta[0] == pytest.approx(2.0)
    assert theta[1] == pytest.approx(-1.0 + 0.9 * 2.0)


def test_incremental_batches_equal_one_batch():
    rng = np.random.default_rng(2)
    n, d = 600, 12
    phi, phi_next, r = rng.random((n, d)), rng.random((n, d)), rng.normal(size=n)
    term = rng.random(n) < 0.1
    test = rng.random(n) < 0.5
    one = LSTDAccumulator(d, 0.7, 0.5)
    one.add(phi, phi_next, r, term, test)
    many = LSTDAccumulator(d, 0.7, 0.5)
    for idx in np.array_split(np.arange(n), 7):
        many.add(phi[idx], phi_next[idx], r[idx], term[idx], test[idx])
    for reg in ("fixed", "search"):
        t1, l1 = one.solve(reg, 1e-3)
        t2, l2 = many.solve(reg, 1e-3)
        np.testing.assert_allclose(t2, t1, rtol=1e-9, atol=1e-11)
        assert l1 == pytest.approx(l2, rel=1e-6)
    assert many.n_samples == n and many.n_test == int(test.sum())
    # memory O(D^2): nothing of size N is kept
    assert all(np.size(v) <= d * d for v in many.state_dict().values())


def test_lambda_search_minimises_eq_2_16():
    rng = np.random.default_rng(3)
    d = 20
    w = rng.normal(size=d)

    def data(n):
        phi, phi_next = rng.random((n, d)), rng.random((n, d))
        r = phi @ w - 0.7 * phi_next @ w + rng.normal(scale=2.0, size=n)
        return lstd_statistics(phi, phi_next, r, 0.7)

    (At, bt), (Av, bv) = data(25), data(25)
    lam, err = search_lambda(At, bt, Av, bv, (-6, 3), n_grid=10)
    assert 1e-6 <= lam <= 1e3
    grid_errs = [heldout_error(Av, bv, lstd_solve(At, bt, 10.0**g)) for g in np.linspace(-6, 3, 10)]
    assert err <= min(grid_errs) + 1e-12
    assert err == pytest.approx(heldout_error(Av, bv, lstd_solve(At, bt, lam)))
    with pytest.raises(ValueError, match="log10_bounds"):
        search_lambda(At, bt, Av, bv, (3, -6))


def test_mstde_formula():
    rng = np.random.default_rng(4)
    phi, phi_next, r, th = rng.random((10, 3)), rng.random((10, 3)), rng.normal(size=10), rng.normal(size=3)
    expected = np.mean((phi @ th - (r + 0.7 * phi_next @ th)) ** 2)
    assert mstde(phi, phi_next, r, th, 0.7) == pytest.approx(expected, rel=1e-12)
    term = np.zeros(10, bool)
    term[0] = True
    d = phi @ th - (r + 0.7 * phi_next @ th)
    d[0] = phi[0] @ th - r[0]
    assert mstde(phi, phi_next, r, th, 0.7, term) == pytest.approx(np.mean(d**2), rel=1e-12)


def test_td_errors_eq_2_8_and_mse_eq_2_3():
    q, q_next, r = np.array([1.0, 2.0, 3.0]), np.array([10.0, 20.0, 30.0]), np.array([0.5, -1.0, 0.0])
    term = np.array([False, True, False])
    np.testing.assert_array_equal(td_target(q_next, r, 0.5, term), [5.5, -1.0, 15.0])
    np.testing.assert_array_equal(td_errors(q, q_next, r, 0.5, term), [-4.5, 3.0, -12.0])
    np.testing.assert_array_equal(td_errors(q, q_next, r, 0.5), [-4.5, -7.0, -12.0])
    assert mse([1.0, 2.0], [0.0, 0.0]) == 2.5


def test_bad_inputs_name_the_argument():
    phi = np.ones((4, 3))
    r = np.zeros(4)
    with pytest.raises(ValueError, match="rewards"):
        lstd_statistics(phi, phi, np.array([0, np.nan, 0, 0]), 0.7)
    with pytest.raises(ValueError, match="phi_next"):
        lstd_statistics(phi, np.ones((4, 2)), r, 0.7)
    with pytest.raises(ValueError, match="rewards"):
        lstd_statistics(phi, phi, np.zeros(3), 0.7)
    with pytest.raises(ValueError, match="phi"):
        lstd_statistics(np.ones((0, 3)), np.ones((0, 3)), np.zeros(0), 0.7)
    with pytest.raises(ValueError, match="gamma"):
        lstd_statistics(phi, phi, r, 1.5)
    with pytest.raises(ValueError, match="lam"):
        lstd_solve(np.eye(3), np.ones(3), -1.0)
    with pytest.raises(ValueError, match="data"):
        LSTDAccumulator(3, 0.7).solve()
    acc = LSTDAccumulator(3, 0.7, 0.5)
    acc.add(phi, phi, r)
    with pytest.raises(ValueError, match="test_fraction"):
        acc.solve("search")


def test_unchecked_overwriting_add_gives_the_same_sums():
    rng = np.random.default_rng(5)
    phi, phi_next, r = rng.random((50, 6)), rng.random((50, 6)), rng.normal(size=50)
    term = rng.random(50) < 0.2
    a = LSTDAccumulator(6, 0.7)
    a.add(phi, phi_next, r, term)
    b = LSTDAccumulator(6, 0.7)
    b.add(phi, phi_next.copy(), r, term, check=False, overwrite=True)
    np.testing.assert_array_equal(a.A, b.A)
    np.testing.assert_array_equal(a.b, b.b)
