"""Benchmark of one learner update (not a test).

One update = feature evaluation + accumulation of A_hat, b_hat (eq 3.2) + lambda search (eq 2.16)
+ solve (eq 2.15) + AC-REPS (eq 2.18) + policy fit (eq 2.20/2.21), i.e. PolicyIteration.add_samples
followed by PolicyIteration.iterate(), with the thesis's ch. 4 grid: 5x5x3 state x 3x3 action
features (D = 675, 75 state features), 2-D actions, N = 20 000 samples.

Compared with one bare numpy GEMM Phi^T (Phi - gamma Phi') on the same, precomputed features.
Peak RSS is measured in fresh subprocesses for N = 20 000 and N = 200 000 (the samples arrive in
batches of 20 000, as at a learner node; AC-REPS uses the latest <= 20 000 samples).

Usage:  PYTHONPATH=. .venv/bin/python benchmarks/bench_learner.py [--repeats 5] [--threads 1]
Timings are the minimum over the repeats, update and GEMM interleaved (the machine may be shared).
The last line of output is one JSON object with keys update_s, gemm_s, ratio_to_gemm,
peak_rss_mb_20k, peak_rss_mb_200k.
"""

import argparse
import json
import os
import resource
import subprocess
import sys
import time

BATCH = 20000


def learner_config(seed=0):
    return {
        "state_lower": [0.0, 0.0, 0.0], "state_upper": [1.0, 1.0, 1.0], "state_grid": [5, 5, 3],
        "action_lower": [-0.1, -0.1], "action_upper": [0.1, 0.1], "action_grid": [3, 3],
        "bandwidth": 3.0, "bandwidth_reading": "std", "gamma": 0.7, "kl_bound": 0.1,
        "regularisation": "search", "lambda_log10_bounds": [-6.0, 4.0], "test_fraction": 0.5,
        "reps_max_samples": BATCH, "seed": seed,
    }


def make_batch(rng, n):
    import numpy as np

    s = rng.uniform(0, 1, (n, 3))
    a = rng.uniform(-0.1, 0.1, (n, 2))
    s_next = np.clip(s + rng.normal(0, 0.05, (n, 3)), 0, 1)
    a_next = rng.uniform(-0.1, 0.1, (n, 2))
    r = -((s[:, 0] - s[:, 2]) ** 2) - s[:, 1] ** 2 - 100 * (a * a).sum(1)
    terminal = rng.random(n) < 0.01
    return dict(s=s, a=a, r=r, s_next=s_next, a_next=a_next, terminal=terminal)


def worker(n, repeats, with_gemm):
    import numpy as np

    from dexrl_ros.learning.iteration import PolicyIteration

    rng = np.random.default_rng(0)
    n_batches = max(1, n // BATCH)
    if n_batches == 1:
        batches = [make_batch(rng, n)]  # generated outside the timed region
    times, gemm_times = [], []
    phi = phi_next = None
    for rep in range(repeats if n_batches == 1 else 1):
        pi = PolicyIteration(learner_config(rep))
        t0 = time.perf_counter()
        gen = 0.0
        for i in range(n_batches):
            if n_batches == 1:
                b = batches[0]
            else:  # generate batch by batch so the inputs never exceed one batch in memory
                tg = time.perf_counter()
                b = make_batch(rng, BATCH)
                gen += time.perf_counter() - tg
            pi.add_samples(**b)
            del b
        report, policy = pi.iterate()
        times.append(time.perf_counter() - t0 - gen)
        if rep == 0:
            peak_mb = resource.getrusage(resource.RUSAGE_SELF).ru_maxrss / 1024.0
        if with_gemm:  # interleaved with the updates, so both see the same machine load
            if phi is None:
                b = batches[0]
                phi = pi.q_features(b["s"], b["a"])
                phi_next = pi.q_features(b["s_next"], b["a_next"])
            t0 = time.perf_counter()
            A = phi.T @ (phi - 0.7 * phi_next)
            gemm_times.append(time.perf_counter() - t0)
            del A
    out = {"n": n, "update_s": min(times), "update_all_s": times, "peak_rss_mb": peak_mb, "lam": report["lam"],
           "kl": report["kl"], "trace_sigma": report["trace_sigma"], "D": pi.q_features.n_features,
           "iterate_s": report["time_s"]}
    if with_gemm:
        out["gemm_s"] = min(gemm_times)
        out["gemm_all_s"] = gemm_times
        t0 = time.perf_counter()
        pi.q_features(batches[0]["s"], batches[0]["a"])
        pi.q_features(batches[0]["s_next"], batches[0]["a_next"])
        out["features_s"] = time.perf_counter() - t0
    print(json.dumps(out))


def run_worker(n, repeats, with_gemm, threads=None):
    cmd = [sys.executable, os.path.abspath(__file__), "--worker", str(n), "--repeats", str(repeats)]
    if with_gemm:
        cmd.append("--gemm")
    env = dict(os.environ)
    if threads:
        for var in ("OPENBLAS_NUM_THREADS", "OMP_NUM_THREADS", "MKL_NUM_THREADS"):
            env[var] = str(threads)
    root = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
    env["PYTHONPATH"] = root + os.pathsep + env.get("PYTHONPATH", "")
    res = subprocess.run(cmd, capture_output=True, text=True, env=env, check=True)
    return json.loads(res.stdout.strip().splitlines()[-1])


def main():
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--repeats", type=int, default=5, help="timing repeats (minimum is reported)")
    ap.add_argument("--threads", type=int, default=None,
                    help="BLAS threads in the measuring subprocesses (default: inherit the environment)")
    ap.add_argument("--worker", type=int, default=None, help=argparse.SUPPRESS)
    ap.add_argument("--gemm", action="store_true", help=argparse.SUPPRESS)
    args = ap.parse_args()
    if args.worker is not None:
        worker(args.worker, args.repeats, args.gemm)
        return
    small = run_worker(20000, args.repeats, True, args.threads)
    big = run_worker(200000, 1, False, args.threads)
    print(f"N=20000, D={small['D']}: update {small['update_s']:.3f} s (LSTD+lambda+AC-REPS part "
          f"{small['iterate_s']:.3f} s, features alone {small['features_s']:.3f} s); "
          f"bare GEMM Phi^T(Phi - g Phi') {small['gemm_s']:.3f} s; chosen lambda {small['lam']:.3g}")
    print(f"peak RSS: {small['peak_rss_mb']:.0f} MB at N=20000, {big['peak_rss_mb']:.0f} MB at N=200000 "
          f"(update at 200k: {big['update_s']:.2f} s)")
    print(json.dumps({
        "update_s": round(small["update_s"], 4),
        "gemm_s": round(small["gemm_s"], 4),
        "ratio_to_gemm": round(small["update_s"] / small["gemm_s"], 3),
        "peak_rss_mb_20k": round(small["peak_rss_mb"], 1),
        "peak_rss_mb_200k": round(big["peak_rss_mb"], 1),
    }))


if __name__ == "__main__":
    main()
