"""Seeded runs of every improvement step against outputs recorded from earlier code.

The reference file ``data/reference_runs.npz`` was recorded before ``PolicyIteration`` took its
improvement step as an object (it branched on ``cfg["improvement"]``), by running this module as a
script (``python test/learning/test_reference_runs.py --record``). The refactor had to keep every
array bit-identical: LSTD's theta, the policies' parameters, every report number, and the rows the
Fig 3.4 command turns into its figure. Re-record only for a change that is *meant* to alter the
numbers, and say so in the commit message.

``data/checkpoint_v1_*.npz`` are checkpoints written by that earlier code (PolicyIteration.save and
LearnerSession.save), with the continuation the earlier code computed from them; they must keep
loading and continue identically.

The comparisons are exact (numpy.testing.assert_array_equal). The runs are computed in a child
process with one BLAS thread (recorded the same way): with two OpenBLAS threads the D = 675 lambda
search already differs in the 8th digit, so bit-identity is only defined for a fixed thread count.
They hold for the pinned numpy on this machine type (x86_64); another BLAS kernel could change the
last bits of a float.
"""

from __future__ import annotations

import os
import subprocess
import sys
from pathlib import Path

import numpy as np
import pytest

from dexrl_ros.learning.config import load_config
from dexrl_ros.learning.iteration import PolicyIteration, run_policy_iteration
from dexrl_ros.learning.toy import ToySystem

DATA = Path(__file__).resolve().parent / "data"
REFERENCE = DATA / "reference_runs.npz"
CKPT_PI = DATA / "checkpoint_v1_policy_iteration.npz"
CKPT_SESSION = DATA / "checkpoint_v1_learner_session.npz"
PINNED_THREADS = {"OPENBLAS_NUM_THREADS": "1", "OMP_NUM_THREADS": "1", "MKL_NUM_THREADS": "1"}
REPORT_KEYS = ("iteration", "n_samples", "n_batch", "average_reward", "lam", "kl", "eta", "trace_sigma",
               "converged")

# name -> learner overrides on the Fig 3.4 learner config. "greedy" is epsilon-greedy with epsilon 0
# (the earlier code had no separate name for it).
TOY_SCENARIOS = {
    "acreps_fixed": {"improvement": "acreps"},
    "acreps_search_all": {"improvement": "acreps", "regularisation": "search", "lambda_heldout": "all"},
    "acreps_search_newest_window": {"improvement": "acreps", "regularisation": "search",
                                    "lambda_heldout": "newest", "reps_data": "window", "reps_max_samples": 50},
    "acreps_variance_reading": {"improvement": "acreps", "bandwidth_reading": "variance"},
    "epsilon_greedy": {"improvement": "epsilon_greedy", "epsilon_greedy": 0.1},
    "greedy": {"improvement": "epsilon_greedy", "epsilon_greedy": 0.0},
}
TOY_SEEDS = (0, 1)
TOY_ITERATIONS = 4


def toy_learner(**over):
    cfg = dict(load_config()["toy_policy_iteration"]["learner"])
    cfg.update(over)
    return cfg


def _record_policy(out, prefix, policy):
    d = policy.to_dict()
    if d["kind"] == "gaussian":
        out[prefix + "theta_mu"] = np.asarray(d["theta_mu"])
        out[prefix + "sigma"] = np.asarray(d["sigma"])
    else:
        out[prefix + "theta"] = np.asarray(d["theta"])
        out[prefix + "epsilon"] = np.asarray(d["epsilon"])


def _record_report(out, prefix, report):
    out[prefix + "report"] = np.array([float(report[k]) for k in REPORT_KEYS])


def toy_run(name, seed, improvement_override=None, improvement_object=None):
    """One closed-loop run on the toy system: the data depends on every earlier policy."""
    cfg = toy_learner(**dict(TOY_SCENARIOS[name], **(improvement_override or {})), seed=seed,
                      max_iterations=TOY_ITERATIONS)
    toy = ToySystem()
    rng = np.random.default_rng(100 + seed)
    probe = np.random.default_rng(7).uniform(0.0, 1.0, (25, 2))
    out = {}

    def sampler(policy):
        return toy.collect(lambda s, r: policy.sample(s, rng), 6, 5, rng)

    def evaluate(policy):
        # actions on fixed probe states: the policy as executed (seeded) and its mean
        a = policy.sample(probe, np.random.default_rng(3))
        return {"probe_sample": a, "probe_mean": policy.mean(probe)}

    if improvement_object is None:  # the earlier code had no improvement argument
        pi, reports = run_policy_iteration(sampler, cfg, evaluate=evaluate)
    else:
        pi, reports = run_policy_iteration(sampler, cfg, evaluate=evaluate, improvement=improvement_object)
    for rep in reports:
        p = f"toy/{name}/{seed}/it{rep['iteration']}/"
        out[p + "probe_sample"] = rep["probe_sample"]
        out[p + "probe_mean"] = rep["probe_mean"]
        if rep["iteration"] > 0:
            _record_report(out, p, rep)
    p = f"toy/{name}/{seed}/final/"
    out[p + "theta_q"] = pi.theta_q
    _record_policy(out, p, pi.policy)
    return out


