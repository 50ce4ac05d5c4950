"""Save -> load -> continue, for every stateful piece of the learning core (as MushroomRL tests each
algorithm): continuing after a round trip through a file gives exactly (bit for bit) what an
uninterrupted run gives. The round trips go through the real formats: ``np.savez`` files for the
sums, checkpoints and sample buffers, JSON for policies and improvement steps."""

from __future__ import annotations

import json

import numpy as np
import pytest

from dexrl_ros.learning.config import load_config
from dexrl_ros.learning.features import ProductFeatures, RBFFeatures
from dexrl_ros.learning.improvement import ACREPS, IMPROVEMENTS, EpsilonGreedy, Greedy, improvement_from_dict
from dexrl_ros.learning.iteration import PolicyIteration
from dexrl_ros.learning.lstd import LSTDAccumulator
from dexrl_ros.learning.policy import GaussianPolicy, GreedyPolicy, policy_from_dict
from dexrl_ros.learning.samples import SAMPLE_KEYS, RecentSamples, check_transitions
from dexrl_ros.learning.toy import ToySystem
from dexrl_ros.training import CheckpointError, LearnerSession


def toy_cfg(**over):
    cfg = dict(load_config()["toy_policy_iteration"]["learner"])
    cfg.update(over)
    return cfg


def toy_batches(seed, n_batches, episodes=6, steps=5):
    toy = ToySystem()
    rng = np.random.default_rng(seed)
    return [toy.collect(toy.uniform_policy(), episodes, steps, rng) for _ in range(n_batches)]


def via_npz(state, path):
    """A state dict after np.savez + np.load (scalars come back as 0-d arrays)."""
    np.savez(path, **{k: np.asarray(v) for k, v in state.items()})
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def assert_states_equal(a, b, ignore=()):
    assert sorted(set(a) - set(ignore)) == sorted(set(b) - set(ignore))
    for k in a:
        if k in ignore:
            continue
        np.testing.assert_array_equal(np.asarray(a[k]), np.asarray(b[k]), err_msg=k)


def without_times(history_json):
    return [{k: v for k, v in r.items() if k != "time_s"} for r in json.loads(str(np.asarray(history_json)))]


# -- LSTD: the incremental sums of eq 3.2 --------------------------------------------------------
@pytest.mark.parametrize("split", [0, 1, 3, 5])
def test_lstd_sums_continue_exactly_after_a_round_trip(tmp_path, split):
    qf = ProductFeatures(RBFFeatures.grid([0, 0], [1, 1], [3, 3], 3.0), RBFFeatures.grid([-0.2], [0.2], [3], 3.0))
    batches = [check_transitions(*(b[k] for k in SAMPLE_KEYS), 2, 1) for b in toy_batches(1, 6)]
    masks = [np.random.default_rng(k).random(30) < 0.5 for k in range(6)]

    def fresh():
        return LSTDAccumulator(qf.n_features, 0.7, 0.5, chunk_size=7)  # chunking is part of the state

    whole = fresh()
    for b, m in zip(batches, masks):
        whole.add_transitions(qf, b, m)
    part = fresh()
    for b, m in zip(batches[:split], masks[:split]):
        part.add_transitions(qf, b, m)
    part = LSTDAccumulator.from_state_dict(via_npz(part.state_dict(), tmp_path / "acc.npz"))
    assert part.chunk_size == 7
    for b, m in zip(batches[split:], masks[split:]):
        part.add_transitions(qf, b, m)
    assert_states_equal(part.state_dict(), whole.state_dict())
    for reg in ("fixed", "search"):
        t1, l1 = whole.solve(reg, 1e-6)
        t2, l2 = part.solve(reg, 1e-6)
        np.testing.assert_array_equal(t2, t1)
        assert l1 == l2
    part.fold_test_into_train()
    whole = LSTDAccumulator.from_state_dict(whole.state_dict())
    whole.fold_test_into_train()
    assert_states_equal(part.state_dict(), whole.state_dict())


