"""Env steps/s from Python (``gustpilot-py-bench``, ``python -m gustpilot.bench``): a single
``gustpilot/Waypoint-v0`` env and the native vector env at several sizes, with random actions
(drawn in numpy each step), beside the same batch stepped from Rust alone; the ratio is what the
Python boundary costs. Prints a Markdown table (BENCHMARKS.md records it with its machine).

    python -m gustpilot.bench [--task mf] [--sizes 16,64,256] [--seconds 3] [--threads 0] [--rounds 3]
"""

from __future__ import annotations

import argparse
import os
import platform
import statistics
import time

import numpy as np

import gustpilot
from gustpilot import _core


def single_env_rate(task: str, scenario: str, seconds: float) -> float:
    env = gustpilot.WaypointEnv(task=task, scenario=scenario)
    env.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = env.action_space.low, env.action_space.high
    steps, started = 0, time.perf_counter()
    while time.perf_counter() - started < seconds:
        for _ in range(200):
            _, _, terminated, truncated, _ = env.step(rng.uniform(low, high))
            if terminated or truncated:
                env.reset()
        steps += 200
    return steps / (time.perf_counter() - started)


def vector_env_rate(task: str, scenario: str, n: int, seconds: float, threads: int) -> float:
    venv = gustpilot.WaypointVectorEnv(num_envs=n, task=task, scenario=scenario, threads=threads)
    venv.reset(seed=0)
    rng = np.random.default_rng(0)
    low, high = venv.action_space.low, venv.action_space.high
    steps, started = 0, time.perf_counter()
    while time.perf_counter() - started < seconds:
        for _ in range(20):
            venv.step(rng.uniform(low, high))
        steps += 20 * n
    return steps / (time.perf_counter() - started)


def rust_rate(task: str, scenario: str, n: int, seconds: float, threads: int) -> float:
    # Size the run from a short probe so that it lasts about `seconds`.
    probe = _core.rust_batch_steps_per_s(scenario, task, n, 20, threads)
    steps = max(int(probe * seconds / n), 20)
    return _core.rust_batch_steps_per_s(scenario, task, n, steps, threads)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--task", default="mf", choices=list(gustpilot.tasks()))
    ap.add_argument("--scenario", default="lee-gust")
    ap.add_argument("--sizes", default="16,64,256")
    ap.add_argument("--seconds", type=float, default=3.0, help="per measurement")
    ap.add_argument("--threads", type=int, default=0, help="Rust worker threads (0: one per core)")
    ap.add_argument("--rounds", type=int, default=3, help="measurements per case (the median is shown)")
    args = ap.parse_args()
    sizes = [int(s) for s in args.sizes.split(",")]

    def median(f, *a) -> float:
        return statistics.median(f(*a) for _ in range(args.rounds))

    print(f"`{args.task}` in `{args.scenario}`, random actions; median of {args.rounds} x {args.seconds:g} s; "
          f"{platform.machine()}, {os.cpu_count()} cores; threads {args.threads or os.cpu_count()}\n")  # fmt: skip
    print("| env | env steps/s from Python | the same batch from Rust alone | Python / Rust |")
    print("|---|---|---|---|")
    py = median(single_env_rate, args.task, args.scenario, args.seconds)
    rs = median(rust_rate, args.task, args.scenario, 1, args.seconds, 1)
    print(f"| single env (`gymnasium.make`) | {py:,.0f} | {rs:,.0f} (1 env, 1 thread) | {py / rs:.0%} |")
    for n in sizes:
        py = median(vector_env_rate, args.task, args.scenario, n, args.seconds, args.threads)
        rs = median(rust_rate, args.task, args.scenario, n, args.seconds, args.threads)
        print(f"| vector env, N = {n} (`gymnasium.make_vec`) | {py:,.0f} | {rs:,.0f} | {py / rs:.0%} |")


if __name__ == "__main__":
    main()