def stabilisation_batches(seed, n_batches=2, n=2000):
    """Synthetic transitions in the chapter-4 learner's spaces (3-D states, 2-D actions)."""
    rng = np.random.default_rng(seed)
    out = []
    for _ in range(n_batches):
        s = rng.uniform(0.0, 1.0, (n, 3))
        a = rng.uniform(-0.1, 0.1, (n, 2))
        s_next = np.clip(s + np.c_[a, np.zeros(n)] + 0.01 * rng.standard_normal((n, 3)), 0.0, 1.0)
        r = -((s[:, :2] - 0.5) ** 2).sum(1) - 100.0 * (a * a).sum(1)
        out.append({"s": s, "a": a, "r": r, "s_next": s_next, "a_next": rng.uniform(-0.1, 0.1, (n, 2)),
                    "terminal": rng.random(n) < 0.01})
    return out


def stabilisation_run(seed):
    """The chapter-4 learner config (D = 675, lambda search held out on the newest batch)."""
    cfg = dict(load_config()["stabilisation"]["learner"], seed=seed)
    pi = PolicyIteration(cfg)
    out = {}
    for k, b in enumerate(stabilisation_batches(seed), start=1):
        pi.add_samples(**b)
        report, policy = pi.iterate()
        p = f"stab/{seed}/it{k}/"
        _record_report(out, p, report)
        _record_policy(out, p, policy)
        out[p + "theta_q"] = pi.theta_q
    return out


def figure_rows():
    """The rows `dexrl experiment policy-iteration` turns into Fig 3.4 (2 repetitions, 4 iterations)."""
    from dexrl_ros.experiments import policy_iteration

    cfg = load_config()["toy_policy_iteration"]
    cfg["eval_episodes"] = 3
    seeds = np.random.SeedSequence(0).spawn(2)
    out = {}
    for rep in range(2):
        rows = policy_iteration.run_repetition(cfg, seeds[rep], {"max_iterations": 4})
        for key in policy_iteration.FIELDS:
            if key == "method":
                out[f"fig/{rep}/method"] = np.array([r[key] for r in rows])
            elif key != "repetition":
                out[f"fig/{rep}/{key}"] = np.array([r[key] for r in rows], dtype=float)
    return out


def all_outputs():
    out = {}
    for name in TOY_SCENARIOS:
        for seed in TOY_SEEDS:
            out.update(toy_run(name, seed))
    out.update(stabilisation_run(0))
    out.update(figure_rows())
    return out


# -- old-format checkpoints ------------------------------------------------------------------------
def _continue_pi(pi, batches):
    out = {}
    for k, b in enumerate(batches):
        if k:  # the checkpoint was taken with its first batch pending
            pi.add_samples(**b)
        report, policy = pi.iterate()
        _record_report(out, f"it{report['iteration']}/", report)
        _record_policy(out, f"it{report['iteration']}/", policy)
        out[f"it{report['iteration']}/theta_q"] = pi.theta_q
    return out


def _ckpt_batches():
    toy = ToySystem()
    rng = np.random.default_rng(42)
    return [toy.collect(toy.uniform_policy(), 6, 5, rng) for _ in range(5)]


def _session_episodes():
    toy = ToySystem()
    rng = np.random.default_rng(43)
    return [(f"ep{k}", toy.collect(toy.uniform_policy(), 1, 5, rng)) for k in range(40)]


SESSION_ARGS = (dict(toy_learner(regularisation="search", lambda_heldout="newest", seed=11)), 30, "v1")


def _continue_session(session, episodes):
    out = {}
    for key, tr in episodes:
        for report, policy in session.add_episode(key, tr):
            _record_report(out, f"it{report['iteration']}/", report)
            _record_policy(out, f"it{report['iteration']}/", policy)
    return out


