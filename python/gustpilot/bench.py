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


ROWS = 64


def action_table(space_low: np.ndarray, space_high: np.ndarray, n: int, seed: int = 0) -> np.ndarray:
    """``ROWS`` random action rows for ``n`` envs, uniform in the box (rows x n x act_dim), drawn once:
    Python and Rust cycle the same actions, so the vehicles fly the same steps."""
    rng = np.random.default_rng(seed)
    return rng.uniform(space_low, space_high, size=(ROWS, n, len(space_low)))


def single_env_rate(task: str, scenario: str, seconds: float) -> tuple[float, float]:
    """(Python, Rust alone) env steps/s of one env."""
    env = gustpilot.WaypointEnv(task=task, scenario=scenario)
    table = action_table(env.action_space.low, env.action_space.high, 1)
    env.reset(seed=0)
    steps, started = 0, time.perf_counter()
    while time.perf_counter() - started < seconds:
        for k in range(ROWS):
            _, _, terminated, truncated, _ = env.step(table[k, 0])
            if terminated or truncated:
                env.reset()
        steps += ROWS
    py = steps / (time.perf_counter() - started)
    rs = _core.rust_steps_per_s(scenario, task, table, max(int(py * seconds), ROWS), batch=False)
    return py, rs


def vector_env_rate(task: str, scenario: str, n: int, seconds: float, threads: int) -> tuple[float, float]:
    """(Python, Rust alone) env steps/s of the vector env of ``n`` vehicles."""
    venv = gustpilot.WaypointVectorEnv(num_envs=n, task=task, scenario=scenario, threads=threads)
    low, high = venv.single_action_space.low, venv.single_action_space.high
    table = action_table(low, high, n)
    venv.reset(seed=0)
    steps, started = 0, time.perf_counter()
    while time.perf_counter() - started < seconds:
        for k in range(ROWS):
            venv.step(table[k])
        steps += ROWS * n
    py = steps / (time.perf_counter() - started)
    rs = _core.rust_steps_per_s(scenario, task, table, max(int(py * seconds / n), ROWS), threads=threads)
    return py, rs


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

    def median(f, *a) -> tuple[float, float]:
        runs = [f(*a) for _ in range(args.rounds)]
        return statistics.median(r[0] for r in runs), statistics.median(r[1] for r in runs)

    print(f"`{args.task}` in `{args.scenario}`, {ROWS} random action rows cycled (the same in Python and Rust); "
          f"median of {args.rounds} x {args.seconds:g} s; {platform.machine()}, {os.cpu_count()} cores; "
          f"threads {args.threads or os.cpu_count()}\n")  # fmt: skip
    print("| env | env steps/s from Python | the same steps from Rust alone | Python / Rust |")
    print("|---|---|---|---|")
    py, rs = median(single_env_rate, args.task, args.scenario, args.seconds)
    print(f"| single env (`gymnasium.make`) | {py:,.0f} | {rs:,.0f} (`TaskEnv`) | {py / rs:.0%} |")
    for n in sizes:
        py, rs = median(vector_env_rate, args.task, args.scenario, n, args.seconds, args.threads)
        print(f"| vector env, N = {n} (`gymnasium.make_vec`) | {py:,.0f} | {rs:,.0f} (`VecTaskEnv`) | {py / rs:.0%} |")


if __name__ == "__main__":
    main()
