"""Stable-Baselines3 on gustpilot's MF task: train SAC (or PPO) on the native vector env, then evaluate
the result on Table 1's episodes (the 500 that `gustpilot eval` flies) through the package.

    pip install ".[sb3]"                       # the package and Stable-Baselines3 (torch)
    python examples/python/sb3_train.py --algo sac --steps 100000
    python examples/python/sb3_train.py --algo ppo --steps 100000 --num-envs 8

The recipe mirrors `gustpilot train`'s where SB3 lets it: 256x256 networks, lr 3e-4, batch 256,
gamma 0.99, tau 0.005, 1,000 random steps first (SAC), observations standardised by running
statistics (VecNormalize, as our SAC's RunningNorm), the same curriculum (3 m, 2 m, 1 m), the training
area's 300-step episodes. SB3's own defaults otherwise (SAC learns its entropy coefficient). Writes
`summary.json` and `episodes.csv` into --out.
"""

from __future__ import annotations

import argparse
import csv
import json
import os
import platform
import time

import numpy as np
import torch
from stable_baselines3 import PPO, SAC
from stable_baselines3.common.vec_env import VecMonitor, VecNormalize

import gustpilot
from gustpilot.sb3 import Curriculum, Sb3VecEnv


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--algo", choices=["sac", "ppo"], default="sac")
    ap.add_argument("--steps", type=int, default=100_000, help="environment steps (all envs together)")
    ap.add_argument("--num-envs", type=int, default=1, help="vehicles stepped as one batch")
    ap.add_argument("--scenario", default="lee-gust")
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--threads", type=int, default=1, help="torch threads")
    ap.add_argument("--eval-episodes", type=int, default=None, help="default: the scenario's (500)")
    ap.add_argument("--out", default=None, help="default: runs/sb3-<algo>-<scenario>-s<seed>")
    args = ap.parse_args()
    out = args.out or f"runs/sb3-{args.algo}-{args.scenario}-s{args.seed}"
    os.makedirs(out, exist_ok=True)
    torch.set_num_threads(args.threads)

    raw = Sb3VecEnv(num_envs=args.num_envs, task="mf", scenario=args.scenario, seed=args.seed)
    venv = VecNormalize(VecMonitor(raw), norm_obs=True, norm_reward=False, clip_obs=10.0)
    net = dict(net_arch=[256, 256])
    if args.algo == "sac":
        model = SAC("MlpPolicy", venv, learning_rate=3e-4, batch_size=256, gamma=0.99, tau=0.005,
                    learning_starts=1000, buffer_size=1_000_000, policy_kwargs=net, seed=args.seed)  # fmt: skip
    else:
        model = PPO("MlpPolicy", venv, learning_rate=3e-4, gamma=0.99, policy_kwargs=net,
                    n_steps=max(2048 // args.num_envs, 64), seed=args.seed)  # fmt: skip
    started = time.time()
    model.learn(args.steps, callback=Curriculum(raw, args.steps))
    train_s = time.time() - started

    venv.training = False

    def act(obs: np.ndarray) -> np.ndarray:
        return model.predict(venv.normalize_obs(obs.astype(np.float32)), deterministic=True)[0]

    started = time.time()
    ev = gustpilot.evaluate(act, task="mf", scenario=args.scenario, episodes=args.eval_episodes)
    eval_s = time.time() - started
    print(ev.summary())
    with open(os.path.join(out, "episodes.csv"), "w", newline="") as f:
        w = csv.writer(f)
        w.writerow(["episode", "steps", "total_reward", "positive_steps", "outcome", "final_distance_m", "closest_m"])
        for e in ev.episodes:
            w.writerow([e.index, e.steps, f"{e.total_reward:.4f}", e.positive_steps, e.outcome,
                        f"{e.final_distance:.4f}", f"{e.closest:.4f}"])  # fmt: skip
    summary = {
        "algo": args.algo,
        "scenario": args.scenario,
        "seed": args.seed,
        "steps": args.steps,
        "num_envs": args.num_envs,
        "torch_threads": args.threads,
        "train_wall_s": round(train_s, 1),
        "env_steps_per_s": round(args.steps / train_s, 1),
        "eval_seed": ev.seed,
        "eval_episodes": len(ev.episodes),
        "success_pct": round(ev.success_rate, 2),
        "ci95_pct": round(ev.ci95, 2),
        "eval_wall_s": round(eval_s, 1),
        "machine": f"{platform.machine()}, {os.cpu_count()} cores, torch {torch.__version__}",
        "command": "python examples/python/sb3_train.py " + " ".join(
            f"--{k.replace('_', '-')} {v}" for k, v in vars(args).items() if v is not None
        ),
    }
    with open(os.path.join(out, "summary.json"), "w") as f:
        json.dump(summary, f, indent=2)
    print(json.dumps(summary, indent=2))


if __name__ == "__main__":
    main()