def record_checkpoints():
    from dexrl_ros.training import LearnerSession

    batches = _ckpt_batches()
    pi = PolicyIteration(toy_learner(regularisation="search", seed=5))
    for b in batches[:2]:
        pi.add_samples(**b)
        pi.iterate()
    pi.add_samples(**batches[2])
    pi.save(CKPT_PI)
    cont = _continue_pi(pi, batches[2:])
    eps = _session_episodes()
    sess = LearnerSession(*SESSION_ARGS)
    _continue_session(sess, eps[:17])  # 17 episodes of 5: 2 iterations, 25 samples pending
    sess.save(CKPT_SESSION)
    cont.update({"session/" + k: v for k, v in _continue_session(sess, eps[17:]).items()})
    return cont


def continued_from_checkpoints():
    from dexrl_ros.training import LearnerSession

    got = _continue_pi(PolicyIteration.load(CKPT_PI), _ckpt_batches()[2:])
    got.update({"session/" + k: v
                for k, v in _continue_session(LearnerSession.load(CKPT_SESSION), _session_episodes()[17:]).items()})
    return {"ckpt/" + k: v for k, v in got.items()}


def _in_child(mode, path):
    env = dict(os.environ, **PINNED_THREADS)
    subprocess.run([sys.executable, __file__, mode, str(path)], env=env, check=True, timeout=240)


# -- tests --------------------------------------------------------------------------------------
@pytest.fixture(scope="module")
def reference():
    with np.load(REFERENCE, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


@pytest.fixture(scope="module")
def current(tmp_path_factory):
    """Every output of the current code, computed once in a child process with one BLAS thread."""
    path = tmp_path_factory.mktemp("reference") / "current.npz"
    _in_child("--emit", path)
    with np.load(path, allow_pickle=False) as z:
        return {k: z[k] for k in z.files}


def _assert_same(got, ref, prefix):
    keys = sorted(k for k in ref if k.startswith(prefix))
    assert keys, f"no reference entries under {prefix}"
    assert sorted(k for k in got if k.startswith(prefix)) == keys
    for k in keys:
        np.testing.assert_array_equal(got[k], ref[k], err_msg=k)


@pytest.mark.parametrize("name", sorted(TOY_SCENARIOS))
def test_toy_runs_are_bit_identical_to_the_reference(current, reference, name):
    _assert_same(current, reference, f"toy/{name}/")


def test_greedy_by_name_and_by_object_equal_epsilon_greedy_with_epsilon_0(current, reference):
    """``improvement: greedy`` (new) and an object passed in give the recorded epsilon = 0 runs."""
    from dexrl_ros.learning.improvement import Greedy

    got = toy_run("greedy", 0, improvement_override={"improvement": "greedy", "epsilon_greedy": 0.5})
    _assert_same(got, reference, "toy/greedy/0/")
    got = toy_run("greedy", 0, improvement_object=Greedy())
    _assert_same(got, reference, "toy/greedy/0/")


def test_stabilisation_learner_is_bit_identical_to_the_reference(current, reference):
    _assert_same(current, reference, "stab/")


def test_fig_3_4_rows_are_bit_identical_to_the_reference(current, reference):
    _assert_same(current, reference, "fig/")


def test_old_checkpoints_load_and_continue_as_before(current, reference):
    _assert_same(current, reference, "ckpt/")


def test_the_comparison_can_fail(current, reference):
    """A one-ulp change in one entry is detected (the check is exact, not approximate)."""
    key = "stab/0/it2/theta_q"
    bumped = dict(current)
    bumped[key] = np.nextafter(current[key], np.inf)
    with pytest.raises(AssertionError, match=key):
        _assert_same(bumped, reference, "stab/")


if __name__ == "__main__":
    mode, target = (sys.argv[1:] + [None, None])[:2]
    if mode == "--record" and target is None:
        DATA.mkdir(exist_ok=True)
        _in_child("--record-child", REFERENCE)
        print(f"wrote {REFERENCE}, {CKPT_PI.name}, {CKPT_SESSION.name}")
    elif mode == "--record-child":
        out = all_outputs()
        cont = record_checkpoints()
        out.update({"ckpt/" + k: v for k, v in cont.items()})
        np.savez_compressed(target, **out)
    elif mode == "--emit":
        out = all_outputs()
        out.update(continued_from_checkpoints())
        np.savez_compressed(target, **out)
    else:
        sys.exit("usage: test_reference_runs.py --record   (overwrites the reference files)")
