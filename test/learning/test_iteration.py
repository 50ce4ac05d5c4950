import numpy as np
import pytest

from dexrl_ros.learning.config import load_config
from dexrl_ros.learning.iteration import PolicyIteration, run_policy_iteration
from dexrl_ros.learning.lstd import lstd_solve, lstd_statistics
from dexrl_ros.learning.toy import ToySystem


def toy_cfg(**over):
    cfg = dict(load_config()["toy_policy_iteration"]["learner"])
    cfg.update(over)
    return cfg


def toy_batches(seed, n_batches, policy_fn=None, episodes=6, steps=5):
    toy = ToySystem()
    rng = np.random.default_rng(seed)
    pol = policy_fn or toy.uniform_policy()
    return [toy.collect(pol, episodes, steps, rng) for _ in range(n_batches)]


def test_theta_equals_batch_lstd_on_all_data():
    cfg = toy_cfg(chunk_size=7, bandwidth=0.5)  # chunking must not change the sums
    batches = toy_batches(1, 3)
    pi = PolicyIteration(cfg)
    for b in batches:
        pi.add_samples(**b)
    pi.iterate()
    cat = {k: np.concatenate([b[k] for b in batches]) for k in batches[0]}
    phi = pi.q_features(cat["s"], cat["a"])
    phi_n = pi.q_features(cat["s_next"], cat["a_next"])
    A, b = lstd_statistics(phi, phi_n, cat["r"], 0.7, cat["terminal"])
    np.testing.assert_allclose(pi.theta_q, lstd_solve(A, b, cfg["lambda_fixed"]), rtol=1e-8, atol=1e-10)


def test_report_fields_and_reps_window_is_bounded():
    pi = PolicyIteration(toy_cfg(reps_max_samples=20, regularisation="search"))
    b = toy_batches(2, 1, episodes=10)[0]  # 50 samples
    pi.add_samples(**b)
    assert pi.n_reps_samples == 20 and pi.n_pending == 50 and pi.n_samples == 50
    report, policy = pi.iterate()
    for key in ("iteration", "n_samples", "n_batch", "average_reward", "lam", "kl", "eta", "trace_sigma",
                "time_s", "converged"):
        assert key in report
    assert report["n_samples"] == 50 and report["n_batch"] == 50
    assert report["average_reward"] == pytest.approx(b["r"].mean())
    assert 1e-8 <= report["lam"] <= 1e4
    assert report["kl"] == pytest.approx(0.1, rel=1e-3)
    assert report["trace_sigma"] == pytest.approx(np.trace(policy.sigma))
    assert policy.iteration == 1 and pi.n_pending == 0
    with pytest.raises(ValueError, match="samples"):
        pi.iterate()


def test_convergence_by_trace_and_by_cap():
    pi = PolicyIteration(toy_cfg(sigma_trace_tol=1.0, max_iterations=50))
    pi.add_samples(**toy_batches(3, 1)[0])
    assert pi.iterate()[0]["converged"]
    pi = PolicyIteration(toy_cfg(sigma_trace_tol=0.0, max_iterations=2))
    for b in toy_batches(4, 2):
        assert not pi.converged
        pi.add_samples(**b)
        pi.iterate()
    assert pi.converged and pi.iteration == 2


def test_bad_samples_name_the_argument():
    pi = PolicyIteration(toy_cfg())
    b = toy_batches(5, 1)[0]
    bad = dict(b, r=np.where(np.arange(30) == 4, np.nan, b["r"]))
    with pytest.raises(ValueError, match="r"):
        pi.add_samples(**bad)
    with pytest.raises(ValueError, match="s_next"):
        pi.add_samples(**dict(b, s_next=b["s_next"][:-1]))
    with pytest.raises(ValueError, match="a"):
        pi.add_samples(**dict(b, a=np.zeros((30, 2))))
    with pytest.raises(ValueError, match="terminal"):
        pi.add_samples(**dict(b, terminal=np.zeros(3, bool)))
    with pytest.raises(ValueError, match="r"):
        pi.add_samples(np.zeros((0, 2)), np.zeros((0, 1)), np.zeros(0), np.zeros((0, 2)), np.zeros((0, 1)))
    assert pi.n_samples == 0
    with pytest.raises(ValueError, match="kl_bound"):
        PolicyIteration(toy_cfg(kl_bound=0.0))


def test_toy_policy_iteration_improves_reward():
    c = load_config()["toy_policy_iteration"]
    toy = ToySystem()
    rng = np.random.default_rng(0)
    cfg = toy_cfg(max_iterations=8)
    pi, reps = run_policy_iteration(
        lambda p: toy.collect(lambda s, r: p.sample(s, rng), 6, c["steps_per_episode"], rng), cfg,
        evaluate=lambda p: toy.average_reward(lambda s, r: p.sample(s, rng), 20, 50, rng))
    assert len(reps) == 9 and reps[0]["iteration"] == 0
    assert reps[-1]["evaluation"] > 0.5 * reps[0]["evaluation"]  # rewards are negative
    assert reps[-1]["trace_sigma"] < 0.1 * reps[0]["trace_sigma"]


def test_reduced_grid_features_can_be_passed_in_and_checkpointed():
    from dexrl_ros.learning.features import RBFFeatures, reduce_grid

    cfg = toy_cfg(state_grid=[5, 5], bandwidth=1.0)
    full = RBFFeatures.grid(cfg["state_lower"], cfg["state_upper"], [5, 5], 1.0, cfg["bandwidth_reading"])
    batches = toy_batches(6, 2)
    data = np.concatenate([b["s"] for b in batches])
    data = data[data[:, 1] < 0.6]  # pretend x_d never exceeded 0.6
    reduced, keep = reduce_grid(full, data)
    assert 0 < reduced.n_features < full.n_features
    pi = PolicyIteration(cfg, state_features=reduced)
    assert pi.q_features.n_features == reduced.n_features * 3
    pi.add_samples(**batches[0])
    _, policy = pi.iterate()
    assert policy.theta_mu.shape == (reduced.n_features, 1)
    restored = PolicyIteration.from_state_dict(pi.state_dict())
    assert restored.state_features == reduced
    s = np.random.default_rng(0).uniform(0, 1, (5, 2))
    np.testing.assert_array_equal(restored.policy.mean(s), policy.mean(s))


def test_lambda_heldout_newest_searches_on_the_newest_batch_only():
    """'newest': after an iteration the held-out sums join the training sums, so A, b (and theta
    for a given lambda) are those of 'all', and the next search sees only the new batch's
    held-out rows."""
    batches = toy_batches(4, 3)
    runs = {}
    for heldout in ("all", "newest"):
        pi = PolicyIteration(toy_cfg(regularisation="search", lambda_heldout=heldout, seed=5))
        n_test = []
        for b in batches:
            pi.add_samples(**b)
            n_test.append(pi.accumulator.n_test)
            pi.iterate()
        runs[heldout] = (pi, n_test)
    (pa, ta), (pn, tn) = runs["all"], runs["newest"]
    np.testing.assert_allclose(pn.accumulator.A, pa.accumulator.A, rtol=1e-12, atol=1e-12)
    np.testing.assert_allclose(pn.accumulator.b, pa.accumulator.b, rtol=1e-12, atol=1e-12)
    assert ta == sorted(ta) and ta[-1] > ta[0], "'all' keeps every batch's held-out rows"
    assert tn[0] == ta[0] and tn[1] == ta[1] - ta[0] and tn[2] == ta[2] - ta[1], "'newest': one batch's rows"
    assert pn.accumulator.n_test == 0 and pn.accumulator.n_samples == pa.accumulator.n_samples