def test_lstd_state_of_the_wrong_size_is_refused():
    d = LSTDAccumulator(4, 0.7).state_dict()
    d["A_test"] = np.zeros((3, 3))
    with pytest.raises(ValueError, match="A_test"):
        LSTDAccumulator.from_state_dict(d)
    del d["chunk_size"]  # dicts written before chunk_size was stored still load
    d["A_test"] = np.zeros((4, 4))
    assert LSTDAccumulator.from_state_dict(d).chunk_size == 4096


# -- the bounded AC-REPS batch ---------------------------------------------------------------------
@pytest.mark.parametrize("split", [0, 1, 2, 4])
def test_recent_samples_continue_exactly_after_a_round_trip(tmp_path, split):
    batches = [check_transitions(*(b[k] for k in SAMPLE_KEYS), 2, 1) for b in toy_batches(2, 4)]
    whole, part = RecentSamples(50, 2, 1), RecentSamples(50, 2, 1)
    for b in batches:
        whole.add(b)
    for b in batches[:split]:
        part.add(b)
    back = RecentSamples(50, 2, 1)
    back.load_state_dict(via_npz(part.state_dict(), tmp_path / "batch.npz"))
    assert len(back) == len(part) == min(50, 30 * split)
    for b in batches[split:]:
        back.add(b)
    assert len(back) == 50
    assert_states_equal(back.state_dict(), whole.state_dict())


def test_recent_samples_refuse_inconsistent_state():
    rs = RecentSamples(40, 2, 1)
    rs.add(check_transitions(*(toy_batches(3, 1)[0][k] for k in SAMPLE_KEYS), 2, 1))
    d = rs.state_dict()
    for key, value, match in (("batch_s", np.zeros((30, 3)), "batch_s"),
                              ("batch_r", np.zeros(29), "different lengths"),
                              ("batch_terminal", np.zeros((30, 1), bool), "batch_terminal")):
        with pytest.raises(ValueError, match=match):
            RecentSamples(40, 2, 1).load_state_dict(dict(d, **{key: value}))
    with pytest.raises(ValueError, match="reps_max_samples"):
        RecentSamples(20, 2, 1).load_state_dict(d)


# -- improvement steps: AC-REPS, epsilon-greedy, greedy -------------------------------------------
def _q_problem():
    pi = PolicyIteration(toy_cfg(seed=1))
    b = toy_batches(4, 1)[0]
    pi.add_samples(**b)
    pi.iterate()
    return pi.q_features, pi.theta_q, b["s"], b["a"]


@pytest.mark.parametrize("step", [ACREPS(), ACREPS(kl_bound=0.5, ridge=1e-8, min_variance=1e-9),
                                  EpsilonGreedy(), EpsilonGreedy(0.3, grid_points=7), Greedy(), Greedy(11)])
def test_improvement_steps_round_trip_through_json(step):
    qf, theta, s, a = _q_problem()
    back = improvement_from_dict(json.loads(json.dumps(step.to_dict())))
    assert back == step and type(back) is type(step) and repr(back) == repr(step)
    box = ([-0.2], [0.2])
    p1, kl1, eta1 = step.improve(qf, theta, s, a, box, 3, chunk_size=8)
    p2, kl2, eta2 = back.improve(qf, theta, s, a, box, 3, chunk_size=8)
    assert json.dumps(p1.to_dict()) == json.dumps(p2.to_dict())
    np.testing.assert_array_equal([kl1, eta1], [kl2, eta2])
    probe = np.random.default_rng(0).uniform(0, 1, (40, 2))
    np.testing.assert_array_equal(p1.sample(probe, np.random.default_rng(1)),
                                  p2.sample(probe, np.random.default_rng(1)))
    assert p1.policy_id == "it3" and p1.iteration == 3


def test_improvement_dicts_with_bad_fields_are_named():
    with pytest.raises(ValueError, match="improvement.kind"):
        improvement_from_dict({"kind": "softmax"})
    with pytest.raises(ValueError, match="acreps"):
        improvement_from_dict({"kind": "acreps", "temperature": 1.0})
    with pytest.raises(ValueError, match="kl_bound"):
        improvement_from_dict({"kind": "acreps", "kl_bound": -1.0})
    with pytest.raises(ValueError, match="epsilon_greedy"):
        improvement_from_dict({"kind": "epsilon_greedy", "epsilon": 1.5})
    assert set(IMPROVEMENTS) == {"acreps", "epsilon_greedy", "greedy"}


