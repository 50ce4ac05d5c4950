"""Benchmark of the simulated hand + task (not a test).

Control steps per second of the pinch-stabilisation task in one process, for each backend: one
step = backend.step(random action) + task.evaluate (state, reward, termination), i.e. what the
environment / the hand driver + executor do per 100 Hz control period. Episodes are reset on
termination or after task.episode_steps steps; reset time is reported separately and excluded
from the steps/s figure (``*_with_resets`` includes it). The process is pinned to one CPU.

Wall-clock steps/s are the headline figures; the steps per CPU-second of the process (and the
load average) are printed too, since other processes on a shared machine inflate wall time.
The real-time factor is MuJoCo steps/s x control_dt (simulated seconds per wall second).

    PYTHONPATH=. .venv/bin/python benchmarks/bench_sim.py [--mujoco-steps N] [--kinematic-steps N]

The last line printed is one JSON object with keys mujoco_steps_per_s, kinematic_steps_per_s,
realtime_factor (and the details).
"""

import argparse
import json
import os
import platform
import sys
import time

import numpy as np

sys.path.insert(0, os.path.dirname(os.path.dirname(os.path.abspath(__file__))))

from dexrl_ros.sim import task  # noqa: E402
from dexrl_ros.sim.backend import make_backend  # noqa: E402
from dexrl_ros.sim.config import load_config  # noqa: E402


def run(backend, n_steps, seed=0):
    cfg = load_config()
    hand = make_backend(backend, cfg)
    rng = np.random.default_rng(seed)
    b = cfg["task"]["action_bound"]
    ep_len = cfg["task"]["episode_steps"]
    actions = rng.uniform(-b, b, size=(n_steps, 2))
    t_reset = 0.0
    n_reset = 0
    t0 = time.perf_counter()
    hand.reset(seed=seed)
    t_reset += time.perf_counter() - t0
    n_reset += 1
    t_step = 0.0
    c_step = 0.0
    k = 0
    episodes = 0
    reasons = {}
    for i in range(n_steps):
        ts = time.perf_counter()
        cs = time.process_time()
        obs = hand.step(actions[i])
        ev = task.evaluate(obs, actions[i], 0.0, cfg)
        t_step += time.perf_counter() - ts
        c_step += time.process_time() - cs
        k += 1
        if ev["code"] != task.NONE or k >= ep_len:
            why = ev["reason"] if ev["code"] else "truncated"
            reasons[why] = reasons.get(why, 0) + 1
            episodes += 1
            k = 0
            tr = time.perf_counter()
            hand.reset()
            t_reset += time.perf_counter() - tr
            n_reset += 1
    hand.close()
    return {
        "steps_per_s": n_steps / t_step,
        "cpu_steps_per_s": n_steps / max(c_step, 1e-9),
        "steps_per_s_with_resets": n_steps / (t_step + t_reset),
        "reset_ms": 1000.0 * t_reset / n_reset,
        "episodes": episodes,
        "end_reasons": reasons,
        "control_dt": cfg["control_dt"],
        "substeps": int(round(cfg["control_dt"] / cfg["mujoco"]["timestep"])) if backend == "mujoco" else 0,
    }


def main(argv=None):
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--mujoco-steps", type=int, default=6000)
    ap.add_argument("--kinematic-steps", type=int, default=30000)
    args = ap.parse_args(argv)
    res = {}
    for backend, n in (("kinematic", args.kinematic_steps), ("mujoco", args.mujoco_steps)):
        run(backend, min(n, 500))  # warm-up (imports, model compile, caches)
        r = run(backend, n)
        res[backend] = r
        print(
            f"{backend:9s}: {r['steps_per_s']:8.0f} control steps/s wall ({r['cpu_steps_per_s']:.0f} per CPU-second), "
            f"({r['steps_per_s_with_resets']:.0f} incl. resets, reset {r['reset_ms']:.2f} ms, "
            f"{r['episodes']} episodes: {r['end_reasons']})"
        )
    rt = res["mujoco"]["steps_per_s"] * res["mujoco"]["control_dt"]
    print(f"MuJoCo real-time factor: {rt:.1f}x at {1 / res['mujoco']['control_dt']:.0f} Hz, "
          f"{res['mujoco']['substeps']} sub-steps")
    out = {
        "mujoco_steps_per_s": round(res["mujoco"]["steps_per_s"], 1),
        "kinematic_steps_per_s": round(res["kinematic"]["steps_per_s"], 1),
        "realtime_factor": round(rt, 2),
        "mujoco_steps_per_s_with_resets": round(res["mujoco"]["steps_per_s_with_resets"], 1),
        "kinematic_steps_per_s_with_resets": round(res["kinematic"]["steps_per_s_with_resets"], 1),
        "mujoco_reset_ms": round(res["mujoco"]["reset_ms"], 2),
        "kinematic_reset_ms": round(res["kinematic"]["reset_ms"], 3),
        "mujoco_cpu_steps_per_s": round(res["mujoco"]["cpu_steps_per_s"], 1),
        "kinematic_cpu_steps_per_s": round(res["kinematic"]["cpu_steps_per_s"], 1),
        "mujoco_substeps": res["mujoco"]["substeps"],
        "loadavg_1min": round(os.getloadavg()[0], 2),
        "ncpu": os.cpu_count(),
        "python": platform.python_version(),
        "cpu": platform.processor() or platform.machine(),
    }
    print(json.dumps(out))
    return 0


if __name__ == "__main__":
    sys.exit(main())