# -- policies ------------------------------------------------------------------------------------
def _policies():
    f = RBFFeatures.grid([0, 0], [1, 1], [3, 3], 3.0)
    rng = np.random.default_rng(5)
    gauss = GaussianPolicy(f, rng.normal(scale=0.05, size=(9, 1)), [[4e-3]], [-0.2], [0.2], 2, "g")
    qf = ProductFeatures(f, RBFFeatures.grid([-0.2], [0.2], [3], 3.0))
    theta = rng.normal(size=27)
    return [gauss, GreedyPolicy(qf, theta, [-0.2], [0.2], 0.2, iteration=3, policy_id="e"),
            GreedyPolicy(qf, theta, [-0.2], [0.2], 0.0, grid_points=9, policy_id="greedy")]


@pytest.mark.parametrize("which", [0, 1, 2])
def test_policies_continue_sampling_exactly_after_a_round_trip(which):
    """Acting k steps, saving the policy (JSON) and the RNG, loading both and acting on gives the
    uninterrupted action sequence."""
    policy = _policies()[which]
    states = [np.random.default_rng(10 + t).uniform(0, 1, (8, 2)) for t in range(6)]
    rng = np.random.default_rng(7)
    whole = [policy.sample(s, rng) for s in states]
    rng = np.random.default_rng(7)
    first = [policy.sample(s, rng) for s in states[:3]]
    saved = json.dumps({"policy": policy.to_dict(), "rng": rng.bit_generator.state})
    loaded = json.loads(saved)
    back = policy_from_dict(loaded["policy"])
    rng2 = np.random.default_rng()
    rng2.bit_generator.state = loaded["rng"]
    rest = [back.sample(s, rng2) for s in states[3:]]
    for got, want in zip(first + rest, whole):
        np.testing.assert_array_equal(got, want)
    assert json.dumps(back.to_dict()) == json.dumps(policy.to_dict())
    np.testing.assert_array_equal(back.mean(states[0]), policy.mean(states[0]))


# -- policy iteration -------------------------------------------------------------------------------
PI_CASES = {
    "acreps_fixed": dict(improvement="acreps"),
    "acreps_search_all": dict(improvement="acreps", regularisation="search", lambda_heldout="all"),
    "acreps_search_newest": dict(improvement="acreps", regularisation="search", lambda_heldout="newest"),
    "acreps_window": dict(improvement="acreps", reps_data="window", reps_max_samples=45),
    "epsilon_greedy": dict(improvement="epsilon_greedy"),
    "greedy": dict(improvement="greedy"),
}


def _drive(pi, batches, pending_first):
    """Iterate on the batches; ``pending_first``: the first batch was added before (pending)."""
    reports = []
    for k, b in enumerate(batches):
        if not (pending_first and k == 0):
            pi.add_samples(**b)
        reports.append(pi.iterate()[0])
    return reports


@pytest.mark.parametrize("case", sorted(PI_CASES))
@pytest.mark.parametrize("split,pending", [(1, False), (2, True), (4, True)])
def test_policy_iteration_continues_exactly_after_a_round_trip(tmp_path, case, split, pending):
    cfg = toy_cfg(seed=3, **PI_CASES[case])
    batches = toy_batches(0, 6)
    whole = PolicyIteration(cfg)
    whole_reports = _drive(whole, batches, False)
    part = PolicyIteration(cfg)
    _drive(part, batches[:split], False)
    if pending:  # a batch added but not yet iterated on is part of the state
        part.add_samples(**batches[split])
    part.save(tmp_path / "ckpt.npz")
    back = PolicyIteration.load(tmp_path / "ckpt.npz")
    assert back.improvement == part.improvement
    rest = _drive(back, batches[split:], pending)
    drop = lambda rs: [{k: ("nan" if v != v else v) for k, v in r.items() if k != "time_s"} for r in rs]  # noqa: E731
    assert drop(rest) == drop(whole_reports[split:])
    sd_back, sd_whole = back.state_dict(), whole.state_dict()
    assert without_times(sd_back.pop("history_json")) == without_times(sd_whole.pop("history_json"))
    assert_states_equal(sd_back, sd_whole)


def test_an_improvement_object_passed_in_survives_the_checkpoint(tmp_path):
    """The object wins over the config's improvement keys, and the checkpoint keeps it."""
    cfg = toy_cfg(seed=4)  # the config says acreps with kl_bound 0.1
    step = ACREPS(kl_bound=0.4, ridge=1e-4)
    batches = toy_batches(5, 4)
    whole = PolicyIteration(cfg, improvement=step)
    reports = _drive(whole, batches, False)
    assert reports[0]["kl"] == pytest.approx(0.4, rel=1e-3)
    part = PolicyIteration(cfg, improvement=step)
    _drive(part, batches[:2], False)
    part.save(tmp_path / "ckpt.npz")
    back = PolicyIteration.load(tmp_path / "ckpt.npz")
    assert back.improvement == step
    assert [r["kl"] for r in _drive(back, batches[2:], False)] == [r["kl"] for r in reports[2:]]
    np.testing.assert_array_equal(back.policy.theta_mu, whole.policy.theta_mu)
    with pytest.raises(ValueError, match="Improvement object"):
        PolicyIteration(cfg, improvement="acreps")


def test_a_checkpoint_with_an_unknown_improvement_is_refused(tmp_path):
    pi = PolicyIteration(toy_cfg())
    d = pi.state_dict()
    d["improvement_json"] = json.dumps({"kind": "softmax"})
    with pytest.raises(ValueError, match="improvement.kind"):
        PolicyIteration.from_state_dict(d)
    sess = LearnerSession(toy_cfg(), 30)
    sd = sess.state_dict()
    sd["improvement_json"] = json.dumps({"kind": "softmax"})
    np.savez(tmp_path / "bad.npz", **{k: np.asarray(v) for k, v in sd.items()})
    with pytest.raises(CheckpointError, match="bad.npz.*improvement.kind"):
        LearnerSession.load(tmp_path / "bad.npz")


# -- the learner's session (live learner node and `dexrl learn`) ------------------------------------
def _episodes(n=30, steps=5, seed=8):
    toy = ToySystem()
    rng = np.random.default_rng(seed)
    return [(f"ep{k}", toy.collect(toy.uniform_policy(), 1, steps, rng)) for k in range(n)]


def _feed(session, episodes):
    out = []
    for key, tr in episodes:
        for report, policy in session.add_episode(key, tr):
            out.append(({k: v for k, v in report.items() if k != "time_s"}, policy.to_dict()))
    return out


@pytest.mark.parametrize("improvement", ["acreps", "epsilon_greedy", "greedy"])
@pytest.mark.parametrize("split", [3, 6, 13, 20])
def test_learner_session_continues_exactly_after_a_round_trip(tmp_path, improvement, split):
    """A crash after any episode (also mid-batch, with samples pending) and a restart from the
    checkpoint give the uninterrupted run's iterations, policies and final checkpoint."""
    cfg = toy_cfg(regularisation="search", lambda_heldout="newest", seed=9, improvement=improvement)
    eps = _episodes()
    whole = LearnerSession(cfg, 30, "run")
    whole_out = _feed(whole, eps)
    assert len(whole_out) == 5
    part = LearnerSession(cfg, 30, "run")
    first = _feed(part, eps[:split])
    part.save(tmp_path / "session.npz")
    back = LearnerSession.load(tmp_path / "session.npz")
    assert back.n_pending == part.n_pending and back.consumed == part.consumed
    assert _feed(back, eps[:split]) == [] and back.skipped == split, "used episodes stay used after a restart"
    rest = _feed(back, eps[split:])
    assert json.dumps(first + rest) == json.dumps(whole_out)
    sd_back, sd_whole = back.state_dict(), whole.state_dict()
    assert without_times(sd_back.pop("history_json")) == without_times(sd_whole.pop("history_json"))
    assert_states_equal(sd_back, sd_whole)
